//! `hmas replay rerun` through the real binary: the real hmas-agent, hmas-coordinator and
//! hmas-plant processes over iceoryx2, fed recorded inputs, reproduce a fresh recording bit for
//! bit; a changed law parameter is caught at the tick and field computed here independently;
//! external events are raised on their recorded ticks (a deferred one too); and bad input gets
//! one clear line.

use hmas_format::{RecordOptions, Recorder};
use hmas_model::sim::{agent_control, Simulation};
use hmas_model::Model;
use hmas_tests::{hmas, scenario, Running};
use nix::sys::signal::Signal;
use nix::unistd::Pid;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Output, Stdio};
use std::time::{Duration, Instant};

fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-rerun-{name}-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn text(o: &Output) -> (String, String) {
    (
        String::from_utf8_lossy(&o.stdout).into_owned(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

/// `hmas sim SCENARIO --out OUT`.
fn sim_out(scenario: &Path, out: &Path) {
    let o = hmas(&[
        "sim",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o).1);
}

/// `hmas replay rerun FILE ARGS…`.
fn rerun(file: &Path, args: &[&str]) -> Output {
    let mut all = vec!["replay", "rerun", file.to_str().unwrap()];
    all.extend_from_slice(args);
    hmas(&all)
}

/// Asserts that `o` says identical over `ticks` ticks and exited 0.
fn identical(o: &Output, ticks: u64) {
    let (out, err) = text(o);
    assert!(
        o.status.success() && out.contains(&format!("identical over {ticks} ticks")),
        "status {:?}\nstdout: {out}\nstderr: {err}",
        o.status
    );
}

/// Starts `hmas replay rerun FILE ARGS…` without waiting for it.
fn spawn_rerun(file: &Path, args: &[&str]) -> Child {
    Command::new(hmas_tests::hmas_bin())
        .args(["replay", "rerun", file.to_str().unwrap()])
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap()
}

/// The id of the run process `pid` made, once its root is there (a run id starts with the
/// pid of its maker).
fn run_of(pid: u32) -> String {
    let start = Instant::now();
    loop {
        let runs = std::fs::read_dir("/tmp/hmas").into_iter().flatten();
        if let Some(id) = runs
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .find(|n| n.starts_with(&format!("{pid}-")))
        {
            return id;
        }
        assert!(start.elapsed() < Duration::from_secs(30), "no run of {pid}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Asserts that nothing of the runs process `pid` made is left: no root under /tmp/hmas, no
/// shared memory, no changed scenario.
fn nothing_left_by(pid: u32) {
    let names = |dir: &str| -> Vec<String> {
        std::fs::read_dir(dir)
            .into_iter()
            .flatten()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .collect()
    };
    let tmp = std::env::temp_dir();
    let left: Vec<String> = names("/tmp/hmas")
        .into_iter()
        .filter(|n| n.starts_with(&format!("{pid}-")))
        .chain(
            names("/dev/shm")
                .into_iter()
                .filter(|n| n.starts_with(&format!("hmas_{pid}-"))),
        )
        .chain(
            names(tmp.to_str().unwrap())
                .into_iter()
                .filter(|n| n.starts_with(&format!("hmas-rerun-{pid}-"))),
        )
        .collect();
    assert!(left.is_empty(), "left behind: {left:?}");
}

/// Waits for `child`: its output.
fn finish(child: Child) -> Output {
    child.wait_with_output().unwrap()
}

#[test]
fn agent_2_reproduces_a_fresh_recording() {
    let dir = temp_dir("agent");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    identical(&rerun(&out, &["--role", "agent:2"]), 30_000);
}

#[test]
fn every_agent_at_once_and_a_same_value_set_reproduce_too() {
    let dir = temp_dir("agents");
    let out = dir.join("fig2.mcap");
    sim_out(&scenario("paper-fig2.toml"), &out);
    identical(&rerun(&out, &["--role", "agent", "--ticks", "3000"]), 3000);
    // The scenario text changes (and its hash with it), its value does not.
    let o = rerun(
        &out,
        &[
            "--role",
            "agent:4",
            "--set",
            "law.l_a=0.31",
            "--ticks",
            "500",
        ],
    );
    identical(&o, 500);
}

#[test]
fn a_changed_law_parameter_diverges_at_the_tick_and_field_computed_here() {
    let dir = temp_dir("l_a");
    let original = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    assert!(original.contains("l_a = 0.31"));
    let changed = original.replace("l_a = 0.31", "l_a = 0.5");
    let file = dir.join("fig3-l_a-0.5.toml");
    std::fs::write(&file, &changed).unwrap();
    let out = dir.join("fig3-l_a-0.5.mcap");
    sim_out(&file, &out);

    // Independently: agent 2's control on the recorded State(0) (x0, the initial mode) under
    // both laws; the coupling term does not depend on L_a, so the first field that differs is
    // a component of u.
    let recorded = Model::load(&changed, "changed").unwrap();
    let rerun_model = Model::load(&original, "original").unwrap();
    let mode = hmas_model::automaton::ModeState::initial(&recorded);
    let control = |m: &Model| agent_control(m, 1, &m.x0, 0.0, mode.formation, mode.coupling);
    let (a, b) = (control(&recorded), control(&rerun_model));
    assert_eq!(a.coupling, b.coupling);
    let j = (0..3)
        .find(|&j| a.u[j].to_bits() != b.u[j].to_bits())
        .expect("L_a changes u at tick 0");
    let expected = format!(
        "agent 2 diverges at tick 0: u[{j}] recorded {:?}, rerun {:?}",
        a.u[j], b.u[j]
    );

    let o = rerun(&out, &["--role", "agent:2", "--set", "law.l_a=0.31"]);
    let (stdout, stderr) = text(&o);
    assert!(!o.status.success(), "{stdout}{stderr}");
    assert_eq!(stdout.trim(), expected, "stderr: {stderr}");
}

#[test]
fn the_coordinator_reproduces_its_guards_and_time_triggers() {
    let dir = temp_dir("fig8");
    let out = dir.join("fig8.mcap");
    sim_out(&scenario("paper-fig8.toml"), &out);
    identical(&rerun(&out, &["--role", "coordinator"]), 18_000);
}

/// paper-fig1 cut to 6.5 s (its triggers after that dropped), recorded in one process with external events injected: `dismiss`
/// at 1.5 s, within the dwell time of `form` (1 s), so deferred and taken when it is over (the
/// coordinator raises it again by itself: it must not be sent twice), and `split` at 4 s.
#[test]
fn the_coordinator_takes_external_events_on_their_recorded_ticks() {
    let dir = temp_dir("external");
    let text: String = std::fs::read_to_string(scenario("paper-fig1.toml"))
        .unwrap()
        .replace("duration = 24.0", "duration = 6.5")
        .lines()
        .filter(|l| {
            !["11.0", "15.0", "19.0", "20.0"]
                .iter()
                .any(|at| l.contains(&format!("at = {at} }}")))
        })
        .map(|l| format!("{l}\n"))
        .collect();
    let model = Model::load(&text, "fig1-6s").unwrap();
    let out = dir.join("fig1-external.mcap");
    let mut rec = Recorder::create(&out, &model, &text, RecordOptions::default()).unwrap();
    let mut sim = Simulation::new(&model);
    let mut external = Vec::new();
    let mut observe = |v: &hmas_model::sim::TickView| {
        for e in v.events {
            if e.cause == hmas_model::automaton::Cause::External {
                external.push((e.tick, e.event.clone(), e.outcome));
            }
        }
        rec.tick(v).unwrap()
    };
    while !sim.done() {
        match sim.tick() {
            1500 => sim.inject("dismiss"),
            4000 => sim.inject("split"),
            _ => {}
        }
        sim.advance(&mut observe);
    }
    sim.advance(&mut observe);
    rec.finish().unwrap();
    use hmas_model::automaton::Outcome::{Deferred, Refused, Taken};
    assert_eq!(
        external,
        [
            (1500, "dismiss".to_string(), Deferred),
            (3000, "dismiss".to_string(), Taken),
            (4000, "split".to_string(), Refused),
        ],
        "the scenario makes the events this test is about"
    );
    identical(&rerun(&out, &["--role", "coordinator"]), 6500);
    // `replay verify` re-simulates it too: the deferred event comes back by itself, once.
    let v = hmas(&["replay", "verify", out.to_str().unwrap()]);
    assert!(
        v.status.success(),
        "{:?}",
        String::from_utf8_lossy(&v.stderr)
    );
}

/// A lockstep `hmas run` recording with an event sent by `hmas event` while it runs (`split`:
/// refused in the square, but an external event of the recording all the same).
#[test]
fn the_coordinator_reproduces_a_run_with_an_event_sent_from_outside() {
    let dir = temp_dir("event");
    let out = dir.join("fig3-event.mcap");
    let fig3 = scenario("paper-fig3.toml");
    let run = Running::start(&[fig3.to_str().unwrap(), "--out", out.to_str().unwrap()]);
    std::thread::sleep(Duration::from_millis(300));
    let o = hmas(&["event", "split", "--run", &run.id]);
    let (status, rest) = run.finish();
    assert!(status.success(), "{rest}");
    assert!(text(&o).0.contains("at tick"), "{:?}", text(&o));
    let events = hmas(&[
        "replay",
        "cat",
        out.to_str().unwrap(),
        "--topics",
        "/hmas/events",
    ]);
    assert!(
        text(&events).0.contains("\"external\""),
        "the recording holds the event: {}",
        text(&events).0
    );
    identical(&rerun(&out, &["--role", "coordinator"]), 30_000);
}

#[test]
fn the_plant_reproduces_a_fresh_recording() {
    let dir = temp_dir("plant");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    let child = spawn_rerun(&out, &["--role", "plant", "--ticks", "10000"]);
    let pid = child.id();
    identical(&finish(child), 10_000);
    nothing_left_by(pid);
}

/// The pid of the process of run `id` whose command line holds `word`, once it runs.
fn process_in(id: &str, word: &str) -> i32 {
    let start = Instant::now();
    loop {
        let found = hmas_tests::processes_of(id)
            .into_iter()
            .find(|(_, cmd)| cmd.contains(word));
        if let Some((pid, _)) = found {
            return pid;
        }
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "no {word} in run {id}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

#[test]
fn a_process_that_dies_is_named_and_nothing_is_left() {
    let dir = temp_dir("dies");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    let child = spawn_rerun(&out, &["--role", "agent:2"]);
    let pid = child.id();
    let agent = process_in(&run_of(pid), "hmas-agent");
    std::thread::sleep(Duration::from_millis(100));
    nix::sys::signal::kill(Pid::from_raw(agent), Signal::SIGKILL).unwrap();
    let o = finish(child);
    let (stdout, stderr) = text(&o);
    assert!(!o.status.success(), "{stdout}");
    assert!(
        stderr.contains("rerun of agent 2: agent-1")
            && stderr.contains("SIGKILL")
            && stderr.contains("(agent-1 is agent 2)"),
        "{stderr}"
    );
    nothing_left_by(pid);
}

#[test]
fn a_process_that_hangs_is_named_within_the_liveness_bound() {
    let dir = temp_dir("hangs");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    let child = spawn_rerun(&out, &["--role", "coordinator"]);
    let pid = child.id();
    let id = run_of(pid);
    let coordinator = process_in(&id, "hmas-coordinator");
    // Under way: its ports are up (it beats from its first wait on), a start on a busy
    // machine is bounded by the start-up time instead.
    let ready = Path::new("/tmp/hmas")
        .join(&id)
        .join("ready")
        .join("coordinator");
    let start = Instant::now();
    while !ready.exists() {
        assert!(
            start.elapsed() < Duration::from_secs(30),
            "{} never came",
            ready.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    std::thread::sleep(Duration::from_millis(100));
    nix::sys::signal::kill(Pid::from_raw(coordinator), Signal::SIGSTOP).unwrap();
    let stopped = Instant::now();
    let o = finish(child);
    let (stdout, stderr) = text(&o);
    assert!(!o.status.success(), "{stdout}");
    assert!(
        stderr.contains("rerun of the coordinator: coordinator (pid")
            && stderr.contains("stopped making progress")
            && stderr.contains("SIGSTOP"),
        "{stderr}"
    );
    // 100 ms of liveness bound, and the stop of the run (a busy machine takes its time).
    assert!(
        stopped.elapsed() < Duration::from_secs(5),
        "{:?}",
        stopped.elapsed()
    );
    nothing_left_by(pid);
}

#[test]
fn ctrl_c_stops_the_rerun_and_nothing_is_left() {
    let dir = temp_dir("ctrl-c");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    let child = spawn_rerun(&out, &["--role", "plant"]);
    let pid = child.id();
    // Its process runs: the supervisor listens for signals from before it starts one.
    process_in(&run_of(pid), "hmas-plant");
    std::thread::sleep(Duration::from_millis(100));
    nix::sys::signal::kill(Pid::from_raw(pid as i32), Signal::SIGINT).unwrap();
    let o = finish(child);
    assert_eq!(o.status.code(), Some(130), "{:?}", text(&o));
    assert!(text(&o).1.contains("SIGINT"), "{}", text(&o).1);
    nothing_left_by(pid);
}

#[test]
fn bad_input_gets_one_clear_line() {
    let dir = temp_dir("bad");
    let out = dir.join("fig3.mcap");
    sim_out(&scenario("paper-fig3.toml"), &out);
    let junk = dir.join("junk.mcap");
    std::fs::write(&junk, b"this is no recording").unwrap();
    let cases: [(&Path, &[&str], &[&str]); 5] = [
        (
            &out,
            &["--role", "agent:99"],
            &["agent:99", "4 agents", "agent:1 to agent:4"],
        ),
        (
            &out,
            &["--role", "agent:2", "--set", "law.nope=1"],
            &["nope", "l_a"],
        ),
        (
            &out,
            &["--role", "agent:2", "--set", "law.l_a=fast"],
            &["l_a", "fast"],
        ),
        (
            &out,
            &["--role", "agent:2", "--set", "agents[5].c=1"],
            &["agents[5]", "1 to 4"],
        ),
        (&junk, &["--role", "plant"], &["junk.mcap"]),
    ];
    for (file, args, words) in cases {
        let o = rerun(file, args);
        let (stdout, stderr) = text(&o);
        assert!(!o.status.success(), "{args:?}: {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        assert!(!stderr.contains("panicked"), "{stderr}");
        for w in words {
            assert!(stderr.contains(w), "{args:?}: `{w}` not in {stderr}");
        }
    }
    let o = rerun(&out, &["--role", "recorder"]);
    assert!(!o.status.success());
    assert!(
        text(&o).1.contains("coordinator or plant"),
        "{}",
        text(&o).1
    );
}

/// paper-fig3 for its first 2 s, recorded by `hmas sim` into `dir`: the scenario and the file.
fn short_fig3(dir: &Path) -> (Model, PathBuf) {
    let file = hmas_tests::short_fig3(dir, 2.0);
    let out = dir.join("fig3-2s.mcap");
    sim_out(&file, &out);
    let text = std::fs::read_to_string(&file).unwrap();
    (Model::load(&text, "fig3-2s").unwrap(), out)
}

/// `--exec`'s value for the Rust example agent with top speed `max_speed`.
fn example_exec(max_speed: &str) -> String {
    format!(
        "{} --max-speed {max_speed}",
        hmas_tests::example_agent().display()
    )
}

#[test]
fn an_agent_of_ones_own_with_the_papers_law_reruns_identical() {
    // Unsaturated, the example sends hmas-agent's control field for field.
    let (_, out) = short_fig3(&temp_dir("exec-paper"));
    let exec = example_exec("1e300");
    identical(&rerun(&out, &["--role", "agent:2", "--exec", &exec]), 2000);
}

#[test]
fn an_agent_of_ones_own_with_another_law_diverges_where_computed_here() {
    let (model, out) = short_fig3(&temp_dir("exec-saturated"));
    // Independently: agent 2's command on State(0), and a top speed below it, so the example
    // puts it all in u at once and the first field that differs is coupling's first nonzero.
    let mode = hmas_model::automaton::ModeState::initial(&model);
    let c = agent_control(&model, 1, &model.x0, 0.0, mode.formation, mode.coupling);
    let speed = (c.coupling + c.u + c.w * model.c[1]).norm();
    let j = (0..3)
        .find(|&j| c.coupling[j] != 0.0)
        .expect("agent 2 is coupled");
    let exec = example_exec(&(speed / 2.0).to_string());
    let o = rerun(&out, &["--role", "agent:2", "--exec", &exec]);
    let (stdout, stderr) = text(&o);
    assert_eq!(o.status.code(), Some(1), "{stdout}\n{stderr}");
    let want = format!(
        "agent 2 diverges at tick 0: coupling[{j}] recorded {:?}, rerun 0.0",
        c.coupling[j]
    );
    assert!(
        stdout.contains(&want),
        "want `{want}`, got: {stdout}\n{stderr}"
    );
}

#[test]
fn an_exec_that_ends_early_or_cannot_start_is_named_and_nothing_is_left() {
    let (_, out) = short_fig3(&temp_dir("exec-bad"));
    // It ends before it declares itself: its exit and its last words are named.
    let child = spawn_rerun(
        &out,
        &[
            "--role",
            "agent:2",
            "--exec",
            "sh -c 'echo my law is broken >&2; exit 3' {run}",
        ],
    );
    let pid = child.id();
    let o = finish(child);
    let (stdout, stderr) = text(&o);
    assert!(!o.status.success(), "{stdout}");
    for w in ["exited with code 3", "my law is broken", "agent 2"] {
        assert!(stderr.contains(w), "`{w}` not in {stderr}");
    }
    assert!(!stderr.contains("panicked"), "{stderr}");
    nothing_left_by(pid);
    // Refused before any run is made, in one line each.
    let cases: [(&[&str], &[&str]); 3] = [
        (
            &[
                "--role",
                "agent:2",
                "--exec",
                "/nonexistent/my-agent --fast",
            ],
            &["/nonexistent/my-agent"],
        ),
        (
            &["--role", "plant", "--exec", "sh"],
            &["--role agent:I", "plant"],
        ),
        (
            &["--role", "agent:2", "--exec", "my-agent | tee log"],
            &["`|`", "sh -c"],
        ),
    ];
    for (args, words) in cases {
        let child = spawn_rerun(&out, args);
        let pid = child.id();
        let o = finish(child);
        let (stdout, stderr) = text(&o);
        assert!(!o.status.success(), "{args:?}: {stdout}");
        assert_eq!(stderr.trim().lines().count(), 1, "{args:?}: {stderr}");
        for w in words {
            assert!(stderr.contains(w), "{args:?}: `{w}` not in {stderr}");
        }
        nothing_left_by(pid);
    }
}
