//! Recordings through the real `hmas` binary: identical bytes from identical runs,
//! decimation, sweeps, and clear errors (never panics) on broken input to every reader.

use hmas_tests::{hmas, scenario};
use std::path::PathBuf;

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-rec-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn sim_out(scenario_name: &str, out: &std::path::Path, extra: &[&str]) {
    let mut args = vec!["sim", scenario_name, "--out", out.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = hmas(&args);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

#[test]
fn two_runs_of_one_scenario_write_identical_bytes() {
    let dir = temp_dir("determinism");
    let fig8 = scenario("paper-fig8.toml");
    let (a, b) = (dir.join("a.mcap"), dir.join("b.mcap"));
    sim_out(fig8.to_str().unwrap(), &a, &[]);
    sim_out(fig8.to_str().unwrap(), &b, &[]);
    let (a, b) = (std::fs::read(a).unwrap(), std::fs::read(b).unwrap());
    assert!(a.len() > 100_000);
    assert!(a == b, "the two recordings differ");
}

fn channel_count(info: &str, topic: &str) -> u64 {
    let line = info
        .lines()
        .find(|l| l.trim_start().starts_with(topic))
        .unwrap_or_else(|| panic!("{topic} in {info}"));
    line.split_whitespace().nth(1).unwrap().parse().unwrap()
}

#[test]
fn record_every_decimates_state_but_never_metrics_or_events() {
    let dir = temp_dir("decimate");
    let fig1 = scenario("paper-fig1.toml");
    let (full, tenth) = (dir.join("full.mcap"), dir.join("tenth.mcap"));
    sim_out(fig1.to_str().unwrap(), &full, &[]);
    sim_out(fig1.to_str().unwrap(), &tenth, &["--record-every", "10"]);
    let info = |p: &PathBuf| {
        String::from_utf8_lossy(&hmas(&["replay", "info", p.to_str().unwrap()]).stdout).into_owned()
    };
    let (i_full, i_tenth) = (info(&full), info(&tenth));
    assert_eq!(channel_count(&i_full, "/hmas/state"), 24_001);
    assert_eq!(channel_count(&i_tenth, "/hmas/state"), 2_401);
    assert_eq!(channel_count(&i_tenth, "/hmas/metrics"), 24_001);
    assert_eq!(
        channel_count(&i_tenth, "/hmas/events"),
        channel_count(&i_full, "/hmas/events")
    );
    assert_eq!(channel_count(&i_full, "/hmas/events"), 9);
    assert!(
        i_full.contains("events taken: form at tick 1000"),
        "{i_full}"
    );
    let v = hmas(&["replay", "verify", tenth.to_str().unwrap()]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    let said = String::from_utf8_lossy(&v.stdout);
    assert!(said.contains("/hmas/state 2401"), "{said}");
    assert!(said.contains("/hmas/metrics 24001"), "{said}");
}

#[test]
fn a_sweep_writes_one_recording_per_point_and_the_table() {
    let dir = temp_dir("sweep");
    let base = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    std::fs::write(
        dir.join("short.toml"),
        base.replace("duration = 30.0", "duration = 1.0"),
    )
    .unwrap();
    std::fs::write(
        dir.join("sweep.toml"),
        "[sweep]\nbase = \"short.toml\"\nrho = [0.2, 0.4]\ndelta = [2.0]\n",
    )
    .unwrap();
    let out = dir.join("out");
    let o = hmas(&[
        "sim",
        dir.join("sweep.toml").to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let table: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("sweep.json")).unwrap()).unwrap();
    assert_eq!(table.as_array().unwrap().len(), 2);
    for point in table.as_array().unwrap() {
        let file = point["file"].as_str().unwrap();
        let v = hmas(&["replay", "verify", file]);
        assert!(
            v.status.success(),
            "{file}: {}",
            String::from_utf8_lossy(&v.stderr)
        );
    }
    assert!(out.join("paper-fig3-rho0.4-delta2.mcap").exists());
}

#[test]
fn broken_inputs_give_clear_errors_in_every_reader() {
    let dir = temp_dir("broken");
    let good = dir.join("good.mcap");
    sim_out(scenario("paper-fig8.toml").to_str().unwrap(), &good, &[]);
    let bytes = std::fs::read(&good).unwrap();
    let empty = dir.join("empty.mcap");
    std::fs::write(&empty, b"").unwrap();
    let text = dir.join("text.mcap");
    std::fs::write(&text, b"this is not an mcap file at all").unwrap();
    let truncated = dir.join("truncated.mcap");
    std::fs::write(&truncated, &bytes[..bytes.len() / 2]).unwrap();
    let corrupted = dir.join("corrupted.mcap");
    let mut c = bytes.clone();
    // 32 KiB in the middle: larger than any message index, so it hits a chunk.
    for b in &mut c[bytes.len() / 3..bytes.len() / 3 + 32_768] {
        *b ^= 0x5a;
    }
    std::fs::write(&corrupted, &c).unwrap();
    // A good file with something after it: garbage, or the file itself again.
    let appended = dir.join("appended.mcap");
    std::fs::write(&appended, [&bytes[..], b"garbage\n"].concat()).unwrap();
    let doubled = dir.join("doubled.mcap");
    std::fs::write(&doubled, [&bytes[..], &bytes[..]].concat()).unwrap();
    let cases = [
        (&empty, "empty"),
        (&text, "not an MCAP file"),
        (&truncated, "truncated"),
        (&corrupted, "damaged"),
        (&appended, "damaged"),
        (&doubled, "damaged"),
    ];
    let out_dir = dir.join("out");
    for (file, why) in cases {
        let f = file.to_str().unwrap();
        // `info` reads the summary only, so damage in the middle of the data is not its to see.
        let info = if file == &corrupted {
            vec![]
        } else {
            vec![vec!["replay", "info", f]]
        };
        for args in info.into_iter().chain([
            vec!["replay", "verify", f],
            vec![
                "replay",
                "export",
                "--csv",
                f,
                "-o",
                out_dir.to_str().unwrap(),
            ],
            vec!["replay", "plot", f, "-o", out_dir.to_str().unwrap()],
            vec!["replay", "cat", f],
            vec!["replay", "play", f, "--rate", "max"],
        ]) {
            let o = hmas(&args);
            let err = String::from_utf8_lossy(&o.stderr);
            assert!(!o.status.success(), "{args:?} should fail");
            assert!(!err.contains("panicked"), "{args:?}: {err}");
            assert!(err.contains(f), "{args:?} names the file: {err}");
            if file != &corrupted {
                assert!(err.contains(why), "{args:?}: expected {why:?} in {err}");
            }
            // `info` reads from the end: the doubled file's last summary points into its first
            // copy, which it calls damaged; every other reader reads from the start.
            let from_the_end = args[1] == "info" && file == &doubled;
            if (file == &appended || file == &doubled) && !from_the_end {
                assert!(err.contains("follow its closing magic"), "{args:?}: {err}");
            }
        }
    }
    for (file, why) in [(&empty, "the file is empty"), (&text, "not an MCAP file")] {
        let fixed = dir.join("x.mcap");
        let o = hmas(&[
            "recover",
            file.to_str().unwrap(),
            "-o",
            fixed.to_str().unwrap(),
        ]);
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && err.contains(why), "{err}");
        assert!(err.contains("nothing to recover"), "{err}");
    }
}

/// A real-time recording of paper-fig3's first 300 ticks written as `hmas run` writes one,
/// with ticks 100 to 149 left out, and, if `dropped`, the recorder's event that says so on
/// tick 150.
fn real_time_with_a_gap(out: &std::path::Path, dropped: bool) {
    use hmas_model::automaton::{Cause, EventRecord, Outcome};
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let text = text.replace("duration = 30.0", "duration = 0.3");
    let model = hmas_model::Model::load(&text, "fig3").unwrap();
    let opts = hmas_format::RecordOptions {
        run: Some(hmas_runtime::LoopMode::Realtime),
        ..Default::default()
    };
    let mut rec = hmas_format::Recorder::create(out, &model, &text, opts).unwrap();
    let drop = EventRecord {
        tick: 150,
        t: model.time(150),
        event: hmas_format::DROPPED.into(),
        from: "square".into(),
        to: String::new(),
        cause: Cause::Fault,
        outcome: Outcome::Noted,
        reason: hmas_format::dropped_reason(100, 149, "its buffer overflowed"),
    };
    hmas_model::Simulation::new(&model).run(|v| {
        if (100..150).contains(&v.k) {
            return;
        }
        let mut events = v.events.to_vec();
        if v.k == 150 && dropped {
            events.push(drop.clone());
        }
        let v = hmas_model::sim::TickView {
            events: &events,
            ..*v
        };
        rec.tick(&v).unwrap();
    });
    rec.finish().unwrap();
}

/// `replay verify` names ticks a real-time recording lacks, and passes only when the
/// recorder's `dropped` event accounts for exactly them; `replay info` names the drop too.
#[test]
fn verify_names_every_tick_a_real_time_recording_lacks() {
    let dir = temp_dir("gaps");
    let (bare, told) = (dir.join("bare.mcap"), dir.join("told.mcap"));
    real_time_with_a_gap(&bare, false);
    real_time_with_a_gap(&told, true);
    let o = hmas(&["replay", "verify", bare.to_str().unwrap()]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "a gap passed verify");
    assert!(
        err.contains("/hmas/metrics: ticks 100 to 149 are missing, and no `dropped` event"),
        "{err}"
    );
    let o = hmas(&["replay", "verify", told.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        said.contains("ticks 100 to 149 are not in it: the recorder recorded them as dropped"),
        "{said}"
    );
    let o = hmas(&["replay", "info", told.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&o.stdout);
    assert!(info.contains("dropped:   ticks 100 to 149"), "{info}");
}

/// `hmas run --compression lz4|none`: the recorder writes the chunks so, and the run records
/// what `hmas sim` (zstd) does, message for message; uncompressed is the largest file.
#[test]
fn a_run_records_the_same_messages_under_every_compression() {
    let dir = temp_dir("compression");
    let file = hmas_tests::short_fig3(&dir, 3.0);
    let sim = dir.join("sim.mcap");
    sim_out(file.to_str().unwrap(), &sim, &[]);
    let mut sizes = Vec::new();
    for how in ["lz4", "none"] {
        let run = dir.join(format!("{how}.mcap"));
        let (f, r) = (file.to_str().unwrap(), run.to_str().unwrap());
        let o = hmas(&["run", f, "--out", r, "--compression", how]);
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        hmas_tests::assert_same_recording(&sim, &run);
        sizes.push(std::fs::metadata(&run).unwrap().len());
    }
    let zstd = std::fs::metadata(&sim).unwrap().len();
    assert!(
        zstd < sizes[0] && sizes[0] < sizes[1],
        "zstd {zstd}, lz4 and none {sizes:?}"
    );
}
