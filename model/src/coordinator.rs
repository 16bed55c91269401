//! The coordinator's step: the hybrid automaton of [`crate::automaton`] run on the state. Given
//! the mode, the state at tick k and the events raised from outside, [`step`] returns the mode
//! in force at k + 1 and a record of every event taken, refused or deferred (docs/model.md,
//! "Formations and the hybrid automaton"). The coordinator process and the in-process simulator
//! both call it; nothing here keeps hidden state. It is apart from the automaton's definition,
//! which the [`Model`] holds, because running the automaton reads the whole model: guards
//! measure the obstacles, formations and paths at the tick's time.

use crate::automaton::{Cause, Deferred, EventRecord, Guard, ModeState, Outcome, TriggerKind};
use crate::model::Model;
use crate::Vec3;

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

/// The gap between two obstacles at time `t`: their distance, exact in 2D and 3D
/// ([`crate::obstacle::Obstacle::gap`]).
fn gap(model: &Model, a: usize, b: usize, t: f64) -> f64 {
    model.obstacles[a].gap(&model.obstacles[b], t)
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
