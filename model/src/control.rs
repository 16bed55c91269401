//! What one agent decides for one tick, [`AgentControl`]: the value
//! [`agent_control`](crate::sim::agent_control) computes, the plant holds over the tick and the
//! run totals sum. A module of its own so that the metrics need not depend on the simulator;
//! [`crate::sim`] re-exports it.

use crate::Vec3;

/// What one agent decides for one tick.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct AgentControl {
    /// The coupling term `Σ_j J_ij (x_j − x_i)` (or `(x_j − x_i − Δ_ij)`, formation-error).
    pub coupling: Vec3,
    /// The formation law `u_i^q` (7).
    pub u: Vec3,
    /// The obstacle-avoiding function `w_i` (34)/(36).
    pub w: Vec3,
    /// The least φ_ij this agent met (∞ with no neighbour), for φ̄ (8).
    pub phi_min: f64,
}

impl AgentControl {
    /// The input the plant holds over the tick: `coupling + u + c_i w_i`.
    #[inline]
    pub fn input(&self, c: f64) -> Vec3 {
        self.coupling + self.u + self.w * c
    }
}
