//! The plots of a tiny synthetic run and sweep: every file is written, the SVGs carry the axis
//! descriptions and legends, the PNGs are PNGs of the figure's size.

use super::*;
use hmas_format::proto::Agent as AgentMsg;

const SCENARIO: &str = r#"
name = "tiny"
dim = 2
dt = 0.001
duration = 1.0

[[agents]]
position = [0.0, 0.0]
[[agents]]
position = [1.0, 0.0]
[[agents]]
position = [0.5, 1.0]

[paths.main]
b = ["0.0", "1.0"]

[coupling]
switching = { initial = "K3" }

[coupling.matrices]
K3 = [[-0.4, 0.2, 0.2], [0.2, -0.4, 0.2], [0.2, 0.2, -0.4]]

[[obstacles]]
name = "post"
kind = "point"
position = [2.0, 0.5]

[[obstacles]]
name = "wall"
kind = "polygon"
vertices = [[-2.0, 0.0], [-1.0, 0.0], [-1.0, 1.0], [-2.0, 1.0]]

[formations.triangle]
offsets = [[0.0, 0.0], [1.0, 0.0], [0.5, 1.0]]

[formations.line]
offsets = [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]]

[automaton]
initial = "triangle"
edges = [{ from = "triangle", event = "flatten", to = "line" }]
"#;

/// A fresh, empty directory for one test.
fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-plot-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// Width and height from a PNG's IHDR chunk, after checking the signature.
fn png_size(bytes: &[u8]) -> (u32, u32) {
    assert!(bytes.len() > 24, "PNG too short");
    assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "not a PNG signature");
    assert_eq!(&bytes[12..16], b"IHDR");
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    (be(&bytes[16..20]), be(&bytes[20..24]))
}

/// The texts of an SVG's `<text>` elements, trimmed.
fn svg_texts(svg: &str) -> Vec<String> {
    svg.split("<text")
        .skip(1)
        .filter_map(|t| {
            Some(
                t.split_once('>')?
                    .1
                    .split_once("</text>")?
                    .0
                    .trim()
                    .to_string(),
            )
        })
        .collect()
}

/// Checks `written` holds `stem`.svg and `stem`.png, non-empty, the SVG with a text element
/// that is each of `exact` and one that contains each of `partial`, the PNG of `size`.
fn check(
    written: &[PathBuf],
    dir: &Path,
    stem: &str,
    exact: &[&str],
    partial: &[&str],
    size: (u32, u32),
) {
    let svg = dir.join(format!("{stem}.svg"));
    let png = dir.join(format!("{stem}.png"));
    assert!(
        written.contains(&svg) && written.contains(&png),
        "{written:?}"
    );
    let text = std::fs::read_to_string(&svg).unwrap();
    assert!(text.starts_with("<svg"), "{stem}.svg is no SVG");
    let texts = svg_texts(&text);
    for t in exact {
        assert!(
            texts.iter().any(|s| s == t),
            "{stem}.svg lacks the text {t:?}: {texts:?}"
        );
    }
    for t in partial {
        assert!(
            texts.iter().any(|s| s.contains(t)),
            "{stem}.svg lacks a text with {t:?}: {texts:?}"
        );
    }
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(png_size(&bytes), size, "{stem}.png");
}

/// The states and metrics of the tiny run: 1 s in ticks of 10 ms, the triangle flattening to
/// a line halfway, e(t) decaying to just below zero.
fn tiny_run() -> (Vec<StateMsg>, Vec<MetricsMsg>) {
    let mut states = Vec::new();
    let mut metrics = Vec::new();
    for k in 0..=100u64 {
        let t = k as f64 * 0.01;
        let formation = if k < 50 { "triangle" } else { "line" };
        let agents = (0..3)
            .map(|i| AgentMsg {
                id: i + 1,
                x: vec![
                    i as f64 + 0.1 * t.sin(),
                    t + 0.5 * (i == 2) as u8 as f64 * (1.0 - t),
                ],
                u: vec![0.0, 0.0],
                w: vec![0.0, 0.0],
                coupling: vec![0.0, 0.0],
                phi_min: None,
            })
            .collect();
        states.push(StateMsg {
            tick: k,
            t,
            formation: formation.to_string(),
            coupling: "K3".to_string(),
            agents,
        });
        let e = 2.0 * (-5.0 * t).exp() - 0.01;
        metrics.push(MetricsMsg {
            tick: k,
            t,
            phi: e * e,
            e,
            e_abs: e.abs(),
            min_clearance: Some(1.0),
            min_separation: Some(0.5),
            penetrations: 0,
        });
    }
    (states, metrics)
}

/// The tiny run's one event: `flatten`, taken at tick 49.
fn flatten() -> EventMsg {
    EventMsg {
        tick: 49,
        t: 0.49,
        event: "flatten".to_string(),
        from: "triangle".to_string(),
        to: "line".to_string(),
        cause: "external".to_string(),
        outcome: "taken".to_string(),
        reason: "edge".to_string(),
    }
}

/// Both figures of a planar run with a point and a polygon obstacle and a taken switch.
#[test]
fn plots_a_tiny_run() {
    let model = Model::load(SCENARIO, "tiny.toml").unwrap();
    let (states, metrics) = tiny_run();
    let events = vec![flatten()];
    let dir = scratch("run");
    let written = plot_run(&model, &states, &metrics, &events, &dir).unwrap();
    assert_eq!(written.len(), 4);
    for p in &written {
        assert!(
            std::fs::metadata(p).unwrap().len() > 0,
            "{} is empty",
            p.display()
        );
    }
    let size = trajectories::Trajectories::new(&model, &states, &events).size();
    check(
        &written,
        &dir,
        "trajectories",
        &[
            "x",
            "y",
            "agent 1",
            "agent 2",
            "agent 3",
            "point obstacle",
            "obstacle",
            "formation snapshot",
            "snapshot at a switch",
        ],
        &["tiny: trajectories", "flatten (external), t = 0.49 s"],
        size,
    );
    let size = errors::Errors::new(&model, &metrics, &events, &states).size();
    check(
        &written,
        &dir,
        "errors",
        &[
            "t [s]",
            "e(t)",
            "Φ(t)",
            "taken: external request",
            "flatten · external",
            "e(t)  (40)",
            "Φ(t)  (12)",
        ],
        &["tiny:"],
        size,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The two projections of a 3D run past a box, with a moving point obstacle.
#[test]
fn plots_a_3d_run_with_a_moving_obstacle() {
    let text = SCENARIO
        .replace("dim = 2", "dim = 3")
        .replace("[0.0, 0.0]", "[0.0, 0.0, 0.0]")
        .replace("[1.0, 0.0]", "[1.0, 0.0, 0.0]")
        .replace("[0.5, 1.0]", "[0.5, 1.0, 0.5]")
        .replace("[2.0, 0.0]", "[2.0, 0.0, 0.0]")
        .replace("b = [\"0.0\", \"1.0\"]", "b = [\"0.0\", \"1.0\", \"0.0\"]")
        .replace("position = [2.0, 0.5]", "position = [2.0, 0.5, 0.0]\nvelocity = [0.0, 1.0, 0.0]")
        .replace("[[obstacles]]\nname = \"wall\"\nkind = \"polygon\"\nvertices = [[-2.0, 0.0], [-1.0, 0.0], [-1.0, 1.0], [-2.0, 1.0]]\n", "[[obstacles]]\nname = \"box\"\nkind = \"box\"\nmin = [-2.0, 0.0, -1.0]\nmax = [-1.0, 1.0, 0.0]\n");
    let model = Model::load(&text, "tiny3.toml").unwrap();
    let states: Vec<StateMsg> = (0..=10u64)
        .map(|k| {
            let t = k as f64 * 0.1;
            StateMsg {
                tick: k * 10,
                t,
                formation: "triangle".to_string(),
                coupling: "K3".to_string(),
                agents: (0..3)
                    .map(|i| AgentMsg {
                        id: i + 1,
                        x: vec![i as f64, t, 0.1 * i as f64],
                        ..AgentMsg::default()
                    })
                    .collect(),
            }
        })
        .collect();
    let dir = scratch("run3");
    let written = plot_run(&model, &states, &[], &[], &dir).unwrap();
    let size = trajectories::Trajectories::new(&model, &states, &[]).size();
    check(
        &written,
        &dir,
        "trajectories",
        &["x", "y", "z", "x–y projection", "x–z projection"],
        &["Moving obstacles", "3D run"],
        size,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// γ_T of a 3 × 3 sweep, one point without a finite γ_T.
#[test]
fn plots_a_sweep() {
    let mut points = Vec::new();
    for rho in [0.25, 0.5, 1.0] {
        for delta in [1.0, 2.0, 3.0] {
            points.push((rho, delta, rho * delta * 0.1));
        }
    }
    points.push((2.0, 1.0, f64::NAN));
    let dir = scratch("sweep");
    let written = plot_sweep("tiny-sweep", &points, &dir).unwrap();
    let size = gamma::Gamma::new("tiny-sweep", &points).size();
    check(
        &written,
        &dir,
        "gamma",
        &["δ", "ρ", "γ_T", "ρ = 0.25", "ρ = 1", "δ = 3"],
        &["tiny-sweep", "not drawn"],
        size,
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A run without messages, a state of an unknown formation with a NaN, an empty sweep.
#[test]
fn plots_an_empty_run_and_sweep() {
    let model = Model::load(SCENARIO, "tiny.toml").unwrap();
    let dir = scratch("empty");
    let written = plot_run(&model, &[], &[], &[], &dir).unwrap();
    assert_eq!(written.len(), 4);
    let broken = vec![StateMsg {
        tick: 0,
        t: 0.0,
        formation: "nonexistent".to_string(),
        coupling: String::new(),
        agents: vec![AgentMsg {
            id: 7,
            x: vec![f64::NAN, 0.0],
            ..AgentMsg::default()
        }],
    }];
    plot_run(&model, &broken, &[], &[], &dir).unwrap();
    let written = plot_sweep("empty", &[], &dir).unwrap();
    assert_eq!(written.len(), 2);
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A recording of the tiny scenario and a sweep table, read from their files: the figures of
/// each, and one line naming the file for a table that is no sweep table.
#[test]
fn plots_a_recording_and_a_sweep_table() {
    let dir = scratch("files");
    std::fs::create_dir_all(&dir).unwrap();
    let model = Model::load(SCENARIO, "tiny.toml").unwrap();
    let file = dir.join("tiny.mcap");
    let opts = hmas_format::RecordOptions::default();
    let mut rec = hmas_format::Recorder::create(&file, &model, SCENARIO, opts).unwrap();
    hmas_model::Simulation::new(&model).run(|tick| rec.tick(tick).unwrap());
    rec.finish().unwrap();
    let written = plot_recording(&file, &dir.join("run")).unwrap();
    assert_eq!(written.len(), 4);
    let text = std::fs::read_to_string(dir.join("run/trajectories.svg")).unwrap();
    assert!(svg_texts(&text)
        .iter()
        .any(|t| t.starts_with("tiny: trajectories")));

    let table = dir.join("sweep.json");
    std::fs::write(
        &table,
        r#"[{"rho": 0.5, "delta": 1.0, "gamma": 0.1, "file": null}]"#,
    )
    .unwrap();
    let written = plot_sweep_table(&table, &dir.join("sweep")).unwrap();
    assert_eq!(written.len(), 2);
    let text = std::fs::read_to_string(dir.join("sweep/gamma.svg")).unwrap();
    assert!(svg_texts(&text)
        .iter()
        .any(|t| t.starts_with("sweep: H∞ index")));
    for (content, why) in [
        ("{", "not JSON"),
        (r#"{"rho": 0.5}"#, "expected the array of a sweep table"),
        (
            r#"[{"rho": 0.5, "delta": 1.0}]"#,
            "entry 1 has no number `gamma`",
        ),
    ] {
        std::fs::write(&table, content).unwrap();
        let err = plot_sweep_table(&table, &dir.join("sweep")).unwrap_err();
        assert_eq!(format!("{err}"), format!("{}: {why}", table.display()));
    }
    assert!(plot_recording(&dir.join("missing.mcap"), &dir).is_err());
    std::fs::remove_dir_all(&dir).unwrap();
}

/// Events drawn by cause and outcome (an external request does not look like a guard), the
/// coupling switches named, and a fast fall of Φ explained under it from the states.
#[test]
fn errors_mark_causes_outcomes_couplings_and_explain_a_fast_drop() {
    let model = Model::load(SCENARIO, "tiny.toml").unwrap();
    let (mut states, mut metrics) = tiny_run();
    for s in &mut states[70..] {
        s.coupling = "K4".to_string();
    }
    // Φ falls ten thousandfold at t = 0.5 s.
    for m in &mut metrics {
        m.phi = if m.t < 0.5 { 1.0 } else { 1e-4 };
    }
    let guard = EventMsg {
        tick: 80,
        t: 0.8,
        event: "unflatten".to_string(),
        cause: "guard".to_string(),
        ..flatten()
    };
    let refused = EventMsg {
        tick: 90,
        t: 0.9,
        outcome: "refused".to_string(),
        ..flatten()
    };
    let events = vec![flatten(), guard, refused];
    let dir = scratch("marks");
    let written = plot_run(&model, &states, &metrics, &events, &dir).unwrap();
    let size = errors::Errors::new(&model, &metrics, &events, &states).size();
    check(
        &written,
        &dir,
        "errors",
        &[
            "flatten · external",
            "unflatten · guard",
            "flatten · external, refused",
            "taken: external request",
            "taken: guard",
            "event refused or deferred",
            "coupling switch (matrix named at the foot)",
            "K4",
        ],
        &[
            "Φ falls 10000-fold, from 1.00 at t = 0.45 s to 1.00e-4 at t = 0.5",
            "The largest pair error ‖e_ij‖ goes from",
        ],
        size,
    );
    // The external request's line and the guard's differ in colour and dash.
    let svg = std::fs::read_to_string(dir.join("errors.svg")).unwrap();
    let lines = |colour: &str| {
        svg.lines()
            .filter(|l| l.contains(&format!("stroke=\"{colour}\"")))
            .count()
    };
    assert!(
        lines("#7832AA") > 0 && lines("#E17300") > 0,
        "no purple or orange lines"
    );
    // No fast fall, no note: the tiny run's own Φ decays smoothly.
    let (states, metrics) = tiny_run();
    let dir2 = scratch("plain");
    let written = plot_run(&model, &states, &metrics, &[], &dir2).unwrap();
    let svg = std::fs::read_to_string(dir2.join("errors.svg")).unwrap();
    assert!(!svg.contains("Φ falls"), "a note without a fast drop");
    assert_eq!(written.len(), 4);
    std::fs::remove_dir_all(&dir).unwrap();
    std::fs::remove_dir_all(&dir2).unwrap();
}
