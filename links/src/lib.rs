//! hmas-links: the links the processes of a run can talk over, and the one place that picks
//! one. Every process of a run (`hmas-plant`, `hmas-coordinator`, `hmas-recorder`, each
//! `hmas-agent`) takes the same [`Common`] arguments, `--link` among them; it joins the run
//! ([`Common::start`]) and hands its [`Role`] to [`Common::over`], which opens the role's
//! ports on the link the run uses. A new link is a crate implementing
//! [`hmas_runtime::ports::ProcessLink`] and one arm of the match in [`Common::over`] (with its
//! name in [`Link`]).
//!
//! ```no_run
//! use hmas_links::Common;
//! use hmas_runtime::ports::{ProcessLink, Role};
//!
//! /// A role that only opens an observer's ports.
//! struct Peek;
//! impl Role for Peek {
//!     type Out = Result<(), hmas_runtime::LinkError>;
//!     fn over<L: ProcessLink>(self, link: L) -> Self::Out {
//!         link.observer().map(drop)
//!     }
//! }
//! /// Joins the run `common` names as process `peek` and opens its ports.
//! fn peek(common: &Common) -> Result<(), Box<dyn std::error::Error>> {
//!     let run = common.start("peek")?;
//!     common.over(&run, 4, [0; 32], Peek)?;
//!     Ok(())
//! }
//! ```

use core::fmt;
use core::str::FromStr;
use core::time::Duration;
use hmas_bus::link::{Processes, Waiting};
use hmas_bus::process::LoopMode;
use hmas_bus::run::{Run, DEFAULT_BASE};
use hmas_bus::services::Limits;
use hmas_bus::wait::WaitStrategy;
use hmas_bus::BusError;
use hmas_runtime::ports::Role;
use std::path::{Path, PathBuf};

/// The Unix-socket hub's file in the run's root.
pub const UDS_SOCKET: &str = "uds.sock";

/// The links a run's processes can talk over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Link {
    /// iceoryx2 shared memory, zero-copy (`hmas-bus`).
    Iceoryx2,
    /// Unix domain sockets through a hub at the plant (`hmas-uds`); no event requests from
    /// outside the run (`hmas event`).
    Uds,
    /// zenoh publishers and subscribers over TCP (`hmas-zenoh`), the link to other hosts; no
    /// event requests from outside the run.
    Zenoh,
}

impl Link {
    /// Every link, by its name on the command line.
    pub const ALL: [(Self, &'static str); 3] = [
        (Self::Iceoryx2, "iceoryx2"),
        (Self::Uds, "uds"),
        (Self::Zenoh, "zenoh"),
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(l, _)| *l == self)
            .map_or("?", |(_, n)| n)
    }
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A name that is no [`Link`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown link `{0}`: expected {names}", names = Link::ALL.map(|(_, n)| n).join(", "))]
pub struct ParseLinkError(pub String);

impl FromStr for Link {
    type Err = ParseLinkError;

    fn from_str(s: &str) -> Result<Self, ParseLinkError> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(l, _)| *l)
            .ok_or_else(|| ParseLinkError(s.to_owned()))
    }
}

/// The arguments every run process takes (`hmas run` passes them; run a process by hand with
/// the id `hmas run` printed only to debug it).
#[derive(clap::Args, Clone, Debug)]
pub struct Common {
    /// The run to join (`<pid>-<hex>`, printed by `hmas run`).
    #[arg(long)]
    pub run: String,
    /// The directory the run roots live under.
    #[arg(long, default_value = DEFAULT_BASE)]
    pub base: PathBuf,
    /// The scenario file the run executes.
    #[arg(long)]
    pub scenario: PathBuf,
    /// How to wait for input: block, spin-then-block[:N], yield or spin.
    #[arg(long, default_value = "block")]
    pub wait: WaitStrategy,
    /// Another process of the run may block (`hmas run --coordinator-wait`): wake readers
    /// after every sample, whatever --wait says.
    #[arg(long)]
    pub peers_block: bool,
    /// lockstep or realtime.
    #[arg(long, default_value = "lockstep")]
    pub mode: LoopMode,
    /// How long to wait for a peer before giving up, in milliseconds.
    #[arg(long, default_value_t = 10_000)]
    pub timeout_ms: u64,
    /// The link the run's processes talk over.
    #[arg(long, default_value = "iceoryx2")]
    pub link: Link,
    /// zenoh: endpoints this process's session listens on (`tcp/127.0.0.1:7447`).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// zenoh: endpoints this process's session connects to.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
}

impl Common {
    /// The wait timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// How this process's ports wait.
    pub fn waiting(&self) -> Waiting {
        Waiting {
            strategy: self.wait,
            timeout: self.timeout(),
            peers_block: self.peers_block,
        }
    }

    /// Installs the termination flag, asks for SIGTERM when the parent (`hmas run`) dies, so
    /// a killed launcher leaves no process behind, joins the run and starts beating to its
    /// supervisor as `name` ([`hmas_bus::liveness`]).
    pub fn start(&self, name: &str) -> Result<Run, BusError> {
        hmas_bus::wait::handle_termination()?;
        nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
            .map_err(|e| BusError::io(Path::new("prctl(PR_SET_PDEATHSIG)"), e.into()))?;
        let run = Run::join(&self.base, &self.run)?;
        hmas_bus::liveness::start(run.root(), name);
        Ok(run)
    }

    /// How the socket links' ports (Unix sockets, zenoh) wait: stopped by the termination
    /// flag, beating between polls.
    pub fn stoppable(&self) -> hmas_uds::Waiting {
        hmas_uds::Waiting {
            stop: hmas_bus::wait::termination_flag(),
            between: hmas_bus::liveness::waiting,
            ..hmas_uds::Waiting::new(self.wait, self.timeout())
        }
    }

    /// Runs `role` over the link of `run`, a run of `agents` agents on the scenario whose text
    /// hashes to `hash`.
    pub fn over<R: Role>(&self, run: &Run, agents: usize, hash: [u8; 32], role: R) -> R::Out {
        match self.link {
            Link::Iceoryx2 => role.over(Processes {
                run,
                limits: Limits::of(self.mode, agents),
                waiting: self.waiting(),
            }),
            Link::Uds => role.over(hmas_uds::Processes {
                path: run.root().join(UDS_SOCKET),
                agents,
                hash,
                waiting: self.stoppable(),
            }),
            Link::Zenoh => role.over(hmas_zenoh::Processes {
                endpoints: hmas_zenoh::Endpoints {
                    listen: self.zenoh_listen.clone(),
                    connect: self.zenoh_connect.clone(),
                },
                run: run.id().to_owned(),
                name: format!("p{}", std::process::id()),
                waiting: self.stoppable(),
                bridged: None,
                lease: hmas_zenoh::LEASE,
            }),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for (link, name) in Link::ALL {
            assert_eq!(name.parse::<Link>().unwrap(), link);
            assert_eq!(link.to_string(), name);
        }
        let e = "carrier-pigeon".parse::<Link>().unwrap_err().to_string();
        assert!(
            e.contains("carrier-pigeon") && e.contains("iceoryx2"),
            "{e}"
        );
    }
}
