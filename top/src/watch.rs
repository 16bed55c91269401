//! Reading a live run's channels as it goes (`hmas echo`, `hmas hz`): every tick the plant's
//! tap shows ([`hmas_links::watch`]), rebuilt as the recorder rebuilds it
//! ([`hmas_recorder::live::observe`]) and encoded by the recording format's own encoder, so a
//! live channel's messages are the very bodies a recording of the run holds. The tap never
//! waits for a watcher, and a watcher runs at the lowest priority: one that falls behind
//! misses ticks, and says how many.

use anyhow::{anyhow, Context, Result};
use hmas_format::{Encoded, Encoder, Latency, RecordOptions};
use hmas_model::automaton::EventRecord;
use hmas_model::sim::TickView;
use hmas_plumbing::{Run, RunDir};
use hmas_runtime::msg::{Control, EventFrame};
use hmas_runtime::ports::{ObserverPorts, StateView};
use hmas_runtime::{LinkError, LoopMode};
use std::cell::Cell;
use std::ops::ControlFlow;
use std::path::Path;
use std::rc::Rc;
use std::sync::atomic::Ordering;
use std::time::Duration;

/// The topics a live run shows: those of its recording.
pub const TOPICS: [&str; 5] = [
    hmas_format::schemas::TOPIC_STATE,
    hmas_format::schemas::TOPIC_METRICS,
    hmas_format::schemas::TOPIC_EVENTS,
    hmas_format::schemas::TOPIC_LATENCY,
    hmas_format::schemas::TOPIC_SCENE,
];

/// How long a watcher waits for a control of a tick it was shown the state of.
const CONTROL_WAIT: Duration = Duration::from_secs(1);

/// What a watch saw, at its end.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Watched {
    /// Ticks shown.
    pub ticks: u64,
    /// Ticks the watcher missed (it fell behind the tap's buffer).
    pub missed: u64,
}

/// `topic` if a live run has it, else an error naming the topics it has.
pub fn topic(topic: &str) -> Result<&'static str> {
    TOPICS.iter().copied().find(|t| *t == topic).ok_or_else(|| {
        anyhow!(
            "a run has no channel {topic}; its channels are {}",
            TOPICS.join(", ")
        )
    })
}

/// Watches run `id` under `base`: hands each tick's messages, with the plant's clock
/// ([`hmas_runtime::msg::now_ns`]) when it published the state that completed the tick, to
/// `each` until the run ends, `each` breaks, or Ctrl-C (when the caller handles it,
/// [`hmas_plumbing::stop`]).
pub fn watch(
    base: &Path,
    id: &str,
    mut each: impl FnMut(&Encoded, u64) -> ControlFlow<()>,
) -> Result<Watched> {
    // On two CPUs a watcher that decodes every tick would take the CPU the run spins on: at
    // the lowest priority it takes only what the run leaves, and falls behind rather than
    // slow it (measured: BENCHMARKS.md, "Watching a live run").
    let _ = rustix::process::nice(19);
    let run = Run::join(base, id).with_context(|| format!("cannot join run {id}"))?;
    let info = run.dir().info();
    let mode: LoopMode = info.mode.as_deref().unwrap_or("lockstep").parse()?;
    let link: hmas_links::Link = info.link.as_deref().unwrap_or("iceoryx2").parse()?;
    let loaded = hmas_plumbing::process::load(&run.dir().root().join(RunDir::SCENARIO))?;
    let model = &loaded.model;
    let to = hmas_links::Outside {
        run: &run,
        link,
        mode,
        agents: model.agents(),
    };
    let ports = hmas_links::watch(&to, &format!("hmas-watch-{}", std::process::id()))?;
    let published = Rc::new(Cell::new(0));
    let mut stamped = Stamped {
        ports,
        published: Rc::clone(&published),
    };
    let opts = RecordOptions {
        run: Some(mode),
        ..RecordOptions::default()
    };
    let mut encoder = Encoder::new(model, &opts);
    let mut encoded = Encoded::default();
    let mut watched = Watched::default();
    let mut last: Option<u64> = None;
    let stop = hmas_plumbing::stop::flag();
    let (result, faults) =
        hmas_recorder::live::observe(&mut stamped, model, false, CONTROL_WAIT, |v, l: Latency| {
            // The ticks this watcher did not see are its own loss, not the run's event.
            let events: Vec<EventRecord> =
                v.events.iter().filter(|e| !dropped(e)).cloned().collect();
            let v = TickView {
                events: &events,
                ..*v
            };
            encoded.clear();
            encoder.tick(&v, &mut encoded);
            encoder.latency(&l, &mut encoded);
            // A tick may still come between the break and the stop taking hold.
            if stop.load(Ordering::Relaxed) {
                return Ok(());
            }
            watched.ticks += 1;
            watched.missed += last.map_or(0, |last| v.k.saturating_sub(last + 1));
            last = Some(v.k);
            if each(&encoded, published.get()).is_break() {
                stop.store(true, Ordering::Relaxed);
            }
            Ok(())
        });
    result.map_err(|e| anyhow!("watching run {id}: {e}"))?;
    let faults: Vec<EventRecord> = faults.into_iter().filter(|e| !dropped(e)).collect();
    if !faults.is_empty() && !stop.load(Ordering::Relaxed) {
        encoded.clear();
        encoder.events(&faults, &mut encoded);
        let _ = each(&encoded, published.get());
    }
    Ok(watched)
}

/// Whether `e` is a recorder's note of ticks it did not receive (here: the watcher's).
fn dropped(e: &EventRecord) -> bool {
    e.event == hmas_format::DROPPED
}

/// A watcher's ports that note when the plant published each state.
struct Stamped<P> {
    ports: P,
    published: Rc<Cell<u64>>,
}

impl<P: ObserverPorts> ObserverPorts for Stamped<P> {
    /// Between ticks the watcher yields: a run process with work to do on this CPU goes first.
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        std::thread::yield_now();
        let published = &self.published;
        self.ports.state(|(h, x)| {
            published.set(h.published_ns);
            f((h, x))
        })
    }

    fn drain(
        &mut self,
        control: impl FnMut(&Control),
        event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        self.ports.drain(control, event)
    }
}
