//! The process tasks without any transport (copper-rs style: start, one tick, stop), driven
//! tick by tick as the runtime drives them: plant, agents, coordinator and the recorder's
//! assembly together reproduce the reference simulator bit for bit, events included; and each
//! task's refusals (foreign scenario, bad controls, late requests) behave as documented.

use hmas_model::automaton::{Cause, EventRecord, Outcome};
use hmas_model::sim::AgentControl;
use hmas_model::{Model, Simulation, Vec3};
use hmas_recorder::live::LiveTask;
use hmas_runtime::agent::{AgentError, AgentTask};
use hmas_runtime::coordinator::{reply, CoordinatorTask};
use hmas_runtime::msg::{Control, EventFrame};
use hmas_runtime::plant::{Accept, PlantTask, Stepped};
use hmas_tests::{scenario, seen, Seen};

fn model(name: &str) -> (Model, [u8; 32]) {
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    let hash = hmas_model::model::scenario_hash(&text);
    (Model::load(&text, name).unwrap(), hash)
}

/// A state's positions, owned (as a link hands them over, in place).
fn frames(x: &[Vec3]) -> Vec<Vec3> {
    x.to_vec()
}

/// Runs the tasks as the processes would, returning what the recorder's assembly saw.
fn run_tasks(m: &Model, hash: [u8; 32]) -> Vec<Seen> {
    let mut plant = PlantTask::new(m, hash);
    let agents: Vec<AgentTask> = (0..m.agents())
        .map(|i| AgentTask::new(m, i, hash).unwrap())
        .collect();
    let mut coordinator = CoordinatorTask::new(m);
    let mut live = LiveTask::new(m);
    let mut out = Vec::new();
    loop {
        let header = plant.header(false, 0);
        let states = frames(plant.x());
        assert!(!live.state(&header, &states, |v, _| out.push(seen(v))));
        for a in &agents {
            let c = a.process(&header, &states).unwrap().expect("running");
            assert_eq!(plant.accept(&c), Accept::Held);
            live.control(&c);
        }
        assert!(plant.complete());
        if plant.at_horizon() {
            break;
        }
        assert!(coordinator.decides(header.tick));
        let (records, mode) = coordinator.process(&header, &states, &[]);
        for r in &records {
            live.event(&EventFrame::of(r));
        }
        assert_eq!(plant.step(mode), Stepped::Next);
    }
    let mut last = plant.header(true, 0);
    last.tick += 1;
    assert!(live.state(&last, &frames(plant.x()), |v, _| out.push(seen(v))));
    out
}

#[test]
fn the_tasks_together_are_the_simulator_bit_for_bit() {
    for name in ["paper-fig1.toml", "paper-fig3.toml"] {
        let (m, hash) = model(name);
        let mut sim = Vec::new();
        Simulation::new(&m).run(|v| sim.push(seen(v)));
        let tasks = run_tasks(&m, hash);
        assert_eq!(tasks.len(), sim.len(), "{name}");
        for (a, b) in tasks.iter().zip(&sim) {
            assert_eq!(a, b, "{name}: tick {}", b.k);
        }
        assert!(sim.iter().any(|s| !s.events.is_empty()) || name != "paper-fig1.toml");
    }
}

#[test]
fn an_agent_refuses_a_plant_of_another_scenario() {
    let (m, hash) = model("paper-fig3.toml");
    let agent = AgentTask::new(&m, 0, hash).unwrap();
    let mut header = PlantTask::new(&m, hash).header(false, 0);
    header.scenario_hash[0] ^= 1;
    let e = agent.process(&header, &frames(&m.x0)).unwrap_err();
    assert!(matches!(e, AgentError::OtherScenario { .. }), "{e}");
    assert!(e.to_string().contains("another scenario"), "{e}");
    assert!(AgentTask::new(&m, 4, hash)
        .unwrap_err()
        .to_string()
        .contains("--index 4"));
    // A stopped frame ends the agent; a slice of the wrong size is an error.
    let stopped = PlantTask::new(&m, hash).header(true, 0);
    assert!(agent.process(&stopped, &frames(&m.x0)).unwrap().is_none());
    let ok = PlantTask::new(&m, hash).header(false, 0);
    let e = agent.process(&ok, &frames(&m.x0[..3])).unwrap_err();
    assert!(e.to_string().contains("3 agents"), "{e}");
}

#[test]
fn the_plant_rejects_bad_controls_and_counts_them() {
    let (m, hash) = model("paper-fig3.toml");
    let mut plant = PlantTask::new(&m, hash);
    let good = |agent: u32| Control::new(0, agent, &AgentControl::default());
    let mut nan = good(1);
    nan.u[1] = f64::NAN;
    let mut inf = good(1);
    inf.w[0] = f64::INFINITY;
    let mut late = good(1);
    late.tick = 7;
    for bad in [nan, inf, late, good(4)] {
        assert!(matches!(plant.accept(&bad), Accept::Rejected(_)), "{bad:?}");
    }
    assert_eq!(plant.accept(&good(0)), Accept::Held);
    assert_eq!(plant.accept(&good(0)), Accept::Duplicate);
    assert!(!plant.complete());
    let h = plant.header(false, 0);
    assert_eq!((h.rejected, h.missed), (4, 0));
    // Real time: the deadline passes with three controls missing.
    plant.fill_missing();
    assert!(plant.complete());
    assert_eq!(plant.header(false, 0).missed, 3);
}

#[test]
fn the_coordinator_answers_each_request_with_its_own_record() {
    let rec = |event: &str, outcome, reason: &str| EventRecord {
        tick: 5,
        t: 0.005,
        event: event.into(),
        from: "a".into(),
        to: String::new(),
        cause: Cause::External,
        outcome,
        reason: reason.into(),
    };
    let records = [
        rec("go", Outcome::Taken, "in force from tick 6"),
        rec("go", Outcome::Deferred, "dwell"),
        rec("nope", Outcome::Refused, "no edge"),
    ];
    let r = reply(&records, "go", 1, 5);
    assert_eq!(
        (r.outcome(), r.reason()),
        (Some(Outcome::Deferred), "dwell")
    );
    let r = reply(&records, "nope", 0, 5);
    assert_eq!(r.outcome(), Some(Outcome::Refused));
    let r = reply(&records, "other", 0, 5);
    assert_eq!(r.outcome(), Some(Outcome::Refused));
}

/// A control that reaches the recorder after the state that completes its tick (one send
/// reaches the plant first, the recorder later) is waited for, not replaced.
#[test]
fn the_recorder_waits_for_a_control_that_comes_after_the_next_state() {
    let (m, hash) = model("paper-fig3.toml");
    let mut plant = PlantTask::new(&m, hash);
    let agents: Vec<AgentTask> = (0..m.agents())
        .map(|i| AgentTask::new(&m, i, hash).unwrap())
        .collect();
    let mut live = LiveTask::new(&m);
    let header = plant.header(false, 0);
    let states = frames(plant.x());
    live.state(&header, &states, |_, _| panic!("nothing to complete yet"));
    let controls: Vec<Control> = agents
        .iter()
        .map(|a| a.process(&header, &states).unwrap().unwrap())
        .collect();
    for c in &controls {
        plant.accept(c);
    }
    for c in &controls[1..] {
        live.control(c);
    }
    let mut coordinator = CoordinatorTask::new(&m);
    let (_, mode) = coordinator.process(&header, &states, &[]);
    plant.step(mode);
    let next = plant.header(false, 0);
    assert!(live.awaiting_controls(&next));
    // A run cut off mid-tick: nothing more will come, nothing is waited for.
    let mut aborted = next;
    aborted.status = hmas_runtime::msg::STATUS_ABORTED;
    assert!(!live.awaiting_controls(&aborted));
    live.control(&controls[0]);
    assert!(!live.awaiting_controls(&next));
    let mut seen_ticks = Vec::new();
    live.state(&next, &frames(plant.x()), |v, _| {
        seen_ticks.push((v.k, v.controls.to_vec()))
    });
    assert_eq!(seen_ticks.len(), 1);
    assert_eq!(seen_ticks[0].1[0], controls[0].agent_control());
}
