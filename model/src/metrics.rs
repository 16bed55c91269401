//! Metrics of docs/model.md: the disagreement Φ (12), the formation error e (40) and its
//! absolute twin, safety figures per tick, and the run totals that make the H∞ index γ_T (13).

use crate::control::AgentControl;
use crate::formation::Formation;
use crate::model::Model;
use crate::Vec3;
use serde::Serialize;

/// Metrics of one tick.
#[derive(Clone, Copy, Debug, PartialEq, Serialize)]
pub struct TickMetrics {
    /// Φ (12) over the pairs that share a group.
    pub phi: f64,
    /// e (40), signed, over the pairs that share a group.
    pub e: f64,
    /// Σ |‖x_j − x_i‖ − ‖Δ_ij‖|, the absolute-value twin of e.
    pub e_abs: f64,
    /// Least agent–obstacle distance (∞ without obstacles).
    pub min_clearance: f64,
    /// Least distance between two agents (∞ with one agent).
    pub min_separation: f64,
    /// Agent–obstacle pairs in penetration.
    pub penetrations: u32,
}

/// Metrics of the state `x` at time `t` in formation `q`.
pub fn tick_metrics(model: &Model, q: &Formation, x: &[Vec3], t: f64) -> TickMetrics {
    let n = x.len();
    let (offsets, group_of) = (&q.offsets[..n], &q.group_of[..n]);
    let (mut phi, mut e, mut e_abs) = (0.0, 0.0, 0.0);
    let mut min_sep_sq = f64::INFINITY;
    for i in 0..n {
        let (xi, oi, gi) = (x[i], offsets[i], group_of[i]);
        let rest = x[i + 1..]
            .iter()
            .zip(&offsets[i + 1..])
            .zip(&group_of[i + 1..]);
        for ((xj, oj), &gj) in rest {
            let d = xj - xi;
            let dist_sq = d.norm_squared();
            min_sep_sq = min_sep_sq.min(dist_sq);
            if gj == gi {
                let delta = oj - oi; // Δ_ij = p_j − p_i, as `Formation::delta`
                phi += (d - delta).norm_squared();
                let err = dist_sq.sqrt() - delta.norm();
                e += err;
                e_abs += err.abs();
            }
        }
    }
    let mut min_clearance = f64::INFINITY;
    let mut penetrations = 0;
    for o in &model.obstacles {
        for xi in x {
            min_clearance = min_clearance.min(o.distance(xi, t));
            penetrations += o.penetrated(xi, t) as u32;
        }
    }
    TickMetrics {
        phi: phi / n as f64,
        e,
        e_abs,
        min_clearance,
        min_separation: min_sep_sq.sqrt(),
        penetrations,
    }
}

/// Totals over a run: the integrals of γ_T (left Riemann sums over the ticks, docs/model.md) and
/// the extremes of the safety figures.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RunTotals {
    /// `∫ Φ dt`.
    pub phi_integral: f64,
    /// `Σ_i ∫ ‖w_i‖² dt`.
    pub w_integral: f64,
    /// `(1/4N) Σ_i Σ_j ‖X_ij(0) − Δ_ij‖²` = Φ(0)/2 in the initial formation.
    pub initial_term: f64,
    /// φ̄ (8): the least φ_ij met on the run.
    pub phi_bar: f64,
    /// Least clearance over every tick.
    pub min_clearance: f64,
    /// Least separation over every tick.
    pub min_separation: f64,
    /// Agent-ticks in penetration.
    pub penetrations: u64,
    /// Number of agents.
    pub agents: usize,
}

impl RunTotals {
    /// Totals before the first tick, given Φ(0) and N.
    pub fn new(phi0: f64, agents: usize) -> Self {
        RunTotals {
            phi_integral: 0.0,
            w_integral: 0.0,
            initial_term: phi0 / 2.0,
            phi_bar: f64::INFINITY,
            min_clearance: f64::INFINITY,
            min_separation: f64::INFINITY,
            penetrations: 0,
            agents,
        }
    }

    /// Adds tick `m` with its controls (which carry `w_i` and the least φ of each agent);
    /// `integrate` is false for the final state, which closes the horizon.
    pub fn add(&mut self, m: &TickMetrics, controls: &[AgentControl], dt: f64, integrate: bool) {
        if integrate {
            self.phi_integral += m.phi * dt;
            self.w_integral += controls.iter().map(|c| c.w.norm_squared()).sum::<f64>() * dt;
            self.phi_bar = controls
                .iter()
                .map(|c| c.phi_min)
                .fold(self.phi_bar, f64::min);
        }
        self.min_clearance = self.min_clearance.min(m.min_clearance);
        self.min_separation = self.min_separation.min(m.min_separation);
        self.penetrations += m.penetrations as u64;
    }

    /// γ_T, the left side of (13): `∫Φ / (initial term + (1/N) ∫‖w‖²)`; 0 when nothing
    /// disagrees, ∞ when Φ has grown from a perfect start with no disturbance.
    pub fn gamma(&self) -> f64 {
        let denom = self.initial_term + self.w_integral / self.agents as f64;
        if self.phi_integral == 0.0 {
            0.0
        } else if denom == 0.0 {
            f64::INFINITY
        } else {
            self.phi_integral / denom
        }
    }
}
