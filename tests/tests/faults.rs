//! Faults injected into real runs (real processes, real iceoryx2): SIGSTOP, SIGSTOP then
//! SIGCONT, and SIGKILL of each role, in lockstep and in real time, under each policy. Each
//! case checks the exit status, the message naming the right process, detection within a loose
//! bound (the measured figures are in RELIABILITY.md), what the recording holds (`replay
//! verify` on it) and that nothing is left: no shared memory, no run directory, no process.
//! The cases run one after another (a lock), so one run's load does not delay another's beats.

use hmas_tests::{assert_nothing_left, hmas, scenario, Running};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::sync::Mutex;
use std::time::{Duration, Instant};

/// One case at a time.
static ONE: Mutex<()> = Mutex::new(());

/// The loose bound on detection in these tests: well above the default 100 ms, for a loaded
/// CI machine; RELIABILITY.md has what a quiet one measures.
const DETECTED_WITHIN: Duration = Duration::from_secs(3);

/// paper-fig3 over 8 s of simulated time, in a directory of its own.
fn setup(tag: &str) -> (PathBuf, PathBuf) {
    let dir = std::env::temp_dir().join(format!("hmas-faults-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let file = dir.join("fig3-8s.toml");
    std::fs::write(&file, text.replace("duration = 30.0", "duration = 8.0")).unwrap();
    (file, dir.join("run.mcap"))
}

/// Waits until the run has recorded a while (its first chunk is on disk).
fn wait_until_running(out: &Path) {
    let start = Instant::now();
    while std::fs::metadata(out).map_or(0, |m| m.len()) < 100_000 {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the run never got going"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The run's process whose command line says it is `role` (`plant`, `agent-1`, …).
fn pid(run: &Running, role: &str) -> Pid {
    let words: Vec<&str> = match role.strip_prefix("agent-") {
        Some(i) => vec!["hmas-agent", "--index", i],
        None => vec![match role {
            "plant" => "hmas-plant",
            "coordinator" => "hmas-coordinator",
            _ => "hmas-recorder",
        }],
    };
    let found = if words.len() == 3 {
        hmas_tests::processes_of(&run.id)
            .into_iter()
            .find(|(_, c)| c.contains(words[0]) && c.contains(&format!("--index {}", words[2])))
            .map(|(p, _)| p)
    } else {
        run.pid_of(&words)
    };
    Pid::from_raw(found.unwrap_or_else(|| panic!("no {role} in run {}", run.id)))
}

/// `replay verify` on `out`: success, and what it said.
fn verify(out: &Path) -> String {
    let v = hmas(&["replay", "verify", out.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&v.stdout).into_owned();
    assert!(
        v.status.success(),
        "verify: {}{said}",
        String::from_utf8_lossy(&v.stderr)
    );
    said
}

/// Runs the scenario with `args`, sends `signal` to `role` once it runs, and `SIGCONT` after
/// `cont` if given; returns the exit code, the stderr after the first line, how long after
/// the signal the run ended, and the recording.
fn inject(
    tag: &str,
    role: &str,
    signal: Signal,
    cont: Option<Duration>,
    args: &[&str],
) -> (Option<i32>, String, Duration, PathBuf) {
    let (file, out) = setup(tag);
    let mut all = vec![file.to_str().unwrap(), "--out", out.to_str().unwrap()];
    all.extend_from_slice(args);
    let run = Running::start(&all);
    wait_until_running(&out);
    let target = pid(&run, role);
    let sent = Instant::now();
    kill(target, signal).unwrap();
    if let Some(after) = cont {
        std::thread::sleep(after);
        kill(target, Signal::SIGCONT).unwrap();
    }
    let id = run.id.clone();
    let (status, text) = run.finish();
    let took = sent.elapsed();
    assert_nothing_left(&id);
    (status.code(), text, took, out)
}

/// A stopped process (SIGSTOP, never continued) under the stop policy: the run stops within
/// the bound naming it (not a peer), the file is finished and verifies as far as it goes.
fn stopped_is_named(role: &str, mode: &str) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let (code, text, took, out) = inject(
        &format!("stop-{role}-{mode}"),
        role,
        Signal::SIGSTOP,
        None,
        &["--mode", mode],
    );
    assert_eq!(code, Some(1), "{text}");
    let line = text
        .lines()
        .find(|l| l.contains("stopped making progress"))
        .unwrap_or_else(|| panic!("no fault named in:\n{text}"));
    assert!(line.starts_with(&format!("hmas: {role} (pid ")), "{line}");
    assert!(line.contains("it is stopped"), "{line}");
    assert!(line.contains("is finished"), "{line}");
    assert!(took < DETECTED_WITHIN, "{took:?}: {text}");
    let said = verify(&out);
    assert!(said.contains("the recording stops at tick"), "{said}");
}

#[test]
fn a_stopped_plant_is_named_in_lockstep() {
    stopped_is_named("plant", "lockstep");
}

#[test]
fn a_stopped_coordinator_is_named_in_lockstep() {
    stopped_is_named("coordinator", "lockstep");
}

#[test]
fn a_stopped_recorder_is_named_in_lockstep() {
    stopped_is_named("recorder", "lockstep");
}

#[test]
fn a_stopped_agent_is_named_in_lockstep() {
    stopped_is_named("agent-1", "lockstep");
}

#[test]
fn a_stopped_agent_is_named_in_real_time() {
    stopped_is_named("agent-2", "realtime");
}

#[test]
fn a_stopped_plant_is_named_in_real_time() {
    stopped_is_named("plant", "realtime");
}

/// SIGSTOP, then SIGCONT after a second, under the hold policy: the run says it holds and
/// that the process is back, ends normally, and the recording holds every tick (lockstep:
/// verified bit for bit against a re-simulation).
fn held_and_resumed(role: &str, mode: &str) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let (code, text, _took, out) = inject(
        &format!("hold-{role}-{mode}"),
        role,
        Signal::SIGSTOP,
        Some(Duration::from_secs(1)),
        &["--mode", mode, "--on-fault", "hold"],
    );
    assert_eq!(code, Some(0), "{text}");
    assert!(
        text.contains(&format!("hmas: {role} (pid ")) && text.contains("holding the run"),
        "{text}"
    );
    assert!(
        text.contains(&format!("{role} is making progress again")),
        "{text}"
    );
    let said = verify(&out);
    assert!(!said.contains("stops at tick"), "{said}");
    if mode == "lockstep" {
        assert!(said.contains("/hmas/state 8001"), "{said}");
    }
}

#[test]
fn a_held_recorder_resumes_and_nothing_is_lost() {
    held_and_resumed("recorder", "lockstep");
}

#[test]
fn a_held_plant_resumes_and_nothing_is_lost() {
    held_and_resumed("plant", "lockstep");
}

#[test]
fn a_held_agent_resumes_in_real_time() {
    held_and_resumed("agent-0", "realtime");
}

/// SIGKILL: the run stops naming the process and the signal; the recording is finished — or,
/// when the recorder itself was killed, recovered by `hmas run` — and verifies as far as it
/// goes.
fn killed_is_named(role: &str) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let (code, text, took, out) = inject(&format!("kill-{role}"), role, Signal::SIGKILL, None, &[]);
    assert_eq!(code, Some(1), "{text}");
    let line = text
        .lines()
        .find(|l| l.contains("was killed by SIGKILL"))
        .unwrap_or_else(|| panic!("no kill named in:\n{text}"));
    assert!(line.starts_with(&format!("hmas: {role} (pid ")), "{line}");
    let how = if role == "recorder" {
        "is recovered: it holds ticks 0 to"
    } else {
        "is finished"
    };
    assert!(line.contains(how), "{line}");
    assert!(took < DETECTED_WITHIN, "{took:?}: {text}");
    let said = verify(&out);
    assert!(said.contains("the recording stops at tick"), "{said}");
}

#[test]
fn a_killed_recorder_is_named_and_its_file_recovered() {
    killed_is_named("recorder");
}

#[test]
fn a_killed_plant_is_named() {
    killed_is_named("plant");
}

#[test]
fn a_killed_coordinator_is_named() {
    killed_is_named("coordinator");
}
