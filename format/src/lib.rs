//! hmas-format — the recording format of hmas: MCAP files of protobuf messages, with no
//! process and no transport, so that anything that reads or writes a recording needs this
//! crate alone.
//!
//! The writer ([`Recorder`]) turns every tick of a run into protobuf messages ([`proto`], from
//! `proto/hmas.proto`) on the channels of a recording — state, metrics, events and a Foxglove
//! scene — in zstd chunks that close on a bounded size and a bounded stretch of simulated
//! time, so that a killed writer loses at most one chunk; a [`Tap`] (the live view) may serve
//! the same bodies, and [`Background`] runs the writer on a thread of its own. The readers
//! ([`read`]) check every CRC and length and serve `hmas replay` and the figures,
//! [`verify()`] re-simulates a recording and checks every deterministic byte,
//! [`recover()`] rebuilds an indexed file from a truncated one, and [`frames`] rebuilds the
//! frames of the run that made a recording. `hmas sim --out` and the recorder process of
//! `hmas run` (`hmas-recorder`) both write with it.

pub mod dynamic;
mod encode;
pub mod frames;
mod mcap_out;
mod messages;
pub mod proto;
pub mod read;
mod recover;
mod scene;
pub mod schemas;
mod threaded;
mod verify;
mod writer;

pub use encode::{Encoded, Encoder, Latency, RecordOptions};
pub use frames::{Recorded, ReplayError, TickFrames};
pub use read::Recording;
pub use recover::{recover, Recovered};
pub use threaded::Background;
pub use verify::{verify, verify_with, Verified};
pub use writer::{sha256_hex, Recorder, Tap, Written};

/// Errors of writing or reading a recording, with the file they concern.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The file could not be opened, read or written.
    #[error("{path}: {cause}")]
    Io {
        /// The file.
        path: String,
        /// Why (not the error's `source()`: the message already says it).
        cause: std::io::Error,
    },
    /// The file is MCAP but not an hmas recording, or is damaged.
    #[error("{path}: {why}")]
    Invalid {
        /// The file.
        path: String,
        /// What is wrong.
        why: String,
    },
    /// The recording reads, but is not what it says it is (`replay verify`).
    #[error("{path}: verify FAILED: {what}")]
    Differs {
        /// The file.
        path: String,
        /// The first difference: channel, tick, field, both values.
        what: String,
    },
}

/// A message, schema or channel this reader cannot decode: which, and why (it becomes the
/// `why` of [`Error::Invalid`] once the file is known).
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct Undecodable(pub String);

impl From<Undecodable> for String {
    fn from(u: Undecodable) -> Self {
        u.0
    }
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// Simulated time `t` in whole nanoseconds: the log and publish time of every message.
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round() as u64
}
