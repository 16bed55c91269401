//! The conformance suite of the links, written once: every property is a function generic over
//! the link ([`Link`]), and [`every_link!`] instantiates each for all four — iceoryx2 (every
//! role a thread of this process, each with its own node, over the real services), threads
//! over channels, Unix domain sockets (`hmas-uds`: the plant's hub on a socket of its own,
//! every other role connecting to it from its own thread) and zenoh (the plant's session a
//! router on loopback, every other role a client) — as iceoryx2's own `generic_tests` are
//! instantiated for every service type. Each link appears in the test names
//! (`iceoryx2::bit_for_bit`, `uds::agent_hosts`, …).
//!
//! A property a link cannot have is a capability it refuses ([`hmas_links::Capability`],
//! [`Link::LINK`]): the property then checks that the refusal is clear (it names the link, why
//! not, and the links that can), instead of skipping the link.

use hmas_iceoryx2::link::{AgentLink, CoordinatorLink, ObserverLink, PlantLink};
use hmas_iceoryx2::services::{Bus, Limits};
use hmas_links::Capability;
use hmas_model::{Model, Simulation};
use hmas_plumbing::Run;
use hmas_runtime::agent::AgentTask;
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::msg::Control;
use hmas_runtime::plant::{Pacing, PlantTask};
use hmas_runtime::ports::{
    AgentPorts, CoordinatorPorts, ObserverPorts, PlantPorts, ProcessLink, StateView,
};
use hmas_runtime::threads::{AgentThread, CoordinatorThread, ObserverThread, PlantThread};
use hmas_runtime::wait::{WaitStrategy, Waiting};
use hmas_runtime::{LinkError, LoopMode};
use hmas_tests::{scenario, seen, Seen};
use std::ops::Range;
use std::path::PathBuf;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Every wait's bound in these runs (generous: a loaded CI machine).
const TIMEOUT: Duration = Duration::from_secs(20);

/// A link's ports for one run, made on the thread that uses them (iceoryx2's are bound to
/// their thread).
trait Link: Sync + Sized {
    /// The link as `hmas run --link` names it, when it is one (threads are not: every role is
    /// a thread of one process); its capabilities say what it refuses.
    const LINK: Option<hmas_links::Link>;
    /// A run of `n` agents on the scenario hashing to `hash`, every wait bounded by `timeout`.
    fn new(n: usize, hash: [u8; 32], timeout: Duration) -> Self;
    /// [`Link::new`] for a real-time run (a link whose buffers behave otherwise in real time
    /// says so here).
    fn real_time(n: usize, hash: [u8; 32], timeout: Duration) -> Self {
        Self::new(n, hash, timeout)
    }
    /// The plant's ports.
    fn plant(&self) -> impl PlantPorts;
    /// The coordinator's.
    fn coordinator(&self) -> impl CoordinatorPorts;
    /// Agent `i`'s, loaded with the scenario hashing to `hash`.
    fn agent_of(&self, i: usize, hash: [u8; 32]) -> Result<impl AgentPorts, LinkError>;
    /// The observer's.
    fn observer(&self) -> impl ObserverPorts;
    /// A host of `agents`' (their controls in one message a tick), or the link's refusal.
    fn host(&self, agents: Range<usize>) -> Result<impl AgentPorts, LinkError>;
    /// Whether an observer's ports can open before the plant's (a role of the socket links
    /// connects to the plant: it is up only once the plant listens).
    const OPENS_BEFORE_PLANT: bool;
    /// Asks every wait of the run's ports to end.
    fn stop(&self);
    /// The hash of the run.
    fn hash(&self) -> [u8; 32];

    /// Agent `i`'s ports.
    fn agent(&self, i: usize) -> impl AgentPorts {
        self.agent_of(i, self.hash()).unwrap()
    }
    /// Whether the link can do `c` (threads can do what the runtime can).
    fn can(c: Capability) -> bool {
        Self::LINK.is_none_or(|l| l.can(c))
    }
}

/// How every port of a test run waits: blocking, bounded by `timeout`, with a stop flag of
/// the run's own.
fn waiting(timeout: Duration) -> Waiting {
    Waiting::new(WaitStrategy::Block, timeout)
}

/// iceoryx2: one run, a node per role.
struct Iceoryx {
    run: Run,
    n: usize,
    hash: [u8; 32],
    waiting: Waiting,
    /// The run's mode: its services' limits (real time overwrites a full buffer's oldest).
    mode: LoopMode,
}

impl Iceoryx {
    fn bus(&self, name: &str) -> Bus {
        let run = Run::join(self.run.base(), self.run.id()).unwrap();
        let limits = Limits::of(self.mode, self.n);
        Bus::new(&run, name, limits, self.waiting.clone()).unwrap()
    }
}

impl Link for Iceoryx {
    const LINK: Option<hmas_links::Link> = Some(hmas_links::Link::Iceoryx2);
    const OPENS_BEFORE_PLANT: bool = true;

    fn new(n: usize, hash: [u8; 32], timeout: Duration) -> Self {
        let base = std::env::temp_dir().join(format!("hmas-links-{}", std::process::id()));
        Self {
            run: hmas_links::create_run(&base).unwrap(),
            n,
            hash,
            waiting: waiting(timeout),
            mode: LoopMode::Lockstep,
        }
    }
    fn real_time(n: usize, hash: [u8; 32], timeout: Duration) -> Self {
        Self {
            mode: LoopMode::Realtime,
            ..Self::new(n, hash, timeout)
        }
    }
    fn plant(&self) -> impl PlantPorts {
        PlantLink::open(self.bus("plant")).unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        CoordinatorLink::open(self.bus("coordinator")).unwrap()
    }
    fn agent_of(&self, i: usize, _: [u8; 32]) -> Result<impl AgentPorts, LinkError> {
        Ok(AgentLink::open(self.bus(&format!("agent-{i}")), 1)?)
    }
    fn observer(&self) -> impl ObserverPorts {
        ObserverLink::open(self.bus("observer")).unwrap()
    }
    fn host(&self, agents: Range<usize>) -> Result<impl AgentPorts, LinkError> {
        let name = hmas_runtime::agent::host_name(&agents);
        Ok(AgentLink::open(self.bus(&name), agents.len())?)
    }
    fn stop(&self) {
        self.waiting.stop();
    }
    fn hash(&self) -> [u8; 32] {
        self.hash
    }
}

/// Threads: the ports made at once, each handed out once.
struct Threads {
    plant: Mutex<Option<PlantThread>>,
    coordinator: Mutex<Option<CoordinatorThread>>,
    agents: Mutex<Vec<Option<AgentThread>>>,
    observer: Mutex<Option<ObserverThread>>,
    waiting: Waiting,
    hash: [u8; 32],
}

impl Threads {
    /// A far link of `n` agents, seen through a bridge: agent i's ports in slot i − 2, since
    /// agents 0 and 1 are on the near link; no observer, and no coordinator (its end dropped,
    /// so that no state waits for it).
    fn far(n: usize, hash: [u8; 32]) -> Self {
        let w = Waiting::new(WaitStrategy::Block, TIMEOUT);
        let far = Self::of(hmas_runtime::threads::Link::new(n - 2, 0, w), 2, hash);
        drop(far.coordinator.lock().unwrap().take());
        far
    }

    /// The ports of `l`, its agents' from slot `skip` on.
    fn of(l: hmas_runtime::threads::Link, skip: usize, hash: [u8; 32]) -> Self {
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
            waiting: l.waiting,
            hash,
        }
    }
}

/// The one thing `slot` held.
fn once<T>(slot: &mut Option<T>) -> T {
    slot.take().expect("each port is taken once")
}

impl Link for Threads {
    const LINK: Option<hmas_links::Link> = None;
    const OPENS_BEFORE_PLANT: bool = true;

    fn new(n: usize, hash: [u8; 32], timeout: Duration) -> Self {
        let w = Waiting::new(WaitStrategy::Block, timeout);
        Self::of(hmas_runtime::threads::Link::new(n, 1, w), 0, hash)
    }
    fn plant(&self) -> impl PlantPorts {
        once(&mut self.plant.lock().unwrap())
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        once(&mut self.coordinator.lock().unwrap())
    }
    fn agent_of(&self, i: usize, _: [u8; 32]) -> Result<impl AgentPorts, LinkError> {
        Ok(once(&mut self.agents.lock().unwrap()[i]))
    }
    fn observer(&self) -> impl ObserverPorts {
        once(&mut self.observer.lock().unwrap())
    }
    /// A host's controls go out on its first agent's ports (every control names its agent);
    /// the others' ports are left unused.
    fn host(&self, agents: Range<usize>) -> Result<impl AgentPorts, LinkError> {
        let mut slots = self.agents.lock().unwrap();
        for i in agents.start + 1..agents.end {
            drop(slots[i].take());
        }
        Ok(once(&mut slots[agents.start]))
    }
    fn stop(&self) {
        self.waiting.stop();
    }
    fn hash(&self) -> [u8; 32] {
        self.hash
    }
}

/// Unix sockets: the plant's hub on a path of its own, every other role connecting to it.
struct Uds {
    path: PathBuf,
    n: usize,
    hash: [u8; 32],
    waiting: Waiting,
}

impl Uds {
    /// The link of one role, as a process of a run over Unix sockets opens it.
    fn processes(&self, hash: [u8; 32]) -> hmas_uds::Processes {
        hmas_uds::Processes {
            path: self.path.clone(),
            agents: self.n,
            hash,
            waiting: self.waiting.clone(),
        }
    }
}

impl Link for Uds {
    const LINK: Option<hmas_links::Link> = Some(hmas_links::Link::Uds);
    const OPENS_BEFORE_PLANT: bool = false;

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
            waiting: waiting(timeout),
        }
    }
    fn plant(&self) -> impl PlantPorts {
        self.processes(self.hash).plant().unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        self.processes(self.hash).coordinator().unwrap()
    }
    fn agent_of(&self, i: usize, hash: [u8; 32]) -> Result<impl AgentPorts, LinkError> {
        self.processes(hash).agents(i..i + 1)
    }
    fn observer(&self) -> impl ObserverPorts {
        self.processes(self.hash).observer().unwrap()
    }
    fn host(&self, agents: Range<usize>) -> Result<impl AgentPorts, LinkError> {
        self.processes(self.hash).agents(agents)
    }
    fn stop(&self) {
        self.waiting.stop();
    }
    fn hash(&self) -> [u8; 32] {
        self.hash
    }
}

/// The lease of these runs' zenoh sessions: zenoh's default, not a run's 2 s. Here every role's
/// session lives in this one (unoptimised) process, on two CPUs beside the other tests, and a CI
/// run saw a session go unanswered past 2 s ("observer left the run") with whole runs already
/// taking turns. What a lease detects, a host gone, is tested with processes of their own
/// (`machines.rs`) with the run's lease.
const ZENOH_LEASE: Duration = Duration::from_secs(10);

/// zenoh: the plant's session a router listening on a free port of 127.0.0.1, every other
/// role's a client of it (as `hmas run --link zenoh` makes them), one run key per instance.
struct Zenoh {
    endpoint: String,
    run: String,
    /// States cut per agent to `range_sq` (as a bridge's plant side sends them to hosts), if
    /// set; each agent reads its own.
    cut: Option<Option<f64>>,
    waiting: Waiting,
    hash: [u8; 32],
}

impl Zenoh {
    /// A far link of agents whose states are cut to each agent's reach within `range_sq`.
    fn cut(range_sq: Option<f64>, hash: [u8; 32]) -> Self {
        Self {
            cut: Some(range_sq),
            ..Self::new(0, hash, TIMEOUT)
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
        let (listen, connect) = match listen {
            true => (endpoints, vec![]),
            false => (vec![], endpoints),
        };
        hmas_zenoh::Processes {
            endpoints: hmas_zenoh::Endpoints { listen, connect },
            run: self.run.clone(),
            name: name.to_owned(),
            waiting: self.waiting.clone(),
            bridged,
            lease: ZENOH_LEASE,
        }
    }
}

impl Link for Zenoh {
    const LINK: Option<hmas_links::Link> = Some(hmas_links::Link::Zenoh);
    const OPENS_BEFORE_PLANT: bool = false;

    fn new(_: usize, hash: [u8; 32], timeout: Duration) -> Self {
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
            waiting: waiting(timeout),
            hash,
        }
    }
    fn plant(&self) -> impl PlantPorts {
        self.processes("plant", true).plant().unwrap()
    }
    fn coordinator(&self) -> impl CoordinatorPorts {
        self.processes("coordinator", false).coordinator().unwrap()
    }
    fn agent_of(&self, i: usize, _: [u8; 32]) -> Result<impl AgentPorts, LinkError> {
        self.processes(&format!("agent-{i}"), false)
            .agents(i..i + 1)
    }
    fn observer(&self) -> impl ObserverPorts {
        self.processes("observer", false).observer().unwrap()
    }
    fn host(&self, agents: Range<usize>) -> Result<impl AgentPorts, LinkError> {
        let name = hmas_runtime::agent::host_name(&agents);
        self.processes(&name, false).agents(agents)
    }
    fn stop(&self) {
        self.waiting.stop();
    }
    fn hash(&self) -> [u8; 32] {
        self.hash
    }
}

fn model(name: &str) -> (Model, [u8; 32]) {
    let text = std::fs::read_to_string(scenario(name)).unwrap();
    (
        Model::load(&text, name).unwrap(),
        hmas_model::model::scenario_hash(&text),
    )
}

/// Every tick of `m` as `Simulation` shows it.
fn simulated(m: &Model) -> Vec<Seen> {
    let mut sim = Vec::new();
    Simulation::new(m).run(|v| sim.push(seen(v)));
    sim
}

/// How the agents of a run are laid out: one a process, in hosts of `k`, or only some of them
/// on this link (the others' way in is `beside`: a bridge).
#[derive(Clone)]
enum Agents {
    /// Each agent its own ports.
    Each(Range<usize>),
    /// Hosts of up to this many.
    Hosts(usize),
}

/// What the observer saw of a run: every role of `m` over `link`, each on its own thread (the
/// plant on this one), paced as `pacing` says, the agents laid out as `agents`, and `beside`
/// on a thread of its own. With a `late` observer, the plant's ports open only once the
/// observer's are opening (opened, on a link where they can open first), and the observer
/// waits `late` before it takes its first state.
fn run_beside<L: Link>(
    link: &L,
    m: &Model,
    (agents, pacing): (Agents, Pacing),
    beside: impl FnOnce() + Send,
    late: Duration,
) -> Vec<Seen> {
    let lockstep = pacing.mode == LoopMode::Lockstep;
    let hash = link.hash();
    let (opened, observing) = std::sync::mpsc::channel();
    let hosts: Vec<Range<usize>> = match &agents {
        Agents::Each(r) => r.clone().map(|i| i..i + 1).collect(),
        Agents::Hosts(k) => (0..m.agents())
            .step_by(*k)
            .map(|i| i..(i + k).min(m.agents()))
            .collect(),
    };
    let bridged = usize::from(matches!(&agents, Agents::Each(r) if r.len() < m.agents()));
    std::thread::scope(|s| {
        let observer = s.spawn(move || {
            if !L::OPENS_BEFORE_PLANT {
                let _ = opened.send(());
            }
            let mut ports = link.observer();
            if L::OPENS_BEFORE_PLANT {
                let _ = opened.send(());
            }
            std::thread::sleep(late);
            let mut out = Vec::new();
            let (r, _) = hmas_recorder::live::observe(&mut ports, m, lockstep, TIMEOUT, |v, _| {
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
        for h in hosts.iter().cloned() {
            s.spawn(move || {
                let tasks: Vec<AgentTask> = h
                    .clone()
                    .map(|i| AgentTask::new(m, i, hash).unwrap())
                    .collect();
                let newest = !lockstep;
                let ran = match h.len() {
                    1 => {
                        let mut ports = link.agent(h.start);
                        hmas_runtime::agent::run(&mut ports, &tasks, newest, &mut |_| {})
                    }
                    _ => {
                        let mut ports = link.host(h.clone()).unwrap();
                        hmas_runtime::agent::run(&mut ports, &tasks, newest, &mut |_| {})
                    }
                };
                ran.unwrap()
            });
        }
        s.spawn(beside);
        if !late.is_zero() {
            observing.recv().unwrap();
        }
        let mut ports = link.plant();
        let mut task = PlantTask::new(m, hash);
        let readers = hosts.len() + bridged + 2;
        let (end, stats) = hmas_runtime::plant::run(
            &mut ports,
            &mut task,
            readers,
            pacing,
            TIMEOUT,
            &mut |_, _| {},
        );
        end.unwrap();
        assert_eq!(stats.ticks, m.ticks + 1);
        observer.join().unwrap()
    })
}

/// Whole runs take turns: each runs every role on a thread of its own, and several at once on
/// two CPUs starved a zenoh session's keep-alives past its 2 s lease (a CI dry run: "observer
/// left the run").
fn one_run() -> std::sync::MutexGuard<'static, ()> {
    static ONE: Mutex<()> = Mutex::new(());
    ONE.lock().unwrap_or_else(|e| e.into_inner())
}

/// Over `L`, the tasks show paper-fig3, -fig8 and -fig1 exactly as `Simulation` does, every
/// tick and event.
fn bit_for_bit<L: Link>() {
    let _one = one_run();
    for name in ["paper-fig3.toml", "paper-fig8.toml", "paper-fig1.toml"] {
        let (m, hash) = model(name);
        let sim = simulated(&m);
        let link = L::new(m.agents(), hash, TIMEOUT);
        let got = run_beside(
            &link,
            &m,
            (Agents::Each(0..m.agents()), Pacing::LOCKSTEP),
            || {},
            Duration::ZERO,
        );
        assert_eq!(got.len(), sim.len(), "{name}: ticks shown");
        for (a, b) in got.iter().zip(&sim) {
            assert_eq!(a, b, "{name}: tick {}", b.k);
        }
        let switches = sim.iter().any(|s| !s.events.is_empty());
        assert!(switches || name == "paper-fig3.toml", "{name} has events");
    }
}

/// The refusal of `c` by `L`'s link, `e` being what opening the ports gave: a
/// [`LinkError::Startup`] that says what the registry says (the link cannot, and who can).
fn refused<L: Link>(c: Capability, e: LinkError) {
    let link = L::LINK.expect("threads refuse nothing");
    assert!(!link.can(c), "{link} can {c:?} but refused: {e}");
    let said = e.to_string();
    let Some(can) = hmas_links::Link::with(c).first().map(ToString::to_string) else {
        panic!("no link can {c:?}");
    };
    assert!(
        matches!(e, LinkError::Startup(_)) && said.contains(&format!("--link {can}")),
        "{link}'s refusal of {c:?} does not say which link can: {said}"
    );
}

/// Agents in hosts of two (their controls in one message a tick) give the very ticks of
/// paper-fig8 that `Simulation` gives; a link without agent hosts refuses a host clearly.
fn agent_hosts<L: Link>() {
    let _one = one_run();
    let (m, hash) = model("paper-fig8.toml");
    let link = L::new(m.agents(), hash, TIMEOUT);
    if !L::can(Capability::AgentHosts) {
        let e = link.host(0..2).map(drop).unwrap_err();
        return refused::<L>(Capability::AgentHosts, e);
    }
    let got = run_beside(
        &link,
        &m,
        (Agents::Hosts(2), Pacing::LOCKSTEP),
        || {},
        Duration::ZERO,
    );
    assert_eq!(got, simulated(&m));
}

/// An observer whose ports opened before the plant's (on a link where they can), and that takes
/// its first state late, still sees every tick of paper-fig8, as `Simulation` shows them.
/// Over iceoryx2 it lost ticks 8 to 12 (its buffer of 8 full, then states dropped while its
/// subscriber had not yet joined the plant's publisher), until the plant waited for it before
/// State(1).
fn a_late_observer_misses_nothing<L: Link>() {
    let _one = one_run();
    let (m, hash) = model("paper-fig8.toml");
    let sim = simulated(&m);
    let link = L::new(m.agents(), hash, TIMEOUT);
    let late = Duration::from_millis(300);
    let got = run_beside(
        &link,
        &m,
        (Agents::Each(0..m.agents()), Pacing::LOCKSTEP),
        || {},
        late,
    );
    let seen: std::collections::HashSet<u64> = got.iter().map(|s| s.k).collect();
    let missed: Vec<u64> = sim
        .iter()
        .map(|s| s.k)
        .filter(|k| !seen.contains(k))
        .collect();
    assert_eq!(missed, Vec::<u64>::new(), "ticks the observer missed");
    assert_eq!(got, sim);
}

/// A real-time run of paper-fig8 cut to 6 ticks of 100 ms (deadline 80 ms) in which agent 0
/// takes 300 ms before it reads its first state, as a host does whose first tick is slow (256
/// agents: 2.4 to 4 ms against 0.3). Tick 0 is the start, waited for in full as in lockstep,
/// and the clock starts with State(1), so no control is missed and no tick is late. With the
/// clock started at State(0) the test failed: 3 controls missed over threads, 1 missed and 2
/// ticks late over iceoryx2.
fn a_slow_start_costs_real_time_nothing<L: Link>() {
    let _one = one_run();
    let (mut m, hash) = model("paper-fig8.toml");
    m.ticks = 6;
    let m = &m;
    let link = &L::real_time(m.agents(), hash, TIMEOUT);
    let realtime = Pacing {
        mode: LoopMode::Realtime,
        period: Duration::from_millis(100),
        deadline: Duration::from_millis(80),
    };
    let stats = std::thread::scope(|s| {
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
        stats
    });
    assert_eq!(stats.ticks, m.ticks + 1);
    assert_eq!((stats.missed, stats.late), (0, 0), "{stats:?}");
}

/// In real time at 1 kHz, an observer whose ports opened before the plant's (on a link where
/// they can) and that takes its first state 300 ms late still sees tick 0 and every tick
/// after it: the clock starts only once every reader took State(0) (a recorder's file used to
/// start at tick 17), and its buffer holds what comes while it is behind.
fn a_late_observer_in_real_time_sees_every_tick<L: Link>() {
    let _one = one_run();
    let (mut m, hash) = model("paper-fig8.toml");
    m.ticks = 1000;
    let link = L::real_time(m.agents(), hash, TIMEOUT);
    let pacing = Pacing {
        mode: LoopMode::Realtime,
        period: Duration::from_millis(1),
        deadline: Duration::from_micros(500),
    };
    let agents = Agents::Each(0..m.agents());
    let late = Duration::from_millis(300);
    let seen = run_beside(&link, &m, (agents, pacing), || {}, late);
    let ticks: Vec<u64> = seen.iter().map(|s| s.k).collect();
    assert_eq!(
        ticks,
        (0..=m.ticks).collect::<Vec<_>>(),
        "the ticks the observer saw"
    );
}

/// The start barrier: a plant whose readers do not all come up says how many of how many did,
/// in time (with agent 1 alone up of five readers: "1 of 5"; over threads, where every port
/// is up at once, "4 of 5").
fn the_start_barrier_says_who_is_missing<L: Link>() {
    let _one = one_run();
    let link = L::new(2, [7; 32], Duration::from_millis(600));
    let done = std::sync::Barrier::new(2);
    std::thread::scope(|s| {
        s.spawn(|| {
            // Over a socket link the agent's wait for its welcome may end with the barrier's.
            let _ports = link.agent_of(1, [7; 32]);
            done.wait();
        });
        let mut plant = link.plant();
        let e = plant.await_peers(5).unwrap_err();
        done.wait();
        assert!(matches!(e, LinkError::Startup(_)), "{e}");
        let up = if L::LINK.is_none() { 4 } else { 1 };
        assert!(e.to_string().contains(&format!("{up} of 5")), "{e}");
    });
}

/// An agent that loaded another scenario than the plant does not take part: the link refuses
/// it at its hello (the Unix-socket hub: the barrier names the agent, the agent names both
/// hashes), or the agent refuses the plant's first state, naming both hashes.
fn another_scenario_is_refused<L: Link>() {
    let _one = one_run();
    let (m, hash) = model("paper-fig3.toml");
    let link = L::new(m.agents(), hash, Duration::from_secs(3));
    let other = [2; 32];
    std::thread::scope(|s| {
        let agent = s.spawn(|| {
            let mut ports = link.agent_of(0, other)?;
            let task = AgentTask::new(&m, 0, other).unwrap();
            let tasks = std::slice::from_ref(&task);
            hmas_runtime::agent::run(&mut ports, tasks, false, &mut |_| {})
                .map_err(|e| LinkError::Startup(e.to_string()))
        });
        let mut plant = link.plant();
        let task = PlantTask::new(&m, hash);
        let refused_at_hello = match plant.await_peers(1) {
            Ok(()) => {
                plant.publish(&task.header(false, 0), task.x()).unwrap();
                false
            }
            Err(e) => {
                let said = e.to_string();
                assert!(said.contains("agent 0 loaded another scenario"), "{said}");
                true
            }
        };
        let said = agent.join().unwrap().unwrap_err().to_string();
        let (own, plants) = ("02".repeat(32), hmas_runtime::agent::hex(&hash));
        assert!(
            said.contains(&own) && said.contains(&plants),
            "the agent's refusal names neither hash (at hello: {refused_at_hello}): {said}"
        );
        link.stop();
    });
}

/// A plant waiting for a control that never comes ends in an error, from agents that are up
/// and silent (a timeout) and from agents that left (a timeout, or where the link sees a peer
/// leave, the peer gone).
fn a_missing_agent_ends_the_plants_wait<L: Link>() {
    let _one = one_run();
    let (m, hash) = model("paper-fig3.toml");
    let n = m.agents();
    for leave in [false, true] {
        let link = L::new(n, hash, TIMEOUT);
        let (published, done) = (
            std::sync::Barrier::new(n + 1),
            std::sync::Barrier::new(n + 1),
        );
        let e = std::thread::scope(|s| {
            for i in 0..n {
                let (link, published, done) = (&link, &published, &done);
                s.spawn(move || {
                    let ports = link.agent(i);
                    published.wait();
                    if leave {
                        drop(ports);
                        done.wait();
                    } else {
                        done.wait();
                        drop(ports);
                    }
                });
            }
            let mut plant = link.plant();
            plant.await_peers(n).unwrap();
            let task = PlantTask::new(&m, hash);
            plant.publish(&task.header(false, 0), task.x()).unwrap();
            published.wait();
            let e = plant
                .controls(Duration::from_millis(300), |_| false)
                .unwrap_err();
            done.wait();
            e
        });
        assert!(
            matches!(e, LinkError::Timeout { .. } | LinkError::PeerGone { .. }),
            "leave {leave}: {e}"
        );
    }
}

/// A stop reaches every wait: the agents', the coordinator's and the observer's state waits,
/// the plant's waits for controls and a mode, and its start barrier end with
/// [`LinkError::Interrupted`], a wait asleep when the stop came within a slice.
fn a_stop_reaches_every_wait<L: Link>() {
    let _one = one_run();
    let link = L::new(1, [3; 32], TIMEOUT);
    let stopped = |r: &Result<(), LinkError>| matches!(r, Err(LinkError::Interrupted));
    let done = std::sync::Barrier::new(4);
    let start = Instant::now();
    std::thread::scope(|s| {
        // Each role holds its ports until the plant's waits are checked too.
        let agent = s.spawn(|| {
            let mut ports = link.agent(0);
            let r = ports.state(false, |_| ()).map(drop);
            done.wait();
            r
        });
        let coordinator = s.spawn(|| {
            let mut ports = link.coordinator();
            let r = ports.state(|_, _| ()).map(drop);
            done.wait();
            r
        });
        let observer = s.spawn(|| {
            let mut ports = link.observer();
            let r = ports.state(|_| ()).map(drop);
            done.wait();
            r
        });
        let mut plant = link.plant();
        plant.await_peers(3).unwrap();
        std::thread::sleep(Duration::from_millis(100));
        link.stop();
        assert!(
            stopped(&plant.controls(TIMEOUT, |_| false)),
            "the plant's controls"
        );
        assert!(stopped(&plant.mode(1).map(drop)), "the plant's mode");
        assert!(stopped(&plant.await_peers(4)), "the plant's barrier");
        done.wait();
        for (who, r) in [
            ("agent", agent),
            ("coordinator", coordinator),
            ("observer", observer),
        ] {
            let r = r.join().unwrap();
            assert!(stopped(&r), "the {who}'s wait: {r:?}");
        }
    });
    assert!(start.elapsed() < TIMEOUT / 4, "{:?}", start.elapsed());
}

/// Agents 0 and 1 on `L` with the plant; the others on a zenoh link (the link between
/// machines), joined to it by a bridge ([`hmas_runtime::bridge`]) that is a host of them on
/// `L` and the plant on zenoh: what a run across hosts does on its first host. The run is
/// `Simulation`'s bit for bit; a link that cannot host the bridge's agents refuses clearly.
fn a_bridge_to_zenoh_is_the_simulator_bit_for_bit<L: Link>() {
    let _one = one_run();
    let (m, hash) = model("paper-fig8.toml");
    let near = L::new(m.agents(), hash, TIMEOUT);
    if !L::can(Capability::AgentHosts) {
        let e = near.host(2..m.agents()).map(drop).unwrap_err();
        return refused::<L>(Capability::AgentHosts, e);
    }
    let far = Zenoh::new(m.agents(), hash, TIMEOUT);
    let got = run_bridged(&near, &far, &m, |i| far.agent(i));
    assert_eq!(got, simulated(&m));
}

/// [`a_bridge_to_zenoh_is_the_simulator_bit_for_bit`]'s run, far agent i's ports made by
/// `far_agent(i)`.
fn run_bridged<P: AgentPorts>(
    near: &impl Link,
    far: &impl Link,
    m: &Model,
    far_agent: impl Fn(usize) -> P + Sync,
) -> Vec<Seen> {
    let hash = near.hash();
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
            let mut near_host = near.host(remote.clone()).unwrap();
            let b = hmas_runtime::bridge::Bridge {
                agents: remote.len(),
                last: m.ticks,
                bound: TIMEOUT,
                newest: false,
            };
            hmas_runtime::bridge::run(&mut near_host, &mut far_plant, &b, &mut |_| {}).unwrap();
        })
    };
    run_beside(
        near,
        m,
        (Agents::Each(local), Pacing::LOCKSTEP),
        bridge,
        Duration::ZERO,
    )
}

/// Instantiates every property for every link: a module per link, a test per property.
macro_rules! every_link {
    ($($property:ident),* $(,)?) => {
        mod iceoryx2 {
            $(#[test] fn $property() { super::$property::<super::Iceoryx>(); })*
        }
        mod threads {
            $(#[test] fn $property() { super::$property::<super::Threads>(); })*
        }
        mod uds {
            $(#[test] fn $property() { super::$property::<super::Uds>(); })*
        }
        mod zenoh {
            $(#[test] fn $property() { super::$property::<super::Zenoh>(); })*
        }
    };
}

every_link!(
    bit_for_bit,
    agent_hosts,
    a_late_observer_misses_nothing,
    a_slow_start_costs_real_time_nothing,
    a_late_observer_in_real_time_sees_every_tick,
    the_start_barrier_says_who_is_missing,
    another_scenario_is_refused,
    a_missing_agent_ends_the_plants_wait,
    a_stop_reaches_every_wait,
    a_bridge_to_zenoh_is_the_simulator_bit_for_bit,
);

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
    fn set_timeout(&mut self, timeout: Duration) {
        self.ports.set_timeout(timeout);
    }
}

/// Only the link between machines cuts a host's states to what its agents can reach, so this
/// one is zenoh's alone (the near side threads).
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
    let cut = Arc::new(AtomicUsize::new(0));
    let far = Zenoh::cut(m.coupling.range_sq, hash);
    let near = Threads::new(m.agents(), hash, TIMEOUT);
    let got = run_bridged(&near, &far, &m, |i| Counting {
        ports: far.agent(i),
        cut: Arc::clone(&cut),
    });
    assert!(
        cut.load(Ordering::Relaxed) > 0,
        "no position was ever left out"
    );
    assert_eq!(got, simulated(&m), "through cut states");
}

/// A bridge between two in-process links: threads on both sides (the near link has a slot for
/// each local agent and the bridge's).
#[test]
fn a_bridge_between_two_threads_links_is_the_simulator_bit_for_bit() {
    let _one = one_run();
    for name in ["paper-fig3.toml", "paper-fig8.toml", "paper-fig1.toml"] {
        let (m, hash) = model(name);
        let near = Threads::new(m.agents(), hash, TIMEOUT);
        let far = Threads::far(m.agents(), hash);
        let got = run_bridged(&near, &far, &m, |i| far.agent(i));
        assert_eq!(got, simulated(&m), "{name}");
    }
}
