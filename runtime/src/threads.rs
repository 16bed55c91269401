//! Threads as a link: every role a thread of one process, the messages over crossbeam
//! channels. It runs the very loops the processes run, so it is the in-process reference of
//! the protocol (the conformance test holds every link to it and to `Simulation`) and the
//! baseline a transport is measured against. States are shared (`Arc`), the rest is copied;
//! a full channel makes the sender wait, as lockstep's back-pressure does; a stop flag shared
//! by all the ports interrupts every wait.

use crate::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply, TriggerRequest};
use crate::ports::{AgentPorts, CoordinatorPorts, LinkError, ObserverPorts, PlantPorts, StateView};
use core::time::Duration;
use crossbeam::channel::{bounded, Receiver, RecvTimeoutError, Sender};
use hmas_model::automaton::EventRecord;
use hmas_model::Vec3;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Messages a channel holds before its sender waits.
const CAPACITY: usize = 64;
/// States a reader's channel holds before the plant waits: at most this many ticks ahead of
/// its slowest reader, as over iceoryx2 (the recorder's assembly keeps 16 ticks of controls).
const STATE_CAPACITY: usize = 8;
/// How often a wait looks at the stop flag.
const SLICE: Duration = Duration::from_millis(10);

/// A channel of [`CAPACITY`].
fn channel<T>() -> (Sender<T>, Receiver<T>) {
    bounded(CAPACITY)
}

/// State(k), shared by its readers.
type State = Arc<(StateHeader, Vec<Vec3>)>;

/// What the ports of one link share: the stop flag and how many ports are up.
#[derive(Clone, Debug, Default)]
pub struct Shared {
    stop: Arc<AtomicBool>,
    up: Arc<AtomicUsize>,
}

impl Shared {
    /// Asks every wait of the link to end ([`LinkError::Interrupted`]).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    fn stopped(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}

/// Waits up to `timeout` for a message on `rx`, looking at the stop flag meanwhile.
fn recv<T>(
    shared: &Shared,
    rx: &Receiver<T>,
    timeout: Duration,
    what: &'static str,
) -> Result<T, LinkError> {
    let start = Instant::now();
    loop {
        if shared.stopped() {
            return Err(LinkError::Interrupted);
        }
        let left = timeout.saturating_sub(start.elapsed());
        if left.is_zero() {
            return Err(LinkError::Timeout {
                after: timeout,
                what,
            });
        }
        match rx.recv_timeout(left.min(SLICE)) {
            Ok(v) => return Ok(v),
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => return Err(LinkError::PeerGone { what }),
        }
    }
}

/// Sends `v` on `tx`, waiting while the channel is full; a reader that is gone is no error of
/// the sender (an observer may leave).
fn send<T>(shared: &Shared, tx: &Sender<T>, mut v: T) -> Result<(), LinkError> {
    loop {
        if shared.stopped() {
            return Err(LinkError::Interrupted);
        }
        match tx.send_timeout(v, SLICE) {
            Ok(()) => return Ok(()),
            Err(crossbeam::channel::SendTimeoutError::Timeout(back)) => v = back,
            Err(crossbeam::channel::SendTimeoutError::Disconnected(_)) => return Ok(()),
        }
    }
}

/// One reader's end of the state broadcast.
#[derive(Debug)]
struct StateIn {
    rx: Receiver<State>,
}

impl StateIn {
    fn next<R>(
        &self,
        shared: &Shared,
        timeout: Duration,
        newest: bool,
        f: impl FnOnce(StateView) -> R,
    ) -> Result<R, LinkError> {
        let mut s = recv(shared, &self.rx, timeout, "state")?;
        if newest {
            while let Ok(newer) = self.rx.try_recv() {
                s = newer;
            }
        }
        Ok(f((&s.0, &s.1)))
    }
}

/// Agent i's ports.
#[derive(Debug)]
pub struct AgentThread {
    state: StateIn,
    controls: Vec<Sender<Control>>,
    shared: Shared,
    timeout: Duration,
}

impl AgentPorts for AgentThread {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        self.state.next(&self.shared, self.timeout, newest, f)
    }

    fn control(&mut self, c: &Control) -> Result<(), LinkError> {
        for tx in &self.controls {
            send(&self.shared, tx, *c)?;
        }
        Ok(())
    }
}

/// The plant's ports.
#[derive(Debug)]
pub struct PlantThread {
    states: Vec<Sender<State>>,
    controls: Receiver<Control>,
    modes: Receiver<Mode>,
    shared: Shared,
    timeout: Duration,
}

impl PlantPorts for PlantThread {
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError> {
        let start = Instant::now();
        while self.shared.up.load(Ordering::Relaxed) < readers {
            if self.shared.stopped() {
                return Err(LinkError::Interrupted);
            }
            if start.elapsed() > self.timeout {
                return Err(LinkError::Startup(format!(
                    "after {:?}: {} of {readers} readers are up",
                    self.timeout,
                    self.shared.up.load(Ordering::Relaxed)
                )));
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        Ok(())
    }

    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError> {
        let s: State = Arc::new((*header, x.to_vec()));
        for tx in &self.states {
            send(&self.shared, tx, s.clone())?;
        }
        Ok(())
    }

    fn controls(
        &mut self,
        bound: Duration,
        mut take: impl FnMut(&Control) -> bool,
    ) -> Result<(), LinkError> {
        let start = Instant::now();
        loop {
            let left = bound.saturating_sub(start.elapsed());
            let c = recv(&self.shared, &self.controls, left, "controls")?;
            if take(&c) {
                // What else came is part of this tick too (a duplicate).
                while let Ok(c) = self.controls.try_recv() {
                    take(&c);
                }
                return Ok(());
            }
        }
    }

    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError> {
        loop {
            let m = recv(&self.shared, &self.modes, self.timeout, "mode")?;
            if m.effective_tick == effective_tick {
                return Ok(m);
            }
        }
    }
}

/// A request to raise an event, with where its reply goes.
type Request = (TriggerRequest, Sender<TriggerReply>);

/// The coordinator's ports.
#[derive(Debug)]
pub struct CoordinatorThread {
    state: StateIn,
    requests: Receiver<Request>,
    waiting: Vec<Sender<TriggerReply>>,
    labels: Vec<String>,
    modes: Sender<Mode>,
    events: Vec<Sender<EventFrame>>,
    shared: Shared,
    timeout: Duration,
}

impl CoordinatorPorts for CoordinatorThread {
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError> {
        let (requests, waiting, labels) = (&self.requests, &mut self.waiting, &mut self.labels);
        self.state.next(&self.shared, self.timeout, false, |view| {
            while let Ok((req, reply)) = requests.try_recv() {
                labels.push(req.label().to_owned());
                waiting.push(reply);
            }
            f(view, labels)
        })
    }

    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError> {
        for r in records {
            for tx in &self.events {
                send(&self.shared, tx, EventFrame::of(r))?;
            }
        }
        Ok(())
    }

    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError> {
        send(&self.shared, &self.modes, *mode)
    }

    fn reply(
        &mut self,
        mut reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError> {
        for (i, tx) in self.waiting.drain(..).enumerate() {
            let _ = tx.try_send(reply(i, &self.labels));
        }
        self.labels.clear();
        Ok(())
    }
}

/// An observer's ports.
#[derive(Debug)]
pub struct ObserverThread {
    state: StateIn,
    controls: Receiver<Control>,
    events: Receiver<EventFrame>,
    shared: Shared,
    timeout: Duration,
}

impl ObserverPorts for ObserverThread {
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        self.state.next(&self.shared, self.timeout, false, f)
    }

    fn drain(
        &mut self,
        mut control: impl FnMut(&Control),
        mut event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        while let Ok(c) = self.controls.try_recv() {
            control(&c);
        }
        while let Ok(e) = self.events.try_recv() {
            event(&e);
        }
        Ok(())
    }
}

/// A client's way to raise events (what `hmas event` is to a run).
#[derive(Clone, Debug)]
pub struct Trigger {
    tx: Sender<Request>,
}

impl Trigger {
    /// Asks for the event `label` and waits up to `timeout` for the coordinator's answer.
    pub fn raise(&self, label: &str, timeout: Duration) -> Result<TriggerReply, LinkError> {
        let (reply, answer) = bounded(1);
        self.tx
            .send((TriggerRequest::new(label), reply))
            .map_err(|_| LinkError::PeerGone { what: "trigger" })?;
        answer
            .recv_timeout(timeout)
            .map_err(|_| LinkError::Timeout {
                after: timeout,
                what: "the reply",
            })
    }
}

/// The ports of every role of one run over threads.
#[derive(Debug)]
pub struct Link {
    /// The plant's.
    pub plant: PlantThread,
    /// The coordinator's.
    pub coordinator: CoordinatorThread,
    /// Agent i's, at index i.
    pub agents: Vec<AgentThread>,
    /// The observers'.
    pub observers: Vec<ObserverThread>,
    /// Raises events.
    pub trigger: Trigger,
    /// The stop flag.
    pub shared: Shared,
}

impl Link {
    /// The ports of a run of `n` agents and `observers` observers; every wait gives up after
    /// `timeout`. Every reader counts as up at once (the plant's barrier is for `n + 1 +
    /// observers` of them).
    pub fn new(n: usize, observers: usize, timeout: Duration) -> Self {
        let shared = Shared::default();
        let readers = n + 1 + observers;
        let (state_tx, state_rx): (Vec<_>, Vec<_>) =
            (0..readers).map(|_| bounded(STATE_CAPACITY)).unzip();
        let mut state_rx = state_rx.into_iter().map(|rx| StateIn { rx });
        let (plant_controls_tx, plant_controls_rx) = channel();
        let (modes_tx, modes_rx) = channel();
        let (requests_tx, requests_rx) = channel();
        let observer_ends: Vec<_> = (0..observers).map(|_| (channel(), channel())).collect();
        let mut control_txs = vec![plant_controls_tx];
        control_txs.extend(observer_ends.iter().map(|((c, _), _)| c.clone()));
        let agents = (0..n)
            .map(|_| AgentThread {
                state: state_rx.next().expect("one state reader per agent"),
                controls: control_txs.clone(),
                shared: shared.clone(),
                timeout,
            })
            .collect();
        let coordinator = CoordinatorThread {
            state: state_rx.next().expect("a state reader for the coordinator"),
            requests: requests_rx,
            waiting: Vec::new(),
            labels: Vec::new(),
            modes: modes_tx,
            events: observer_ends.iter().map(|(_, (e, _))| e.clone()).collect(),
            shared: shared.clone(),
            timeout,
        };
        let observers = observer_ends
            .into_iter()
            .map(|((_, controls), (_, events))| ObserverThread {
                state: state_rx.next().expect("a state reader per observer"),
                controls,
                events,
                shared: shared.clone(),
                timeout,
            })
            .collect();
        shared.up.store(readers, Ordering::Relaxed);
        Link {
            plant: PlantThread {
                states: state_tx,
                controls: plant_controls_rx,
                modes: modes_rx,
                shared: shared.clone(),
                timeout,
            },
            coordinator,
            agents,
            observers,
            trigger: Trigger { tx: requests_tx },
            shared,
        }
    }
}
