//! zenoh as a link: the runtime's port traits ([`hmas_runtime::ports`]) as zenoh publishers and
//! subscribers, so that the roles of a run can be processes on other hosts — the fourth link,
//! beside iceoryx2 (`hmas-iceoryx2`), threads over channels and Unix sockets (`hmas-uds`), and held
//! to the same conformance test (`tests/tests/links.rs`).
//!
//! # Keys
//!
//! Every key starts with `hmas/<run>/`, so that two runs on one zenoh network never see each
//! other. The messages travel in the protocol's own layouts ([`hmas_runtime::msg`], the bytes
//! of the `Pod` types, little-endian on the hosts hmas runs on), so nothing is rounded and a
//! lockstep run stays bit for bit the simulator's.
//!
//! | key | payload | from → to |
//! | --- | --- | --- |
//! | `state` | [`StateHeader`] and N × [`Vec3`] | the plant → every role |
//! | `control/<process>` | the host's [`Control`]s of one tick | an agent host → the plant, the observers |
//! | `mode` | [`Mode`] | the coordinator → the plant |
//! | `event` | one [`EventFrame`] | the coordinator → the observers |
//! | `ready/<process>` | a liveliness token | every role but the plant, once its ports are up |
//! | `main` | a liveliness token | the plant, while its ports are open |
//!
//! # A peer that disappears
//!
//! A token disappears when its session closes: at once when its process ends (the TCP
//! connection closes), after the lease ([`LEASE`]) when its host stops answering. The
//! plant's wait for controls fails when a `ready` token has gone, and a wait for a state when
//! `main` has, naming who left: a dead host is a fault rather than a wait without end. The
//! error comes only once nothing is left to read and [`GONE_GRACE`] has passed, since a
//! process that ends at the horizon closes right after its last message. A bridge's plant side
//! may hold for a host instead ([`Bridged::Plant`]'s `hold`): it says so, waits for the
//! host's token to come back, and then publishes the last state to it again, since zenoh keeps
//! nothing for a late subscriber; agents hold no state between ticks, so the host rejoins
//! there and a lockstep run loses nothing.
//!
//! Publishers block when a subscriber's queue is full (`CongestionControl::Block`, reliable),
//! lockstep's back-pressure as over the other links. Only the `state` queue is bounded
//! ([`STATE_QUEUE`]): a full queue stalls the session's receiving thread, and with it every
//! key behind it on the connection. Were the controls' queue bounded too, a recorder waiting
//! for tick k's controls behind a full state queue would wait forever (seen at tick 15 230 of
//! paper-fig3); unbounded, they are always already in (they come before State(k + 1)), and
//! their number stays bounded by the state queue's depth times the agent hosts. The plant's start barrier
//! ([`PlantPorts::await_peers`]) waits for the `ready` tokens; a role declares its token after
//! its subscribers, on the same session, so the plant's first state reaches it.
//!
//! # Left out
//!
//! Event requests from outside (`hmas event`) do not travel over this link, as over the Unix
//! sockets: the coordinator's ports hand it no labels.

use core::ops::Range;
use core::time::Duration;
use crossbeam::channel;
use hmas_model::automaton::EventRecord;
use hmas_model::Vec3;
use hmas_runtime::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply};
use hmas_runtime::ports::ProcessLink;
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, ObserverPorts, PlantPorts, StateView};
use hmas_runtime::wait::Wait;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;

mod cut;
pub mod pingpong;
use std::cell::Cell;
use std::sync::{Arc, Mutex};
use std::time::Instant;
use zenoh::liveliness::LivelinessToken;
use zenoh::pubsub::{Publisher, Subscriber};
use zenoh::qos::CongestionControl;
use zenoh::sample::{Sample, SampleKind};
use zenoh::{Session, Wait as _};

/// How many states a subscriber holds before the publisher waits: lockstep's back-pressure.
pub const STATE_QUEUE: usize = 256;

/// How long a zenoh link may go unanswered before its peer counts as gone, unless
/// [`Processes::lease`] says otherwise (zenoh's default is 10 s); keep-alives go four times
/// within it.
pub const LEASE: Duration = Duration::from_secs(2);

/// How long after a peer's token went a wait still waits for what it sent before it.
pub const GONE_GRACE: Duration = Duration::from_millis(250);

/// Where a process's zenoh session listens and whom it connects to: zenoh endpoints such as
/// `tcp/10.77.0.1:7447`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Endpoints {
    /// Endpoints to listen on.
    pub listen: Vec<String>,
    /// Endpoints to connect to.
    pub connect: Vec<String>,
}

/// One process of a run over zenoh: what it needs to open its role's ports.
#[derive(Clone, Debug)]
pub struct Processes {
    /// Its session's endpoints.
    pub endpoints: Endpoints,
    /// The run id: every key starts with `hmas/<run>/`.
    pub run: String,
    /// The process's name in the run (`plant`, `agents-0-3`): its control key and its token.
    pub name: String,
    /// How its ports wait.
    pub waiting: Waiting,
    /// The side of a bridge between hosts, if it is one: states then go per host, cut to
    /// what each host's agents can reach ([`cut`]).
    pub bridged: Option<Bridged>,
    /// How long its links may go unanswered before a peer counts as gone ([`LEASE`] in a
    /// run; longer where many sessions share one process on a loaded machine, as in tests).
    pub lease: Duration,
}

/// How a bridge's plant side says that it holds for a host that left the run, and that the
/// host is back: the action (`hold`, `resume`), the last tick handed on, and the sentence.
pub type Note = fn(action: &str, tick: u64, what: &str);

/// The zenoh side of a bridge of a run spanning machines.
#[derive(Clone, Debug)]
pub enum Bridged {
    /// The plant's side (the first host's bridge): each host's state on `state/<name>`, cut
    /// to the positions within `range_sq` of its agents (all of them with no range).
    Plant {
        /// Each host's process name and agents.
        hosts: Vec<(String, Range<usize>)>,
        /// The scenario's communication range, squared.
        range_sq: Option<f64>,
        /// What a host that left the run meets: `None`, the wait for controls fails, naming
        /// it (`--on-fault stop`); a note, the wait goes on until the host is back, saying
        /// each hold and resume with the note (`--on-fault hold`).
        hold: Option<Note>,
    },
    /// An agent host's side (another host's bridge): reads `state/<its name>`.
    Host,
}

/// A zenoh error as a link error.
fn transport(e: zenoh::Error) -> LinkError {
    LinkError::Transport(e)
}

impl Processes {
    /// The key `hmas/<run>/<what>`.
    fn key(&self, what: &str) -> String {
        format!("hmas/{}/{what}", self.run)
    }

    /// Opens a session on the endpoints, scouting off: it meets only whom it is told. One that
    /// listens (the plant) is a router, the others its clients: a zenoh peer forwards nothing
    /// between two others, and the observers must see the agents' controls.
    pub fn session(&self) -> Result<Session, LinkError> {
        let list = |v: &[String]| {
            let quoted: Vec<String> = v.iter().map(|e| format!("\"{e}\"")).collect();
            format!("[{}]", quoted.join(","))
        };
        let mode = match self.endpoints.listen.is_empty() {
            true => "\"client\"",
            false => "\"router\"",
        };
        let mut c = zenoh::Config::default();
        for (key, value) in [
            ("mode", mode.to_owned()),
            ("listen/endpoints", list(&self.endpoints.listen)),
            ("connect/endpoints", list(&self.endpoints.connect)),
            ("scouting/multicast/enabled", "false".to_owned()),
            ("scouting/gossip/enabled", "false".to_owned()),
            (
                "transport/link/tx/lease",
                self.lease.as_millis().to_string(),
            ),
            // A client waits for its router (started elsewhere, maybe later) as long as any
            // wait of the run, trying again every 50 ms to 1 s.
            (
                "connect/timeout_ms",
                self.waiting.timeout.as_millis().to_string(),
            ),
            (
                "connect/retry",
                "{period_init_ms: 50, period_max_ms: 1000, period_increase_factor: 2}".to_owned(),
            ),
        ] {
            c.insert_json5(key, &value)
                .map_err(|e| LinkError::Transport(format!("zenoh config {key}: {e}").into()))?;
        }
        zenoh::open(c).wait().map_err(transport)
    }

    /// A publisher of `what` that waits for room.
    fn publisher(&self, s: &Session, what: &str) -> Result<Publisher<'static>, LinkError> {
        s.declare_publisher(self.key(what))
            .congestion_control(CongestionControl::Block)
            .express(true)
            .wait()
            .map_err(transport)
    }

    /// A subscriber of `what`, its queue bounded to `bound` samples (`None`: unbounded).
    fn subscriber(
        &self,
        s: &Session,
        what: &str,
        bound: Option<usize>,
    ) -> Result<Reader, LinkError> {
        let (tx, rx) = bound.map_or_else(channel::unbounded, channel::bounded);
        let sub = s
            .declare_subscriber(self.key(what))
            .callback(move |sample| {
                // The receiver is gone only once the ports are dropped.
                let _ = tx.send(sample);
            })
            .wait()
            .map_err(transport)?;
        Ok(Reader {
            queue: Queue {
                _sub: sub,
                rx,
                pending: Cell::new(None),
            },
            inbox: Vec::new(),
        })
    }

    /// Says this process's ports are up: its `ready` token, for the plant's barrier.
    fn ready(&self, s: &Session) -> Result<LivelinessToken, LinkError> {
        let key = self.key(&format!("ready/{}", self.name));
        s.liveliness().declare_token(key).wait().map_err(transport)
    }

    /// Notes which of the tokens `what` (`main`, `ready/*`) disappear, and come back.
    fn lost(&self, s: &Session, what: &str) -> Result<Lost, LinkError> {
        let absent = Arc::new(Mutex::new(Absent::default()));
        let seen = Arc::clone(&absent);
        let sub = s
            .liveliness()
            .declare_subscriber(self.key(what))
            .callback(move |sample| {
                let name = sample.key_expr().as_str().rsplit('/').next().unwrap_or("?");
                let mut a = seen.lock().unwrap_or_else(|p| p.into_inner());
                a.saw(name, sample.kind());
            })
            .wait()
            .map_err(transport)?;
        Ok(Lost {
            absent,
            lease: self.lease,
            _sub: sub,
        })
    }
}

/// The tokens a process depends on that disappeared, and those of them that came back.
#[derive(Default)]
struct Absent {
    /// Who left, since when, and whether it is held for (said).
    gone: Vec<(String, Instant, bool)>,
    /// Who, held for, came back, and after how long.
    back: Vec<(String, Duration)>,
}

impl Absent {
    /// Notes token `name` put or deleted.
    fn saw(&mut self, name: &str, kind: SampleKind) {
        let at = self.gone.iter().position(|(n, ..)| n == name);
        match (kind, at) {
            (SampleKind::Delete, None) => self.gone.push((name.to_owned(), Instant::now(), false)),
            (SampleKind::Put, Some(i)) => {
                let (name, since, held) = self.gone.remove(i);
                if held {
                    self.back.push((name, since.elapsed()));
                }
            }
            _ => {}
        }
    }
}

/// What became of the tokens a process depends on.
struct Lost {
    absent: Arc<Mutex<Absent>>,
    /// The session's lease, for the message.
    lease: Duration,
    _sub: Subscriber<()>,
}

impl Lost {
    /// Who left the run for good: once a token has been gone for [`GONE_GRACE`] and `queue`
    /// holds nothing, an error, or with `hold` (its note, and the last tick handed on) a
    /// hold said. With `hold`, those back after a hold, each said.
    fn check(&self, queue: &Queue, hold: Option<(Note, u64)>) -> Result<Vec<String>, LinkError> {
        let mut a = self.absent.lock().unwrap_or_else(|p| p.into_inner());
        for (name, since, held) in &mut a.gone {
            if *held || since.elapsed() <= GONE_GRACE || !queue.is_empty() {
                continue;
            }
            let left = format!(
                "{} left the run (its zenoh session closed, or its host did not answer for \
                 {} ms)",
                who(name),
                self.lease.as_millis()
            );
            let Some((note, tick)) = hold else {
                return Err(LinkError::PeerGone {
                    what: "the run",
                    who: Some(left),
                });
            };
            note(
                "hold",
                tick,
                &format!("{left}; holding the run for it (--on-fault hold)"),
            );
            *held = true;
        }
        let back = a.back.drain(..);
        Ok(back
            .map(|(name, after)| {
                if let Some((note, tick)) = hold {
                    let what = format!(
                        "{} is back in the run after {:.1} s; the state of tick {tick} went to \
                         it again and the run goes on",
                        who(&name),
                        after.as_secs_f64()
                    );
                    note("resume", tick, &what);
                }
                name
            })
            .collect())
    }
}

/// A process's name in words: a bridge's `host-b` is host b, `main` the plant's side.
fn who(name: &str) -> String {
    match (name, name.strip_prefix("host-")) {
        ("main", _) => "the plant's side of the run".to_owned(),
        (_, Some(h)) => format!("host {h}"),
        (_, None) => name.to_owned(),
    }
}

/// A subscriber's queue, and the sample a blocking wait took off it for the next poll.
struct Queue {
    _sub: Subscriber<()>,
    rx: channel::Receiver<Sample>,
    pending: Cell<Option<Sample>>,
}

impl Queue {
    /// Whether nothing is waiting to be read.
    fn is_empty(&self) -> bool {
        let pending = self.pending.take();
        let empty = pending.is_none() && self.rx.is_empty();
        self.pending.set(pending);
        empty
    }

    /// The next sample that came, if one did.
    fn try_next(&self) -> Result<Option<Sample>, LinkError> {
        match self.pending.take() {
            Some(s) => Ok(Some(s)),
            None => match self.rx.try_recv() {
                Ok(s) => Ok(Some(s)),
                Err(channel::TryRecvError::Empty) => Ok(None),
                Err(channel::TryRecvError::Disconnected) => Err(gone()),
            },
        }
    }

    /// Sleeps until a sample comes (kept for the next poll), at most `d` and at most
    /// the stop slice (`d` is a wait's [`slice`](hmas_runtime::wait::slice)): between two
    /// sleeps the wait beats, looks at the stop flag and at who left.
    fn block(&self, d: Duration) -> Result<(), LinkError> {
        match self.rx.recv_timeout(d) {
            Ok(s) => self.pending.set(Some(s)),
            Err(channel::RecvTimeoutError::Timeout) => {}
            Err(channel::RecvTimeoutError::Disconnected) => return Err(gone()),
        }
        Ok(())
    }
}

/// A subscriber read with a wait strategy, each payload copied to an 8-aligned inbox so that
/// it is read in place as the protocol's types (the inbox grows to the largest payload once).
struct Reader {
    queue: Queue,
    inbox: Vec<u64>,
}

impl Reader {
    /// Waits with `w` (at most `timeout`, for `what`) until `take` makes something of a sample;
    /// `gone` looks at who left between polls (an error ends the wait).
    fn wait<T>(
        &mut self,
        w: &Waiting,
        (timeout, what): (Duration, &'static str),
        mut gone: impl FnMut(&Queue) -> Result<(), LinkError>,
        mut take: impl FnMut(&[u8]) -> Result<Option<T>, LinkError>,
    ) -> Result<T, LinkError> {
        let Self { queue, inbox } = self;
        w.strategy.wait_for(
            timeout,
            what,
            Wait {
                poll: || {
                    while let Some(s) = queue.try_next()? {
                        if let Some(v) = take(aligned(inbox, &s))? {
                            return Ok(Some(v));
                        }
                    }
                    Ok(None)
                },
                check: || {
                    w.check()?;
                    gone(queue)
                },
                block: |d| queue.block(hmas_runtime::wait::slice(d)),
            },
        )
    }

    /// Hands every payload that came to `each`.
    fn drain(&mut self, mut each: impl FnMut(&[u8])) -> Result<(), LinkError> {
        while let Some(s) = self.queue.try_next()? {
            each(aligned(&mut self.inbox, &s));
        }
        Ok(())
    }

    /// The first `len` bytes of the inbox: the last payload read, of that length.
    fn last(&self, len: usize) -> &[u8] {
        &bytemuck::cast_slice(&self.inbox)[..len]
    }
}

/// `s`'s payload in `inbox`, 8-aligned.
fn aligned<'a>(inbox: &'a mut Vec<u64>, s: &Sample) -> &'a [u8] {
    let bytes = s.payload().to_bytes();
    inbox.resize(bytes.len().div_ceil(8), 0);
    let buf = bytemuck::cast_slice_mut::<u64, u8>(inbox);
    buf[..bytes.len()].copy_from_slice(&bytes);
    &buf[..bytes.len()]
}

/// A state payload as the protocol's types, if it is one.
fn state(b: &[u8]) -> Option<StateView<'_>> {
    let split = size_of::<StateHeader>();
    let header = bytemuck::try_from_bytes(b.get(..split)?).ok()?;
    let x = bytemuck::try_cast_slice(&b[split..]).ok()?;
    Some((header, x))
}

/// The session dropped a subscriber's sender: it is closing.
fn gone() -> LinkError {
    LinkError::Transport("the zenoh session closed".into())
}

/// A payload that is not what its key carries.
fn garbled(what: &'static str, len: usize) -> LinkError {
    LinkError::Transport(format!("a {what} payload of {len} bytes does not hold one").into())
}

/// Waits for the next state on `r` (with `newest`, the newest that came) and hands it to `f`.
fn next_state<R>(
    (r, lost): (&mut Reader, &Lost),
    w: &Waiting,
    newest: bool,
    f: impl FnOnce(StateView) -> R,
) -> Result<R, LinkError> {
    let bytes = next_payload((r, lost), w, newest)?;
    let view = state(bytes).ok_or_else(|| garbled("state", bytes.len()))?;
    Ok(f(view))
}

/// Waits for the next state's payload on `r` (with `newest`, the newest that came).
fn next_payload<'r>(
    (r, lost): (&'r mut Reader, &Lost),
    w: &Waiting,
    newest: bool,
) -> Result<&'r [u8], LinkError> {
    let gone = |q: &Queue| lost.check(q, None).map(drop);
    let mut len = r.wait(w, (w.timeout, "state"), gone, |b| Ok(Some(b.len())))?;
    if newest {
        r.drain(|b| len = b.len())?;
    }
    Ok(r.last(len))
}

/// A host of agents' ports over zenoh.
pub struct AgentLink {
    state: Reader,
    /// A bridge's host side: the positions of the last cut state, read back.
    uncut: Option<Vec<Vec3>>,
    control: Publisher<'static>,
    waiting: Waiting,
    plant: Lost,
    _ready: LivelinessToken,
    _session: Session,
}

impl AgentPorts for AgentLink {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let Some(x) = &mut self.uncut else {
            return next_state((&mut self.state, &self.plant), &self.waiting, newest, f);
        };
        let bytes = next_payload((&mut self.state, &self.plant), &self.waiting, newest)?;
        let header = cut::uncut(bytes, x).ok_or_else(|| garbled("state", bytes.len()))?;
        Ok(f((header, x)))
    }

    fn controls(&mut self, c: &[Control]) -> Result<(), LinkError> {
        self.waiting.check()?;
        let bytes: &[u8] = bytemuck::cast_slice(c);
        self.control.put(bytes.to_vec()).wait().map_err(transport)
    }

    fn set_timeout(&mut self, timeout: Duration) {
        self.waiting.timeout = timeout;
    }
}

/// A host of a bridge's plant side: its process name and its agents.
type Host = (String, Range<usize>);

/// The plant's ports over zenoh.
pub struct PlantLink {
    /// Where states go: `state`, whole; or a bridge's plant side, each host's
    /// `state/<host>` with its agents, cut to their reach within `range_sq`.
    states: Vec<(Publisher<'static>, Option<Host>)>,
    range_sq: Option<f64>,
    /// A state payload, made anew for each publisher.
    payload: Vec<u8>,
    /// The last state published: a host back in the run gets it again.
    last: (StateHeader, Vec<Vec3>),
    /// What a host that left meets ([`Bridged::Plant`]).
    hold: Option<Note>,
    controls: Reader,
    modes: Reader,
    lost: Lost,
    processes: Processes,
    _main: LivelinessToken,
    session: Session,
}

impl PlantPorts for PlantLink {
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError> {
        let w = &self.processes.waiting;
        let key = self.processes.key("ready/*");
        let start = Instant::now();
        loop {
            w.check()?;
            let replies = self
                .session
                .liveliness()
                .get(&key)
                .wait()
                .map_err(transport)?;
            let up = replies.iter().filter(|r| r.result().is_ok()).count();
            if up >= readers {
                return Ok(());
            }
            if start.elapsed() > w.timeout {
                return Err(LinkError::Startup(format!(
                    "{up} of {readers} other processes came up over zenoh within {:?}",
                    w.timeout
                )));
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError> {
        self.processes.waiting.check()?;
        for (p, host) in &self.states {
            let agents = host.as_ref().map(|(_, a)| a);
            send(p, (header, x), (agents, self.range_sq), &mut self.payload)?;
        }
        if self.hold.is_some() {
            self.last.0 = *header;
            self.last.1.clear();
            self.last.1.extend_from_slice(x);
        }
        Ok(())
    }

    fn controls(
        &mut self,
        bound: Duration,
        mut take: impl FnMut(Result<&Control, hmas_runtime::plant::Rejection>) -> bool,
    ) -> Result<(), LinkError> {
        let Self {
            states,
            range_sq,
            payload,
            last,
            hold,
            lost,
            processes,
            controls,
            ..
        } = self;
        let w = &processes.waiting;
        // A host back after a hold gets the last state again.
        let gone = |q: &Queue| {
            for name in lost.check(q, hold.map(|n| (n, last.0.tick)))? {
                for (p, host) in states
                    .iter()
                    .filter(|(_, h)| h.as_ref().is_some_and(|h| h.0 == name))
                {
                    let agents = host.as_ref().map(|(_, a)| a);
                    send(p, (&last.0, &last.1), (agents, *range_sq), payload)?;
                }
            }
            Ok(())
        };
        controls.wait(w, (bound, "controls"), gone, |b| {
            let cs: &[Control] =
                bytemuck::try_cast_slice(b).map_err(|_| garbled("control", b.len()))?;
            let mut complete = false;
            for c in cs {
                complete = take(Ok(c));
            }
            Ok(complete.then_some(()))
        })
    }

    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError> {
        let w = &self.processes.waiting;
        self.modes.wait(
            w,
            (w.timeout, "mode"),
            |_| Ok(()),
            |b| {
                let m: &Mode = bytemuck::try_from_bytes(b).map_err(|_| garbled("mode", b.len()))?;
                Ok((m.effective_tick == effective_tick).then_some(*m))
            },
        )
    }
}

/// Publishes the state `(header, x)` on `p`: whole, or cut to `agents`' reach within
/// `range_sq` ([`cut`]), made in `payload`.
fn send(
    p: &Publisher<'static>,
    (header, x): (&StateHeader, &[Vec3]),
    (agents, range_sq): (Option<&Range<usize>>, Option<f64>),
    payload: &mut Vec<u8>,
) -> Result<(), LinkError> {
    match agents {
        Some(agents) => cut::cut(header, x, agents, range_sq, payload),
        None => {
            payload.clear();
            payload.extend_from_slice(bytemuck::bytes_of(header));
            payload.extend_from_slice(bytemuck::cast_slice(x));
        }
    }
    p.put(payload.clone()).wait().map_err(transport)
}

/// The coordinator's ports over zenoh.
pub struct CoordinatorLink {
    state: Reader,
    mode: Publisher<'static>,
    events: Publisher<'static>,
    waiting: Waiting,
    plant: Lost,
    _ready: LivelinessToken,
    _session: Session,
}

impl CoordinatorPorts for CoordinatorLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError> {
        next_state((&mut self.state, &self.plant), &self.waiting, false, |v| {
            f(v, &[])
        })
    }

    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError> {
        self.waiting.check()?;
        for r in records {
            let frame = EventFrame::of(r);
            let bytes = bytemuck::bytes_of(&frame).to_vec();
            self.events.put(bytes).wait().map_err(transport)?;
        }
        Ok(())
    }

    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError> {
        self.waiting.check()?;
        let bytes = bytemuck::bytes_of(mode).to_vec();
        self.mode.put(bytes).wait().map_err(transport)
    }

    fn reply(
        &mut self,
        _reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError> {
        Ok(())
    }
}

/// An observer's ports over zenoh.
pub struct ObserverLink {
    state: Reader,
    controls: Reader,
    events: Reader,
    waiting: Waiting,
    plant: Lost,
    _ready: LivelinessToken,
    _session: Session,
}

impl ObserverPorts for ObserverLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        next_state((&mut self.state, &self.plant), &self.waiting, false, f)
    }

    fn drain(
        &mut self,
        mut control: impl FnMut(&Control),
        mut event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        let mut bad = None;
        self.controls
            .drain(|b| match bytemuck::try_cast_slice::<u8, Control>(b) {
                Ok(cs) => cs.iter().for_each(&mut control),
                Err(_) => bad = Some(garbled("control", b.len())),
            })?;
        self.events
            .drain(|b| match bytemuck::try_from_bytes::<EventFrame>(b) {
                Ok(e) => event(e),
                Err(_) => bad = Some(garbled("event", b.len())),
            })?;
        bad.map_or(Ok(()), Err)
    }
}

impl ProcessLink for Processes {
    type Agent = AgentLink;
    type Plant = PlantLink;
    type Coordinator = CoordinatorLink;
    type Observer = ObserverLink;

    fn agents(self, _agents: Range<usize>) -> Result<AgentLink, LinkError> {
        let session = self.session()?;
        let cut = matches!(self.bridged, Some(Bridged::Host));
        let key = match cut {
            true => format!("state/{}", self.name),
            false => "state".to_owned(),
        };
        Ok(AgentLink {
            state: self.subscriber(&session, &key, Some(STATE_QUEUE))?,
            uncut: cut.then(Vec::new),
            control: self.publisher(&session, &format!("control/{}", self.name))?,
            plant: self.lost(&session, "main")?,
            _ready: self.ready(&session)?,
            waiting: self.waiting,
            _session: session,
        })
    }

    fn plant(self) -> Result<PlantLink, LinkError> {
        let session = self.session()?;
        let (states, range_sq, hold) = match &self.bridged {
            Some(Bridged::Plant {
                hosts,
                range_sq,
                hold,
            }) => {
                let each = hosts.iter().map(|host| {
                    let p = self.publisher(&session, &format!("state/{}", host.0))?;
                    Ok((p, Some(host.clone())))
                });
                (each.collect::<Result<_, LinkError>>()?, *range_sq, *hold)
            }
            _ => (vec![(self.publisher(&session, "state")?, None)], None, None),
        };
        Ok(PlantLink {
            states,
            range_sq,
            payload: Vec::new(),
            last: (bytemuck::Zeroable::zeroed(), Vec::new()),
            hold,
            controls: self.subscriber(&session, "control/*", None)?,
            modes: self.subscriber(&session, "mode", None)?,
            lost: self.lost(&session, "ready/*")?,
            _main: session
                .liveliness()
                .declare_token(self.key("main"))
                .wait()
                .map_err(transport)?,
            processes: self,
            session,
        })
    }

    fn coordinator(self) -> Result<CoordinatorLink, LinkError> {
        let session = self.session()?;
        Ok(CoordinatorLink {
            state: self.subscriber(&session, "state", Some(STATE_QUEUE))?,
            mode: self.publisher(&session, "mode")?,
            events: self.publisher(&session, "event")?,
            plant: self.lost(&session, "main")?,
            _ready: self.ready(&session)?,
            waiting: self.waiting,
            _session: session,
        })
    }

    fn observer(self) -> Result<ObserverLink, LinkError> {
        let session = self.session()?;
        Ok(ObserverLink {
            state: self.subscriber(&session, "state", Some(STATE_QUEUE))?,
            controls: self.subscriber(&session, "control/*", None)?,
            events: self.subscriber(&session, "event", None)?,
            plant: self.lost(&session, "main")?,
            _ready: self.ready(&session)?,
            waiting: self.waiting,
            _session: session,
        })
    }
}
