//! What every process of a run does around its loop: load the scenario (and its hash, which
//! the processes compare), and end with the exit code the launcher reads, the reason on
//! stderr ([`main`]). The process crates (`hmas-agent`, `hmas-plant`, `hmas-coordinator`,
//! `hmas-recorder`, `hmas-bridge`) keep only their own loop.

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

/// How the work of a run process ended, when it did not fail.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Exit {
    /// It ran to the end (or was asked to stop and finished what it had: a recording).
    Done,
    /// The plant's state left the finite numbers: what happened, in words.
    Diverged(String),
}

impl From<()> for Exit {
    fn from((): ()) -> Self {
        Self::Done
    }
}

/// The whole life of a run process named `name` (e.g. `hmas-agent[2]`) after its arguments:
/// loads the scenario file `scenario`, runs `role` on it, and exits as the launcher expects —
/// [`EXIT_OK`] when done, [`EXIT_DIVERGED`] with what happened on stderr, [`EXIT_STOPPED`]
/// when an error came of a request to stop (SIGINT, SIGTERM), else the error on stderr and
/// [`EXIT_FAILED`].
pub fn main<T: Into<Exit>, E: std::fmt::Display>(
    name: &str,
    scenario: &Path,
    role: impl FnOnce(&Loaded) -> Result<T, E>,
) -> std::process::ExitCode {
    let ended = match load(scenario) {
        Ok(loaded) => role(&loaded).map(Into::into).map_err(|e| e.to_string()),
        Err(e) => Err(e.to_string()),
    };
    let code = match ended {
        Ok(Exit::Done) => EXIT_OK,
        Ok(Exit::Diverged(what)) => {
            eprintln!("{name}: {what}");
            EXIT_DIVERGED
        }
        Err(_) if crate::stop::requested() => EXIT_STOPPED,
        Err(e) => {
            eprintln!("{name}: error: {e}");
            EXIT_FAILED
        }
    };
    std::process::ExitCode::from(code)
}
