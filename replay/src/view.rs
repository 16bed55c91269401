//! The live view of `hmas replay play --live`, hosted by the player itself. It exists because a
//! viewer's timeline (Foxglove's play, pause, seek and speed) must drive the play, and a seek
//! back sends the played run back in time: a view in the run's recorder would serve the run
//! as re-recorded, under tick numbers that only increase, and could not say where in the file
//! the play is. So the player serves the file's own messages — `/foxglove/scene`,
//! `/hmas/state`, `/hmas/metrics`, `/hmas/events`, the bodies and log times the file stores —
//! for each frame it publishes, and the frame's recorded time as the server's time, with
//! ranged playback over the window's times ([`hmas_view::Playback`]). The viewer's clock is the
//! recording's, whatever ticks the bus run publishes the frames under.

use anyhow::{Context, Result};
use hmas_format::read::Recording;
use hmas_recorder::view::{EventAnswer, Events, LiveView, RaiseError, TOPICS};
use hmas_view::protocol::{PlaybackRequest, PlaybackState};
use std::net::SocketAddr;
use std::path::Path;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{mpsc, Arc};

/// A message as the file stores it: its topic (an index into [`TOPICS`]), log time and body.
type Message = (usize, u64, Vec<u8>);

/// What the view serves of a recording: each tick's messages, as stored.
pub struct Stored {
    /// Per tick (index into the recording's ticks): the messages logged from its state's time
    /// to the next state's, in file order.
    frames: Vec<Vec<Message>>,
    /// Per tick: its state's log time, in ns.
    times: Vec<u64>,
}

impl Stored {
    /// Reads the served topics of `path`, which holds `ticks` states.
    pub fn load(path: &Path, ticks: usize) -> Result<Self> {
        let rec = Recording::open(path)?;
        let mut times = Vec::with_capacity(ticks);
        let mut all: Vec<Message> = Vec::new();
        rec.scan(|m| {
            if let Some(topic) = TOPICS.iter().position(|t| *t == m.channel.topic) {
                if m.channel.topic == hmas_format::schemas::TOPIC_STATE {
                    times.push(m.header.log_time);
                }
                all.push((topic, m.header.log_time, m.data.to_vec()));
            }
            Ok(())
        })?;
        if times.len() != ticks {
            anyhow::bail!(
                "{}: {} states on /hmas/state, but {ticks} ticks",
                path.display(),
                times.len()
            );
        }
        let mut frames: Vec<Vec<Message>> = (0..ticks).map(|_| Vec::new()).collect();
        for m in all {
            // The last tick whose state is logged at or before it (the first for earlier ones).
            let i = times.partition_point(|&t| t <= m.1).saturating_sub(1);
            frames[i].push(m);
        }
        Ok(Self { frames, times })
    }

    /// Tick `frame`'s time, in ns, as its state is logged.
    pub fn time_ns(&self, frame: usize) -> u64 {
        self.times[frame]
    }

    /// The last tick of `first..=last` logged at or before `ns` (`first` if none is).
    pub fn frame_at(&self, ns: u64, first: usize, last: usize) -> usize {
        let within = &self.times[first..=last];
        first + within.partition_point(|&t| t <= ns).saturating_sub(1)
    }
}

/// Answers `/hmas/event` as the play's coordinator answers `hmas event`: refused, the events
/// come from the recording.
struct Refuse {
    reason: String,
    tick: Arc<AtomicU64>,
}

impl Events for Refuse {
    fn raise(&mut self, _label: &str) -> Result<EventAnswer, RaiseError> {
        Ok(EventAnswer {
            outcome: "refused".into(),
            tick: self.tick.load(Ordering::Relaxed),
            reason: self.reason.clone(),
        })
    }
}

/// The served view: the stored messages, the server, and the viewers' requests.
pub struct View {
    stored: Stored,
    live: LiveView,
    requests: mpsc::Receiver<PlaybackRequest>,
    /// The tick last published on the bus, for the answers to `/hmas/event`.
    tick: Arc<AtomicU64>,
}

impl View {
    /// Serves `stored` on `addr` under `name`, ranged over ticks `first..=last`: viewers with
    /// `secret` may control the playback, and get `refusal` from `/hmas/event`.
    pub fn serve(
        stored: Stored,
        (first, last): (usize, usize),
        addr: SocketAddr,
        name: &str,
        secret: String,
        refusal: String,
    ) -> Result<Self> {
        let (tx, requests) = mpsc::channel();
        let playback = hmas_view::Playback {
            start_ns: stored.time_ns(first),
            end_ns: stored.time_ns(last),
            requests: tx,
        };
        let tick = Arc::new(AtomicU64::new(first as u64));
        let answering = tick.clone();
        let events: hmas_recorder::view::MakeEvents = Box::new(move || {
            Box::new(Refuse {
                reason: refusal,
                tick: answering,
            })
        });
        let live = LiveView::serve(addr, name, Some(events), Some(secret), Some(playback))
            .with_context(|| format!("cannot serve the live view on {addr}"))?;
        Ok(Self {
            stored,
            live,
            requests,
            tick,
        })
    }

    /// The stored messages.
    pub fn stored(&self) -> &Stored {
        &self.stored
    }

    /// Serves tick `frame`'s messages as stored and its time, published on the bus as `tick`.
    pub fn serve_frame(&self, frame: usize, tick: u64) {
        for (topic, t, body) in &self.stored.frames[frame] {
            self.live.message(TOPICS[*topic], *t, body);
        }
        self.live.time(self.stored.time_ns(frame));
        self.tick.store(tick, Ordering::Relaxed);
    }

    /// A viewer's request that came since the last call, if any.
    pub fn request(&self) -> Option<PlaybackRequest> {
        self.requests.try_recv().ok()
    }

    /// Tells the viewers where the playback is.
    pub fn state(&self, state: &PlaybackState) {
        self.live.playback_state(state);
    }

    /// Closes the view: its figures.
    pub fn close(self) -> hmas_view::Stats {
        self.live.close()
    }
}
