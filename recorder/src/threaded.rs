//! A recorder on its own thread: the run hands each tick over a bounded crossbeam channel and
//! goes on; serialising and compressing happen on the other core. When the writer falls
//! behind, the channel fills and the run waits (bounded back-pressure: nothing is dropped).
//! Spent snapshots come back through a second channel, so no tick allocates once warm.

use crate::writer::{Recorder, Written};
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

/// A [`Recorder`] running on a background thread.
pub struct Background {
    to_writer: Option<Sender<Snapshot>>,
    spent: Receiver<Snapshot>,
    writer: Option<JoinHandle<Result<Written>>>,
    path: String,
}

impl Background {
    /// Moves `rec` onto a thread; at most `depth` ticks wait in between.
    pub fn spawn<W: Write + Seek + Send + 'static>(mut rec: Recorder<W>, depth: usize) -> Self {
        let path = rec.path().to_string();
        let (to_writer, ticks) = bounded::<Snapshot>(depth);
        let (give_back, spent) = bounded::<Snapshot>(depth + 2);
        let writer = std::thread::spawn(move || {
            for snap in ticks {
                rec.tick(&snap.view())?;
                let _ = give_back.try_send(snap);
            }
            rec.finish()
        });
        Background {
            to_writer: Some(to_writer),
            spent,
            writer: Some(writer),
            path,
        }
    }

    /// Hands tick `v` to the writer, waiting while `depth` ticks are already queued.
    pub fn tick(&mut self, v: &TickView) -> Result<()> {
        let snap = match self.spent.try_recv() {
            Ok(mut s) => {
                s.fill(v);
                s
            }
            Err(_) => Snapshot::of(v),
        };
        let stopped = || Error::Invalid {
            path: self.path.clone(),
            why: "the writer thread stopped".into(),
        };
        self.to_writer
            .as_ref()
            .ok_or_else(stopped)?
            .send(snap)
            .map_err(|_| stopped())
    }

    /// Waits for the writer to drain the queue and finish the file.
    pub fn finish(mut self) -> Result<Written> {
        drop(self.to_writer.take());
        let handle = self.writer.take().ok_or_else(|| Error::Invalid {
            path: self.path.clone(),
            why: "finished twice".into(),
        })?;
        handle.join().unwrap_or_else(|_| {
            Err(Error::Invalid {
                path: self.path.clone(),
                why: "the writer thread panicked".into(),
            })
        })
    }
}
