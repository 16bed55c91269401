//! hmas-bridge — the process that joins one host's part of a run to the others over zenoh
//! ([`hmas_runtime::bridge`]: states one way, each tick's controls the other, unchanged), so
//! the processes on each host keep talking over their local bus, zero-copy, and only what
//! crosses hosts goes over the network. The first host's bridge ([`Main`]) is, on its bus, one
//! agent host of every remote agent, and the plant of the zenoh side; another host's bridge
//! ([`Remote`]) is the plant of its bus, and an agent host on the zenoh side.
//!
//! The start barrier spans the hosts: a remote bridge declares its zenoh token only once its
//! local agents are up, and the first host's bridge announces itself to its plant only once
//! every remote token is up.
//!
//! A host that leaves the run (its bridge's token gone) stops it, or with [`Main::hold`] is
//! held for: the first host's bridge says so on stderr and on the run's `events` (as the
//! supervisor says a hold), waits for the host's bridge to come back, and hands it the last
//! state again.

use hmas_links::{remote, Args};
use hmas_plumbing::{liveness, Loaded};
use hmas_runtime::bridge::Bridge;
use hmas_runtime::ports::{PlantPorts, ProcessLink, Role};
use hmas_runtime::{LinkError, LoopMode};
use std::cell::OnceCell;
use std::ops::Range;

/// The zenoh side of a bridge: its session and its name.
#[derive(Clone, Debug)]
pub struct Zenoh {
    /// The run's key on zenoh (`hmas/<key>/…`), the same on every host.
    pub key: String,
    /// This host's name in the launch file.
    pub host: String,
    /// Where the session listens (the first host) or connects to (the others).
    pub endpoints: remote::Endpoints,
}

impl Zenoh {
    /// The zenoh link of this host's bridge, waiting as `args` say, on the `bridged` side.
    fn processes(&self, args: &Args, bridged: remote::Bridged) -> remote::Processes {
        remote::Processes {
            endpoints: self.endpoints.clone(),
            run: self.key.clone(),
            name: process_name(&self.host),
            waiting: args.common.waiting(),
            bridged: Some(bridged),
            lease: remote::LEASE,
        }
    }
}

/// The zenoh name of host `host`'s bridge: `host-b`.
fn process_name(host: &str) -> String {
    format!("host-{host}")
}

/// The first host's bridge: the remote agents' host on the local bus.
#[derive(Clone, Debug)]
pub struct Main {
    /// The zenoh side.
    pub zenoh: Zenoh,
    /// Every other host, by name, and its agents: the barrier waits for each one's bridge,
    /// and each gets its own state, cut to what its agents can reach.
    pub hosts: Vec<(String, Range<usize>)>,
    /// Hold for a host that leaves the run until it is back, rather than stop the run.
    pub hold: bool,
}

impl Main {
    /// The span of the remote agents: the local bus sees one host of them.
    fn span(&self) -> Range<usize> {
        let starts = self.hosts.iter().map(|(_, a)| a.start);
        let ends = self.hosts.iter().map(|(_, a)| a.end);
        starts.min().unwrap_or(0)..ends.max().unwrap_or(0)
    }
}

/// Another host's bridge: the plant of its local bus.
#[derive(Clone, Debug)]
pub struct Remote {
    /// The zenoh side.
    pub zenoh: Zenoh,
    /// This host's agents.
    pub local: Range<usize>,
    /// How many agent processes this host runs: the local barrier waits for them.
    pub processes: usize,
}

/// Which bridge a process is.
#[derive(Clone, Debug)]
pub enum Side {
    /// The first host's.
    Main(Main),
    /// Another host's.
    Remote(Remote),
}

/// The bridge process: joins the run as `bridge`, opens both sides in the barrier's order
/// and hands the run on until the horizon or a stop.
pub fn run(args: &Args, side: Side, loaded: &Loaded) -> Result<(), LinkError> {
    let common = &args.common;
    let run = common.start("bridge")?;
    let newest = common.mode == LoopMode::Realtime;
    let bridge = |agents| Bridge {
        agents,
        last: loaded.model.ticks,
        bound: match newest {
            true => core::time::Duration::from_secs_f64(loaded.model.dt),
            false => common.timeout(),
        },
        newest,
    };
    let n = loaded.model.agents();
    match side {
        Side::Main(m) => {
            if m.hold {
                reports(&run, args, n)?;
            }
            let hosts = m.hosts.iter();
            let cut = remote::Bridged::Plant {
                hosts: hosts.map(|(h, a)| (process_name(h), a.clone())).collect(),
                range_sq: loaded.model.coupling.range_sq,
                hold: m.hold.then_some(note as remote::Note),
            };
            let role = MainRole {
                far: m.zenoh.processes(args, cut),
                bridge: bridge(m.hosts.iter().map(|(_, a)| a.len()).sum()),
                hosts: m.hosts.len(),
                remote: m.span(),
            };
            args.over(&run, n, loaded.hash, role)
        }
        Side::Remote(r) => {
            let role = RemoteRole {
                near: r.zenoh.processes(args, remote::Bridged::Host),
                bridge: bridge(r.local.len()),
                processes: r.processes,
                local: r.local,
            };
            args.over(&run, n, loaded.hash, role)
        }
    }
}

thread_local! {
    /// Where the bridge reports a hold and a resume: the run's `events`, as the supervisor.
    static REPORTS: OnceCell<hmas_links::Reports> = const { OnceCell::new() };
}

/// Opens the bridge's reports on the run's local link.
fn reports(run: &hmas_plumbing::Run, args: &Args, n: usize) -> Result<(), LinkError> {
    let to = hmas_links::Outside {
        run,
        link: args.link.link,
        mode: args.common.mode,
        agents: n,
    };
    let reports = hmas_links::Reports::open(&to, "bridge-reports")?;
    REPORTS.with(|r| r.set(reports).ok());
    Ok(())
}

/// Says `what` on stderr and reports it on the run's `events` as fault `action` at `tick`.
fn note(action: &str, tick: u64, what: &str) {
    eprintln!("hmas: {what}");
    let frame = hmas_runtime::msg::EventFrame::fault(tick, action, what);
    REPORTS.with(|r| r.get().map(|r| r.report(&frame)));
}

/// Hands the run on between `near` and `far`, beating each tick; done before the ports close.
fn forward(
    near: &mut impl hmas_runtime::ports::AgentPorts,
    far: &mut impl PlantPorts,
    bridge: &Bridge,
) -> Result<(), LinkError> {
    let out = hmas_runtime::bridge::run(near, far, bridge, &mut liveness::progress);
    liveness::done();
    out
}

/// [`Main`]'s ports: zenoh's plant side first, its barrier, then the local agent host.
struct MainRole {
    far: remote::Processes,
    bridge: Bridge,
    hosts: usize,
    remote: Range<usize>,
}

impl Role for MainRole {
    type Out = Result<(), LinkError>;

    fn over<L: ProcessLink>(self, local: L) -> Self::Out {
        let mut far = self.far.plant()?;
        far.await_peers(self.hosts)?;
        let mut near = local.agents(self.remote)?;
        forward(&mut near, &mut far, &self.bridge)
    }
}

/// [`Remote`]'s ports: the local plant side first, its barrier, then zenoh's agent host.
struct RemoteRole {
    near: remote::Processes,
    bridge: Bridge,
    processes: usize,
    local: Range<usize>,
}

impl Role for RemoteRole {
    type Out = Result<(), LinkError>;

    fn over<L: ProcessLink>(self, local: L) -> Self::Out {
        let mut far = local.plant()?;
        far.await_peers(self.processes)?;
        let mut near = self.near.agents(self.local)?;
        forward(&mut near, &mut far, &self.bridge)
    }
}
