//! What `hmas replay verify` finds: the first way a recording is not what it says it is, with
//! the channel, tick, field and both values where there are some.

use crate::dynamic::FieldDifference;
use crate::schemas::{ATTACHMENT, ENCODING, TOPIC_EVENTS, TOPIC_LATENCY, TOPIC_STATE};
use crate::Undecodable;

/// The first difference between a recording and what it says it is: the `what` of
/// [`crate::Error::Differs`].
#[derive(Debug, thiserror::Error)]
pub enum Difference {
    /// The attached scenario does not load.
    #[error(transparent)]
    Scenario(#[from] hmas_model::error::ScenarioError),
    /// A message, schema or channel that does not decode.
    #[error(transparent)]
    Undecodable(#[from] Undecodable),
    /// The metadata record `hmas.external` is not what hmas writes.
    #[error(transparent)]
    External(#[from] crate::external::Malformed),
    /// The metadata names another scenario than the attached one.
    #[error("the metadata's name is {metadata:?}, the attached scenario's is {scenario:?}")]
    Name {
        /// The metadata's `name`, if it has one.
        metadata: Option<String>,
        /// The attached scenario's name.
        scenario: String,
    },
    /// No metadata record `hmas`.
    #[error("has no metadata record `hmas`")]
    NoMetadata,
    /// The metadata record `hmas` lacks a key.
    #[error("the metadata record `hmas` has no `{key}`")]
    NoMetadataKey {
        /// The key.
        key: String,
    },
    /// Messages in another encoding than hmas writes.
    #[error("the metadata's encoding is {found:?}; hmas writes {ENCODING:?}")]
    Encoding {
        /// The metadata's `encoding`.
        found: String,
    },
    /// The metadata's scenario text is not the attachment.
    #[error(
        "the metadata record `hmas` holds another scenario text than the attachment `{ATTACHMENT}`: {which}"
    )]
    ScenarioText {
        /// Which of the two was changed, as the metadata's SHA-256 tells.
        which: Edited,
    },
    /// The metadata's SHA-256 is not the attachment's.
    #[error(
        "the metadata's scenario_sha256 is {metadata}, the attachment's SHA-256 is {attachment}"
    )]
    Sha256 {
        /// The metadata's `scenario_sha256`.
        metadata: String,
        /// The attachment's SHA-256.
        attachment: String,
    },
    /// A metadata value that should be a positive number.
    #[error("the metadata's `{key}` is not a positive number")]
    NotPositive {
        /// The key.
        key: String,
    },
    /// The metadata's `record_every` is no whole number from 1.
    #[error("the metadata's `record_every` is not a whole number from 1")]
    RecordEvery,
    /// The summary has no Statistics record.
    #[error("the summary has no statistics record")]
    NoStatistics,
    /// A figure of the summary's Statistics record that the data contradicts.
    #[error("the summary's statistics say {field} = {said}; the data holds {found}")]
    Statistic {
        /// The Statistics field.
        field: &'static str,
        /// Its value.
        said: u64,
        /// What the data section holds.
        found: u64,
    },
    /// A channel's message count in the Statistics record that the data contradicts.
    #[error(
        "the summary's statistics count {said} messages on {}; the data holds {found}",
        .topic.as_deref().unwrap_or("an unknown channel")
    )]
    ChannelCount {
        /// The channel's topic, if a channel record defines it.
        topic: Option<String>,
        /// The count the Statistics record gives.
        said: u64,
        /// The messages the data section holds.
        found: u64,
    },
    /// The summary's channel records are not the data section's.
    #[error("the summary's channel records differ from the data section's")]
    SummaryChannels,
    /// A channel hmas does not write.
    #[error("holds a channel hmas does not write: {topic}")]
    Foreign {
        /// Its topic.
        topic: String,
    },
    /// A channel whose schema is not the one hmas writes on its topic.
    #[error(
        "{topic}: the schema is {schema:?} ({encoding}); hmas writes {expected:?} ({ENCODING})"
    )]
    Schema {
        /// The channel's topic.
        topic: String,
        /// The schema's name.
        schema: String,
        /// The schema's encoding.
        encoding: String,
        /// The name of the schema hmas writes.
        expected: &'static str,
    },
    /// A schema of the right name with another FileDescriptorSet.
    #[error(
        "{topic}: the schema's FileDescriptorSet differs from the one of {schema} this hmas writes"
    )]
    Descriptors {
        /// The channel's topic.
        topic: String,
        /// The schema's name.
        schema: &'static str,
    },
    /// No closing record `hmas.run`.
    #[error("has no closing record `hmas.run`")]
    NoRunRecord,
    /// The closing record says the recording holds no state.
    #[error("holds no message on {TOPIC_STATE}: nothing to verify")]
    NothingToVerify,
    /// The closing record's `last_tick` is no whole number.
    #[error("the closing record `hmas.run` has no whole-number last_tick")]
    NoLastTick,
    /// A value of the closing record that the messages contradict.
    #[error(
        "the closing record `hmas.run` says {key} = {:?}; the messages give {messages:?}",
        .stored.as_deref().unwrap_or("(none)")
    )]
    RunRecord {
        /// The key.
        key: String,
        /// What the closing record says, if it has the key.
        stored: Option<String>,
        /// What the messages give.
        messages: String,
    },
    /// No state at all.
    #[error("holds no message on {TOPIC_STATE}")]
    NoState,
    /// A message of a real-time run that holds no tick.
    #[error("{topic}: a message without a tick")]
    NoTick {
        /// Its channel's topic.
        topic: String,
    },
    /// Ticks of a real-time run missing from a channel that holds every tick, and no recorded
    /// drop accounts for them.
    #[error(
        "{topic}: ticks {first} to {last} are missing, and no `dropped` event of the recorder \
         accounts for them"
    )]
    Lacking {
        /// The channel's topic.
        topic: String,
        /// The first tick missing.
        first: u64,
        /// The last.
        last: u64,
    },
    /// A recorded drop whose ticks are in the file after all.
    #[error(
        "a `dropped` event says ticks {first} to {last} are missing, but {topic} holds tick {tick}"
    )]
    NotDropped {
        /// The channel's topic.
        topic: String,
        /// The first tick the event says is missing.
        first: u64,
        /// The last.
        last: u64,
        /// A tick of that range the channel holds.
        tick: u64,
    },
    /// A tick of a real-time run repeated or out of order.
    #[error("{topic}: tick {tick} follows tick {after} (repeated or out of order)")]
    OutOfOrder {
        /// The channel's topic.
        topic: String,
        /// The tick.
        tick: u64,
        /// The tick before it.
        after: u64,
    },
    /// A message whose times are not its tick's.
    #[error(
        "{topic}: tick {tick}: log time {log_time} ns and publish time {publish_time} ns, expected {expected} ns"
    )]
    Times {
        /// The channel's topic.
        topic: String,
        /// The tick.
        tick: u64,
        /// The message's log time, ns.
        log_time: u64,
        /// Its publish time, ns.
        publish_time: u64,
        /// The tick's time, ns.
        expected: u64,
    },
    /// A message missing after the last recorded one, up to the tick the recording says it
    /// holds.
    #[error(
        "{topic}: the message of tick {tick} is missing (the recording says it holds ticks up to {last_tick})"
    )]
    MissingAtEnd {
        /// The channel's topic.
        topic: String,
        /// The tick whose message is missing.
        tick: u64,
        /// The last tick the closing record gives.
        last_tick: u64,
    },
    /// A message after the re-simulated run's last.
    #[error("{topic}: message {sequence} (log time {log_time} ns) is past the end of the run")]
    PastEnd {
        /// The channel's topic.
        topic: String,
        /// The message's sequence number.
        sequence: u32,
        /// Its log time, ns.
        log_time: u64,
    },
    /// A tick whose message is missing.
    #[error(
        "{topic}: the message of tick {tick} is missing (the next one recorded is of tick {next})"
    )]
    Missing {
        /// The channel's topic.
        topic: String,
        /// The tick whose message is missing.
        tick: u64,
        /// The tick of the next message recorded.
        next: u64,
    },
    /// A message of a tick already past.
    #[error("{topic}: a message of tick {tick} is repeated or out of order (tick {due} was due)")]
    Repeated {
        /// The channel's topic.
        topic: String,
        /// The message's tick.
        tick: u64,
        /// The tick whose message was due.
        due: u64,
    },
    /// A message whose sequence number is not its place on its channel.
    #[error(
        "{topic}: tick {tick}: the message's sequence number is {sequence}, expected {expected}"
    )]
    Sequence {
        /// The channel's topic.
        topic: String,
        /// The tick.
        tick: u64,
        /// Its sequence number.
        sequence: u32,
        /// Its place on the channel.
        expected: u64,
    },
    /// A field whose recorded value is not the re-simulated one.
    #[error(
        "{topic}: tick {tick}: field {}{}: recorded {}, re-simulated {}",
        .field.path, agent(&.field.path), .field.left, .field.right
    )]
    Field {
        /// The channel's topic.
        topic: String,
        /// The tick.
        tick: u64,
        /// The field and both values: recorded (`left`), re-simulated (`right`).
        field: FieldDifference,
    },
    /// A message whose bytes differ though every field is equal.
    #[error(
        "{topic}: tick {tick}: the message's bytes differ from the re-simulation's, though every field is equal"
    )]
    Bytes {
        /// The channel's topic.
        topic: String,
        /// The tick.
        tick: u64,
    },
    /// A fault event that is not in its place.
    #[error("{TOPIC_EVENTS}: tick {tick}: fault event {event:?}: {problem}")]
    Fault {
        /// Its tick.
        tick: u64,
        /// Its label.
        event: String,
        /// What is wrong with it.
        problem: FaultProblem,
    },
    /// A latency message whose log and publish times differ.
    #[error(
        "{TOPIC_LATENCY}: tick {tick}: log time {log_time} ns but publish time {publish_time} ns"
    )]
    LatencyTimes {
        /// Its tick.
        tick: u64,
        /// Its log time, ns.
        log_time: u64,
        /// Its publish time, ns.
        publish_time: u64,
    },
    /// A latency message of a tick not after the last one's.
    #[error("{TOPIC_LATENCY}: tick {tick} follows tick {after}")]
    LatencyOrder {
        /// Its tick.
        tick: u64,
        /// The last latency message's tick.
        after: u64,
    },
}

/// Which scenario text was changed when the metadata's is not the attachment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Edited {
    /// The metadata's text (the attachment matches the SHA-256).
    #[error("the metadata's scenario text was changed (the attachment matches scenario_sha256)")]
    Metadata,
    /// The attachment (the metadata's text matches the SHA-256).
    #[error("the attachment was changed (the metadata's text matches scenario_sha256)")]
    Attachment,
    /// Neither matches the SHA-256.
    #[error("neither matches scenario_sha256")]
    Both,
}

/// What is wrong with a fault event of the supervisor's, which is checked in its place but not
/// re-simulated.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum FaultProblem {
    /// Its sequence number is not its place among the events.
    #[error("its sequence number is {found}, expected {expected}")]
    Sequence {
        /// Its sequence number.
        found: u32,
        /// Its place.
        expected: u64,
    },
    /// Its times are not its tick's.
    #[error("log time {log_time} ns and publish time {publish_time} ns, expected {expected} ns")]
    Times {
        /// Its log time, ns.
        log_time: u64,
        /// Its publish time, ns.
        publish_time: u64,
        /// Its tick's time, ns.
        expected: u64,
    },
    /// Its tick is past the last state.
    #[error("it is not of a tick the recording holds a state of")]
    NoState,
    /// Its outcome is not `noted`.
    #[error("its outcome is {found:?}, expected \"noted\"")]
    Outcome {
        /// Its outcome.
        found: String,
    },
}

/// `" (agent N)"` for a path inside `agents[i]`, where the agents are numbered from 1.
fn agent(path: &str) -> String {
    path.strip_prefix("agents[")
        .and_then(|rest| rest.split(']').next())
        .and_then(|i| i.parse::<usize>().ok())
        .map_or(String::new(), |i| format!(" (agent {})", i + 1))
}
