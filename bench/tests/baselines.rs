//! Both baselines against the reference simulator: after K ticks their final positions equal
//! `hmas_model::Simulation`'s bit for bit, with every wait strategy, pinned and unpinned — the
//! uds one with real `hmas-uds-agent` processes — and both count their ticks as the runtime's
//! plant does. Short runs (a few hundred ticks), no timing asserts: the machine is shared.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::Duration;

use hmas_bench::{threads, uds, uds_with_agent, unpinned, Baseline, BenchError, Settings};
use hmas_bus::process::{load, Loaded};
use hmas_bus::wait::WaitStrategy;
use hmas_model::{Model, Simulation, Vec3};
use hmas_runtime::plant::End;
use hmas_runtime::stats::WARMUP;
use hmas_runtime::Percentiles;

const WAITS: [WaitStrategy; 4] = [
    WaitStrategy::Block,
    WaitStrategy::SpinThenBlock { spins: 200 },
    WaitStrategy::Yield,
    WaitStrategy::Spin,
];

fn scenario(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../scenarios")
        .join(name)
}

/// `hmas-uds-agent` of this build (cargo builds a package's binaries before its integration
/// tests; run by hand, `cargo build -p hmas-bench --bins` does).
fn agent_bin() -> PathBuf {
    let bin = PathBuf::from(env!("CARGO_BIN_EXE_hmas-uds-agent"));
    assert!(
        bin.is_file(),
        "{} is missing: run `cargo build -p hmas-bench --bins` first",
        bin.display()
    );
    bin
}

/// A scenario file written for one test, removed when dropped.
struct TempScenario(PathBuf);

impl Drop for TempScenario {
    fn drop(&mut self) {
        let _ = std::fs::remove_file(&self.0);
    }
}

/// paper-fig1 with every trigger time and the dwell time divided by 100: all its formation
/// switches (form, transform, a deferred transform, split into two groups on two paths,
/// unite, dismiss) happen within the first 210 ticks.
fn fig1_fast(tag: &str) -> TempScenario {
    let text = std::fs::read_to_string(scenario("paper-fig1.toml")).unwrap();
    let mut out = String::new();
    let mut changed = 0;
    for line in text.lines() {
        let line = if let Some((head, tail)) = line.split_once("at = ") {
            let (num, rest) = tail.split_once(' ').unwrap();
            let at: f64 = num.parse().unwrap();
            changed += 1;
            format!("{head}at = {} {rest}", at / 100.0)
        } else if line.starts_with("dwell = 2.0") {
            changed += 1;
            "dwell = 0.02".to_string()
        } else {
            line.to_string()
        };
        out.push_str(&line);
        out.push('\n');
    }
    assert_eq!(changed, 9, "paper-fig1.toml changed shape");
    let path = std::env::temp_dir().join(format!(
        "hmas-bench-test-{}-{tag}-fig1-fast.toml",
        std::process::id()
    ));
    std::fs::write(&path, out).unwrap();
    TempScenario(path)
}

/// State(k) of the simulator, and how many automaton events it decided before it.
fn sim_state(model: &Model, k: u64) -> (Vec<Vec3>, usize) {
    let mut sim = Simulation::new(model);
    let mut events = 0;
    for _ in 0..k {
        sim.advance(&mut |v| events += v.events.len());
    }
    let mut x = Vec::new();
    sim.advance(&mut |v| {
        assert_eq!(v.k, k);
        x = v.x.to_vec();
    });
    (x, events)
}

fn assert_bits_equal(what: &str, got: &[Vec3], want: &[Vec3]) {
    assert_eq!(got.len(), want.len(), "{what}: agents");
    for (i, (a, b)) in got.iter().zip(want).enumerate() {
        for (c, (p, q)) in a.iter().zip(b.iter()).enumerate() {
            assert_eq!(
                p.to_bits(),
                q.to_bits(),
                "{what}: agent {i} coordinate {c}: {p:e} != {q:e}"
            );
        }
    }
}

/// Busy-polling N + 1 threads or processes on fewer cores costs a scheduler slice per
/// tick (milliseconds, measured: ~12 ms at N = 4 on 2 vCPUs), so spin runs are kept short.
fn spin_ticks(wait: WaitStrategy, ticks: u64) -> u64 {
    if wait == WaitStrategy::Spin {
        ticks.min(40)
    } else {
        ticks
    }
}

fn settings(ticks: u64, wait: WaitStrategy) -> Settings {
    Settings {
        ticks,
        wait,
        timeout: Duration::from_secs(20),
    }
}

/// Percentiles in order, and positive when anything was measured.
fn assert_ordered(what: &str, p: &Percentiles, measured: u64) {
    assert!(p.p50 <= p.p90 && p.p90 <= p.p99, "{what}: {p:?}");
    assert!(p.p99 <= p.p999 && p.p999 <= p.max, "{what}: {p:?}");
    assert_eq!(p.p50 > 0.0, measured > 0, "{what}: {p:?}");
}

/// A run to State(`ticks`) of `model`: the simulator's state, and the runtime's count of
/// loops (the horizon's too) and of measured ones (after the warm-up).
fn check(what: &str, b: &Baseline, model: &Model, ticks: u64) {
    let (want, _) = sim_state(model, ticks);
    let s = &b.stats;
    assert_eq!(b.end, End::Horizon, "{what}");
    assert_eq!(s.ticks, ticks + 1, "{what}: loops");
    assert_eq!(s.measured, (ticks + 1).saturating_sub(WARMUP), "{what}");
    assert_eq!((s.missed, s.late, s.rejected), (0, 0, 0), "{what}");
    assert!(s.seconds > 0.0, "{what}");
    assert_ordered(what, &s.loop_us, s.measured);
    if b.per_control {
        assert_ordered(what, &s.wake_us, s.measured);
        assert_ordered(what, &s.reply_us, s.measured);
    } else {
        assert_eq!((s.wake_us, s.reply_us), Default::default(), "{what}");
    }
    assert_bits_equal(what, &b.final_x, &want);
}

/// The shipped fig3 (coupling J¹ throughout these ticks) and fig1 sped up (every formation
/// switch): the ticks to run, the loaded scenario and its file.
fn cases(tag: &str) -> (Vec<(u64, Loaded, PathBuf)>, TempScenario) {
    let fast = fig1_fast(tag);
    let fig3 = scenario("paper-fig3.toml");
    let cases = vec![
        (300, load(&fig3).unwrap(), fig3),
        (230, load(&fast.0).unwrap(), fast.0.clone()),
    ];
    let (_, events) = sim_state(&cases[1].1.model, 230);
    assert!(
        events >= 8,
        "the sped-up fig1 should switch formations: {events} events"
    );
    (cases, fast)
}

#[test]
fn threads_equal_the_simulator_with_every_wait_strategy() {
    let (cases, _keep) = cases("threads");
    for (ticks, loaded, path) in &cases {
        for wait in WAITS {
            let ticks = spin_ticks(wait, *ticks);
            let what = format!("threads {} {wait}", path.display());
            let b = threads(&loaded.model, &settings(ticks, wait), &unpinned)
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            assert!(
                b.per_control,
                "{what}: the runtime's tasks time every control"
            );
            check(&what, &b, &loaded.model, ticks);
        }
    }
}

#[test]
fn uds_equals_the_simulator_with_every_wait_strategy() {
    let bin = agent_bin();
    let (cases, _keep) = cases("uds");
    for (ticks, loaded, path) in &cases {
        for wait in WAITS {
            let ticks = spin_ticks(wait, *ticks);
            let what = format!("uds {} {wait}", path.display());
            let b = uds_with_agent(&bin, path, loaded, &settings(ticks, wait), &unpinned)
                .unwrap_or_else(|e| panic!("{what}: {e}"));
            check(&what, &b, &loaded.model, ticks);
        }
    }
}

#[test]
fn pinned_runs_equal_the_simulator_and_bad_placements_are_named() {
    let bin = agent_bin();
    let path = scenario("paper-fig3.toml");
    let loaded = load(&path).unwrap();
    let s = settings(120, WaitStrategy::Block);
    let cpu0 = |_: &str| Some(vec![0]);
    let b = threads(&loaded.model, &s, &cpu0).unwrap();
    check("threads on CPU 0", &b, &loaded.model, 120);
    let b = uds_with_agent(&bin, &path, &loaded, &s, &cpu0).unwrap();
    check("uds on CPU 0", &b, &loaded.model, 120);

    // A CPU the kernel refuses (beyond this machine's, within what a CPU set holds): the
    // cause, not the stop it made the other roles see.
    let absent = |role: &str| (role == "agent-1").then(|| vec![1000]);
    for e in [
        threads(&loaded.model, &s, &absent).unwrap_err(),
        uds_with_agent(&bin, &path, &loaded, &s, &absent).unwrap_err(),
    ] {
        assert!(matches!(e, BenchError::Pin { .. }), "{e}");
        let e = e.to_string();
        assert!(e.contains("cannot pin agent-1 to CPUs [1000]"), "{e}");
    }
    let far = |role: &str| (role == "agent-2").then(|| vec![1 << 20]);
    let empty = |role: &str| (role == "plant").then(Vec::new);
    for e in [
        threads(&loaded.model, &s, &far).unwrap_err(),
        uds_with_agent(&bin, &path, &loaded, &s, &far).unwrap_err(),
    ] {
        let e = e.to_string();
        assert!(e.contains("agent-2") && e.contains("1048576"), "{e}");
    }
    for e in [
        threads(&loaded.model, &s, &empty).unwrap_err(),
        uds_with_agent(&bin, &path, &loaded, &s, &empty).unwrap_err(),
    ] {
        let e = e.to_string();
        assert!(e.contains("plant") && e.contains("empty"), "{e}");
    }
    // The coordinator is a role of its own over threads; over uds it is the plant's step.
    let coordinator = |role: &str| (role == "coordinator").then(|| vec![1000]);
    let e = threads(&loaded.model, &s, &coordinator).unwrap_err();
    assert!(
        e.to_string()
            .contains("cannot pin coordinator to CPUs [1000]"),
        "{e}"
    );
    let b = uds_with_agent(&bin, &path, &loaded, &s, &coordinator).unwrap();
    check(
        "uds, the coordinator placed nowhere",
        &b,
        &loaded.model,
        120,
    );
}

#[test]
fn short_runs_and_the_horizon() {
    let bin = agent_bin();
    let path = scenario("paper-fig3.toml");
    let loaded = load(&path).unwrap();
    let model = &loaded.model;
    // No tick: State(0) alone; the warm-up longer than the run: no sample.
    for ticks in [0, 5] {
        let s = settings(ticks, WaitStrategy::Block);
        check(
            "threads",
            &threads(model, &s, &unpinned).unwrap(),
            model,
            ticks,
        );
        let b = uds_with_agent(&bin, &path, &loaded, &s, &unpinned).unwrap();
        check("uds", &b, model, ticks);
    }
    // `uds` finds the agent binary itself (here: target/<profile>/, beside deps/).
    agent_bin();
    let s = settings(130, WaitStrategy::Yield);
    check(
        "uds()",
        &uds(&path, &loaded, &s, &unpinned).unwrap(),
        model,
        130,
    );
    // `ticks` beyond the horizon stops at the horizon.
    let mut short = load(&path).unwrap();
    short.model.ticks = 140;
    let s = settings(1000, WaitStrategy::Block);
    let b = threads(&short.model, &s, &unpinned).unwrap();
    check("threads to the horizon", &b, &short.model, 140);
    let b = uds_with_agent(&bin, &path, &short, &s, &unpinned).unwrap();
    check("uds to the horizon", &b, &short.model, 140);
}

#[test]
fn uds_errors_say_what_is_wrong() {
    let bin = agent_bin();
    let fig3 = scenario("paper-fig3.toml");
    let loaded = load(&fig3).unwrap();
    let s = settings(10, WaitStrategy::Block);
    // Agents that load another scenario (also four agents) are refused by its hash.
    let e = uds_with_agent(&bin, &scenario("paper-fig1.toml"), &loaded, &s, &unpinned)
        .unwrap_err()
        .to_string();
    assert!(e.contains("another scenario"), "{e}");
    // Agents that cannot load theirs exit before they connect: their stderr is in the error.
    let broken = TempScenario(std::env::temp_dir().join(format!(
        "hmas-bench-test-{}-broken.toml",
        std::process::id()
    )));
    std::fs::write(&broken.0, "name = \"broken\"\nbogus = 1\n").unwrap();
    let e = uds_with_agent(&bin, &broken.0, &loaded, &s, &unpinned)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("exited early") && e.contains("broken.toml"),
        "{e}"
    );
    let missing = bin.with_file_name("no-such-agent");
    let e = uds_with_agent(&missing, &fig3, &loaded, &s, &unpinned)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("no-such-agent") && e.contains("cargo build"),
        "{e}"
    );
    let e = uds_with_agent(&bin, Path::new("/nonexistent.toml"), &loaded, &s, &unpinned)
        .unwrap_err()
        .to_string();
    assert!(e.contains("/nonexistent.toml"), "{e}");
}

#[test]
fn the_agent_binary_names_its_bad_arguments() {
    let bin = agent_bin();
    let fig3 = scenario("paper-fig3.toml");
    let fig3 = fig3.to_str().unwrap();
    for (args, names, code) in [
        (
            vec!["--socket", "/x", "--scenario", fig3, "--index", "x"],
            "--index `x`",
            2,
        ),
        (
            vec!["--socket", "/x", "--scenario", fig3],
            "--index I is missing",
            2,
        ),
        (vec!["--bogus"], "unknown argument `--bogus`", 2),
        (
            vec!["--socket", "/x", "--scenario", fig3, "--index", "9"],
            "--index 9",
            1,
        ),
        (
            vec![
                "--socket",
                "/nonexistent.sock",
                "--scenario",
                fig3,
                "--index",
                "0",
            ],
            "--socket /nonexistent.sock",
            1,
        ),
        (
            vec![
                "--socket",
                "/x",
                "--scenario",
                "/nonexistent.toml",
                "--index",
                "0",
            ],
            "/nonexistent.toml",
            1,
        ),
    ] {
        let out = Command::new(&bin).args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(names), "{args:?}: {err}");
    }
    let out = Command::new(&bin).arg("--help").output().unwrap();
    assert!(out.status.success());
    assert!(String::from_utf8_lossy(&out.stdout).contains("--socket PATH"));
}
