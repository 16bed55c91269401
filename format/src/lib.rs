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
//! frames of the run that made a recording; [`external`] is how a recording declares the
//! agents of its run that were processes of the user's own. `hmas sim --out` and the recorder process of
//! `hmas run` (`hmas-recorder`) both write with it.

pub mod dynamic;
mod encode;
pub mod external;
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
pub use mcap_out::Compression;
pub use read::Recording;
pub use recover::{recover, Recovered};
pub use threaded::Background;
pub use verify::{
    verify, verify_with, AgainstLaw, Difference, Edited, ExternalAgent, FaultProblem, Unreproduced,
    Verified,
};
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
    /// Writing the recording failed (a full disk, an I/O error) after part of it was written:
    /// what is there, and what `hmas recover` keeps of it.
    #[error(
        "cannot write {path}: {cause}; {bytes} bytes of it are written, of which `hmas recover` \
         keeps {}",
        kept.map_or("what a chunk it finished holds (none had been finished before)".to_string(),
            |k| format!("ticks 0 to {k} at least (the chunk being written may have made it too)"))
    )]
    Write {
        /// The file.
        path: String,
        /// Why (`No space left on device`).
        cause: std::io::Error,
        /// Bytes handed to the file before it failed.
        bytes: u64,
        /// The last tick of the last chunk finished before the failure, which survives:
        /// `hmas recover` keeps ticks 0 to it at least.
        kept: Option<u64>,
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
        what: Box<Difference>,
    },
}

/// A message, schema or channel this reader cannot decode: which, and why (it becomes the
/// `why` of [`Error::Invalid`] once the file is known). A cause is not the error's `source()`:
/// the message already says it.
#[derive(Debug, thiserror::Error)]
pub enum Undecodable {
    /// A message body that does not decode as the type its channel's schema names.
    #[error(
        "message {sequence} on {topic} (log time {log_time} ns) does not decode as {schema}: {cause}"
    )]
    Message {
        /// The message's sequence number.
        sequence: u32,
        /// Its channel's topic.
        topic: String,
        /// Its log time, ns.
        log_time: u64,
        /// The message type it should be.
        schema: String,
        /// Why it is not.
        cause: prost::DecodeError,
    },
    /// A message body that does not decode as the type its channel's own schema record
    /// defines (the file's schema, not the one compiled into hmas).
    #[error("a message on {topic} does not decode as {schema}: {cause}")]
    Dynamic {
        /// Its channel's topic.
        topic: String,
        /// The message type its schema defines.
        schema: String,
        /// Why it does not decode.
        cause: prost::DecodeError,
    },
    /// A channel's schema data that is no FileDescriptorSet.
    #[error("the schema of {topic} is not a valid FileDescriptorSet: {cause}")]
    Descriptors {
        /// The channel's topic.
        topic: String,
        /// What is wrong with it.
        cause: prost_reflect::DescriptorError,
    },
    /// A channel's schema that does not define the message type it names.
    #[error("the schema of {topic} does not define its message type {schema}")]
    NoType {
        /// The channel's topic.
        topic: String,
        /// The type the schema names.
        schema: String,
    },
    /// A channel whose messages are not protobuf (hmas 0.1 wrote JSON).
    #[error(
        "channel {topic} has message encoding `{encoding}`: this hmas ({}) reads recordings whose messages are protobuf; a recording with JSON messages was written by hmas 0.1 and is read by hmas 0.1",
        env!("CARGO_PKG_VERSION")
    )]
    Encoding {
        /// The channel's topic.
        topic: String,
        /// Its message encoding.
        encoding: String,
    },
    /// A channel naming a schema no schema record defines.
    #[error("channel {topic} names schema {schema_id}, which no schema record defines")]
    NoSchema {
        /// The channel's topic.
        topic: String,
        /// The schema id it names.
        schema_id: u16,
    },
    /// A channel of hmas 0.2's `hmas.State`, whose `u` held the coupling term too.
    #[error(
        "channel {topic} has an hmas.State schema whose agents have no `coupling` field: it was written by hmas 0.2, whose `u` is the coupling term plus the formation law; this hmas ({}) reads recordings of hmas 0.3 and later, and hmas 0.2 reads it",
        env!("CARGO_PKG_VERSION")
    )]
    SplitControl {
        /// The channel's topic.
        topic: String,
    },
}

/// Shorthand for results of this crate.
pub type Result<T> = std::result::Result<T, Error>;

/// The label of the event the recorder records when ticks of a real-time run never reached it
/// (cause `fault`, outcome `noted`); its reason starts with the ticks ([`dropped_reason`]).
pub const DROPPED: &str = "dropped";

/// The reason of a [`DROPPED`] event for ticks `first` to `last` (both included), and why: it
/// starts `ticks FIRST to LAST`, which [`dropped_range`] reads back.
pub fn dropped_reason(first: u64, last: u64, why: &str) -> String {
    format!("ticks {first} to {last} never reached the recorder: {why}")
}

/// The ticks a [`DROPPED`] event's `reason` names, if it is one.
pub fn dropped_range(reason: &str) -> Option<(u64, u64)> {
    let rest = reason.strip_prefix("ticks ")?;
    let (first, rest) = rest.split_once(" to ")?;
    let last = rest.split(' ').next()?;
    Some((first.parse().ok()?, last.parse().ok()?)).filter(|(a, b)| a <= b)
}

/// Simulated time `t` in whole nanoseconds: the log and publish time of every message.
pub fn nanos(t: f64) -> u64 {
    (t * 1e9).round() as u64
}
