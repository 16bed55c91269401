//! Turning ticks into message bodies, apart from writing them. A run that records on a second
//! thread ([`crate::Background`]) hands that thread each tick's inputs, copied ([`Tick`]), and
//! every body is made there: the run's thread was the longer of the two while it encoded
//! state, metrics and events (BENCHMARKS.md). [`crate::verify()`] uses the same encoder. What the encoder is given
//! is here too: how a run is recorded ([`RecordOptions`], which the writer also reads) and the
//! wall-clock figures of a tick of processes ([`Latency`]).

use crate::messages::{self, State};
use crate::scene::Scene;
use crate::{nanos, proto};
use hmas_model::automaton::EventRecord;
use hmas_model::metrics::TickMetrics;
use hmas_model::sim::TickView;
use hmas_model::Model;
use hmas_runtime::LoopMode;
use std::ops::Range;

/// How a run is recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    /// Write state and scene only every k-th tick (metrics and events are never decimated).
    pub record_every: u64,
    /// Close a chunk once it holds this many bytes of messages.
    pub chunk_bytes: u64,
    /// Close a chunk once it spans this much simulated time (seconds).
    pub chunk_seconds: f64,
    /// At most this many scene updates per simulated second (Foxglove draws at screen rate).
    pub scene_hz: f64,
    /// The loop of the processes recorded (`hmas run`), or none (`hmas sim`): a run of
    /// processes has the channel `/hmas/latency`, and a real-time one is not reproducible.
    pub run: Option<LoopMode>,
    /// How the chunks are compressed (the messages are the same whichever it is).
    pub compression: crate::mcap_out::Compression,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            record_every: 1,
            chunk_bytes: 1 << 20,
            chunk_seconds: 1.0,
            scene_hz: 50.0,
            run: None,
            compression: crate::mcap_out::Compression::Zstd,
        }
    }
}

/// Wall-clock figures of one tick of the multi-process loop, the `/hmas/latency` message
/// (`hmas.Latency`). Not deterministic: the one channel two runs of a scenario differ on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Latency {
    /// The tick.
    pub tick: u64,
    /// Its simulated time, in ns (the message's log time).
    pub t_ns: u64,
    /// State(k) published → every Control(k) held by the plant, ns.
    pub loop_ns: u64,
    /// Controls the plant replaced by the agent's previous one, so far.
    pub misses: u64,
    /// Controls the plant rejected (not finite, wrong tick, unknown agent), so far.
    pub rejected: u64,
    /// Ticks the recorder did not receive (real time only), so far.
    pub dropped: u64,
}

/// The channel a body goes to.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Topic {
    /// `/hmas/state`.
    State,
    /// `/hmas/metrics`.
    Metrics,
    /// `/hmas/events`.
    Events,
    /// `/foxglove/scene`.
    Scene,
    /// `/hmas/latency`.
    Latency,
}

impl Topic {
    /// The channel's topic.
    pub(crate) fn name(self) -> &'static str {
        use crate::schemas::*;
        match self {
            Topic::State => TOPIC_STATE,
            Topic::Metrics => TOPIC_METRICS,
            Topic::Events => TOPIC_EVENTS,
            Topic::Scene => TOPIC_SCENE,
            Topic::Latency => TOPIC_LATENCY,
        }
    }
}

/// One encoded message: where its body lies in [`Encoded::bytes`].
#[derive(Clone, Debug)]
pub(crate) struct Message {
    /// Its channel.
    pub topic: Topic,
    /// The tick it belongs to.
    pub tick: u64,
    /// The tick's simulated time, s.
    pub t: f64,
    /// Log and publish time, ns.
    pub t_ns: u64,
    /// The protobuf body.
    pub body: Range<usize>,
}

/// The messages of one or more ticks, in order; cleared and refilled, so it stops allocating
/// once it has held the largest batch.
#[derive(Debug, Default)]
pub struct Encoded {
    bytes: Vec<u8>,
    messages: Vec<Message>,
}

impl Encoded {
    /// Whether it holds no message.
    pub fn is_empty(&self) -> bool {
        self.messages.is_empty()
    }

    /// Forgets the messages, keeping the memory.
    pub fn clear(&mut self) {
        self.bytes.clear();
        self.messages.clear();
    }

    /// The messages with their bodies.
    pub(crate) fn iter(&self) -> impl Iterator<Item = (&Message, &[u8])> {
        self.messages
            .iter()
            .map(|m| (m, &self.bytes[m.body.clone()]))
    }

    /// The messages as `(topic, log time in ns, body)`, in order: what the live view serves.
    pub fn messages(&self) -> impl Iterator<Item = (&'static str, u64, &[u8])> {
        self.iter().map(|(m, body)| (m.topic.name(), m.t_ns, body))
    }

    /// Appends a message whose body `write` puts at the end of the bytes.
    fn push(&mut self, topic: Topic, at: (u64, f64, u64), write: impl FnOnce(&mut Vec<u8>)) {
        let start = self.bytes.len();
        write(&mut self.bytes);
        self.close(topic, at, start);
    }

    /// Appends `body`.
    fn push_proto(&mut self, topic: Topic, at: (u64, f64, u64), body: &impl prost::Message) {
        self.push(topic, at, |buf| body.encode_raw(buf));
    }

    /// Records the bytes from `start` on as one message at `(tick, t, t_ns)`.
    fn close(&mut self, topic: Topic, (tick, t, t_ns): (u64, f64, u64), start: usize) {
        self.messages.push(Message {
            topic,
            tick,
            t,
            t_ns,
            body: start..self.bytes.len(),
        });
    }
}

/// What of a tick is recorded, and its bodies: state and scene (decimated), metrics and events
/// (always). Holds the scene's trails, so one encoder serves one run.
pub struct Encoder {
    model: Model,
    scene: Scene,
    record_every: u64,
    scene_stride: u64,
}

/// What of a tick the bodies are made of: the fields of a [`TickView`] the encoder reads. The
/// writer's thread of [`crate::Background`] gets them from copies the run's thread made.
pub(crate) struct Tick<'a> {
    /// The state: tick, time, mode, positions, controls.
    pub state: State<'a>,
    /// The metrics of the state.
    pub metrics: &'a TickMetrics,
    /// What the coordinator did on the state.
    pub events: &'a [EventRecord],
}

impl<'a> Tick<'a> {
    /// The parts of `v`.
    pub(crate) fn of(v: &'a TickView<'a>) -> Self {
        Tick {
            state: State {
                tick: v.k,
                t: v.t,
                formation: v.mode.formation,
                coupling: v.mode.coupling,
                x: v.x,
                controls: v.controls,
            },
            metrics: &v.metrics,
            events: v.events,
        }
    }
}

impl Encoder {
    /// The encoder of a run of `model` recorded as `opts` says.
    pub fn new(model: &Model, opts: &RecordOptions) -> Self {
        let every = opts.record_every.max(1);
        let per_scene = ((1.0 / opts.scene_hz) / model.dt).round().max(1.0) as u64;
        Encoder {
            model: model.clone(),
            scene: Scene::new(model.agents()),
            record_every: every,
            scene_stride: per_scene.div_ceil(every) * every,
        }
    }

    /// Agents of the run.
    pub(crate) fn agents(&self) -> usize {
        self.model.agents()
    }

    /// Appends the messages of tick `v` to `out`. The final state of a run (no controls) is
    /// always recorded.
    pub fn tick(&mut self, v: &TickView, out: &mut Encoded) {
        self.tick_parts(&Tick::of(v), out);
    }

    /// [`Encoder::tick`], given the parts of the tick.
    pub(crate) fn tick_parts(&mut self, v: &Tick, out: &mut Encoded) {
        let s = &v.state;
        let t_ns = nanos(s.t);
        let at = (s.tick, s.t, t_ns);
        let m = &self.model;
        let last = s.tick == m.ticks;
        if s.tick.is_multiple_of(self.record_every) || last {
            out.push(Topic::State, at, |buf| messages::state(m, s, buf));
        }
        out.push(Topic::Metrics, at, |buf| {
            messages::metrics(buf, s.tick, s.t, v.metrics)
        });
        for e in v.events {
            out.push_proto(Topic::Events, at, &messages::event(e));
        }
        if s.tick.is_multiple_of(self.scene_stride) || last {
            let scene = &mut self.scene;
            out.push(Topic::Scene, at, |buf| {
                scene.update(m, s.x, s.t, t_ns, s.formation, s.coupling, buf)
            });
        }
    }

    /// Appends events outside a tick's messages to `out`, each at its own tick: the faults a
    /// stopped run still had to record after its last complete tick.
    pub fn events(&self, events: &[EventRecord], out: &mut Encoded) {
        for e in events {
            out.push_proto(
                Topic::Events,
                (e.tick, e.t, nanos(e.t)),
                &messages::event(e),
            );
        }
    }

    /// Appends the loop figures `l` (`/hmas/latency`) to `out`.
    pub fn latency(&self, l: &Latency, out: &mut Encoded) {
        let body = proto::Latency {
            tick: l.tick,
            loop_ns: l.loop_ns,
            misses: l.misses,
            rejected: l.rejected,
            dropped: l.dropped,
        };
        out.push_proto(
            Topic::Latency,
            (l.tick, l.t_ns as f64 * 1e-9, l.t_ns),
            &body,
        );
    }
}
