//! The threads baseline against the reference simulator: after K ticks its final positions
//! equal `hmas_model::Simulation`'s bit for bit, with every wait strategy, pinned and
//! unpinned, and it counts its ticks as the runtime's plant does. (The Unix-socket baseline is
//! `hmas run --link uds`: the links' conformance test and the process tests hold it.) Short
//! runs (a few hundred ticks), no timing asserts: the machine is shared.

use std::path::{Path, PathBuf};
use std::time::Duration;

use hmas_bench::{threads, unpinned, Baseline, BenchError, Settings};
use hmas_model::{Model, Simulation, Vec3};
use hmas_plumbing::{load, Loaded};
use hmas_runtime::plant::End;
use hmas_runtime::stats::WARMUP;
use hmas_runtime::wait::WaitStrategy;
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
    assert_ordered(what, &s.wake_us, s.measured);
    assert_ordered(what, &s.reply_us, s.measured);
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
            check(&what, &b, &loaded.model, ticks);
        }
    }
}

#[test]
fn pinned_runs_equal_the_simulator_and_bad_placements_are_named() {
    let path = scenario("paper-fig3.toml");
    let loaded = load(&path).unwrap();
    let s = settings(120, WaitStrategy::Block);
    let cpu0 = |_: &str| Some(vec![0]);
    let b = threads(&loaded.model, &s, &cpu0).unwrap();
    check("threads on CPU 0", &b, &loaded.model, 120);

    // A CPU the kernel refuses (beyond this machine's, within what a CPU set holds): the
    // cause, not the stop it made the other roles see.
    let absent = |role: &str| (role == "agent-1").then(|| vec![1000]);
    let e = threads(&loaded.model, &s, &absent).unwrap_err();
    assert!(matches!(e, BenchError::Pin { .. }), "{e}");
    assert!(
        e.to_string().contains("cannot pin agent-1 to CPUs [1000]"),
        "{e}"
    );
    let far = |role: &str| (role == "agent-2").then(|| vec![1 << 20]);
    let e = threads(&loaded.model, &s, &far).unwrap_err().to_string();
    assert!(e.contains("agent-2") && e.contains("1048576"), "{e}");
    let empty = |role: &str| (role == "plant").then(Vec::new);
    let e = threads(&loaded.model, &s, &empty).unwrap_err().to_string();
    assert!(e.contains("plant") && e.contains("empty"), "{e}");
    // The coordinator is a role of its own.
    let coordinator = |role: &str| (role == "coordinator").then(|| vec![1000]);
    let e = threads(&loaded.model, &s, &coordinator).unwrap_err();
    assert!(
        e.to_string()
            .contains("cannot pin coordinator to CPUs [1000]"),
        "{e}"
    );
}

#[test]
fn short_runs_and_the_horizon() {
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
    }
    // `ticks` beyond the horizon stops at the horizon.
    let mut short = load(&path).unwrap();
    short.model.ticks = 140;
    let s = settings(1000, WaitStrategy::Block);
    let b = threads(&short.model, &s, &unpinned).unwrap();
    check("threads to the horizon", &b, &short.model, 140);
}
