//! A recorder on its own thread: the run hands ticks over a bounded crossbeam channel in
//! batches and goes on; serialising and compressing happen on the other core. Batches, because
//! a cross-core wake-up costs tens of µs on this machine (ARCHITECTURE.md): handing over every
//! tick alone made the pair slower than one thread. When the writer falls behind, the channel
//! fills and the run waits (bounded back-pressure: nothing is dropped). Spent batches come back
//! through a second channel, so no tick allocates once warm.

use crate::writer::{Latency, Recorder, Written};
use crate::{Error, Result};
use crossbeam::channel::{bounded, Receiver, Sender};
use hmas_model::automaton::{EventRecord, ModeState};
use hmas_model::metrics::TickMetrics;
use hmas_model::sim::{AgentControl, TickView};
use hmas_model::Vec3;
use std::io::{Seek, Write};
use std::thread::JoinHandle;

/// An owned copy of one tick, sent to the writer thread.
pub struct Snapshot {
    k: u64,
    t: f64,
    x: Vec<Vec3>,
    controls: Vec<AgentControl>,
    mode: ModeState,
    metrics: TickMetrics,
    events: Vec<EventRecord>,
    latency: Option<Latency>,
}

impl Snapshot {
    fn of(v: &TickView) -> Self {
        Snapshot {
            k: v.k,
            t: v.t,
            x: v.x.to_vec(),
            controls: v.controls.to_vec(),
            mode: v.mode.clone(),
            metrics: v.metrics,
            events: v.events.to_vec(),
            latency: None,
        }
    }

    /// Overwrites this snapshot with `v`, reusing its buffers.
    fn fill(&mut self, v: &TickView) {
        (self.k, self.t, self.metrics) = (v.k, v.t, v.metrics);
        self.x.clear();
        self.x.extend_from_slice(v.x);
        self.controls.clear();
        self.controls.extend_from_slice(v.controls);
        self.mode.clone_from(v.mode);
        self.events.clear();
        self.events.extend_from_slice(v.events);
        self.latency = None;
    }

    fn view(&self) -> TickView<'_> {
        TickView {
            k: self.k,
            t: self.t,
            x: &self.x,
            controls: &self.controls,
            mode: &self.mode,
            metrics: self.metrics,
            events: &self.events,
        }
    }
}

/// Ticks handed over at once.
const BATCH: usize = 256;

/// A batch: snapshots, of which the first `.1` are in use (the rest wait to be reused).
type Batch = (Vec<Snapshot>, usize);

/// A [`Recorder`] running on a background thread.
pub struct Background {
    to_writer: Option<Sender<Batch>>,
    spent: Receiver<Batch>,
    filling: Batch,
    writer: Option<JoinHandle<Result<Written>>>,
    path: String,
}

impl Background {
    /// Moves `rec` onto a thread; at most about `depth` ticks wait in between.
    pub fn spawn<W: Write + Seek + Send + 'static>(mut rec: Recorder<W>, depth: usize) -> Self {
        let path = rec.path().to_string();
        let batches = depth.div_ceil(BATCH).max(1);
        let (to_writer, ticks) = bounded::<Batch>(batches);
        let (give_back, spent) = bounded::<Batch>(batches + 2);
        let writer = std::thread::spawn(move || {
            for (snaps, used) in ticks {
                for snap in &snaps[..used] {
                    rec.tick(&snap.view())?;
                    if let Some(l) = &snap.latency {
                        rec.latency(l)?;
                    }
                }
                let _ = give_back.try_send((snaps, 0));
            }
            rec.finish()
        });
        let filling = (Vec::with_capacity(BATCH), 0);
        Background {
            to_writer: Some(to_writer),
            spent,
            filling,
            writer: Some(writer),
            path,
        }
    }

    /// Queues tick `v` for the writer; hands over a full batch, waiting while the queue is full.
    pub fn tick(&mut self, v: &TickView) -> Result<()> {
        self.tick_with(v, None)
    }

    /// [`Background::tick`], with the loop figures of the tick for `/hmas/latency`.
    pub fn tick_with(&mut self, v: &TickView, latency: Option<Latency>) -> Result<()> {
        let (snaps, used) = &mut self.filling;
        match snaps.get_mut(*used) {
            Some(s) => s.fill(v),
            None => snaps.push(Snapshot::of(v)),
        }
        snaps[*used].latency = latency;
        *used += 1;
        if *used == BATCH {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Sends the batch being filled and starts another (a spent one when there is one).
    fn hand_over(&mut self) -> Result<()> {
        let next = self
            .spent
            .try_recv()
            .unwrap_or_else(|_| (Vec::with_capacity(BATCH), 0));
        let full = std::mem::replace(&mut self.filling, next);
        let stopped = || Error::Invalid {
            path: self.path.clone(),
            why: "the writer thread stopped".into(),
        };
        self.to_writer
            .as_ref()
            .ok_or_else(stopped)?
            .send(full)
            .map_err(|_| stopped())
    }

    /// Hands over what is left, waits for the writer to drain the queue and finish the file.
    pub fn finish(mut self) -> Result<Written> {
        if self.filling.1 > 0 {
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
