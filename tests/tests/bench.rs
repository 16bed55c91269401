//! `hmas bench` smoke test: a short run proves the command works end to end (the runtime, the
//! floor, both baselines) and prints the JSON object scripts read. Figures are not judged here
//! — they belong to BENCHMARKS.md — only their shape and order.

use hmas_tests::hmas;

fn json(args: &[&str]) -> serde_json::Value {
    let o = hmas(args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("one JSON object on stdout")
}

fn assert_ordered(p: &serde_json::Value) {
    let q = |k: &str| p[k].as_f64().unwrap_or_else(|| panic!("{k} in {p}"));
    assert!(q("p50") > 0.0, "{p}");
    assert!(q("p50") <= q("p90") && q("p90") <= q("p99"), "{p}");
    assert!(q("p99") <= q("p999") && q("p999") <= q("max"), "{p}");
}

#[test]
fn a_short_lockstep_bench_prints_its_json_with_baselines() {
    let v = json(&[
        "bench", "--agents", "4", "--ticks", "2000", "--wait", "block", "--json",
    ]);
    assert_eq!(v["agents"], 4);
    assert_eq!(v["mode"], "lockstep");
    assert_eq!(v["wait"], "block");
    assert_eq!(v["cpus"], "spread");
    // 2000 ticks measured, after the warm-up of 100.
    assert_eq!(v["ticks"], 2000);
    assert_ordered(&v["loop_us"]);
    let b = &v["baselines"];
    assert_ordered(&b["hop_us"]);
    // The baselines are the runtime's tasks over other links and report its figures, over as
    // many ticks (the budget cuts none this short).
    for link in ["threads", "uds"] {
        assert_eq!(b[link]["ticks"], 2000, "{link}: {b}");
        for figure in ["loop_us", "wake_us", "reply_us"] {
            assert_ordered(&b[link][figure]);
        }
    }
    assert!(b["over_hop"].as_f64().unwrap() > 0.0);
    assert!(b["over_threads"].as_f64().unwrap() > 0.0);
}

#[test]
fn a_short_real_time_bench_counts_its_misses() {
    let v = json(&[
        "bench", "--agents", "2", "--ticks", "300", "--mode", "realtime", "--wait", "block",
        "--json",
    ]);
    assert_eq!(v["mode"], "realtime");
    // A missed control makes its tick late; a late tick misses at most every control (or
    // none, when the plant saw them all only after the deadline).
    let (late, missed) = (v["late"].as_u64().unwrap(), v["missed"].as_u64().unwrap());
    assert_eq!(v["agents"], 2, "{v}");
    assert!(missed <= v["agents"].as_u64().unwrap() * late, "{v}");
    assert!(v["misses_per_100k"].as_f64().unwrap() <= 1e5, "{v}");
    assert!(v.get("baselines").is_none(), "{v}");
    // The machine's floor, probed on every CPU for as long as the run (0.3 s).
    let floor = &v["stalls"];
    assert_eq!(floor["seconds"].as_f64(), Some(0.3), "{v}");
    assert_eq!(floor["deadline_us"].as_f64(), Some(500.0), "{v}");
    let cpus = std::thread::available_parallelism().unwrap().get();
    assert_eq!(
        floor["lost_pct"].as_array().map(Vec::len),
        Some(cpus),
        "{v}"
    );
    // The run held against the floor: late ticks per 100 000 ÷ stalls per 100 000 ms, when
    // the probe counted any stall.
    let stalls = floor["per_100k_ms"].as_f64().unwrap();
    if stalls > 0.0 {
        let over = floor["late_over_stalls"].as_f64().unwrap();
        let expected = v["misses_per_100k"].as_f64().unwrap() / stalls;
        assert!((over - expected).abs() <= 1e-9 * expected.max(1.0), "{v}");
    } else {
        assert!(floor["late_over_stalls"].is_null(), "{v}");
    }
    // 1 kHz: 301 ticks take at least 0.3 s, so fewer than ~1000 ticks/s.
    assert!(v["ticks_per_s"].as_f64().unwrap() < 1100.0, "{v}");
}

#[test]
fn a_real_time_bench_table_has_a_cell_for_every_column() {
    let o = hmas(&[
        "bench", "--agents", "2", "--ticks", "300", "--mode", "realtime", "--wait", "block",
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let out = String::from_utf8_lossy(&o.stdout);
    let table: Vec<&str> = out.lines().filter(|l| l.starts_with('|')).collect();
    let cells = |l: &str| l.matches(" |").count();
    assert!(table.len() >= 3, "{out}");
    assert!(table[0].contains("late ÷ stalls"), "{out}");
    for line in &table[1..] {
        assert_eq!(cells(line), cells(table[0]), "{line}\nin\n{out}");
    }
}

#[test]
fn bad_bench_arguments_are_clear_errors() {
    for (args, needle) in [
        (vec!["bench", "--agents", "0"], "agents"),
        (vec!["bench", "--cpus", "7-3"], "7-3"),
        (vec!["bench", "--wait", "busy"], "busy"),
    ] {
        let o = hmas(&args);
        assert!(!o.status.success());
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(needle), "{err}");
    }
}
