//! Hostile scenario files against `hmas check` and `hmas sim` (the real binary): the shipped
//! scenarios with one value replaced by an extreme or a wrong type (0, −1, ±1e308, NaN, ∞,
//! 1e−300, 2⁶², text, booleans, empty and long arrays, tables), a key removed or an unknown
//! one added, or the text cut, doubled or given a stray (non-UTF-8) byte. Each command either
//! succeeds or exits 1 with one line that names the file — never a signal, a panic or a hang
//! (each gets 60 s) — and the two agree on whether the file is valid. Bounded here
//! (`HMAS_SCENARIO_CASES`, default 40); the longer run is in RELIABILITY.md.

use hmas_tests::{hmas_bin, root, Rng};
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Values a field may be given in place of its own.
fn hostile(r: &mut Rng) -> toml::Value {
    use toml::Value::*;
    let all = [
        Integer(0),
        Integer(-1),
        Integer(1 << 62),
        Float(0.0),
        Float(-1.0),
        Float(1e308),
        Float(-1e308),
        Float(f64::NAN),
        Float(f64::INFINITY),
        Float(1e-300),
        Float(0.5),
        String("text".into()),
        String(std::string::String::new()),
        Boolean(true),
        Array(vec![]),
        Array((0..7).map(|i| Float(i as f64)).collect()),
        Table(toml::Table::new()),
    ];
    all[r.below(all.len())].clone()
}

/// The paths to every leaf of `v`.
fn leaves(v: &toml::Value, at: Vec<String>, out: &mut Vec<Vec<String>>) {
    match v {
        toml::Value::Table(t) => {
            for (k, v) in t {
                let mut p = at.clone();
                p.push(k.clone());
                leaves(v, p, out);
            }
        }
        toml::Value::Array(a) if !a.is_empty() => {
            for (i, v) in a.iter().enumerate() {
                let mut p = at.clone();
                p.push(i.to_string());
                leaves(v, p, out);
            }
        }
        _ => out.push(at),
    }
}

/// The value at `path` in `v`.
fn at<'a>(v: &'a mut toml::Value, path: &[String]) -> Option<&'a mut toml::Value> {
    path.iter().try_fold(v, |v, k| match v {
        toml::Value::Table(t) => t.get_mut(k),
        toml::Value::Array(a) => a.get_mut(k.parse::<usize>().ok()?),
        _ => None,
    })
}

/// One hostile variant of the scenario text `text`.
fn mutate(text: &str, r: &mut Rng) -> Vec<u8> {
    let mut doc: toml::Value = toml::from_str(text).expect("a shipped scenario parses");
    let mut paths = Vec::new();
    leaves(&doc, Vec::new(), &mut paths);
    let path = paths[r.below(paths.len())].clone();
    match r.below(6) {
        0..=2 => {
            if let Some(v) = at(&mut doc, &path) {
                *v = hostile(r);
            }
        }
        3 => {
            let (key, parent) = path.split_last().expect("a leaf has a key");
            if let Some(toml::Value::Table(t)) = at(&mut doc, parent) {
                t.remove(key);
            }
        }
        4 => {
            if let Some(toml::Value::Table(t)) = at(&mut doc, &path[..path.len() - 1]) {
                t.insert("unknown_field".into(), hostile(r));
            }
        }
        _ => {
            let b = text.as_bytes();
            let cut = r.below(b.len());
            return match r.below(3) {
                0 => b[..cut].to_vec(),
                1 => [&b[..cut], b].concat(),
                _ => [&b[..cut], &[0xff][..], &b[cut..]].concat(),
            };
        }
    }
    toml::to_string(&doc).map_or_else(|_| text.as_bytes().to_vec(), String::into_bytes)
}

/// Runs `hmas ARGS…` with a deadline; the exit code (None: a signal) and stderr.
fn run(args: &[&str]) -> (Option<i32>, String) {
    let mut child = Command::new(hmas_bin())
        .args(args)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        if let Some(status) = child.try_wait().unwrap() {
            let mut err = String::new();
            std::io::Read::read_to_string(child.stderr.as_mut().unwrap(), &mut err).unwrap();
            return (status.code(), err);
        }
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            panic!("hmas {args:?} hung for 60 s");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// The failure of one command on `file`, if it misbehaved.
fn misbehaves(code: Option<i32>, err: &str, file: &str) -> Option<String> {
    let lines: Vec<&str> = err
        .lines()
        .filter(|l| !l.starts_with("hmas: warning"))
        .collect();
    let fine = match code {
        Some(0) => !err.contains("panicked"),
        Some(1) => lines.len() == 1 && lines[0].starts_with("hmas: error: ") && err.contains(file),
        _ => false,
    };
    (!fine).then(|| format!("exit {code:?}: {err}"))
}

#[test]
fn hostile_scenarios_give_one_error_line_and_check_agrees_with_sim() {
    let n: usize = std::env::var("HMAS_SCENARIO_CASES")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(40);
    let dir = std::env::temp_dir().join(format!("hmas-scenario-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let shipped: Vec<String> = [
        "paper-fig3.toml",
        "paper-fig1.toml",
        "paper-fig8.toml",
        "octahedron-box.toml",
    ]
    .iter()
    .map(|f| std::fs::read_to_string(root().join("scenarios").join(f)).unwrap())
    .collect();
    let mut r = Rng(0x2545_f491_4f6c_dd1d);
    let mut failures = Vec::new();
    for case in 0..n {
        let text = &shipped[case % shipped.len()];
        let bytes = mutate(text, &mut r);
        let file = dir.join(format!("case-{case}.toml"));
        std::fs::write(&file, &bytes).unwrap();
        let f = file.to_str().unwrap();
        // Short runs: the limit refuses long ones the same way for both commands.
        let (check, check_err) = run(&["--max-ticks", "40000", "check", f]);
        let (sim, sim_err) = run(&["--max-ticks", "40000", "sim", f]);
        for (what, code, err) in [("check", check, &check_err), ("sim", sim, &sim_err)] {
            if let Some(why) = misbehaves(code, err, f) {
                failures.push(format!("case {case} {what}: {why}"));
            }
        }
        if (check == Some(0)) != (sim == Some(0)) {
            failures.push(format!(
                "case {case}: check exit {check:?} but sim exit {sim:?}\ncheck: {check_err}\nsim: {sim_err}"
            ));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
    assert!(failures.is_empty(), "{}", failures.join("\n---\n"));
}

#[test]
fn a_broken_pipe_ends_the_output_quietly() {
    let fig3 = root().join("scenarios/paper-fig3.toml");
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "{} check {} | head -1",
            hmas_bin().display(),
            fig3.display()
        ))
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        !err.contains("panicked") && !err.contains("Broken pipe"),
        "{err}"
    );
    assert!(Path::new(&fig3).exists());
    assert_eq!(String::from_utf8_lossy(&out.stdout).lines().count(), 1);
}
