//! The JSON Schemas of every channel: our `hmas.*` schemas and Foxglove's published ones
//! (vendored unchanged from the npm package `@foxglove/schemas`, see `schemas/foxglove/SOURCE.md`).

/// `hmas.State`: the state of every agent at a tick.
pub const STATE: &str = include_str!("../schemas/hmas/hmas.State.json");
/// `hmas.Metrics`: Φ, e, clearance, separation, penetrations at a tick.
pub const METRICS: &str = include_str!("../schemas/hmas/hmas.Metrics.json");
/// `hmas.Event`: what the automaton did with an event.
pub const EVENT: &str = include_str!("../schemas/hmas/hmas.Event.json");
/// `hmas.Latency`: wall-clock figures of the multi-process loop.
pub const LATENCY: &str = include_str!("../schemas/hmas/hmas.Latency.json");
/// `foxglove.SceneUpdate`, as published by Foxglove.
pub const SCENE_UPDATE: &str = include_str!("../schemas/foxglove/SceneUpdate.json");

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
/// Name of the metadata record.
pub const METADATA: &str = "hmas";
