//! Threads as a link: every role a thread of one process, the messages over crossbeam
//! channels. It runs the very loops the processes run, so it is the in-process reference of
//! the protocol (the conformance test holds every link to it and to `Simulation`) and the
//! baseline a transport is measured against. States are shared (`Arc`, the plant reusing a
//! state's buffer once every reader dropped it), the rest is copied; a full channel makes the
//! sender wait, as lockstep's back-pressure does; a stop flag shared by all the ports
//! interrupts every wait (the [`Waiting::stop`] the link was made with).
//!
//! Every wait — for a message, for room in a full channel, at the start barrier — is
//! [`WaitStrategy::wait_for`](crate::wait::WaitStrategy::wait_for) with the link's
//! [`Waiting`]: polling is `try_recv` (`try_send`), the check between polls is the stop flag,
//! blocking is `recv_timeout` (`send_timeout`) for at most a [`slice`](crate::wait::slice), so a
//! stop is seen within one. A message a blocking receive got is kept for the poll that follows it: none is
//! lost between the two.

use crate::msg::{Control, EventFrame, Mode, StateHeader, TriggerReply, TriggerRequest};
use crate::ports::{AgentPorts, CoordinatorPorts, LinkError, ObserverPorts, PlantPorts, StateView};
use crate::wait::Waiting;
use core::cell::Cell;
use core::time::Duration;
use crossbeam::channel::{
    bounded, Receiver, RecvTimeoutError, SendTimeoutError, Sender, TryRecvError, TrySendError,
};
use hmas_model::automaton::EventRecord;
use hmas_model::Vec3;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// Messages a channel holds before its sender waits.
const CAPACITY: usize = 64;
/// States a reader's channel holds before the plant waits: at most this many ticks ahead of
/// its slowest reader, as over iceoryx2 (the recorder's assembly keeps 16 ticks of controls).
const STATE_CAPACITY: usize = 8;
/// How often the start barrier looks at the readers while it blocks.
const BARRIER_SLICE: Duration = Duration::from_millis(1);

/// A channel of [`CAPACITY`].
fn channel<T>() -> (Sender<T>, Receiver<T>) {
    bounded(CAPACITY)
}

/// State(k), shared by its readers.
type State = Arc<(StateHeader, Vec<Vec3>)>;

/// Waits as `w` says, at most `timeout`, for a message on `rx`, looking at the stop flag
/// between polls.
fn recv<T>(
    w: &Waiting,
    rx: &Receiver<T>,
    timeout: Duration,
    what: &'static str,
) -> Result<T, LinkError> {
    // What a blocking receive got, for the poll that follows it.
    let got = Cell::new(None);
    w.until(
        timeout,
        what,
        || match got.take() {
            Some(v) => Ok(Some(v)),
            None => match rx.try_recv() {
                Ok(v) => Ok(Some(v)),
                Err(TryRecvError::Empty) => Ok(None),
                Err(TryRecvError::Disconnected) => Err(LinkError::PeerGone { what, who: None }),
            },
        },
        |slice| match rx.recv_timeout(slice) {
            Ok(v) => {
                got.set(Some(v));
                Ok(())
            }
            Err(RecvTimeoutError::Timeout) => Ok(()),
            Err(RecvTimeoutError::Disconnected) => Err(LinkError::PeerGone { what, who: None }),
        },
    )
}

/// A message on its way into a full channel.
enum Sending<T> {
    /// Not in yet.
    Pending(T),
    /// A blocking send took it (`true`) or found the reader gone (`false`).
    Done(bool),
}

/// Sends `v` on `tx`, waiting as `w` says while the channel is full; `false` when the reader
/// is gone (no error of the sender: an observer may leave). `what` names the wait.
fn send<T>(w: &Waiting, tx: &Sender<T>, v: T, what: &'static str) -> Result<bool, LinkError> {
    // Always `Some` between the closures' calls: the message, or what became of it.
    let slot = Cell::new(Some(Sending::Pending(v)));
    w.until(
        w.timeout,
        what,
        || match slot.take() {
            Some(Sending::Pending(v)) => match tx.try_send(v) {
                Ok(()) => Ok(Some(true)),
                Err(TrySendError::Full(back)) => {
                    slot.set(Some(Sending::Pending(back)));
                    Ok(None)
                }
                Err(TrySendError::Disconnected(_)) => Ok(Some(false)),
            },
            Some(Sending::Done(sent)) => Ok(Some(sent)),
            None => unreachable!("a message is sent once"),
        },
        |slice| {
            let next = match slot.take() {
                Some(Sending::Pending(v)) => Some(match tx.send_timeout(v, slice) {
                    Ok(()) => Sending::Done(true),
                    Err(SendTimeoutError::Timeout(back)) => Sending::Pending(back),
                    Err(SendTimeoutError::Disconnected(_)) => Sending::Done(false),
                }),
                done => done,
            };
            slot.set(next);
            Ok(())
        },
    )
}

/// One reader's end of the state broadcast.
#[derive(Debug)]
struct StateIn {
    rx: Receiver<State>,
}

impl StateIn {
    fn next<R>(
        &self,
        w: &Waiting,
        newest: bool,
        f: impl FnOnce(StateView) -> R,
    ) -> Result<R, LinkError> {
        let mut s = recv(w, &self.rx, w.timeout, "state")?;
        if newest {
            while let Ok(newer) = self.rx.try_recv() {
                s = newer;
            }
        }
        // `s` is dropped on return, before the reader answers: the plant may reuse it.
        Ok(f((&s.0, &s.1)))
    }
}

/// Agent i's ports.
#[derive(Debug)]
pub struct AgentThread {
    state: StateIn,
    controls: Vec<Sender<Control>>,
    waiting: Waiting,
}

impl AgentPorts for AgentThread {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        self.state.next(&self.waiting, newest, f)
    }

    fn controls(&mut self, cs: &[Control]) -> Result<(), LinkError> {
        for c in cs {
            for tx in &self.controls {
                send(&self.waiting, tx, *c, "room for a control")?;
            }
        }
        Ok(())
    }

    fn set_timeout(&mut self, timeout: Duration) {
        self.waiting.timeout = timeout;
    }
}

/// The plant's ports.
#[derive(Debug)]
pub struct PlantThread {
    states: Vec<Sender<State>>,
    /// The states published so far whose buffers may be written again once no reader holds
    /// them. At most as many as can be alive at once: a reader's queue of [`STATE_CAPACITY`],
    /// the one it is reading, the one being published.
    pool: Vec<State>,
    controls: Receiver<Control>,
    modes: Receiver<Mode>,
    /// How many readers are up (all of them, at once).
    up: Arc<AtomicUsize>,
    waiting: Waiting,
}

impl PlantThread {
    /// A state holding `header` and `x`: a buffer of the pool no reader holds any more (in
    /// lockstep, the one of the tick before), else a new one added to the pool.
    fn state(&mut self, header: &StateHeader, x: &[Vec3]) -> State {
        match self.pool.iter_mut().position(|s| Arc::get_mut(s).is_some()) {
            Some(i) => {
                let s = &mut self.pool[i];
                // Nobody else holds it, so nobody can take a clone in between.
                let (h, buf) = Arc::get_mut(s).expect("only the plant holds a free state");
                *h = *header;
                buf.clear();
                buf.extend_from_slice(x);
                Arc::clone(s)
            }
            None => {
                let s: State = Arc::new((*header, x.to_vec()));
                self.pool.push(Arc::clone(&s));
                s
            }
        }
    }
}

impl PlantPorts for PlantThread {
    fn await_peers(&mut self, readers: usize) -> Result<(), LinkError> {
        let (up, w) = (&self.up, &self.waiting);
        w.until(
            w.timeout,
            "the readers",
            || Ok((up.load(Ordering::Relaxed) >= readers).then_some(())),
            |slice| {
                std::thread::sleep(slice.min(BARRIER_SLICE));
                Ok(())
            },
        )
        .map_err(|e| match e {
            LinkError::Timeout { after, .. } => LinkError::Startup(format!(
                "after {after:?}: {} of {readers} readers are up",
                up.load(Ordering::Relaxed)
            )),
            e => e,
        })
    }

    fn publish(&mut self, header: &StateHeader, x: &[Vec3]) -> Result<(), LinkError> {
        let s = self.state(header, x);
        for tx in &self.states {
            send(&self.waiting, tx, Arc::clone(&s), "room for a state")?;
        }
        Ok(())
    }

    fn controls(
        &mut self,
        bound: Duration,
        mut take: impl FnMut(Result<&Control, crate::plant::Rejection>) -> bool,
    ) -> Result<(), LinkError> {
        let start = Instant::now();
        loop {
            let left = bound.saturating_sub(start.elapsed());
            let c = recv(&self.waiting, &self.controls, left, "controls")?;
            if take(Ok(&c)) {
                // What else came is part of this tick too (a duplicate).
                while let Ok(c) = self.controls.try_recv() {
                    take(Ok(&c));
                }
                return Ok(());
            }
        }
    }

    fn mode(&mut self, effective_tick: u64) -> Result<Mode, LinkError> {
        loop {
            let w = &self.waiting;
            let m = recv(w, &self.modes, w.timeout, "mode")?;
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
    waiting_replies: Vec<Sender<TriggerReply>>,
    labels: Vec<String>,
    modes: Sender<Mode>,
    events: Vec<Sender<EventFrame>>,
    waiting: Waiting,
}

impl CoordinatorPorts for CoordinatorThread {
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError> {
        let (requests, replies, labels) =
            (&self.requests, &mut self.waiting_replies, &mut self.labels);
        self.state.next(&self.waiting, false, |view| {
            while let Ok((req, reply)) = requests.try_recv() {
                labels.push(req.label().to_owned());
                replies.push(reply);
            }
            f(view, labels)
        })
    }

    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError> {
        for r in records {
            for tx in &self.events {
                send(&self.waiting, tx, EventFrame::of(r), "room for an event")?;
            }
        }
        Ok(())
    }

    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError> {
        send(&self.waiting, &self.modes, *mode, "room for a mode")?;
        Ok(())
    }

    fn reply(
        &mut self,
        mut reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError> {
        for (i, tx) in self.waiting_replies.drain(..).enumerate() {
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
    waiting: Waiting,
}

impl ObserverPorts for ObserverThread {
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        self.state.next(&self.waiting, false, f)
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
    waiting: Waiting,
}

impl Trigger {
    /// Asks for the event `label` and waits up to `timeout` for the coordinator's answer.
    pub fn raise(&self, label: &str, timeout: Duration) -> Result<TriggerReply, LinkError> {
        let (reply, answer) = bounded(1);
        let request = (TriggerRequest::new(label), reply);
        let w = &self.waiting;
        if !send(w, &self.tx, request, "room for a request")? {
            return Err(LinkError::PeerGone {
                what: "trigger",
                who: None,
            });
        }
        recv(w, &answer, timeout, "the reply")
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
    /// How every port waits; [`Waiting::stop`] ends every wait of the link.
    pub waiting: Waiting,
}

impl Link {
    /// The ports of a run of `n` agents and `observers` observers; every wait is as `waiting`
    /// says (the strategy, and the bound of every wait but the plant's real-time deadline).
    /// Every reader counts as up at once (the plant's barrier is for `n + 1 + observers` of
    /// them).
    pub fn new(n: usize, observers: usize, waiting: Waiting) -> Self {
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
                waiting: waiting.clone(),
            })
            .collect();
        let coordinator = CoordinatorThread {
            state: state_rx.next().expect("a state reader for the coordinator"),
            requests: requests_rx,
            waiting_replies: Vec::new(),
            labels: Vec::new(),
            modes: modes_tx,
            events: observer_ends.iter().map(|(_, (e, _))| e.clone()).collect(),
            waiting: waiting.clone(),
        };
        let observers = observer_ends
            .into_iter()
            .map(|((_, controls), (_, events))| ObserverThread {
                state: state_rx.next().expect("a state reader per observer"),
                controls,
                events,
                waiting: waiting.clone(),
            })
            .collect();
        Link {
            plant: PlantThread {
                states: state_tx,
                pool: Vec::new(),
                controls: plant_controls_rx,
                modes: modes_rx,
                up: Arc::new(AtomicUsize::new(readers)),
                waiting: waiting.clone(),
            },
            coordinator,
            agents,
            observers,
            trigger: Trigger {
                tx: requests_tx,
                waiting: waiting.clone(),
            },
            waiting,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wait::WaitStrategy;

    const STRATEGIES: [WaitStrategy; 4] = [
        WaitStrategy::Block,
        WaitStrategy::SpinThenBlock { spins: 10 },
        WaitStrategy::Yield,
        WaitStrategy::Spin,
    ];

    fn waiting(strategy: WaitStrategy) -> Waiting {
        Waiting::new(strategy, Duration::from_secs(20))
    }

    #[test]
    fn every_strategy_delivers_every_message_once_in_order() {
        for strategy in STRATEGIES {
            let w = waiting(strategy);
            let (tx, rx) = bounded(2);
            let got: Vec<u32> = std::thread::scope(|s| {
                s.spawn(|| {
                    for i in 0..400u32 {
                        // Now and then the reader waits for an empty channel ...
                        if i % 40 == 0 {
                            std::thread::sleep(Duration::from_millis(2));
                        }
                        assert!(send(&w, &tx, i, "room").unwrap(), "{strategy}");
                    }
                });
                (0..400u32)
                    .map(|i| {
                        // ... and the writer for a full one.
                        if i % 40 == 20 {
                            std::thread::sleep(Duration::from_millis(2));
                        }
                        recv(&w, &rx, w.timeout, "a message").unwrap()
                    })
                    .collect()
            });
            assert_eq!(got, (0..400).collect::<Vec<_>>(), "{strategy}");
            drop(tx);
            let e = recv(&w, &rx, w.timeout, "a message").unwrap_err();
            assert!(matches!(e, LinkError::PeerGone { .. }), "{strategy}: {e}");
        }
    }

    #[test]
    fn a_wait_ends_on_its_timeout_or_a_stop() {
        for strategy in STRATEGIES {
            let w = waiting(strategy);
            let (tx, rx) = bounded::<u32>(1);
            let short = Duration::from_millis(30);
            let e = recv(&w, &rx, short, "nothing").unwrap_err();
            assert!(
                matches!(e, LinkError::Timeout { after, what: "nothing" } if after == short),
                "{strategy}: {e}"
            );
            assert!(send(&w, &tx, 1, "room").unwrap());
            w.stop();
            let e = send(&w, &tx, 2, "room").unwrap_err();
            assert!(matches!(e, LinkError::Interrupted), "{strategy}: {e}");
        }
    }

    /// State(`k`) of one agent at (k, 0, 0).
    fn publish(plant: &mut PlantThread, k: u64) {
        let header = StateHeader {
            tick: k,
            ..StateHeader::default()
        };
        plant
            .publish(&header, &[Vec3::new(k as f64, 0.0, 0.0)])
            .unwrap();
    }

    #[test]
    fn the_plant_writes_a_state_again_only_once_no_reader_holds_it() {
        let Link {
            mut plant,
            mut agents,
            mut coordinator,
            ..
        } = Link::new(1, 0, waiting(WaitStrategy::Block));
        let mut read = |want: u64| {
            let a = agents[0].state(false, |(h, x)| (h.tick, x[0].x)).unwrap();
            let c = coordinator.state(|(h, x), _| (h.tick, x[0].x)).unwrap();
            assert_eq!((a, c), ((want, want as f64), (want, want as f64)));
        };
        // Lockstep: State(k) is read before State(k + 1) goes out; one buffer serves all.
        for k in 0..50 {
            publish(&mut plant, k);
            read(k);
        }
        assert_eq!(plant.pool.len(), 1);
        // Readers behind by a full queue: every queued state keeps its own buffer.
        for k in 50..50 + STATE_CAPACITY as u64 {
            publish(&mut plant, k);
        }
        assert_eq!(plant.pool.len(), STATE_CAPACITY);
        for k in 50..50 + STATE_CAPACITY as u64 {
            read(k);
        }
        publish(&mut plant, 100);
        read(100);
        assert_eq!(plant.pool.len(), STATE_CAPACITY);
    }
}
