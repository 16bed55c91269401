//! What every process of a run shares: the arguments `hmas run` starts it with, loading the
//! scenario (and its hash, which the processes compare), joining the run's bus, and the exit
//! codes the launcher reads. The process crates (`hmas-agent`, `hmas-plant`,
//! `hmas-coordinator`, `hmas-recorder`) keep only their own loop.

use core::time::Duration;
use std::path::{Path, PathBuf};

use hmas_model::Model;

use crate::run::{Run, DEFAULT_BASE};
use crate::services::{Bus, Limits};
use crate::wait::WaitStrategy;
use crate::BusError;

/// Exit code of a process that ran to the end.
pub const EXIT_OK: u8 = 0;
/// Exit code of a process that failed (the reason is on its stderr).
pub const EXIT_FAILED: u8 = 1;
/// Exit code of a plant whose state left the finite numbers.
pub const EXIT_DIVERGED: u8 = 3;
/// Exit code of a process that was asked to stop (SIGINT or SIGTERM) and did.
pub const EXIT_STOPPED: u8 = 4;

pub use hmas_runtime::LoopMode;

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
    /// lockstep or realtime.
    #[arg(long, default_value = "lockstep")]
    pub mode: LoopMode,
    /// How long to wait for a peer before giving up, in milliseconds.
    #[arg(long, default_value_t = 10_000)]
    pub timeout_ms: u64,
}

/// A scenario as a process of the run loaded it.
#[derive(Debug)]
pub struct Loaded {
    /// The validated model.
    pub model: Model,
    /// The scenario text.
    pub text: String,
    /// Its SHA-256 ([`hmas_model::model::scenario_hash`]).
    pub hash: [u8; 32],
}

/// A scenario file that could not be loaded.
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// It could not be read.
    #[error("cannot read scenario file {}: {source}", path.display())]
    Read {
        /// The file.
        path: PathBuf,
        /// Why.
        source: std::io::Error,
    },
    /// It is no valid scenario (the error names the file, the field and the value).
    #[error(transparent)]
    Scenario(#[from] hmas_model::error::ScenarioError),
}

/// Loads the scenario file `path`; errors name the file.
pub fn load(path: &Path) -> Result<Loaded, LoadError> {
    let bytes = std::fs::read(path).map_err(|source| LoadError::Read {
        path: path.to_owned(),
        source,
    })?;
    let file = path.display().to_string();
    let text = hmas_model::error::text(bytes).map_err(|e| e.in_file(&file))?;
    let model = Model::load(&text, &file)?;
    let hash = hmas_model::model::scenario_hash(&text);
    Ok(Loaded { model, text, hash })
}

impl Common {
    /// The wait timeout.
    pub fn timeout(&self) -> Duration {
        Duration::from_millis(self.timeout_ms)
    }

    /// How this process's link waits.
    pub fn waiting(&self) -> crate::link::Waiting {
        crate::link::Waiting {
            strategy: self.wait,
            timeout: self.timeout(),
        }
    }

    /// Installs the termination flag, joins the run, starts beating to its supervisor
    /// ([`crate::liveness`]) and opens its bus as node `name`, with the limits of `agents`
    /// agents in this mode.
    /// The process also asks for SIGTERM when its parent (`hmas run`) dies, so a killed
    /// launcher leaves no process behind.
    pub fn connect(&self, name: &str, agents: usize) -> Result<(Run, Bus), BusError> {
        crate::wait::handle_termination()?;
        nix::sys::prctl::set_pdeathsig(nix::sys::signal::Signal::SIGTERM)
            .map_err(|e| BusError::io(Path::new("prctl(PR_SET_PDEATHSIG)"), e.into()))?;
        let run = Run::join(&self.base, &self.run)?;
        crate::liveness::start(run.root(), name);
        let bus = Bus::new(&run, name, Limits::of(self.mode, agents))?;
        Ok((run, bus))
    }
}

/// The exit of a run process named `name` (e.g. `hmas-agent[2]`): success, or the error on
/// stderr and [`EXIT_FAILED`] — [`EXIT_STOPPED`] when the process was asked to stop.
pub fn exit(name: &str, result: Result<(), impl std::fmt::Display>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::from(EXIT_OK),
        Err(_) if crate::wait::termination_requested() => {
            std::process::ExitCode::from(EXIT_STOPPED)
        }
        Err(e) => {
            eprintln!("{name}: error: {e}");
            std::process::ExitCode::from(EXIT_FAILED)
        }
    }
}
