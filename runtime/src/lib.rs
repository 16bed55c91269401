//! hmas-runtime: what a run of hmas is, apart from the transport its processes talk over. A
//! run has a directory whose files say who made it, which processes are up, what it runs and
//! how its loop went ([`run_dir`]); the plant measures that loop and the supervisor reports it
//! ([`stats`]). Neither needs iceoryx2: the bus crate builds the transport on top, and the CLI
//! reads a run's files without joining its bus.
//!
//! This is where the transport-neutral runtime of docs/architecture.md grows (the tick
//! protocol's messages, the port traits and the tasks come next); today it holds the parts
//! that were spread over the bus, the plant and the CLI.

pub mod agent;
pub mod bridge;
pub mod coordinator;
pub mod mode;
pub mod msg;
pub mod plant;
pub mod ports;
pub mod run_dir;
pub mod stats;
pub mod threads;
pub mod wait;

pub use mode::LoopMode;
pub use ports::LinkError;
pub use run_dir::{RunDir, RunInfo};
pub use stats::{LoopStats, Percentiles};
