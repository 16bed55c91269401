//! Turning ticks into message bodies, apart from writing them. Encoding (JSON numbers, the
//! scene) is a quarter to a third of a recording's cost and MCAP with zstd the rest, so a run that
//! records on a second thread ([`crate::Background`]) encodes on its own thread and hands the
//! finished bodies over: the two halves then run on the two cores.

use crate::messages::{self, Names, State};
use crate::scene::Scene;
use crate::writer::{Latency, RecordOptions};
use crate::{nanos, Error, Result};
use hmas_model::sim::TickView;
use hmas_model::Model;
use serde::Serialize;
use std::ops::Range;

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
    /// The JSON body.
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

    /// Appends a message whose body `write` puts at the end of the bytes.
    fn push(&mut self, topic: Topic, at: (u64, f64, u64), write: impl FnOnce(&mut Vec<u8>)) {
        let start = self.bytes.len();
        write(&mut self.bytes);
        self.close(topic, at, start);
    }

    /// Appends `body` as serde JSON.
    fn push_serde(
        &mut self,
        topic: Topic,
        at: (u64, f64, u64),
        body: &impl Serialize,
    ) -> serde_json::Result<()> {
        let start = self.bytes.len();
        if let Err(e) = serde_json::to_writer(&mut self.bytes, body) {
            self.bytes.truncate(start);
            return Err(e);
        }
        self.close(topic, at, start);
        Ok(())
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
    names: Names,
    scene: Scene,
    record_every: u64,
    scene_stride: u64,
}

impl Encoder {
    /// The encoder of a run of `model` recorded as `opts` says.
    pub(crate) fn new(model: &Model, opts: &RecordOptions) -> Self {
        let every = opts.record_every.max(1);
        let per_scene = ((1.0 / opts.scene_hz) / model.dt).round().max(1.0) as u64;
        Encoder {
            model: model.clone(),
            names: Names::of(model),
            scene: Scene::new(model.agents()),
            record_every: every,
            scene_stride: per_scene.div_ceil(every) * every,
        }
    }

    /// Appends the messages of tick `v` to `out`. The final state of a run (no controls) is
    /// always recorded. `path` names the file in errors.
    pub(crate) fn tick(&mut self, v: &TickView, out: &mut Encoded, path: &str) -> Result<()> {
        let t_ns = nanos(v.t);
        let at = (v.k, v.t, t_ns);
        let m = &self.model;
        let last = v.k == m.ticks;
        if v.k.is_multiple_of(self.record_every) || last {
            let state = State {
                tick: v.k,
                t: v.t,
                formation: v.mode.formation,
                coupling: v.mode.coupling,
                x: v.x,
                controls: v.controls,
            };
            out.push(Topic::State, at, |buf| {
                messages::state(buf, &self.names, &state)
            });
        }
        out.push(Topic::Metrics, at, |buf| {
            messages::metrics(buf, v.k, v.t, &v.metrics)
        });
        let invalid = |e: serde_json::Error| Error::Invalid {
            path: path.to_string(),
            why: format!("encoding a message: {e}"),
        };
        for e in v.events {
            out.push_serde(Topic::Events, at, e).map_err(invalid)?;
        }
        if v.k.is_multiple_of(self.scene_stride) || last {
            let scene = self
                .scene
                .update(m, v.x, v.t, t_ns, v.mode.formation, v.mode.coupling);
            out.push_serde(Topic::Scene, at, &scene).map_err(invalid)?;
        }
        Ok(())
    }

    /// Appends the loop figures `l` (`/hmas/latency`) to `out`.
    pub(crate) fn latency(&self, l: &Latency, out: &mut Encoded, path: &str) -> Result<()> {
        out.push_serde(Topic::Latency, (l.tick, l.t_ns as f64 * 1e-9, l.t_ns), l)
            .map_err(|e| Error::Invalid {
                path: path.to_string(),
                why: format!("encoding a message: {e}"),
            })
    }
}
