//! hmas-agent — one agent process: waits for State(k) (which carries Mode(k)), computes its
//! control with [`hmas_model::sim::agent_control`] — the very function the reference simulator
//! calls — reading the shared state slice in place, and publishes Control(k).
//!
//! [`AgentTask`] is the agent without the transport (one state in, one control out), so tests
//! drive it directly; [`run`] is the process loop around it.

use hmas_bus::frames::{now_ns, positions, AgentState, Control, StateHeader};
use hmas_bus::process::{hex, Common, Loaded};
use hmas_bus::services::Ready;
use hmas_bus::BusError;
use hmas_model::sim::agent_control;
use hmas_model::Model;

/// Why an agent stopped short of the horizon.
#[derive(Debug, thiserror::Error)]
pub enum AgentError {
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
    /// A state slice that does not hold N agents.
    #[error("a state of {got} agents, the scenario has {want}")]
    WrongSize {
        /// Agents in the slice.
        got: usize,
        /// N.
        want: usize,
    },
    /// The bus failed.
    #[error(transparent)]
    Bus(#[from] BusError),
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
    pub fn new(model: &'m Model, index: usize, hash: [u8; 32]) -> Result<Self, String> {
        if index >= model.agents() {
            return Err(format!(
                "--index {index}: the scenario has {} agents (0 to {})",
                model.agents(),
                model.agents() - 1
            ));
        }
        Ok(Self { model, index, hash })
    }

    /// The control for one state: `None` when the state says the run is over.
    pub fn process(
        &self,
        header: &StateHeader,
        states: &[AgentState],
    ) -> Result<Option<Control>, AgentError> {
        if header.scenario_hash != self.hash {
            return Err(AgentError::OtherScenario {
                plant: hex(&header.scenario_hash),
                own: hex(&self.hash),
            });
        }
        if header.stopped() {
            return Ok(None);
        }
        if states.len() != self.model.agents() {
            return Err(AgentError::WrongSize {
                got: states.len(),
                want: self.model.agents(),
            });
        }
        let c = agent_control(
            self.model,
            self.index,
            positions(states),
            header.t,
            header.formation as usize,
            header.coupling as usize,
        );
        Ok(Some(Control::new(header.tick, self.index as u32, &c)))
    }

    /// Whether `tick` is the last one (the horizon): the agent ends after its control.
    pub fn is_last(&self, tick: u64) -> bool {
        tick >= self.model.ticks
    }
}

/// The agent process: joins the run, opens its ports, announces itself, then answers every
/// state until the horizon or a stop; `on_tick` sees each tick answered (tests count there).
pub fn run(
    common: &Common,
    index: usize,
    loaded: &Loaded,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), AgentError> {
    let task = AgentTask::new(&loaded.model, index, loaded.hash)
        .map_err(|e| BusError::Startup(e.to_string()))?;
    let (_run, bus) = common.connect(&format!("agent-{index}"), loaded.model.agents())?;
    let control = bus.control_publisher()?;
    let control_ready = bus.notifier(Ready::Control)?;
    let state_ready = bus.listener(Ready::State)?;
    let states = bus.state_subscriber()?;
    bus.announce()?;
    let (wait, timeout) = (common.wait, common.timeout());
    let notify = wait.may_block();
    let realtime = common.mode == hmas_bus::process::LoopMode::Realtime;
    loop {
        let mut sample = wait.wait_for(&state_ready, timeout, "state", || states.receive())?;
        // In real time only the newest state is worth answering: an agent that joined late
        // (started again, or the state's history) or was descheduled catches up at once.
        if realtime {
            while let Some(newer) = states
                .receive()
                .map_err(|e| BusError::ice("receive state", e))?
            {
                sample = newer;
            }
        }
        let woke_ns = now_ns();
        let Some(mut c) = task.process(sample.user_header(), sample.payload())? else {
            return Ok(());
        };
        (c.woke_ns, c.sent_ns) = (woke_ns, now_ns());
        control
            .send_copy(c)
            .map_err(|e| BusError::ice("send control", e))?;
        if notify {
            control_ready
                .notify()
                .map_err(|e| BusError::ice("notify control.ready", e))?;
        }
        on_tick(c.tick);
        hmas_bus::liveness::progress(c.tick);
        if task.is_last(c.tick) {
            return Ok(());
        }
    }
}
