//! The in-process baseline: the plant and N agents as threads of one process, over crossbeam
//! channels — what the lockstep loop costs with no process boundary, no serialisation and no
//! system call unless a thread blocks.
//!
//! State fan-out: one bounded channel (capacity 1) per agent, carrying an
//! `Arc<StateMsg>` — one state shared by every agent, as the runtime's one iceoryx2 state
//! sample is, instead of N copies of N positions (O(N²) bytes a tick). Every agent drops its
//! `Arc` *before* it sends its control, so once the plant holds all N controls its `Arc` is
//! unique again and it writes State(k + 1) into the same buffer (`Arc::get_mut`): no
//! allocation per tick. Controls come back over one bounded channel of capacity N.
//!
//! Wait strategies ([`WaitStrategy`]), for the plant waiting for controls and each agent
//! waiting for its state alike: `Block` = `recv_timeout`; `Spin` = a `try_recv` busy loop;
//! `Yield` = `try_recv` and `std::thread::yield_now` between tries; `SpinThenBlock { spins }`
//! = `spins` × `try_recv`, then `recv_timeout`.
//!
//! The coordinator step runs on the plant's thread (after the controls are in, outside the
//! measured latency). The plant runs on a scoped thread of its own, not the caller's, so that
//! pinning it leaves the caller's affinity alone.

use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam::channel::{bounded, unbounded, Receiver, RecvTimeoutError, Sender, TryRecvError};
use hmas_bus::wait::WaitStrategy;
use hmas_model::automaton::ModeState;
use hmas_model::sim::{agent_control, coordinator_step, plant_step, AgentControl};
use hmas_model::{Model, Vec3};

use crate::PLANT_ROLE;
use crate::{agent_role, cpu_set, finite, pin, ticks_of, Baseline, Meter, Placement, Settings};

/// State(k) as the plant hands it to every agent.
#[derive(Debug)]
struct StateMsg {
    tick: u64,
    t: f64,
    formation: usize,
    coupling: usize,
    x: Vec<Vec3>,
}

/// Control(k) of one agent.
#[derive(Clone, Copy, Debug)]
struct ControlMsg {
    tick: u64,
    agent: usize,
    control: AgentControl,
}

/// Why a wait ended without a value.
enum WaitErr {
    Timeout,
    Disconnected,
}

/// Waits for one message on `rx` the way `wait` says, at most `timeout`.
fn recv<T>(rx: &Receiver<T>, wait: WaitStrategy, timeout: Duration) -> Result<T, WaitErr> {
    let blocking = |rx: &Receiver<T>, left: Duration| {
        rx.recv_timeout(left).map_err(|e| match e {
            RecvTimeoutError::Timeout => WaitErr::Timeout,
            RecvTimeoutError::Disconnected => WaitErr::Disconnected,
        })
    };
    match wait {
        WaitStrategy::Block => blocking(rx, timeout),
        WaitStrategy::Spin => {
            let start = Instant::now();
            loop {
                // Reading the clock costs ~25 ns; look at it only every 256 tries.
                for _ in 0..256 {
                    match rx.try_recv() {
                        Ok(v) => return Ok(v),
                        Err(TryRecvError::Empty) => core::hint::spin_loop(),
                        Err(TryRecvError::Disconnected) => return Err(WaitErr::Disconnected),
                    }
                }
                if start.elapsed() > timeout {
                    return Err(WaitErr::Timeout);
                }
            }
        }
        WaitStrategy::Yield => {
            let start = Instant::now();
            loop {
                match rx.try_recv() {
                    Ok(v) => return Ok(v),
                    Err(TryRecvError::Empty) => {}
                    Err(TryRecvError::Disconnected) => return Err(WaitErr::Disconnected),
                }
                if start.elapsed() > timeout {
                    return Err(WaitErr::Timeout);
                }
                std::thread::yield_now();
            }
        }
        WaitStrategy::SpinThenBlock { spins } => {
            let start = Instant::now();
            for _ in 0..spins {
                match rx.try_recv() {
                    Ok(v) => return Ok(v),
                    Err(TryRecvError::Empty) => core::hint::spin_loop(),
                    Err(TryRecvError::Disconnected) => return Err(WaitErr::Disconnected),
                }
            }
            blocking(rx, timeout.saturating_sub(start.elapsed()))
        }
    }
}

/// Agent `i`: pins itself, says so on `ready`, then answers every state until the plant hangs
/// up (its state sender dropped).
fn agent_loop(
    model: &Model,
    i: usize,
    place: Option<(Vec<usize>, nix::sched::CpuSet)>,
    states: Receiver<Arc<StateMsg>>,
    controls: Sender<ControlMsg>,
    ready: Sender<Result<(), String>>,
    s: &Settings,
) -> Result<(), String> {
    let role = agent_role(i);
    let pinned = match &place {
        Some((cpus, set)) => pin(0, &role, cpus, set),
        None => Ok(()),
    };
    let failed = pinned.is_err();
    let _ = ready.send(pinned.clone());
    drop(ready);
    if failed {
        return pinned;
    }
    loop {
        let state = match recv(&states, s.wait, s.timeout) {
            Ok(st) => st,
            Err(WaitErr::Disconnected) => return Ok(()),
            Err(WaitErr::Timeout) => {
                return Err(format!(
                    "{role}: no state within {:?} (the plant is stuck)",
                    s.timeout
                ))
            }
        };
        let control = agent_control(model, i, &state.x, state.t, state.formation, state.coupling);
        let tick = state.tick;
        // Dropped before the control goes: the plant then owns the state alone again.
        drop(state);
        if controls
            .send(ControlMsg {
                tick,
                agent: i,
                control,
            })
            .is_err()
        {
            return Ok(());
        }
    }
}

/// The plant: waits until every agent is up (and pinned), then runs `ticks` lockstep ticks.
fn plant_loop(
    model: &Model,
    place: Option<(Vec<usize>, nix::sched::CpuSet)>,
    states: Vec<Sender<Arc<StateMsg>>>,
    controls: Receiver<ControlMsg>,
    ready: Receiver<Result<(), String>>,
    s: &Settings,
) -> Result<Baseline, String> {
    if let Some((cpus, set)) = &place {
        pin(0, PLANT_ROLE, cpus, set)?;
    }
    let n = model.agents();
    for _ in 0..n {
        match ready.recv_timeout(s.timeout) {
            Ok(r) => r?,
            Err(_) => {
                return Err(format!(
                    "the agent threads did not start within {:?}",
                    s.timeout
                ))
            }
        }
    }
    let ticks = ticks_of(model, s);
    let mut meter = Meter::new(s.warmup)?;
    let mut mode = ModeState::initial(model);
    let mut cur = Arc::new(StateMsg {
        tick: 0,
        t: 0.0,
        formation: mode.formation,
        coupling: mode.coupling,
        x: model.x0.clone(),
    });
    let mut next = model.x0.clone();
    let mut held_controls = vec![AgentControl::default(); n];
    let mut held = vec![false; n];
    let mut diverged_at = None;
    let mut run = 0;
    let start = Instant::now();
    for k in 0..ticks {
        match Arc::get_mut(&mut cur) {
            Some(st) => {
                st.tick = k;
                st.t = model.time(k);
                st.formation = mode.formation;
                st.coupling = mode.coupling;
            }
            None => return Err(format!("tick {k}: an agent still holds the previous state")),
        }
        let t0 = Instant::now();
        for (i, tx) in states.iter().enumerate() {
            tx.send(Arc::clone(&cur))
                .map_err(|_| format!("tick {k}: {} is gone", agent_role(i)))?;
        }
        held.fill(false);
        let mut waiting = n;
        while waiting > 0 {
            let c = match recv(&controls, s.wait, s.timeout) {
                Ok(c) => c,
                Err(WaitErr::Timeout) => {
                    return Err(format!(
                        "tick {k}: {waiting} control(s) missing after {:?}",
                        s.timeout
                    ))
                }
                Err(WaitErr::Disconnected) => {
                    return Err(format!("tick {k}: every agent thread is gone"))
                }
            };
            if c.tick != k || c.agent >= n || held[c.agent] {
                return Err(format!(
                    "tick {k}: unexpected control of tick {} from {}",
                    c.tick,
                    agent_role(c.agent)
                ));
            }
            held[c.agent] = true;
            held_controls[c.agent] = c.control;
            waiting -= 1;
        }
        meter.record(k, t0.elapsed().as_nanos() as u64);
        run = k + 1;
        let step = coordinator_step(model, &mode, k, &cur.x, &[]);
        plant_step(model, &cur.x, k, mode.formation, &held_controls, &mut next);
        if !finite(&next) {
            diverged_at = Some(k + 1);
            break;
        }
        mode = step.next;
        match Arc::get_mut(&mut cur) {
            Some(st) => std::mem::swap(&mut st.x, &mut next),
            None => return Err(format!("tick {k}: an agent still holds the state")),
        }
    }
    let seconds = start.elapsed().as_secs_f64();
    Ok(Baseline {
        hist: meter.into_hist(),
        ticks: run,
        seconds,
        final_x: cur.x.clone(),
        diverged_at,
    })
}

/// Runs the threads baseline on `model`: at most `s.ticks` lockstep ticks with `s.wait`, the
/// plant and every agent on a thread of its own, placed by `place`.
pub fn threads(model: &Model, s: &Settings, place: &Placement) -> Result<Baseline, String> {
    let n = model.agents();
    let plant_place = cpu_set(place, PLANT_ROLE)?;
    let agent_places = (0..n)
        .map(|i| cpu_set(place, &agent_role(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let (control_tx, control_rx) = bounded::<ControlMsg>(n.max(1));
    let (ready_tx, ready_rx) = unbounded();
    let mut state_txs = Vec::with_capacity(n);
    std::thread::scope(|scope| {
        let mut agents = Vec::with_capacity(n);
        for (i, agent_place) in agent_places.into_iter().enumerate() {
            let (tx, rx) = bounded::<Arc<StateMsg>>(1);
            state_txs.push(tx);
            let (controls, ready) = (control_tx.clone(), ready_tx.clone());
            let spawned = std::thread::Builder::new()
                .name(agent_role(i))
                .spawn_scoped(scope, move || {
                    agent_loop(model, i, agent_place, rx, controls, ready, s)
                });
            match spawned {
                Ok(h) => agents.push(h),
                Err(e) => {
                    // Hanging up ends the agents already started.
                    state_txs.clear();
                    return Err(format!("cannot start the thread of {}: {e}", agent_role(i)));
                }
            }
        }
        drop((control_tx, ready_tx));
        let states = std::mem::take(&mut state_txs);
        let plant = std::thread::Builder::new()
            .name(PLANT_ROLE.into())
            .spawn_scoped(scope, move || {
                plant_loop(model, plant_place, states, control_rx, ready_rx, s)
            })
            .map_err(|e| format!("cannot start the plant thread: {e}"))?;
        let result = plant
            .join()
            .unwrap_or_else(|_| Err("the plant thread panicked".into()));
        let mut agent_errors = Vec::new();
        for h in agents {
            match h.join() {
                Ok(Ok(())) => {}
                Ok(Err(e)) => agent_errors.push(e),
                Err(_) => agent_errors.push("an agent thread panicked".into()),
            }
        }
        match result {
            Ok(b) if agent_errors.is_empty() => Ok(b),
            Ok(_) => Err(agent_errors.join("; ")),
            Err(e) if agent_errors.is_empty() => Err(e),
            Err(e) => Err(format!("{e} ({})", agent_errors.join("; "))),
        }
    })
}
