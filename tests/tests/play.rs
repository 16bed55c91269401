//! `hmas replay play` with real processes over real iceoryx2: a played recording, recorded
//! again by the run's own recorder, equals the original on every deterministic channel; a
//! file that cannot fill the frames is refused before anything plays; a playing run is a run
//! to `hmas ps` and `hmas event`; Ctrl-C finishes the recording and leaves nothing behind.

use hmas_tests::{assert_nothing_left, hmas, recorded, scenario, wait_for_recording, Running};
use nix::sys::signal::{kill, Signal};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// The channels a run of one scenario writes identically (docs/recording.md: all but
/// latency).
const DETERMINISTIC: [&str; 4] = [
    "/hmas/state",
    "/hmas/metrics",
    "/hmas/events",
    "/foxglove/scene",
];

fn out_dir(tag: &str) -> PathBuf {
    hmas_tests::out_dir("play", tag)
}

/// `hmas sim SCENARIO --out` into `dir`, with `extra` options.
fn sim_recording(name: &str, dir: &Path, extra: &[&str]) -> PathBuf {
    let out = dir.join(format!("sim-{name}.mcap"));
    let mut args = vec![
        "sim".to_string(),
        scenario(&format!("{name}.toml")).display().to_string(),
        "--out".into(),
        out.display().to_string(),
    ];
    args.extend(extra.iter().map(|s| s.to_string()));
    let o = hmas(&args.iter().map(String::as_str).collect::<Vec<_>>());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

fn verify(file: &Path) {
    let v = hmas(&["replay", "verify", file.to_str().unwrap()]);
    assert!(
        v.status.success(),
        "{}: {}",
        file.display(),
        String::from_utf8_lossy(&v.stderr)
    );
}

#[test]
fn a_played_recording_recorded_again_equals_the_original() {
    let dir = out_dir("same");
    let first = sim_recording("paper-fig8", &dir, &[]);
    let second = dir.join("second.mcap");
    let run = Running::play(&[
        first.to_str().unwrap(),
        "--rate",
        "max",
        "--wait",
        "yield",
        "--out",
        second.to_str().unwrap(),
    ]);
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert!(status.success(), "{text}");
    assert!(text.contains("played 18001 ticks"), "{text}");
    for topic in DETERMINISTIC {
        let (x, y) = (recorded(&first, topic), recorded(&second, topic));
        assert_eq!(x.len(), y.len(), "{topic}: message counts differ");
        if let Some(i) = (0..x.len()).find(|&i| x[i] != y[i]) {
            panic!(
                "{topic}: message {i} differs:\nfirst {:?}\nsecond {:?}",
                x[i], y[i]
            );
        }
    }
    assert!(
        !recorded(&first, "/hmas/events").is_empty(),
        "paper-fig8 has events"
    );
    verify(&first);
    verify(&second);
    assert_nothing_left(&id);
}

#[test]
fn a_decimated_recording_is_refused_before_anything_plays() {
    let dir = out_dir("decimated");
    let file = sim_recording("paper-fig3", &dir, &["--record-every", "10"]);
    let o = hmas(&["replay", "play", file.to_str().unwrap(), "--rate", "max"]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(!o.status.success(), "{err}");
    assert_eq!(err.trim_end().lines().count(), 1, "one line: {err}");
    assert!(
        err.contains(file.to_str().unwrap())
            && err.contains("cannot replay")
            && err.contains("--record-every 10"),
        "{err}"
    );
    assert!(!err.contains("hmas: run "), "no run was made: {err}");
}

#[test]
fn ctrl_c_mid_play_finishes_the_recording_and_leaves_nothing() {
    let dir = out_dir("sigint");
    let first = sim_recording("paper-fig3", &dir, &[]);
    let out = dir.join("interrupted.mcap");
    // 30 s of simulated time at ×2: a minute of wall time, cut after a few seconds.
    let run = Running::play(&[
        first.to_str().unwrap(),
        "--rate",
        "2",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_for_recording(&out, 64 * 1024);
    kill(
        nix::unistd::Pid::from_raw(run.child.id() as i32),
        Signal::SIGINT,
    )
    .unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(text.contains("SIGINT"), "{text}");
    let o = hmas(&["replay", "info", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let states = recorded(&out, "/hmas/state").len();
    assert!(states > 0 && states < 30_001, "{states}");
    // What the interrupted play recorded is the first part of the original, verified.
    verify(&out);
    assert_nothing_left(&id);
}

#[test]
fn a_playing_run_is_listed_and_refuses_events_saying_why() {
    let dir = out_dir("ps");
    let first = sim_recording("paper-fig1", &dir, &[]);
    // Paused: no tick is published, so the request is answered between ticks, at once.
    let run = Running::play(&[first.to_str().unwrap(), "--start-paused"]);
    let ps = hmas(&["ps"]);
    let listing = String::from_utf8_lossy(&ps.stdout);
    assert!(
        listing.contains(&run.id) && listing.contains("replay of"),
        "{listing}"
    );
    let start = Instant::now();
    let o = hmas(&["event", "form", "--run", &run.id]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        said.contains("refused") && said.contains("its events come from the recording"),
        "{said}"
    );
    assert!(
        start.elapsed() < Duration::from_secs(3),
        "answered at once, not at a tick: {:?}",
        start.elapsed()
    );
    kill(
        nix::unistd::Pid::from_raw(run.child.id() as i32),
        Signal::SIGTERM,
    )
    .unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(143), "{text}");
    assert_nothing_left(&id);
}

#[test]
fn a_loop_numbers_its_ticks_on_and_a_window_keeps_its_own() {
    let dir = out_dir("loop");
    let first = sim_recording("paper-fig8", &dir, &[]);
    let out = dir.join("looped.mcap");
    // The last 0.1 s of 18 (ticks 17900 to 18000, 101 of them), again and again.
    let run = Running::play(&[
        first.to_str().unwrap(),
        "--from",
        "17.9",
        "--loop",
        "--rate",
        "max",
        "--out",
        out.to_str().unwrap(),
    ]);
    wait_for_recording(&out, 64 * 1024);
    std::thread::sleep(Duration::from_millis(500));
    kill(
        nix::unistd::Pid::from_raw(run.child.id() as i32),
        Signal::SIGINT,
    )
    .unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "{text}");
    let rec = hmas_format::Recording::open(&out).unwrap();
    let mut states = Vec::new();
    rec.scan(|m| {
        if m.channel.topic == "/hmas/state" {
            states.push(rec.decode::<hmas_format::proto::State>(&m)?);
        }
        Ok(())
    })
    .unwrap();
    assert!(
        states.len() > 2 * 101,
        "more than two passes: {}",
        states.len()
    );
    for (i, s) in states.iter().enumerate() {
        assert_eq!(s.tick, 17_900 + i as u64, "ticks run on without a gap");
    }
    // Pass 2 starts over: tick 18001 holds the positions of tick 17900.
    assert_eq!(states[101].agents[0].x, states[0].agents[0].x);
    assert!(states[101].t > states[100].t, "and its time runs on");
    assert_nothing_left(&id);
}
