//! Agent i: on State(k) it computes its control with [`hmas_model::sim::agent_control`] — the
//! very function the reference simulator calls — reading the positions in place, and sends
//! Control(k). [`AgentTask`] is one state in, one control out, with no transport; [`run`] is
//! the loop of a host of one or more agents over any [`AgentPorts`]: each state is read once
//! and every hosted agent answers it, so K agents in a process cost one wake-up a tick, not K
//! (the context switches of N + 2 processes on two CPUs are what bounds a run's tick), and
//! each pair of hosted agents is computed once ([`hmas_model::sim::controls_of`], bit for bit
//! the same controls).

use crate::msg::{now_ns, Control, StateHeader};
use crate::ports::{AgentPorts, LinkError};
use hmas_model::sim::{agent_control, controls_of, AgentControl};
use hmas_model::{Model, Vec3};
use std::ops::Range;
use std::time::Duration;

/// Why an agent stopped short of the horizon.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
    /// The index is not one of the scenario's agents.
    #[error("--index {index}: the scenario has {agents} agents (0 to {})", agents - 1)]
    NoSuchAgent {
        /// The index asked for.
        index: usize,
        /// N.
        agents: usize,
    },
    /// The plant runs another scenario.
    #[error(
        "the plant runs another scenario (sha256 {plant}) than this agent loaded (sha256 {own}): \
         refusing to run"
    )]
    OtherScenario {
        /// The plant's hash, hex.
        plant: String,
        /// This agent's, hex.
        own: String,
    },
    /// A state that does not hold N agents.
    #[error("a state of {got} agents, the scenario has {want}")]
    WrongSize {
        /// Agents in the state.
        got: usize,
        /// N.
        want: usize,
    },
    /// A host given agents that do not follow one another.
    #[error("a host runs consecutive agents, not {0}")]
    Scattered(String),
    /// The link failed.
    #[error(transparent)]
    Link(#[from] LinkError),
}

/// The hosts of `n` agents, `k` to a process (the last may hold fewer): `0..k`, `k..2k`, ….
pub fn hosts(n: usize, k: usize) -> Vec<Range<usize>> {
    let k = k.max(1);
    (0..n).step_by(k).map(|a| a..(a + k).min(n)).collect()
}

/// The name of the process hosting `agents` in a run: `agent-3` for one, `agents-0-3` for
/// several (first and last).
pub fn host_name(agents: &Range<usize>) -> String {
    match agents.len() {
        1 => format!("agent-{}", range_text(agents)),
        _ => format!("agents-{}", range_text(agents)),
    }
}

/// Agents as the command line writes them (`hmas-agent --index`, `hmas run --hosts`): `3` for
/// one, `0-3` for agents 0 to 3.
pub fn range_text(agents: &Range<usize>) -> String {
    match agents.len() {
        1 => agents.start.to_string(),
        _ => format!("{}-{}", agents.start, agents.end.saturating_sub(1)),
    }
}

/// Agents written otherwise than [`range_text`] writes them.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum RangeError {
    /// A part that is no agent index.
    #[error("`{part}` is no agent index (expected `3` or `0-3`)")]
    NoIndex {
        /// The part, as written.
        part: String,
    },
    /// A range whose last agent comes before its first.
    #[error("`{range}` ends before it starts")]
    Backwards {
        /// The range, as written.
        range: String,
    },
}

/// The agents `s` names as [`range_text`] writes them; the error says what is wrong with it.
pub fn parse_range(s: &str) -> Result<Range<usize>, RangeError> {
    let number = |t: &str| {
        t.trim()
            .parse::<usize>()
            .map_err(|_| RangeError::NoIndex { part: t.to_owned() })
    };
    let (first, last) = match s.split_once('-') {
        Some((a, b)) => (number(a)?, number(b)?),
        None => (number(s)?, number(s)?),
    };
    if last < first {
        let range = s.to_owned();
        return Err(RangeError::Backwards { range });
    }
    Ok(first..last + 1)
}

/// A hash as hex, for messages.
pub fn hex(hash: &[u8; 32]) -> String {
    hash.iter().map(|b| format!("{b:02x}")).collect()
}

/// Agent i, free of any transport.
#[derive(Debug)]
pub struct AgentTask<'m> {
    model: &'m Model,
    index: usize,
    hash: [u8; 32],
}

impl<'m> AgentTask<'m> {
    /// Agent `index` (0-based) of `model`, whose scenario text hashes to `hash`.
    pub fn new(model: &'m Model, index: usize, hash: [u8; 32]) -> Result<Self, AgentError> {
        if index >= model.agents() {
            return Err(AgentError::NoSuchAgent {
                index,
                agents: model.agents(),
            });
        }
        Ok(Self { model, index, hash })
    }

    /// Which agent this is (0-based).
    pub fn index(&self) -> usize {
        self.index
    }

    /// The control for one state: `None` when the state says the run is over.
    pub fn process(&self, header: &StateHeader, x: &[Vec3]) -> Result<Option<Control>, AgentError> {
        if !self.answers(header, x)? {
            return Ok(None);
        }
        let c = agent_control(
            self.model,
            self.index,
            x,
            header.t,
            header.formation as usize,
            header.coupling as usize,
        );
        Ok(Some(Control::new(header.tick, self.index as u32, &c)))
    }

    /// Whether a state is one to answer (`false`: it says the run is over); an error when it
    /// is not one of this agent's scenario.
    fn answers(&self, header: &StateHeader, x: &[Vec3]) -> Result<bool, AgentError> {
        if header.scenario_hash != self.hash {
            return Err(AgentError::OtherScenario {
                plant: hex(&header.scenario_hash),
                own: hex(&self.hash),
            });
        }
        if header.stopped() {
            return Ok(false);
        }
        if x.len() != self.model.agents() {
            return Err(AgentError::WrongSize {
                got: x.len(),
                want: self.model.agents(),
            });
        }
        Ok(true)
    }

    /// Whether `tick` is the last one (the horizon): the agent ends after its control.
    pub fn is_last(&self, tick: u64) -> bool {
        tick >= self.model.ticks
    }
}

/// A law of one agent of your own: its control on each state it answers (docs/protocol.md;
/// the paper's law is [`agent_control`]). A closure `FnMut(&StateHeader, &[Vec3]) ->
/// AgentControl` is one.
pub trait Law {
    /// The control on State(k): its header (tick, time, the mode in force) and the N
    /// positions. The plant holds `coupling + u + c_i w` over the tick, so a law of its own
    /// may put its whole command in `u`.
    fn control(&mut self, header: &StateHeader, x: &[Vec3]) -> AgentControl;
}

impl<F: FnMut(&StateHeader, &[Vec3]) -> AgentControl> Law for F {
    fn control(&mut self, header: &StateHeader, x: &[Vec3]) -> AgentControl {
        self(header, x)
    }
}

/// The loop of one agent, `task`'s, answering with `law` instead of the paper's: every
/// state until the horizon or the end of the run, checked as [`run`] checks it; `newest`
/// (real time) answers the newest state that came; `on_tick` sees each tick answered.
pub fn run_law(
    ports: &mut impl AgentPorts,
    task: &AgentTask,
    law: &mut impl Law,
    newest: bool,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), AgentError> {
    loop {
        let control = ports.state(newest, |(h, x)| {
            let woke_ns = now_ns();
            if !task.answers(h, x)? {
                return Ok(None);
            }
            let mut c = Control::new(h.tick, task.index as u32, &law.control(h, x));
            c.woke_ns = woke_ns;
            Ok::<_, AgentError>(Some(c))
        })??;
        let Some(mut c) = control else {
            return Ok(());
        };
        c.sent_ns = now_ns();
        ports.controls(std::slice::from_ref(&c))?;
        on_tick(c.tick);
        if task.is_last(c.tick) {
            await_final(ports, newest);
            return Ok(());
        }
    }
}

/// How long an agent that answered the horizon waits for the plant's final frame.
pub const FINAL_WAIT: Duration = Duration::from_secs(1);

/// After the horizon's control: waits at most [`FINAL_WAIT`] for the plant's final frame,
/// which follows once the plant holds every control of the horizon, so that this process's
/// exit takes no CPU from an agent still answering or from the plant. (Measured, real time at
/// 100 Hz with four agent processes on two CPUs: the horizon's tick came after its deadline in
/// every run, as the first agents to answer tore their processes down; BENCHMARKS.md, "Agents
/// from outside".) Whatever ends the wait — the frame, the bound, a stop, a plant gone — ends
/// it: the horizon was answered. (A host across machines never sees the frame: its bridge ends
/// at the horizon.)
fn await_final(ports: &mut impl AgentPorts, newest: bool) {
    ports.set_timeout(FINAL_WAIT);
    let _ = ports.state(newest, |(h, _)| h.tick);
}

/// The loop of a host of `tasks` (one or more consecutive agents of one run, as [`hosts`]
/// makes them): answers every state until the horizon or the end of the run; `newest` (real
/// time) answers the newest state that came; `on_tick` sees each tick answered.
pub fn run(
    ports: &mut impl AgentPorts,
    tasks: &[AgentTask],
    newest: bool,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), AgentError> {
    let Some(first) = tasks.first() else {
        return Ok(());
    };
    let agents = first.index..first.index + tasks.len();
    if tasks.iter().zip(agents.clone()).any(|(t, i)| t.index != i) {
        let indices: Vec<String> = tasks.iter().map(|t| t.index.to_string()).collect();
        return Err(AgentError::Scattered(indices.join(", ")));
    }
    let mut computed = vec![AgentControl::default(); agents.len()];
    let mut controls = Vec::with_capacity(agents.len());
    loop {
        controls.clear();
        let woke_ns = ports.state(newest, |(h, x)| {
            let woke_ns = now_ns();
            if !first.answers(h, x)? {
                return Ok(None);
            }
            let (formation, coupling) = (h.formation as usize, h.coupling as usize);
            controls_of(
                first.model,
                x,
                h.t,
                formation,
                coupling,
                agents.clone(),
                &mut computed,
            );
            let each = agents.clone().zip(&computed);
            controls.extend(each.map(|(i, c)| Control::new(h.tick, i as u32, c)));
            Ok::<_, AgentError>(Some(woke_ns))
        })??;
        let Some(woke_ns) = woke_ns else {
            return Ok(());
        };
        let sent_ns = now_ns();
        for c in &mut controls {
            (c.woke_ns, c.sent_ns) = (woke_ns, sent_ns);
        }
        ports.controls(&controls)?;
        let tick = controls[0].tick;
        on_tick(tick);
        if first.is_last(tick) {
            await_final(ports, newest);
            return Ok(());
        }
    }
}
