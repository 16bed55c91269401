//! Watching a live run from the command line, as a user would while it goes: `hmas top` (a
//! JSON snapshot, and the terminal view in a real pty), `hmas echo` against the recording of
//! the same run, and `hmas hz` against the scenario's rate. Real runs, real processes.

use hmas_tests::{hmas, hmas_bin, out_dir, short_fig3, Running};
use serde_json::Value;
use std::io::{Read, Write};
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One run at a time: the timing of each is its own (two CPUs).
static ONE: Mutex<()> = Mutex::new(());

fn one_run() -> std::sync::MutexGuard<'static, ()> {
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Waits until `what` holds, at most `within`.
fn until(within: Duration, what: &str, mut ok: impl FnMut() -> bool) {
    let start = Instant::now();
    while !ok() {
        assert!(start.elapsed() < within, "{what}: not within {within:?}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// `hmas top RUN --once --json`, parsed.
fn top_once(id: &str) -> Value {
    let o = hmas(&["top", id, "--once", "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).expect("top --once --json prints one JSON object")
}

/// The live figures of run `id` are there (the plant's first second is summed up).
fn figures_up(id: &str) -> bool {
    Path::new("/tmp/hmas")
        .join(id)
        .join("live-plant.json")
        .exists()
}

#[test]
fn top_once_names_every_process_with_figures_that_move() {
    let _one = one_run();
    let dir = out_dir("watch", "top");
    // paper-fig1: its first event (form) at 1 s.
    let scenario = hmas_tests::scenario("paper-fig1.toml");
    let out = dir.join("top.mcap");
    let run = Running::start(&[
        scenario.to_str().unwrap(),
        "--mode",
        "realtime",
        "--out",
        out.to_str().unwrap(),
    ]);
    until(Duration::from_secs(10), "the plant's first figures", || {
        figures_up(&run.id)
    });
    let first = top_once(&run.id);
    std::thread::sleep(Duration::from_millis(1200));
    let second = top_once(&run.id);
    let names: Vec<&str> = second["processes"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    for want in ["plant", "coordinator", "recorder", "agent-0", "agent-3"] {
        assert!(names.contains(&want), "{want} missing from {names:?}");
    }
    let row = |s: &Value, name: &str| {
        s["processes"]
            .as_array()
            .unwrap()
            .iter()
            .find(|p| p["name"] == name)
            .cloned()
            .unwrap()
    };
    for p in second["processes"].as_array().unwrap() {
        assert!(p["pid"].as_u64().unwrap() > 0, "{p}");
        assert!(p["cpu_percent"].as_f64().is_some(), "{p}");
        assert!(p["rss_mib"].as_f64().unwrap() > 0.0, "{p}");
        assert_eq!(p["state"], "ok", "{p}");
    }
    // The figures move: the plant's tick, the run's time, and a new second of loop times.
    assert!(row(&second, "plant")["tick"].as_u64() > row(&first, "plant")["tick"].as_u64());
    assert!(
        second["t"].as_f64() > first["t"].as_f64(),
        "{first} {second}"
    );
    let plant = row(&second, "plant");
    assert!(plant["loop_us"]["p50"].as_f64().unwrap() > 0.0, "{plant}");
    let agent = row(&second, "agent-2");
    assert!(agent["reply_us"]["p99"].as_f64().unwrap() > 0.0, "{agent}");
    // Real time at 1 kHz: about a thousand ticks a second.
    let rate = second["ticks_per_s"].as_f64().unwrap();
    assert!((900.0..1100.0).contains(&rate), "{rate} ticks/s");
    assert_eq!(second["ticks"], 24_000);
    let t = second["t"].as_f64().unwrap();
    assert!(
        t > 1.0 && second["events"].as_u64().unwrap() >= 1,
        "{second}"
    );
    // Formed at 1 s (square), transformed at 5 s (line).
    let formation = second["formation"].as_str().unwrap();
    assert!(["square", "line"].contains(&formation), "{second}");
    let _ = hmas(&["stop", &run.id]);
    let _ = run.finish();
}

#[test]
fn top_draws_in_a_terminal_and_quits_on_q() {
    let _one = one_run();
    let dir = out_dir("watch", "tty");
    let scenario = short_fig3(&dir, 20.0);
    let run = Running::start(&[scenario.to_str().unwrap(), "--mode", "realtime"]);
    until(Duration::from_secs(10), "the plant's first figures", || {
        figures_up(&run.id)
    });
    // `script` gives `hmas top` a real pseudo-terminal (of 160 × 40); what it draws comes out
    // on stdout.
    let command = format!(
        "stty cols 160 rows 40; exec {} top {} --interval-ms 200",
        hmas_bin().display(),
        run.id
    );
    let mut top = Command::new("script")
        .args(["-qefc", &command, "/dev/null"])
        .env("TERM", "xterm")
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .expect("script(1) runs");
    std::thread::sleep(Duration::from_millis(1500));
    top.stdin.as_mut().unwrap().write_all(b"q").unwrap();
    let start = Instant::now();
    let status = loop {
        if let Some(s) = top.try_wait().unwrap() {
            break s;
        }
        assert!(
            start.elapsed() < Duration::from_secs(5),
            "top did not quit on q"
        );
        std::thread::sleep(Duration::from_millis(50));
    };
    let mut drawn = String::new();
    top.stdout
        .take()
        .unwrap()
        .read_to_string(&mut drawn)
        .unwrap();
    assert!(status.success(), "{drawn}");
    // A terminal is drawn word by word, the cursor moved between them.
    for want in [
        "hmas",
        "processes,",
        "plant",
        "coordinator",
        "agent-1",
        "ticks/s",
    ] {
        assert!(drawn.contains(want), "{want} not drawn: {drawn}");
    }
    let _ = hmas(&["stop", &run.id]);
    let _ = run.finish();
}

/// Each message `hmas echo RUN TOPIC --json` printed of a lockstep run equals the recording's
/// message of the same time on that topic.
#[test]
fn echo_prints_the_recordings_messages_for_the_same_ticks() {
    let _one = one_run();
    let dir = out_dir("watch", "echo");
    // Longer than the watchers need; they read at the lowest priority, so the run's processes
    // block (rather than spin, the default) to leave them a CPU now and then. The run is
    // stopped once they have what they want.
    let scenario = short_fig3(&dir, 300.0);
    let out = dir.join("echo.mcap");
    let _ = std::fs::remove_file(&out);
    let run = Running::start(&[
        scenario.to_str().unwrap(),
        "--wait",
        "block",
        "--out",
        out.to_str().unwrap(),
    ]);
    let echo = |topic: &'static str| {
        let id = run.id.clone();
        std::thread::spawn(move || {
            let o = hmas(&["echo", &id, topic, "--json", "--count", "300"]);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
            let lines: Vec<Value> = String::from_utf8_lossy(&o.stdout)
                .lines()
                .map(|l| serde_json::from_str(l).unwrap())
                .collect();
            assert_eq!(lines.len(), 300, "{topic}");
            (topic, lines)
        })
    };
    let watchers = [echo("/hmas/state"), echo("/hmas/metrics")];
    let echoed: Vec<_> = watchers.into_iter().map(|w| w.join().unwrap()).collect();
    // A stopped run finishes its recording with every tick it ran.
    let stopped = hmas(&["stop", &run.id]);
    let (status, text) = run.finish();
    assert!(
        stopped.status.success(),
        "{}",
        String::from_utf8_lossy(&stopped.stderr)
    );
    assert_eq!(status.code(), Some(130), "{text}");
    for (topic, echoed) in echoed {
        let c = hmas(&["replay", "cat", out.to_str().unwrap(), "--topics", topic]);
        assert!(c.status.success());
        let recorded: std::collections::BTreeMap<u64, Value> = String::from_utf8_lossy(&c.stdout)
            .lines()
            .map(|l| serde_json::from_str::<Value>(l).unwrap())
            .map(|v| (v["log_time"].as_u64().unwrap(), v["data"].clone()))
            .collect();
        for e in &echoed {
            assert_eq!(e["topic"], topic);
            let at = e["log_time"].as_u64().unwrap();
            assert_eq!(Some(&e["data"]), recorded.get(&at), "{topic} at {at} ns");
        }
    }
}

#[test]
fn hz_reports_the_rate_of_a_real_time_run() {
    let _one = one_run();
    let dir = out_dir("watch", "hz");
    let scenario = short_fig3(&dir, 10.0);
    let run = Running::start(&[scenario.to_str().unwrap(), "--mode", "realtime"]);
    let o = hmas(&["hz", &run.id, "/hmas/metrics", "--json", "--count", "3"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let reports: Vec<Value> = String::from_utf8_lossy(&o.stdout)
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(reports.len(), 3);
    // The scenario's rate: dt = 1 ms, real time.
    for r in &reports[1..] {
        let hz = r["hz"].as_f64().unwrap();
        assert!((hz - 1000.0).abs() < 50.0, "{r}");
        assert!(r["min_ms"].as_f64() <= r["mean_ms"].as_f64(), "{r}");
        assert!(r["mean_ms"].as_f64() <= r["max_ms"].as_f64(), "{r}");
        assert!(r["messages"].as_u64().unwrap() > 500, "{r}");
    }
    let _ = hmas(&["stop", &run.id]);
    let _ = run.finish();
    // A channel the run does not have is named, with those it has.
    let bad = hmas(&["hz", "/hmas/nope"]);
    assert!(!bad.status.success());
    let said = String::from_utf8_lossy(&bad.stderr);
    assert!(
        said.contains("/hmas/nope") && said.contains("/hmas/metrics"),
        "{said}"
    );
}
