//! hmas-model — the paper's model, pure and I/O-free.
//!
//! Xue, Yao, Wang, "H∞ Formation Control and Obstacle Avoidance for Hybrid Multi-Agent
//! Systems" (2013), as stated in `docs/model.md`: a scenario file becomes a validated
//! [`Model`](model::Model); the formation law, obstacle fields, coupling, path, automaton and
//! metrics are pure functions of it; [`Simulation`](sim::Simulation) runs them in one process
//! in exactly the order the multi-process runtime does, so that both agree bit for bit.

pub mod automaton;
pub mod control;
pub mod coordinator;
pub mod coupling;
pub mod error;
mod exp;
pub mod expr;
pub mod formation;
pub mod law;
pub mod lmi;
pub mod metrics;
pub mod model;
pub mod obstacle;
pub mod path;
pub mod scenario;
pub mod sim;
pub mod stability;

/// A point or vector of the state space. Planar scenarios (n = 2) keep `z = 0` exactly, so
/// one type serves both dimensions without changing any 2D result.
pub type Vec3 = nalgebra::Vector3<f64>;

pub use error::ScenarioError;
pub use model::Model;
pub use sim::Simulation;
