//! A recorder on its own thread. The run's thread copies what each tick shows (positions,
//! controls, metrics, mode, events: what a [`TickView`] borrows) into a batch and hands batches
//! over a bounded crossbeam channel; encoding the bodies, making the scene, writing MCAP and
//! compressing all happen on the other core. Copying is a few hundred bytes of `memcpy` a
//! tick, where encoding state, metrics and events had made the run's thread the longer of the
//! two (BENCHMARKS.md).
//! Batches, because a cross-core wake-up costs tens of µs on this machine (docs/architecture.md):
//! handing over every tick alone made the pair slower than one thread. When the writer falls
//! behind, the channel fills and the run waits (bounded back-pressure: nothing is dropped).
//! Spent batches come back through a second channel, so no tick allocates once warm. A live
//! view ([`Background::every`]) also hands a batch over once it has waited long enough on the
//! wall clock, so a viewer of a real-time run sees ticks within tens of milliseconds rather than
//! every 256 ticks.

use crate::encode::{Latency, Tick};
use crate::messages::State;
use crate::writer::{Recorder, Written};
use crate::{Error, Result};
use crossbeam::channel::{bounded, Receiver, Sender};
use hmas_model::automaton::EventRecord;
use hmas_model::metrics::TickMetrics;
use hmas_model::sim::{AgentControl, TickView};
use hmas_model::Vec3;
use std::collections::BTreeMap;
use std::io::{Seek, Write};
use std::ops::Range;
use std::thread::JoinHandle;

/// Ticks handed over at once.
const BATCH: usize = 256;

/// A [`Recorder`] whose encoding and writing run on a background thread.
pub struct Background {
    to_writer: Option<Sender<Batch>>,
    spent: Receiver<Batch>,
    /// The batch being filled.
    filling: Batch,
    /// Agents of the run: what a new batch makes room for.
    agents: usize,
    writer: Option<JoinHandle<Result<Written>>>,
    path: String,
    /// Hand over a batch at least this often (a live view), and when the last one went.
    every: Option<(std::time::Duration, std::time::Instant)>,
    /// Called while the run's thread waits for the writer ([`Background::while_waiting`]).
    waiting: fn(),
}

/// How long the run's thread waits for room in a full queue before it calls its
/// [`Background::while_waiting`] hook again (a run process beats to its supervisor there, at
/// least as often as its beats are due).
const LOOK: std::time::Duration = std::time::Duration::from_millis(10);

/// One tick of a [`Batch`]: its own figures, and where what it borrowed lies in the batch.
struct Copied {
    k: u64,
    t: f64,
    formation: usize,
    coupling: usize,
    metrics: TickMetrics,
    x: Range<usize>,
    controls: Range<usize>,
    events: Range<usize>,
    latency: Option<Latency>,
}

/// What a batch holds, in order.
enum Item {
    /// A tick.
    Tick(Copied),
    /// Events outside any tick ([`Background::events`]), in [`Batch::events`].
    Events(Range<usize>),
    /// A metadata record ([`Background::metadata`]): its name and pairs.
    Metadata(String, BTreeMap<String, String>),
}

/// Ticks copied on the run's thread, for the writer's thread to encode and write; cleared and
/// refilled, so it stops allocating once it has held the largest batch.
#[derive(Default)]
struct Batch {
    items: Vec<Item>,
    /// How many of `items` are ticks.
    ticks: usize,
    x: Vec<Vec3>,
    controls: Vec<AgentControl>,
    events: Vec<EventRecord>,
}

impl Batch {
    /// An empty batch with room for [`BATCH`] ticks of `agents` agents.
    fn new(agents: usize) -> Self {
        Batch {
            items: Vec::with_capacity(BATCH + 1),
            ticks: 0,
            x: Vec::with_capacity(BATCH * agents),
            controls: Vec::with_capacity(BATCH * agents),
            events: Vec::new(),
        }
    }

    fn is_empty(&self) -> bool {
        self.items.is_empty()
    }

    fn clear(&mut self) {
        self.items.clear();
        self.ticks = 0;
        self.x.clear();
        self.controls.clear();
        self.events.clear();
    }

    /// Appends `events`; returns where they lie.
    fn copy_events(&mut self, events: &[EventRecord]) -> Range<usize> {
        let start = self.events.len();
        self.events.extend_from_slice(events);
        start..self.events.len()
    }

    /// Appends a copy of tick `v`, with its loop figures.
    fn push(&mut self, v: &TickView, latency: Option<Latency>) {
        let x = self.x.len()..self.x.len() + v.x.len();
        self.x.extend_from_slice(v.x);
        let controls = self.controls.len()..self.controls.len() + v.controls.len();
        self.controls.extend_from_slice(v.controls);
        let events = self.copy_events(v.events);
        self.items.push(Item::Tick(Copied {
            k: v.k,
            t: v.t,
            formation: v.mode.formation,
            coupling: v.mode.coupling,
            metrics: v.metrics,
            x,
            controls,
            events,
            latency,
        }));
        self.ticks += 1;
    }

    /// Encodes and writes what it holds into `rec`, in order.
    fn write<W: Write + Seek>(&self, rec: &mut Recorder<W>) -> Result<()> {
        for item in &self.items {
            match item {
                Item::Tick(c) => {
                    rec.tick_parts(&Tick {
                        state: State {
                            tick: c.k,
                            t: c.t,
                            formation: c.formation,
                            coupling: c.coupling,
                            x: &self.x[c.x.clone()],
                            controls: &self.controls[c.controls.clone()],
                        },
                        metrics: &c.metrics,
                        events: &self.events[c.events.clone()],
                    })?;
                    if let Some(l) = &c.latency {
                        rec.latency(l)?;
                    }
                }
                Item::Events(range) => rec.events(&self.events[range.clone()])?,
                Item::Metadata(name, pairs) => rec.metadata(name, pairs)?,
            }
        }
        Ok(())
    }
}

impl Background {
    /// Moves the writing of `rec` onto a thread; at most about `depth` ticks wait in between.
    pub fn spawn<W: Write + Seek + Send + 'static>(mut rec: Recorder<W>, depth: usize) -> Self {
        let path = rec.path().to_string();
        let agents = rec.agents();
        let batches = depth.div_ceil(BATCH).max(1);
        let (to_writer, ticks) = bounded::<Batch>(batches);
        let (give_back, spent) = bounded::<Batch>(batches + 2);
        let writer = std::thread::spawn(move || {
            rec.release_replaced();
            for batch in ticks {
                batch.write(&mut rec)?;
                let _ = give_back.try_send(batch);
            }
            rec.finish()
        });
        Background {
            to_writer: Some(to_writer),
            spent,
            filling: Batch::new(agents),
            agents,
            writer: Some(writer),
            path,
            every: None,
            waiting: || {},
        }
    }

    /// Calls `hook` every few milliseconds while the run's thread waits for a writer that is
    /// behind (a run process says there that it is busy with its own writer, not waiting for
    /// a peer: `hmas_plumbing::liveness::busy`).
    pub fn while_waiting(mut self, hook: fn()) -> Self {
        self.waiting = hook;
        self
    }

    /// Hands the batch being filled over at least every `interval` of wall-clock time as well
    /// (for a live view: a real-time run fills a batch only every 256 ticks).
    pub fn every(mut self, interval: std::time::Duration) -> Self {
        self.every = Some((interval, std::time::Instant::now()));
        self
    }

    /// Queues tick `v` for the writer; hands over a full batch, waiting while the queue is full.
    pub fn tick(&mut self, v: &TickView) -> Result<()> {
        self.tick_with(v, None)
    }

    /// [`Background::tick`], with the loop figures of the tick for `/hmas/latency`.
    pub fn tick_with(&mut self, v: &TickView, latency: Option<Latency>) -> Result<()> {
        self.filling.push(v, latency);
        let due = match &mut self.every {
            Some((interval, last)) if last.elapsed() >= *interval => {
                *last = std::time::Instant::now();
                true
            }
            _ => false,
        };
        if self.filling.ticks == BATCH || due {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Queues events outside any tick (see [`crate::Encoder::events`]) for the writer.
    pub fn events(&mut self, events: &[EventRecord]) {
        let range = self.filling.copy_events(events);
        self.filling.items.push(Item::Events(range));
    }

    /// Queues the metadata record `name` with `pairs` for the writer, after the ticks queued
    /// so far ([`Recorder::metadata`]: `hmas.external`, once a run with external agents has
    /// started).
    pub fn metadata(&mut self, name: &str, pairs: BTreeMap<String, String>) {
        (self.filling.items).push(Item::Metadata(name.to_owned(), pairs));
    }

    /// Sends the batch being filled and starts another (a spent one when there is one).
    fn hand_over(&mut self) -> Result<()> {
        let mut next = match self.spent.try_recv() {
            Ok(spent) => spent,
            Err(_) => Batch::new(self.agents),
        };
        next.clear();
        let full = std::mem::replace(&mut self.filling, next);
        let Some(to_writer) = self.to_writer.as_ref() else {
            return Err(self.stopped());
        };
        let mut batch = full;
        // A writer behind (a slow disk) holds the run back; meanwhile this thread still says
        // so (a run process beats to its supervisor as busy).
        loop {
            match to_writer.send_timeout(batch, LOOK) {
                Ok(()) => return Ok(()),
                Err(crossbeam::channel::SendTimeoutError::Timeout(back)) => {
                    (self.waiting)();
                    batch = back;
                }
                Err(crossbeam::channel::SendTimeoutError::Disconnected(_)) => {
                    return Err(self.stopped())
                }
            }
        }
    }

    /// Why the writer thread stopped before it was asked to: its own error (a full disk, with
    /// what of the file is written and what `hmas recover` keeps).
    fn stopped(&mut self) -> Error {
        drop(self.to_writer.take());
        let why = |why: &str| Error::Invalid {
            path: self.path.clone(),
            why: why.into(),
        };
        match self.writer.take().map(JoinHandle::join) {
            Some(Ok(Err(e))) => e,
            Some(Ok(Ok(_))) => why("the writer thread ended before the recording"),
            Some(Err(_)) => why("the writer thread panicked"),
            None => why("the writer thread stopped"),
        }
    }

    /// Hands over what is left, waits for the writer to encode and write it and finish the file.
    pub fn finish(mut self) -> Result<Written> {
        if !self.filling.is_empty() {
            self.hand_over()?;
        }
        drop(self.to_writer.take());
        let path = self.path.clone();
        let handle = self.writer.take().ok_or_else(|| Error::Invalid {
            path: path.clone(),
            why: "finished twice".into(),
        })?;
        handle.join().unwrap_or_else(|_| {
            Err(Error::Invalid {
                path,
                why: "the writer thread panicked".into(),
            })
        })
    }
}
