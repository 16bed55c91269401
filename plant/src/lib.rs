//! hmas-plant — the plant process: the runtime's plant ([`hmas_runtime::plant`]: it owns the
//! state, paces the ticks — a barrier in lockstep, a period with a deadline in real time — and
//! integrates with the simulator's own step) over the run's link
//! ([`hmas_links::Args::over`]), beating to the run's supervisor every tick, leaving its
//! figures of each second in the run's directory for `hmas top` as it goes
//! ([`hmas_plumbing::live`]) and its loop figures at the end for `hmas run`.

use hmas_links::Args;
use hmas_plumbing::{liveness, Loaded};
use hmas_runtime::plant::{End, Pacing, PlantTask, Rejection};
use hmas_runtime::ports::{ProcessLink, Role};
use hmas_runtime::{LinkError, LoopStats};
use std::time::Duration;

/// The plant process: joins the run, opens its ports, waits until `readers` processes have
/// theirs, then runs the loop of [`hmas_runtime::plant::run`]; `on_tick` sees each tick whose
/// controls are in. Leaves its loop figures in the run's directory either way.
pub fn run(
    args: &Args,
    loaded: &Loaded,
    readers: usize,
    pacing: Pacing,
    on_tick: &mut dyn FnMut(u64),
) -> Result<End, LinkError> {
    let model = &loaded.model;
    let run = args.common.start("plant")?;
    // The agents from outside (docs/protocol.md), as the run's info file says.
    let outside = run.dir().info().external;
    let mut task = PlantTask::new(model, loaded.hash)
        .reporting(report, pacing.mode)
        .outside(&outside)
        .live(hmas_plumbing::live::plant_sink(
            run.dir().clone(),
            model.clone(),
        ));
    let plant = Plant {
        task: &mut task,
        readers,
        pacing,
        timeout: args.common.timeout(),
        on_tick,
    };
    let (end, stats) = args.over(&run, model.agents(), loaded.hash, plant);
    let _ = run.dir().write_stats(&stats);
    end
}

/// How often one agent's refused controls are reported at most: the supervisor acts on the
/// first; an agent that sends nothing but bad ones would otherwise flood its socket.
const REPORT_EVERY: Duration = Duration::from_secs(1);

/// Tells the supervisor of a control refused as its sender's fault (docs/protocol.md, "What
/// the plant refuses"), naming the sender as its process (`agent-1`), or no process when the
/// control names an agent the run does not have; at most every [`REPORT_EVERY`] per agent.
fn report(r: &Rejection) {
    use std::collections::BTreeMap;
    use std::sync::Mutex;
    use std::time::Instant;
    static LAST: Mutex<BTreeMap<Option<u32>, Instant>> = Mutex::new(BTreeMap::new());
    let culprit = r.culprit(usize::MAX);
    let Ok(mut last) = LAST.lock() else {
        return;
    };
    if last
        .get(&culprit)
        .is_some_and(|t| t.elapsed() < REPORT_EVERY)
    {
        return;
    }
    last.insert(culprit, Instant::now());
    let about = culprit.map_or_else(String::new, |i| {
        hmas_plumbing::external::process_name(i as usize)
    });
    liveness::report(&about, r.tick, &r.to_string());
}

/// The plant's role: its ports, and its loop on them.
struct Plant<'a, 'm> {
    task: &'a mut PlantTask<'m>,
    readers: usize,
    pacing: Pacing,
    timeout: Duration,
    on_tick: &'a mut dyn FnMut(u64),
}

impl Role for Plant<'_, '_> {
    type Out = (Result<End, LinkError>, LoopStats);

    fn over<L: ProcessLink>(self, link: L) -> Self::Out {
        let mut ports = match link.plant() {
            Ok(p) => p,
            Err(e) => return (Err(e), LoopStats::default()),
        };
        let on_tick = self.on_tick;
        let out = hmas_runtime::plant::run(
            &mut ports,
            self.task,
            self.readers,
            self.pacing,
            self.timeout,
            &mut |k, misses| {
                on_tick(k);
                liveness::misses(misses);
                liveness::progress(k);
            },
        );
        // Done before the ports close: that may wait on a busy machine (seen: 2 s in close).
        liveness::done();
        out
    }
}
