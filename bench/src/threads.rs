//! The in-process baseline: the runtime's own tasks — the plant
//! ([`hmas_runtime::plant::run`], lockstep), the coordinator
//! ([`hmas_runtime::coordinator::run`]) and N agents ([`hmas_runtime::agent::run`]) — each a
//! thread of one process, over the runtime's threads link ([`hmas_runtime::threads`]:
//! crossbeam channels, the states shared rather than copied). It is the program `hmas run`
//! runs with another transport under it, so against the runtime it measures what iceoryx2 and
//! the process boundary cost: no serialisation here, no system call unless a thread blocks.
//! The link waits as [`Settings::wait`] says, through the same `WaitStrategy::wait_for` as
//! every link.
//!
//! Every role runs on a scoped thread of its own, pinned as [`Placement`] says for its role
//! name; the caller's thread keeps its affinity. A role that fails (or panics) stops the link,
//! so the others end at once rather than time out; the error returned is the first one that
//! is not that stop.

use std::thread::{Scope, ScopedJoinHandle};

use hmas_model::Model;
use hmas_runtime::agent::{self, AgentError, AgentTask};
use hmas_runtime::coordinator::{self, CoordinatorTask};
use hmas_runtime::plant::{self, Pacing, PlantTask};
use hmas_runtime::threads::Link;
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;

use crate::{
    agent_role, cpu_set, pin, Baseline, BenchError, CpuPlace, Placement, Settings,
    COORDINATOR_ROLE, PLANT_ROLE,
};

/// The scenario hash the tasks agree on: one model in one process, no file to tell apart.
const HASH: [u8; 32] = [0; 32];

/// Stops the link when the thread it lives on unwinds, so that the other roles end at once.
struct StopOnPanic<'a>(&'a Waiting);

impl Drop for StopOnPanic<'_> {
    fn drop(&mut self) {
        if std::thread::panicking() {
            self.0.stop();
        }
    }
}

/// Runs `body` as `role` on the calling thread, pinned to `place`; an error (or a panic)
/// stops the link.
fn as_role<T>(
    waiting: &Waiting,
    role: &str,
    place: &Option<CpuPlace>,
    body: impl FnOnce() -> Result<T, BenchError>,
) -> Result<T, BenchError> {
    let _stop = StopOnPanic(waiting);
    let r = pin(0, role, place).and_then(|()| body());
    if r.is_err() {
        waiting.stop();
    }
    r
}

/// Starts `body` as `role` on a scoped thread of its own, pinned to `place` ([`as_role`]); a
/// thread that cannot be started stops the link.
fn start<'scope, T: Send + 'scope>(
    scope: &'scope Scope<'scope, '_>,
    waiting: &'scope Waiting,
    role: String,
    place: Option<CpuPlace>,
    body: impl FnOnce() -> Result<T, BenchError> + Send + 'scope,
) -> Result<ScopedJoinHandle<'scope, Result<T, BenchError>>, BenchError> {
    let name = role.clone();
    std::thread::Builder::new()
        .name(name.clone())
        .spawn_scoped(scope, move || as_role(waiting, &role, &place, body))
        .map_err(|source| {
            waiting.stop();
            BenchError::Spawn { role: name, source }
        })
}

/// What the thread of `role` returned (a panic is an error too).
fn join<T>(role: String, h: ScopedJoinHandle<'_, Result<T, BenchError>>) -> Result<T, BenchError> {
    h.join()
        .unwrap_or_else(|_| Err(BenchError::Panicked { role }))
}

/// Whether `e` is the stop another role's failure caused (not a cause of its own).
fn stopped(e: &BenchError) -> bool {
    matches!(
        e,
        BenchError::Link {
            source: LinkError::Interrupted,
            ..
        } | BenchError::Agent {
            source: AgentError::Link(LinkError::Interrupted),
            ..
        }
    )
}

/// The cause among the `errors` of the roles (not empty): the first that is not the stop it
/// made the others see.
fn cause(mut errors: Vec<BenchError>) -> BenchError {
    let first = errors.iter().position(|e| !stopped(e)).unwrap_or(0);
    errors.swap_remove(first)
}

/// Runs the threads baseline on `model`: the runtime's tasks to State(`s.ticks`) (at most the
/// horizon) in lockstep over the threads link waiting with `s.wait`, each role on a thread
/// of its own placed by `place` (the plant as [`PLANT_ROLE`], the coordinator as
/// [`COORDINATOR_ROLE`], agent i as [`agent_role`]`(i)`).
pub fn threads(model: &Model, s: &Settings, place: &Placement) -> Result<Baseline, BenchError> {
    // The runtime's plant runs to the model's horizon: a shorter run is a shorter model.
    let mut model = model.clone();
    model.ticks = model.ticks.min(s.ticks);
    let model = &model;
    let n = model.agents();
    let plant_place = cpu_set(place, PLANT_ROLE)?;
    let coordinator_place = cpu_set(place, COORDINATOR_ROLE)?;
    let agent_places = (0..n)
        .map(|i| cpu_set(place, &agent_role(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let Link {
        mut plant,
        mut coordinator,
        agents,
        waiting,
        ..
    } = Link::new(n, 0, Waiting::new(s.wait, s.timeout));
    let waiting = &waiting;
    let lockstep = Pacing::LOCKSTEP;
    std::thread::scope(|scope| {
        let mut roles = Vec::with_capacity(n + 1);
        let mut started = Ok(());
        for (i, (mut ports, place)) in agents.into_iter().zip(agent_places).enumerate() {
            let agent = move |source| BenchError::Agent {
                role: agent_role(i),
                source,
            };
            let body = move || {
                let task = AgentTask::new(model, i, HASH).map_err(agent)?;
                agent::run(&mut ports, std::slice::from_ref(&task), false, &mut |_| {})
                    .map_err(agent)
            };
            match start(scope, waiting, agent_role(i), place, body) {
                Ok(h) => roles.push((agent_role(i), h)),
                Err(e) => {
                    started = Err(e);
                    break;
                }
            }
        }
        if started.is_ok() {
            let body = move || {
                let mut task = CoordinatorTask::new(model);
                coordinator::run(&mut coordinator, &mut task, &mut |_| {}).map_err(|source| {
                    BenchError::Link {
                        role: COORDINATOR_ROLE.into(),
                        source,
                    }
                })
            };
            started = start(
                scope,
                waiting,
                COORDINATOR_ROLE.into(),
                coordinator_place,
                body,
            )
            .map(|h| roles.push((COORDINATOR_ROLE.into(), h)));
        }
        let result = started.and_then(|()| {
            let body = move || {
                let mut task = PlantTask::new(model, HASH);
                let readers = n + 1;
                let (end, stats) = plant::run(
                    &mut plant,
                    &mut task,
                    readers,
                    lockstep,
                    s.timeout,
                    &mut |_, _| {},
                );
                let end = end.map_err(|source| BenchError::Link {
                    role: PLANT_ROLE.into(),
                    source,
                })?;
                Ok(Baseline {
                    stats,
                    final_x: task.x().to_vec(),
                    end,
                })
            };
            let h = start(scope, waiting, PLANT_ROLE.into(), plant_place, body)?;
            join(PLANT_ROLE.into(), h)
        });
        let mut errors: Vec<BenchError> = roles
            .into_iter()
            .filter_map(|(role, h)| join(role, h).err())
            .collect();
        match result {
            Ok(b) if errors.is_empty() => Ok(b),
            Ok(_) => Err(cause(errors)),
            Err(e) => {
                errors.push(e);
                Err(cause(errors))
            }
        }
    })
}
