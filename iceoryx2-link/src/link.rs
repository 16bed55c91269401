//! iceoryx2 as a link: the port traits of [`hmas_runtime::ports`] over this crate's services,
//! zero-copy (a state is read in place in shared memory, a control is written straight into
//! its sample), waiting as the run's [`Waiting`] says. One type per role; each opens its ports
//! from a process's [`Bus`] and announces the process when they are up. Besides the roles, the
//! clients of a run from outside its processes: [`raise`] (`hmas event`), [`Client`] (a
//! coordinator's rerun) and [`Reports`] (the supervisor's fault reports).

use crate::frames::{
    positions, positions_mut, AgentRecord, AgentState, ControlWire, EventWire, ModeWire,
    StateHeaderWire, TriggerReplyWire, TriggerRequestWire,
};
use crate::services::notify as wake;
use crate::services::{
    Bus, ControlPublisher, ControlSubscriber, EventsPublisher, EventsSubscriber, Listener,
    ModePublisher, ModeSubscriber, Notifier, PortFactory, Ready, RecordPublisher, RecordSubscriber,
    Service, StatePublisher, StateSubscriber, TriggerServer,
};
use crate::wait::wait_for;
use crate::BusError;
use core::ops::Range;
use core::time::Duration;
use hmas_model::automaton::EventRecord;
use hmas_model::Vec3;
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply, TriggerRequest};
use hmas_runtime::plant::{Rejection, Why};
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, ObserverPorts, PlantPorts, StateView};
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;

/// [`LinkError::Interrupted`] once the run is being stopped, checked before every publish:
/// nothing is published after that. A subscriber that is ending (the recorder finishing its
/// file) would otherwise lose one sample to back-pressure and take a later one, a gap in the
/// recording (seen in CI with a stopped plant); stopping here keeps a prefix.
fn unless_stopping(w: &Waiting) -> Result<(), LinkError> {
    match w.stopping() {
        true => Err(LinkError::Interrupted),
        false => Ok(()),
    }
}

/// Notifies `n` when a reader may block (a reader that never blocks polls instead).
fn notify(w: &Waiting, n: &Notifier, what: &'static str) -> Result<(), LinkError> {
    if w.wakes_readers() {
        wake(n, what)?;
    }
    Ok(())
}

/// The reading side of `state`: the subscriber and its wake-up.
struct StateReader {
    ready: Listener,
    states: StateSubscriber,
    /// Whether this process said it took State(0) ([`Bus::attached`]).
    said: bool,
}

impl StateReader {
    fn open(bus: &Bus) -> Result<Self, BusError> {
        Ok(Self {
            ready: bus.listener(Ready::State)?,
            states: bus.state_subscriber()?,
            said: false,
        })
    }

    /// After a state was taken: says once that this process took State(0), `join` having
    /// first joined its other subscribers to their publishers. The plant waits for that
    /// before State(1).
    fn attached(
        &mut self,
        bus: &Bus,
        join: impl FnOnce() -> Result<(), LinkError>,
    ) -> Result<(), LinkError> {
        if !self.said {
            join()?;
            bus.attached()?;
            self.said = true;
        }
        Ok(())
    }

    /// Waits for the next sample and hands it to `f`; with `newest`, the newest of those
    /// that came.
    fn next<R>(
        &self,
        w: &Waiting,
        newest: bool,
        f: impl FnOnce(StateView) -> R,
    ) -> Result<R, LinkError> {
        let states = &self.states;
        let mut sample = wait_for(w, &self.ready, w.timeout, "state", || states.receive())?;
        if newest {
            while let Some(newer) = states
                .receive()
                .map_err(|e| BusError::ice("receive state", e))?
            {
                sample = newer;
            }
        }
        Ok(f((sample.user_header().get(), positions(sample.payload()))))
    }
}

/// An agent's ports on iceoryx2.
pub struct AgentLink {
    control: ControlPublisher,
    control_ready: Notifier,
    state: StateReader,
    bus: Bus,
}

impl AgentLink {
    /// Opens the ports of a host of up to `agents` agents on `bus` and announces it.
    pub fn open(bus: Bus, agents: usize) -> Result<Self, BusError> {
        let link = Self {
            control: bus.control_publisher(agents)?,
            control_ready: bus.notifier(Ready::Control)?,
            state: StateReader::open(&bus)?,
            bus,
        };
        link.bus.announce()?;
        Ok(link)
    }
}

impl AgentPorts for AgentLink {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let r = self.state.next(self.bus.waiting(), newest, f)?;
        self.state.attached(&self.bus, || Ok(()))?;
        Ok(r)
    }

    /// One sample holds the host's controls of the tick.
    fn controls(&mut self, cs: &[Control]) -> Result<(), LinkError> {
        unless_stopping(self.bus.waiting())?;
        let sample = self
            .control
            .loan_slice_uninit(cs.len())
            .map_err(|e| BusError::ice("loan control", e))?
            .write_from_fn(|i| ControlWire::new(&cs[i]));
        sample
            .send()
            .map_err(|e| BusError::ice("send control", e))?;
        notify(
            self.bus.waiting(),
            &self.control_ready,
            "notify control.ready",
        )
    }

    fn set_timeout(&mut self, timeout: Duration) {
        self.bus.set_timeout(timeout);
    }
}

/// The plant's ports on iceoryx2.
pub struct PlantLink {
    states: StatePublisher,
    state_ready: Notifier,
    controls: ControlSubscriber,
    control_ready: Listener,
    modes: ModeSubscriber,
    mode_ready: Listener,
    record: Record,
    senders: crate::senders::Senders,
    bus: Bus,
    /// The barrier's readers, until State(1) waits for them to be attached.
    attach: Option<usize>,
    /// Whether State(0) has gone.
    published: bool,
}

/// The plant's side of `record`: what the recorder reads, one sample a tick, with a buffer
/// deep enough (in real time) that a recorder held or stopped for seconds loses nothing.
struct Record {
    publisher: RecordPublisher,
    service: PortFactory<[AgentRecord], StateHeaderWire>,
    /// Whether a recorder subscribed (known once the start barrier is met): none, and no
    /// record is published.
    on: bool,
    /// The tick whose controls are being collected (that of the last state published).
    tick: u64,
    /// Per agent, the first control seen for it for `tick`, or the last one before.
    seen: Vec<Control>,
    /// Per agent, whether `seen` is of `tick`.
    fresh: Vec<bool>,
    /// The same record again for watchers ([`crate::services::names::TAP`]), published while
    /// one is subscribed: its publisher, its service, and whether one is.
    tap: (
        RecordPublisher,
        PortFactory<[AgentRecord], StateHeaderWire>,
        bool,
    ),
}

/// How often (in ticks) the plant looks whether a watcher subscribed to `tap`.
const TAP_LOOK: u64 = 64;

/// The agent index of a control slot of a `record` sample that no control ever filled.
pub const NO_CONTROL: u32 = u32::MAX;

impl Record {
    fn open(bus: &Bus) -> Result<Self, BusError> {
        let (publisher, service) = bus.record_publisher()?;
        let n = bus.limits().agents;
        let none = Control {
            agent: NO_CONTROL,
            ..Control::default()
        };
        Ok(Self {
            publisher,
            service,
            on: false,
            tick: 0,
            seen: vec![none; n],
            fresh: vec![false; n],
            tap: (bus.tap_publisher()?, bus.tap_service()?, false),
        })
    }

    /// Notes control `c` of the tick being collected (the first of an agent counts, as for
    /// the plant).
    fn control(&mut self, c: &Control) {
        let i = c.agent as usize;
        if c.tick == self.tick && i < self.fresh.len() && !self.fresh[i] {
            self.fresh[i] = true;
            self.seen[i] = *c;
        }
    }

    /// Publishes State(k) (`header`, `x`) with the controls seen for tick k − 1, and starts
    /// collecting those of tick k.
    /// Watchers on `tap` get it too (looked for every [`TAP_LOOK`] ticks).
    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), BusError> {
        use iceoryx2::service::port_factory::PortFactory as _;
        if self.on {
            send_record(&self.publisher, header, x, &self.seen)?;
        }
        let (tap, service, watched) = &mut self.tap;
        if header.tick.is_multiple_of(TAP_LOOK) || header.stopped() {
            *watched = service.dynamic_config().number_of_subscribers() > 0;
        }
        if *watched {
            send_record(tap, header, x, &self.seen)?;
        }
        self.tick = header.tick;
        self.fresh.fill(false);
        Ok(())
    }
}

/// Sends State(k) (`header`, `x`) with the controls `seen` for tick k − 1 on `publisher`.
fn send_record(
    publisher: &RecordPublisher,
    header: &StateHeader,
    x: &[Vec3],
    seen: &[Control],
) -> Result<(), BusError> {
    let mut sample = publisher
        .loan_slice_uninit(x.len())
        .map_err(|e| BusError::ice("loan record", e))?;
    *sample.user_header_mut() = StateHeaderWire::new(header);
    let sample = sample.write_from_fn(|i| AgentRecord {
        x: AgentState::new(&x[i]),
        control: ControlWire::new(&seen[i]),
    });
    sample
        .send()
        .map_err(|e| BusError::ice("send record", e))
        .map(drop)
}

impl PlantLink {
    /// Opens the plant's ports on `bus` (the plant is the start barrier: it announces nobody).
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        Ok(Self {
            states: bus.state_publisher()?,
            state_ready: bus.notifier(Ready::State)?,
            controls: bus.control_subscriber()?,
            control_ready: bus.listener(Ready::Control)?,
            modes: bus.mode_subscriber()?,
            mode_ready: bus.listener(Ready::Mode)?,
            record: Record::open(&bus)?,
            senders: crate::senders::Senders::new(
                bus.control_service()?,
                bus.node().config().clone(),
            ),
            bus,
            attach: None,
            published: false,
        })
    }
}

impl PlantPorts for PlantLink {
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError> {
        use iceoryx2::service::port_factory::PortFactory as _;
        self.bus.await_peers(readers, self.bus.waiting().timeout)?;
        self.attach = Some(readers);
        let subscribers = self.record.service.dynamic_config().number_of_subscribers();
        self.record.on = subscribers > 0;
        Ok(())
    }

    /// State(1) waits until every reader the start barrier counted is [`Bus::attached`]:
    /// until then a full buffer would drop states rather than wait (lockstep), or a reader
    /// would meet the run late (real time: a recorder whose file starts at tick 17). Each
    /// state goes to the recorder first, on `record`, with the controls of the tick before.
    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError> {
        unless_stopping(self.bus.waiting())?;
        if self.published {
            if let Some(readers) = self.attach.take() {
                self.bus
                    .await_attached(readers, self.bus.waiting().timeout)?;
            }
        }
        self.published = true;
        self.record.publish(header, x)?;
        let mut sample = self
            .states
            .loan_slice(x.len())
            .map_err(|e| BusError::ice("loan state", e))?;
        *sample.user_header_mut() = StateHeaderWire::new(header);
        positions_mut(sample.payload_mut()).copy_from_slice(x);
        sample.send().map_err(|e| BusError::ice("send state", e))?;
        notify(self.bus.waiting(), &self.state_ready, "notify state.ready")
    }

    fn controls(
        &mut self,
        bound: Duration,
        mut take: impl FnMut(Result<&Control, Rejection>) -> bool,
    ) -> Result<(), LinkError> {
        let (controls, record) = (&self.controls, &mut self.record);
        let senders = &mut self.senders;
        let mut complete = false;
        wait_for(
            self.bus.waiting(),
            &self.control_ready,
            bound,
            "controls",
            || {
                while let Some(sample) = controls.receive()? {
                    let hosts = senders.hosts(sample.origin());
                    for c in sample.payload().iter().map(ControlWire::get) {
                        let sent = match &hosts {
                            Some(h) if !h.contains(&(c.agent as usize)) => Err(Rejection {
                                agent: c.agent,
                                tick: record.tick,
                                why: Why::OtherAgent((h.len() == 1).then_some(h.start as u32)),
                            }),
                            _ => Ok(c),
                        };
                        if let Ok(c) = sent {
                            record.control(c);
                        }
                        complete = take(sent);
                    }
                }
                Ok::<_, iceoryx2::port::ReceiveError>(complete.then_some(()))
            },
        )
    }

    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError> {
        let (modes, w) = (&self.modes, self.bus.waiting());
        wait_for(w, &self.mode_ready, w.timeout, "mode", || {
            while let Some(m) = modes.receive()? {
                if m.payload().get().effective_tick == effective_tick {
                    return Ok(Some(*m.payload().get()));
                }
            }
            Ok::<_, iceoryx2::port::ReceiveError>(None)
        })
    }
}

/// A `trigger` request waiting for its reply.
type Request =
    iceoryx2::active_request::ActiveRequest<Service, TriggerRequestWire, (), TriggerReplyWire, ()>;

/// The coordinator's ports on iceoryx2.
pub struct CoordinatorLink {
    mode: ModePublisher,
    mode_ready: Notifier,
    events: EventsPublisher,
    events_ready: Notifier,
    server: TriggerServer,
    state: StateReader,
    requests: Vec<Request>,
    labels: Vec<String>,
    bus: Bus,
}

impl CoordinatorLink {
    /// Opens the coordinator's ports on `bus` and announces it.
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        let link = Self {
            mode: bus.mode_publisher()?,
            mode_ready: bus.notifier(Ready::Mode)?,
            events: bus.events_publisher()?,
            events_ready: bus.notifier(Ready::Events)?,
            server: bus.trigger_server()?,
            state: StateReader::open(&bus)?,
            requests: Vec::new(),
            labels: Vec::new(),
            bus,
        };
        link.bus.announce()?;
        Ok(link)
    }
}

impl CoordinatorLink {
    /// Answers every event request that has come in, with `reply(label)`, without waiting
    /// for a state: for a coordinator that decides nothing and may publish no state for a
    /// while (a replay, paused or slow), so that a client is never left waiting. Requests the
    /// last [`CoordinatorPorts::state`] took and [`CoordinatorPorts::reply`] has not answered
    /// are answered too.
    pub fn answer_now(
        &mut self,
        mut reply: impl FnMut(&str) -> TriggerReply,
    ) -> Result<(), LinkError> {
        while let Some(req) = self
            .server
            .receive()
            .map_err(|e| BusError::ice("receive trigger", e))?
        {
            self.labels.push(req.payload().get().label().to_owned());
            self.requests.push(req);
        }
        for (req, label) in self.requests.drain(..).zip(self.labels.drain(..)) {
            // A client that left before the reply is no error of the run.
            let _ = req.send_copy(TriggerReplyWire::new(&reply(&label)));
        }
        Ok(())
    }
}

impl CoordinatorPorts for CoordinatorLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError> {
        let (server, requests, labels) = (&self.server, &mut self.requests, &mut self.labels);
        let r = self.state.next(self.bus.waiting(), false, |view| {
            while let Some(req) = server
                .receive()
                .map_err(|e| BusError::ice("receive trigger", e))?
            {
                labels.push(req.payload().get().label().to_owned());
                requests.push(req);
            }
            Ok::<_, LinkError>(f(view, labels))
        })??;
        self.state.attached(&self.bus, || Ok(()))?;
        Ok(r)
    }

    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError> {
        unless_stopping(self.bus.waiting())?;
        for r in records {
            self.events
                .send_copy(EventWire::new(&EventFrame::of(r)))
                .map_err(|e| BusError::ice("send event", e))?;
        }
        if records.is_empty() {
            return Ok(());
        }
        notify(
            self.bus.waiting(),
            &self.events_ready,
            "notify events.ready",
        )
    }

    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError> {
        unless_stopping(self.bus.waiting())?;
        self.mode
            .send_copy(ModeWire::new(mode))
            .map_err(|e| BusError::ice("send mode", e))?;
        notify(self.bus.waiting(), &self.mode_ready, "notify mode.ready")
    }

    fn reply(
        &mut self,
        mut reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError> {
        for (i, req) in self.requests.drain(..).enumerate() {
            // A client that left before the reply is no error of the run.
            let _ = req.send_copy(TriggerReplyWire::new(&reply(i, &self.labels)));
        }
        self.labels.clear();
        Ok(())
    }
}

/// An observer's ports on iceoryx2: the recorder's. It reads the plant's `record` (State(k)
/// with every Control(k − 1), one sample a tick, in a buffer deep enough that a recorder held
/// or stopped for seconds loses nothing, and that it may read in batches) and the automaton's
/// `events`. It looks for records every [`RECORD_LOOK`], sleeping between, rather than being
/// woken by each state: woken with the agents by every State(k), it took a CPU from them at the
/// moment they answer (the loop 1.27 × slower with a recorder, `--live` alone as much as
/// `--out`: BENCHMARKS.md, "Recording overhead").
pub struct ObserverLink {
    records: RecordSubscriber,
    events: EventsSubscriber,
    /// The events taken off `events` at every look, so that the coordinator never waits for a
    /// recorder whose records lag (lockstep: up to the record buffer behind); handed on by
    /// [`ObserverPorts::drain`].
    early: Vec<EventFrame>,
    /// The last record's positions, contiguous (the state the observer is shown).
    x: Vec<Vec3>,
    /// The last record's controls, for [`ObserverPorts::drain`].
    controls: Vec<Control>,
    /// Whether this process said it took State(0) ([`Bus::attached`]).
    said: bool,
    bus: Bus,
}

impl ObserverLink {
    /// Opens an observer's ports on `bus` and announces it.
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        let n = bus.limits().agents;
        let link = Self {
            records: bus.record_subscriber()?,
            events: bus.events_subscriber()?,
            early: Vec::new(),
            x: Vec::with_capacity(n),
            controls: Vec::with_capacity(n),
            said: false,
            bus,
        };
        link.bus.announce()?;
        Ok(link)
    }
}

impl ObserverPorts for ObserverLink {
    /// The first state also joins the events' subscriber to its publisher (up once the plant
    /// published), before it says it is attached.
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let (records, w) = (&self.records, self.bus.waiting());
        let received = |e| LinkError::from(BusError::ice("receive record", e));
        let (events, early) = (&self.events, &mut self.early);
        let sample = napping(w, RECORD_LOOK, "state", || {
            drain(&mut Vec::new(), events, |_| {}, |e| early.push(*e))?;
            records.receive().map_err(received)
        })?;
        let header = *sample.user_header().get();
        unpack(sample.payload(), &mut self.x, &mut self.controls);
        drop(sample);
        if !self.said {
            let joined = |e| BusError::ice("join the publishers", e);
            self.events.has_samples().map_err(joined)?;
            self.bus.attached()?;
            self.said = true;
        }
        Ok(f((&header, &self.x)))
    }

    fn drain(
        &mut self,
        control: impl FnMut(&Control),
        mut event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        self.early.drain(..).for_each(|e| event(&e));
        drain(&mut self.controls, &self.events, control, event)
    }
}

/// How long the recorder sleeps between looks at `record` when nothing is there: at 80 000
/// ticks a second, 40 ticks a look, well within the buffer ([`Limits::record_buffer`]).
pub const RECORD_LOOK: Duration = Duration::from_micros(500);

/// Waits as `w` does (its timeout, its stop flag, its beats), but by looking with `poll` every
/// `look` and sleeping between, whatever `w`'s strategy: for a reader off the tick's path,
/// which must neither be woken by every sample nor spin beside the processes on it.
pub(crate) fn napping<T>(
    w: &Waiting,
    look: Duration,
    what: &'static str,
    poll: impl FnMut() -> Result<Option<T>, LinkError>,
) -> Result<T, LinkError> {
    let sleeping = Waiting {
        strategy: hmas_runtime::wait::WaitStrategy::Block,
        ..w.clone()
    };
    sleeping.until(w.timeout, what, poll, |_| {
        std::thread::sleep(look);
        Ok(())
    })
}

/// A record's positions into `x` and the controls it carries into `controls` (what an
/// observer is shown of a tick).
pub(crate) fn unpack(records: &[AgentRecord], x: &mut Vec<Vec3>, controls: &mut Vec<Control>) {
    x.clear();
    controls.clear();
    for r in records {
        x.push(r.x.position());
        let c = r.control.get();
        if c.agent != NO_CONTROL {
            controls.push(*c);
        }
    }
}

/// Hands an observer's `controls` of the last record to `control` and every event that came
/// on `events` to `event`.
pub(crate) fn drain(
    controls: &mut Vec<Control>,
    events: &EventsSubscriber,
    mut control: impl FnMut(&Control),
    mut event: impl FnMut(&EventFrame),
) -> Result<(), LinkError> {
    controls.drain(..).for_each(|c| control(&c));
    let received = |e| BusError::ice("receive", e);
    while let Some(e) = events.receive().map_err(received)? {
        event(e.payload().get());
    }
    Ok(())
}

/// Raises the event `label` in the run `bus` belongs to, as a client (what `hmas event` does):
/// waits for a client slot of the `trigger` service (other clients may hold every one), for
/// the coordinator to be up, asks, and waits for its answer, all within `timeout`. Every
/// outcome is an answer or an error that says what it waited for.
pub fn raise(bus: &Bus, label: &str, timeout: Duration) -> Result<TriggerReply, LinkError> {
    let start = std::time::Instant::now();
    let late = |what| LinkError::Timeout {
        after: timeout,
        what,
    };
    // A one-off request from the command line: a short sleep between looks is plenty.
    let look = || std::thread::sleep(Duration::from_millis(1));
    let client = loop {
        match bus.trigger_client() {
            Ok(c) => break c,
            Err(BusError::Full { what, limit }) if start.elapsed() > timeout => {
                let waited = timeout;
                return Err(BusError::NoSlot {
                    what,
                    limit,
                    waited,
                }
                .into());
            }
            Err(BusError::Full { .. }) => look(),
            Err(e) => return Err(e.into()),
        }
    };
    // A run just started may not have its coordinator up yet.
    while bus.trigger_servers()? == 0 {
        if start.elapsed() > timeout {
            return Err(late("the coordinator to come up"));
        }
        look();
    }
    let request = TriggerRequestWire::new(&TriggerRequest::new(label));
    let pending = client
        .send_copy(request)
        .map_err(|e| BusError::ice("send trigger", e))?;
    loop {
        if let Some(r) = pending
            .receive()
            .map_err(|e| BusError::ice("receive the reply", e))?
        {
            return Ok(*r.payload().get());
        }
        if start.elapsed() > timeout {
            return Err(late("the coordinator's reply (is the run stalled?)"));
        }
        look();
    }
}

/// A `trigger` request sent, its reply not yet read.
type Pending = iceoryx2::pending_response::PendingResponse<
    Service,
    TriggerRequestWire,
    (),
    TriggerReplyWire,
    (),
>;

/// A client of the coordinator that does not wait for its answers, and reads what the
/// automaton did: a request goes out at once ([`Client::raise`]; the coordinator takes it with
/// the next state it reads, so a request sent before State(k) is decided on tick k), and every
/// event comes in on `events` ([`Client::events`]). What `hmas replay rerun --role coordinator`
/// plays beside the plant; [`raise`] is the one-off request that waits for its reply.
pub struct Client {
    client: crate::services::TriggerClient,
    pending: Vec<Pending>,
    events: EventsSubscriber,
    _bus: Bus,
}

impl Client {
    /// Opens the client's ports on `bus`.
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        Ok(Self {
            client: bus.trigger_client()?,
            pending: Vec::new(),
            events: bus.events_subscriber()?,
            _bus: bus,
        })
    }

    /// Sends a request for the event `label` (the replies that came meanwhile are read and
    /// dropped: what the automaton did is on `events`).
    pub fn raise(&mut self, label: &str) -> Result<(), LinkError> {
        let mut open = Vec::with_capacity(self.pending.len());
        for p in self.pending.drain(..) {
            let replied = p
                .receive()
                .map_err(|e| BusError::ice("receive the reply", e))?
                .is_some();
            if !replied {
                open.push(p);
            }
        }
        self.pending = open;
        let request = TriggerRequestWire::new(&TriggerRequest::new(label));
        let pending = self
            .client
            .send_copy(request)
            .map_err(|e| BusError::ice("send trigger", e))?;
        self.pending.push(pending);
        Ok(())
    }

    /// Hands every event that came to `event`.
    pub fn events(&mut self, mut event: impl FnMut(&EventFrame)) -> Result<(), LinkError> {
        while let Some(e) = self
            .events
            .receive()
            .map_err(|e| BusError::ice("receive event", e))?
        {
            event(e.payload().get());
        }
        Ok(())
    }
}

/// Reports on `events` that never wait for a reader: the supervisor's, which may be holding
/// the run for a stalled recorder (a full buffer drops the report rather than stall it).
pub struct Reports {
    publisher: EventsPublisher,
    _bus: Bus,
}

impl Reports {
    /// Opens the reporting port on `bus`.
    pub fn open(bus: Bus) -> Result<Self, BusError> {
        Ok(Self {
            publisher: bus.fault_publisher()?,
            _bus: bus,
        })
    }

    /// Publishes `e`; whether a reader took it is not waited for.
    pub fn report(&self, e: &EventFrame) {
        let _ = self.publisher.send_copy(EventWire::new(e));
    }
}

/// iceoryx2 as the link of a run's processes: each opens its role's ports as a node of its
/// own, named after the role (`plant`, `agent-3`, `recorder`, …).
pub struct Processes<'r> {
    /// The run joined.
    pub run: &'r hmas_plumbing::Run,
    /// The services' limits (from the mode and N).
    pub limits: crate::services::Limits,
    /// How every port waits.
    pub waiting: Waiting,
}

impl Processes<'_> {
    /// The bus of node `name`.
    fn bus(&self, name: &str) -> Result<Bus, BusError> {
        Bus::new(self.run, name, self.limits.clone(), self.waiting.clone())
    }
}

impl hmas_runtime::ports::ProcessLink for Processes<'_> {
    type Agent = AgentLink;
    type Plant = PlantLink;
    type Coordinator = CoordinatorLink;
    type Observer = ObserverLink;

    fn agents(self, agents: Range<usize>) -> Result<AgentLink, LinkError> {
        let bus = self.bus(&hmas_runtime::agent::host_name(&agents))?;
        Ok(AgentLink::open(bus, agents.len())?)
    }

    fn plant(self) -> Result<PlantLink, LinkError> {
        Ok(PlantLink::open(self.bus("plant")?)?)
    }

    fn coordinator(self) -> Result<CoordinatorLink, LinkError> {
        Ok(CoordinatorLink::open(self.bus("coordinator")?)?)
    }

    fn observer(self) -> Result<ObserverLink, LinkError> {
        Ok(ObserverLink::open(self.bus("recorder")?)?)
    }
}
