//! A recorder on its own thread. The run's thread encodes each tick (the protobuf bodies; the
//! scene's inputs) and hands them over a bounded crossbeam channel in batches; making the
//! scene, writing MCAP and compressing happen on the other core, so each core does about half
//! of the work.
//! Batches, because a cross-core wake-up costs tens of µs on this machine (docs/architecture.md):
//! handing over every tick alone made the pair slower than one thread. When the writer falls
//! behind, the channel fills and the run waits (bounded back-pressure: nothing is dropped).
//! Spent batches come back through a second channel, so no tick allocates once warm.

use crate::encode::{Encoded, Encoder, Latency};
use crate::writer::{Recorder, Written};
use crate::{Error, Result};
use crossbeam::channel::{bounded, Receiver, Sender};
use hmas_model::automaton::EventRecord;
use hmas_model::sim::TickView;
use std::io::{Seek, Write};
use std::thread::JoinHandle;

/// Ticks handed over at once.
const BATCH: usize = 256;

/// A [`Recorder`] whose writing runs on a background thread.
pub struct Background {
    to_writer: Option<Sender<Encoded>>,
    spent: Receiver<Encoded>,
    encoder: Encoder,
    /// The batch being filled, and how many ticks it holds.
    filling: (Encoded, usize),
    writer: Option<JoinHandle<Result<Written>>>,
    path: String,
}

impl Background {
    /// Moves the writing of `rec` onto a thread; at most about `depth` ticks wait in between.
    pub fn spawn<W: Write + Seek + Send + 'static>(rec: Recorder<W>, depth: usize) -> Self {
        let (mut encoder, mut sink, filling) = rec.into_parts();
        let mut scene = encoder.defer_scene();
        let path = sink.path().to_string();
        let batches = depth.div_ceil(BATCH).max(1);
        let (to_writer, ticks) = bounded::<Encoded>(batches);
        let (give_back, spent) = bounded::<Encoded>(batches + 2);
        let writer = std::thread::spawn(move || {
            for batch in ticks {
                sink.write(&batch, Some(&mut scene))?;
                let _ = give_back.try_send(batch);
            }
            sink.finish()
        });
        Background {
            to_writer: Some(to_writer),
            spent,
            encoder,
            filling: (filling, 0),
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
        let (batch, ticks) = &mut self.filling;
        self.encoder.tick(v, batch);
        if let Some(l) = &latency {
            self.encoder.latency(l, batch);
        }
        *ticks += 1;
        if *ticks == BATCH {
            self.hand_over()?;
        }
        Ok(())
    }

    /// Queues events outside any tick (see [`Encoder::events`]) for the writer.
    pub fn events(&mut self, events: &[EventRecord]) {
        self.encoder.events(events, &mut self.filling.0);
    }

    /// Sends the batch being filled and starts another (a spent one when there is one).
    fn hand_over(&mut self) -> Result<()> {
        let mut next = self.spent.try_recv().unwrap_or_default();
        next.clear();
        let (full, _) = std::mem::replace(&mut self.filling, (next, 0));
        let stopped = || Error::Invalid {
            path: self.path.clone(),
            why: "the writer thread stopped".into(),
        };
        let to_writer = self.to_writer.as_ref().ok_or_else(stopped)?;
        let mut batch = full;
        // A writer behind (a slow disk) holds the run back; meanwhile this thread, waiting,
        // still beats to the supervisor.
        loop {
            match to_writer.send_timeout(batch, hmas_bus::liveness::BEAT) {
                Ok(()) => return Ok(()),
                Err(crossbeam::channel::SendTimeoutError::Timeout(back)) => {
                    hmas_bus::liveness::waiting();
                    batch = back;
                }
                Err(crossbeam::channel::SendTimeoutError::Disconnected(_)) => return Err(stopped()),
            }
        }
    }

    /// Hands over what is left, waits for the writer to drain the queue and finish the file.
    pub fn finish(mut self) -> Result<Written> {
        if !self.filling.0.is_empty() {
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
