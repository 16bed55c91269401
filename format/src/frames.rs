//! A recording as the frames of the run that made it: [`Recorded::load`] reads a file's
//! scenario and every state and event, and [`TickFrames`] gives back State(k), every agent's
//! Control(k), Mode(k) and the events decided on State(k), bit for bit as the run's processes
//! sent them (docs/recording.md says which fields make that possible). Whatever a frame would
//! need and the file lacks — a decimated state, a missing tick, an unknown formation — is an
//! error here, before anything is played, never a silent zero.

use crate::proto;
use crate::schemas::{ATTACHMENT, METADATA, TOPIC_EVENTS, TOPIC_STATE};
use crate::Recording;
use hmas_model::automaton::{Cause, EventRecord, Outcome};
use hmas_model::sim::AgentControl;
use hmas_model::{Model, Vec3};
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader, STATUS_RUNNING};
use std::path::Path;

/// Why a recording cannot be replayed: the file and what it lacks.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file does not read as an hmas recording.
    #[error(transparent)]
    Recording(#[from] crate::Error),
    /// It reads, but cannot fill the frames of a run.
    #[error("{path}: cannot replay: {why}")]
    Unfillable {
        /// The file.
        path: String,
        /// Which frame, and what is missing.
        why: Lack,
    },
}

/// What a recording lacks to fill the frames of a run: which frame, and what is missing.
#[derive(Debug, thiserror::Error)]
pub enum Lack {
    /// It records every `every`-th state only.
    #[error(
        "it records every {every}-th state (--record-every {every}): the frames of the ticks between are not in it; record with --record-every 1"
    )]
    Decimated {
        /// The metadata's `record_every`, as written.
        every: String,
    },
    /// Its scenario does not load.
    #[error(transparent)]
    Scenario(#[from] hmas_model::error::ScenarioError),
    /// It holds no state.
    #[error("it holds no state")]
    NoState,
    /// An event of a tick after the last state.
    #[error("an event ({event}) is at tick {tick}, past the last state (tick {last})")]
    EventPastEnd {
        /// The event's label.
        event: String,
        /// Its tick.
        tick: u64,
        /// The tick of the last state.
        last: u64,
    },
    /// A state message of another tick than its place in the file.
    #[error(
        "/hmas/state message {message}: holds tick {found}, expected {message} (a tick is missing or repeated)"
    )]
    Tick {
        /// The message's place among the states, from 0: the tick it should hold.
        message: u64,
        /// The tick it holds.
        found: u64,
    },
    /// A state naming a formation or coupling matrix the scenario lacks.
    #[error("/hmas/state message {message}: {what} {name:?} is not one of the scenario's")]
    Unknown {
        /// The message's place among the states, from 0.
        message: u64,
        /// `formation` or `coupling matrix`.
        what: &'static str,
        /// The name it gives.
        name: String,
    },
    /// A state of another number of agents than the scenario's.
    #[error("/hmas/state message {message}: {found} agents, the scenario has {expected}")]
    Agents {
        /// The message's place among the states, from 0.
        message: u64,
        /// The agents it holds.
        found: usize,
        /// N.
        expected: usize,
    },
    /// An agent's vector of another length than the scenario's dimension.
    #[error(
        "/hmas/state message {message}: agent {agent}'s {field} has {found} components, the scenario's dim is {dim}"
    )]
    Components {
        /// The message's place among the states, from 0.
        message: u64,
        /// The agent, numbered from 1.
        agent: usize,
        /// `x`, `coupling`, `u` or `w`.
        field: &'static str,
        /// Its components.
        found: usize,
        /// The scenario's dimension.
        dim: usize,
    },
    /// An event whose cause or outcome hmas does not write.
    #[error("/hmas/events at tick {tick}: {field} {value:?} is not one hmas writes")]
    EventField {
        /// The event's tick.
        tick: u64,
        /// `cause` or `outcome`.
        field: &'static str,
        /// What it says.
        value: String,
    },
}

/// One tick of a recording: what its frames carried.
#[derive(Clone, Debug, PartialEq)]
pub struct TickFrames {
    /// The tick k.
    pub tick: u64,
    /// t_k.
    pub t: f64,
    /// The formation in force at k (an index into the model's formations).
    pub formation: u32,
    /// The coupling matrix in force at k.
    pub coupling: u32,
    /// Every agent's position.
    pub x: Vec<Vec3>,
    /// Every agent's Control(k) terms (zeros on the last state, which has none).
    pub controls: Vec<AgentControl>,
    /// What the automaton decided on State(k), in order (fault events are the supervisor's,
    /// not a frame of the run, and are left out).
    pub events: Vec<EventRecord>,
}

impl TickFrames {
    /// State(k)'s header, as the plant publishes it for a scenario of hash `hash`.
    pub fn header(&self, hash: [u8; 32]) -> StateHeader {
        StateHeader {
            tick: self.tick,
            t: self.t,
            formation: self.formation,
            coupling: self.coupling,
            status: STATUS_RUNNING,
            missed: 0,
            rejected: 0,
            _pad: 0,
            loop_ns: 0,
            published_ns: 0,
            scenario_hash: hash,
        }
    }

    /// Agent `i`'s Control(k) (from 0).
    pub fn control(&self, i: usize) -> Control {
        Control::new(self.tick, i as u32, &self.controls[i])
    }

    /// The mode in force from tick k, as the coordinator announced it on State(k − 1).
    pub fn mode(&self) -> Mode {
        Mode {
            effective_tick: self.tick,
            formation: self.formation,
            coupling: self.coupling,
        }
    }

    /// The events of tick k as the coordinator publishes them.
    pub fn event_frames(&self) -> impl Iterator<Item = EventFrame> + '_ {
        self.events.iter().map(EventFrame::of)
    }
}

/// A whole recording as frames.
#[derive(Debug)]
pub struct Recorded {
    /// The scenario the file carries, loaded.
    pub model: Model,
    /// Its text.
    pub scenario: String,
    /// Its SHA-256, which every frame of the run carries.
    pub hash: [u8; 32],
    /// Every tick, from 0 in order.
    pub ticks: Vec<TickFrames>,
}

impl Recorded {
    /// Reads `path`: its scenario, and every tick's frames.
    pub fn load(path: &Path) -> Result<Self, ReplayError> {
        let rec = Recording::open(path)?;
        let unfillable = |why: Lack| ReplayError::Unfillable {
            path: rec.path().to_string(),
            why,
        };
        let mut states = Vec::new();
        let mut events = Vec::new();
        let contents = rec.scan(|m| {
            match m.channel.topic.as_str() {
                TOPIC_STATE => states.push(rec.decode::<proto::State>(&m)?),
                TOPIC_EVENTS => events.push(rec.decode::<proto::Event>(&m)?),
                _ => {}
            }
            Ok(())
        })?;
        let every = contents
            .metadata(METADATA)
            .and_then(|m| m.get("record_every"))
            .map_or("1", String::as_str);
        if every != "1" {
            let every = every.to_owned();
            return Err(unfillable(Lack::Decimated { every }));
        }
        let scenario = rec.scenario_in(&contents)?;
        let model = Model::load(
            &scenario,
            &format!("{} (attached {ATTACHMENT})", rec.path()),
        )
        .map_err(|e| unfillable(e.into()))?;
        let hash = hmas_model::model::scenario_hash(&scenario);
        let mut ticks = states
            .iter()
            .enumerate()
            .map(|(k, s)| tick(&model, k as u64, s))
            .collect::<Result<Vec<_>, Lack>>()
            .map_err(unfillable)?;
        if ticks.is_empty() {
            return Err(unfillable(Lack::NoState));
        }
        for e in events {
            let record = event(&e).map_err(&unfillable)?;
            if record.cause == Cause::Fault {
                continue;
            }
            let at = ticks.get_mut(record.tick as usize).ok_or_else(|| {
                unfillable(Lack::EventPastEnd {
                    event: record.event.clone(),
                    tick: record.tick,
                    last: states.len() as u64 - 1,
                })
            })?;
            at.events.push(record);
        }
        Ok(Self {
            model,
            scenario,
            hash,
            ticks,
        })
    }
}

/// Tick `k` of `model` from its state message `s`.
fn tick(model: &Model, k: u64, s: &proto::State) -> Result<TickFrames, Lack> {
    if s.tick != k {
        return Err(Lack::Tick {
            message: k,
            found: s.tick,
        });
    }
    let index = |position: Option<usize>, name: &str, what| {
        position.map(|i| i as u32).ok_or_else(|| Lack::Unknown {
            message: k,
            what,
            name: name.to_owned(),
        })
    };
    let formation = index(
        model.formations.iter().position(|f| f.name == s.formation),
        &s.formation,
        "formation",
    )?;
    let coupling = index(
        model
            .coupling
            .matrices
            .iter()
            .position(|m| m.name == s.coupling),
        &s.coupling,
        "coupling matrix",
    )?;
    if s.agents.len() != model.agents() {
        return Err(Lack::Agents {
            message: k,
            found: s.agents.len(),
            expected: model.agents(),
        });
    }
    let mut x = Vec::with_capacity(s.agents.len());
    let mut controls = Vec::with_capacity(s.agents.len());
    for (i, a) in s.agents.iter().enumerate() {
        let v = |field, values: &[f64]| {
            if values.len() != model.dim {
                return Err(Lack::Components {
                    message: k,
                    agent: i + 1,
                    field,
                    found: values.len(),
                    dim: model.dim,
                });
            }
            let mut out = Vec3::zeros();
            out.as_mut_slice()[..model.dim].copy_from_slice(values);
            Ok(out)
        };
        x.push(v("x", &a.x)?);
        controls.push(AgentControl {
            coupling: v("coupling", &a.coupling)?,
            u: v("u", &a.u)?,
            w: v("w", &a.w)?,
            phi_min: a.phi_min.unwrap_or(f64::INFINITY),
        });
    }
    Ok(TickFrames {
        tick: k,
        t: s.t,
        formation,
        coupling,
        x,
        controls,
        events: Vec::new(),
    })
}

/// An event message as the automaton's record.
fn event(e: &proto::Event) -> Result<EventRecord, Lack> {
    let bad = |field, value: &str| Lack::EventField {
        tick: e.tick,
        field,
        value: value.to_owned(),
    };
    let cause = [Cause::Time, Cause::Guard, Cause::External, Cause::Fault]
        .into_iter()
        .find(|c| c.as_str() == e.cause)
        .ok_or_else(|| bad("cause", &e.cause))?;
    let outcome = [
        Outcome::Taken,
        Outcome::Refused,
        Outcome::Deferred,
        Outcome::Noted,
    ]
    .into_iter()
    .find(|o| o.as_str() == e.outcome)
    .ok_or_else(|| bad("outcome", &e.outcome))?;
    Ok(EventRecord {
        tick: e.tick,
        t: e.t,
        event: e.event.clone(),
        from: e.from.clone(),
        to: e.to.clone(),
        cause,
        outcome,
        reason: e.reason.clone(),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::{RecordOptions, Recorder};
    use hmas_model::sim::Simulation;
    use std::path::PathBuf;

    /// A paper scenario recorded by `hmas sim --out`'s writer, every `every`-th state.
    fn record(name: &str, every: u64) -> (PathBuf, String) {
        let text = std::fs::read_to_string(format!("../scenarios/{name}.toml")).unwrap();
        let model = Model::load(&text, name).unwrap();
        let dir = std::env::temp_dir().join(format!("hmas-replay-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join(format!("{name}-{every}.mcap"));
        let opts = RecordOptions {
            record_every: every,
            ..RecordOptions::default()
        };
        let mut rec = Recorder::create(&path, &model, &text, opts).unwrap();
        Simulation::new(&model).run(|v| rec.tick(v).unwrap());
        rec.finish().unwrap();
        (path, text)
    }

    /// Every frame rebuilt from the file is the one the simulation made, bit for bit: the
    /// positions, the three terms of every control and its least φ, the mode, the events.
    #[test]
    fn the_frames_of_a_recording_are_the_runs() {
        let (path, text) = record("paper-fig8", 1);
        let got = Recorded::load(&path).unwrap();
        assert_eq!(got.scenario, text);
        let model = Model::load(&text, "paper-fig8").unwrap();
        let mut k = 0usize;
        let mut events = 0;
        Simulation::new(&model).run(|v| {
            let f = &got.ticks[k];
            assert_eq!((f.tick, f.t.to_bits()), (v.k, v.t.to_bits()));
            assert_eq!(f.x, v.x, "tick {k}");
            assert_eq!(f.mode().formation as usize, v.mode.formation);
            assert_eq!(f.mode().coupling as usize, v.mode.coupling);
            if v.k < model.ticks {
                for (a, b) in f.controls.iter().zip(v.controls) {
                    assert_eq!(a.coupling, b.coupling);
                    assert_eq!(a.u, b.u);
                    assert_eq!(a.w, b.w);
                    assert_eq!(a.phi_min.to_bits(), b.phi_min.to_bits());
                }
            }
            assert_eq!(f.events, v.events, "tick {k}");
            events += v.events.len();
            k += 1;
        });
        assert_eq!(got.ticks.len(), k);
        assert!(events > 0, "paper-fig8 has events");
    }

    /// A decimated recording cannot fill the frames between its states: refused, naming the
    /// option that made it.
    #[test]
    fn a_decimated_recording_is_refused_before_anything_plays() {
        let (path, _) = record("paper-fig1", 10);
        let e = Recorded::load(&path).unwrap_err().to_string();
        assert!(
            e.contains("--record-every 10") && e.contains("cannot replay"),
            "{e}"
        );
    }
}
