//! The ports of the roles that connect to the plant's hub: an agent, the coordinator, an
//! observer. Each holds one connection; it reads the states (an observer also the controls and
//! events the plant forwards) and writes its own frames.

use crate::socket::{connect, Peer};
use crate::wire::{self, Filled, Frame, Kind};
use crate::Role;
use hmas_model::automaton::EventRecord;
use hmas_runtime::msg::{Control, EventFrame, Mode, TriggerReply};
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, ObserverPorts, StateView};
use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;
use std::path::Path;
use std::time::Duration;

/// Waits for the next state from `plant` (with `newest`, the newest of those that are in),
/// hands it to `f` and consumes it; every other frame before it goes to `other`.
fn next_state<R>(
    plant: &mut Peer,
    w: &Waiting,
    newest: bool,
    mut other: impl FnMut(&Peer, &Frame) -> Result<(), LinkError>,
    f: impl FnOnce(StateView) -> R,
) -> Result<R, LinkError> {
    let mut state = plant.wait_for(w, w.timeout, "state", |p, frame| {
        if frame.kind == Kind::State {
            return Ok(Some(frame));
        }
        other(p, &frame)?;
        p.inbox.pop(&frame);
        Ok(None)
    })?;
    if newest {
        loop {
            match plant.after(&state)? {
                Some(next) if next.kind == Kind::State => state = plant.inbox.pop_to(&state, next),
                Some(next) => return Err(plant.misplaced(&next)),
                None => match plant.fill()? {
                    Filled::More => {}
                    Filled::Empty | Filled::Closed => break,
                },
            }
        }
    }
    let view = wire::state(plant.inbox.body(&state)).ok_or_else(|| plant.misplaced(&state))?;
    let r = f(view);
    plant.inbox.pop(&state);
    Ok(r)
}

/// A frame other than a state where only states come.
fn only_states(p: &Peer, f: &Frame) -> Result<(), LinkError> {
    Err(p.misplaced(f))
}

/// Agent i's ports: the states in, its control out.
#[derive(Debug)]
pub struct AgentLink {
    plant: Peer,
    waiting: Waiting,
    out: Vec<u8>,
}

impl AgentLink {
    /// Connects to the plant listening on `path` as agent `index`, whose scenario text hashes
    /// to `hash` (trying until the plant listens, within the timeout of `waiting`).
    pub fn connect(
        path: impl AsRef<Path>,
        index: usize,
        hash: [u8; 32],
        waiting: Waiting,
    ) -> Result<Self, LinkError> {
        // An index beyond u32 is no agent of any scenario: the plant refuses it.
        let role = Role::Agent(u32::try_from(index).unwrap_or(u32::MAX));
        Ok(Self {
            plant: connect(path.as_ref(), role, hash, &waiting)?,
            waiting,
            out: Vec::with_capacity(wire::HEAD + size_of::<Control>()),
        })
    }
}

impl AgentPorts for AgentLink {
    fn state<R>(&mut self, newest: bool, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        next_state(&mut self.plant, &self.waiting, newest, only_states, f)
    }

    fn controls(&mut self, cs: &[Control]) -> Result<(), LinkError> {
        self.out.clear();
        for c in cs {
            wire::put(&mut self.out, Kind::Control, &[bytemuck::bytes_of(c)]);
        }
        self.plant.send(&self.waiting, &self.out, "state")
    }

    fn set_timeout(&mut self, timeout: Duration) {
        self.waiting.timeout = timeout;
    }
}

/// The coordinator's ports: the states in, the events and the mode out. No event requests come
/// over this link (the crate's documentation says why).
#[derive(Debug)]
pub struct CoordinatorLink {
    plant: Peer,
    waiting: Waiting,
    out: Vec<u8>,
}

impl CoordinatorLink {
    /// Connects to the plant listening on `path` as the coordinator, whose scenario text
    /// hashes to `hash` (trying until the plant listens, within the timeout of `waiting`).
    pub fn connect(
        path: impl AsRef<Path>,
        hash: [u8; 32],
        waiting: Waiting,
    ) -> Result<Self, LinkError> {
        Ok(Self {
            plant: connect(path.as_ref(), Role::Coordinator, hash, &waiting)?,
            waiting,
            out: Vec::with_capacity(wire::HEAD + size_of::<Mode>()),
        })
    }
}

impl CoordinatorPorts for CoordinatorLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView, &[String]) -> R) -> Result<R, LinkError> {
        next_state(&mut self.plant, &self.waiting, false, only_states, |view| {
            f(view, &[])
        })
    }

    fn events(&mut self, records: &[EventRecord]) -> Result<(), LinkError> {
        if records.is_empty() {
            return Ok(());
        }
        self.out.clear();
        for r in records {
            let e = EventFrame::of(r);
            wire::put(&mut self.out, Kind::Event, &[bytemuck::bytes_of(&e)]);
        }
        self.plant.send(&self.waiting, &self.out, "state")
    }

    fn mode(&mut self, mode: &Mode) -> Result<(), LinkError> {
        self.out.clear();
        wire::put(&mut self.out, Kind::Mode, &[bytemuck::bytes_of(mode)]);
        self.plant.send(&self.waiting, &self.out, "state")
    }

    fn reply(
        &mut self,
        _reply: impl FnMut(usize, &[String]) -> TriggerReply,
    ) -> Result<(), LinkError> {
        // No request was taken: there is nobody to answer.
        Ok(())
    }
}

/// An observer's ports (the recorder, a viewer): the states, and the controls and events the
/// plant forwards, read only.
#[derive(Debug)]
pub struct ObserverLink {
    plant: Peer,
    waiting: Waiting,
    controls: Vec<Control>,
    events: Vec<EventFrame>,
}

impl ObserverLink {
    /// Connects to the plant listening on `path` as an observer, whose scenario text hashes to
    /// `hash` (trying until the plant listens, within the timeout of `waiting`).
    pub fn connect(
        path: impl AsRef<Path>,
        hash: [u8; 32],
        waiting: Waiting,
    ) -> Result<Self, LinkError> {
        Ok(Self {
            plant: connect(path.as_ref(), Role::Observer, hash, &waiting)?,
            waiting,
            controls: Vec::new(),
            events: Vec::new(),
        })
    }
}

/// Keeps a control or an event for [`ObserverPorts::drain`].
fn keep(
    p: &Peer,
    f: &Frame,
    controls: &mut Vec<Control>,
    events: &mut Vec<EventFrame>,
) -> Result<(), LinkError> {
    let body = p.inbox.body(f);
    let kept = match f.kind {
        Kind::Control => wire::message(body).map(|c| controls.push(*c)),
        Kind::Event => wire::message(body).map(|e| events.push(*e)),
        _ => None,
    };
    kept.ok_or_else(|| p.misplaced(f))
}

impl ObserverPorts for ObserverLink {
    fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
        let (controls, events) = (&mut self.controls, &mut self.events);
        next_state(
            &mut self.plant,
            &self.waiting,
            false,
            |p, frame| keep(p, frame, controls, events),
            f,
        )
    }

    fn drain(
        &mut self,
        mut control: impl FnMut(&Control),
        mut event: impl FnMut(&EventFrame),
    ) -> Result<(), LinkError> {
        // What came up to the next state: the plant forwards a tick's controls and events
        // before the state after it.
        loop {
            match self.plant.front()? {
                Some(f) if f.kind == Kind::State => break,
                Some(f) => {
                    keep(&self.plant, &f, &mut self.controls, &mut self.events)?;
                    self.plant.inbox.pop(&f);
                }
                None => match self.plant.fill()? {
                    Filled::More => {}
                    Filled::Empty | Filled::Closed => break,
                },
            }
        }
        self.controls.drain(..).for_each(|c| control(&c));
        self.events.drain(..).for_each(|e| event(&e));
        Ok(())
    }
}
