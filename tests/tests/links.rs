//! The conformance test of the links, written once and run over each of them: iceoryx2 (every
//! role a thread of this process, each with its own node, over the real services) and threads
//! over channels. Over any link the runtime's tasks must show every tick exactly as
//! `Simulation` does (events included) on paper-fig3, -fig8 and -fig1; the plant's start
//! barrier must say who is missing; a missing agent must end the plant's wait in an error
//! rather than hang. A stop reaching every wait is checked over threads here, and over
//! iceoryx2 by the process tests (`faults.rs`: its stop is a signal to the whole process).

use hmas_bus::link::{AgentLink, CoordinatorLink, ObserverLink, PlantLink, Waiting};
use hmas_bus::run::Run;
use hmas_bus::services::{Bus, Limits};
use hmas_bus::wait::WaitStrategy;
use hmas_model::{Model, Simulation};
use hmas_runtime::agent::AgentTask;
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::plant::{Pacing, PlantTask};
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, ObserverPorts, PlantPorts};
use hmas_runtime::threads::{AgentThread, CoordinatorThread, ObserverThread, PlantThread};
use hmas_runtime::{LinkError, LoopMode};
use hmas_tests::{scenario, seen, Seen};
use std::sync::Mutex;
use std::time::Duration;

/// Every wait's bound in these runs (generous: a loaded CI machine).
const TIMEOUT: Duration = Duration::from_secs(20);

/// A link's ports for a run of `n` agents: made on the thread that uses them (iceoryx2's are
/// bound to their thread).
trait Link: Sync {
    /// The plant's.
    fn plant(&self) -> impl PlantPorts;
    /// The coordinator's.
    fn coordinator(&self) -> impl CoordinatorPorts;
    /// Agent `i`'s.
    fn agent(&self, i: usize) -> impl AgentPorts;
    /// The observer's.
    fn observer(&self) -> impl ObserverPorts;
}

/// iceoryx2: one run, a node per role.
struct Iceoryx {
    run: Run,
    n: usize,
}

impl Iceoryx {
    fn new(n: usize) -> Self {
        let base = std::env::temp_dir().join(format!("hmas-links-{}", std::process::id()));
        Self {
            run: Run::create(&base).unwrap(),
            n,
        }
    }

    fn bus(&self, name: &str) -> Bus {
        let run = Run::join(self.run.base(), self.run.id()).unwrap();
        Bus::new(&run, name, Limits::of(LoopMode::Lockstep, self.n)).unwrap()
    }
}

const WAITING: Waiting = Waiting {
    strategy: WaitStrategy::Block,
    timeout: TIMEOUT,
};

impl Link for Iceoryx {
    fn plant(&self) -> impl PlantPorts {
        PlantLink::open(self.bus("plant"), WAITING).unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        CoordinatorLink::open(self.bus("coordinator"), WAITING).unwrap()
    }
    fn agent(&self, i: usize) -> impl AgentPorts {
        AgentLink::open(self.bus(&format!("agent-{i}")), WAITING).unwrap()
    }
    fn observer(&self) -> impl ObserverPorts {
        ObserverLink::open(self.bus("observer"), WAITING).unwrap()
    }
}

/// Threads: the ports made at once, each handed out once.
struct Threads {
    plant: Mutex<Option<PlantThread>>,
    coordinator: Mutex<Option<CoordinatorThread>>,
    agents: Mutex<Vec<Option<AgentThread>>>,
    observer: Mutex<Option<ObserverThread>>,
}

impl Threads {
    fn new(n: usize) -> Self {
        let l = hmas_runtime::threads::Link::new(n, 1, WAITING);
        Self {
            plant: Mutex::new(Some(l.plant)),
            coordinator: Mutex::new(Some(l.coordinator)),
            agents: Mutex::new(l.agents.into_iter().map(Some).collect()),
            observer: Mutex::new(l.observers.into_iter().next()),
        }
    }
}

/// The one thing `slot` held.
fn once<T>(slot: &mut Option<T>) -> T {
    slot.take().expect("each port is taken once")
}

impl Link for Threads {
    fn plant(&self) -> impl PlantPorts {
        once(&mut self.plant.lock().unwrap())
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        once(&mut self.coordinator.lock().unwrap())
    }
    fn agent(&self, i: usize) -> impl AgentPorts {
        once(&mut self.agents.lock().unwrap()[i])
    }
    fn observer(&self) -> impl ObserverPorts {
        once(&mut self.observer.lock().unwrap())
    }
}

fn model(name: &str) -> (Model, [u8; 32]) {
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    (
        Model::load(&text, name).unwrap(),
        hmas_model::model::scenario_hash(&text),
    )
}

/// Runs every role of `m` over `link`, each on its own thread (the plant on this one), in
/// lockstep; what the observer saw.
fn run_over(link: &impl Link, m: &Model, hash: [u8; 32]) -> Vec<Seen> {
    let lockstep = Pacing {
        mode: LoopMode::Lockstep,
        period: Duration::ZERO,
        deadline: Duration::ZERO,
    };
    std::thread::scope(|s| {
        let observer = s.spawn(|| {
            let mut ports = link.observer();
            let mut out = Vec::new();
            let (r, _) = hmas_recorder::live::observe(&mut ports, m, true, TIMEOUT, |v, _| {
                out.push(seen(v));
                Ok(())
            });
            r.unwrap_or_else(|e| panic!("{e} after tick {:?}", out.last().map(|s: &Seen| s.k)));
            out
        });
        s.spawn(|| {
            let mut ports = link.coordinator();
            hmas_runtime::coordinator::run(&mut ports, &mut CoordinatorTask::new(m), &mut |_| {})
                .unwrap()
        });
        for i in 0..m.agents() {
            s.spawn(move || {
                let mut ports = link.agent(i);
                let task = AgentTask::new(m, i, hash).unwrap();
                hmas_runtime::agent::run(&mut ports, &task, false, &mut |_| {}).unwrap()
            });
        }
        let mut ports = link.plant();
        let mut task = PlantTask::new(m, hash);
        let readers = m.agents() + 2;
        let (end, stats) = hmas_runtime::plant::run(
            &mut ports,
            &mut task,
            readers,
            lockstep,
            TIMEOUT,
            &mut |_| {},
        );
        end.unwrap();
        assert_eq!(stats.ticks, m.ticks + 1);
        observer.join().unwrap()
    })
}

/// Over the links `make` makes (for N agents), the tasks show each scenario exactly as
/// `Simulation` does.
fn conforms(make: impl Fn(usize) -> Box<dyn FnOnce(&Model, [u8; 32]) -> Vec<Seen>>) {
    for name in ["paper-fig3.toml", "paper-fig8.toml", "paper-fig1.toml"] {
        let (m, hash) = model(name);
        let mut sim = Vec::new();
        Simulation::new(&m).run(|v| sim.push(seen(v)));
        let got = make(m.agents())(&m, hash);
        assert_eq!(got.len(), sim.len(), "{name}: ticks shown");
        for (a, b) in got.iter().zip(&sim) {
            assert_eq!(a, b, "{name}: tick {}", b.k);
        }
        let switches = sim.iter().any(|s| !s.events.is_empty());
        assert!(switches || name == "paper-fig3.toml", "{name} has events");
    }
}

#[test]
fn the_tasks_over_iceoryx2_are_the_simulator_bit_for_bit() {
    conforms(|n| Box::new(move |m, hash| run_over(&Iceoryx::new(n), m, hash)));
}

#[test]
fn the_tasks_over_threads_are_the_simulator_bit_for_bit() {
    conforms(|n| Box::new(move |m, hash| run_over(&Threads::new(n), m, hash)));
}

/// The start barrier over `link`: a plant whose readers never come up says so, in time.
fn barrier_names_the_missing(mut plant: impl PlantPorts, readers: usize) {
    let e = plant.await_peers(readers).unwrap_err();
    assert!(matches!(e, LinkError::Startup(_)), "{e}");
    assert!(e.to_string().contains(&format!("of {readers}")), "{e}");
}

#[test]
fn the_start_barrier_says_who_is_missing() {
    let short = Duration::from_millis(300);
    let ice = Iceoryx::new(2);
    let waiting = Waiting {
        timeout: short,
        ..WAITING
    };
    barrier_names_the_missing(PlantLink::open(ice.bus("plant"), waiting).unwrap(), 4);
    barrier_names_the_missing(hmas_runtime::threads::Link::new(2, 1, waiting).plant, 5);
}

/// A plant waiting for a control that never comes ends in an error (over iceoryx2 a
/// timeout; over threads, once the agent's end is dropped, the peer is gone).
fn missing_control_is_an_error(mut plant: impl PlantPorts) -> LinkError {
    let (m, hash) = model("paper-fig3.toml");
    let task = PlantTask::new(&m, hash);
    plant.publish(&task.header(false, 0), task.x()).unwrap();
    plant
        .controls(Duration::from_millis(300), |_| false)
        .unwrap_err()
}

#[test]
fn a_missing_agent_ends_the_plants_wait() {
    let ice = Iceoryx::new(4);
    let e = missing_control_is_an_error(PlantLink::open(ice.bus("plant"), WAITING).unwrap());
    assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
    let hmas_runtime::threads::Link { plant, agents, .. } =
        hmas_runtime::threads::Link::new(4, 0, WAITING);
    drop(agents);
    let e = missing_control_is_an_error(plant);
    assert!(matches!(e, LinkError::PeerGone { .. }), "{e}");
}

#[test]
fn a_stop_reaches_every_wait_over_threads() {
    let link = hmas_runtime::threads::Link::new(2, 1, WAITING);
    let hmas_runtime::threads::Link {
        mut coordinator,
        mut agents,
        mut observers,
        shared,
        ..
    } = link;
    shared.stop();
    let stopped = |r: Result<(), LinkError>| matches!(r, Err(LinkError::Interrupted));
    assert!(stopped(agents[0].state(false, |_| ())));
    assert!(stopped(coordinator.state(|_, _| ())));
    assert!(stopped(observers[0].state(|_| ())));
}
