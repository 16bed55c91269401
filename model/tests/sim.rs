//! The simulator against hand computation, and the per-agent control against the all-agents
//! control, bit for bit.

use hmas_model::sim::{agent_control, controls, controls_of, AgentControl};
use hmas_model::{Model, Simulation, Vec3};
use proptest::prelude::*;

const FIG3: &str = include_str!("../../scenarios/paper-fig3.toml");

#[test]
fn square_37_from_pairs_equals_the_printed_pairs() {
    let m = Model::load(FIG3, "fig3").unwrap();
    let q = &m.formations[m.formation_index("square").unwrap()];
    let h = std::f64::consts::SQRT_2 / 2.0;
    let printed = [
        (0, 1, [h, h]),
        (1, 2, [h, -h]),
        (2, 3, [-h, -h]),
        (3, 0, [-h, h]),
        (0, 2, [2.0 * h, 0.0]),
        (1, 3, [0.0, -2.0 * h]),
    ];
    for (i, j, d) in printed {
        let got = q.delta(i, j);
        assert!(
            (got.x - d[0]).abs() < 1e-15 && (got.y - d[1]).abs() < 1e-15,
            "Δ_{}{} = {got:?}",
            i + 1,
            j + 1
        );
    }
}

/// One tick of paper-fig3 computed by hand from (2), (7), (34), (38), (39) and RK4.
#[test]
fn one_tick_of_fig3_by_hand() {
    let m = Model::load(FIG3, "fig3").unwrap();
    let x0 = [[-1.2, -1.1], [-2.0, 3.8], [5.3, 2.0], [4.2, 2.0]];
    let h = std::f64::consts::SQRT_2 / 2.0;
    let p = [[0.0, 0.0], [h, h], [2.0 * h, 0.0], [h, -h]];
    let j1 = [
        [-0.6, 0.3, 0.0, 0.3],
        [0.3, -0.6, 0.3, 0.0],
        [0.0, 0.3, -0.6, 0.3],
        [0.3, 0.0, 0.3, -0.6],
    ];
    let obstacles = [[2.5, 5.0], [-0.82, 15.9]];
    let (sa, la, sr, lr) = (8.1f64, 0.31f64, 0.69f64, 0.3f64);
    let phi = |s: f64| {
        2.0 * (sa / (la * la) * (-s / (la * la)).exp() - sr / (lr * lr) * (-s / (lr * lr)).exp()
            + sr * (1.0 / (lr * lr) + 1.0 / (la * la))
                * (-(1.0 / (lr * lr) + 1.0 / (la * la)) * s).exp())
    };
    let dt = 0.001;
    let mut expected = [[0.0; 2]; 4];
    for i in 0..4 {
        let mut v = [0.0; 2];
        for j in 0..4 {
            if j == i {
                continue;
            }
            let e = [
                x0[j][0] - x0[i][0] - (p[j][0] - p[i][0]),
                x0[j][1] - x0[i][1] - (p[j][1] - p[i][1]),
            ];
            let g = phi(e[0] * e[0] + e[1] * e[1]);
            for c in 0..2 {
                v[c] += g * e[c] + j1[i][j] * (x0[j][c] - x0[i][c]);
            }
        }
        for s in obstacles {
            let d = [x0[i][0] - s[0], x0[i][1] - s[1]];
            let r = (d[0] * d[0] + d[1] * d[1]).sqrt();
            if r < 3.0 {
                for c in 0..2 {
                    v[c] += 0.5 * d[c] / (r * r * r);
                }
            }
        }
        let f = |t: f64, y: [f64; 2]| {
            [
                -0.1 * y[0] + (0.4 * t).cos() + v[0],
                0.1 * y[1] + (0.25 * t).sin() + v[1],
            ]
        };
        let y = x0[i];
        let k1 = f(0.0, y);
        let k2 = f(dt / 2.0, [y[0] + dt / 2.0 * k1[0], y[1] + dt / 2.0 * k1[1]]);
        let k3 = f(dt / 2.0, [y[0] + dt / 2.0 * k2[0], y[1] + dt / 2.0 * k2[1]]);
        let k4 = f(dt, [y[0] + dt * k3[0], y[1] + dt * k3[1]]);
        for c in 0..2 {
            expected[i][c] = y[c] + dt / 6.0 * (k1[c] + 2.0 * k2[c] + 2.0 * k3[c] + k4[c]);
        }
    }
    let mut sim = Simulation::new(&m);
    sim.advance(&mut |_| {});
    let got = sim.summary().final_positions;
    for i in 0..4 {
        for c in 0..2 {
            assert!(
                (got[i][c] - expected[i][c]).abs() < 1e-12,
                "agent {} axis {c}: {} vs {}",
                i + 1,
                got[i][c],
                expected[i][c]
            );
        }
        assert!((got[i][0] - x0[i][0]).abs() > 1e-4, "the agents moved");
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(64))]
    /// What one agent process computes equals what the simulator and every host of it compute
    /// for it, to the bit.
    #[test]
    fn agent_control_equals_all_controls_and_every_hosts_bitwise(
        pts in prop::collection::vec((-3.0f64..3.0, -3.0f64..3.0), 4),
        t in 0.0f64..30.0,
        coupling in 0usize..2,
    ) {
        let m = Model::load(FIG3, "fig3").unwrap();
        let x: Vec<Vec3> = pts.iter().map(|&(a, b)| Vec3::new(a, b + 5.0, 0.0)).collect();
        let mut all = vec![AgentControl::default(); 4];
        controls(&m, &x, t, 0, coupling, &mut all);
        // And what a host of agents a..b computes, for every range.
        let mut hosted = Vec::new();
        for a in 0..4 {
            for b in a + 1..=4 {
                let mut out = vec![AgentControl::default(); b - a];
                controls_of(&m, &x, t, 0, coupling, a..b, &mut out);
                hosted.extend((a..b).zip(out));
            }
        }
        let all = all.iter().enumerate().chain(hosted.iter().map(|(i, c)| (*i, c)));
        for (i, c) in all {
            let one = agent_control(&m, i, &x, t, 0, coupling);
            for (a, b) in [(one.u, c.u), (one.coupling, c.coupling), (one.w, c.w)] {
                for k in 0..3 {
                    prop_assert_eq!(a[k].to_bits(), b[k].to_bits());
                }
            }
            prop_assert_eq!(one.phi_min.to_bits(), c.phi_min.to_bits());
        }
    }
}

#[test]
fn a_diverging_scenario_stops_at_its_last_finite_state() {
    // (38)'s A has the eigenvalue +0.1: over 8000 s, y grows like e^{800} and overflows.
    let long = FIG3
        .replace("duration = 30.0", "duration = 8000.0")
        .replace("dt = 0.001", "dt = 0.002");
    let m = Model::load(&long, "long").unwrap();
    let mut last_seen = 0;
    let s = Simulation::new(&m).run(|t| {
        assert!(
            t.x.iter().all(|p| p.iter().all(|c| c.is_finite())),
            "tick {} is finite",
            t.k
        );
        last_seen = t.k;
    });
    let k = s.diverged_at.expect("the run diverges");
    assert!(k < m.ticks && k > 1_000_000, "diverged at {k}");
    assert_eq!(s.ticks, k - 1);
    assert_eq!(last_seen, k - 1);
}
