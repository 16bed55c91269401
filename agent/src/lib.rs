//! hmas-agent — one agent process: the runtime's agent ([`hmas_runtime::agent`]: on State(k)
//! the simulator's own `agent_control`, then Control(k)) over iceoryx2
//! ([`hmas_bus::link::AgentLink`]), beating to the run's supervisor every tick.

use hmas_bus::link::AgentLink;
use hmas_bus::process::{Common, Loaded, LoopMode};
use hmas_runtime::agent::{AgentError, AgentTask};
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
    let open = || {
        let (_run, bus) = common.connect(&format!("agent-{index}"), loaded.model.agents())?;
        AgentLink::open(bus, common.waiting())
    };
    let mut link = open().map_err(LinkError::from)?;
    let newest = common.mode == LoopMode::Realtime;
    let end = hmas_runtime::agent::run(&mut link, &task, newest, &mut |k| {
        on_tick(k);
        hmas_bus::liveness::progress(k);
    });
    hmas_bus::liveness::done();
    end
}
