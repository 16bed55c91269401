//! `verify` on recordings of runs with an external agent (docs/protocol.md), made without any
//! process: the simulator with agent 2's controls replaced by a law of its own, written by the
//! writer `hmas sim --out` and the recorder use, with the metadata record `hmas.external`
//! the recorder writes once the run has started. Every other role must be re-derived bit for
//! bit from the recorded inputs, and the external agent's controls are held against the
//! paper's law for information; tampering with a built-in agent's control, a state or the
//! declaration fails, naming what changed.

use hmas_format::external::{record, Declared};
use hmas_format::schemas::EXTERNAL_METADATA;
use hmas_format::{verify, Background, RecordOptions, Recorder, Recording, Unreproduced};
use hmas_model::sim::{agent_control, AgentControl, Simulation, TickView};
use hmas_model::Model;
use hmas_runtime::LoopMode;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// The external agent: agent 2, index 1.
const EXTERNAL: usize = 1;

/// paper-fig3 (four agents, two point obstacles, a coupling switch at 5 s) cut to 6 s.
fn scenario() -> String {
    let text = std::fs::read_to_string("../scenarios/paper-fig3.toml").unwrap();
    assert!(text.contains("duration = 30.0"));
    text.replace("duration = 30.0", "duration = 6.0")
}

/// A file of this test in a directory of this process.
fn file(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("hmas-format-external-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

/// Agent 2's declaration, as the recorder keeps it.
fn saturated() -> Declared {
    Declared {
        index: EXTERNAL,
        name: "saturated.py".into(),
        version: "0.1.0".into(),
        language: "python 3.11.7".into(),
        protocol: 1,
    }
}

/// The law of the external agent, given the paper's control on the same state.
type Law = fn(AgentControl) -> AgentControl;

/// The paper's formation law at half strength.
fn half_u(c: AgentControl) -> AgentControl {
    AgentControl { u: c.u * 0.5, ..c }
}

/// The paper's law itself.
fn paper(c: AgentControl) -> AgentControl {
    c
}

/// What the recording says that the run did not do.
#[derive(Clone, Copy)]
enum Tamper {
    /// Nothing.
    None,
    /// Agent `agent`'s (index) `u[0]` at tick `tick` is recorded a little off.
    Control { tick: u64, agent: usize },
    /// Agent `agent`'s (index) `x[0]` at tick `tick` is recorded a little off.
    State { tick: u64, agent: usize },
}

/// How a test recording is made.
struct Make {
    /// The scenario's text.
    text: String,
    law: Law,
    tamper: Tamper,
    /// The metadata records `hmas.external` written after tick 0 (none, one, or more).
    external: Vec<BTreeMap<String, String>>,
    opts: RecordOptions,
    /// Through a [`Background`] writer, as the recorder process writes.
    background: bool,
}

impl Make {
    /// Agent 2 on `law`, declared as [`saturated`], in lockstep, nothing tampered with.
    fn new(law: Law) -> Self {
        Make {
            text: scenario(),
            law,
            tamper: Tamper::None,
            external: vec![record(&[saturated()])],
            opts: RecordOptions {
                run: Some(LoopMode::Lockstep),
                ..RecordOptions::default()
            },
            background: false,
        }
    }

    /// Runs the scenario with agent 2 on its law and records it to `name`.
    fn write(&self, name: &str) -> PathBuf {
        let (path, text) = (file(name), &self.text);
        let model = Model::load(text, name).unwrap();
        let rec = Recorder::create(&path, &model, text, self.opts.clone()).unwrap();
        let mut out = Out::new(rec, self.background);
        let mut sim = Simulation::new(&model);
        loop {
            let (k, done) = (sim.tick(), sim.done());
            let (x, mode) = (sim.positions(), sim.mode());
            let law = agent_control(
                &model,
                EXTERNAL,
                x,
                model.time(k),
                mode.formation,
                mode.coupling,
            );
            sim.replace_control(EXTERNAL, (self.law)(law));
            sim.advance(&mut |v| {
                let (mut x, mut controls) = (v.x.to_vec(), v.controls.to_vec());
                self.tamper.apply(v.k, &mut x, &mut controls);
                out.tick(&TickView {
                    x: &x,
                    controls: &controls,
                    ..*v
                });
            });
            if k == 0 {
                self.external.iter().for_each(|r| out.metadata(r));
            }
            if done {
                break;
            }
        }
        out.finish();
        path
    }
}

/// The writer of a test recording: the one `hmas sim --out` uses, or the recorder's thread.
enum Out {
    Direct(Box<Recorder<std::io::BufWriter<std::fs::File>>>),
    Background(Box<Background>),
}

impl Out {
    fn new(rec: Recorder<std::io::BufWriter<std::fs::File>>, background: bool) -> Self {
        match background {
            true => Out::Background(Box::new(Background::spawn(rec, 1024))),
            false => Out::Direct(Box::new(rec)),
        }
    }

    fn tick(&mut self, v: &TickView) {
        match self {
            Out::Direct(r) => r.tick(v).unwrap(),
            Out::Background(b) => b.tick(v).unwrap(),
        }
    }

    fn metadata(&mut self, pairs: &BTreeMap<String, String>) {
        match self {
            Out::Direct(r) => r.metadata(EXTERNAL_METADATA, pairs).unwrap(),
            Out::Background(b) => b.metadata(EXTERNAL_METADATA, pairs.clone()),
        }
    }

    fn finish(self) {
        match self {
            Out::Direct(r) => r.finish().unwrap(),
            Out::Background(b) => b.finish().unwrap(),
        };
    }
}

impl Tamper {
    /// Tick `k`'s positions and controls as the recording shows them.
    fn apply(self, k: u64, x: &mut [hmas_model::Vec3], controls: &mut [AgentControl]) {
        match self {
            Tamper::Control { tick, agent } if tick == k => controls[agent].u[0] += 1e-9,
            Tamper::State { tick, agent } if tick == k => x[agent][0] += 1e-9,
            _ => {}
        }
    }
}

/// [`verify`] on `path`: its error message, or the verdict.
fn verified(path: &Path) -> Result<hmas_format::Verified, String> {
    let rec = Recording::open(path).unwrap();
    verify(&rec).map_err(|e| e.to_string())
}

/// Agent 2 on half the formation law: verify re-derives every other role bit for bit and
/// reports where agent 2 left the paper's law; `replay info`'s summary holds the declaration,
/// and `hmas recover` keeps it.
#[test]
fn an_external_agent_off_the_law_is_re_derived_and_reported() {
    let path = Make {
        background: true,
        ..Make::new(half_u)
    }
    .write("half-u.mcap");
    let v = verified(&path).unwrap();
    assert!(
        v.reproducible && v.unreproduced.is_none() && !v.partial,
        "{v:?}"
    );
    assert_eq!(v.last_tick, 6000);
    assert_eq!(v.external.len(), 1, "{v:?}");
    let agent = &v.external[0];
    assert_eq!(agent.declared, saturated());
    let law = agent.law.expect("compared with the law");
    assert_eq!(
        law.ticks, 6001,
        "every state carries the control of its tick"
    );
    assert_eq!(law.first, Some(0), "{law:?}");
    assert!(law.differing > 5000 && law.differing <= 6001, "{law:?}");
    assert!(law.largest > 1e-3 && law.largest.is_finite(), "{law:?}");
    assert!(!law.follows());
    let info = hmas_format::read::info(&path).unwrap();
    assert_eq!(info.external, record(&[saturated()]));
    let fixed = file("half-u-recovered.mcap");
    hmas_format::recover(&path, &fixed).unwrap();
    assert_eq!(verified(&fixed).unwrap().external, v.external);
}

/// An external agent that computed the paper's law exactly is reported as following it.
#[test]
fn an_external_agent_on_the_paper_law_is_reported_as_following_it() {
    let path = Make::new(paper).write("paper.mcap");
    let v = verified(&path).unwrap();
    let law = v.external[0].law.unwrap();
    assert!(law.follows(), "{law:?}");
    assert_eq!((law.ticks, law.differing, law.first), (6001, 0, None));
    assert_eq!(law.largest, 0.0);
}

/// `replay verify` of the recording `make` writes as `name` fails, saying `said`.
fn fails_saying(make: Make, name: &str, said: &str) {
    let e = verified(&make.write(name)).unwrap_err();
    assert!(e.contains(said), "{e}");
}

/// The same run without its declaration is a run whose agent 2 left the law: verify names
/// agent 2's control at tick 0.
#[test]
fn without_its_declaration_an_external_agent_is_a_difference() {
    fails_saying(
        Make {
            external: Vec::new(),
            ..Make::new(half_u)
        },
        "undeclared.mcap",
        "verify FAILED: /hmas/state: tick 0: field agents[1].u[0] (agent 2)",
    );
}

/// A built-in agent's control changed in the file is named: channel, tick, field, agent.
#[test]
fn a_tampered_built_in_control_fails_naming_it() {
    fails_saying(
        Make {
            tamper: Tamper::Control {
                tick: 100,
                agent: 0,
            },
            ..Make::new(half_u)
        },
        "tampered-control.mcap",
        "/hmas/state: tick 100: field agents[0].u[0] (agent 1): recorded",
    );
}

/// The external agent's control changed in the file (not in the run) is an input the plant
/// never held: the state after it differs (every agent's control of it first, the first of
/// them named).
#[test]
fn a_tampered_external_control_shows_in_the_next_state() {
    fails_saying(
        Make {
            tamper: Tamper::Control {
                tick: 100,
                agent: EXTERNAL,
            },
            ..Make::new(half_u)
        },
        "tampered-external.mcap",
        "verify FAILED: /hmas/state: tick 101: field agents[",
    );
}

/// A state changed in the file is named.
#[test]
fn a_tampered_state_fails_naming_it() {
    fails_saying(
        Make {
            tamper: Tamper::State {
                tick: 200,
                agent: 2,
            },
            ..Make::new(half_u)
        },
        "tampered-state.mcap",
        "/hmas/state: tick 200: field agents[2].x[0] (agent 3): recorded",
    );
}

/// The declaration moved to another agent: agent 2's recorded controls are then held to the
/// law, and the first of them that is not the law's is named.
#[test]
fn a_declaration_of_another_agent_fails_naming_the_undeclared_one() {
    let other = Declared {
        index: 2,
        ..saturated()
    };
    fails_saying(
        Make {
            external: vec![record(&[other])],
            ..Make::new(half_u)
        },
        "declared-other.mcap",
        "/hmas/state: tick 0: field agents[1].u[0] (agent 2)",
    );
}

/// A malformed `hmas.external` fails verify, naming the file, the record, the key, the value
/// and what would be valid.
#[test]
fn a_malformed_declaration_fails_naming_key_and_value() {
    let good = saturated().value();
    let missing = good.replace(r#","language":"python 3.11.7""#, "");
    let cases = [
        ("agent:2", "not json".to_owned(), "is not JSON"),
        ("robot:2", good.clone(), "the key is not agent:<I>"),
        (
            "agent:5",
            good.replace(r#""index":1"#, r#""index":4"#),
            "valid keys: agent:1 to agent:4",
        ),
        ("agent:2", missing, "the field `language` is missing"),
    ];
    for (n, (key, value, says)) in cases.into_iter().enumerate() {
        let path = Make {
            external: vec![BTreeMap::from([(key.to_owned(), value.clone())])],
            ..Make::new(half_u)
        }
        .write(&format!("malformed-{n}.mcap"));
        let e = verified(&path).unwrap_err();
        let named = format!("hmas.external` holds {key} = {value}: ");
        assert!(e.contains(&path.display().to_string()), "{e}");
        assert!(
            e.contains(&named) && e.contains(says) && e.contains("valid"),
            "{e}"
        );
    }
    let twice = Make {
        external: vec![record(&[saturated()]), record(&[saturated()])],
        ..Make::new(half_u)
    }
    .write("malformed-twice.mcap");
    let e = verified(&twice).unwrap_err();
    assert!(e.contains("2 metadata records `hmas.external`"), "{e}");
}

/// A real-time run with an external agent: checked in order as any real-time run, the agent
/// named, its controls not compared (no re-simulation).
#[test]
fn a_real_time_run_names_its_external_agents() {
    let path = Make {
        opts: RecordOptions {
            run: Some(LoopMode::Realtime),
            ..RecordOptions::default()
        },
        ..Make::new(half_u)
    }
    .write("realtime.mcap");
    let v = verified(&path).unwrap();
    assert!(!v.reproducible, "{v:?}");
    assert_eq!(v.unreproduced, Some(Unreproduced::Realtime));
    assert_eq!(v.external.len(), 1);
    assert_eq!(
        (v.external[0].declared.clone(), v.external[0].law),
        (saturated(), None)
    );
}

/// A decimated lockstep run with an external agent lacks the inputs of the ticks between its
/// states: checked in order, and said why.
#[test]
fn a_decimated_run_with_an_external_agent_is_checked_in_order() {
    let path = Make {
        opts: RecordOptions {
            record_every: 10,
            run: Some(LoopMode::Lockstep),
            ..RecordOptions::default()
        },
        ..Make::new(half_u)
    }
    .write("decimated.mcap");
    let v = verified(&path).unwrap();
    assert_eq!(v.unreproduced, Some(Unreproduced::Decimated { every: 10 }));
    assert_eq!(v.external[0].law, None);
}

/// paper-fig8, whose automaton switches formations on guards of the agents' positions, with
/// agent 2 on half the formation law: the coordinator's events are re-derived from the run
/// the external agent made, bit for bit.
#[test]
fn the_coordinator_is_re_derived_from_an_external_agents_run() {
    let text = std::fs::read_to_string("../scenarios/paper-fig8.toml").unwrap();
    let path = Make {
        text,
        ..Make::new(half_u)
    }
    .write("fig8-half-u.mcap");
    let v = verified(&path).unwrap();
    assert!(v.compared["/hmas/events"] >= 2, "{v:?}");
    assert!(!v.external[0].law.unwrap().follows());
}
