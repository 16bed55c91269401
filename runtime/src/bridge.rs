//! A bridge joins two links of one run, so that agents on the far link (another host's bus)
//! take part as if they were on the near one (the plant's). To the near link it is one host
//! of all the far agents ([`AgentPorts`]); to the far link it is the plant ([`PlantPorts`]).
//! It hands each state on and each tick's controls back, unchanged and in one message, so a
//! lockstep run through a bridge is bit for bit the run without one. States carry the mode
//! (formation, coupling), so the far side needs nothing else.

use crate::msg::Control;
use crate::ports::{AgentPorts, LinkError, PlantPorts};
use core::time::Duration;

/// What a bridge hands on, and how long it waits for the far agents.
#[derive(Clone, Debug)]
pub struct Bridge {
    /// How many far agents answer each state: a tick's controls are complete with as many.
    pub agents: usize,
    /// The horizon: the bridge ends after this tick's controls, as an agent does.
    pub last: u64,
    /// How long to wait for the far agents' controls of a tick.
    pub bound: Duration,
    /// Real time: hand on the newest state, and the controls that came within `bound` (the
    /// plant counts the rest missed, and takes a late one as late); lockstep waits for all.
    pub newest: bool,
}

/// Hands states from `near` to `far` and the far agents' controls back, tick by tick, until
/// the horizon or a state that stops the run, at most one control an agent in each message;
/// `on_tick` sees each tick handed on. The far
/// link's barrier ([`PlantPorts::await_peers`]) is the caller's, before `near`'s ports open,
/// so that the near plant's barrier covers the far agents.
pub fn run(
    near: &mut impl AgentPorts,
    far: &mut impl PlantPorts,
    bridge: &Bridge,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), LinkError> {
    let mut controls: Vec<Control> = Vec::with_capacity(bridge.agents);
    loop {
        let (tick, stopped) = near.state(bridge.newest, |(h, x)| {
            far.publish(h, x).map(|()| (h.tick, h.stopped()))
        })??;
        if stopped {
            return Ok(());
        }
        controls.clear();
        let mut of_tick = 0;
        let waited = far.controls(bridge.bound, |c| {
            // What the far link refuses is the far plant's to report; the near plant checks
            // what is forwarded.
            let Ok(c) = c else {
                return of_tick == bridge.agents;
            };
            // One control an agent: a late one (real time) gives way to its newer one, and one
            // sent again (a host back in the run answers the state again) counts once.
            if let Some(i) = controls.iter().position(|old| old.agent == c.agent) {
                of_tick -= usize::from(controls.remove(i).tick == tick);
            }
            controls.push(*c);
            of_tick += usize::from(c.tick == tick);
            of_tick == bridge.agents
        });
        match waited {
            Err(LinkError::Timeout { .. }) if bridge.newest => {}
            r => r?,
        }
        if !controls.is_empty() {
            near.controls(&controls)?;
        }
        on_tick(tick);
        if tick >= bridge.last {
            return Ok(());
        }
    }
}
