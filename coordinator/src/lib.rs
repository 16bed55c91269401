//! hmas-coordinator — the hybrid automaton as a process: the runtime's coordinator
//! ([`hmas_runtime::coordinator`]: on State(k) the simulator's own `coordinator_step` with the
//! event requests that came, then the events, Mode(k + 1) and the replies) over iceoryx2
//! ([`hmas_bus::link::CoordinatorLink`]), beating to the run's supervisor every tick.

use hmas_bus::link::CoordinatorLink;
use hmas_bus::process::{Common, Loaded};
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::LinkError;

/// The coordinator process: joins the run, opens its ports, announces itself, and decides on
/// every state until the horizon or a stop; `on_tick` sees each tick decided.
pub fn run(
    common: &Common,
    loaded: &Loaded,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), LinkError> {
    let model = &loaded.model;
    let mut task = CoordinatorTask::new(model);
    let open = || {
        let (_run, bus) = common.connect("coordinator", model.agents())?;
        CoordinatorLink::open(bus, common.waiting())
    };
    let mut link = open()?;
    let end = hmas_runtime::coordinator::run(&mut link, &mut task, &mut |k| {
        on_tick(k);
        hmas_bus::liveness::progress(k);
    });
    hmas_bus::liveness::done();
    end
}
