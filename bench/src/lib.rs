//! hmas-bench — the baselines `hmas bench` measures the runtime against.
//!
//! The runtime (agent, plant and coordinator processes over iceoryx2) is only worth its
//! complexity if it beats what one would write without it. `hmas bench` measures it against
//! the same program over two other links: the processes of `hmas run --link uds` (Unix domain
//! sockets, `hmas-uds`), which the supervisor runs as it runs the real one, and
//! [`threads()`], built here: the runtime's own tasks (`hmas_runtime::{plant, coordinator,
//! agent}::run`) as threads of one process over the runtime's threads link
//! (`hmas_runtime::threads`: crossbeam channels, no serialisation, no system call unless a
//! thread blocks). The very program `hmas run` runs, over other transports: `hmas bench`
//! compares transports.
//!
//! [`threads()`] reports what the runtime's plant reports ([`LoopStats`]): the **loop
//! latency** of every tick k — from the moment the plant starts publishing State(k) until it
//! holds every agent's Control(k) — over every tick after the runtime's warm-up
//! ([`hmas_runtime::stats::WARMUP`]), the horizon's tick included, and the agents' wake-up and
//! reply times. It ends with the state at the horizon, which equals
//! [`hmas_model::Simulation`]'s bit for bit (the tests check it).
//!
//! For real time the floor is the machine itself: [`probe()`] counts how often each CPU stops
//! running a busy thread for longer than the deadline (a vCPU descheduled by the hypervisor).
//!
//! The baseline takes the user's [`WaitStrategy`] (how every waiting side spends the time
//! until its input is there) and a [`Placement`] (which CPUs each role may run on): on the
//! 2-vCPU machine this project measures on, those two decide the latency.

use std::time::Duration;

use hmas_model::Vec3;
use hmas_runtime::agent::AgentError;
use hmas_runtime::plant::End;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::{LinkError, LoopStats};
use nix::sched::CpuSet;

pub mod netns;
pub mod scenario;
pub mod stalls;
pub mod threads;

pub use stalls::{probe, Stalls};
pub use threads::threads;

/// Why a baseline did not run to its end.
#[derive(Debug, thiserror::Error)]
pub enum BenchError {
    /// No valid scenario of the asked size ([`scenario::generate`]).
    #[error("{0}")]
    Scenario(String),
    /// A placement gave a role no CPU.
    #[error("placement of {role}: an empty CPU list (use None to leave it unpinned)")]
    EmptyPlacement {
        /// The role.
        role: String,
    },
    /// A placement named a CPU no CPU set can hold.
    #[error("placement of {role}: CPU {cpu} is beyond what this system supports (at most {max})")]
    NoSuchCpu {
        /// The role.
        role: String,
        /// The CPU.
        cpu: usize,
        /// The highest CPU a set can hold.
        max: usize,
    },
    /// The kernel refused the placement (`sched_setaffinity`).
    #[error("cannot pin {role} to CPUs {cpus:?}: {source}")]
    Pin {
        /// The role.
        role: String,
        /// Its CPUs.
        cpus: Vec<usize>,
        /// Why.
        source: nix::errno::Errno,
    },
    /// A role's thread could not be started.
    #[error("cannot start the thread of {role}: {source}")]
    Spawn {
        /// The role.
        role: String,
        /// Why.
        source: std::io::Error,
    },
    /// A role's thread panicked.
    #[error("the thread of {role} panicked")]
    Panicked {
        /// The role.
        role: String,
    },
    /// The plant's or the coordinator's link failed.
    #[error("{role}: {source}")]
    Link {
        /// The role.
        role: String,
        /// Why.
        source: LinkError,
    },
    /// An agent stopped short of the horizon.
    #[error("{role}: {source}")]
    Agent {
        /// The role.
        role: String,
        /// Why.
        source: AgentError,
    },
}

/// What one baseline run measured.
#[derive(Debug)]
pub struct Baseline {
    /// The plant's figures, as the runtime's plant measures them.
    pub stats: LoopStats,
    /// The state the run ended with: State(horizon), or the last finite one.
    pub final_x: Vec<Vec3>,
    /// How it ended: at the horizon, or because State(k + 1) would not have been finite
    /// ([`End::Diverged`] with k + 1; `final_x` is then State(k), as
    /// [`hmas_model::Simulation`] stops).
    pub end: End,
}

/// How to run a baseline.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// The horizon: the run ends at State(`ticks`) (sooner when the scenario's horizon is
    /// shorter), so it runs `ticks + 1` loops, the first
    /// [`WARMUP`](hmas_runtime::stats::WARMUP) of them unmeasured — what the runtime's plant
    /// does with a scenario of this horizon.
    pub ticks: u64,
    /// How every waiting side (the plant for controls, each agent for its state) waits.
    pub wait: WaitStrategy,
    /// How long any one wait may last before the run fails (a dead or stuck peer).
    pub timeout: Duration,
}

impl Default for Settings {
    /// The whole horizon, blocking waits, 10 s.
    fn default() -> Self {
        Self {
            ticks: u64::MAX,
            wait: WaitStrategy::Block,
            timeout: Duration::from_secs(10),
        }
    }
}

/// Where each role may run: called with [`PLANT_ROLE`], [`COORDINATOR_ROLE`] and
/// `"agent-<i>"` ([`agent_role`]; i from 0, the index `agent_control` takes) — the names
/// `hmas run` places its processes by — it returns the CPUs that role may use, or `None` for
/// wherever the scheduler puts it. Applied with `sched_setaffinity` to the role's thread. The
/// caller's thread keeps its affinity.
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

/// The role name of the coordinator as [`Placement`] sees it.
pub const COORDINATOR_ROLE: &str = "coordinator";

/// A role's CPUs and their set.
pub(crate) type CpuPlace = (Vec<usize>, CpuSet);

/// The CPU set of `role`, checked (`None`: unpinned).
pub(crate) fn cpu_set(place: &Placement, role: &str) -> Result<Option<CpuPlace>, BenchError> {
    let Some(cpus) = place(role) else {
        return Ok(None);
    };
    if cpus.is_empty() {
        return Err(BenchError::EmptyPlacement { role: role.into() });
    }
    let mut set = CpuSet::new();
    for &cpu in &cpus {
        set.set(cpu).map_err(|_| BenchError::NoSuchCpu {
            role: role.into(),
            cpu,
            max: CpuSet::count() - 1,
        })?;
    }
    Ok(Some((cpus, set)))
}

/// Pins `pid` (0: the calling thread) to `place` (`None`: leaves it where it is).
pub(crate) fn pin(pid: i32, role: &str, place: &Option<CpuPlace>) -> Result<(), BenchError> {
    let Some((cpus, set)) = place else {
        return Ok(());
    };
    nix::sched::sched_setaffinity(nix::unistd::Pid::from_raw(pid), set).map_err(|source| {
        BenchError::Pin {
            role: role.into(),
            cpus: cpus.clone(),
            source,
        }
    })
}
