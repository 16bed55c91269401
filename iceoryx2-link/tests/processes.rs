//! Real processes on iceoryx2: a ping-pong of 1000 round trips between this test and a child
//! process, and the cleanup of a run whose process was SIGKILLed.
//!
//! The child roles are tests of this same binary that do nothing unless an environment
//! variable names their job; the parent starts `current_exe() --exact <role> --nocapture`
//! with that variable set. No timing is asserted; timeouts are generous.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use hmas_iceoryx2::pingpong::{self, Settings};
use hmas_iceoryx2::run::{prefix, Leftovers, SHM_DIR};
use hmas_iceoryx2::services::{Bus, Limits, Ready};
use hmas_plumbing::run::cleanup_stale;
use hmas_plumbing::Run;
use hmas_runtime::wait::{WaitStrategy, Waiting};

/// What the test's ports wait with.
fn waiting() -> Waiting {
    Waiting::new(WaitStrategy::Block, Duration::from_secs(10))
}

/// A new run under `base`, whose iceoryx2 leftovers go with it.
fn create(base: &Path) -> Run {
    Run::create(base, &Leftovers).unwrap()
}

const ROLE: &str = "HMAS_BUS_TEST_ROLE";
const RUN: &str = "HMAS_BUS_TEST_RUN";
const BASE: &str = "HMAS_BUS_TEST_BASE";
const WAIT: &str = "HMAS_BUS_TEST_WAIT";

/// A base of its own for test `tag`, short: iceoryx2 puts its listeners' sockets under it,
/// and a socket's path may hold at most 108 bytes (a longer base fails every listener with
/// `ResourceCreationFailed`).
fn base(tag: &str) -> PathBuf {
    std::env::temp_dir().join(format!("hmas-ice-{tag}-{}", std::process::id()))
}

fn child(role: &str) -> Command {
    let mut c = Command::new(std::env::current_exe().unwrap());
    c.args(["--exact", role, "--nocapture", "--test-threads", "1"]);
    c.env(ROLE, role);
    c
}

fn files_under(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                out.extend(files_under(&p));
            } else {
                out.push(p);
            }
        }
    }
    out
}

fn shm_with(prefix: &str) -> Vec<String> {
    std::fs::read_dir(SHM_DIR)
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(prefix))
        .collect()
}

/// The pong role (a no-op unless started by [`ping_pong_between_processes`]).
#[test]
fn role_pong() {
    if std::env::var(ROLE).as_deref() != Ok("role_pong") {
        return;
    }
    let base = PathBuf::from(std::env::var(BASE).unwrap());
    let run = Run::join(&base, &std::env::var(RUN).unwrap()).unwrap();
    let settings = Settings {
        wait: std::env::var(WAIT).unwrap().parse().unwrap(),
        timeout: Duration::from_secs(60),
        ..Settings::default()
    };
    pingpong::pong(&run, &settings).unwrap();
}

#[test]
fn ping_pong_between_processes() {
    let base = base("pingpong");
    cleanup_stale(&base, &Leftovers).unwrap();
    for wait in [
        WaitStrategy::Block,
        WaitStrategy::SpinThenBlock { spins: 100 },
        WaitStrategy::Yield,
    ] {
        let run = create(&base);
        let prefix = prefix(run.id());
        let mut pong = child("role_pong")
            .env(RUN, run.id())
            .env(BASE, &base)
            .env(WAIT, wait.to_string())
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        let settings = Settings {
            rounds: 1000,
            warmup: 10,
            wait,
            timeout: Duration::from_secs(60),
        };
        let stats = pingpong::ping(&run, &settings);
        let status = pong.wait().unwrap();
        let stats = stats.unwrap();
        assert!(status.success(), "pong: {status}");
        assert_eq!(stats.n, 1000);
        eprintln!("{wait}: {stats}");
        // Every node of the run is gone: iceoryx2 removed its files, in /dev/shm (but for its
        // persistent per-prefix node counter `…_node.0_10_0.global_mgmt`) and under the root
        // path (only the run's owner file is left there).
        let shm: Vec<_> = shm_with(&prefix)
            .into_iter()
            .filter(|n| !n.ends_with(".global_mgmt"))
            .collect();
        assert_eq!(shm, Vec::<String>::new(), "{wait}");
        let left: Vec<_> = files_under(run.root())
            .into_iter()
            .filter(|p| p.file_name().unwrap() != "owner")
            .collect();
        assert_eq!(left, Vec::<PathBuf>::new(), "{wait}");
        let root = run.root().to_owned();
        drop(run);
        assert!(!root.exists());
        assert_eq!(shm_with(&prefix), Vec::<String>::new(), "{wait}");
    }
    let _ = std::fs::remove_dir_all(&base);
}

/// A process that creates a run with every service, reports, then waits to be killed (a no-op
/// unless started by [`cleanup_removes_a_killed_run`]).
#[test]
fn role_victim() {
    if std::env::var(ROLE).as_deref() != Ok("role_victim") {
        return;
    }
    let base = PathBuf::from(std::env::var(BASE).unwrap());
    let run = create(&base);
    let bus = Bus::new(&run, "victim", Limits::for_agents(3), waiting()).unwrap();
    let _ports = (
        bus.state_publisher().unwrap(),
        bus.state_subscriber().unwrap(),
        bus.control_publisher(3).unwrap(),
        bus.control_subscriber().unwrap(),
        bus.mode_publisher().unwrap(),
        bus.mode_subscriber().unwrap(),
        bus.events_publisher().unwrap(),
        bus.events_subscriber().unwrap(),
        bus.trigger_server().unwrap(),
        bus.trigger_client().unwrap(),
        bus.notifier(Ready::State).unwrap(),
        bus.listener(Ready::Control).unwrap(),
    );
    println!("RUN {}", run.id());
    std::thread::sleep(Duration::from_secs(120));
}

#[test]
fn cleanup_removes_a_killed_run() {
    let base = base("cleanup");
    let mut victim = child("role_victim")
        .env(BASE, &base)
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut id = None;
    for line in BufReader::new(victim.stdout.take().unwrap()).lines() {
        // libtest may print `test role_victim ... ` ahead of the line.
        let line = line.unwrap();
        if let Some(at) = line.find("RUN ") {
            id = Some(line[at + 4..].trim().to_owned());
            break;
        }
    }
    let id = id.expect("the victim reports its run");
    let prefix = format!("hmas_{id}_");
    // While the victim lives, cleanup leaves its run alone.
    let report = cleanup_stale(&base, &Leftovers).unwrap();
    assert!(report.runs.is_empty(), "{report:?}");
    assert!(!shm_with(&prefix).is_empty());
    victim.kill().unwrap(); // SIGKILL: no destructor runs
    victim.wait().unwrap();
    assert!(
        !shm_with(&prefix).is_empty(),
        "a killed run leaves shared memory"
    );
    let report = cleanup_stale(&base, &Leftovers).unwrap();
    assert_eq!(report.runs, vec![id.clone()]);
    assert!(report.dead_nodes >= 1, "{report:?}");
    assert_eq!(shm_with(&prefix), Vec::<String>::new());
    assert!(!base.join(&id).exists());
    let _ = std::fs::remove_dir_all(&base);
}

/// The start barrier counts the run's processes that announced, not the ports: an observer
/// subscribed to `state` early does not stand in for a process whose ports are not up.
#[test]
fn the_start_barrier_waits_for_announced_processes_not_observers() {
    let base = base("barrier");
    let run = create(&base);
    let limits = Limits::for_agents(1);
    let plant = Bus::new(&run, "plant", limits.clone(), waiting()).unwrap();
    let observer = Bus::new(&run, "observer", limits.clone(), waiting()).unwrap();
    let _observing = observer.state_subscriber().unwrap();
    let short = Duration::from_millis(200);
    let e = plant.await_peers(1, short).unwrap_err().to_string();
    assert!(e.contains("0 of 1 processes") && e.contains("none"), "{e}");
    let agent = Bus::new(&run, "agent-0", limits, waiting()).unwrap();
    let _ports = (
        agent.control_publisher(1).unwrap(),
        agent.state_subscriber().unwrap(),
    );
    agent.announce().unwrap();
    plant.await_peers(1, Duration::from_secs(10)).unwrap();
    let e = plant.await_peers(2, short).unwrap_err().to_string();
    assert!(
        e.contains("1 of 2 processes") && e.contains("agent-0"),
        "{e}"
    );
    // The second barrier counts those that took State(0), apart from the first.
    let e = plant.await_attached(1, short).unwrap_err().to_string();
    assert!(e.contains("0 of 1 processes took State(0) (none)"), "{e}");
    agent.attached().unwrap();
    plant.await_attached(1, Duration::from_secs(10)).unwrap();
    drop((_ports, agent, _observing, observer, plant));
    assert!(run.close().is_empty());
    let _ = std::fs::remove_dir_all(&base);
}

/// A blocking wait's sleep with less than 1 µs to go still ends: iceoryx2 0.10's listener takes
/// a timeout under 1 µs for none (`SO_RCVTIMEO` of zero: `timed_wait` of 500 ns with no
/// notification coming never ends, seen here), so every sleep is at least 1 µs
/// (`hmas_runtime::wait::slice`).
#[test]
fn a_wait_with_under_a_microsecond_left_times_out() {
    let base = base("slice");
    let dir = base.clone();
    let (tx, rx) = std::sync::mpsc::channel();
    // The iceoryx2 ports stay on the thread that made them.
    std::thread::spawn(move || {
        let run = create(&dir);
        let bus = Bus::new(&run, "waiter", Limits::for_agents(1), waiting()).unwrap();
        let listener = bus.listener(Ready::Control).unwrap();
        let left = hmas_runtime::wait::slice(Duration::from_nanos(500));
        let _ = tx.send(listener.timed_wait(|_| {}, left).is_ok());
    });
    // A wait that hangs fails the test here; one that ends must say it timed out.
    let ended = rx.recv_timeout(Duration::from_secs(10));
    let _ = std::fs::remove_dir_all(&base);
    assert_eq!(
        ended,
        Ok(true),
        "the sleep with 500 ns left did not end within 10 s"
    );
}
