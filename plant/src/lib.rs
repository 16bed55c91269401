//! hmas-plant — the plant process: the runtime's plant ([`hmas_runtime::plant`]: it owns the
//! state, paces the ticks — a barrier in lockstep, a period with a deadline in real time — and
//! integrates with the simulator's own step) over iceoryx2 ([`hmas_bus::link::PlantLink`]),
//! beating to the run's supervisor every tick and leaving its loop figures in the run's
//! directory for `hmas run`.

use hmas_bus::link::PlantLink;
use hmas_bus::process::{Common, Loaded};
use hmas_runtime::plant::{End, Pacing, PlantTask};
use hmas_runtime::LinkError;

/// The plant process: joins the run, waits until its `readers` (the processes that read
/// `state`) have announced that their ports are up, then runs to the horizon, a divergence or
/// a stop. `on_tick` sees each tick whose controls are in.
pub fn run(
    common: &Common,
    loaded: &Loaded,
    readers: usize,
    pacing: Pacing,
    on_tick: &mut dyn FnMut(u64),
) -> Result<End, LinkError> {
    let model = &loaded.model;
    let mut task = PlantTask::new(model, loaded.hash);
    let (joined, bus) = common.connect("plant", model.agents())?;
    let mut link = PlantLink::open(bus, common.waiting())?;
    let (end, stats) = hmas_runtime::plant::run(
        &mut link,
        &mut task,
        readers,
        pacing,
        common.timeout(),
        &mut |k| {
            on_tick(k);
            hmas_bus::liveness::progress(k);
        },
    );
    hmas_bus::liveness::done();
    let _ = joined.dir().write_stats(&stats);
    end
}
