//! Every shipped scenario meets what docs/model.md, "The scenarios of Section 5", says it shows.

use hmas_model::automaton::Outcome;
use hmas_model::sim::{Summary, TickView};
use hmas_model::{Model, Simulation};
use hmas_tests::{hmas, scenario};

fn load(name: &str) -> Model {
    let path = scenario(name);
    Model::load(
        &std::fs::read_to_string(&path).unwrap(),
        &path.display().to_string(),
    )
    .unwrap()
}

fn run(model: &Model, observe: impl FnMut(&TickView)) -> Summary {
    Simulation::new(model).run(observe)
}

fn without_avoidance(mut m: Model) -> Model {
    m.avoidance.enabled = false;
    m
}

#[test]
fn fig2_without_avoidance_passes_within_015_of_obstacle_1() {
    let m = load("paper-fig2.toml");
    assert!(!m.avoidance.enabled);
    let o1 = &m.obstacles[0];
    let mut closest = f64::INFINITY;
    run(&m, |t| {
        closest =
            t.x.iter()
                .map(|x| o1.distance(x, t.t))
                .fold(closest, f64::min)
    });
    assert!(closest < 0.15, "closest approach to obstacle 1: {closest}");
}

#[test]
fn fig3_avoids_both_obstacles_and_keeps_the_square() {
    let m = load("paper-fig3.toml");
    let mut worst_e: f64 = 0.0;
    let s = run(&m, |t| {
        if t.t > 5.0 {
            worst_e = worst_e.max(t.metrics.e.abs());
        }
    });
    assert_eq!(s.penetrations, 0);
    assert!(s.min_clearance > 0.25, "clearance {}", s.min_clearance);
    assert!(worst_e < 0.02, "|e| after 5 s reaches {worst_e}");
    // The paper's own observation (docs/model.md, "Errata"): with relative-position coupling
    // the square settles at a small offset, e ≈ −0.011, not at 0.
    assert!(
        worst_e > 0.005,
        "the (DF1) offset should be visible: {worst_e}"
    );
}

#[test]
fn fig5_sweep_prints_a_table_whose_trends_read() {
    let out = hmas(&[
        "sim",
        scenario("paper-fig5.toml").to_str().unwrap(),
        "--json",
    ]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let g: Vec<(f64, f64, f64)> = v
        .as_array()
        .unwrap()
        .iter()
        .map(|p| {
            (
                p["rho"].as_f64().unwrap(),
                p["delta"].as_f64().unwrap(),
                p["gamma"].as_f64().unwrap(),
            )
        })
        .collect();
    assert_eq!(g.len(), 25);
    let at = |r: f64, d: f64| g.iter().find(|p| p.0 == r && p.1 == d).unwrap().2;
    // Wider sensing (δ) raises γ_T wherever the repulsion is not negligible ...
    for r in [0.3, 0.5, 0.7, 0.9] {
        assert!(
            at(r, 5.0) > at(r, 1.0),
            "ρ = {r}: γ(δ=5) = {} ≤ γ(δ=1) = {}",
            at(r, 5.0),
            at(r, 1.0)
        );
    }
    // ... and stronger repulsion (ρ) lowers it: ∫‖w‖² sits in the denominator of (13).
    for d in [1.0, 2.0, 3.0, 4.0, 5.0] {
        assert!(
            at(0.1, d) > at(0.9, d),
            "δ = {d}: γ(ρ=0.1) = {} ≤ γ(ρ=0.9) = {}",
            at(0.1, d),
            at(0.9, d)
        );
    }
}

#[test]
fn fig6_rectangle_is_penetrated_without_avoidance_and_avoided_with_it() {
    let m = load("paper-fig6.toml");
    let off = run(&without_avoidance(m.clone()), |_| {});
    assert!(
        off.penetrations > 0,
        "without avoidance the path crosses the rectangle"
    );
    let mut late_e: f64 = 0.0;
    let on = run(&m, |t| {
        if t.t > m.ticks as f64 * m.dt - 5.0 {
            late_e = late_e.max(t.metrics.e.abs());
        }
    });
    assert_eq!(on.penetrations, 0);
    assert!(on.min_clearance > 0.1, "clearance {}", on.min_clearance);
    assert!(
        late_e < 0.02,
        "formation restored: |e| over the last 5 s reaches {late_e}"
    );
}

#[test]
fn fig8_changes_to_a_line_before_the_trench_and_back_after_it() {
    let m = load("paper-fig8.toml");
    let mut ys_at_events = Vec::new();
    let s = run(&m, |t| {
        for e in t.events.iter().filter(|e| e.outcome == Outcome::Taken) {
            let ys: Vec<f64> = t.x.iter().map(|x| x.y).collect();
            ys_at_events.push((e.event.clone(), ys));
        }
    });
    assert_eq!(s.penetrations, 0);
    let taken: Vec<&str> = ys_at_events.iter().map(|(e, _)| e.as_str()).collect();
    assert_eq!(taken, vec!["transform1", "transform2"], "{:?}", s.events);
    let (_, before) = &ys_at_events[0];
    assert!(
        before.iter().all(|&y| y < 6.0),
        "square → line before the trench (y < 6): {before:?}"
    );
    let (_, after) = &ys_at_events[1];
    assert!(
        after.iter().all(|&y| y > 10.0),
        "line → square after the trench (y > 10): {after:?}"
    );
    assert!(
        s.events.iter().all(|e| e.outcome == Outcome::Taken),
        "{:?}",
        s.events
    );
}

#[test]
fn fig1_takes_every_edge_once_and_records_refusals() {
    let m = load("paper-fig1.toml");
    let s = run(&m, |_| {});
    for edge in &m.automaton.edges {
        let (from, to) = (&m.formations[edge.from].name, &m.formations[edge.to].name);
        let times = s
            .events
            .iter()
            .filter(|e| {
                e.outcome == Outcome::Taken
                    && e.event == edge.event
                    && &e.from == from
                    && &e.to == to
            })
            .count();
        assert_eq!(times, 1, "edge {from} --{}--> {to}", edge.event);
    }
    let labels: std::collections::BTreeSet<&str> =
        s.events.iter().map(|e| e.event.as_str()).collect();
    for label in [
        "form",
        "dismiss",
        "split",
        "unite",
        "transform1",
        "transform2",
    ] {
        assert!(labels.contains(label), "{label} missing");
    }
    assert!(
        s.events
            .iter()
            .filter(|e| e.outcome == Outcome::Refused)
            .count()
            >= 2
    );
    assert!(s.events.iter().any(|e| e.outcome == Outcome::Deferred));
}

#[test]
fn octahedron_passes_over_the_box_in_3d() {
    let m = load("octahedron-box.toml");
    assert_eq!(m.dim, 3);
    let off = run(&without_avoidance(m.clone()), |_| {});
    assert!(
        off.penetrations > 0,
        "without avoidance the lowest agent hits the box"
    );
    let mut last_phi = f64::NAN;
    let on = run(&m, |t| last_phi = t.metrics.phi);
    assert_eq!(on.penetrations, 0);
    assert!(on.min_clearance > 0.25, "clearance {}", on.min_clearance);
    assert!(
        last_phi < 1e-3,
        "the octahedron is whole at the end: Φ = {last_phi}"
    );
}

#[test]
fn every_shipped_scenario_loads_and_checks() {
    for entry in std::fs::read_dir(hmas_tests::root().join("scenarios")).unwrap() {
        let path = entry.unwrap().path();
        let out = hmas(&["check", path.to_str().unwrap()]);
        let is_sweep = std::fs::read_to_string(&path).unwrap().contains("[sweep]");
        if !is_sweep {
            assert!(
                out.status.success(),
                "{}: {}",
                path.display(),
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(String::from_utf8_lossy(&out.stdout).contains("LMI (14)"));
        }
    }
}
