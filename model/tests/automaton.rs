//! The automaton as a pure step: determinism, refusal of an event with no edge, dwell-time
//! deferral, rising-edge guards, and the one-tick delay of a switch.

use hmas_model::automaton::{Cause, ModeState, Outcome};
use hmas_model::coordinator::step;
use hmas_model::{Model, Simulation, Vec3};

const BASE: &str = r#"
name = "automaton-test"
dim = 2
dt = 0.01
duration = 6.0
[[agents]]
position = [0.0, 0.0]
[[agents]]
position = [0.0, 1.0]
[[agents]]
position = [1.0, 0.0]
[law]
s_a = 8.1
l_a = 1.0
s_r = 0.69
l_r = 0.3
[paths.main]
b = ["1.0", "0.0"]
[coupling]
switching = { initial = "ring" }
[coupling.matrices]
ring = [[-0.6, 0.3, 0.3], [0.3, -0.6, 0.3], [0.3, 0.3, -0.6]]
none = [[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]]
[formations.triangle]
offsets = [[0.0, 0.0], [0.0, 1.0], [1.0, 0.0]]
[formations.line]
offsets = [[0.0, 0.0], [0.0, 0.6], [0.0, 1.2]]
[automaton]
initial = "triangle"
dwell = DWELL
edges = [
  { from = "triangle", event = "squeeze", to = "line", coupling = "none" },
  { from = "line", event = "widen", to = "triangle", coupling = "ring" },
]
TRIGGERS
"#;

fn model(dwell: f64, triggers: &str) -> Model {
    let text = BASE
        .replace("DWELL", &dwell.to_string())
        .replace("TRIGGERS", triggers);
    Model::load(&text, "automaton-test.toml").unwrap()
}

fn x0(m: &Model) -> Vec<Vec3> {
    m.x0.clone()
}

#[test]
fn an_event_with_no_edge_is_refused_and_the_mode_stays() {
    let m = model(0.0, "");
    let mode = ModeState::initial(&m);
    let s = step(&m, &mode, 10, &x0(&m), &["widen".to_string()]);
    assert_eq!(s.next, mode);
    assert_eq!(s.records.len(), 1);
    assert_eq!(s.records[0].outcome, Outcome::Refused);
    assert_eq!(s.records[0].cause, Cause::External);
    assert!(
        s.records[0]
            .reason
            .contains("no edge from `triangle` on `widen`"),
        "{}",
        s.records[0].reason
    );
}

#[test]
fn a_taken_event_switches_formation_and_coupling_at_the_next_tick() {
    let m = model(0.0, "");
    let mode = ModeState::initial(&m);
    let s = step(&m, &mode, 10, &x0(&m), &["squeeze".to_string()]);
    assert_eq!(s.records[0].outcome, Outcome::Taken);
    assert_eq!(m.formations[s.next.formation].name, "line");
    assert_eq!(m.coupling.matrices[s.next.coupling].name, "none");
    assert_eq!(s.next.last_switch, Some(11));
}

#[test]
fn the_step_is_deterministic() {
    let m = model(0.5, "");
    let mode = ModeState::initial(&m);
    let ev = [
        "squeeze".to_string(),
        "widen".to_string(),
        "bogus".to_string(),
    ];
    let a = step(&m, &mode, 3, &x0(&m), &ev);
    let b = step(&m, &mode, 3, &x0(&m), &ev);
    assert_eq!(a, b);
    let outcomes: Vec<Outcome> = a.records.iter().map(|r| r.outcome).collect();
    assert_eq!(
        outcomes,
        vec![Outcome::Taken, Outcome::Deferred, Outcome::Refused]
    );
}

#[test]
fn dwell_time_defers_a_switch_until_it_has_passed() {
    let triggers =
        r#"triggers = [ { event = "squeeze", at = 1.0 }, { event = "widen", at = 1.5 } ]"#;
    let m = model(2.0, triggers);
    let summary = Simulation::new(&m).run(|_| {});
    let ev: Vec<(u64, &str, Outcome)> = summary
        .events
        .iter()
        .map(|e| (e.tick, e.event.as_str(), e.outcome))
        .collect();
    // squeeze decided on tick 100, in force at 101; widen may take effect at 101 + 200 = 301,
    // so it is decided on tick 300.
    assert_eq!(
        ev,
        vec![
            (100, "squeeze", Outcome::Taken),
            (150, "widen", Outcome::Deferred),
            (300, "widen", Outcome::Taken)
        ]
    );
    assert!(
        summary.events[1].reason.contains("retried on tick 300"),
        "{}",
        summary.events[1].reason
    );
}

#[test]
fn a_guard_raises_its_event_once_on_its_rising_edge() {
    let triggers = r#"triggers = [ { event = "squeeze", guard = { kind = "past-line", point = [2.0, 0.0], normal = [1.0, 0.0] } } ]"#;
    let m = model(0.0, triggers);
    let summary = Simulation::new(&m).run(|_| {});
    assert_eq!(summary.events.len(), 1, "{:?}", summary.events);
    let e = &summary.events[0];
    assert_eq!(
        (e.event.as_str(), e.cause, e.outcome),
        ("squeeze", Cause::Guard, Outcome::Taken)
    );
    // The path moves everyone at speed 1 in x; the last agent crosses x = 2 a little after 2 s.
    assert!(e.t > 1.5 && e.t < 3.5, "guard fired at t = {}", e.t);
}

#[test]
fn the_switch_shows_in_the_mode_one_tick_after_the_decision() {
    let triggers = r#"triggers = [ { event = "squeeze", at = 1.0 } ]"#;
    let m = model(0.0, triggers);
    let line = m.formation_index("line").unwrap();
    let mut first_line_tick = None;
    Simulation::new(&m).run(|tick| {
        if tick.mode.formation == line && first_line_tick.is_none() {
            first_line_tick = Some(tick.k);
        }
    });
    assert_eq!(first_line_tick, Some(101));
}
