//! The `hmas` command as a user meets it: `sim`, `sim --json`, a sweep, `check`, and errors
//! that exit non-zero with one clear message and never a panic.

use hmas_tests::{hmas, scenario};
use serde_json::Value;
use std::io::Write;

fn stdout(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &std::process::Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn sim_json_has_the_documented_keys_and_matches_the_library() {
    let path = scenario("paper-fig3.toml");
    let out = hmas(&["sim", path.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_str(&stdout(&out)).expect("one JSON object");
    for key in [
        "ticks",
        "t_end",
        "final_positions",
        "gamma",
        "gamma_infinite",
        "min_clearance",
        "min_separation",
        "penetrations",
        "phi_bar",
        "events",
    ] {
        assert!(v.get(key).is_some(), "missing key {key}");
    }
    assert_eq!(v["ticks"], 30000);
    assert!(v["gamma"].is_f64() && v["gamma_infinite"] == false, "{v}");
    let model = hmas_model::Model::load(&std::fs::read_to_string(&path).unwrap(), "fig3").unwrap();
    let lib = hmas_model::Simulation::new(&model).run(|_| {});
    let fp = v["final_positions"].as_array().unwrap();
    assert_eq!(fp.len(), 4);
    for (i, p) in fp.iter().enumerate() {
        for (c, x) in p.as_array().unwrap().iter().enumerate() {
            assert_eq!(
                x.as_f64().unwrap().to_bits(),
                lib.final_positions[i][c].to_bits(),
                "agent {i} axis {c}"
            );
        }
    }
    assert_eq!(v["gamma"].as_f64().unwrap(), lib.gamma);
}

#[test]
fn sim_prints_a_readable_summary() {
    let out = hmas(&["sim", scenario("paper-fig3.toml").to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = stdout(&out);
    for needle in [
        "30000 ticks",
        "agent 4:",
        "gamma_T",
        "min clearance",
        "penetrations   = 0",
        "phi_bar",
    ] {
        assert!(s.contains(needle), "missing {needle:?} in\n{s}");
    }
}

#[test]
fn check_reports_constraint_bound_lmi_and_certificate() {
    let out = hmas(&["check", scenario("paper-fig3.toml").to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = stdout(&out);
    assert!(s.contains("constraint (5): holds"), "{s}");
    assert!(s.contains("largest stable dt = 2.72"), "{s}");
    assert!(
        s.contains("LMI (14): does not hold — largest eigenvalue"),
        "{s}"
    );
    assert!(s.contains("certificate: none"), "{s}");
}

fn temp_file(name: &str, text: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let p = dir.join(name);
    std::fs::File::create(&p)
        .unwrap()
        .write_all(text.as_bytes())
        .unwrap();
    p
}

#[test]
fn errors_exit_nonzero_with_one_message_naming_the_file_and_field() {
    let base = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let bad = temp_file("bad-dt.toml", &base.replace("dt = 0.001", "dt = -1.0"));
    let out = hmas(&["sim", bad.to_str().unwrap()]);
    assert!(!out.status.success());
    let e = stderr(&out);
    assert_eq!(e.lines().count(), 1, "one line: {e}");
    assert!(
        e.contains("bad-dt.toml") && e.contains("field `dt` = -1") && e.contains("greater than 0"),
        "{e}"
    );
    assert!(!e.contains("panicked"));
}

#[test]
fn missing_and_garbage_files_are_clear_errors_not_panics() {
    let out = hmas(&["sim", "/nonexistent/scenario.toml"]);
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("cannot read scenario file /nonexistent/scenario.toml"),
        "{}",
        stderr(&out)
    );
    let garbage = temp_file("garbage.toml", "\u{1}[[[ not toml");
    for cmd in ["sim", "check"] {
        let out = hmas(&[cmd, garbage.to_str().unwrap()]);
        assert!(!out.status.success());
        assert!(
            stderr(&out).contains("garbage.toml") && !stderr(&out).contains("panicked"),
            "{}",
            stderr(&out)
        );
    }
}

#[test]
fn a_sweep_prints_the_gamma_table() {
    let base = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let short = base.replace("duration = 30.0", "duration = 2.0");
    temp_file("short-fig3.toml", &short);
    let sweep = temp_file(
        "sweep.toml",
        "[sweep]\nbase = \"short-fig3.toml\"\nrho = [0.1, 0.5]\ndelta = [1.0, 3.0, 5.0]\n",
    );
    let out = hmas(&["sim", sweep.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    let points = v.as_array().unwrap();
    assert_eq!(points.len(), 6);
    assert_eq!(
        (points[5]["rho"].as_f64(), points[5]["delta"].as_f64()),
        (Some(0.5), Some(5.0))
    );
    assert!(points
        .iter()
        .all(|p| p["gamma"].as_f64().is_some_and(|g| g > 0.0)));
    let text = hmas(&["sim", sweep.to_str().unwrap()]);
    assert!(
        stdout(&text).contains("γ_T of paper-fig3 over ρ (rows) × δ (columns)"),
        "{}",
        stdout(&text)
    );
}

/// paper-fig1 starts dismissed (every initial error zero, no obstacle energy) and then forms:
/// ∫Φ dt > 0 over a denominator of 0, so γ_T = ∞ (docs/model.md). JSON writes ∞ as `null`, as
/// it writes a clearance with no obstacle; `gamma_infinite` tells the two apart.
#[test]
fn an_infinite_gamma_is_told_apart_from_an_undefined_figure() {
    let path = scenario("paper-fig1.toml");
    let out = hmas(&["sim", path.to_str().unwrap(), "--json"]);
    assert!(out.status.success(), "{}", stderr(&out));
    let v: Value = serde_json::from_str(&stdout(&out)).unwrap();
    assert!(v["gamma"].is_null() && v["gamma_infinite"] == true, "{v}");
    assert!(v["min_clearance"].is_null(), "no obstacle: {v}");
}

/// With γ_T = ∞ the last block of (14) is infinite, but its middle block, which γ does not
/// enter, is finite: `hmas check` evaluates it and says (14) holds for no γ, never that −∞ ≥ 0.
/// The figure is held to the middle block's largest eigenvalue worked out here from docs/model.md
/// alone: its trace is −π − χ = −φ̄ and its determinant −J²/4, so λ_max = −φ̄/2 + √(φ̄² + J²)/2,
/// at the φ̄ `hmas check` prints and the J of the pair it names (paper-fig1's J² is 0.3 off the
/// diagonal).
#[test]
fn check_concludes_on_lmi_14_whatever_gamma_is() {
    let out = hmas(&["check", scenario("paper-fig1.toml").to_str().unwrap()]);
    assert!(out.status.success(), "{}", stderr(&out));
    let s = stdout(&out);
    assert!(
        !s.contains("-inf") && !s.contains("nothing to conclude"),
        "{s}"
    );
    let line = s.lines().find(|l| l.starts_with("LMI (14)")).unwrap();
    assert!(
        line.starts_with("LMI (14): does not hold for any γ"),
        "{line}"
    );
    assert!(line.contains("determinant −J_ij²/4"), "{line}");
    let number = |after: &str, l: &str| -> f64 {
        let rest = &l[l.find(after).unwrap() + after.len()..];
        let word = rest.split([',', ' ']).next().unwrap();
        word.parse().unwrap_or_else(|e| panic!("{word}: {e}"))
    };
    let measured = s.lines().find(|l| l.starts_with("measured")).unwrap();
    let (phi_bar, j) = (number("φ̄ = ", measured), 0.3);
    let said = number("largest eigenvalue ", line);
    let mid = -phi_bar / 2.0 + (phi_bar * phi_bar + j * j).sqrt() / 2.0;
    assert!(
        said > 0.0 && ((said - mid) / mid).abs() < 1e-5,
        "{said} against {mid}"
    );
}
