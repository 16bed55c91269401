//! Agents from outside (docs/protocol.md): a process hmas did not start takes an agent's
//! place. Here it is the Rust example of the `hmas-agent` crate (`agent/examples/saturated.rs`,
//! a real process of its own, joining through `hmas_agent::outside`), as agent 2 of a short
//! paper-fig3 run; the Python package's own tests (tests/python/test_external_agent.py) cover
//! the bad inputs, from processes that misbehave on purpose.

use hmas_tests::{
    cat, example_agent, hmas, out_dir, recorded, scenario, short_fig3, sim_record, Running,
};
use std::path::Path;
use std::process::Command;

/// Runs `scenario` with agent 2 from outside, the example agent given `max_speed`, into
/// `out`; what `hmas run` printed, and the example's exit.
fn run_with_example(scenario: &Path, out: &Path, max_speed: &str) -> String {
    let run = Running::start(&[
        scenario.to_str().unwrap(),
        "--external",
        "agent:2",
        "--out",
        out.to_str().unwrap(),
    ]);
    let agent = Command::new(example_agent())
        .args(["--run", &run.id, "--agent", "2", "--max-speed", max_speed])
        .output()
        .unwrap();
    let (status, text) = run.finish();
    assert!(
        agent.status.success(),
        "the example agent: {}",
        String::from_utf8_lossy(&agent.stderr)
    );
    assert!(status.success(), "hmas run: {text}");
    assert!(text.contains("agent 2 (saturated (Rust example)"), "{text}");
    text
}

/// The positions of every state of recording `out`, as `replay cat` prints them.
fn positions(out: &Path) -> Vec<serde_json::Value> {
    cat(out, "/hmas/state")
        .iter()
        .map(|s| {
            serde_json::json!(s["agents"]
                .as_array()
                .unwrap()
                .iter()
                .map(|a| a["x"].clone())
                .collect::<Vec<_>>())
        })
        .collect()
}

#[test]
fn the_paper_law_from_outside_moves_the_agents_as_hmas_sim_does() {
    let dir = out_dir("outside", "paper");
    let scenario = short_fig3(&dir, 3.0);
    let (sim, run) = (dir.join("sim.mcap"), dir.join("run.mcap"));
    sim_record(&scenario, &sim);
    // A speed limit it never meets: the paper's command, sent whole in `u`.
    run_with_example(&scenario, &run, "1e300");
    assert_eq!(
        positions(&sim),
        positions(&run),
        "every position, bit for bit"
    );
    for topic in ["/hmas/metrics", "/hmas/events"] {
        assert_eq!(recorded(&sim, topic), recorded(&run, topic), "{topic}");
    }
    let v = hmas(&["replay", "verify", run.to_str().unwrap()]);
    let said =
        String::from_utf8_lossy(&v.stdout).into_owned() + &String::from_utf8_lossy(&v.stderr);
    assert!(v.status.success(), "{said}");
    assert!(
        said.contains("agent 2"),
        "verify names the agent from outside: {said}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_law_of_ones_own_changes_the_run_and_the_recording_still_verifies() {
    let dir = out_dir("outside", "saturated");
    let scenario = short_fig3(&dir, 3.0);
    let (sim, run) = (dir.join("sim.mcap"), dir.join("run.mcap"));
    sim_record(&scenario, &sim);
    run_with_example(&scenario, &run, "0.5");
    let (a, b) = (positions(&sim), positions(&run));
    assert_eq!(a.len(), b.len(), "every tick recorded");
    assert_ne!(a, b, "a speed limit of 0.5 changes the run");
    let info = hmas(&["replay", "info", run.to_str().unwrap()]);
    assert!(info.status.success());
    let v = hmas(&["replay", "verify", run.to_str().unwrap()]);
    let said =
        String::from_utf8_lossy(&v.stdout).into_owned() + &String::from_utf8_lossy(&v.stderr);
    assert!(v.status.success(), "{said}");
    assert!(
        said.contains("agent 2") && said.contains("saturated (Rust example)"),
        "{said}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn an_external_agent_is_refused_where_it_cannot_be() {
    let fig3 = scenario("paper-fig3.toml");
    let fig3 = fig3.to_str().unwrap();
    for (args, says) in [
        (
            vec!["--external", "agent:9"],
            "the scenario has 4 agents (agent:1 to agent:4)",
        ),
        (vec!["--external", "agent:0"], "is no list of agents"),
        (
            vec!["--external", "agent:2", "--link", "uds"],
            "the uds link cannot take agents",
        ),
        (
            vec![
                "--external",
                "agent:2",
                "--mode",
                "realtime",
                "--on-fault",
                "restart",
            ],
            "hmas can start again only the agents it started",
        ),
    ] {
        let o = hmas(&[&["run", fig3][..], &args].concat());
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(!o.status.success() && e.contains(says), "{args:?}: {e}");
    }
}

#[test]
fn an_agent_that_never_comes_stops_the_run_and_is_named() {
    let o = hmas(&[
        "run",
        scenario("paper-fig3.toml").to_str().unwrap(),
        "--external",
        "agent:3",
        "--attach-timeout",
        "1",
    ]);
    let e = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{e}");
    assert!(
        e.contains("agent 3 (from outside) did not attach within 1s"),
        "{e}"
    );
    assert!(e.contains("--agent 3"), "says how to attach: {e}");
}
