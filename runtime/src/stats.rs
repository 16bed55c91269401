//! The loop figures of a run: what the plant measured, in the file it leaves for `hmas run`
//! (`RunDir::write_stats`), which `hmas run --stats` and `hmas bench` report.

/// Latency percentiles, µs.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Percentiles {
    /// Median.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// 99th percentile.
    pub p99: f64,
    /// 99.9th percentile.
    pub p999: f64,
    /// The slowest.
    pub max: f64,
}

/// The percentiles of a histogram of ns, in µs.
pub fn percentiles(h: &hdrhistogram::Histogram<u64>) -> Percentiles {
    let q = |p: f64| h.value_at_quantile(p) as f64 / 1e3;
    Percentiles {
        p50: q(0.5),
        p90: q(0.9),
        p99: q(0.99),
        p999: q(0.999),
        max: h.max() as f64 / 1e3,
    }
}

/// Ticks at the start of a run left out of the percentiles (page faults, caches, first
/// wake-ups).
pub const WARMUP: u64 = 100;

/// The plant's figures of one run.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct LoopStats {
    /// Ticks run (each with its controls collected).
    pub ticks: u64,
    /// Ticks in the percentiles: all but the first [`WARMUP`] (when the run is long enough).
    pub measured: u64,
    /// Wall-clock seconds from State(0) to the end.
    pub seconds: f64,
    /// Controls replaced by the agent's previous one.
    pub missed: u32,
    /// Ticks whose deadline passed before the plant held every control (real time): some
    /// were missing at the deadline, or the plant saw them only after it.
    pub late: u32,
    /// Controls rejected.
    pub rejected: u32,
    /// The loop latency of a tick: State(k) published → every Control(k) held.
    pub loop_us: Percentiles,
    /// Per control, all agents together: State(k) published → the agent has it.
    pub wake_us: Percentiles,
    /// Per control, all agents together: the agent has State(k) → it sends Control(k)
    /// (computing the control and publishing it).
    pub reply_us: Percentiles,
    /// [`LoopStats::wake_us`] and [`LoopStats::reply_us`] of the agents from outside alone
    /// (docs/protocol.md), when the run has any; the two above are then hmas's own agents'.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub outside: Option<Outside>,
}

/// The figures of the agents from outside of a run, as their controls say them.
#[derive(Clone, Copy, Debug, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Outside {
    /// Their controls that were missing at the deadline (real time), of
    /// [`LoopStats::missed`].
    pub missed: u32,
    /// State(k) published → the agent has it.
    pub wake_us: Percentiles,
    /// The agent has State(k) → it sends Control(k).
    pub reply_us: Percentiles,
}

/// How long a [`Window`] of the plant's figures is: `hmas top` shows the last one.
pub const WINDOW: core::time::Duration = core::time::Duration::from_secs(1);

/// What the plant saw over the last [`WINDOW`] of its run, raw: the loop only pushes onto it
/// and hands it on whole ([`crate::plant::PlantTask::live`]); whoever takes it sums it up
/// (the plant process, on a thread of its own, for `hmas top`).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Window {
    /// The last tick of the window.
    pub tick: u64,
    /// Its simulated time, s.
    pub t: f64,
    /// The mode in force: formation and coupling indices.
    pub formation: u32,
    /// The coupling index.
    pub coupling: u32,
    /// The clock ([`crate::msg::now_ns`]) when the window began and ended.
    pub span_ns: (u64, u64),
    /// The loop latency of each tick of the window, ns (the first [`Window::TICKS`]).
    pub loops: Vec<u64>,
    /// Per control held in the window: its agent, its wake-up and its reply, ns (the first
    /// [`Window::controls_of`]).
    pub controls: Vec<(u32, u64, u64)>,
    /// Since the start of the run: late ticks, rejected controls, and each agent's missed
    /// controls.
    pub late: u32,
    /// Controls rejected since the start.
    pub rejected: u32,
    /// Times the formation changed since the start (the events the automaton took).
    pub switches: u32,
    /// Each agent's controls missed since the start (real time).
    pub missed: Vec<u32>,
}

impl Window {
    /// The most ticks' loop times a window holds: at a faster rate, the first ones of each
    /// window.
    pub const TICKS: usize = 16_384;

    /// The most controls' times a window of `n` agents holds: at least 256 an agent.
    pub fn controls_of(n: usize) -> usize {
        Self::TICKS.max(256 * n)
    }

    /// An empty window with room for the samples of `n` agents, so that the loop never grows
    /// it (it pushes only while there is room: [`Window::push_loop`]).
    pub fn new(n: usize) -> Self {
        Self {
            loops: Vec::with_capacity(Self::TICKS),
            controls: Vec::with_capacity(Self::controls_of(n)),
            missed: Vec::with_capacity(n),
            ..Self::default()
        }
    }

    /// Notes a tick's loop time, if there is room.
    pub fn push_loop(&mut self, ns: u64) {
        if self.loops.len() < self.loops.capacity() {
            self.loops.push(ns);
        }
    }

    /// Notes a control's agent, wake-up and reply, if there is room.
    pub fn push_control(&mut self, c: (u32, u64, u64)) {
        if self.controls.len() < self.controls.capacity() {
            self.controls.push(c);
        }
    }

    /// Empties it for the next stretch, keeping its buffers.
    pub fn clear(&mut self) {
        self.loops.clear();
        self.controls.clear();
        self.missed.clear();
    }
}
