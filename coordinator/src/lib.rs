//! hmas-coordinator — the hybrid automaton as a process: the runtime's coordinator
//! ([`hmas_runtime::coordinator`]: on State(k) the simulator's own `coordinator_step` with the
//! event requests that came, then the events, Mode(k + 1) and the replies) over the run's link
//! ([`hmas_links::Args::over`]), beating to the run's supervisor every tick.

use hmas_links::Args;
use hmas_plumbing::{liveness, Loaded};
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::ports::{ProcessLink, Role};
use hmas_runtime::LinkError;

/// The coordinator process: joins the run, opens its ports, announces itself, then decides on
/// every state until the horizon or a stop; `on_tick` sees each tick decided.
pub fn run(args: &Args, loaded: &Loaded, on_tick: &mut dyn FnMut(u64)) -> Result<(), LinkError> {
    let model = &loaded.model;
    let mut task = CoordinatorTask::new(model);
    let run = args.common.start("coordinator")?;
    let coordinator = Coordinator {
        task: &mut task,
        on_tick,
    };
    args.over(&run, model.agents(), loaded.hash, coordinator)
}

/// The coordinator's role: its ports, and its loop on them.
struct Coordinator<'a, 'm> {
    task: &'a mut CoordinatorTask<'m>,
    on_tick: &'a mut dyn FnMut(u64),
}

impl Role for Coordinator<'_, '_> {
    type Out = Result<(), LinkError>;

    fn over<L: ProcessLink>(self, link: L) -> Self::Out {
        let mut ports = link.coordinator()?;
        let on_tick = self.on_tick;
        let out = hmas_runtime::coordinator::run(&mut ports, self.task, &mut |k| {
            on_tick(k);
            liveness::progress(k);
        });
        // Done before the ports close: that may wait on a busy machine.
        liveness::done();
        out
    }
}
