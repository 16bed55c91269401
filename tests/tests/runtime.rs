//! The runtime with real processes over real iceoryx2: `hmas run` records what `hmas sim`
//! records (byte for byte on every deterministic channel), two runs at once stay apart, a
//! killed agent or a Ctrl-C stops the run cleanly, and nothing of a run is left behind — no
//! shared memory, no run directory, no process.

use hmas_tests::{
    assert_nothing_left, assert_same_recording, hmas, recorded, scenario, sim_record,
    wait_for_recording, Running,
};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

fn out_dir(tag: &str) -> PathBuf {
    hmas_tests::out_dir("runtime", tag)
}

fn sim_recording(name: &str, dir: &Path) -> PathBuf {
    let out = dir.join(format!("sim-{name}.mcap"));
    sim_record(&scenario(&format!("{name}.toml")), &out);
    out
}

fn run_and_compare(name: &str, wait: &str, link: &str) {
    run_and_compare_with(name, &["--wait", wait, "--link", link]);
}

/// `hmas run` of scenario `name` with `args` records what `hmas sim` records.
fn run_and_compare_with(name: &str, args: &[&str]) {
    let dir = out_dir(&format!("{name}-{}", args.join("").replace('-', "")));
    let sim = sim_recording(name, &dir);
    let out = dir.join(format!("run-{name}.mcap"));
    let file = scenario(&format!("{name}.toml"));
    let mut all = vec![file.to_str().unwrap(), "--out", out.to_str().unwrap()];
    all.extend_from_slice(args);
    let run = Running::start(&all);
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert!(status.success(), "{text}");
    assert_same_recording(&sim, &out);
    assert_nothing_left(&id);
}

#[test]
fn paper_fig8_as_processes_equals_sim() {
    run_and_compare("paper-fig8", "block", "iceoryx2");
}

/// The same processes over the Unix-socket link: the same recording.
#[test]
fn paper_fig8_as_processes_over_unix_sockets_equals_sim() {
    run_and_compare("paper-fig8", "yield", "uds");
}

/// The coordinator blocking beside busy-polling others (what real time does by default):
/// they wake it after every sample (`--peers-block`), and the run is `hmas sim`'s.
#[test]
fn paper_fig8_with_a_blocking_coordinator_equals_sim() {
    run_and_compare_with(
        "paper-fig8",
        &["--wait", "yield", "--coordinator-wait", "block"],
    );
}

#[test]
fn paper_fig1_as_processes_equals_sim() {
    run_and_compare("paper-fig1", "yield", "iceoryx2");
}

/// Two runs of paper-fig3 at once: neither sees the other, both equal `hmas sim`.
#[test]
fn two_runs_at_once_stay_apart_and_equal_sim() {
    let dir = out_dir("fig3-twice");
    let sim = sim_recording("paper-fig3", &dir);
    let file = scenario("paper-fig3.toml");
    let outs = [dir.join("run-a.mcap"), dir.join("run-b.mcap")];
    let runs: Vec<Running> = outs
        .iter()
        .map(|o| Running::start(&[file.to_str().unwrap(), "--out", o.to_str().unwrap()]))
        .collect();
    assert_ne!(runs[0].id, runs[1].id);
    for (run, out) in runs.into_iter().zip(&outs) {
        let id = run.id.clone();
        let (status, text) = run.finish();
        assert!(status.success(), "{text}");
        assert_same_recording(&sim, out);
        assert_nothing_left(&id);
    }
}

#[test]
fn a_killed_agent_stops_the_run_within_a_second_naming_it() {
    let dir = out_dir("sigkill");
    let out = dir.join("killed.mcap");
    let file = scenario("paper-fig3.toml");
    let run = Running::start(&[file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    wait_for_recording(&out, 64 * 1024);
    let pid = run
        .pid_of(&["hmas-agent", "--index 2"])
        .expect("agent 2 runs");
    use nix::sys::signal::{kill, Signal};
    kill(nix::unistd::Pid::from_raw(pid), Signal::SIGKILL).unwrap();
    let killed = Instant::now();
    let id = run.id.clone();
    let (status, text) = run.finish();
    let took = killed.elapsed();
    assert!(!status.success(), "{text}");
    assert!(
        text.contains(&format!("agent-2 (pid {pid}) was killed by SIGKILL")),
        "{text}"
    );
    assert!(took < Duration::from_secs(1), "took {took:?} to stop");
    assert_finished_and_nothing_left(&out, &id);
}

/// The recording is finished (its summary and closing metadata are there, `replay info`
/// reads them) and nothing of run `id` is left.
fn assert_finished_and_nothing_left(out: &Path, id: &str) {
    let o = hmas(&["replay", "info", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert_nothing_left(id);
}

#[test]
fn ctrl_c_finishes_the_recording_and_leaves_nothing() {
    let dir = out_dir("sigint");
    let out = dir.join("interrupted.mcap");
    let file = scenario("paper-fig3.toml");
    let run = Running::start(&[file.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    wait_for_recording(&out, 64 * 1024);
    let pid = nix::unistd::Pid::from_raw(run.child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGINT).unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(130), "{text}");
    assert!(text.contains("SIGINT"), "{text}");
    let states = recorded(&out, "/hmas/state");
    assert!(
        !states.is_empty() && states.len() < 30_001,
        "{}",
        states.len()
    );
    // What the interrupted run recorded is a verified first part of the run.
    let v = hmas(&["replay", "verify", out.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&v.stdout);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
    assert!(said.contains("the recording stops at tick"), "{said}");
    assert_finished_and_nothing_left(&out, &id);
}

#[test]
fn a_scenario_error_is_reported_before_any_process_starts() {
    let dir = out_dir("bad");
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, "name = \"x\"\ndt = -1\n").unwrap();
    let o = hmas(&["run", bad.to_str().unwrap()]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("bad.toml"), "{err}");
    assert!(!err.contains("hmas: run "), "{err}");
}

#[test]
fn hmas_ps_lists_a_live_run_and_hmas_event_gets_the_coordinators_reply() {
    let file = scenario("paper-fig1.toml");
    let run = Running::start(&[file.to_str().unwrap(), "--mode", "realtime", "--speed", "2"]);
    let ps = hmas(&["ps"]);
    let listing = String::from_utf8_lossy(&ps.stdout);
    assert!(
        listing.contains(&run.id) && listing.contains("realtime"),
        "{listing}"
    );
    let o = hmas(&["event", "no-such-event", "--run", &run.id]);
    let said = String::from_utf8_lossy(&o.stdout);
    assert_eq!(
        o.status.code(),
        Some(1),
        "{said}{}",
        String::from_utf8_lossy(&o.stderr)
    );
    assert!(
        said.contains("refused") && said.contains("no edge"),
        "{said}"
    );
    let o = hmas(&["event", "x", "--run", "not-a-run"]);
    assert!(String::from_utf8_lossy(&o.stderr).contains("not-a-run"));
    let pid = nix::unistd::Pid::from_raw(run.child.id() as i32);
    nix::sys::signal::kill(pid, nix::sys::signal::Signal::SIGTERM).unwrap();
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert_eq!(status.code(), Some(143), "{text}");
    assert_nothing_left(&id);
}
