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
