//! The hybrid automaton `(Q, Σ, E, q0)` of (1) as a pure step function: given the mode, the
//! state at tick k and the events raised from outside, it returns the mode in force at k + 1
//! and a record of every event taken, refused or deferred (docs/model.md, "Formations and the
//! hybrid automaton"). The coordinator process and the in-process simulator both call
//! [`step`]; nothing here keeps hidden state.

use crate::model::Model;
use crate::Vec3;
use serde::Serialize;

/// An edge `(from, event, to)` of `E`.
#[derive(Clone, Debug, PartialEq)]
pub struct Edge {
    /// The exited formation.
    pub from: usize,
    /// The event label.
    pub event: String,
    /// The entered formation.
    pub to: usize,
    /// The coupling matrix entered with the edge (event-driven switching only).
    pub coupling: Option<usize>,
}

/// A condition on the state that raises an event when it becomes true.
#[derive(Clone, Debug, PartialEq)]
pub enum Guard {
    /// Some agent (or, with `all`, every agent) closer than `distance` to an obstacle.
    NearObstacle {
        /// Obstacle index.
        obstacle: usize,
        /// Distance threshold.
        distance: f64,
        /// Every agent rather than any.
        all: bool,
    },
    /// Every agent strictly past the line (plane) through `point` with normal `normal`.
    PastLine {
        /// A point of the line.
        point: Vec3,
        /// Its normal.
        normal: Vec3,
    },
    /// The centroid within `ahead` of both obstacles, the middle between them ahead (along
    /// the agents' mean path velocity), and their gap narrower than the current formation's
    /// smallest width.
    CorridorNarrower {
        /// The two obstacles.
        between: [usize; 2],
        /// Look-ahead distance.
        ahead: f64,
    },
}

/// What raises an event.
#[derive(Clone, Debug, PartialEq)]
pub enum TriggerKind {
    /// Once, on the state of this tick.
    At(u64),
    /// On the rising edge of a guard.
    Guard(Guard),
}

/// A trigger of the scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Trigger {
    /// The event label it raises.
    pub event: String,
    /// When.
    pub kind: TriggerKind,
}

/// The automaton of a scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Automaton {
    /// Index of `q0`.
    pub initial: usize,
    /// Dwell time in ticks: no two switches take effect closer than this.
    pub dwell: u64,
    /// The edges; no two share `from` and `event`.
    pub edges: Vec<Edge>,
    /// The triggers, in file order (at most 64 guards).
    pub triggers: Vec<Trigger>,
}

/// Where an event came from.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Cause {
    /// A time trigger.
    Time,
    /// A guard on the state.
    Guard,
    /// The command line or another client.
    External,
    /// The runtime, not the automaton: a process of a multi-process run stopped making
    /// progress or died, and the supervisor acted on it (the label says how: `stop`, `hold`,
    /// `resume`, `restart`). Never raised by [`step`]; its outcome is [`Outcome::Noted`].
    Fault,
}

/// What the automaton did with an event.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Outcome {
    /// The switch takes effect at the next tick.
    Taken,
    /// No edge from the current formation.
    Refused,
    /// Within the dwell time of the previous switch; retried later.
    Deferred,
    /// Not a decision of the automaton: a [`Cause::Fault`] event, recorded as it happened.
    Noted,
}

/// One thing the automaton did, as recorded and printed.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct EventRecord {
    /// The tick whose state the decision was made on (a taken switch is in force at tick + 1).
    pub tick: u64,
    /// `tick · dt`.
    pub t: f64,
    /// The event label.
    pub event: String,
    /// The formation it was raised in.
    pub from: String,
    /// The formation it leads to (empty when refused).
    pub to: String,
    /// Where it came from.
    pub cause: Cause,
    /// What happened.
    pub outcome: Outcome,
    /// Why, in words.
    pub reason: String,
}

impl Cause {
    /// The name a recording and `hmas sim --json` give it: `time`, `guard`, `external` or
    /// `fault`.
    pub fn as_str(self) -> &'static str {
        match self {
            Cause::Time => "time",
            Cause::Guard => "guard",
            Cause::External => "external",
            Cause::Fault => "fault",
        }
    }
}

impl Outcome {
    /// The name a recording and `hmas sim --json` give it: `taken`, `refused`, `deferred` or
    /// `noted`.
    pub fn as_str(self) -> &'static str {
        match self {
            Outcome::Taken => "taken",
            Outcome::Refused => "refused",
            Outcome::Deferred => "deferred",
            Outcome::Noted => "noted",
        }
    }
}

/// An event waiting for the dwell time to pass.
#[derive(Clone, Debug, PartialEq)]
pub struct Deferred {
    /// The label.
    pub event: String,
    /// Where it came from.
    pub cause: Cause,
    /// The first tick it may be decided on again.
    pub retry: u64,
}

/// The coordinator's whole state between ticks.
#[derive(Clone, Debug, PartialEq)]
pub struct ModeState {
    /// The formation in force.
    pub formation: usize,
    /// The coupling matrix in force.
    pub coupling: usize,
    /// The tick at which the last switch took effect.
    pub last_switch: Option<u64>,
    /// Bit g is set while guard trigger g held on the previous tick.
    pub guards_high: u64,
    /// Events waiting for the dwell time.
    pub deferred: Vec<Deferred>,
}

impl ModeState {
    /// The mode at tick 0.
    pub fn initial(model: &Model) -> Self {
        ModeState {
            formation: model.automaton.initial,
            coupling: model.coupling.switching.initial(),
            last_switch: None,
            guards_high: 0,
            deferred: Vec::new(),
        }
    }
}

/// The result of one automaton step.
#[derive(Clone, Debug, PartialEq)]
pub struct Step {
    /// The mode in force at tick k + 1.
    pub next: ModeState,
    /// What happened to each event of tick k, in order.
    pub records: Vec<EventRecord>,
}

/// One step on the state `x` of tick `k` with the external events `external` (in arrival
/// order). Events are decided in this order: deferred ones due now, triggers in file order,
/// then external ones. Each is decided against the mode left by the ones before it.
pub fn step(model: &Model, mode: &ModeState, k: u64, x: &[Vec3], external: &[String]) -> Step {
    let mut next = mode.clone();
    next.deferred.clear();
    let mut raised: Vec<(String, Cause)> = Vec::new();
    for d in &mode.deferred {
        if d.retry <= k {
            raised.push((d.event.clone(), d.cause));
        } else {
            next.deferred.push(d.clone());
        }
    }
    next.guards_high = 0;
    let mut g = 0;
    for trig in &model.automaton.triggers {
        match &trig.kind {
            TriggerKind::At(at) if *at == k => raised.push((trig.event.clone(), Cause::Time)),
            TriggerKind::At(_) => {}
            TriggerKind::Guard(guard) => {
                let high = holds(model, guard, mode.formation, k, x);
                if high && mode.guards_high & (1 << g) == 0 {
                    raised.push((trig.event.clone(), Cause::Guard));
                }
                next.guards_high |= (high as u64) << g;
                g += 1;
            }
        }
    }
    raised.extend(external.iter().map(|e| (e.clone(), Cause::External)));
    let records = raised
        .into_iter()
        .map(|(event, cause)| decide(model, &mut next, k, event, cause))
        .collect();
    if let Some(c) = model.coupling.switching.scheduled(k + 1) {
        next.coupling = c;
    }
    Step { next, records }
}

/// Decides one event against `mode`, updating it when the event is taken or deferred.
fn decide(model: &Model, mode: &mut ModeState, k: u64, event: String, cause: Cause) -> EventRecord {
    let from = model.formations[mode.formation].name.clone();
    let t = model.time(k);
    let edge = model
        .automaton
        .edges
        .iter()
        .find(|e| e.from == mode.formation && e.event == event);
    let Some(edge) = edge else {
        let reason = format!("no edge from `{from}` on `{event}`");
        return EventRecord {
            tick: k,
            t,
            event,
            from,
            to: String::new(),
            cause,
            outcome: Outcome::Refused,
            reason,
        };
    };
    let to = model.formations[edge.to].name.clone();
    let effective = k + 1;
    let earliest = mode.last_switch.map_or(0, |s| s + model.automaton.dwell);
    if effective < earliest {
        let retry = earliest - 1;
        let reason = format!(
            "dwell time: last switch at tick {}, retried on tick {retry} to take effect at tick {earliest}",
            mode.last_switch.unwrap_or(0)
        );
        mode.deferred.push(Deferred {
            event: event.clone(),
            cause,
            retry,
        });
        return EventRecord {
            tick: k,
            t,
            event,
            from,
            to,
            cause,
            outcome: Outcome::Deferred,
            reason,
        };
    }
    mode.formation = edge.to;
    if let Some(c) = edge.coupling {
        mode.coupling = c;
    }
    mode.last_switch = Some(effective);
    let reason = format!("in force from tick {effective}");
    EventRecord {
        tick: k,
        t,
        event,
        from,
        to,
        cause,
        outcome: Outcome::Taken,
        reason,
    }
}

/// Whether `guard` holds on the state `x` of tick `k` in formation `formation`.
pub fn holds(model: &Model, guard: &Guard, formation: usize, k: u64, x: &[Vec3]) -> bool {
    let t = model.time(k);
    match guard {
        Guard::NearObstacle {
            obstacle,
            distance,
            all,
        } => {
            let o = &model.obstacles[*obstacle];
            let mut near = x.iter().map(|xi| o.distance(xi, t) < *distance);
            if *all {
                near.all(|b| b)
            } else {
                near.any(|b| b)
            }
        }
        Guard::PastLine { point, normal } => x.iter().all(|xi| (xi - point).dot(normal) > 0.0),
        Guard::CorridorNarrower {
            between: [a, b],
            ahead,
        } => {
            let c = x.iter().sum::<Vec3>() / x.len() as f64;
            let (oa, ob) = (&model.obstacles[*a], &model.obstacles[*b]);
            oa.distance(&c, t) <= *ahead
                && ob.distance(&c, t) <= *ahead
                && (middle(model, *a, *b, t) - c).dot(&heading(model, formation, k, x)) > 0.0
                && gap(model, *a, *b, t) < model.formations[formation].min_width()
        }
    }
}

/// The gap between two convex obstacles: the least distance from a vertex of one to the
/// other (exact in 2D, an upper bound in 3D where edges may come closer than vertices).
fn gap(model: &Model, a: usize, b: usize, t: f64) -> f64 {
    let one_way = |from: usize, to: usize| {
        let o = &model.obstacles[from];
        let shift = o.motion.offset(t);
        o.shape
            .outline()
            .vertices()
            .iter()
            .map(|v| model.obstacles[to].distance(&(v + shift), t))
            .fold(f64::INFINITY, f64::min)
    };
    one_way(a, b).min(one_way(b, a))
}

/// The point halfway between the vertex centroids of two obstacles: the corridor's middle.
fn middle(model: &Model, a: usize, b: usize, t: f64) -> Vec3 {
    let centre = |o: usize| {
        let o = &model.obstacles[o];
        let v = o.shape.outline().vertices();
        v.iter().sum::<Vec3>() / v.len() as f64 + o.motion.offset(t)
    };
    (centre(a) + centre(b)) / 2.0
}

/// The agents' mean path velocity `f(t, x_i)` in formation `formation`: where they head.
fn heading(model: &Model, formation: usize, k: u64, x: &[Vec3]) -> Vec3 {
    let t = model.time(k);
    let q = &model.formations[formation];
    let sum: Vec3 = x
        .iter()
        .zip(&q.group_of)
        .map(|(xi, &g)| {
            let path = &model.paths[q.groups[g].path];
            path.f(xi, &path.drift(t))
        })
        .sum();
    sum / x.len() as f64
}
