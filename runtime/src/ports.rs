//! The seam between the tasks and a transport: what each role reads and writes, as traits a
//! link implements (iceoryx2 in `hmas-iceoryx2`, threads over channels in [`crate::threads`]). The
//! loops of [`crate::agent`], [`crate::plant`], [`crate::coordinator`] drive any of them, so
//! every link runs the very same protocol. A link owns how it waits (block, spin, …), how the
//! start barrier is met and how a stop request reaches a wait ([`LinkError::Interrupted`]).

use crate::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply};
use core::ops::Range;
use core::time::Duration;
use hmas_model::automaton::EventRecord;
use hmas_model::Vec3;

/// Why a port could not do what it was asked.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// A wait ran out of time: the peer is dead, stuck, or (real time) late.
    #[error("timed out after {after:?} waiting for {what}")]
    Timeout {
        /// How long it waited.
        after: Duration,
        /// For what.
        what: &'static str,
    },
    /// The run is being stopped (a termination request reached the wait).
    #[error("interrupted by a termination request")]
    Interrupted,
    /// The peer at the other end is gone (its end of the link was dropped, its session
    /// closed, its host stopped answering).
    #[error("{}", who.as_deref().map_or_else(|| format!("the peer sending {what} is gone"), str::to_owned))]
    PeerGone {
        /// What it sent.
        what: &'static str,
        /// Who left and how, in words, where the link can tell (zenoh's tokens name the
        /// process).
        who: Option<String>,
    },
    /// The run's processes did not all come up.
    #[error("the run did not start: {0}")]
    Startup(String),
    /// The transport failed.
    #[error(transparent)]
    Transport(Box<dyn std::error::Error + Send + Sync>),
}

/// State(k) as a port hands it over: its header and the N positions, in place.
pub type StateView<'a> = (&'a StateHeader, &'a [Vec3]);

/// The ports of an agent host: one or more agents of a run in one process, which read each
/// state once and send every hosted agent's control (a host of one is a plain agent).
pub trait AgentPorts {
    /// Waits for the next state and hands it to `f`; with `newest`, the newest one that came
    /// (real time: a late or late-joining agent answers the present, not the past).
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError>;
    /// Sends the hosted agents' controls of one tick, waking the plant once.
    fn controls(&mut self, c: &[Control]) -> Result<(), LinkError>;
    /// Bounds the waits that follow by `timeout` instead of the one the ports were opened
    /// with (an agent that answered the horizon waits only a short while for the final frame).
    fn set_timeout(&mut self, timeout: Duration);
}

/// The plant's ports: the states out, the controls and the mode in, and the start barrier.
pub trait PlantPorts {
    /// The start barrier: waits until `readers` processes have their ports up.
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError>;
    /// Publishes State(k).
    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError>;
    /// Gives every control that arrives to `take` until it returns `true` (the tick is
    /// complete); [`LinkError::Timeout`] after `bound`. A link that knows a control is wrong
    /// where the plant cannot (iceoryx2: one sent by a process that does not host its agent)
    /// gives `take` the refusal instead, which the plant counts and reports.
    fn controls(
        &mut self,
        bound: Duration,
        take: impl FnMut(Result<&Control, crate::plant::Rejection>) -> bool,
    ) -> Result<(), LinkError>;
    /// Waits for the mode in force from `effective_tick`.
    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError>;
}

/// The coordinator's ports: the states and the event requests in, events, the mode and the
/// replies out.
pub trait CoordinatorPorts {
    /// Waits for the next state, takes the event requests that came meanwhile (the port keeps
    /// them for [`CoordinatorPorts::reply`]) and hands both to `f`: the state, and the
    /// requests' labels in order of arrival.
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError>;
    /// Publishes what the automaton did.
    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError>;
    /// Publishes the mode in force from the next tick.
    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError>;
    /// Answers the requests the last [`CoordinatorPorts::state`] took, the `i`-th of the
    /// labels `l` with `reply(i, l)`, and forgets them.
    fn reply(
        &mut self,
        reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError>;
}

/// An observer's ports (the recorder, a viewer): everything the run publishes, read only.
pub trait ObserverPorts {
    /// Waits for the next state and hands it to `f`.
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError>;
    /// Hands every control and event that came over to `control` and `event`.
    fn drain(
        &mut self,
        control: impl FnMut(&Control),
        event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError>;
}

/// A link as the processes of a run use it: each process opens the ports of its one role
/// (a process is a node of iceoryx2, a client of the Unix-socket hub, …).
pub trait ProcessLink {
    /// An agent's ports.
    type Agent: AgentPorts;
    /// The plant's.
    type Plant: PlantPorts;
    /// The coordinator's.
    type Coordinator: CoordinatorPorts;
    /// An observer's (the recorder's).
    type Observer: ObserverPorts;
    /// Opens the ports of a host of `agents` (0-based, scenario order; one or more).
    fn agents(self, agents: Range<usize>) -> Result<Self::Agent, LinkError>;
    /// Opens the plant's ports.
    fn plant(self) -> Result<Self::Plant, LinkError>;
    /// Opens the coordinator's ports.
    fn coordinator(self) -> Result<Self::Coordinator, LinkError>;
    /// Opens an observer's ports.
    fn observer(self) -> Result<Self::Observer, LinkError>;
}

/// What one process does over whichever link its run uses: it opens its role's ports from the
/// link and runs its loop ([`ProcessLink`]). The process crates are one `Role` each.
pub trait Role {
    /// What the role's run gives.
    type Out;
    /// Runs the role over `link`.
    fn over<L: ProcessLink>(self, link: L) -> Self::Out;
}
