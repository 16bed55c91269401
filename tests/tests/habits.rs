//! The habits users bring from rosbag2, the mcap CLI and dora, through the real binary:
//! shell completions, `hmas ps --json`, `hmas stop`, the run id on stdout, the run's logs.

use hmas_tests::{assert_nothing_left, hmas, processes_of, scenario, wait_for_recording, Running};
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

fn out_dir(tag: &str) -> PathBuf {
    hmas_tests::out_dir("habits", tag)
}

#[test]
fn bash_completions_are_a_valid_script_that_completes_the_commands() {
    let o = hmas(&["completions", "bash"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let script = String::from_utf8_lossy(&o.stdout);
    for word in ["replay", "completions", "--out"] {
        assert!(script.contains(word), "no `{word}` in the script");
    }
    let mut bash = Command::new("bash")
        .arg("-n")
        .stdin(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("bash starts");
    bash.stdin.take().unwrap().write_all(&o.stdout).unwrap();
    let checked = bash.wait_with_output().unwrap();
    assert!(
        checked.status.success(),
        "bash -n: {}",
        String::from_utf8_lossy(&checked.stderr)
    );
    for shell in ["zsh", "fish"] {
        let o = hmas(&["completions", shell]);
        assert!(o.status.success() && !o.stdout.is_empty(), "{shell}");
    }
    let o = hmas(&["completions", "tcsh"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("tcsh"));
}

#[test]
fn ps_json_lists_the_run_and_stop_ends_it_as_ctrl_c_does() {
    let out = out_dir("stop").join("stopped.mcap");
    let file = scenario("paper-fig3.toml");
    // 30 s of simulated time in real time: it runs until stopped.
    let run = Running::start(&[
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--mode",
        "realtime",
    ]);
    wait_for_recording(&out, 16 * 1024);
    let ps = hmas(&["ps", "--json"]);
    assert!(
        ps.status.success(),
        "{}",
        String::from_utf8_lossy(&ps.stderr)
    );
    let runs: serde_json::Value = serde_json::from_slice(&ps.stdout).expect("ps --json is JSON");
    let ours = runs
        .as_array()
        .expect("an array")
        .iter()
        .find(|r| r["id"] == run.id.as_str())
        .unwrap_or_else(|| panic!("run {} not in {runs}", run.id));
    assert_eq!(ours["mode"], "realtime", "{ours}");
    assert_eq!(ours["agents"], 4, "{ours}");
    assert_eq!(ours["pid"], run.child.id(), "{ours}");
    assert_eq!(ours["out"], out.to_str().unwrap(), "{ours}");

    let o = hmas(&["stop", "no-such-run"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("no-such-run is not live"));

    let o = hmas(&["stop", &run.id]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert!(
        o.status.success(),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(said.contains(&format!("stopped run {}", run.id)), "{said}");
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "as after Ctrl-C: {text}");
    assert!(
        text.contains("SIGINT") && text.contains("is finished"),
        "{text}"
    );
    let info = hmas(&["replay", "info", out.to_str().unwrap()]);
    assert!(
        info.status.success(),
        "{}",
        String::from_utf8_lossy(&info.stderr)
    );
    assert_nothing_left(&id);
}

#[test]
fn run_prints_its_id_first_on_stdout_and_no_progress_into_a_pipe() {
    let file = scenario("paper-fig8.toml");
    let o = hmas(&["run", file.to_str().unwrap(), "--stats"]);
    let (out, err) = (
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr),
    );
    assert!(o.status.success(), "{err}");
    let id = err
        .lines()
        .find_map(|l| l.strip_prefix("hmas: run "))
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no run id on stderr: {err}"));
    let mut lines = out.lines();
    assert_eq!(lines.next(), Some(id), "{out}");
    let stats: serde_json::Value =
        serde_json::from_str(lines.next().expect("the figures after the id")).unwrap();
    assert!(stats["ticks"].as_u64().is_some_and(|t| t > 0), "{stats}");
    assert_eq!(lines.next(), None, "{out}");
    // Given neither --wait nor --cpus, the run takes the fastest measured and says so.
    assert!(
        err.contains("hmas: chose --wait yield --cpus spread for 6 processes on")
            && err.contains("wait yield, cpus spread"),
        "{err}"
    );
    let given = hmas(&[
        "run",
        file.to_str().unwrap(),
        "--wait",
        "block",
        "--cpus",
        "unpinned",
    ]);
    let said = String::from_utf8_lossy(&given.stderr);
    assert!(given.status.success(), "{said}");
    assert!(
        !said.contains("hmas: chose") && said.contains("wait block, cpus unpinned"),
        "{said}"
    );
    // No terminal: no progress line, nothing redrawn.
    assert!(
        !err.contains('\r') && !err.contains("ticks/s,") && !err.contains("/s, "),
        "{err}"
    );
}

/// Runs `command` on a pseudo-terminal (util-linux `script`); what the terminal showed, or
/// `None` where `script` is missing.
fn on_a_terminal(command: &str) -> Option<String> {
    let Ok(o) = Command::new("script")
        .args(["-qec", command, "/dev/null"])
        .stdin(Stdio::null())
        .output()
    else {
        eprintln!("SKIPPED: no `script` to make a terminal with");
        return None;
    };
    assert!(
        o.status.success(),
        "{command}: {}",
        String::from_utf8_lossy(&o.stdout)
    );
    Some(String::from_utf8_lossy(&o.stdout).into_owned())
}

/// `hmas run` of paper-fig3 in real time at ten times (about three seconds, longer than the
/// second a bar waits), with `extra` arguments, on a terminal ([`on_a_terminal`]).
fn fig3_in_real_time_on_a_terminal(extra: &str) -> Option<String> {
    let command = format!(
        "{} run {} --mode realtime --speed 10{extra}",
        hmas_tests::hmas_bin().display(),
        scenario("paper-fig3.toml").display()
    );
    on_a_terminal(&command)
}

#[test]
fn run_shows_a_progress_line_on_a_terminal() {
    let Some(shown) = fig3_in_real_time_on_a_terminal("") else {
        return;
    };
    // The terminal shows stdout and stderr as one: the id is on a line of its own.
    let id = shown
        .lines()
        .find_map(|l| l.strip_prefix("hmas: run "))
        .and_then(|r| r.split_whitespace().next())
        .unwrap_or_else(|| panic!("no run id in {shown}"));
    assert!(shown.lines().any(|l| l.trim() == id), "{shown}");
    // `(real time ×10) [` or, once controls were missed, `(real time ×10, 12 missed) [`.
    let bar = format!("run {id} (real time ×10");
    assert!(
        shown
            .split(&bar)
            .skip(1)
            .any(|rest| rest.starts_with(") [") || rest.contains(" missed) [")),
        "no `{bar}… [` in {shown}"
    );
    assert!(shown.contains("/30000 ("), "{shown}");
    assert!(shown.contains("/s, "), "no rate in {shown}");
}

/// In real time the progress line also counts the controls missed so far: a deadline of 1 µs
/// misses nearly every one (the plant replaces them and says so in its beats).
#[test]
fn a_real_time_progress_line_counts_the_missed_controls() {
    let Some(shown) = fig3_in_real_time_on_a_terminal(" --deadline-us 1") else {
        return;
    };
    let missed = shown
        .split("(real time ×10, ")
        .skip(1)
        .filter_map(|rest| rest.split(" missed)").next()?.parse::<u64>().ok())
        .max();
    assert!(
        missed.is_some_and(|m| m > 100),
        "no count of missed controls in {shown}"
    );
}

#[test]
fn a_childs_stderr_is_kept_beside_the_recording_and_shown_by_hmas_logs() {
    let dir = out_dir("logs");
    let out = dir.join("busy.mcap");
    // The live view's port is taken: the recorder says so on its stderr and exits 1.
    let taken = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = taken.local_addr().unwrap().to_string();
    let file = scenario("paper-fig3.toml");
    let o = hmas(&[
        "run",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--live",
        &addr,
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{err}");
    let said = err
        .lines()
        .find(|l| l.starts_with("hmas-recorder: error:") && l.contains(&addr))
        .unwrap_or_else(|| panic!("the terminal no longer shows the recorder's error: {err}"))
        .to_owned();
    let log = dir.join("busy.mcap.log");
    assert!(
        err.contains(&format!("its processes' stderr: {}", log.display())),
        "{err}"
    );
    let kept = std::fs::read_to_string(&log).unwrap();
    assert!(
        kept.lines().any(|l| l == format!("recorder: {said}")),
        "{kept}"
    );

    let shown = hmas(&["logs", out.to_str().unwrap(), "--role", "recorder"]);
    assert!(
        shown.status.success(),
        "{}",
        String::from_utf8_lossy(&shown.stderr)
    );
    let text = String::from_utf8_lossy(&shown.stdout);
    assert!(text.contains(&format!("recorder: {said}")), "{text}");
    let plant = hmas(&["logs", log.to_str().unwrap(), "--role", "plant"]);
    assert!(!String::from_utf8_lossy(&plant.stdout).contains("recorder"));
    let o = hmas(&["logs", out.to_str().unwrap(), "--role", "pilot"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("--role pilot"));
    let o = hmas(&["logs", out.to_str().unwrap(), "--follow"]);
    assert!(!o.status.success() && String::from_utf8_lossy(&o.stderr).contains("--follow"));
}

#[test]
fn logs_follow_a_run_to_its_end_and_its_recorders_last_words() {
    let out = out_dir("follow").join("followed.mcap");
    let file = scenario("paper-fig3.toml");
    let run = Running::start(&[
        file.to_str().unwrap(),
        "--mode",
        "realtime",
        "--out",
        out.to_str().unwrap(),
    ]);
    let follow = Command::new(hmas_tests::hmas_bin())
        .args(["logs", &run.id, "--follow"])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Past the file's header (64 KiB, written as the recorder opens it): ticks are being
    // recorded, so the recorder is past its start. Stopped while it still opens its ports, it
    // ends without a word (its file finished), which is not what this test is about.
    wait_for_recording(&out, 96 * 1024);
    let o = hmas(&["stop", &run.id]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "{text}");
    // The recorder says what it wrote as it ends, on its stderr: the terminal shows it, and
    // `hmas logs --follow` prints it although the run's directory is gone by then.
    let said = text
        .lines()
        .find(|l| l.starts_with("hmas-recorder: wrote "))
        .unwrap_or_else(|| panic!("no recorder line in {text}"))
        .to_owned();
    let followed = follow.wait_with_output().unwrap();
    let (shown, err) = (
        String::from_utf8_lossy(&followed.stdout),
        String::from_utf8_lossy(&followed.stderr),
    );
    assert!(followed.status.success(), "{err}");
    assert_eq!(
        shown
            .lines()
            .filter(|l| *l == format!("recorder: {said}"))
            .count(),
        1,
        "{shown}"
    );
    assert!(err.contains("has ended; its logs are in"), "{err}");
    let kept = std::fs::read_to_string(log_beside(&out)).unwrap();
    assert!(kept.contains(&format!("recorder: {said}")), "{kept}");
}

/// The log `hmas run --out F` leaves beside F: `F.log`.
fn log_beside(out: &std::path::Path) -> PathBuf {
    let mut name = out.as_os_str().to_owned();
    name.push(".log");
    PathBuf::from(name)
}

#[test]
fn logs_of_a_live_run_come_from_its_directory() {
    let file = scenario("paper-fig1.toml");
    let run = Running::start(&[file.to_str().unwrap(), "--mode", "realtime"]);
    let o = hmas(&["logs", &run.id]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // The children of a run going well write nothing; `hmas logs` says so.
    assert!(
        String::from_utf8_lossy(&o.stderr).contains("no process has written anything"),
        "{}",
        String::from_utf8_lossy(&o.stderr)
    );
    let o = hmas(&["logs", "no-such-run"]);
    assert!(!o.status.success());
    assert!(String::from_utf8_lossy(&o.stderr).contains("neither a live run nor a recording"));
    let o = hmas(&["stop", &run.id]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let (status, _) = run.finish();
    assert_eq!(status.code(), Some(130));
}

#[test]
fn replay_info_prints_the_final_metrics_as_labelled_lines() {
    let out = out_dir("info").join("fig3.mcap");
    let file = scenario("paper-fig3.toml");
    let o = hmas(&[
        "sim",
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o = hmas(&["replay", "info", out.to_str().unwrap()]);
    let text = String::from_utf8_lossy(&o.stdout);
    assert!(o.status.success(), "{text}");
    assert!(!text.contains("{\""), "raw JSON left in {text}");
    let json = hmas(&["replay", "info", out.to_str().unwrap(), "--json"]);
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    let m = &v["run"]["final_metrics"];
    assert!(
        text.contains("final metrics (tick 30000, t = 30 s):"),
        "{text}"
    );
    let line = |label: &str| {
        text.lines()
            .find_map(|l| l.trim_start().strip_prefix(label))
            .unwrap_or_else(|| panic!("no `{label}` in {text}"))
            .trim()
            .to_owned()
    };
    let value = |label: &str| line(label).parse::<f64>().unwrap();
    let close = |a: f64, b: f64| (a - b).abs() <= 1e-5 * b.abs().max(1e-300);
    assert!(
        close(value("Φ (12):"), m["phi"].as_f64().unwrap()),
        "{text}\n{m}"
    );
    assert!(close(
        value("clearance:"),
        m["min_clearance"].as_f64().unwrap()
    ));
    assert!(close(
        value("separation:"),
        m["min_separation"].as_f64().unwrap()
    ));
    assert_eq!(line("penetrations:"), m["penetrations"].to_string());
    assert!(line("e (40):").contains("|e|"), "{text}");
    // Over the run: the least of every tick's figures, as the metrics messages hold them
    // (paper-fig3's final clearance, 70.58, is far from its least).
    let least = |key: &str| {
        let metrics = hmas_tests::cat(&out, "/hmas/metrics");
        let (v, k) = metrics
            .iter()
            .filter_map(|m| Some((m[key].as_f64()?, m["tick"].as_u64()?)))
            .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a });
        (v, format!("(tick {k})"))
    };
    for (label, key) in [
        ("min clearance:", "min_clearance"),
        ("min separation:", "min_separation"),
    ] {
        let said = line(label);
        let (v, tick) = least(key);
        let (number, at) = said.split_once(' ').unwrap();
        assert!(
            close(number.parse().unwrap(), v) && at == tick,
            "{label} {said}, messages {v} {tick}"
        );
    }
    assert!(
        value("clearance:") > 10.0 * least("min_clearance").0,
        "{text}"
    );
}

#[test]
fn in_real_time_the_coordinator_blocks_and_the_others_wake_it() {
    let file = scenario("paper-fig3.toml");
    let run = Running::start(&[
        file.to_str().unwrap(),
        "--mode",
        "realtime",
        "--wait",
        "yield",
    ]);
    let role = |name: &str| {
        let deadline = std::time::Instant::now() + std::time::Duration::from_secs(20);
        loop {
            if let Some((_, cmd)) = processes_of(&run.id)
                .into_iter()
                .find(|(_, cmd)| cmd.split(' ').next().is_some_and(|b| b.ends_with(name)))
            {
                return cmd;
            }
            assert!(std::time::Instant::now() < deadline, "no {name} in the run");
            std::thread::sleep(std::time::Duration::from_millis(20));
        }
    };
    let (coordinator, plant) = (role("hmas-coordinator"), role("hmas-plant"));
    assert!(coordinator.contains("--wait block"), "{coordinator}");
    assert!(
        plant.contains("--wait yield") && plant.contains("--peers-block"),
        "{plant}"
    );
    assert!(hmas(&["stop", &run.id]).status.success());
    let id = run.id.clone();
    let _ = run.finish();
    assert_nothing_left(&id);
}
