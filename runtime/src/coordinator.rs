//! The hybrid automaton as a role: on every State(k) it runs
//! [`hmas_model::sim::coordinator_step`] (the simulator's own step) with the event requests
//! that came in, publishes what happened and Mode(k + 1) (every tick, so it doubles as a
//! heartbeat), and answers each request: taken (at which tick), refused (why) or deferred
//! (until when). [`CoordinatorTask`] is the automaton with no transport; [`run`] is its loop
//! over any [`CoordinatorPorts`].

use crate::msg::{Mode, StateHeader, TriggerReply};
use crate::ports::{CoordinatorPorts, LinkError};
use hmas_model::automaton::{Cause, EventRecord, ModeState, Outcome};
use hmas_model::error::unprintable;
use hmas_model::sim::coordinator_step;
use hmas_model::{Model, Vec3};

/// The coordinator, free of any transport.
#[derive(Debug)]
pub struct CoordinatorTask<'m> {
    model: &'m Model,
    mode: ModeState,
}

impl<'m> CoordinatorTask<'m> {
    /// The automaton of `model` in its initial mode.
    pub fn new(model: &'m Model) -> Self {
        Self {
            model,
            mode: ModeState::initial(model),
        }
    }

    /// Whether State(`tick`) needs a decision: not at the horizon (the simulator decides
    /// nothing on the final state either).
    pub fn decides(&self, tick: u64) -> bool {
        tick < self.model.ticks
    }

    /// Decides on State(k) with the `external` events (arrival order): the records, and
    /// Mode(k + 1). The mode moves on.
    pub fn process(
        &mut self,
        header: &StateHeader,
        x: &[Vec3],
        external: &[String],
    ) -> (Vec<EventRecord>, Mode) {
        let k = header.tick;
        let step = coordinator_step(self.model, &self.mode, k, x, external);
        self.mode = step.next;
        let mode = Mode {
            effective_tick: k + 1,
            formation: self.mode.formation as u32,
            coupling: self.mode.coupling as u32,
        };
        (step.records, mode)
    }
}

/// The reply to the `nth` (0-based) external request for `label` among `records`; a label
/// the automaton did not see (it cannot happen) is answered refused.
pub fn reply(records: &[EventRecord], label: &str, nth: usize, tick: u64) -> TriggerReply {
    records
        .iter()
        .filter(|r| r.cause == Cause::External && r.event == label)
        .nth(nth)
        .map(|r| TriggerReply::new(r.tick, r.outcome, &r.reason))
        .unwrap_or_else(|| {
            TriggerReply::new(
                tick,
                Outcome::Refused,
                "the automaton did not see the event",
            )
        })
}

/// The requests' `labels` the automaton takes: those of printable text; one that holds a
/// control character (which no scenario's label can) is refused at once, never recorded or
/// echoed. Allocates only when there is such a label.
fn printable(labels: &[String]) -> std::borrow::Cow<'_, [String]> {
    match labels.iter().all(|l| unprintable(l).is_none()) {
        true => std::borrow::Cow::Borrowed(labels),
        false => labels
            .iter()
            .filter(|l| unprintable(l).is_none())
            .cloned()
            .collect(),
    }
}

/// The coordinator's loop: decides on every state until the horizon or the end of the run,
/// and refuses the requests still waiting then; `on_tick` sees each tick decided.
pub fn run(
    ports: &mut impl CoordinatorPorts,
    task: &mut CoordinatorTask,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), LinkError> {
    loop {
        let (tick, decision) = ports.state(|(h, x), labels| {
            let decides = !h.stopped() && task.decides(h.tick);
            (
                h.tick,
                decides.then(|| task.process(h, x, &printable(labels))),
            )
        })?;
        let Some((records, mode)) = decision else {
            return ports
                .reply(|_, _| TriggerReply::new(tick, Outcome::Refused, "the run has ended"));
        };
        ports.events(&records)?;
        ports.mode(&mode)?;
        ports.reply(|i, labels| {
            let label = &labels[i];
            if let Some(why) = unprintable(label) {
                return TriggerReply::new(tick, Outcome::Refused, &format!("the label {why}"));
            }
            let nth = labels[..i].iter().filter(|l| *l == label).count();
            reply(&records, label, nth, tick)
        })?;
        on_tick(tick);
    }
}
