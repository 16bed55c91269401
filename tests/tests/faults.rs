//! Faults injected into real runs (real processes, real iceoryx2): SIGSTOP, SIGSTOP then
//! SIGCONT, and SIGKILL of each role, in lockstep and in real time, under each policy. Each
//! case checks the exit status, the message naming the right process, detection within a loose
//! bound (the measured figures are in RELIABILITY.md), what the recording holds (`replay
//! verify` on it) and that nothing is left: no shared memory, no run directory, no process.
//! Every fault and what was done about it is an event (cause fault) in the recording.
//! The cases run one after another (a lock), so one run's load does not delay another's beats.

use hmas_tests::{assert_nothing_left, cat, hmas, scenario, wait_for_recording, Running};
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

/// The fault events of `out` (cause fault): action and reason; every one noted, from a
/// formation of the run, to none.
fn faults(out: &Path) -> Vec<(String, String)> {
    cat(out, "/hmas/events")
        .into_iter()
        .filter(|e| e["cause"] == "fault")
        .map(|e| {
            assert_eq!(e["outcome"], "noted", "{e}");
            assert_eq!(
                (&e["from"], &e["to"]),
                (&"square".into(), &"".into()),
                "{e}"
            );
            let text = |k: &str| e[k].as_str().unwrap().to_string();
            (text("event"), text("reason"))
        })
        .collect()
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
    wait_for_recording(&out, 100_000);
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
    let f = faults(&out);
    assert!(
        matches!(&f[..], [(stop, why)] if stop == "stop" && why.starts_with(&format!("{role} (pid ")) && why.contains("stopped making progress")),
        "{f:?}"
    );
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

/// SIGSTOP, then SIGCONT after `held`, under the hold policy: the run says it holds and
/// that the process is back, ends normally, and the recording holds every tick (lockstep:
/// verified bit for bit against a re-simulation; real time: every tick there, in order, none
/// dropped — a held recorder catches up from the plant's deep `record` buffer).
fn held_and_resumed(role: &str, mode: &str, held: Duration) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let (code, text, _took, out) = inject(
        &format!("hold-{role}-{mode}-{}", held.as_secs()),
        role,
        Signal::SIGSTOP,
        Some(held),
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
    assert!(said.contains("/hmas/state 8001"), "{said}");
    assert!(!said.contains("dropped"), "{said}");
    if mode == "lockstep" {
        assert!(said.contains("and 2 fault event(s)"), "{said}");
    }
    let f = faults(&out);
    assert!(
        matches!(&f[..], [(hold, a), (resume, b)] if hold == "hold" && resume == "resume"
            && a.starts_with(&format!("{role} (pid ")) && b.starts_with(&format!("{role} is making progress again"))),
        "{f:?}"
    );
}

#[test]
fn a_held_recorder_resumes_and_nothing_is_lost() {
    held_and_resumed("recorder", "lockstep", Duration::from_secs(1));
}

#[test]
fn a_held_plant_resumes_and_nothing_is_lost() {
    held_and_resumed("plant", "lockstep", Duration::from_secs(1));
}

#[test]
fn a_held_agent_resumes_in_real_time() {
    held_and_resumed("agent-0", "realtime", Duration::from_secs(1));
}

/// A recorder held 1 s, then 3 s, in real time at 1 kHz loses no tick (it lost 1 000 and
/// 2 993 before the recorder read the plant's deep buffer).
#[test]
fn a_recorder_held_in_real_time_loses_nothing() {
    for held in [1, 3] {
        held_and_resumed("recorder", "realtime", Duration::from_secs(held));
    }
}

/// A recorder stopped in real time under the stop policy leaves a file of every tick up to
/// where the run stopped: verify holds it to be a prefix with no tick missing (it was ticks 0
/// to 1863, then 94 missing, then 1958 to 1964).
#[test]
fn a_recorder_stopped_in_real_time_leaves_a_gap_free_prefix() {
    stopped_is_named("recorder", "realtime");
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
    // A killed recorder records nothing more; any other death is in the recording.
    let f = faults(&out);
    if role == "recorder" {
        assert!(f.is_empty(), "{f:?}");
    } else {
        assert!(
            matches!(&f[..], [(stop, why)] if stop == "stop" && why.contains("was killed by SIGKILL")),
            "{f:?}"
        );
    }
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

/// An agent killed (SIGKILL) or stopped (SIGSTOP) in real time under `--on-fault restart`: it
/// is started again, says so, and rejoins — the run ends well, the recording holds the
/// restart, the gap shows as misses, and once back the agent answers again (far fewer misses
/// than ticks after the restart, which a missing agent would miss every one of).
fn restarted_in_real_time(signal: Signal) {
    let _one = ONE.lock().unwrap_or_else(|e| e.into_inner());
    let (code, text, _took, out) = inject(
        &format!("restart-{signal}"),
        "agent-1",
        signal,
        None,
        &[
            "--mode",
            "realtime",
            "--speed",
            "2",
            "--on-fault",
            "restart",
        ],
    );
    assert_eq!(code, Some(0), "{text}");
    assert!(text.contains("started it again as pid"), "{text}");
    let said = verify(&out);
    assert!(said.contains("a real-time run"), "{said}");
    let f = faults(&out);
    let [(restart, why)] = &f[..] else {
        panic!("{f:?}")
    };
    assert_eq!(restart, "restart");
    assert!(why.starts_with("agent-1 (pid "), "{why}");
    let at = cat(&out, "/hmas/events")
        .iter()
        .find(|e| e["cause"] == "fault")
        .map(|e| e["tick"].as_u64().unwrap())
        .unwrap();
    let latency = cat(&out, "/hmas/latency");
    let misses = |e: &serde_json::Value| e["misses"].as_u64().unwrap_or(0);
    let before = latency
        .iter()
        .find(|l| l["tick"].as_u64() >= Some(at))
        .map(misses)
        .unwrap();
    let last = latency.last().unwrap();
    let after_ticks = last["tick"].as_u64().unwrap() - at;
    assert!(before > 0, "the gap before tick {at} shows no miss");
    assert!(
        (misses(last) - before) * 2 < after_ticks,
        "{} misses in the {after_ticks} ticks after the restart at tick {at}: the agent did not rejoin",
        misses(last) - before
    );
}

#[test]
fn a_killed_agent_is_restarted_in_real_time() {
    restarted_in_real_time(Signal::SIGKILL);
}

#[test]
fn a_stopped_agent_is_restarted_in_real_time() {
    restarted_in_real_time(Signal::SIGSTOP);
}

/// Policies a run cannot have are refused before anything starts, saying why.
#[test]
fn impossible_policies_are_refused() {
    let file = scenario("paper-fig3.toml");
    let file = file.to_str().unwrap();
    for (policy, why) in [
        ("plant=restart", "only agents restart"),
        ("restart", "restart is for real time"),
        ("agent=pause", "unknown policy `pause`"),
        ("robot=stop", "unknown role `robot`"),
    ] {
        let r = hmas(&["run", file, "--on-fault", policy]);
        let err = String::from_utf8_lossy(&r.stderr);
        assert!(!r.status.success() && err.contains(why), "{policy}: {err}");
        assert!(!err.contains("hmas: run "), "{policy} started a run: {err}");
    }
}
