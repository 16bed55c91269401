//! The stability bound of the sampled loop (docs/model.md, "Stability of the sampled loop"):
//! the control is held over a tick, so the formation and coupling terms act like forward Euler
//! with gain up to φ(0) per neighbour, and the loop is stable only while
//! `dt < 2 / λ_max(φ(0) L_q + L_J)`.

use crate::coupling::CouplingMatrix;
use crate::formation::Formation;
use nalgebra::DMatrix;

/// The largest stable `dt` of `n` agents with `phi0` = φ(0) over every formation of
/// `formations` and every coupling matrix of `matrices` (a model's `formations` and
/// `coupling.matrices`).
pub fn dt_bound(n: usize, phi0: f64, formations: &[Formation], matrices: &[CouplingMatrix]) -> f64 {
    let mut lambda_max: f64 = 0.0;
    for q in formations {
        for j in matrices {
            let m = DMatrix::from_fn(n, n, |a, b| {
                if a == b {
                    0.0
                } else if q.linked(a, b) {
                    -(phi0 + j.get(a, b))
                } else {
                    0.0
                }
            });
            let lap = with_row_sums(m);
            let top = lap
                .symmetric_eigenvalues()
                .iter()
                .cloned()
                .fold(0.0, f64::max);
            lambda_max = lambda_max.max(top);
        }
    }
    if lambda_max > 0.0 {
        2.0 / lambda_max
    } else {
        f64::INFINITY
    }
}

/// Puts `−Σ_{b≠a} m_ab` on the diagonal, making a Laplacian of the off-diagonal weights.
fn with_row_sums(mut m: DMatrix<f64>) -> DMatrix<f64> {
    for a in 0..m.nrows() {
        let s: f64 = m.row(a).iter().sum();
        m[(a, a)] = -s;
    }
    m
}
