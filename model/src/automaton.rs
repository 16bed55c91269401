//! The hybrid automaton `(Q, Σ, E, q0)` of (1) as data: its edges, the triggers and guards that
//! raise events, the mode it keeps between ticks, and the record of what it did with each event
//! (docs/model.md, "Formations and the hybrid automaton"). The [`Model`](crate::Model) holds an
//! [`Automaton`]; running it on the state is the coordinator's step,
//! [`coordinator::step`](crate::coordinator::step).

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
    /// the agents' mean path velocity), and their gap ([`crate::obstacle::Obstacle::gap`])
    /// narrower than the current formation's smallest width
    /// ([`crate::formation::Formation::min_width`]).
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
    /// `resume`, `restart`). Never raised by [`step`](crate::coordinator::step); its outcome is
    /// [`Outcome::Noted`].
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
