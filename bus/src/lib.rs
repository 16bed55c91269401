//! hmas-bus — the wire between hmas processes: frames, service names, run isolation and wait
//! strategies. It is the only crate that touches iceoryx2 (0.10); process crates reach iceoryx2
//! types through the re-export [`iceoryx2`] and the aliases of [`services`].
//!
//! * [`frames`] — the `#[repr(C)]`, `ZeroCopySend` payloads with their documented layouts;
//! * [`run`] — a run id, the run's own iceoryx2 prefix and root path, cleanup of dead runs;
//! * [`services`] — the services of docs/architecture.md, with limits sized from N;
//! * [`wait`] — the `--wait block|spin-then-block|yield|spin` strategies;
//! * [`liveness`] — the beats by which the supervisor knows which process stopped;
//! * [`pingpong`] — a two-process round trip, the floor of the loop latency;
//! * [`process`] — what every run process shares: arguments, scenario, exit codes.
//!
//! A typical process:
//!
//! ```no_run
//! use hmas_bus::{run::Run, services::{Bus, Limits}};
//! let run = Run::join(std::path::Path::new(hmas_bus::run::DEFAULT_BASE), "41237-9f3a0c11")?;
//! let bus = Bus::new(&run, "agent-0", Limits::for_agents(4))?;
//! let state = bus.state_subscriber()?;
//! # Ok::<(), hmas_bus::BusError>(())
//! ```

pub mod frames;
pub mod link;
pub mod liveness;
pub mod pingpong;
pub mod process;
pub mod run;
pub mod services;
pub mod wait;

pub use iceoryx2;

use std::path::{Path, PathBuf};

/// Everything that can fail on the bus.
#[derive(Debug, thiserror::Error)]
pub enum BusError {
    /// An iceoryx2 call failed.
    #[error("iceoryx2 {what}: {source}")]
    Iceoryx {
        /// What was being done (e.g. `open service state`).
        what: String,
        /// The iceoryx2 error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path operated on.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A run id that is not `<pid>-<hex>`.
    #[error("`{0}` is not a run id (expected <pid>-<hex>, e.g. 41237-9f3a0c11)")]
    BadRunId(String),
    /// [`run::Run::join`] of a run that does not exist.
    #[error("no run `{id}` (no directory {})", root.display())]
    NoSuchRun {
        /// The run id.
        id: String,
        /// The directory that is missing.
        root: PathBuf,
    },
    /// A wait ran out of time: the peer is dead or stuck.
    #[error("timed out after {0:?} waiting for {1}")]
    Timeout(std::time::Duration, &'static str),
    /// The run's processes did not all come up.
    #[error("the run did not start: {0}")]
    Startup(String),
    /// SIGINT or SIGTERM arrived while waiting.
    #[error("interrupted by a termination request")]
    Interrupted,
}

impl BusError {
    /// Wraps the iceoryx2 error `e` of doing `what`.
    pub fn ice(what: impl Into<String>, e: impl std::error::Error + Send + Sync + 'static) -> Self {
        Self::Iceoryx {
            what: what.into(),
            source: Box::new(e),
        }
    }

    /// Wraps the I/O error `e` on `path`.
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source: e,
        }
    }
}

impl From<hmas_runtime::wait::TimedOut> for BusError {
    fn from(t: hmas_runtime::wait::TimedOut) -> Self {
        Self::Timeout(t.after, t.what)
    }
}
