//! The arguments every process of a run takes (`hmas run` passes them; the link a run talks
//! over, and the link's own arguments, are `hmas-links`'s), and what a process does with them
//! first: join the run and start beating to its supervisor.

use crate::run::{Run, RunError, DEFAULT_BASE};
use hmas_runtime::wait::{WaitStrategy, Waiting};
use hmas_runtime::LoopMode;
use std::path::PathBuf;
use std::time::Duration;

/// The arguments every run process takes (run a process by hand with the id `hmas run`
/// printed only to debug it).
#[derive(clap::Args, Clone, Debug)]
#[group(skip)]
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
}

/// Why a process could not join its run.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The signal handler, or the request to end with the parent, could not be set up.
    #[error("{what}: {source}")]
    Setup {
        /// What was being set up.
        what: &'static str,
        /// Why it failed.
        source: std::io::Error,
    },
    /// The run's directory is not there, or its id is no run id.
    #[error(transparent)]
    Run(#[from] RunError),
}

impl Common {
    /// The wait timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// How this process's ports wait ([`crate::stop::waiting`]).
    pub fn waiting(&self) -> Waiting {
        crate::stop::waiting(self.wait, self.timeout(), self.peers_block)
    }

    /// Installs the termination flag, asks for SIGTERM when the parent (`hmas run`) dies, so
    /// a killed launcher leaves no process behind, joins the run and starts beating to its
    /// supervisor as `name` ([`crate::liveness`]).
    pub fn start(&self, name: &str) -> Result<Run, StartError> {
        crate::stop::handle_termination().map_err(|source| StartError::Setup {
            what: "signal handler",
            source,
        })?;
        nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM).map_err(|e| {
            StartError::Setup {
                what: "prctl(PR_SET_PDEATHSIG)",
                source: e.into(),
            }
        })?;
        let run = Run::join(&self.base, &self.run)?;
        crate::liveness::start(run.root(), name);
        Ok(run)
    }
}

/// A process that could not join its run cannot open its ports either.
impl From<StartError> for hmas_runtime::LinkError {
    fn from(e: StartError) -> Self {
        Self::Transport(Box::new(e))
    }
}
