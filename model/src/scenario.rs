//! The scenario file as written (TOML, serde). These types mirror the file one to one and
//! reject unknown fields; [`crate::model`] turns them into a validated [`crate::Model`].
//! Agents, formation pairs and polyhedron faces are numbered from 1, as in the paper.

use serde::Deserialize;
use std::collections::BTreeMap;

/// A whole scenario file.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct ScenarioFile {
    /// Short name, shown in summaries and recordings.
    pub name: String,
    /// What the scenario shows.
    #[serde(default)]
    pub description: String,
    /// Dimension of the state space, 2 or 3.
    pub dim: usize,
    /// Tick length in seconds.
    pub dt: f64,
    /// Horizon in seconds.
    pub duration: f64,
    /// Where `f` is evaluated: `agent` (paper's example) or `centroid`.
    #[serde(default)]
    pub f_argument: FArgument,
    /// The agents, in order (agent 1 first).
    pub agents: Vec<AgentSpec>,
    /// Parameters of the formation law (4).
    #[serde(default)]
    pub law: LawSpec,
    /// Named group paths `f`; a formation's groups refer to them, `main` is the default.
    pub paths: BTreeMap<String, PathSpec>,
    /// Coupling matrices `J`, their switching and the communication range.
    pub coupling: CouplingSpec,
    /// Obstacle avoidance (32)–(36).
    #[serde(default)]
    pub avoidance: AvoidanceSpec,
    /// The obstacles.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Named formations `Δ^q`.
    pub formations: BTreeMap<String, FormationSpec>,
    /// The hybrid automaton (1).
    pub automaton: AutomatonSpec,
    /// Where `hmas run` runs the agents (nothing of the model: `hmas sim` ignores it).
    #[serde(default)]
    pub launch: LaunchSpec,
}

/// Where `hmas run` runs the agents, when its command line does not say: the defaults of
/// `--agents-per-process` and `--hosts` for this scenario.
#[derive(Debug, Deserialize, Clone, Default, PartialEq, Eq)]
#[serde(deny_unknown_fields)]
pub struct LaunchSpec {
    /// Agents per agent process (`--agents-per-process K`).
    pub agents_per_process: Option<usize>,
    /// Which agents share a process, pinned to which CPUs (`--hosts`, e.g.
    /// `"0-127@0,128-255@1"`).
    pub hosts: Option<String>,
    /// The agents that are processes of the user's own (`--external`, e.g. `["agent:2"]`;
    /// docs/protocol.md).
    pub external: Option<Vec<String>>,
}

/// Where the path `f(t, ·)` is evaluated (docs/model.md, "The path f").
#[derive(Debug, Deserialize, Clone, Copy, Default, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum FArgument {
    /// `f(t, x_i)`, as the paper's example (38).
    #[default]
    Agent,
    /// `f(t, x̄)` at the group centroid, identical for all agents of a group.
    Centroid,
}

/// One agent.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct AgentSpec {
    /// Initial position `x_i(0)`.
    pub position: Vec<f64>,
    /// Disturbance gain, `C_i = c I`.
    #[serde(default = "one")]
    pub c: f64,
}

fn one() -> f64 {
    1.0
}

/// Formation-law parameters (4); the defaults are the paper's Section 5 values.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct LawSpec {
    /// `S_a`.
    pub s_a: f64,
    /// `L_a`.
    pub l_a: f64,
    /// `S_r`.
    pub s_r: f64,
    /// `L_r`.
    pub l_r: f64,
}

impl Default for LawSpec {
    fn default() -> Self {
        LawSpec {
            s_a: 8.1,
            l_a: 0.31,
            s_r: 0.69,
            l_r: 0.3,
        }
    }
}

/// A group path: linear `A x + b(t)`, or the velocity of a virtual leader along waypoints.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// `A` (n × n), default zero.
    pub a: Option<Vec<Vec<f64>>>,
    /// `b(t)`, one expression in `t` per component, default zero.
    pub b: Option<Vec<String>>,
    /// Waypoints of a virtual leader (instead of `a`, `b`).
    pub waypoints: Option<Vec<Vec<f64>>>,
    /// Speed of the virtual leader along the waypoints.
    pub speed: Option<f64>,
}

/// Coupling matrices and their switching.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct CouplingSpec {
    /// `relative-position` (paper, default) or `formation-error`.
    #[serde(default)]
    pub variant: CouplingVariant,
    /// Named N × N matrices.
    pub matrices: BTreeMap<String, Vec<Vec<f64>>>,
    /// How the active matrix changes.
    pub switching: SwitchingSpec,
    /// Communication range `R`: links longer than this are broken.
    pub range: Option<f64>,
}

/// The coupling variant (docs/model.md, "The coupling J(t)").
#[derive(Debug, Deserialize, Clone, Copy, Default, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum CouplingVariant {
    /// `J_ij (x_j − x_i)`, the paper's (2).
    #[default]
    RelativePosition,
    /// `J_ij (x_j − x_i − Δ_ij)`, the variant under which (DF1) holds exactly.
    FormationError,
}

/// Switching of `J(t)`: `period` and `sequence` (cycle through `sequence`, one entry every
/// `period` seconds), or `initial` (automaton edges that name a `coupling` switch it).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct SwitchingSpec {
    /// Seconds per entry of a periodic sequence.
    pub period: Option<f64>,
    /// Matrix names, in order.
    pub sequence: Option<Vec<String>>,
    /// The matrix in force at t = 0 when edges decide.
    pub initial: Option<String>,
}

/// Obstacle avoidance parameters.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct AvoidanceSpec {
    /// Whether `w_i` acts at all (Figure 2 turns it off).
    #[serde(default = "yes")]
    pub enabled: bool,
    /// Repulsion coefficient ρ (33).
    pub rho: f64,
    /// Sensing range δ (33).
    pub delta: f64,
}

fn yes() -> bool {
    true
}

impl Default for AvoidanceSpec {
    fn default() -> Self {
        AvoidanceSpec {
            enabled: true,
            rho: 0.5,
            delta: 3.0,
        }
    }
}

/// One obstacle (docs/model.md, "Obstacle avoidance"). Only the shape fields of its `kind`
/// may be given; `velocity` and `waypoints` exclude each other.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Name (guards refer to it); defaults to `obstacle<k>`, k its place in the file counted
    /// from 1. A name of that form is allowed only as the obstacle's own default name.
    pub name: Option<String>,
    /// `point`, `polygon`, `polyhedron` or `box`.
    pub kind: ObstacleKind,
    /// Position of a point obstacle (a body has none: its vertices or corners place it).
    pub position: Option<Vec<f64>>,
    /// Vertices of a polygon or polyhedron.
    pub vertices: Option<Vec<Vec<f64>>>,
    /// Faces of a polyhedron, as 1-based vertex index loops.
    pub faces: Option<Vec<Vec<usize>>>,
    /// Lower corner of a box.
    pub min: Option<Vec<f64>>,
    /// Upper corner of a box.
    pub max: Option<Vec<f64>>,
    /// Constant velocity of a moving obstacle: the shape as given moves by `velocity · t`.
    pub velocity: Option<Vec<f64>>,
    /// Offsets (not positions) of the shape as given, visited in order at `speed` from t = 0:
    /// at least two, the first zero, no two consecutive ones equal.
    pub waypoints: Option<Vec<Vec<f64>>>,
    /// Speed along `waypoints` (only with them).
    pub speed: Option<f64>,
}

/// Obstacle shapes.
#[derive(Debug, Deserialize, Clone, Copy, PartialEq, Eq)]
#[serde(rename_all = "kebab-case")]
pub enum ObstacleKind {
    /// A mass point (34).
    Point,
    /// A convex polygon (2D).
    Polygon,
    /// A convex polyhedron (3D).
    Polyhedron,
    /// An axis-aligned box (3D).
    Box,
}

/// A formation `Δ^q`: offsets, or explicit pairs as in (37).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct FormationSpec {
    /// Offsets `p_i` (then `Δ_ij = p_j − p_i`).
    pub offsets: Option<Vec<Vec<f64>>>,
    /// Explicit pairs `Δ_ij`, 1-based.
    pub pairs: Option<Vec<PairSpec>>,
    /// Groups (a split); absent means one group of all agents.
    pub groups: Option<Vec<GroupSpec>>,
    /// Shorthand for `dismiss`: every agent in its own group.
    #[serde(default)]
    pub dismissed: bool,
}

/// One explicit `Δ_ij`.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct PairSpec {
    /// Agent i, 1-based.
    pub i: usize,
    /// Agent j, 1-based.
    pub j: usize,
    /// `Δ_ij`; each component a number or an expression such as `"sqrt(2)/2"`.
    pub delta: Vec<Number>,
}

/// A number written as a TOML number or as a constant expression (`"sqrt(2)/2"`).
#[derive(Debug, Deserialize, Clone)]
#[serde(untagged)]
pub enum Number {
    /// A plain number.
    Value(f64),
    /// A constant expression.
    Expr(String),
}

/// One group of a split formation.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct GroupSpec {
    /// Members, 1-based.
    pub agents: Vec<usize>,
    /// The path this group follows (default `main`).
    #[serde(default = "main_path")]
    pub path: String,
}

fn main_path() -> String {
    "main".to_string()
}

/// The hybrid automaton `(Q, Σ, E, q0)` with its triggers and dwell time.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct AutomatonSpec {
    /// The initial formation `q0`.
    pub initial: String,
    /// Minimum seconds between two switches.
    #[serde(default)]
    pub dwell: f64,
    /// Edges `(from, event, to)`.
    #[serde(default)]
    pub edges: Vec<EdgeSpec>,
    /// What raises events.
    #[serde(default)]
    pub triggers: Vec<TriggerSpec>,
}

/// An edge of the automaton.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct EdgeSpec {
    /// The exited formation.
    pub from: String,
    /// The event label.
    pub event: String,
    /// The entered formation.
    pub to: String,
    /// With `switching = { initial = … }`: the coupling matrix entered with the edge.
    pub coupling: Option<String>,
}

/// A trigger: at a time, or by a guard on the state.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct TriggerSpec {
    /// The event raised.
    pub event: String,
    /// Raise once at this time (seconds).
    pub at: Option<f64>,
    /// Raise when this condition becomes true (on its rising edge).
    pub guard: Option<GuardSpec>,
}

/// A condition on the state.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields, tag = "kind", rename_all = "kebab-case")]
pub enum GuardSpec {
    /// Some agent (or every agent) within `distance` of the named obstacle.
    NearObstacle {
        /// Obstacle name.
        obstacle: String,
        /// Distance threshold.
        distance: f64,
        /// `true`: every agent must be that near; `false` (default): any agent.
        #[serde(default)]
        all: bool,
    },
    /// Every agent past the line (plane) through `point` with normal `normal`.
    PastLine {
        /// A point of the line.
        point: Vec<f64>,
        /// Its normal; "past" means `(x − point)·normal > 0`.
        normal: Vec<f64>,
    },
    /// The centroid within `ahead` of both named obstacles, the corridor's middle ahead, and
    /// the gap between them (their distance) narrower than the current formation's smallest
    /// width (docs/model.md, "Triggers").
    CorridorNarrower {
        /// The two obstacles that bound the corridor.
        between: Vec<String>,
        /// How near (centroid to each obstacle) the corridor must be to count as ahead.
        ahead: f64,
    },
}

/// A sweep file: a base scenario and a grid of ρ × δ (Figure 5).
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct SweepFile {
    /// The sweep.
    pub sweep: SweepSpec,
}

/// The grid of a sweep.
#[derive(Debug, Deserialize, Clone)]
#[serde(deny_unknown_fields)]
pub struct SweepSpec {
    /// The base scenario, relative to the sweep file.
    pub base: String,
    /// Values of ρ.
    pub rho: Vec<f64>,
    /// Values of δ.
    pub delta: Vec<f64>,
}
