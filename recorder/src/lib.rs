//! hmas-recorder — recordings of hmas runs as MCAP files (SPEC §7).
//!
//! The writer ([`Recorder`]) turns every tick of a run into JSON messages on the channels of
//! SPEC §7 — state, metrics, events and a Foxglove scene — in zstd chunks that close on a
//! bounded size and a bounded stretch of simulated time, so that a killed writer loses at most
//! one chunk. The readers ([`read`]) serve `hmas replay`, and [`recover()`] rebuilds an indexed
//! file from a truncated one. `hmas sim --out` and the recorder process of `hmas run` ([`live`]) both use it.

mod encode;
pub mod live;
mod messages;
pub mod read;
mod recover;
mod scene;
pub mod schemas;
mod threaded;
mod writer;

pub use read::Recording;
pub use recover::{recover, Recovered};
pub use threaded::Background;
pub use writer::{Latency, RecordOptions, Recorder, Written};

/// Errors of writing or reading a recording, with the file they concern.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// Why.
        source: std::io::Error,
    },
    /// The MCAP layer refused.
    #[error("{path}: {what}: {source}")]
    Mcap {
        /// The file.
        path: String,
        /// What was being done.
        what: String,
        /// Why.
        source: mcap::McapError,
    },
    /// The file is MCAP but not an hmas recording, or is damaged.
    #[error("{path}: {why}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Simulated time `t` in whole nanoseconds: the log and publish time of every message.
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round() as u64
}
