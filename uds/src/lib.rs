//! Unix domain sockets as a link: the runtime's port traits ([`hmas_runtime::ports`]) over
//! `std::os::unix::net` stream sockets, so that the roles of a run can be threads of one
//! process or processes of their own without shared memory or iceoryx2 — the third link, beside
//! iceoryx2 (`hmas-iceoryx2`) and threads over channels ([`hmas_runtime::threads`]), and held to the
//! same conformance test (`tests/tests/links.rs`).
//!
//! # Topology: a hub at the plant
//!
//! The plant listens on one socket ([`Hub::bind`]); every other role connects to it
//! ([`AgentLink::connect`], [`CoordinatorLink::connect`], [`ObserverLink::connect`]) and says
//! hello: its role and the SHA-256 of the scenario it loaded. The plant answers with a welcome
//! (or a refusal: another scenario, an agent index the scenario does not have, a role taken
//! twice — the connecting side gets a [`UdsError`] naming both hashes, the plant's start
//! barrier fails with the same words). A role that comes up before the plant listens keeps
//! trying to connect until its timeout, so the processes can be started in any order.
//! [`PlantPorts::await_peers`](hmas_runtime::ports::PlantPorts::await_peers) accepts
//! connections until that many peers said hello, and names who is missing when they do not; a
//! role that connects after the barrier is not let in (it times out waiting for its welcome).
//!
//! Every message passes the plant: it writes State(k) to every peer, reads the controls from
//! the agents' sockets and Mode(k + 1) from the coordinator's (the coordinator's events come
//! on that socket first), and forwards the controls and events to every observer, ahead of the
//! next state. So each observer's socket carries the run in the order the recorder completes
//! ticks in — State(k), the controls of tick k, its events, State(k + 1) — and nothing of a
//! tick can reach an observer after the state that completes it.
//!
//! # Waiting and stopping
//!
//! The sockets are non-blocking; every wait is [`Waiting::until`] with the [`Waiting`] the
//! port was opened with: a poll reads what the socket holds, a blocking strategy sleeps in
//! poll(2) on the sockets it waits on (at most [`STOP_SLICE`] at a time). Only a
//! connect that finds no plant yet retries by sleeping whatever the strategy: busy-polling a
//! path would only take the CPU from the processes still starting up. A full socket makes the
//! sender wait for room (lockstep's back-pressure, as the other links have). [`Waiting::stop`]
//! ends every wait with [`LinkError::Interrupted`]; a process can wire SIGTERM to the same
//! flag (`signal_hook::flag::register(SIGTERM, waiting.stop.clone())`), as a run process does
//! (`hmas_plumbing::stop`).
//!
//! [`STOP_SLICE`]: hmas_runtime::wait::STOP_SLICE
//!
//! A peer's end closed is [`LinkError::PeerGone`] for whoever reads from it or needs it: an
//! agent or the coordinator gone, the plant gone. An agent that closes after its control of
//! the tick the plant collects (the horizon: it is done) is no error. An observer that left is
//! none either: the plant stops writing to it.
//!
//! Frames are fixed-size given N and travel in the protocol's own layouts
//! ([`hmas_runtime::msg`], put on the wire by bytemuck); a reader keeps one inbox buffer per
//! socket and hands a state over in place, so a tick allocates nothing once the buffers are
//! warm (a blocking wait over more than [`FDS_ON_STACK`] sockets allocates its poll(2) set).
//! The frames are described in [`wire`].
//!
//! # Left out
//!
//! Event requests from outside (`hmas event`, the `trigger` service of iceoryx2) do not
//! travel over this link: the coordinator's ports hand it no labels and it has no requests to
//! answer. The events the automaton raises itself (time, guards) are recorded as over any link.

pub mod hub;
pub mod roles;
mod socket;
pub mod wire;

pub use hub::Hub;
pub use roles::{AgentLink, CoordinatorLink, ObserverLink};
pub use socket::FDS_ON_STACK;

use core::fmt;
use core::ops::Range;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;
use std::path::PathBuf;

/// Who is at the other end of a socket of the hub, as the hello says.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Agent i (0-based).
    Agent(u32),
    /// The coordinator.
    Coordinator,
    /// An observer (the recorder, a viewer).
    Observer,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Agent(i) => write!(f, "agent {i}"),
            Self::Coordinator => f.write_str("the coordinator"),
            Self::Observer => f.write_str("an observer"),
        }
    }
}

/// What went wrong on this link (inside a [`LinkError::Transport`] once the ports are open).
#[derive(Debug, thiserror::Error)]
pub enum UdsError {
    /// The socket's path could not be bound, inspected or replaced.
    #[error("{}: {source}", path.display())]
    Path {
        /// The socket's path.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// Something that is no socket is at the socket's path.
    #[error("{}: exists and is not a socket (refusing to replace it)", path.display())]
    NotASocket {
        /// The socket's path.
        path: PathBuf,
    },
    /// A plant already listens on the path.
    #[error("{}: another plant listens on it", path.display())]
    InUse {
        /// The socket's path.
        path: PathBuf,
    },
    /// A socket call failed.
    #[error("{what}: {source}")]
    Socket {
        /// Which call, on what.
        what: &'static str,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// A frame of a kind or size that has no place where it came.
    #[error("{from} sent a frame the link does not expect there (kind {kind}, {len} bytes)")]
    Frame {
        /// Who sent it.
        from: String,
        /// Its kind ([`wire`]).
        kind: u32,
        /// The bytes of its body.
        len: u32,
    },
    /// A peer that does not speak this protocol (another magic or version in its hello).
    #[error("{from} does not speak hmas-uds version {}", wire::VERSION)]
    Stranger {
        /// Who.
        from: String,
    },
    /// A role loaded another scenario than the plant.
    #[error("{role} loaded another scenario (sha256 {own}) than the plant (sha256 {plant})")]
    OtherScenario {
        /// Who.
        role: Role,
        /// Its hash, hex.
        own: String,
        /// The plant's, hex.
        plant: String,
    },
    /// An agent index the plant's scenario does not have.
    #[error("{role}: the plant's scenario has {agents} agents")]
    NoSuchAgent {
        /// The agent.
        role: Role,
        /// N.
        agents: u32,
    },
    /// A second peer said hello as a role already taken.
    #[error("{role} connected twice")]
    Taken {
        /// The role.
        role: Role,
    },
}

impl From<UdsError> for LinkError {
    fn from(e: UdsError) -> Self {
        LinkError::Transport(Box::new(e))
    }
}

/// Unix sockets as the link of a run's processes: the plant listens on `path`, every other
/// role connects to it.
#[derive(Clone, Debug)]
pub struct Processes {
    /// The hub's socket.
    pub path: PathBuf,
    /// N.
    pub agents: usize,
    /// The scenario text's hash, compared at every hello.
    pub hash: [u8; 32],
    /// How every port waits.
    pub waiting: Waiting,
}

impl hmas_runtime::ports::ProcessLink for Processes {
    type Agent = AgentLink;
    type Plant = Hub;
    type Coordinator = CoordinatorLink;
    type Observer = ObserverLink;

    fn agents(self, agents: Range<usize>) -> Result<AgentLink, LinkError> {
        if agents.len() != 1 {
            return Err(LinkError::Startup(format!(
                "{}: the Unix-socket hub takes one agent a connection; host several agents in a \
                 process over iceoryx2 or zenoh (--link iceoryx2 or --link zenoh)",
                hmas_runtime::agent::host_name(&agents)
            )));
        }
        AgentLink::connect(&self.path, agents.start, self.hash, self.waiting)
    }

    fn plant(self) -> Result<Hub, LinkError> {
        Ok(Hub::bind(&self.path, self.agents, self.hash, self.waiting)?)
    }

    fn coordinator(self) -> Result<CoordinatorLink, LinkError> {
        CoordinatorLink::connect(&self.path, self.hash, self.waiting)
    }

    fn observer(self) -> Result<ObserverLink, LinkError> {
        ObserverLink::connect(&self.path, self.hash, self.waiting)
    }
}
