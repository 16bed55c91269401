//! hmas-bench — the baselines `hmas bench` measures the runtime against.
//!
//! The runtime (agent, plant and coordinator processes over iceoryx2) is only worth its
//! complexity if it beats what one would write without it. This crate builds that "without":
//! the same lockstep protocol (docs/architecture.md, "One tick") and the same pure model
//! steps, over two ordinary transports:
//!
//! * [`threads()`] — the agent and plant loops as threads of one process over crossbeam channels
//!   (the best one can do in one address space: no serialisation, no system call on the fast
//!   path);
//! * [`uds()`] — a plant and N agent processes (`hmas-uds-agent`) over Unix domain sockets, the
//!   state serialised as a small binary frame (what a user without zero-copy would write).
//!
//! Both measure the **loop latency** of every tick k — from the moment the plant starts
//! publishing State(k) until it holds every agent's Control(k) — into an HDR histogram (ns,
//! 1 ns to 1 h, 3 significant digits), and both end with the state after the last tick, which
//! equals [`hmas_model::Simulation`]'s bit for bit (the tests check it). In both, the
//! coordinator step (`hmas_model::sim::coordinator_step`) runs on the plant's thread after the
//! controls are in, outside the measured latency: it is not part of what the transport costs.
//!
//! For real time the floor is the machine itself: [`probe()`] counts how often each CPU stops
//! running a busy thread for longer than the deadline (a vCPU descheduled by the hypervisor).
//!
//! Either baseline takes the user's [`WaitStrategy`] (how every waiting side spends the time
//! until its input is there) and a [`Placement`] (which CPUs the plant and each agent may run
//! on): on the 2-vCPU machine this project measures on, those two decide the latency.

use std::time::Duration;

use hmas_bus::wait::WaitStrategy;
use hmas_model::Vec3;
use nix::sched::CpuSet;

pub mod stalls;
pub mod threads;
pub mod uds;
pub mod uds_agent;
pub mod wire;

pub use stalls::{probe, Stalls};
pub use threads::threads;
pub use uds::{uds, uds_with_agent};

/// What one baseline run measured.
#[derive(Debug)]
pub struct Baseline {
    /// The loop latency of every tick after the warm-up, ns (bounds 1 ns to 1 h, 3 significant
    /// digits). Ticks are counted from 0; tick k is recorded when `k >= warmup`.
    pub hist: hdrhistogram::Histogram<u64>,
    /// Ticks run (each with its controls collected and integrated), warm-up included.
    pub ticks: u64,
    /// Wall-clock seconds from the start of tick 0 to the end of the last tick (set-up —
    /// spawning threads or processes, connecting — and tear-down excluded).
    pub seconds: f64,
    /// State(`ticks`): the positions after the last tick, agent order.
    pub final_x: Vec<Vec3>,
    /// Set when State(k + 1) would not have been finite (the tick of that state): the run
    /// stopped at k, as [`hmas_model::Simulation`] does, and `final_x` is State(k).
    pub diverged_at: Option<u64>,
}

/// How to run a baseline.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Run at most this many ticks (fewer when the scenario's horizon is shorter).
    pub ticks: u64,
    /// The first `warmup` ticks are run but not recorded in the histogram.
    pub warmup: u64,
    /// How every waiting side (the plant for controls, each agent for its state) waits.
    pub wait: WaitStrategy,
    /// How long any one wait may last before the run fails (a dead or stuck peer). For
    /// [`uds()`] it also bounds connecting the agents and their exit.
    pub timeout: Duration,
}

impl Default for Settings {
    /// The whole horizon, 100 warm-up ticks (as the runtime's plant), blocking waits, 10 s.
    fn default() -> Self {
        Self {
            ticks: u64::MAX,
            warmup: 100,
            wait: WaitStrategy::Block,
            timeout: Duration::from_secs(10),
        }
    }
}

/// Where each role may run: called with `"plant"` and `"agent-<i>"` (i from 0, the index
/// `agent_control` takes), it returns the CPUs that role may use, or `None` for wherever the
/// scheduler puts it. Applied with `sched_setaffinity`: to the thread itself ([`threads()`]) or
/// to the child process right after it is spawned ([`uds()`]; the uds plant runs on a thread of
/// its own, pinned the same way, so the caller's thread keeps its affinity).
pub type Placement = dyn Fn(&str) -> Option<Vec<usize>> + Sync;

/// A [`Placement`] that pins nothing: `threads(&model, &settings, &unpinned)`.
pub fn unpinned(_role: &str) -> Option<Vec<usize>> {
    None
}

/// The role name of agent `i` as [`Placement`] sees it.
pub fn agent_role(i: usize) -> String {
    format!("agent-{i}")
}

/// The role name of the plant as [`Placement`] sees it.
pub const PLANT_ROLE: &str = "plant";

/// The CPU set of `role`, checked (`None`: unpinned).
pub(crate) fn cpu_set(
    place: &Placement,
    role: &str,
) -> Result<Option<(Vec<usize>, CpuSet)>, String> {
    let Some(cpus) = place(role) else {
        return Ok(None);
    };
    if cpus.is_empty() {
        return Err(format!(
            "placement of {role}: an empty CPU list (use None to leave it unpinned)"
        ));
    }
    let mut set = CpuSet::new();
    for &c in &cpus {
        set.set(c).map_err(|_| {
            format!(
                "placement of {role}: CPU {c} is beyond what this system supports (at most {})",
                CpuSet::count() - 1
            )
        })?;
    }
    Ok(Some((cpus, set)))
}

/// Pins `pid` (0: the calling thread) to `set`.
pub(crate) fn pin(pid: i32, role: &str, cpus: &[usize], set: &CpuSet) -> Result<(), String> {
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(pid), set)
        .map_err(|e| format!("cannot pin {role} to CPUs {cpus:?}: {e}"))
}

/// The ticks a run of `model` with `s` takes: `s.ticks`, at most the horizon.
pub(crate) fn ticks_of(model: &hmas_model::Model, s: &Settings) -> u64 {
    s.ticks.min(model.ticks)
}

/// Collects the loop latency of every tick.
pub(crate) struct Meter {
    hist: hdrhistogram::Histogram<u64>,
    warmup: u64,
}

impl Meter {
    pub(crate) fn new(warmup: u64) -> Result<Self, String> {
        let hist = hdrhistogram::Histogram::new_with_bounds(1, 3_600_000_000_000, 3)
            .map_err(|e| format!("histogram: {e}"))?;
        Ok(Self { hist, warmup })
    }

    /// Tick `k` took `loop_ns`.
    #[inline]
    pub(crate) fn record(&mut self, k: u64, loop_ns: u64) {
        if k >= self.warmup {
            self.hist.saturating_record(loop_ns.max(1));
        }
    }

    pub(crate) fn into_hist(self) -> hdrhistogram::Histogram<u64> {
        self.hist
    }
}

/// Whether every coordinate of `x` is finite.
pub(crate) fn finite(x: &[Vec3]) -> bool {
    x.iter().all(|p| p.iter().all(|c| c.is_finite()))
}
