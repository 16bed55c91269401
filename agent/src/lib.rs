//! hmas-agent — one agent process: the runtime's agent ([`hmas_runtime::agent`]: on State(k)
//! the simulator's own `agent_control`, then Control(k)) over the run's link
//! ([`hmas_links::Common::over`]), beating to the run's supervisor every tick.

use hmas_bus::process::{Loaded, LoopMode};
use hmas_links::Common;
use hmas_runtime::agent::{AgentError, AgentTask};
use hmas_runtime::ports::{ProcessLink, Role};
use hmas_runtime::LinkError;

/// The agent process: joins the run, opens its ports, announces itself, then answers every
/// state until the horizon or a stop; `on_tick` sees each tick answered (tests count there).
pub fn run(
    common: &Common,
    index: usize,
    loaded: &Loaded,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), AgentError> {
    let task = AgentTask::new(&loaded.model, index, loaded.hash)?;
    let run = common
        .start(&format!("agent-{index}"))
        .map_err(LinkError::from)?;
    let agent = Agent {
        task: &task,
        newest: common.mode == LoopMode::Realtime,
        on_tick,
    };
    let end = common.over(&run, loaded.model.agents(), loaded.hash, agent);
    hmas_bus::liveness::done();
    end
}

/// The agent's role: its ports, and its loop on them.
struct Agent<'a> {
    task: &'a AgentTask<'a>,
    /// Real time: answer the newest state.
    newest: bool,
    on_tick: &'a mut dyn FnMut(u64),
}

impl Role for Agent<'_> {
    type Out = Result<(), AgentError>;

    fn over<L: ProcessLink>(self, link: L) -> Self::Out {
        let mut ports = link.agent(self.task.index())?;
        let on_tick = self.on_tick;
        hmas_runtime::agent::run(&mut ports, self.task, self.newest, &mut |k| {
            on_tick(k);
            hmas_bus::liveness::progress(k);
        })
    }
}
