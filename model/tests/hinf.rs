//! The H∞ side of docs/model.md: LMI (14) as printed never holds, and the certificate γ* that does
//! hold bounds the measured γ_T on random scenarios.

use hmas_model::lmi::{certificate, matrix_14, middle_14, Certificate};
use hmas_model::{Model, Simulation};
use proptest::prelude::*;

proptest! {
    #![proptest_config(ProptestConfig::with_cases(500))]
    /// For any φ̄ ≥ 0, J_ij ≥ 0, c, γ > 0 and n, the largest eigenvalue of (14) is ≥ 0.
    #[test]
    fn lmi_14_never_holds(phi_bar in 0.0f64..400.0, jij in 0.0f64..5.0, c in 0.0f64..3.0,
                          gamma in 1e-3f64..1e3, agents in 2usize..10, n_dim in 2usize..4) {
        let m = matrix_14(n_dim, agents, jij, phi_bar, c, gamma);
        let top = m.symmetric_eigenvalues().iter().cloned().fold(f64::NEG_INFINITY, f64::max);
        prop_assert!(top >= -1e-12 * (1.0 + phi_bar), "largest eigenvalue {top}");
        // The middle block's largest eigenvalue, in closed form, is the symmetric solver's of
        // the 2 × 2 block, never negative, and bounds (14)'s from below (interlacing).
        let (pi, chi) = ((phi_bar + jij) / 2.0, (phi_bar - jij) / 2.0);
        let b = (pi + chi) / 2.0;
        let block = nalgebra::Matrix2::new(-pi, b, b, -chi);
        let solved = block.symmetric_eigenvalues().max();
        let mid = middle_14(jij, phi_bar);
        let tol = 1e-12 * (1.0 + phi_bar);
        prop_assert!((mid - solved).abs() <= tol, "{mid} against {solved}");
        prop_assert!(mid >= -tol && mid <= top + tol, "{mid} against (14)'s {top}");
    }
}

/// A random scenario with formation-error coupling, a centroid path and a coupling whose
/// λ₂ exceeds 1, so that γ* exists for any φ̄.
#[derive(Debug, Clone)]
struct Case {
    positions: Vec<(f64, f64)>,
    offsets: Vec<(f64, f64)>,
    weight: f64,
    extra: Vec<f64>,
    law: (f64, f64, f64),
    c: Vec<f64>,
    obstacles: Vec<(f64, f64)>,
    rho: f64,
    delta: f64,
}

fn case() -> impl Strategy<Value = Case> {
    (3usize..6).prop_flat_map(|n| {
        let pairs = n * (n - 1) / 2;
        (
            prop::collection::vec((-4.0f64..4.0, -4.0f64..4.0), n),
            prop::collection::vec((-1.0f64..1.0, -1.0f64..1.0), n),
            (1.0 / n as f64 + 0.05)..1.0,
            prop::collection::vec(0.0f64..0.5, pairs),
            (2.0f64..10.0, 0.5f64..2.0, 0.0f64..0.5),
            prop::collection::vec(0.2f64..2.0, n),
            prop::collection::vec((-6.0f64..6.0, -6.0f64..6.0), 0..3),
            0.0f64..1.0,
            0.5f64..3.0,
        )
            .prop_map(
                |(positions, offsets, weight, extra, law, c, obstacles, rho, delta)| Case {
                    positions,
                    offsets,
                    weight,
                    extra,
                    law,
                    c,
                    obstacles,
                    rho,
                    delta,
                },
            )
    })
}

fn scenario(c: &Case) -> String {
    let n = c.positions.len();
    let pairs: Vec<(usize, usize)> = (0..n)
        .flat_map(|a| (a + 1..n).map(move |b| (a, b)))
        .collect();
    let mut j = vec![vec![0.0; n]; n];
    for (&(a, b), extra) in pairs.iter().zip(&c.extra) {
        j[a][b] = c.weight + extra;
        j[b][a] = j[a][b];
    }
    for (a, row) in j.iter_mut().enumerate() {
        row[a] = -row.iter().sum::<f64>();
    }
    let (s_a, l_a, s_r) = c.law;
    let mut t = format!(
        "name = \"certificate\"\ndim = 2\ndt = 0.002\nduration = 3.0\nf_argument = \"centroid\"\n\
         [law]\ns_a = {s_a}\nl_a = {l_a}\ns_r = {s_r}\nl_r = {}\n\
         [paths.main]\na = [[-0.1, 0.0], [0.0, 0.1]]\nb = [\"cos(0.4*t)\", \"sin(0.25*t)\"]\n\
         [coupling]\nvariant = \"formation-error\"\nswitching = {{ initial = \"J\" }}\nmatrices.J = {j:?}\n\
         [avoidance]\nrho = {}\ndelta = {}\n\
         [formations.shape]\noffsets = {:?}\n[automaton]\ninitial = \"shape\"\n",
        l_a * 0.5,
        c.rho,
        c.delta,
        c.offsets.iter().map(|&(x, y)| [x, y]).collect::<Vec<_>>()
    );
    for (p, ci) in c.positions.iter().zip(&c.c) {
        t += &format!("[[agents]]\nposition = [{}, {}]\nc = {ci}\n", p.0, p.1);
    }
    for o in &c.obstacles {
        t += &format!(
            "[[obstacles]]\nkind = \"point\"\nposition = [{}, {}]\n",
            o.0, o.1
        );
    }
    t
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(200))]
    /// With formation-error coupling and a centroid path, the measured γ_T never exceeds γ*.
    #[test]
    fn measured_gamma_is_within_the_certificate(c in case()) {
        let text = scenario(&c);
        let model = Model::load(&text, "random.toml").map_err(|e| TestCaseError::fail(format!("{e}\n{text}")))?;
        let summary = Simulation::new(&model).run(|_| {});
        match certificate(&model, summary.phi_bar) {
            Certificate::Gamma { gamma_star, mu } => {
                prop_assert!(mu > 1.0);
                prop_assert!(summary.gamma <= gamma_star, "γ_T = {} > γ* = {gamma_star} (μ = {mu})\n{text}", summary.gamma);
            }
            Certificate::None(why) => prop_assert!(false, "γ* should exist: {why}"),
        }
    }
}
