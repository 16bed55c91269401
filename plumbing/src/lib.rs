//! hmas-plumbing — what every process of a run shares and no transport needs: the run's id
//! and directory ([`run`], [`run_dir`]), the liveness beats by which the supervisor knows
//! which process stopped ([`liveness`]), the stop flag that SIGINT and SIGTERM set and every
//! wait looks at ([`stop`]), the arguments every process takes ([`Common`]), loading the
//! scenario and the exit path of every process's `main` ([`process`]), and what an agent from
//! outside and `hmas run` share of docs/protocol.md ([`external`]).
//!
//! It depends on the runtime (for [`hmas_runtime::wait::Waiting`], which it fills for a
//! process) and on no link: a process picks its link through `hmas-links`.
//!
//! A run process, whatever its role and link:
//!
//! ```no_run
//! use clap::Parser;
//!
//! #[derive(Parser)]
//! struct Args {
//!     #[command(flatten)]
//!     common: hmas_plumbing::Common,
//! }
//!
//! fn main() -> std::process::ExitCode {
//!     let args = Args::parse();
//!     hmas_plumbing::process::main("hmas-peek", &args.common.scenario, |loaded| {
//!         let run = args.common.start("peek")?;
//!         eprintln!("joined run {} of {} agents", run.id(), loaded.model.agents());
//!         Ok::<(), hmas_plumbing::StartError>(())
//!     })
//! }
//! ```

pub mod common;
pub mod external;
pub mod live;
pub mod liveness;
pub mod process;
pub mod run;
pub mod run_dir;
pub mod stop;

pub use common::{Common, StartError};
pub use process::{load, Exit, Loaded};
pub use run::{Run, RunError, DEFAULT_BASE};
pub use run_dir::{RunDir, RunInfo};
