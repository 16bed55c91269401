//! The services of a run (docs/architecture.md, "Services"), opened or created under the run's
//! iceoryx2 configuration with limits sized from the number of agents N.
//!
//! | service name | pattern | payload | from → to |
//! | --- | --- | --- | --- |
//! | `state` | pub-sub, slice `[AgentState]` + user header [`StateHeader`] | all N states | plant → agents, coordinator, observers |
//! | `record` | pub-sub, slice `[AgentRecord]` + user header [`StateHeader`] | State(k) and every Control(k − 1), one sample a tick, a deep buffer ([`Limits::record_buffer`]) | plant → the recorder |
//! | `control` | pub-sub [`Control`] | one agent's control | each agent → plant, recorder |
//! | `mode` | pub-sub [`Mode`] | the mode in force from a tick on | coordinator → agents, plant, recorder |
//! | `events` | pub-sub [`EventFrame`] | what the automaton did; faults and what the supervisor did | coordinator, `hmas run` → recorder, observers |
//! | `trigger` | request-response [`TriggerRequest`] → [`TriggerReply`] | an event label in, the outcome out | any client → coordinator |
//! | `state.ready`, `control.ready`, `mode.ready`, `events.ready` | event | wake-ups after a publish | as the service of the same stem |
//! | `hello` | event | "my ports are up" (and a file in `<run root>/ready`); "I took State(0)" (and a file in `<run root>/attached`) | every run process → plant (the start barriers, [`Bus::await_peers`], [`Bus::await_attached`]) |
//!
//! The names are plain (the run prefix, not the name, isolates runs), so a foreign client
//! opens e.g. `"state"` with the run's prefix and root path in its config. Every process of a
//! run must use the same [`Limits`] (iceoryx2 refuses to open a service whose limits are below
//! the requested ones, and requires the same overflow behaviour); a foreign client may ask for
//! less, but must set `enable_safe_overflow` as [`Limits::safe_overflow`] says.

use core::time::Duration;
use hmas_plumbing::RunDir;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;

use iceoryx2::node::Node;
use iceoryx2::port::{BackpressureAction, BackpressureInfo};
use iceoryx2::prelude::{AllocationStrategy, ServiceName};

use crate::frames::{
    AgentRecord, AgentState, ControlWire as Control, EventWire as EventFrame, ModeWire as Mode,
    StateHeaderWire as StateHeader, TriggerReplyWire as TriggerReply,
    TriggerRequestWire as TriggerRequest,
};
use crate::BusError;
use hmas_plumbing::Run;

/// The iceoryx2 service variant hmas uses: inter-process, ports used from one thread.
pub type Service = iceoryx2::service::ipc::Service;
/// Publishes `state` (the plant).
pub type StatePublisher = iceoryx2::port::publisher::Publisher<Service, [AgentState], StateHeader>;
/// Receives `state`.
pub type StateSubscriber =
    iceoryx2::port::subscriber::Subscriber<Service, [AgentState], StateHeader>;
/// A received `state` sample (header via `user_header()`, agents via `payload()`).
pub type StateSample = iceoryx2::sample::Sample<Service, [AgentState], StateHeader>;
/// Publishes `record` (the plant).
pub type RecordPublisher =
    iceoryx2::port::publisher::Publisher<Service, [AgentRecord], StateHeader>;
/// Receives `record` (the recorder).
pub type RecordSubscriber =
    iceoryx2::port::subscriber::Subscriber<Service, [AgentRecord], StateHeader>;
/// Publishes `control` (an agent host: one sample a tick, the controls of its agents).
pub type ControlPublisher = iceoryx2::port::publisher::Publisher<Service, [Control], ()>;
/// Receives `control`.
pub type ControlSubscriber = iceoryx2::port::subscriber::Subscriber<Service, [Control], ()>;
/// Publishes `mode` (the coordinator).
pub type ModePublisher = iceoryx2::port::publisher::Publisher<Service, Mode, ()>;
/// Receives `mode`.
pub type ModeSubscriber = iceoryx2::port::subscriber::Subscriber<Service, Mode, ()>;
/// Publishes `events` (the coordinator).
pub type EventsPublisher = iceoryx2::port::publisher::Publisher<Service, EventFrame, ()>;
/// Receives `events`.
pub type EventsSubscriber = iceoryx2::port::subscriber::Subscriber<Service, EventFrame, ()>;
/// Answers `trigger` requests (the coordinator).
pub type TriggerServer =
    iceoryx2::port::server::Server<Service, TriggerRequest, (), TriggerReply, ()>;
/// Sends `trigger` requests (CLI, Python, …).
pub type TriggerClient =
    iceoryx2::port::client::Client<Service, TriggerRequest, (), TriggerReply, ()>;
/// Notifies a `*.ready` event.
pub type Notifier = iceoryx2::port::notifier::Notifier<Service>;
/// Waits on a `*.ready` event.
pub type Listener = iceoryx2::port::listener::Listener<Service>;

/// Service names.
pub mod names {
    /// The plant's state, slice of N [`AgentState`](crate::frames::AgentState).
    pub const STATE: &str = "state";
    /// The plant's record of each tick for the recorder, slice of N
    /// [`AgentRecord`](crate::frames::AgentRecord).
    pub const RECORD: &str = "record";
    /// The agents' controls.
    pub const CONTROL: &str = "control";
    /// The coordinator's mode.
    pub const MODE: &str = "mode";
    /// The automaton's events.
    pub const EVENTS: &str = "events";
    /// The plant's record of each tick again, for watchers (`hmas echo`, `hmas hz`): slice
    /// of N [`AgentRecord`](crate::frames::AgentRecord), published only while one is
    /// subscribed, and overwriting what a watcher has not read, so that it never slows the run.
    pub const TAP: &str = "tap";
    /// External event requests.
    pub const TRIGGER: &str = "trigger";
    /// Wake-up after a `state` publish.
    pub const STATE_READY: &str = "state.ready";
    /// Wake-up after a `control` publish.
    pub const CONTROL_READY: &str = "control.ready";
    /// Wake-up after a `mode` publish.
    pub const MODE_READY: &str = "mode.ready";
    /// Wake-up after an `events` publish.
    pub const EVENTS_READY: &str = "events.ready";
    /// A process has opened all its ports.
    pub const HELLO: &str = "hello";
}

/// The `*.ready` event services.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Ready {
    /// `state.ready`: the plant published a state.
    State,
    /// `control.ready`: an agent published its control.
    Control,
    /// `mode.ready`: the coordinator published a mode.
    Mode,
    /// `events.ready`: the coordinator published an event.
    Events,
    /// `hello`: a process has opened all its ports ([`Bus::announce`]).
    Hello,
}

impl Ready {
    /// The service name.
    pub fn name(self) -> &'static str {
        match self {
            Self::State => names::STATE_READY,
            Self::Control => names::CONTROL_READY,
            Self::Mode => names::MODE_READY,
            Self::Events => names::EVENTS_READY,
            Self::Hello => names::HELLO,
        }
    }
}

/// The service limits of a run, sized from N. Every process of a run must use equal limits.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Limits {
    /// N, the number of agents (the length of the `state` slice).
    pub agents: usize,
    /// Processes beyond the run's own (CLI, Python clients, `hmas event`, …) that may attach
    /// at once, each with one port per service.
    pub observers: usize,
    /// `false` (lockstep): a full subscriber buffer makes the publisher wait until the
    /// subscriber reads, the run is stopped or [`Limits::backpressure_timeout`] has passed;
    /// `true` (real time): the oldest sample in a full buffer is overwritten.
    pub safe_overflow: bool,
    /// The bound of the back-pressure wait when `safe_overflow` is off, for a process with no
    /// supervisor to stop it: under `hmas run` the supervisor decides long before (a silent
    /// subscriber is a fault, handled by the run's policy), so nothing is dropped.
    pub backpressure_timeout: Duration,
    /// Buffer of a `state` subscriber (agents need 1–2).
    pub state_buffer: usize,
    /// Buffer of the `record` subscriber, the recorder's: how many ticks a recorder may fall
    /// behind (held, stopped, slow, or between two looks: it reads in batches) before the plant
    /// waits for it (lockstep) or it loses ticks (real time): [`Limits::RECORD_TICKS`], or as
    /// many as fit in [`Limits::RECORD_BYTES`] for large N.
    pub record_buffer: usize,
    /// Buffer of a `control` subscriber, per publisher: ten ticks of one host's sample (the
    /// recorder may lag the plant by the `state` buffer, eight ticks).
    pub control_buffer: usize,
    /// Buffer of a `mode` subscriber.
    pub mode_buffer: usize,
    /// Buffer of an `events` subscriber.
    pub events_buffer: usize,
}

impl Limits {
    /// Observers allowed by [`Limits::for_agents`].
    pub const DEFAULT_OBSERVERS: usize = 4;

    /// The lockstep limits for `n` agents.
    pub fn for_agents(n: usize) -> Self {
        let n = n.max(1);
        Self {
            agents: n,
            observers: Self::DEFAULT_OBSERVERS,
            safe_overflow: false,
            backpressure_timeout: Duration::from_secs(24 * 3600),
            state_buffer: 8,
            record_buffer: Self::record_ticks(n),
            control_buffer: 12,
            mode_buffer: 8,
            events_buffer: 64,
        }
    }

    /// The limits of a run of `n` agents in `mode`.
    pub fn of(mode: hmas_runtime::LoopMode, n: usize) -> Self {
        match mode {
            hmas_runtime::LoopMode::Lockstep => Self::for_agents(n),
            hmas_runtime::LoopMode::Realtime => Self::real_time(n),
        }
    }

    /// The real-time limits for `n` agents: overflow overwrites instead of waiting.
    pub fn real_time(n: usize) -> Self {
        Self {
            safe_overflow: true,
            ..Self::for_agents(n)
        }
    }

    /// The recorder's buffer for `n` agents: [`Limits::RECORD_TICKS`], or as many ticks as fit
    /// in [`Limits::RECORD_BYTES`].
    fn record_ticks(n: usize) -> usize {
        let sample =
            core::mem::size_of::<StateHeader>() + n.max(1) * core::mem::size_of::<AgentRecord>();
        (Self::RECORD_BYTES / sample).clamp(8, Self::RECORD_TICKS)
    }

    /// The samples a watcher's `tap` subscriber holds ([`names::TAP`]): what it may fall
    /// behind by before it misses ticks.
    pub const TAP_BUFFER: usize = 256;

    /// The most ticks the recorder's buffer holds: 8 s at 1 kHz in real time, 0.1 s of a
    /// lockstep run at full speed.
    pub const RECORD_TICKS: usize = 8192;

    /// The most bytes of samples the recorder's buffer holds in real time (shared memory the
    /// plant's `record` publisher maps; pages are touched only as samples fill them).
    pub const RECORD_BYTES: usize = 64 << 20;

    /// Clients of `trigger` at once: the observers and four more (`hmas event`s, a live view,
    /// a rerun's harness); one more waits for a slot ([`crate::link::raise`]).
    pub fn trigger_clients(&self) -> usize {
        self.observers + 4
    }

    /// Nodes per service: the agents, plant, coordinator, recorder, the launcher, observers.
    pub fn max_nodes(&self) -> usize {
        self.agents + 4 + self.observers
    }

    /// Ports on the receiving side of a service every run process reads: the N agents,
    /// plant, coordinator, recorder, and the observers.
    fn readers(&self) -> usize {
        self.agents + 3 + self.observers
    }

    /// Ports on the receiving side of `control`, which no agent reads: the plant, the
    /// recorder, one to spare (a replay's harness) and the observers. Every publisher's data
    /// segment holds a buffer for each possible subscriber: sized by every run process, at
    /// N = 256 it was 108 MB per agent, and a run of 256 agent processes spent its start and
    /// its first tick faulting those pages in.
    fn control_readers(&self) -> usize {
        3 + self.observers
    }
}

/// One process's connection to the bus of a run: its iceoryx2 node and the run's limits.
/// Ports made from it live on after the `Bus` is dropped only as long as the node does, so
/// keep the `Bus` for the life of the process.
pub struct Bus {
    node: Node<Service>,
    /// The run's directory: its `ready/` holds one empty file per process whose ports are up,
    /// named as its node.
    dir: RunDir,
    limits: Limits,
    /// How this process waits: its stop flag ends a back-pressure wait, and it beats there.
    waiting: Waiting,
}

impl core::fmt::Debug for Bus {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Bus")
            .field("node", self.node.name())
            .field("limits", &self.limits)
            .finish()
    }
}

fn service_name(name: &str) -> Result<ServiceName, BusError> {
    ServiceName::new(name).map_err(|e| BusError::ice(format!("service name {name}"), e))
}

/// A publish-subscribe service opened by this process.
pub type PortFactory<T, H = ()> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<Service, T, H>;

/// A subscriber of `service` (`name`) with a buffer of `buffer` samples.
fn subscriber<T, H>(
    service: PortFactory<T, H>,
    buffer: usize,
    name: &str,
) -> Result<iceoryx2::port::subscriber::Subscriber<Service, T, H>, BusError>
where
    T: core::fmt::Debug + iceoryx2::prelude::IceoryxSend + ?Sized,
    H: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
{
    service
        .subscriber_builder()
        .buffer_size(buffer)
        .create()
        .map_err(|e| BusError::ice(format!("subscriber {name}"), e))
}

macro_rules! pubsub {
    ($fn_svc:ident, $fn_pub:ident, $fn_sub:ident, $name:expr, $payload:ty, $pubty:ty,
     $subty:ty, publishers: $np:expr, subscribers: $ns:expr, history: $hist:expr,
     buffer: $buf:ident) => {
        /// This service, opened (or created) with the run's limits.
        fn $fn_svc(&self) -> Result<PortFactory<$payload>, BusError> {
            let l = &self.limits;
            self.pubsub_service::<$payload>($name, ($np(l), $ns(l)), $hist, l.$buf)
        }

        /// A publisher of this service (see the module table).
        pub fn $fn_pub(&self) -> Result<$pubty, BusError> {
            let handler = self.backpressure();
            self.$fn_svc()?
                .publisher_builder()
                .set_backpressure_handler(move |i: &BackpressureInfo| handler(i))
                .create()
                .map_err(|e| BusError::ice(format!("publisher {}", $name), e))
        }

        /// A subscriber of this service, with the buffer of [`Limits`].
        pub fn $fn_sub(&self) -> Result<$subty, BusError> {
            subscriber(self.$fn_svc()?, self.limits.$buf, $name)
        }
    };
}

/// Back-pressure (lockstep): wait for the subscriber — the sample is never dropped while the
/// run goes on — beating meanwhile (`between`), so the supervisor sees this process waiting
/// and the subscriber, if it is a run process, silent. Only a stop request (the run is being
/// stopped: the subscriber may be dead, and its buffer never drains) or `bound` (a process run
/// by hand, with no supervisor) gives up on that one subscriber.
fn bounded(
    info: &BackpressureInfo,
    bound: Duration,
    stop: &AtomicBool,
    between: fn(),
) -> BackpressureAction {
    between();
    if info.elapsed_time < bound && !stop.load(Ordering::Relaxed) {
        BackpressureAction::Retry
    } else {
        BackpressureAction::DiscardData
    }
}

/// Wakes the listeners of `n`. Every notification of hmas goes through here.
///
/// iceoryx2 0.10.0 has a race between a listener being removed (a process ending, or the
/// dead-node cleanup of a killed agent before its restart) and a notifier triggering it
/// (iceoryx2 #2214, fixed in 0.10.1, which is not on crates.io yet). hmas meets that moment at
/// every stop, restart and agent host's end, and is guarded against its outcomes: a
/// notification lost is no loss (every wait polls its subscriber again at least every stop
/// slice), `notify` is never retried, and in 0.10.0 a listener that is gone is dropped by
/// iceoryx2 itself (`Disconnected`) and never an error here; the one error that names a
/// listener (`InvalidListenerKey`, of `notify_single_listener`, which hmas does not call) is
/// taken as benign should a later release return it from `notify`. The upgrade to 0.10.1 is
/// `iceoryx2 = "0.10.1"` in the workspace's Cargo.toml; this function stays.
pub fn notify(n: &Notifier, what: &'static str) -> Result<(), BusError> {
    use iceoryx2::port::notifier::NotifierNotifyError;
    match n.notify() {
        Ok(_) | Err(NotifierNotifyError::InvalidListenerKey) => Ok(()),
        Err(e) => Err(BusError::ice(what, e)),
    }
}

impl Bus {
    /// Joins the bus of `run` as the node `name` (e.g. `plant`, `agent-3`); its publishers
    /// wait for a full subscriber as `waiting` says (stopped by its flag, beating between).
    pub fn new(run: &Run, name: &str, limits: Limits, waiting: Waiting) -> Result<Self, BusError> {
        Ok(Self {
            node: crate::run::node(run, name)?,
            dir: run.dir().clone(),
            limits,
            waiting,
        })
    }

    /// The back-pressure handler of this process's publishers ([`bounded`]).
    fn backpressure(&self) -> impl Fn(&BackpressureInfo) -> BackpressureAction + 'static {
        let bound = self.limits.backpressure_timeout;
        let stop: Arc<AtomicBool> = Arc::clone(&self.waiting.stop);
        let between = self.waiting.between;
        move |i| bounded(i, bound, &stop, between)
    }

    /// How this process waits.
    pub fn waiting(&self) -> &Waiting {
        &self.waiting
    }

    /// Bounds this process's waits that follow by `timeout`.
    pub fn set_timeout(&mut self, timeout: Duration) {
        self.waiting.timeout = timeout;
    }

    /// The process's iceoryx2 node.
    pub fn node(&self) -> &Node<Service> {
        &self.node
    }

    /// The run's limits.
    pub fn limits(&self) -> &Limits {
        &self.limits
    }

    /// The `state` publisher (the plant): slices of exactly N agents, preallocated.
    pub fn state_publisher(&self) -> Result<StatePublisher, BusError> {
        self.slice_publisher(self.state_service()?, self.limits.agents, names::STATE)
    }

    /// A `state` subscriber, with a buffer of [`Limits::state_buffer`].
    pub fn state_subscriber(&self) -> Result<StateSubscriber, BusError> {
        subscriber(
            self.state_service()?,
            self.limits.state_buffer,
            names::STATE,
        )
    }

    /// A publisher of slices of up to `len` on `service` (`name`), preallocated, with the
    /// run's back-pressure.
    fn slice_publisher<T, H>(
        &self,
        service: PortFactory<[T], H>,
        len: usize,
        name: &str,
    ) -> Result<iceoryx2::port::publisher::Publisher<Service, [T], H>, BusError>
    where
        T: core::fmt::Debug + iceoryx2::prelude::IceoryxSend + iceoryx2::prelude::ZeroCopySend,
        H: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
    {
        let handler = self.backpressure();
        service
            .publisher_builder()
            .initial_max_slice_len(len.max(1))
            .allocation_strategy(AllocationStrategy::Static)
            .set_backpressure_handler(move |i: &BackpressureInfo| handler(i))
            .create()
            .map_err(|e| BusError::ice(format!("publisher {name}"), e))
    }

    /// Opens (or creates) the publish-subscribe service `name` with payload `T` and the run's
    /// limits; every process of a run must ask for the same ones.
    fn pubsub_service<T: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend + 'static>(
        &self,
        name: &str,
        (publishers, subscribers): (usize, usize),
        history: usize,
        buffer: usize,
    ) -> Result<PortFactory<T>, BusError> {
        let l = &self.limits;
        self.node
            .service_builder(&service_name(name)?)
            .publish_subscribe::<T>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .max_nodes(l.max_nodes())
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(l.safe_overflow)
            .open_or_create()
            .map_err(|e| BusError::ice(format!("open service {name}"), e))
    }

    /// Opens (or creates) the publish-subscribe service `name` of slices of `T` with the user
    /// header `H` and the run's limits, as [`Bus::pubsub_service`] does for one `T`.
    fn slice_service<T, H>(
        &self,
        name: &str,
        (publishers, subscribers): (usize, usize),
        history: usize,
        (buffer, overflow): (usize, bool),
    ) -> Result<PortFactory<[T], H>, BusError>
    where
        T: core::fmt::Debug + iceoryx2::prelude::IceoryxSend + iceoryx2::prelude::ZeroCopySend,
        H: core::fmt::Debug + iceoryx2::prelude::ZeroCopySend,
    {
        let l = &self.limits;
        self.node
            .service_builder(&service_name(name)?)
            .publish_subscribe::<[T]>()
            .user_header::<H>()
            .max_publishers(publishers)
            .max_subscribers(subscribers)
            .max_nodes(l.max_nodes())
            .history_size(history)
            .subscriber_max_buffer_size(buffer)
            .enable_safe_overflow(overflow)
            .open_or_create()
            .map_err(|e| BusError::ice(format!("open service {name}"), e))
    }

    fn record_service(&self) -> Result<PortFactory<[AgentRecord], StateHeader>, BusError> {
        let l = &self.limits;
        let buffer = (l.record_buffer, l.safe_overflow);
        self.slice_service(names::RECORD, (2, 1), 0, buffer)
    }

    /// The `tap` service ([`names::TAP`]): one publisher (the plant), the observers as
    /// subscribers, [`Limits::TAP_BUFFER`] samples each, overwritten when full.
    pub fn tap_service(&self) -> Result<PortFactory<[AgentRecord], StateHeader>, BusError> {
        let l = &self.limits;
        let buffer = (Limits::TAP_BUFFER, true);
        self.slice_service(names::TAP, (1, l.observers), 0, buffer)
    }

    /// The `tap` publisher (the plant): slices of exactly N, preallocated.
    pub fn tap_publisher(&self) -> Result<RecordPublisher, BusError> {
        self.slice_publisher(self.tap_service()?, self.limits.agents, names::TAP)
    }

    /// A `tap` subscriber (a watcher).
    pub fn tap_subscriber(&self) -> Result<RecordSubscriber, BusError> {
        subscriber(self.tap_service()?, Limits::TAP_BUFFER, names::TAP)
    }

    /// The `record` publisher (the plant): slices of exactly N, preallocated; and its
    /// service, which says whether a recorder subscribed.
    pub fn record_publisher(
        &self,
    ) -> Result<(RecordPublisher, PortFactory<[AgentRecord], StateHeader>), BusError> {
        let service = self.record_service()?;
        let publisher =
            self.slice_publisher(self.record_service()?, self.limits.agents, names::RECORD)?;
        Ok((publisher, service))
    }

    /// The `record` subscriber (the recorder), with a buffer of [`Limits::record_buffer`].
    pub fn record_subscriber(&self) -> Result<RecordSubscriber, BusError> {
        subscriber(
            self.record_service()?,
            self.limits.record_buffer,
            names::RECORD,
        )
    }

    fn state_service(&self) -> Result<PortFactory<[AgentState], StateHeader>, BusError> {
        let l = &self.limits;
        let buffer = (l.state_buffer, l.safe_overflow);
        self.slice_service(names::STATE, (2, l.readers()), 1, buffer)
    }

    /// The `control` service (the plant looks up who publishes on it).
    pub(crate) fn control_service(&self) -> Result<PortFactory<[Control]>, BusError> {
        let l = &self.limits;
        let ports = (l.agents + 1, l.control_readers());
        let buffer = (l.control_buffer, l.safe_overflow);
        self.slice_service(names::CONTROL, ports, 0, buffer)
    }

    /// A `control` publisher (an agent host), for samples of up to `agents` controls.
    pub fn control_publisher(&self, agents: usize) -> Result<ControlPublisher, BusError> {
        self.slice_publisher(self.control_service()?, agents, names::CONTROL)
    }

    /// A `control` subscriber, with a buffer of [`Limits::control_buffer`].
    pub fn control_subscriber(&self) -> Result<ControlSubscriber, BusError> {
        subscriber(
            self.control_service()?,
            self.limits.control_buffer,
            names::CONTROL,
        )
    }
    pubsub!(mode_service, mode_publisher, mode_subscriber, names::MODE, Mode, ModePublisher,
        ModeSubscriber,
        publishers: |_: &Limits| 2, subscribers: Limits::readers, history: 1,
        buffer: mode_buffer);
    pubsub!(events_service, events_publisher, events_subscriber, names::EVENTS, EventFrame,
        EventsPublisher, EventsSubscriber,
        publishers: |_: &Limits| 3, subscribers: Limits::readers, history: 0,
        buffer: events_buffer);

    /// An `events` publisher that never waits for a subscriber: the supervisor's, which
    /// reports faults on `events` while it may be holding the run for a stalled recorder (a
    /// full buffer drops its event rather than stall the supervisor).
    pub fn fault_publisher(&self) -> Result<EventsPublisher, BusError> {
        self.events_service()?
            .publisher_builder()
            .set_backpressure_handler(|_: &BackpressureInfo| BackpressureAction::DiscardData)
            .create()
            .map_err(|e| BusError::ice(format!("publisher {}", names::EVENTS), e))
    }

    fn trigger_service(
        &self,
    ) -> Result<
        iceoryx2::service::port_factory::request_response::PortFactory<
            Service,
            TriggerRequest,
            (),
            TriggerReply,
            (),
        >,
        BusError,
    > {
        use iceoryx2::service::builder::request_response::{
            RequestResponseOpenError as Open, RequestResponseOpenOrCreateError as OpenOrCreate,
        };
        let l = &self.limits;
        self.node
            .service_builder(&service_name(names::TRIGGER)?)
            .request_response::<TriggerRequest, TriggerReply>()
            .max_servers(2)
            .max_clients(l.trigger_clients())
            .max_nodes(l.max_nodes())
            .max_active_requests_per_client(4)
            .max_response_buffer_size(4)
            .open_or_create()
            .map_err(|e| match e {
                OpenOrCreate::RequestResponseOpenError(Open::ExceedsMaxNumberOfNodes) => {
                    BusError::Full {
                        what: "node slots of the `trigger` service",
                        limit: l.max_nodes(),
                    }
                }
                e => BusError::ice("open service trigger", e),
            })
    }

    /// The `trigger` server (the coordinator).
    pub fn trigger_server(&self) -> Result<TriggerServer, BusError> {
        self.trigger_service()?
            .server_builder()
            .create()
            .map_err(|e| BusError::ice("server trigger", e))
    }

    /// How many `trigger` servers are up (a request sent before the coordinator's server
    /// exists reaches nobody).
    pub fn trigger_servers(&self) -> Result<usize, BusError> {
        use iceoryx2::service::port_factory::PortFactory as _;
        Ok(self.trigger_service()?.dynamic_config().number_of_servers())
    }

    /// A `trigger` client ([`BusError::Full`] when every client slot is taken).
    pub fn trigger_client(&self) -> Result<TriggerClient, BusError> {
        use iceoryx2::service::port_factory::client::ClientCreateError;
        self.trigger_service()?
            .client_builder()
            .create()
            .map_err(|e| match e {
                ClientCreateError::ExceedsMaxSupportedClients => BusError::Full {
                    what: "client slots of the `trigger` service",
                    limit: self.limits.trigger_clients(),
                },
                e => BusError::ice("client trigger", e),
            })
    }

    fn ready_service(
        &self,
        r: Ready,
    ) -> Result<iceoryx2::service::port_factory::event::PortFactory<Service>, BusError> {
        let l = &self.limits;
        let notifiers = match r {
            Ready::Control => l.agents + 1,
            Ready::Hello => l.max_nodes(),
            _ => 2,
        };
        self.node
            .service_builder(&service_name(r.name())?)
            .event()
            .max_notifiers(notifiers)
            .max_listeners(l.readers())
            .max_nodes(l.max_nodes())
            .open_or_create()
            .map_err(|e| BusError::ice(format!("open service {}", r.name()), e))
    }

    /// A notifier of the event `r`.
    pub fn notifier(&self, r: Ready) -> Result<Notifier, BusError> {
        self.ready_service(r)?
            .notifier_builder()
            .create()
            .map_err(|e| BusError::ice(format!("notifier {}", r.name()), e))
    }

    /// A listener of the event `r`.
    pub fn listener(&self, r: Ready) -> Result<Listener, BusError> {
        self.ready_service(r)?
            .listener_builder()
            .create()
            .map_err(|e| BusError::ice(format!("listener {}", r.name()), e))
    }

    /// Tells the plant that this process has opened all its ports (call it after opening
    /// them): leaves a file named after the process in `<run root>/ready`, then wakes the
    /// plant on `hello`.
    pub fn announce(&self) -> Result<(), BusError> {
        self.say(RunDir::READY)
    }

    /// Tells the plant that this process took State(0) and then joined every one of its
    /// subscribers to the run's publishers (call it after [`Subscriber::has_samples`] or a
    /// receive on each): a file in `<run root>/attached`, then a wake on `hello`.
    ///
    /// Why a second barrier: an iceoryx2 subscriber made before its publisher joins the
    /// connection only at its next receive. Until then a publisher that finds the
    /// subscriber's buffer full drops the sample without calling the back-pressure handler
    /// (it counts the subscriber as not connected), so a recorder slow to take its first
    /// state lost ticks 8 to 12 of a lockstep run (a buffer of 8 full, then dropped until it
    /// joined). Once joined, a full buffer makes the publisher wait, as lockstep needs.
    ///
    /// [`Subscriber::has_samples`]: iceoryx2::port::subscriber::Subscriber::has_samples
    pub fn attached(&self) -> Result<(), BusError> {
        self.say(RunDir::ATTACHED)
    }

    /// Leaves this process's file in `barrier` and wakes the plant on `hello`.
    fn say(&self, barrier: &str) -> Result<(), BusError> {
        let name = self.node.name().as_str();
        self.dir
            .announce(barrier, name)
            .map_err(|e| BusError::io(&self.dir.root().join(barrier).join(name), e))?;
        notify(&self.notifier(Ready::Hello)?, "notify hello")
    }

    /// The start barrier (the plant): waits until `readers` processes have announced
    /// themselves ([`Bus::announce`]), waking on every `hello` (no fixed sleep: a process that
    /// announced before this listener existed has already left its file). The files, not the
    /// ports, are counted: an observer that subscribes to `state` early (a Python client) must
    /// not stand in for a run process whose ports are not up yet, which would then miss
    /// State(0). Gives up after `timeout`, naming who announced.
    pub fn await_peers(&self, readers: usize, timeout: Duration) -> Result<(), LinkError> {
        self.await_barrier(RunDir::READY, readers, timeout, "have their ports up")
    }

    /// The second barrier (the plant, after State(0), before State(1)): waits until `readers`
    /// processes said they are [`Bus::attached`], as [`Bus::await_peers`] waits.
    pub fn await_attached(&self, readers: usize, timeout: Duration) -> Result<(), LinkError> {
        self.await_barrier(RunDir::ATTACHED, readers, timeout, "took State(0)")
    }

    /// Waits until `readers` processes left their file in `barrier`, naming those that did
    /// (they `did` it) when `timeout` has passed.
    fn await_barrier(
        &self,
        barrier: &str,
        readers: usize,
        timeout: Duration,
        did: &str,
    ) -> Result<(), LinkError> {
        let hello = self.listener(Ready::Hello)?;
        let dir = &self.dir;
        let waited = self.waiting.until(
            timeout,
            "the run's processes",
            || Ok((dir.announced(barrier).len() >= readers).then_some(())),
            |slice| crate::wait::sleep(&hello, slice, "wait hello"),
        );
        waited.map_err(|e| match e {
            LinkError::Timeout { .. } => {
                let ready = dir.announced(barrier);
                LinkError::Startup(format!(
                    "after {timeout:?}: {} of {readers} processes {did} ({})",
                    ready.len(),
                    if ready.is_empty() {
                        "none".to_string()
                    } else {
                        ready.join(", ")
                    }
                ))
            }
            e => e,
        })
    }
}
