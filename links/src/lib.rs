//! hmas-links: the links the processes of a run can talk over, what each can do, and the one
//! place that picks one. Every process of a run (`hmas-plant`, `hmas-coordinator`,
//! `hmas-recorder`, each `hmas-agent`, `hmas-bridge`) takes the same [`Args`]: the common
//! arguments of `hmas-plumbing` and the link's ([`LinkArgs`], `--link` among them). It joins
//! the run ([`hmas_plumbing::Common::start`]) and hands its [`Role`] to [`Args::over`], which
//! opens the role's ports on the link the run uses.
//!
//! What a link can do is said by the link ([`Link::can`], and a method per [`Capability`]),
//! and a launcher that asks for more gets the link's own refusal ([`Link::refuse`]), which
//! names the links that can. What a run keeps of a link outside its files ([`LEFTOVERS`]),
//! and the clients of a run from outside its processes ([`raise`], [`Reports`]), are here too,
//! so that nothing but this crate and the launcher names a link crate.
//!
//! A new link is a crate implementing [`hmas_runtime::ports::ProcessLink`], a name in
//! [`Link`], its capabilities in [`Link::can`] and one arm of the match in [`Args::over`].
//!
//! ```no_run
//! use hmas_links::Args;
//! use hmas_runtime::ports::{ProcessLink, Role};
//!
//! /// A role that only opens an observer's ports.
//! struct Peek;
//! impl Role for Peek {
//!     type Out = Result<(), hmas_runtime::LinkError>;
//!     fn over<L: ProcessLink>(self, link: L) -> Self::Out {
//!         link.observer().map(drop)
//!     }
//! }
//! /// Joins the run `args` names as process `peek` and opens its ports.
//! fn peek(args: &Args) -> Result<(), Box<dyn std::error::Error>> {
//!     let run = args.common.start("peek")?;
//!     args.over(&run, 4, [0; 32], Peek)?;
//!     Ok(())
//! }
//! ```

use core::fmt;
use core::str::FromStr;
use core::time::Duration;
use hmas_plumbing::run::{Cleanup, Leftovers, RunError};
use hmas_plumbing::{Common, Run};
use hmas_runtime::msg::{EventFrame, TriggerReply};
use hmas_runtime::ports::Role;
use hmas_runtime::{LinkError, LoopMode};
use std::path::Path;

/// The Unix-socket hub's file in the run's root.
pub const UDS_SOCKET: &str = "uds.sock";

/// The links a run's processes can talk over.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Link {
    /// iceoryx2 shared memory, zero-copy (`hmas-iceoryx2`).
    Iceoryx2,
    /// Unix domain sockets through a hub at the plant (`hmas-uds`).
    Uds,
    /// zenoh publishers and subscribers over TCP (`hmas-zenoh`), the link to other hosts.
    Zenoh,
}

/// Something a run may ask of its link.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Capability {
    /// Several agents in one process, their controls in one message a tick
    /// (`--agents-per-process`, `--hosts`).
    AgentHosts,
    /// Roles on other machines: the link between the bridges of a run spanning hosts.
    MultiHost,
    /// The run's processes on each host of a run spanning machines, under its bridge.
    UnderBridge,
    /// States and controls read in place in shared memory, never copied.
    ZeroCopy,
    /// A process that joins a run that has started: an agent started again in place of one
    /// that died (`--on-fault agent=restart`).
    Rejoin,
    /// Event requests from outside the run's processes (`hmas event`, the live view's
    /// `/hmas/event`, a Python client).
    OutsideEvents,
    /// The supervisor's fault reports (hold, resume, restart, stop) on the run's `events`,
    /// where the recorder records them.
    FaultReports,
    /// Agents that are processes of the user's own, following docs/protocol.md
    /// (`--external agent:I`).
    OutsideAgents,
    /// Watchers of a live run that read every tick without slowing it (`hmas echo`, `hmas
    /// hz`).
    Watch,
}

impl Capability {
    /// Every capability.
    pub const ALL: [Self; 9] = [
        Self::AgentHosts,
        Self::MultiHost,
        Self::UnderBridge,
        Self::ZeroCopy,
        Self::Rejoin,
        Self::OutsideEvents,
        Self::FaultReports,
        Self::OutsideAgents,
        Self::Watch,
    ];

    /// What it is, as a refusal names it ("… cannot …").
    fn doing(self) -> &'static str {
        match self {
            Self::AgentHosts => "host several agents in one process",
            Self::MultiHost => "join the hosts of a run spanning machines",
            Self::UnderBridge => "carry a host's part of a run spanning machines",
            Self::ZeroCopy => "hand frames over in place",
            Self::Rejoin => "let a process join a run that has started",
            Self::OutsideEvents => "take event requests from outside the run",
            Self::FaultReports => "carry the supervisor's fault reports to the recording",
            Self::OutsideAgents => "take agents that are processes of your own (docs/protocol.md)",
            Self::Watch => "let a watcher read the run's ticks as they go (`hmas echo`, `hmas hz`)",
        }
    }
}

impl Link {
    /// Every link, by its name on the command line.
    pub const ALL: [(Self, &'static str); 3] = [
        (Self::Iceoryx2, "iceoryx2"),
        (Self::Uds, "uds"),
        (Self::Zenoh, "zenoh"),
    ];

    /// Its name on the command line.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(l, _)| *l == self)
            .map_or("?", |(_, n)| n)
    }

    /// Whether the link can do `c`.
    pub fn can(self, c: Capability) -> bool {
        use Capability::*;
        match self {
            Self::Iceoryx2 => matches!(
                c,
                AgentHosts
                    | UnderBridge
                    | ZeroCopy
                    | Rejoin
                    | OutsideEvents
                    | FaultReports
                    | OutsideAgents
                    | Watch
            ),
            // The hub takes one agent a connection, and nobody once the run has started.
            Self::Uds => false,
            Self::Zenoh => matches!(c, AgentHosts | MultiHost),
        }
    }

    /// Why the link cannot do `c`, in its own words (`None`: it can).
    fn why_not(self, c: Capability) -> Option<&'static str> {
        use Capability::*;
        if self.can(c) {
            return None;
        }
        Some(match (self, c) {
            (Self::Uds, AgentHosts) => "the Unix-socket hub takes one agent a connection",
            (Self::Uds, Rejoin | OutsideEvents) => {
                "the Unix-socket hub admits nobody once the run has started"
            }
            (Self::Zenoh, Rejoin) => "its plant ends the run when a process's token goes",
            (Self::Zenoh, OutsideEvents) => "its coordinator takes no requests",
            (_, FaultReports) => "the supervisor reports on iceoryx2's `events` service only",
            (_, ZeroCopy) => "it copies every frame",
            (_, MultiHost) => "it reaches this machine only",
            (_, UnderBridge) => "a bridge joins iceoryx2 to zenoh",
            (_, OutsideAgents) => "the agent protocol is defined on iceoryx2's services",
            (_, Watch) => "only iceoryx2's plant publishes its ticks for watchers",
            _ => "it was not built for it",
        })
    }

    /// The refusal of `c`, when the link cannot do it: names the link, what was asked, why
    /// not and which links can.
    pub fn refuse(self, c: Capability) -> Result<(), Refused> {
        match self.why_not(c) {
            None => Ok(()),
            Some(why) => Err(Refused {
                link: self,
                capability: c,
                why,
            }),
        }
    }

    /// The links that can do `c`.
    pub fn with(c: Capability) -> Vec<Link> {
        Self::ALL
            .iter()
            .map(|(l, _)| *l)
            .filter(|l| l.can(c))
            .collect()
    }

    /// Whether several agents can share a process ([`Capability::AgentHosts`]).
    pub fn agent_hosts(self) -> bool {
        self.can(Capability::AgentHosts)
    }

    /// Whether it joins machines ([`Capability::MultiHost`]).
    pub fn multi_host(self) -> bool {
        self.can(Capability::MultiHost)
    }

    /// Whether it hands frames over in place ([`Capability::ZeroCopy`]).
    pub fn zero_copy(self) -> bool {
        self.can(Capability::ZeroCopy)
    }

    /// Whether a process may join a started run ([`Capability::Rejoin`]).
    pub fn rejoins(self) -> bool {
        self.can(Capability::Rejoin)
    }

    /// Whether it takes event requests from outside ([`Capability::OutsideEvents`]).
    pub fn outside_events(self) -> bool {
        self.can(Capability::OutsideEvents)
    }

    /// Whether it carries the supervisor's reports ([`Capability::FaultReports`]).
    pub fn fault_reports(self) -> bool {
        self.can(Capability::FaultReports)
    }
}

impl fmt::Display for Link {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A link asked for what it cannot do.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "the {link} link cannot {} ({why}); {}",
    capability.doing(),
    links_that_can(*capability)
)]
pub struct Refused {
    /// The link.
    pub link: Link,
    /// What was asked.
    pub capability: Capability,
    /// Why not, in the link's words.
    pub why: &'static str,
}

/// "`--link iceoryx2` can", or that none can.
fn links_that_can(c: Capability) -> String {
    let can: Vec<String> = Link::with(c)
        .iter()
        .map(|l| format!("--link {l}"))
        .collect();
    match can.as_slice() {
        [] => "no link can".to_owned(),
        [one] => format!("{one} can"),
        many => format!("{} can", many.join(" or ")),
    }
}

/// A name that is no [`Link`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown link `{0}`: expected {names}", names = Link::ALL.map(|(_, n)| n).join(", "))]
pub struct ParseLinkError(pub String);

impl FromStr for Link {
    type Err = ParseLinkError;

    fn from_str(s: &str) -> Result<Self, ParseLinkError> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(l, _)| *l)
            .ok_or_else(|| ParseLinkError(s.to_owned()))
    }
}

/// The arguments of the link a run process talks over.
#[derive(clap::Args, Clone, Debug)]
#[group(skip)]
pub struct LinkArgs {
    /// The link the run's processes talk over.
    #[arg(long, default_value = "iceoryx2")]
    pub link: Link,
    /// zenoh: endpoints this process's session listens on (`tcp/127.0.0.1:7447`).
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_listen: Vec<String>,
    /// zenoh: endpoints this process's session connects to.
    #[arg(long, value_name = "ENDPOINT")]
    pub zenoh_connect: Vec<String>,
}

impl LinkArgs {
    /// The zenoh endpoints given.
    pub fn endpoints(&self) -> remote::Endpoints {
        remote::Endpoints {
            listen: self.zenoh_listen.clone(),
            connect: self.zenoh_connect.clone(),
        }
    }
}

/// Every argument a run process takes: the common ones and its link's.
#[derive(clap::Args, Clone, Debug)]
#[group(skip)]
pub struct Args {
    /// The run, the scenario, how to wait.
    #[command(flatten)]
    pub common: Common,
    /// The link.
    #[command(flatten)]
    pub link: LinkArgs,
}

impl Args {
    /// Runs `role` over the link of `run`, a run of `agents` agents on the scenario whose text
    /// hashes to `hash`, its ports waiting as [`Common::waiting`] says.
    pub fn over<R: Role>(&self, run: &Run, agents: usize, hash: [u8; 32], role: R) -> R::Out {
        let waiting = self.common.waiting();
        match self.link.link {
            Link::Iceoryx2 => role.over(hmas_iceoryx2::Processes {
                run,
                limits: hmas_iceoryx2::services::Limits::of(self.common.mode, agents),
                waiting,
            }),
            Link::Uds => role.over(hmas_uds::Processes {
                path: run.root().join(UDS_SOCKET),
                agents,
                hash,
                waiting,
            }),
            Link::Zenoh => role.over(hmas_zenoh::Processes {
                endpoints: self.link.endpoints(),
                run: run.id().to_owned(),
                name: format!("p{}", std::process::id()),
                waiting,
                bridged: None,
                lease: hmas_zenoh::LEASE,
            }),
        }
    }
}

/// The link between the machines of a run spanning hosts (zenoh, the one link with
/// [`Capability::MultiHost`]), as the bridges use it.
pub mod remote {
    pub use hmas_zenoh::{Bridged, Endpoints, Note, Processes, LEASE};
}

/// What every link keeps of a run outside the files hmas names (iceoryx2's shared memory and
/// dead nodes; the sockets' files are in the run's directory), for
/// [`hmas_plumbing::Run::create`] and [`cleanup_stale`].
pub static LEFTOVERS: Every = Every;

/// The [`Leftovers`] of every link ([`LEFTOVERS`]).
#[derive(Clone, Copy, Debug)]
pub struct Every;

impl Leftovers for Every {
    fn release(&self, id: &str, root: &Path) -> (usize, bool) {
        hmas_iceoryx2::run::Leftovers.release(id, root)
    }

    fn remove(&self, id: &str) -> usize {
        hmas_iceoryx2::run::Leftovers.remove(id)
    }

    fn left(&self, id: &str) -> Vec<std::path::PathBuf> {
        hmas_iceoryx2::run::Leftovers.left(id)
    }

    fn orphans(&self) -> Vec<String> {
        hmas_iceoryx2::run::Leftovers.orphans()
    }
}

/// Removes what dead runs under `base` left, on every link ([`hmas_plumbing::run::cleanup_stale`]).
pub fn cleanup_stale(base: &Path) -> Result<Cleanup, RunError> {
    hmas_plumbing::run::cleanup_stale(base, &LEFTOVERS)
}

/// Creates a new run under `base` whose end removes what every link kept of it.
pub fn create_run(base: &Path) -> Result<Run, RunError> {
    Run::create(base, &LEFTOVERS)
}

/// Releases what the dead processes of `run` hold on `link`, so that a process started in
/// their place finds room; how many were released.
pub fn release_dead(link: Link, run: &Run) -> Result<usize, LinkError> {
    match link {
        Link::Iceoryx2 => Ok(hmas_iceoryx2::run::release_dead_nodes(run)?),
        Link::Uds | Link::Zenoh => Ok(0),
    }
}

/// Why a client from outside a run could not reach it.
#[derive(Debug, thiserror::Error)]
pub enum OutsideError {
    /// The run's link does not take such clients.
    #[error(transparent)]
    Refused(#[from] Refused),
    /// The link failed, or the run did not answer in time.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// A client of a run from outside its processes: which run, over which link, in which mode,
/// with how many agents (the link's limits follow from the last two).
#[derive(Clone, Copy, Debug)]
pub struct Outside<'r> {
    /// The run.
    pub run: &'r Run,
    /// Its link.
    pub link: Link,
    /// Its mode.
    pub mode: LoopMode,
    /// N.
    pub agents: usize,
}

impl Outside<'_> {
    /// The iceoryx2 bus of node `name`, when the run's link has `c`.
    fn bus(&self, name: &str, c: Capability) -> Result<hmas_iceoryx2::services::Bus, OutsideError> {
        self.link.refuse(c)?;
        let limits = hmas_iceoryx2::services::Limits::of(self.mode, self.agents);
        let waiting = hmas_runtime::wait::Waiting {
            // A process that handles SIGINT ([`hmas_plumbing::stop`]) ends its waits on it.
            stop: hmas_plumbing::stop::flag(),
            ..hmas_runtime::wait::Waiting::new(
                hmas_runtime::wait::WaitStrategy::Block,
                Duration::from_secs(10),
            )
        };
        let bus = hmas_iceoryx2::services::Bus::new(self.run, name, limits, waiting);
        Ok(bus.map_err(LinkError::from)?)
    }
}

/// Raises the event `label` in the run, as node `name` (what `hmas event` and the live view's
/// `/hmas/event` do): waits for the coordinator to be up, asks, and waits for its answer, all
/// within `timeout`. A link without [`Capability::OutsideEvents`] refuses.
pub fn raise(
    to: &Outside,
    name: &str,
    label: &str,
    timeout: Duration,
) -> Result<TriggerReply, OutsideError> {
    let bus = to.bus(name, Capability::OutsideEvents)?;
    Ok(hmas_iceoryx2::link::raise(&bus, label, timeout)?)
}

/// A watcher's ports on the run (`hmas echo`, `hmas hz`): every tick as the recorder is shown
/// it, read without slowing the run ([`hmas_iceoryx2::watch`]), as node `name`. A link
/// without [`Capability::Watch`] refuses.
pub fn watch(to: &Outside, name: &str) -> Result<hmas_iceoryx2::watch::WatchLink, OutsideError> {
    let mut bus = to.bus(name, Capability::Watch)?;
    // A run may pause for as long as it likes; the watcher ends with it, or on Ctrl-C.
    bus.set_timeout(Duration::from_secs(24 * 3600));
    Ok(hmas_iceoryx2::watch::WatchLink::open(bus).map_err(LinkError::from)?)
}

/// Reports on a run's `events` that never wait for a reader: the supervisor's and a bridge's,
/// which may be holding the run for a stalled process (a full buffer drops the report rather
/// than stall it). On a link without [`Capability::FaultReports`] nobody would read them, and
/// nothing is sent.
pub struct Reports(Option<hmas_iceoryx2::link::Reports>);

impl Reports {
    /// The reporting port of node `name` in the run.
    pub fn open(to: &Outside, name: &str) -> Result<Self, LinkError> {
        match to.bus(name, Capability::FaultReports) {
            Ok(bus) => Ok(Self(Some(hmas_iceoryx2::link::Reports::open(bus)?))),
            Err(OutsideError::Refused(_)) => Ok(Self(None)),
            Err(OutsideError::Link(e)) => Err(e),
        }
    }

    /// Publishes `e`, if the link carries reports; whether a reader took it is not waited for.
    pub fn report(&self, e: &EventFrame) {
        if let Some(r) = &self.0 {
            r.report(e);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for (link, name) in Link::ALL {
            assert_eq!(name.parse::<Link>().unwrap(), link);
            assert_eq!(link.to_string(), name);
        }
        let e = "carrier-pigeon".parse::<Link>().unwrap_err().to_string();
        assert!(
            e.contains("carrier-pigeon") && e.contains("iceoryx2"),
            "{e}"
        );
    }

    #[test]
    fn a_refusal_names_the_link_what_was_asked_why_and_who_can() {
        let e = Link::Uds.refuse(Capability::AgentHosts).unwrap_err();
        assert_eq!(
            e.to_string(),
            "the uds link cannot host several agents in one process (the Unix-socket hub takes \
             one agent a connection); --link iceoryx2 or --link zenoh can"
        );
        let e = Link::Zenoh.refuse(Capability::OutsideEvents).unwrap_err();
        assert!(e.to_string().contains("--link iceoryx2 can"), "{e}");
        assert!(Link::Iceoryx2.refuse(Capability::OutsideEvents).is_ok());
        // Every capability some link lacks is refused in words, and some link has each.
        for c in Capability::ALL {
            assert!(!Link::with(c).is_empty(), "{c:?}");
            for (l, _) in Link::ALL {
                if let Err(e) = l.refuse(c) {
                    assert!(e.to_string().starts_with(&format!("the {l} link cannot")));
                }
            }
        }
    }
}
