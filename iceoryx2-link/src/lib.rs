//! hmas-iceoryx2 — iceoryx2 (0.10) as a link of hmas: the runtime's port traits over shared
//! memory, zero-copy. It is the only crate that touches iceoryx2, and a leaf: only the link
//! registry (`hmas-links`) and the launcher name it; the process crates reach it through the
//! registry.
//!
//! * [`frames`] — the `#[repr(C)]`, `ZeroCopySend` payloads with their documented layouts;
//! * [`run`] — a run's own iceoryx2 prefix and root path, its nodes, and the cleanup of what
//!   dead nodes left;
//! * [`services`] — the services of docs/architecture.md, with limits sized from N;
//! * [`wait`] — the wait strategies over an iceoryx2 listener;
//! * [`link`] — the port traits of every role over those services, and the clients of a run
//!   from outside its processes (`hmas event`, the supervisor's reports);
//! * [`pingpong`] — a two-process round trip, the floor of the loop latency;
//! * `senders` — which agents each publisher of `control` hosts, by its node's name, for the
//!   plant's check that a control comes from its agent's process.
//!
//! A typical process:
//!
//! ```no_run
//! use hmas_iceoryx2::services::{Bus, Limits};
//! use hmas_runtime::wait::{WaitStrategy, Waiting};
//! let base = std::path::Path::new(hmas_plumbing::DEFAULT_BASE);
//! let run = hmas_plumbing::Run::join(base, "41237-9f3a0c11")?;
//! let waiting = Waiting::new(WaitStrategy::Block, std::time::Duration::from_secs(10));
//! let bus = Bus::new(&run, "agent-0", Limits::for_agents(4), waiting)?;
//! let state = bus.state_subscriber()?;
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```

pub mod frames;
pub mod link;
pub mod pingpong;
pub mod run;
mod senders;
pub mod services;
pub mod wait;
pub mod watch;

pub use iceoryx2;
pub use link::Processes;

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
    /// A wait ran out of time: the peer is dead or stuck.
    #[error("timed out after {0:?} waiting for {1}")]
    Timeout(std::time::Duration, &'static str),
    /// The run's processes did not all come up.
    #[error("the run did not start: {0}")]
    Startup(String),
    /// A stop was asked for while waiting.
    #[error("interrupted by a termination request")]
    Interrupted,
    /// Every slot of a service for a kind of port is taken (by other clients of the run).
    #[error("every one of the {limit} {what} is taken")]
    Full {
        /// What is full, e.g. `clients of \`trigger\``.
        what: &'static str,
        /// How many there are.
        limit: usize,
    },
    /// A client waited in vain for a slot ([`BusError::Full`]) of the run's services.
    #[error(
        "every one of the {limit} {what} is taken by other clients of the run (as many `hmas \
         event`s or live views at once) and none came free within {waited:?}: try again, or \
         send the events one after another"
    )]
    NoSlot {
        /// What is full.
        what: &'static str,
        /// How many there are.
        limit: usize,
        /// How long the client waited.
        waited: std::time::Duration,
    },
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

impl From<BusError> for hmas_runtime::LinkError {
    fn from(e: BusError) -> Self {
        match e {
            BusError::Timeout(after, what) => Self::Timeout { after, what },
            BusError::Interrupted => Self::Interrupted,
            BusError::Startup(s) => Self::Startup(s),
            e => Self::Transport(Box::new(e)),
        }
    }
}
