//! The conformance test of the links, written once and run over each of the three: iceoryx2
//! (every role a thread of this process, each with its own node, over the real services),
//! threads over channels, and Unix domain sockets (`hmas-uds`: the plant's hub on a socket of
//! its own, every other role connecting to it from its own thread). Over any link the runtime's
//! tasks must show every tick exactly as `Simulation` does (events included) on paper-fig3,
//! -fig8 and -fig1; the plant's start barrier must say who is missing; a missing agent must
//! end the plant's wait in an error rather than hang. A stop reaching every wait is checked
//! over threads and Unix sockets here, and over iceoryx2 by the process tests (`faults.rs`: its
//! stop is a signal to the whole process).

use hmas_bus::link::{AgentLink, CoordinatorLink, ObserverLink, PlantLink, Waiting};
use hmas_bus::run::Run;
use hmas_bus::services::{Bus, Limits};
use hmas_bus::wait::WaitStrategy;
use hmas_model::{Model, Simulation};
use hmas_runtime::agent::AgentTask;
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::msg::Control;
use hmas_runtime::plant::{Pacing, PlantTask};
use hmas_runtime::ports::StateView;
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, ObserverPorts, PlantPorts, ProcessLink};
use hmas_runtime::threads::{AgentThread, CoordinatorThread, ObserverThread, PlantThread};
use hmas_runtime::{LinkError, LoopMode};
use hmas_tests::{scenario, seen, Seen};
use hmas_uds::{AgentLink as UdsAgent, CoordinatorLink as UdsCoordinator, Hub};
use hmas_uds::{ObserverLink as UdsObserver, UdsError};
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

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
    /// A host of `agents`' (their controls in one message a tick).
    fn host(&self, agents: std::ops::Range<usize>) -> impl AgentPorts {
        self.agent(agents.start)
    }
}

/// The lease of these runs' zenoh sessions: zenoh's default, not a run's 2 s. Here every role's
/// session lives in this one (unoptimised) process, on two CPUs beside the other tests, and a CI
/// run saw a session go unanswered past 2 s ("observer left the run") with whole runs already
/// taking turns. What a lease detects, a host gone, is tested with processes of their own
/// (`machines.rs`) with the run's lease.
const ZENOH_LEASE: Duration = Duration::from_secs(10);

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
    peers_block: false,
};

impl Link for Iceoryx {
    fn plant(&self) -> impl PlantPorts {
        PlantLink::open(self.bus("plant"), WAITING).unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        CoordinatorLink::open(self.bus("coordinator"), WAITING).unwrap()
    }
    fn agent(&self, i: usize) -> impl AgentPorts {
        AgentLink::open(self.bus(&format!("agent-{i}")), 1, WAITING).unwrap()
    }
    fn observer(&self) -> impl ObserverPorts {
        ObserverLink::open(self.bus("observer"), WAITING).unwrap()
    }
    fn host(&self, agents: std::ops::Range<usize>) -> impl AgentPorts {
        let name = hmas_runtime::agent::host_name(&agents);
        AgentLink::open(self.bus(&name), agents.len(), WAITING).unwrap()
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
        Self::of(hmas_runtime::threads::Link::new(n, 1, WAITING), 0)
    }

    /// A far link of `n` agents, seen through a bridge: agent i's ports in slot i − 2, since
    /// agents 0 and 1 are on the near link; no observer, and no coordinator (its end dropped,
    /// so that no state waits for it).
    fn far(n: usize) -> Self {
        let far = Self::of(hmas_runtime::threads::Link::new(n - 2, 0, WAITING), 2);
        drop(far.coordinator.lock().unwrap().take());
        far
    }

    /// The ports of `l`, its agents' from slot `skip` on.
    fn of(l: hmas_runtime::threads::Link, skip: usize) -> Self {
        Self {
            plant: Mutex::new(Some(l.plant)),
            coordinator: Mutex::new(Some(l.coordinator)),
            agents: Mutex::new(
                (0..skip)
                    .map(|_| None)
                    .chain(l.agents.into_iter().map(Some))
                    .collect(),
            ),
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

/// Unix sockets: the plant's hub on a path of its own, every other role connecting to it.
struct Uds {
    path: PathBuf,
    n: usize,
    hash: [u8; 32],
    waiting: hmas_uds::Waiting,
}

impl Uds {
    /// A run of `n` agents on the scenario hashing to `hash`; every wait gives up after
    /// `timeout`.
    fn new(n: usize, hash: [u8; 32], timeout: Duration) -> Self {
        static SEQ: AtomicUsize = AtomicUsize::new(0);
        let name = format!(
            "hmas-links-{}-{}.sock",
            std::process::id(),
            SEQ.fetch_add(1, Ordering::Relaxed)
        );
        Self {
            path: std::env::temp_dir().join(name),
            n,
            hash,
            waiting: hmas_uds::Waiting::new(WaitStrategy::Block, timeout),
        }
    }

    fn hub(&self) -> Hub {
        Hub::bind(&self.path, self.n, self.hash, self.waiting.clone()).unwrap()
    }

    fn agent_link(&self, i: usize) -> UdsAgent {
        UdsAgent::connect(&self.path, i, self.hash, self.waiting.clone()).unwrap()
    }

    fn coordinator_link(&self) -> UdsCoordinator {
        UdsCoordinator::connect(&self.path, self.hash, self.waiting.clone()).unwrap()
    }

    fn observer_link(&self) -> UdsObserver {
        UdsObserver::connect(&self.path, self.hash, self.waiting.clone()).unwrap()
    }
}

impl Link for Uds {
    fn plant(&self) -> impl PlantPorts {
        self.hub()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        self.coordinator_link()
    }
    fn agent(&self, i: usize) -> impl AgentPorts {
        self.agent_link(i)
    }
    fn observer(&self) -> impl ObserverPorts {
        self.observer_link()
    }
}

/// zenoh: the plant's session a router listening on a free port of 127.0.0.1, every other
/// role's a client of it (as `hmas run --link zenoh` makes them), one run key per instance.
struct Zenoh {
    endpoint: String,
    run: String,
    /// States cut per agent to `range_sq` (as a bridge's plant side sends them to hosts), if
    /// set; each agent reads its own.
    cut: Option<Option<f64>>,
}

impl Zenoh {
    fn new() -> Self {
        static RUNS: AtomicUsize = AtomicUsize::new(0);
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let k = RUNS.fetch_add(1, Ordering::Relaxed);
        Self {
            endpoint: format!("tcp/127.0.0.1:{port}"),
            run: format!("links-{}-{k}", std::process::id()),
            cut: None,
        }
    }

    /// A far link of `n` agents whose states are cut to each agent's reach within `range_sq`.
    fn cut(range_sq: Option<f64>) -> Self {
        Self {
            cut: Some(range_sq),
            ..Self::new()
        }
    }

    /// The link of role `name`; the plant's `listen`s.
    fn processes(&self, name: &str, listen: bool) -> hmas_zenoh::Processes {
        let endpoints = vec![self.endpoint.clone()];
        let bridged = self.cut.map(|range_sq| match listen {
            true => hmas_zenoh::Bridged::Plant {
                hosts: (0..MAX_AGENTS)
                    .map(|i| (format!("agent-{i}"), i..i + 1))
                    .collect(),
                range_sq,
                hold: None,
            },
            false => hmas_zenoh::Bridged::Host,
        });
        hmas_zenoh::Processes {
            endpoints: match listen {
                true => hmas_zenoh::Endpoints {
                    listen: endpoints,
                    connect: vec![],
                },
                false => hmas_zenoh::Endpoints {
                    listen: vec![],
                    connect: endpoints,
                },
            },
            run: self.run.clone(),
            name: name.to_owned(),
            waiting: hmas_uds::Waiting::new(WaitStrategy::Block, TIMEOUT),
            bridged,
            lease: ZENOH_LEASE,
        }
    }
}

impl Link for Zenoh {
    fn plant(&self) -> impl PlantPorts {
        self.processes("plant", true).plant().unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        self.processes("coordinator", false).coordinator().unwrap()
    }
    fn agent(&self, i: usize) -> impl AgentPorts {
        self.processes(&format!("agent-{i}"), false)
            .agents(i..i + 1)
            .unwrap()
    }
    fn observer(&self) -> impl ObserverPorts {
        self.processes("observer", false).observer().unwrap()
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
    run_beside(link, (m, hash), 0..m.agents(), || {}, Duration::ZERO)
}

/// [`run_over`] with only the agents `local` on `link`, and `beside` on a thread of its own
/// (the others' way in: a bridge). With a `late` observer, the plant's ports open only after
/// the observer's, and the observer waits `late` before it takes its first state.
fn run_beside(
    link: &impl Link,
    (m, hash): (&Model, [u8; 32]),
    local: std::ops::Range<usize>,
    beside: impl FnOnce() + Send,
    late: Duration,
) -> Vec<Seen> {
    let lockstep = Pacing::LOCKSTEP;
    let bridged = usize::from(local.len() < m.agents());
    let (opened, observing) = std::sync::mpsc::channel();
    std::thread::scope(|s| {
        let observer = s.spawn(move || {
            let mut ports = link.observer();
            let _ = opened.send(());
            std::thread::sleep(late);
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
        for i in local.clone() {
            s.spawn(move || {
                let mut ports = link.agent(i);
                let task = AgentTask::new(m, i, hash).unwrap();
                hmas_runtime::agent::run(
                    &mut ports,
                    std::slice::from_ref(&task),
                    false,
                    &mut |_| {},
                )
                .unwrap()
            });
        }
        s.spawn(beside);
        if !late.is_zero() {
            observing.recv().unwrap();
        }
        let mut ports = link.plant();
        let mut task = PlantTask::new(m, hash);
        let readers = local.len() + bridged + 2;
        let (end, stats) = hmas_runtime::plant::run(
            &mut ports,
            &mut task,
            readers,
            lockstep,
            TIMEOUT,
            &mut |_, _| {},
        );
        end.unwrap();
        assert_eq!(stats.ticks, m.ticks + 1);
        observer.join().unwrap()
    })
}

/// Whole runs take turns: each runs every role on a thread of its own, waiting by yielding, and
/// several at once on two CPUs starved a zenoh session's keep-alives past its 2 s lease (a CI
/// dry run: "observer left the run").
fn one_run() -> std::sync::MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Over the links `make` makes (for N agents), the tasks show each scenario exactly as
/// `Simulation` does.
fn conforms(make: impl Fn(usize) -> Box<dyn FnOnce(&Model, [u8; 32]) -> Vec<Seen>>) {
    let _one = one_run();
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

/// An observer whose ports opened before the plant's, and that takes its first state late,
/// still sees every tick of paper-fig8 over `link`, as `Simulation` shows them. Over iceoryx2
/// it lost ticks 8 to 12 (its buffer of 8 full, then states dropped while its subscriber had
/// not yet joined the plant's publisher), until the plant waited for it before State(1).
fn a_late_observer_misses_nothing<L: Link>(link: impl FnOnce(usize, [u8; 32]) -> L) {
    let _one = one_run();
    let (m, hash) = model("paper-fig8.toml");
    let mut sim = Vec::new();
    Simulation::new(&m).run(|v| sim.push(seen(v)));
    let late = Duration::from_millis(300);
    let link = link(m.agents(), hash);
    let got = run_beside(&link, (&m, hash), 0..m.agents(), || {}, late);
    let seen: std::collections::HashSet<u64> = got.iter().map(|s| s.k).collect();
    let missed: Vec<u64> = sim
        .iter()
        .map(|s| s.k)
        .filter(|k| !seen.contains(k))
        .collect();
    assert_eq!(missed, Vec::<u64>::new(), "ticks the observer missed");
    assert_eq!(got, sim);
}

#[test]
fn a_late_observer_misses_nothing_over_iceoryx2() {
    a_late_observer_misses_nothing(|n, _| Iceoryx::new(n));
}

/// (Over Unix sockets an observer cannot open before the plant's hub listens.)
#[test]
fn a_late_observer_misses_nothing_over_threads() {
    a_late_observer_misses_nothing(|n, _| Threads::new(n));
}

/// A real-time run of paper-fig8 cut to 6 ticks of 100 ms (deadline 80 ms) in which agent 0
/// takes 300 ms before it reads its first state, as a host does whose first tick is slow (256
/// agents: 2.4 to 4 ms against 0.3). Tick 0 is the start, waited for in full as in lockstep,
/// and the clock starts with State(1), so no control is missed and no tick is late. With the
/// clock started at State(0) the test failed: 3 controls missed over threads, 1 missed and 2
/// ticks late over iceoryx2.
fn a_slow_start_costs_real_time_nothing(link: &impl Link) -> hmas_runtime::stats::LoopStats {
    let (mut m, hash) = model("paper-fig8.toml");
    m.ticks = 6;
    let m = &m;
    let realtime = Pacing {
        mode: LoopMode::Realtime,
        period: Duration::from_millis(100),
        deadline: Duration::from_millis(80),
    };
    std::thread::scope(|s| {
        s.spawn(|| {
            let mut ports = link.observer();
            let (r, _) = hmas_recorder::live::observe(&mut ports, m, false, TIMEOUT, |_, _| Ok(()));
            r.unwrap()
        });
        s.spawn(|| {
            let mut ports = link.coordinator();
            hmas_runtime::coordinator::run(&mut ports, &mut CoordinatorTask::new(m), &mut |_| {})
                .unwrap()
        });
        for i in 0..m.agents() {
            s.spawn(move || {
                let mut ports = link.agent(i);
                if i == 0 {
                    std::thread::sleep(Duration::from_millis(300));
                }
                let task = AgentTask::new(m, i, hash).unwrap();
                hmas_runtime::agent::run(&mut ports, std::slice::from_ref(&task), true, &mut |_| {})
                    .unwrap()
            });
        }
        let mut ports = link.plant();
        let mut task = PlantTask::new(m, hash);
        let (end, stats) = hmas_runtime::plant::run(
            &mut ports,
            &mut task,
            m.agents() + 2,
            realtime,
            TIMEOUT,
            &mut |_, _| {},
        );
        end.unwrap();
        assert_eq!(stats.ticks, m.ticks + 1);
        stats
    })
}

#[test]
fn a_slow_start_costs_real_time_nothing_over_threads() {
    let _one = one_run();
    let stats = a_slow_start_costs_real_time_nothing(&Threads::new(4));
    assert_eq!((stats.missed, stats.late), (0, 0), "{stats:?}");
}

#[test]
fn a_slow_start_costs_real_time_nothing_over_iceoryx2() {
    let _one = one_run();
    let stats = a_slow_start_costs_real_time_nothing(&Iceoryx::new(4));
    assert_eq!((stats.missed, stats.late), (0, 0), "{stats:?}");
}

#[test]
fn the_tasks_over_iceoryx2_are_the_simulator_bit_for_bit() {
    conforms(|n| Box::new(move |m, hash| run_over(&Iceoryx::new(n), m, hash)));
}

#[test]
fn the_tasks_over_threads_are_the_simulator_bit_for_bit() {
    conforms(|n| Box::new(move |m, hash| run_over(&Threads::new(n), m, hash)));
}

#[test]
fn the_tasks_over_unix_sockets_are_the_simulator_bit_for_bit() {
    conforms(|n| Box::new(move |m, hash| run_over(&Uds::new(n, hash, TIMEOUT), m, hash)));
}

#[test]
fn the_tasks_over_zenoh_are_the_simulator_bit_for_bit() {
    conforms(|_| Box::new(move |m, hash| run_over(&Zenoh::new(), m, hash)));
}

/// Agents 0 and 1 on a near link with the plant; the others on a far one, joined to it by a
/// bridge ([`hmas_runtime::bridge`]) that is a host of them on the near link and the plant
/// on the far one.
fn run_bridged(near: &impl Link, far: &impl Link, m: &Model, hash: [u8; 32]) -> Vec<Seen> {
    run_bridged_with(near, far, (m, hash), |i| far.agent(i))
}

/// [`run_bridged`], far agent i's ports made by `far_agent(i)`.
fn run_bridged_with<P: AgentPorts>(
    near: &impl Link,
    far: &impl Link,
    (m, hash): (&Model, [u8; 32]),
    far_agent: impl Fn(usize) -> P + Sync,
) -> Vec<Seen> {
    let (local, remote) = (0..2, 2..m.agents());
    let bridge = || {
        std::thread::scope(|s| {
            for i in remote.clone() {
                let far_agent = &far_agent;
                s.spawn(move || {
                    let mut ports = far_agent(i);
                    let task = AgentTask::new(m, i, hash).unwrap();
                    let tasks = std::slice::from_ref(&task);
                    hmas_runtime::agent::run(&mut ports, tasks, false, &mut |_| {}).unwrap()
                });
            }
            let mut far_plant = far.plant();
            far_plant.await_peers(remote.len()).unwrap();
            let mut near_host = near.host(remote.clone());
            let b = hmas_runtime::bridge::Bridge {
                agents: remote.len(),
                last: m.ticks,
                bound: TIMEOUT,
                newest: false,
            };
            hmas_runtime::bridge::run(&mut near_host, &mut far_plant, &b, &mut |_| {}).unwrap();
        })
    };
    run_beside(near, (m, hash), local, bridge, Duration::ZERO)
}

/// The agents a cut-state plant sends to (more than any scenario here has: the others' keys
/// have no subscriber).
const MAX_AGENTS: usize = 8;

/// Agent ports that count the positions a state left out (+∞).
struct Counting<P> {
    ports: P,
    cut: Arc<AtomicUsize>,
}

impl<P: AgentPorts> AgentPorts for Counting<P> {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let cut = &self.cut;
        self.ports.state(newest, |(h, x)| {
            let out = x.iter().filter(|p| p.x.is_infinite()).count();
            cut.fetch_add(out, Ordering::Relaxed);
            f((h, x))
        })
    }
    fn controls(&mut self, c: &[Control]) -> Result<(), LinkError> {
        self.ports.controls(c)
    }
}

#[test]
fn states_cut_to_a_hosts_reach_give_the_same_bits() {
    let _one = one_run();
    // paper-fig3 with a communication range that its agents start well beyond.
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).unwrap();
    let text = text.replace("duration = 30.0", "duration = 5.0").replacen(
        "[coupling]\n",
        "[coupling]\nrange = 0.8\n",
        1,
    );
    let (m, hash) = (
        Model::load(&text, "ranged").unwrap(),
        hmas_model::model::scenario_hash(&text),
    );
    assert!(m.coupling.range_sq.is_some());
    let mut sim = Vec::new();
    Simulation::new(&m).run(|v| sim.push(seen(v)));
    let cut = Arc::new(AtomicUsize::new(0));
    let far = Zenoh::cut(m.coupling.range_sq);
    let got = run_bridged_with(&Threads::new(3), &far, (&m, hash), |i| Counting {
        ports: far.agent(i),
        cut: Arc::clone(&cut),
    });
    assert!(
        cut.load(Ordering::Relaxed) > 0,
        "no position was ever left out"
    );
    assert_eq!(got, sim, "through cut states");
}

#[test]
fn a_bridge_between_two_links_is_the_simulator_bit_for_bit() {
    // Threads on both sides: the near link has a slot for each local agent and the bridge's.
    conforms(|n| {
        Box::new(move |m, hash| {
            let far = Threads::far(n);
            run_bridged(&Threads::new(3), &far, m, hash)
        })
    });
    // iceoryx2 near, zenoh far: what a run across hosts does on its first host.
    conforms(|n| Box::new(move |m, hash| run_bridged(&Iceoryx::new(n), &Zenoh::new(), m, hash)));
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
    barrier_names_the_missing(Uds::new(2, [0; 32], short).hub(), 4);
}

#[test]
fn the_start_barrier_over_unix_sockets_names_the_roles_missing() {
    let uds = Uds::new(2, [7; 32], Duration::from_secs(2));
    let mut hub = uds.hub();
    std::thread::scope(|s| {
        let agent = s.spawn(|| uds.agent_link(1));
        hub.await_peers(1).unwrap();
        let e = hub.await_peers(3).unwrap_err();
        assert!(matches!(e, LinkError::Startup(_)), "{e}");
        let e = e.to_string();
        let says = |what: &str| e.contains(what);
        assert!(
            says("1 of 3") && says("agent 0") && says("the coordinator"),
            "{e}"
        );
        assert!(!says("agent 1"), "{e}");
        drop(agent.join().unwrap());
    });
}

#[test]
fn a_role_of_another_scenario_is_refused_over_unix_sockets() {
    let uds = Uds::new(2, [1; 32], Duration::from_secs(2));
    let mut hub = uds.hub();
    std::thread::scope(|s| {
        let agent = s.spawn(|| UdsAgent::connect(&uds.path, 0, [2; 32], uds.waiting.clone()));
        let e = hub.await_peers(3).unwrap_err();
        assert!(matches!(e, LinkError::Startup(_)), "{e}");
        assert!(
            e.to_string().contains("agent 0 loaded another scenario"),
            "{e}"
        );
        let Err(LinkError::Transport(e)) = agent.join().unwrap() else {
            panic!("the agent was let in");
        };
        let refused = e.downcast_ref::<UdsError>();
        assert!(
            matches!(refused, Some(UdsError::OtherScenario { own, plant, .. })
                if *own == "02".repeat(32) && *plant == "01".repeat(32)),
            "{e}"
        );
    });
}

/// A plant waiting for a control that never comes ends in an error (over iceoryx2, and over
/// Unix sockets to agents that are up and silent, a timeout; over threads and Unix sockets,
/// once the agents' ends are dropped, the peer is gone); `leave` runs once the state is out.
fn missing_control_is_an_error(mut plant: impl PlantPorts, leave: impl FnOnce()) -> LinkError {
    let (m, hash) = model("paper-fig3.toml");
    let task = PlantTask::new(&m, hash);
    plant.publish(&task.header(false, 0), task.x()).unwrap();
    leave();
    plant
        .controls(Duration::from_millis(300), |_| false)
        .unwrap_err()
}

/// The hub of `uds` past its start barrier with every agent in, and the agents' ports.
fn with_agents(uds: &Uds) -> (Hub, Vec<UdsAgent>) {
    let mut hub = uds.hub();
    std::thread::scope(|s| {
        let agents: Vec<_> = (0..uds.n)
            .map(|i| s.spawn(move || uds.agent_link(i)))
            .collect();
        hub.await_peers(uds.n).unwrap();
        let agents = agents.into_iter().map(|a| a.join().unwrap()).collect();
        (hub, agents)
    })
}

#[test]
fn a_missing_agent_ends_the_plants_wait() {
    let ice = Iceoryx::new(4);
    let plant = PlantLink::open(ice.bus("plant"), WAITING).unwrap();
    let e = missing_control_is_an_error(plant, || {});
    assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
    let hmas_runtime::threads::Link { plant, agents, .. } =
        hmas_runtime::threads::Link::new(4, 0, WAITING);
    drop(agents);
    let e = missing_control_is_an_error(plant, || {});
    assert!(matches!(e, LinkError::PeerGone { .. }), "{e}");
    // Over Unix sockets: agents that are up and silent, and agents that left.
    let (m, hash) = model("paper-fig3.toml");
    let (hub, silent) = with_agents(&Uds::new(m.agents(), hash, TIMEOUT));
    let e = missing_control_is_an_error(hub, || {});
    assert!(matches!(e, LinkError::Timeout { .. }), "{e}");
    drop(silent);
    let (hub, agents) = with_agents(&Uds::new(m.agents(), hash, TIMEOUT));
    let e = missing_control_is_an_error(hub, move || drop(agents));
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

#[test]
fn a_stop_reaches_every_wait_over_unix_sockets() {
    let uds = Uds::new(1, [3; 32], TIMEOUT);
    let mut hub = uds.hub();
    let (mut agent, mut coordinator, mut observer) = std::thread::scope(|s| {
        let agent = s.spawn(|| uds.agent_link(0));
        let coordinator = s.spawn(|| uds.coordinator_link());
        let observer = s.spawn(|| uds.observer_link());
        hub.await_peers(3).unwrap();
        let (a, c, o) = (agent.join(), coordinator.join(), observer.join());
        (a.unwrap(), c.unwrap(), o.unwrap())
    });
    let stopped = |r: Result<(), LinkError>| matches!(r, Err(LinkError::Interrupted));
    // A wait that is asleep when the stop comes ends within a slice.
    let start = Instant::now();
    std::thread::scope(|s| {
        s.spawn(|| {
            std::thread::sleep(Duration::from_millis(100));
            uds.waiting.stop();
        });
        assert!(stopped(agent.state(false, |_| ())));
    });
    assert!(start.elapsed() < TIMEOUT / 4, "{:?}", start.elapsed());
    assert!(stopped(coordinator.state(|_, _| ())));
    assert!(stopped(observer.state(|_| ())));
    assert!(stopped(hub.controls(TIMEOUT, |_| false)));
    assert!(stopped(hub.mode(1).map(drop)));
    assert!(stopped(hub.await_peers(4)));
    let late = UdsAgent::connect(&uds.path, 0, uds.hash, uds.waiting.clone());
    assert!(stopped(late.map(drop)));
}
