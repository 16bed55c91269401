//! The paper's LMI (14), evaluated faithfully, and the certificate that does hold
//! (docs/model.md, "LMI (14) and the certificate γ*").
//! (14) as printed can never hold: its middle block has determinant −J_ij²/4 ≤ 0. This module
//! says so with numbers, and offers γ* for formation-error coupling with a centroid path.

use crate::coupling::CouplingVariant;
use crate::model::Model;
use crate::scenario::FArgument;
use nalgebra::DMatrix;

/// The verdict on LMI (14) for one scenario.
#[derive(Clone, Debug, PartialEq)]
pub struct Lmi14 {
    /// Per agent pair (i < j, 0-based): the largest eigenvalue of (14), maximised over the
    /// coupling matrices; `None` when a block of (14) is not finite (γ_T = ∞ makes its last
    /// diagonal block −∞).
    pub pairs: Vec<(usize, usize, Option<f64>)>,
    /// Per agent pair: the largest eigenvalue of (14)'s middle block
    /// `[[−π, (π+χ)/2], [(π+χ)/2, −χ]]`, maximised over the coupling matrices. γ does not
    /// enter it, it is finite whenever φ̄ is, and (14)'s largest eigenvalue is at least it (a
    /// principal block, Cauchy's interlacing): it is what decides (14) for every γ.
    pub middle: Vec<(usize, usize, f64)>,
    /// Whether (14) holds for every pair.
    pub holds: bool,
    /// Why it does not (or cannot) hold.
    pub reason: String,
}

impl Lmi14 {
    /// The pair with the largest eigenvalue of (14) and that eigenvalue, when every block is
    /// finite (and there is a pair).
    pub fn largest(&self) -> Option<(usize, usize, f64)> {
        let all: Option<Vec<_>> = self
            .pairs
            .iter()
            .map(|&(i, j, e)| Some((i, j, e?)))
            .collect();
        all?.into_iter().max_by(|a, b| a.2.total_cmp(&b.2))
    }

    /// The pair with the largest eigenvalue of the middle block, and that eigenvalue: a lower
    /// bound of (14)'s largest eigenvalue whatever γ is.
    pub fn largest_middle(&self) -> Option<(usize, usize, f64)> {
        self.middle
            .iter()
            .copied()
            .max_by(|a, b| a.2.total_cmp(&b.2))
    }
}

/// The middle block of (14) per coordinate, `[[−π, (π+χ)/2], [(π+χ)/2, −χ]]` with (15): its
/// largest eigenvalue, in closed form (a symmetric 2 × 2 matrix).
pub fn middle_14(jij: f64, phi_bar: f64) -> f64 {
    let (pi, chi) = ((phi_bar + jij) / 2.0, (phi_bar - jij) / 2.0);
    let (a, d, b) = (-pi, -chi, (pi + chi) / 2.0);
    (a + d) / 2.0 + (((a - d) / 2.0).powi(2) + b * b).sqrt()
}

/// The 4n × 4n matrix of (14) for `J_ij = jij`, lower bound `phi_bar`, `C_i = c I`, γ and N.
pub fn matrix_14(
    n_dim: usize,
    agents: usize,
    jij: f64,
    phi_bar: f64,
    c: f64,
    gamma: f64,
) -> DMatrix<f64> {
    let nn = agents as f64;
    let pi = (phi_bar + jij) / 2.0;
    let chi = (phi_bar - jij) / 2.0;
    let blocks = [
        [-pi + 1.0 / nn, 0.0, 0.0, -c / nn],
        [0.0, -pi, (pi + chi) / 2.0, 0.0],
        [0.0, (pi + chi) / 2.0, -chi, 0.0],
        [-c / nn, 0.0, 0.0, -2.0 * gamma / (nn * nn)],
    ];
    DMatrix::from_fn(4 * n_dim, 4 * n_dim, |r, s| {
        if r % n_dim == s % n_dim {
            blocks[r / n_dim][s / n_dim]
        } else {
            0.0
        }
    })
}

/// Evaluates (14) for every pair and coupling matrix of `model`, at `phi_bar` and `gamma`,
/// and its middle block, which γ does not enter.
pub fn lmi_14(model: &Model, phi_bar: f64, gamma: f64) -> Lmi14 {
    let n = model.agents();
    let mut pairs = Vec::new();
    let mut middle = Vec::new();
    for i in 0..n {
        for j in i + 1..n {
            let js = model.coupling.matrices.iter().map(|m| m.get(i, j));
            let top = js.clone().map(|jij| {
                let mat = matrix_14(model.dim, n, jij, phi_bar, model.c[i], gamma);
                let e = mat.symmetric_eigenvalues();
                e.iter().all(|v| v.is_finite()).then(|| e.max())
            });
            let top = top
                .collect::<Option<Vec<f64>>>()
                .map(|v| v.into_iter().fold(f64::NEG_INFINITY, f64::max));
            pairs.push((i, j, top));
            let mid = js
                .map(|jij| middle_14(jij, phi_bar))
                .fold(f64::NEG_INFINITY, f64::max);
            middle.push((i, j, mid));
        }
    }
    let finite = pairs.iter().all(|p| p.2.is_some());
    let holds = !pairs.is_empty() && finite && pairs.iter().all(|p| p.2 < Some(0.0));
    let reason = if pairs.is_empty() {
        "there is no pair of agents, so (14) has no block to evaluate".to_string()
    } else if holds {
        "every pair's matrix is negative definite".to_string()
    } else {
        never(model.coupling.variant)
    };
    Lmi14 {
        pairs,
        middle,
        holds,
        reason,
    }
}

/// Why (14) never holds, for coupling `variant`: its middle block.
fn never(variant: CouplingVariant) -> String {
    let never = "its middle block [[−π, (π+χ)/2], [(π+χ)/2, −χ]] with (15) has determinant \
                 −J_ij²/4 ≤ 0, so (14) is never negative definite, whatever γ is (largest \
                 eigenvalue 0 when J_ij = 0, positive otherwise)";
    match variant {
        CouplingVariant::RelativePosition => format!(
            "{never}; with relative-position coupling V̇ has the cross term −J_ij e_ijᵀΔ_ij and \
             the formation settles at an offset, so (DF1) fails (docs/model.md, Errata)"
        ),
        CouplingVariant::FormationError => format!(
            "{never}; with formation-error coupling (DF1) holds, but (14) still cannot: the \
             certificate γ* is the bound that applies (docs/model.md, Errata)"
        ),
    }
}

/// The certificate of docs/model.md: `γ* = max(1, N c² / (4(μ − 1)))` with
/// `μ = min over coupling matrices of λ₂(L_J) + N φ̄`, when `μ > 1`.
#[derive(Clone, Debug, PartialEq)]
pub enum Certificate {
    /// A bound on `γ_T` for every horizon.
    Gamma {
        /// γ*.
        gamma_star: f64,
        /// μ.
        mu: f64,
    },
    /// Why there is none.
    None(String),
}

/// The certificate for `model` with lower bound `phi_bar` of φ along the run.
pub fn certificate(model: &Model, phi_bar: f64) -> Certificate {
    let n = model.agents();
    if model.coupling.variant != CouplingVariant::FormationError {
        return Certificate::None("needs coupling.variant = \"formation-error\"; with relative-position coupling (DF1) fails".into());
    }
    if model.f_argument != FArgument::Centroid {
        return Certificate::None(
            "needs f_argument = \"centroid\", so that f cancels in X_ij".into(),
        );
    }
    if model.coupling.range_sq.is_some() {
        return Certificate::None("needs all links alive: drop coupling.range".into());
    }
    if !model.automaton.edges.is_empty()
        || model.formations[model.automaton.initial].groups.len() != 1
    {
        return Certificate::None("needs one formation of one group: a switch makes Φ jump".into());
    }
    let lambda2 = model
        .coupling
        .matrices
        .iter()
        .map(|m| {
            let mut ev: Vec<f64> = m
                .laplacian()
                .symmetric_eigenvalues()
                .iter()
                .cloned()
                .collect();
            ev.sort_by(f64::total_cmp);
            ev.get(1).copied().unwrap_or(0.0)
        })
        .fold(f64::INFINITY, f64::min);
    let mu = lambda2 + n as f64 * phi_bar;
    if mu <= 1.0 {
        return Certificate::None(format!(
            "μ = λ₂(L_J) + N φ̄ = {lambda2:.4} + {n}·{phi_bar:.4e} = {mu:.4} ≤ 1"
        ));
    }
    let c = model.c.iter().cloned().fold(0.0, f64::max);
    Certificate::Gamma {
        gamma_star: (n as f64 * c * c / (4.0 * (mu - 1.0))).max(1.0),
        mu,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn middle_block_determinant_is_minus_j_squared_over_four() {
        for &(phi, j) in &[(0.5, 0.3), (10.0, 0.9), (0.0, 0.0), (3.0, 0.01)] {
            let m = matrix_14(1, 4, j, phi, 1.0, 2.0);
            let mid = m.view((1, 1), (2, 2)).into_owned();
            assert!((mid.determinant() + j * j / 4.0).abs() < 1e-12);
        }
    }
}
