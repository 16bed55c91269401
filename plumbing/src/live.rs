//! What a run says of itself while it goes, for `hmas top`: two small JSON files in the run's
//! directory, replaced whole (written aside, then renamed) so a reader never sees half of one.
//! The plant's ([`PlantLive`], once a [`WINDOW`](hmas_runtime::stats::WINDOW)) sums up the raw window its loop hands on
//! ([`hmas_runtime::stats::Window`]) on a thread of its own, so that the loop only pushes; the
//! supervisor's ([`Processes`], a few times a second) says what it knows of every process:
//! pid, last beat, phase, fault.

use crate::run_dir::{write_private, RunDir};
use hmas_model::Model;
use hmas_runtime::plant::LiveSink;
use hmas_runtime::stats::Window;
use serde::{Deserialize, Serialize};
use std::io;

/// The plant's figures file.
pub const PLANT: &str = "live-plant.json";
/// The supervisor's figures file.
pub const PROCESSES: &str = "live-processes.json";

/// p50, p99 and the slowest of one window, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Spread {
    /// Median.
    pub p50: f64,
    /// 99th percentile.
    pub p99: f64,
    /// The slowest.
    pub max: f64,
}

impl Spread {
    /// The spread of `ns` (sorted here), in µs; zeros when empty.
    pub fn of(ns: &mut [u64]) -> Self {
        ns.sort_unstable();
        let at = |q: f64| {
            let i = ((ns.len() as f64 - 1.0) * q).round() as usize;
            ns.get(i).map_or(0.0, |&v| v as f64 / 1e3)
        };
        Self {
            p50: at(0.5),
            p99: at(0.99),
            max: at(1.0),
        }
    }
}

/// One agent as the plant saw it over the last window.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct AgentLive {
    /// Its index, from 0.
    pub agent: usize,
    /// Its controls held in the window.
    pub controls: usize,
    /// State(k) published → the agent had it.
    pub wake_us: Spread,
    /// The agent had State(k) → it sent Control(k).
    pub reply_us: Spread,
    /// Its controls missed since the start (real time: the deadline passed first).
    pub missed: u32,
}

/// The plant's figures of the last [`WINDOW`](hmas_runtime::stats::WINDOW) of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct PlantLive {
    /// The last tick of the window.
    pub tick: u64,
    /// The run's ticks in all (its horizon).
    pub ticks: u64,
    /// The simulated time of `tick`, s.
    pub t: f64,
    /// The step, s.
    pub dt: f64,
    /// Ticks per wall-clock second over the window.
    pub ticks_per_s: f64,
    /// The window's length, s.
    pub window_s: f64,
    /// The formation in force.
    pub formation: String,
    /// The coupling in force.
    pub coupling: String,
    /// The loop latency (State(k) published → every Control(k) held).
    pub loop_us: Spread,
    /// Late ticks since the start.
    pub late: u32,
    /// Controls rejected since the start.
    pub rejected: u32,
    /// Controls missed since the start.
    pub missed: u32,
    /// Times the formation changed since the start (the events the automaton took).
    pub events: u32,
    /// Each agent.
    pub agents: Vec<AgentLive>,
}

impl PlantLive {
    /// The figures of window `w` of a run of `model` (`w`'s buffers are sorted in place).
    pub fn of(model: &Model, w: &mut Window) -> Self {
        let window_s = w.span_ns.1.saturating_sub(w.span_ns.0) as f64 / 1e9;
        let of = |name: Option<&String>| name.map_or("?", |n| n).to_owned();
        w.controls.sort_unstable_by_key(|&(agent, ..)| agent);
        let agents = (0..model.agents()).map(|i| agent(i, w)).collect::<Vec<_>>();
        Self {
            tick: w.tick,
            ticks: model.ticks,
            t: w.t,
            dt: model.dt,
            ticks_per_s: w.loops.len() as f64 / window_s.max(1e-9),
            window_s,
            formation: of(model.formations.get(w.formation as usize).map(|f| &f.name)),
            coupling: of(model
                .coupling
                .matrices
                .get(w.coupling as usize)
                .map(|m| &m.name)),
            loop_us: Spread::of(&mut w.loops),
            late: w.late,
            rejected: w.rejected,
            missed: w.missed.iter().sum(),
            events: w.switches,
            agents,
        }
    }
}

/// Agent `i`'s figures in `w`, whose controls are sorted by agent.
fn agent(i: usize, w: &Window) -> AgentLive {
    let lo = w.controls.partition_point(|&(a, ..)| (a as usize) < i);
    let hi = w.controls.partition_point(|&(a, ..)| (a as usize) <= i);
    let of = &w.controls[lo..hi];
    let mut wake: Vec<u64> = of.iter().map(|&(_, wake, _)| wake).collect();
    let mut reply: Vec<u64> = of.iter().map(|&(.., reply)| reply).collect();
    AgentLive {
        agent: i,
        controls: of.len(),
        wake_us: Spread::of(&mut wake),
        reply_us: Spread::of(&mut reply),
        missed: w.missed.get(i).copied().unwrap_or(0),
    }
}

/// What the supervisor knows of one process of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ProcessLive {
    /// Its name (`plant`, `agent-2`, `recorder`, …).
    pub name: String,
    /// Its pid (0: not started yet, or not the supervisor's: an agent from outside before it
    /// declared itself).
    pub pid: u32,
    /// The last tick it said it finished.
    pub tick: u64,
    /// What it said it was doing: `working`, `waiting`, `done`, or `starting` before its first
    /// beat.
    pub phase: String,
    /// How long ago its last beat came, ms.
    pub beat_age_ms: f64,
    /// `ok`, or the fault the supervisor is acting on (`held`, `restarting`, `stopped`, …).
    pub state: String,
    /// Whether it is an agent from outside (docs/protocol.md).
    pub external: bool,
}

/// The supervisor's view of every process of a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Processes {
    /// Each process.
    pub processes: Vec<ProcessLive>,
}

/// Replaces `name` in `dir` with `value` as JSON, whole: written aside, then renamed.
pub fn write(dir: &RunDir, name: &str, value: &impl Serialize) -> io::Result<()> {
    let text = serde_json::to_vec(value).map_err(io::Error::other)?;
    let aside = dir.root().join(format!(".{name}.{}", std::process::id()));
    write_private(&aside, &text)?;
    std::fs::rename(&aside, dir.root().join(name))
}

/// `name` in `dir`, if it is there and whole.
pub fn read<T: for<'de> Deserialize<'de>>(dir: &RunDir, name: &str) -> Option<T> {
    let text = std::fs::read(dir.root().join(name)).ok()?;
    serde_json::from_slice(&text).ok()
}

/// The plant's [`LiveSink`]: hands each window to a thread of its own that writes
/// [`PlantLive`] to [`PLANT`] in `dir`, and gives the loop an emptied window back in
/// exchange, so that neither allocates once warm. The loop never waits: a window the thread
/// is not ready for is dropped (the next one replaces it a [`WINDOW`](hmas_runtime::stats::WINDOW) later).
pub fn plant_sink(dir: RunDir, model: Model) -> LiveSink {
    let agents = model.agents();
    let (full, windows) = crossbeam::channel::bounded::<Window>(1);
    let (empty, emptied) = crossbeam::channel::bounded::<Window>(2);
    let spawned = std::thread::Builder::new()
        .name("live".into())
        .spawn(move || {
            for mut w in windows {
                let _ = write(&dir, PLANT, &PlantLive::of(&model, &mut w));
                w.clear();
                let _ = empty.try_send(w);
            }
        });
    let on = spawned.is_ok();
    LiveSink(Box::new(move |w: &mut Window| {
        if !on {
            return;
        }
        // Once warm, a window the thread emptied; until then one made as roomy.
        let mut spare = emptied.try_recv().unwrap_or_else(|_| Window::new(agents));
        std::mem::swap(w, &mut spare);
        // `spare` is now the full window; if the thread is busy it is dropped.
        let _ = full.try_send(spare);
    }))
}
