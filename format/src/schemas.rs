//! The channels of a recording and their schemas: every channel is protobuf, and its schema is
//! a FileDescriptorSet — ours ([`crate::proto::DESCRIPTORS`], from `proto/hmas.proto`) for the
//! `hmas.*` messages, Foxglove's published one (from the Foxglove SDK) for the scene.

use foxglove::Encode;

/// The message encoding of every channel, and the schema encoding of every schema.
pub const ENCODING: &str = "protobuf";

/// Topic of the state channel.
pub const TOPIC_STATE: &str = "/hmas/state";
/// Topic of the metrics channel.
pub const TOPIC_METRICS: &str = "/hmas/metrics";
/// Topic of the events channel.
pub const TOPIC_EVENTS: &str = "/hmas/events";
/// Topic of the latency channel.
pub const TOPIC_LATENCY: &str = "/hmas/latency";
/// Topic of the Foxglove scene.
pub const TOPIC_SCENE: &str = "/foxglove/scene";

/// Name of the attachment that holds the scenario file.
pub const ATTACHMENT: &str = "scenario.toml";
/// Name of the metadata record that opens a recording: version, scenario and how it was
/// recorded.
pub const METADATA: &str = "hmas";
/// Name of the metadata record that closes a recording: what `replay info` shows.
pub const RUN_METADATA: &str = "hmas.run";
/// Name of the metadata record that declares the agents of a run that were processes of the
/// user's own (`hmas run --external`, docs/protocol.md): one key `agent:<I>` (I from 1) per
/// such agent ([`crate::external`]).
pub const EXTERNAL_METADATA: &str = "hmas.external";

/// A channel's schema: its name, and its FileDescriptorSet.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Schema {
    /// The full name of the message type (`hmas.State`, `foxglove.SceneUpdate`).
    pub name: &'static str,
    /// The serialized FileDescriptorSet that defines it.
    pub data: std::borrow::Cow<'static, [u8]>,
}

/// The schema of the messages on `topic`, for the topics an hmas recording has.
pub fn schema(topic: &str) -> Option<Schema> {
    let ours = |name| {
        Some(Schema {
            name,
            data: crate::proto::DESCRIPTORS.into(),
        })
    };
    match topic {
        TOPIC_STATE => ours("hmas.State"),
        TOPIC_METRICS => ours("hmas.Metrics"),
        TOPIC_EVENTS => ours("hmas.Event"),
        TOPIC_LATENCY => ours("hmas.Latency"),
        TOPIC_SCENE => foxglove::schemas::SceneUpdate::get_schema().map(|s| Schema {
            name: "foxglove.SceneUpdate",
            data: s.data,
        }),
        _ => None,
    }
}
