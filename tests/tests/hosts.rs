//! Agent hosts (`hmas run --agents-per-process K`): several agents in one process, over real
//! iceoryx2, record the same bytes as `hmas sim` on every deterministic channel — on
//! paper-fig1 for K = 1, 2 and N, and on a generated ring of 256 agents (a short horizon)
//! with hosts of 16 and of all 256; a host is named and placed as one process; a link that
//! cannot host several agents, or a host of none, is refused before anything starts; an explicit
//! layout (`--hosts 0-1@0,2-3@1`) runs each host on its CPUs and records the same bytes.

use hmas_tests::{assert_nothing_left, assert_same_recording, hmas, scenario, sim_record, Running};
use std::path::{Path, PathBuf};

fn out_dir(tag: &str) -> PathBuf {
    hmas_tests::out_dir("hosts", tag)
}

/// Runs `file` as processes with `k` agents a process and checks the recording against
/// `sim`'s; the run's summary names how many processes ran.
fn run_hosted(file: &Path, sim: &Path, dir: &Path, k: usize, processes: usize) {
    let out = dir.join(format!("run-k{k}.mcap"));
    let k_arg = k.to_string();
    let run = Running::start(&[
        file.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--agents-per-process",
        &k_arg,
        "--wait",
        "block",
        "--cpus",
        "unpinned",
        "--timeout-ms",
        "60000",
    ]);
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert!(status.success(), "K = {k}: {text}");
    assert!(
        text.contains(&format!("with {processes} processes")),
        "K = {k}: expected {processes} processes in {text}"
    );
    assert_same_recording(sim, &out);
    assert_nothing_left(&id);
}

#[test]
fn paper_fig1_with_one_two_and_every_agent_a_process_equals_sim() {
    let dir = out_dir("fig1");
    let file = scenario("paper-fig1.toml");
    let sim = dir.join("sim.mcap");
    sim_record(&file, &sim);
    // Four agents: plant, coordinator, recorder and 4, 2 or 1 hosts.
    for (k, processes) in [(1, 7), (2, 5), (4, 4)] {
        run_hosted(&file, &sim, &dir, k, processes);
    }
}

#[test]
fn a_ring_of_256_agents_in_hosts_of_16_and_of_256_equals_sim() {
    let dir = out_dir("ring256");
    let (text, model) = hmas_bench::scenario::generate(256, 20).unwrap();
    assert_eq!(model.agents(), 256);
    let file = dir.join("ring-256.toml");
    std::fs::write(&file, text).unwrap();
    let sim = dir.join("sim.mcap");
    sim_record(&file, &sim);
    for (k, processes) in [(16, 19), (256, 4)] {
        run_hosted(&file, &sim, &dir, k, processes);
    }
}

#[test]
fn hosts_over_unix_sockets_and_hosts_of_none_are_refused_before_anything_starts() {
    let none = hmas(&[
        "run",
        scenario("paper-fig1.toml").to_str().unwrap(),
        "--agents-per-process",
        "0",
    ]);
    assert!(!none.status.success());
    let err = String::from_utf8_lossy(&none.stderr);
    assert!(err.contains("`0` is no number of agents"), "{err}");
    let o = hmas(&[
        "run",
        scenario("paper-fig1.toml").to_str().unwrap(),
        "--link",
        "uds",
        "--agents-per-process",
        "2",
    ]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("--agents-per-process 2") && err.contains("--link iceoryx2"),
        "{err}"
    );
}

/// `--hosts`: each host pinned where the layout says (seen in a real-time run, long enough to
/// look), and in lockstep the recording is `hmas sim`'s; a layout that leaves an agent out is
/// refused before anything starts.
#[test]
fn an_explicit_layout_pins_each_host_and_equals_sim() {
    let dir = out_dir("layout");
    let file = scenario("paper-fig1.toml");
    let layout = ["--hosts", "0-1@0,2-3@1"];
    let run = Running::start(&[
        file.to_str().unwrap(),
        layout[0],
        layout[1],
        "--mode",
        "realtime",
        "--speed",
        "8",
    ]);
    let host = (0..200)
        .find_map(|_| {
            let pid = run.pid_of(&["hmas-agent", "--index 2-3"]);
            if pid.is_none() {
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            pid
        })
        .expect("the host of agents 2 and 3 runs");
    let status = std::fs::read_to_string(format!("/proc/{host}/status")).unwrap();
    let allowed = status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(str::trim);
    assert_eq!(allowed, Some("1"), "{status}");
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert!(status.success(), "{text}");
    // Plant, coordinator and the two hosts.
    assert!(text.contains("with 4 processes"), "{text}");
    assert_nothing_left(&id);

    let sim = dir.join("sim.mcap");
    sim_record(&file, &sim);
    let out = dir.join("run.mcap");
    let run = Running::start(&[
        file.to_str().unwrap(),
        layout[0],
        layout[1],
        "--out",
        out.to_str().unwrap(),
    ]);
    let id = run.id.clone();
    let (status, text) = run.finish();
    assert!(status.success(), "{text}");
    assert_same_recording(&sim, &out);
    assert_nothing_left(&id);

    let gap = hmas(&["run", file.to_str().unwrap(), "--hosts", "0-1,3"]);
    assert!(!gap.status.success());
    let err = String::from_utf8_lossy(&gap.stderr);
    assert!(err.contains("agent 2 is in no host"), "{err}");
}

/// A scenario's `[launch]` lays the agents out when the command line does not; a layout there
/// that is wrong is refused naming the file and the field.
#[test]
fn a_scenarios_launch_section_lays_out_the_agents_unless_the_command_line_does() {
    let dir = out_dir("launch");
    // Paper-fig1 up to its second event (the later triggers left out): the layout is what is
    // looked at.
    let trigger_at = |l: &str| {
        let at = l.split(", at = ").nth(1)?;
        at.trim_end_matches([' ', '}', ',']).parse::<f64>().ok()
    };
    let text: String = std::fs::read_to_string(scenario("paper-fig1.toml"))
        .unwrap()
        .replace("duration = 24.0", "duration = 2.5")
        .lines()
        .filter(|l| trigger_at(l).is_none_or(|t| t < 2.5))
        .map(|l| format!("{l}\n"))
        .collect();
    let with = |name: &str, launch: &str| {
        let f = dir.join(name);
        std::fs::write(&f, format!("{text}\n[launch]\n{launch}\n")).unwrap();
        f
    };
    let processes = |file: &Path, extra: &[&str]| {
        let mut args = vec![file.to_str().unwrap()];
        args.extend_from_slice(extra);
        let run = Running::start(&args);
        let id = run.id.clone();
        let (status, text) = run.finish();
        assert!(status.success(), "{text}");
        assert_nothing_left(&id);
        text
    };
    let one_host = with("one-host.toml", "agents_per_process = 4");
    // Plant, coordinator and one host of the four agents.
    let text = processes(&one_host, &[]);
    assert!(text.contains("with 3 processes"), "{text}");
    let text = processes(&one_host, &["--agents-per-process", "2"]);
    assert!(text.contains("with 4 processes"), "{text}");
    let text = processes(&with("layout.toml", "hosts = \"0-2,3\""), &[]);
    assert!(text.contains("with 4 processes"), "{text}");

    for (name, launch, says) in [
        (
            "gap.toml",
            "hosts = \"0-1,3\"",
            "launch.hosts = \"0-1,3\": agent 2 is in no host",
        ),
        (
            "zero.toml",
            "agents_per_process = 0",
            "launch.agents_per_process",
        ),
        (
            "both.toml",
            "agents_per_process = 2\nhosts = \"0-3\"",
            "not both",
        ),
        ("typo.toml", "agents_per_proces = 2", "agents_per_proces"),
    ] {
        let f = with(name, launch);
        let o = hmas(&["run", f.to_str().unwrap()]);
        assert!(!o.status.success(), "{name}");
        let err = String::from_utf8_lossy(&o.stderr);
        assert!(err.contains(name) && err.contains(says), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
    }
}
