//! Two machines on one: the multi-host mode (`hmas run SCENARIO --machines FILE --host NAME`, a
//! `bridge` process per host joining the hosts over zenoh) tested across a real network
//! boundary, with each host's iceoryx2 state apart, as on two computers.
//!
//! Each host is a Linux network namespace of its own (`hmas_bench::netns`: a veth pair between
//! them, host a at 10.77.0.1, host b at 10.77.0.2, `lo` up in both), and each host's `hmas run`
//! runs in a mount namespace of its own with a private tmpfs on `/dev/shm` and on `/tmp/hmas`:
//! neither host sees the other's shared memory, run directory or loopback, so nothing can pass
//! between them but the bridges' TCP. Paper-fig3 with agents 0-1 on host a (with the plant, the
//! coordinator and the recorder) and 2-3 on host b records what `hmas sim` does on every
//! deterministic channel, with either host started first; a host's bridge killed stops the
//! run, host a's `hmas run` names the host, and the recording is finished and verifies as far
//! as it goes; under `--on-fault agent=hold` host a holds for host b instead, and host b's part
//! started again rejoins with nothing lost.
//!
//! Making namespaces needs root, `ip` (iproute2), `unshare` and `mount` (util-linux): without them
//! each test says it is skipped and passes. CI runs as root. The recordings are written under
//! `CARGO_TARGET_TMPDIR`.

use hmas_bench::netns;
use hmas_tests::{
    assert_same_recording, assert_same_topics, cat, example_agent, hmas, hmas_bin, scenario,
    sim_record,
};
use nix::sys::signal::{kill, Signal};
use nix::unistd::Pid;
use std::io::Read;
use std::path::{Path, PathBuf};
use std::process::{Child, ExitStatus, Stdio};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Every wait of the runs' processes (`--timeout-ms`): generous, CI machines are slow.
const TIMEOUT_MS: &str = "20000";

/// The flags of every host's `hmas run` besides the launch, the host and the recording: both
/// hosts share this machine's CPUs, so no pinning (which would put both on CPU 0).
const RUN_FLAGS: [&str; 6] = [
    "--wait",
    "block",
    "--cpus",
    "unpinned",
    "--timeout-ms",
    TIMEOUT_MS,
];

/// The bound on a whole run of paper-fig3 over two hosts (30 000 ticks, a debug build, two
/// hosts' processes sharing this machine's CPUs): only a backstop, each process's own waits
/// end at `TIMEOUT_MS`.
const RUN_WITHIN: Duration = Duration::from_secs(600);

/// The bound on a run's getting going (its recording written to `GOING_BYTES`).
const GOING_WITHIN: Duration = Duration::from_secs(120);

/// The bytes of recording that show a run under way: its first chunks closed.
const GOING_BYTES: u64 = 100_000;

/// How long after a host's bridge is killed every host's `hmas run` must have ended: the
/// longest wait of a process (`TIMEOUT_MS`) and as much again for a loaded machine.
const LOST_WITHIN: Duration = Duration::from_secs(45);

/// The launch file of the tests: host a (the plant, the coordinator and the recorder) listens
/// at its address in its namespace; host b's bridge connects to it.
const LAUNCH: &str = r#"[[host]]
name = "a"
listen = "tcp/10.77.0.1:7447"
agents = "0-1"

[[host]]
name = "b"
agents = "2-3"
"#;

/// Whether test `name` is to be skipped here; says so on stderr if it is.
fn skipped(name: &str) -> bool {
    let Some(why) = netns::unsupported() else {
        return false;
    };
    eprintln!(
        "SKIPPED {name}: {why}; it needs root, `ip` (iproute2), `unshare` and `mount` \
         (util-linux) to make network and mount namespaces"
    );
    true
}

/// A fresh directory for test `tag`'s files under `CARGO_TARGET_TMPDIR`.
fn out_dir(tag: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR"))
        .join(format!("machines-{tag}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// The two hosts of a test, a and b ([`netns::Pair`]).
struct Machines {
    pair: netns::Pair,
}

impl Machines {
    /// Makes the hosts of test `tag`.
    fn new(tag: &str) -> Machines {
        let pair = netns::Pair::new(tag).expect("the test's namespaces can be made");
        Machines { pair }
    }

    /// Starts host `host`'s `hmas run` of `scenario` as `launch` says, recording to `out` if
    /// given (host a only), with `flags` besides [`RUN_FLAGS`].
    fn run(
        &self,
        host: &'static str,
        (scenario, launch): (&Path, &Path),
        out: Option<&Path>,
        flags: &[&str],
    ) -> Host {
        let mut c = self.pair.command(host, &hmas_bin());
        c.args(run_args(host, (scenario, launch), out, flags));
        spawn(host, c)
    }

    /// [`Machines::run`] with an agent from outside beside it in the host's namespaces: once
    /// the run has printed its id, `agent` (the Rust example agent) as agent 2, with the
    /// paper's law; the host's exit is its `hmas run`'s, after both ended.
    fn run_beside(
        &self,
        host: &'static str,
        (scenario, launch): (&Path, &Path),
        out: &Path,
        agent: &Path,
    ) -> Host {
        const BESIDE: &str = r#"hmas=$1 agent=$2 ids=$3; shift 3
"$hmas" "$@" > "$ids" &
run=$!
until [ -s "$ids" ]; do kill -0 $run 2>/dev/null || break; sleep 0.01; done
"$agent" --run "$(head -n 1 "$ids")" --agent 2 --max-speed 1e300 &
wait $run; code=$?
wait
exit $code"#;
        let ids = out.with_extension("id");
        let mut c = self.pair.command(host, Path::new("/bin/sh"));
        c.args(["-c", BESIDE, "sh"])
            .arg(hmas_bin())
            .arg(agent)
            .arg(&ids)
            .args(run_args(host, (scenario, launch), Some(out), &[]));
        spawn(host, c)
    }

    /// The pid of host `host`'s bridge: the one process named `hmas-bridge` in the host's
    /// network namespace (found by namespace, not by command line, which needs no knowledge of
    /// the bridge's arguments and cannot pick host a's); waits up to 10 s for it.
    fn bridge_of(&self, host: &str) -> Pid {
        let start = Instant::now();
        loop {
            let bridges: Vec<Pid> = self
                .pair
                .pids(host)
                .into_iter()
                .filter(|&p| netns::comm(p) == "hmas-bridge")
                .collect();
            match bridges[..] {
                [one] => return one,
                [] if start.elapsed() < Duration::from_secs(10) => {
                    std::thread::sleep(Duration::from_millis(20));
                }
                _ => panic!("host {host} runs {} bridges, not one", bridges.len()),
            }
        }
    }

    /// Nothing is left running on either host.
    fn assert_nothing_left(&self) {
        let left = self.pair.left();
        assert!(left.is_empty(), "left running: {left:?}");
    }
}

/// The arguments of host `host`'s `hmas run` of `scenario` as `launch` says, recording to
/// `out` if given, with `flags` besides [`RUN_FLAGS`].
fn run_args(
    host: &str,
    (scenario, launch): (&Path, &Path),
    out: Option<&Path>,
    flags: &[&str],
) -> Vec<String> {
    let mut args = vec![
        "run".to_owned(),
        scenario.display().to_string(),
        "--machines".to_owned(),
        launch.display().to_string(),
        "--host".to_owned(),
        host.to_owned(),
    ];
    if let Some(out) = out {
        args.extend(["--out".to_owned(), out.display().to_string()]);
    }
    args.extend(RUN_FLAGS.iter().chain(flags).map(|f| f.to_string()));
    args
}

/// Starts `c` as host `host`'s run, its stderr collected.
fn spawn(host: &'static str, mut c: std::process::Command) -> Host {
    let mut child = c
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .expect("`ip netns exec` starts");
    let stderr = Arc::new(Mutex::new(Vec::new()));
    let mut pipe = child.stderr.take().unwrap();
    let sink = Arc::clone(&stderr);
    std::thread::spawn(move || {
        let mut buf = [0u8; 4096];
        while let Ok(n @ 1..) = pipe.read(&mut buf) {
            sink.lock().unwrap().extend_from_slice(&buf[..n]);
        }
    });
    Host {
        name: host,
        child,
        status: None,
        stderr,
    }
}

/// One host's `hmas run`, its stderr collected as it comes. The pipe is shared by every process
/// the run starts (the bridge, the agents…), so it may stay open after `hmas run` ends: what
/// was read so far is what is looked at, never the pipe's end. Dropped while running, it is
/// killed (the processes it started are [`Machines`]' to kill).
struct Host {
    /// `a` or `b`.
    name: &'static str,
    /// `hmas run` (exec'd by `ip netns exec`, `unshare` and `sh` in turn).
    child: Child,
    /// Its exit status, once it has ended.
    status: Option<ExitStatus>,
    /// Everything it and its processes printed on stderr so far.
    stderr: Arc<Mutex<Vec<u8>>>,
}

impl Host {
    /// What it printed on stderr so far.
    fn stderr(&self) -> String {
        String::from_utf8_lossy(&self.stderr.lock().unwrap()).into_owned()
    }

    /// Its exit status if it has ended.
    fn poll(&mut self) -> Option<ExitStatus> {
        if self.status.is_none() {
            self.status = self
                .child
                .try_wait()
                .expect("the host's run can be waited for");
        }
        self.status
    }
}

impl Drop for Host {
    fn drop(&mut self) {
        if self.poll().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// Every host's exit status (or that it still runs) and stderr, and the log of the processes
/// of the run recording to `out` (`OUT.log`) if there is one: what a failure shows.
fn report(hosts: &mut [&mut Host], out: &Path) -> String {
    let mut text = String::new();
    for h in hosts.iter_mut() {
        let status = h
            .poll()
            .map_or_else(|| "still running".to_owned(), |s| s.to_string());
        text += &format!("\n--- host {} ({status}), stderr:\n{}", h.name, h.stderr());
    }
    let log = PathBuf::from(format!("{}.log", out.display()));
    if let Ok(l) = std::fs::read_to_string(&log) {
        text += &format!("\n--- {}:\n{l}", log.display());
    }
    text
}

/// Waits until every one of `hosts` has ended, `within` in all; their exit statuses in order.
/// Fails with [`report`] if one is still running then (the hosts and [`Machines`] are killed as
/// the test unwinds).
fn finish<const N: usize>(
    mut hosts: [&mut Host; N],
    within: Duration,
    out: &Path,
) -> [ExitStatus; N] {
    let start = Instant::now();
    while hosts.iter_mut().any(|h| h.poll().is_none()) {
        if start.elapsed() > within {
            panic!(
                "not every host's run ended within {within:?}:{}",
                report(&mut hosts, out)
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    hosts.map(|h| h.status.expect("it ended"))
}

/// Waits until the recording `out` has [`GOING_BYTES`] (the run is under way); fails with
/// [`report`] if a host's run ends first or it takes longer than [`GOING_WITHIN`].
fn wait_until_going(hosts: &mut [&mut Host], out: &Path) {
    let start = Instant::now();
    while std::fs::metadata(out).map_or(0, |m| m.len()) < GOING_BYTES {
        let ended = hosts.iter_mut().any(|h| h.poll().is_some());
        if ended || start.elapsed() > GOING_WITHIN {
            panic!(
                "the run did not get going ({} is not {GOING_BYTES} bytes after {:?}):{}",
                out.display(),
                start.elapsed(),
                report(hosts, out)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Paper-fig3, its launch file and where host a records it, in test `tag`'s directory; fails
/// early if the bridge is not built beside `hmas`.
fn setup(tag: &str) -> (PathBuf, PathBuf, PathBuf, PathBuf) {
    let bridge = hmas_bin().with_file_name("hmas-bridge");
    assert!(
        bridge.exists(),
        "{} is missing: run `cargo build --workspace --bins` first",
        bridge.display()
    );
    let dir = out_dir(tag);
    let launch = dir.join("hosts.toml");
    std::fs::write(&launch, LAUNCH).unwrap();
    let out = dir.join("run.mcap");
    (dir, scenario("paper-fig3.toml"), launch, out)
}

/// Agents 0-1 on host a, 2-3 on host b, b started first (its bridge waits for a's to listen):
/// both runs end well and the recording is `hmas sim`'s on every deterministic channel.
#[test]
fn paper_fig3_on_two_hosts_records_what_the_simulator_does() {
    if skipped("paper_fig3_on_two_hosts_records_what_the_simulator_does") {
        return;
    }
    let (dir, file, launch, out) = setup("fig3");
    let sim = dir.join("sim.mcap");
    sim_record(&file, &sim);
    let machines = Machines::new("fig3");
    let mut b = machines.run("b", (&file, &launch), None, &[]);
    let mut a = machines.run("a", (&file, &launch), Some(&out), &[]);
    let [sa, sb] = finish([&mut a, &mut b], RUN_WITHIN, &out);
    assert!(
        sa.success() && sb.success(),
        "a host's run failed:{}",
        report(&mut [&mut a, &mut b], &out)
    );
    assert_same_recording(&sim, &out);
    machines.assert_nothing_left();
}

/// Agent 2, one of host a's, is a process of the user's own (the machines file's `external`):
/// the Rust example agent with the paper's law, started in host a's namespaces beside its
/// `hmas run`. Both hosts' runs end well, the agents move as `hmas sim` moves them, and the
/// recording says what agent 2 declared.
#[test]
fn an_agent_from_outside_joins_the_first_hosts_run() {
    if skipped("an_agent_from_outside_joins_the_first_hosts_run") {
        return;
    }
    let (dir, _, _, out) = setup("external");
    let file = hmas_tests::short_fig3(&dir, 2.0);
    let launch = dir.join("external.toml");
    let theirs = LAUNCH.replace(
        "agents = \"0-1\"",
        "agents = \"0-1\"\nexternal = [\"agent:2\"]",
    );
    std::fs::write(&launch, theirs).unwrap();
    let sim = dir.join("sim.mcap");
    sim_record(&file, &sim);
    let machines = Machines::new("external");
    let mut b = machines.run("b", (&file, &launch), None, &[]);
    let mut a = machines.run_beside("a", (&file, &launch), &out, &example_agent());
    let [sa, sb] = finish([&mut a, &mut b], RUN_WITHIN, &out);
    let said = report(&mut [&mut a, &mut b], &out);
    assert!(sa.success() && sb.success(), "a host's run failed:{said}");
    assert!(said.contains("agent 2 (saturated (Rust example)"), "{said}");
    assert_same_topics(
        &sim,
        &out,
        &["/hmas/state", "/hmas/metrics", "/hmas/events"],
    );
    let info = hmas(&["replay", "info", out.to_str().unwrap()]);
    let info = String::from_utf8_lossy(&info.stdout);
    assert!(info.contains("agent 2: saturated (Rust example)"), "{info}");
    machines.assert_nothing_left();
}

/// Host a started first this time; once the run is under way host b's bridge is killed
/// (SIGKILL): every host's run ends, failing, host a's naming host b, and its recording is
/// finished (its summary reads) and verifies as far as it goes.
#[test]
fn killing_a_hosts_bridge_stops_the_run_and_names_the_host() {
    if skipped("killing_a_hosts_bridge_stops_the_run_and_names_the_host") {
        return;
    }
    let (_, file, launch, out) = setup("kill");
    let machines = Machines::new("kill");
    let mut a = machines.run("a", (&file, &launch), Some(&out), &[]);
    let mut b = machines.run("b", (&file, &launch), None, &[]);
    wait_until_going(&mut [&mut a, &mut b], &out);
    let bridge = machines.bridge_of("b");
    kill(bridge, Signal::SIGKILL).expect("host b's bridge can be killed");
    let [sa, sb] = finish([&mut a, &mut b], LOST_WITHIN, &out);
    let text = report(&mut [&mut a, &mut b], &out);
    assert!(!sa.success(), "host a's run did not fail:{text}");
    assert!(!sb.success(), "host b's run did not fail:{text}");
    assert!(
        a.stderr().contains("host b"),
        "host a's run does not name host b:{text}"
    );
    let path = out.to_str().unwrap();
    let info = hmas(&["replay", "info", path]);
    assert!(
        info.status.success(),
        "the recording is not finished: {}{text}",
        String::from_utf8_lossy(&info.stderr)
    );
    let v = hmas(&["replay", "verify", path]);
    let said = String::from_utf8_lossy(&v.stdout);
    assert!(
        v.status.success(),
        "verify: {}{said}{text}",
        String::from_utf8_lossy(&v.stderr)
    );
    assert!(said.contains("the recording stops at tick"), "{said}");
    machines.assert_nothing_left();
}

/// Waits until host `h`'s stderr says `words`, [`LOST_WITHIN`] at most; fails with
/// [`report`] if it ends first or does not say it in time.
fn wait_until_said(h: &mut Host, words: &str, out: &Path) {
    let start = Instant::now();
    while !h.stderr().contains(words) {
        if h.poll().is_some() || start.elapsed() > LOST_WITHIN {
            let name = h.name;
            panic!(
                "host {name} did not say `{words}`:{}",
                report(&mut [h], out)
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// Under `--on-fault agent=hold` (and `--mode mode`), host b's bridge killed once the run is
/// under way: host b's run ends (a death stops it there), host a's says it holds for host b and
/// goes on waiting (lockstep) or running without it (real time); host b's part started again
/// rejoins, host a's says so, both end well, and the recording verifies with the hold and the
/// resume, naming host b, as its only fault events. Returns the recording.
fn held_for(tag: &str, mode: &str) -> (PathBuf, PathBuf) {
    let (dir, file, launch, out) = setup(tag);
    let machines = Machines::new(tag);
    let flags = ["--mode", mode];
    let hold = ["--on-fault", "agent=hold", "--mode", mode];
    let mut a = machines.run("a", (&file, &launch), Some(&out), &hold);
    let mut b = machines.run("b", (&file, &launch), None, &flags);
    wait_until_going(&mut [&mut a, &mut b], &out);
    kill(machines.bridge_of("b"), Signal::SIGKILL).expect("host b's bridge can be killed");
    let [sb] = finish([&mut b], LOST_WITHIN, &out);
    assert!(
        !sb.success(),
        "host b's run did not fail:{}",
        report(&mut [&mut b], &out)
    );
    wait_until_said(&mut a, "holding the run for it", &out);
    let mut again = machines.run("b", (&file, &launch), None, &flags);
    let [sa, sb] = finish([&mut a, &mut again], RUN_WITHIN, &out);
    let text = report(&mut [&mut a, &mut again], &out);
    assert!(sa.success() && sb.success(), "a host's run failed:{text}");
    assert!(a.stderr().contains("host b is back in the run"), "{text}");
    let v = hmas(&["replay", "verify", out.to_str().unwrap()]);
    let said = String::from_utf8_lossy(&v.stdout);
    assert!(
        v.status.success(),
        "verify: {}{said}",
        String::from_utf8_lossy(&v.stderr)
    );
    assert!(!said.contains("stops at tick"), "{said}");
    let faults = fault_events(&out);
    assert!(
        matches!(&faults[..], [(h, why), (r, back)] if h == "hold" && r == "resume"
            && why.starts_with("host b left the run") && back.starts_with("host b is back")),
        "{faults:?}"
    );
    machines.assert_nothing_left();
    (dir, out)
}

/// Lockstep: the held run loses nothing; its recording is `hmas sim`'s on every channel but
/// the events.
#[test]
fn a_host_held_for_rejoins_and_the_run_loses_nothing() {
    if skipped("a_host_held_for_rejoins_and_the_run_loses_nothing") {
        return;
    }
    let (dir, out) = held_for("hold", "lockstep");
    let sim = dir.join("sim.mcap");
    sim_record(&scenario("paper-fig3.toml"), &sim);
    assert_same_topics(
        &sim,
        &out,
        &["/hmas/state", "/hmas/metrics", "/foxglove/scene"],
    );
}

/// Real time: the run goes on without host b's agents while it is gone (their controls are
/// misses) and with them once it is back, to the horizon.
#[test]
fn a_host_held_for_in_real_time_rejoins_and_the_run_ends_at_the_horizon() {
    if skipped("a_host_held_for_in_real_time_rejoins_and_the_run_ends_at_the_horizon") {
        return;
    }
    let (_, out) = held_for("hold-rt", "realtime");
    let states = hmas_tests::recorded(&out, "/hmas/state").len();
    assert_eq!(
        states, 30_001,
        "paper-fig3 has 30 001 states to its horizon"
    );
}

/// The fault events of recording `out` (`replay cat`): each one's action and reason.
fn fault_events(out: &Path) -> Vec<(String, String)> {
    let text = |e: &serde_json::Value, k: &str| e[k].as_str().unwrap_or_default().to_owned();
    cat(out, "/hmas/events")
        .iter()
        .filter(|e| e["cause"] == "fault")
        .map(|e| (text(e, "event"), text(e, "reason")))
        .collect()
}

/// `hmas bench --hosts` (a short one): it makes its own two hosts, measures the floor and both
/// runs, and reports each as percentiles in µs that are there and ordered.
#[test]
fn bench_hosts_measures_the_floor_and_both_runs() {
    if skipped("bench_hosts_measures_the_floor_and_both_runs") {
        return;
    }
    let o = hmas(&[
        "bench", "--hosts", "--ticks", "500", "--rounds", "1", "--json",
    ]);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{err}");
    let r: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(
        (r["agents"].as_u64(), r["remote"].as_str()),
        (Some(4), Some("2-3")),
        "{r}"
    );
    let rounds = r["rounds"].as_array().expect("rounds");
    assert_eq!(rounds.len(), 1, "{r}");
    for what in ["floor_rtt_us", "one_host_loop_us", "two_hosts_loop_us"] {
        let p = &rounds[0][what];
        let q: Vec<f64> = ["p50", "p90", "p99", "max"]
            .iter()
            .map(|k| p[k].as_f64().unwrap_or(f64::NAN))
            .collect();
        assert!(
            q[0] > 0.0 && q.windows(2).all(|w| w[0] <= w[1]),
            "{what}: {p}"
        );
    }
    assert!(err.contains("round 1 of 1: zenoh round trip p50"), "{err}");
}
