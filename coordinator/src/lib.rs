//! hmas-coordinator — the hybrid automaton as a process: on every State(k) it runs
//! [`hmas_model::sim::coordinator_step`] (the simulator's own step) with the event requests that
//! came in on `trigger`, publishes what happened on `events` and Mode(k + 1) on `mode` (every
//! tick, so it doubles as a heartbeat), and answers each request: taken (at which tick),
//! refused (why) or deferred (until when).
//!
//! [`CoordinatorTask`] is the automaton without the transport, for tests; [`run`] is the loop.

use hmas_bus::frames::{AgentState, EventFrame, Mode, StateHeader, TriggerReply};
use hmas_bus::process::{Common, Loaded};
use hmas_bus::services::Ready;
use hmas_bus::BusError;
use hmas_model::automaton::{Cause, EventRecord, ModeState};
use hmas_model::sim::coordinator_step;
use hmas_model::Model;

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
        states: &[AgentState],
        external: &[String],
    ) -> (Vec<EventRecord>, Mode) {
        let k = header.tick;
        let x = hmas_bus::frames::positions(states);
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

/// The frame of an event record.
pub fn event_frame(r: &EventRecord) -> EventFrame {
    EventFrame::new(
        r.tick, r.t, &r.event, &r.from, &r.to, r.cause, r.outcome, &r.reason,
    )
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
                hmas_model::automaton::Outcome::Refused,
                "the automaton did not see the event",
            )
        })
}

/// Answers the requests still waiting when the run ends: refused, the run has ended.
fn refuse_late(server: &hmas_bus::services::TriggerServer, tick: u64) {
    while let Ok(Some(req)) = server.receive() {
        let _ = req.send_copy(TriggerReply::new(
            tick,
            hmas_model::automaton::Outcome::Refused,
            "the run has ended",
        ));
    }
}

/// The coordinator process: joins the run, opens its ports, announces itself, and decides on
/// every state until the horizon or a stop; `on_tick` sees each tick decided.
pub fn run(common: &Common, loaded: &Loaded, on_tick: &mut dyn FnMut(u64)) -> Result<(), BusError> {
    let model = &loaded.model;
    let mut task = CoordinatorTask::new(model);
    let (_run, bus) = common.connect("coordinator", model.agents())?;
    let mode_pub = bus.mode_publisher()?;
    let mode_ready = bus.notifier(Ready::Mode)?;
    let events_pub = bus.events_publisher()?;
    let events_ready = bus.notifier(Ready::Events)?;
    let server = bus.trigger_server()?;
    let state_ready = bus.listener(Ready::State)?;
    let states = bus.state_subscriber()?;
    bus.announce()?;
    let (wait, timeout) = (common.wait, common.timeout());
    let notify = wait.may_block();
    let mut labels = Vec::new();
    let mut requests = Vec::new();
    loop {
        let sample = wait.wait_for(&state_ready, timeout, "state", || states.receive())?;
        let header = sample.user_header();
        if header.stopped() || !task.decides(header.tick) {
            refuse_late(&server, header.tick);
            return Ok(());
        }
        while let Some(req) = server
            .receive()
            .map_err(|e| BusError::ice("receive trigger", e))?
        {
            labels.push(req.payload().label().to_owned());
            requests.push(req);
        }
        let (records, mode) = task.process(header, sample.payload(), &labels);
        for r in &records {
            events_pub
                .send_copy(event_frame(r))
                .map_err(|e| BusError::ice("send event", e))?;
        }
        if notify && !records.is_empty() {
            events_ready
                .notify()
                .map_err(|e| BusError::ice("notify events.ready", e))?;
        }
        mode_pub
            .send_copy(mode)
            .map_err(|e| BusError::ice("send mode", e))?;
        if notify {
            mode_ready
                .notify()
                .map_err(|e| BusError::ice("notify mode.ready", e))?;
        }
        for (i, req) in requests.drain(..).enumerate() {
            let label = &labels[i];
            let nth = labels[..i].iter().filter(|l| *l == label).count();
            // A client that left before the reply is no error of the run.
            let _ = req.send_copy(reply(&records, label, nth, header.tick));
        }
        labels.clear();
        on_tick(header.tick);
        hmas_bus::liveness::progress(header.tick);
    }
}
