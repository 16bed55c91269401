//! hmas-runtime: the tick protocol of a run, free of any transport and of any process. It
//! holds the protocol's messages ([`msg`]), the ports each role reads and writes, as traits a
//! link implements ([`ports`]), the tasks of the roles and the loops that drive them over any
//! link ([`agent`], [`plant`], [`coordinator`], [`bridge`]), how every link waits ([`wait`]:
//! one [`wait::Waiting`], one stop slice), the loop figures the plant measures ([`stats`]) and
//! the threads link, every role a thread of one process ([`threads`]), which is the protocol's
//! in-process reference.
//!
//! What a run process shares besides (its run directory, beats, stop flag, arguments) is
//! `hmas-plumbing`; the links over processes are their own crates (`hmas-iceoryx2`, `hmas-uds`,
//! `hmas-zenoh`), picked by `hmas-links`. This crate depends on the model only.

pub mod agent;
pub mod bridge;
pub mod coordinator;
pub mod mode;
pub mod msg;
pub mod plant;
pub mod ports;
pub mod stats;
pub mod threads;
pub mod wait;

pub use mode::LoopMode;
pub use ports::LinkError;
pub use stats::{LoopStats, Percentiles};
