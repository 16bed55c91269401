//! What every process of a run shares besides its arguments (those, with the link they pick,
//! are `hmas-links`): loading the scenario (and its hash, which the processes compare), and
//! the exit codes the launcher reads. The process crates (`hmas-agent`, `hmas-plant`,
//! `hmas-coordinator`, `hmas-recorder`) keep only their own loop.

use std::path::{Path, PathBuf};

use hmas_model::Model;

/// Exit code of a process that ran to the end.
pub const EXIT_OK: u8 = 0;
/// Exit code of a process that failed (the reason is on its stderr).
pub const EXIT_FAILED: u8 = 1;
/// Exit code of a plant whose state left the finite numbers.
pub const EXIT_DIVERGED: u8 = 3;
/// Exit code of a process that was asked to stop (SIGINT or SIGTERM) and did.
pub const EXIT_STOPPED: u8 = 4;

pub use hmas_runtime::LoopMode;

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
