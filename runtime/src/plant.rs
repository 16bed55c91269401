//! The plant: owns the state x, publishes State(k) (with Mode(k) in its header), collects
//! every agent's Control(k), integrates `[t_k, t_k + dt)` with
//! [`hmas_model::sim::plant_step`] — the simulator's own step — and paces the run: a barrier
//! in lockstep, a wall-clock period with a deadline in real time from tick 1 on (a missed
//! control is replaced by that agent's previous one and counted; tick 0, the start, waits for
//! every control up to [`START`]). A control that is not finite, is for
//! another tick or comes from an unknown agent is rejected and counted; the counts travel in
//! the next state's header to the recorder. [`PlantTask`] is the plant with no transport;
//! [`run`] is its loop over any [`PlantPorts`], measuring every tick.

use crate::mode::LoopMode;
use crate::msg::{
    now_ns, Control, Mode, StateHeader, STATUS_ABORTED, STATUS_RUNNING, STATUS_STOPPED,
};
use crate::ports::{LinkError, PlantPorts};
use crate::stats::{percentiles, LoopStats, Window, WARMUP, WINDOW};
use core::time::Duration;
use hmas_model::automaton::ModeState;
use hmas_model::sim::{plant_step, AgentControl};
use hmas_model::{Model, Vec3};
use std::time::Instant;

/// What the plant did with one control frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Accept {
    /// Held for this tick.
    Held,
    /// A second control of one agent for one tick: the first one counts.
    Duplicate,
    /// Rejected (counted): not finite, another tick, or an unknown agent.
    Rejected(Rejection),
}

/// A control the plant refused, and why (docs/protocol.md, "What the plant refuses").
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rejection {
    /// The agent index the control names (from 0).
    pub agent: u32,
    /// The plant's tick when it came.
    pub tick: u64,
    /// What is wrong with it.
    pub why: Why,
}

/// What is wrong with a control the plant refused.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Why {
    /// A term that is not finite (or a NaN `phi_min`): its name and value.
    NotFinite(&'static str, [f64; 3]),
    /// A control for another tick than the state's.
    OtherTick(u64),
    /// An agent index the run does not have (N).
    NoSuchAgent(usize),
    /// A control sent by another agent's process, which names it (the link knows who sent
    /// it: the index of the agent that did, if it sends one agent's controls).
    OtherAgent(Option<u32>),
}

impl core::fmt::Display for Rejection {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let (agent, tick) = (self.agent as u64 + 1, self.tick);
        match self.why {
            Why::NotFinite(term, v) => write!(
                f,
                "agent {agent} sent a control for tick {tick} whose `{term}` is not finite \
                 ({v:?}): the plant refused it"
            ),
            Why::OtherTick(k) => write!(
                f,
                "agent {agent} sent a control for tick {k} while the plant was at tick {tick}: \
                 the plant refused it"
            ),
            Why::NoSuchAgent(n) => write!(
                f,
                "a control for agent {agent} came at tick {tick}, but the run has {n} agents \
                 (1 to {n}): the plant refused it"
            ),
            Why::OtherAgent(Some(by)) => write!(
                f,
                "agent {} sent a control for agent {agent} at tick {tick}: the plant refused \
                 it (each agent sends its own)",
                by as u64 + 1
            ),
            Why::OtherAgent(None) => write!(
                f,
                "a control for agent {agent} came at tick {tick} from a process that does not \
                 host agent {agent}: the plant refused it"
            ),
        }
    }
}

impl Rejection {
    /// Whether the refusal is a fault of the sender: any but a control for an earlier tick in
    /// real time, which is one that came late (replaced, and counted as missed too).
    pub fn fault(&self, lockstep: bool) -> bool {
        lockstep || !matches!(self.why, Why::OtherTick(k) if k < self.tick)
    }

    /// The agent at fault, as its index (from 0): the sender where the link knows it, else
    /// the agent the control names, if the run has it.
    pub fn culprit(&self, agents: usize) -> Option<u32> {
        match self.why {
            Why::OtherAgent(by) => by,
            Why::NoSuchAgent(_) => None,
            _ => ((self.agent as usize) < agents).then_some(self.agent),
        }
    }
}

/// How one tick of the plant ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Stepped {
    /// State(k + 1) is ready.
    Next,
    /// State(k + 1) would not be finite (the tick of that state): the run ends at k.
    Diverged(u64),
}

/// The plant, free of any transport.
#[derive(Debug)]
pub struct PlantTask<'m> {
    model: &'m Model,
    hash: [u8; 32],
    k: u64,
    x: Vec<Vec3>,
    next: Vec<Vec3>,
    mode: Mode,
    controls: Vec<AgentControl>,
    held: Vec<bool>,
    waiting: usize,
    missed: u32,
    /// Of `missed`, each agent's.
    missed_each: Vec<u32>,
    late: u32,
    rejected: u32,
    /// Told of every control refused that is a fault of its sender ([`Rejection::fault`]).
    report: fn(&Rejection),
    /// Whether the run is in lockstep (for [`Rejection::fault`]).
    lockstep: bool,
    /// Per agent, whether it is a process from outside (docs/protocol.md), whose figures are
    /// kept apart.
    outside: Vec<bool>,
    /// Where the loop hands its figures of each [`Window`], if anywhere ([`PlantTask::live`]).
    live: Option<LiveSink>,
}

/// Takes each [`Window`] of the plant's figures as the loop hands it on; it swaps the
/// window's contents for an empty one of its own, as roomy (the loop clears what it gets
/// back, and only ever pushes within its room).
pub struct LiveSink(pub Box<dyn FnMut(&mut Window) + Send>);

impl core::fmt::Debug for LiveSink {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str("LiveSink")
    }
}

impl<'m> PlantTask<'m> {
    /// The plant of `model` (scenario hash `hash`) at tick 0, in the initial mode.
    pub fn new(model: &'m Model, hash: [u8; 32]) -> Self {
        let n = model.agents();
        let m0 = ModeState::initial(model);
        Self {
            model,
            hash,
            k: 0,
            x: model.x0.clone(),
            next: model.x0.clone(),
            mode: Mode {
                effective_tick: 0,
                formation: m0.formation as u32,
                coupling: m0.coupling as u32,
            },
            controls: vec![AgentControl::default(); n],
            held: vec![false; n],
            waiting: n,
            missed: 0,
            missed_each: vec![0; n],
            late: 0,
            rejected: 0,
            report: |_| {},
            lockstep: true,
            outside: vec![false; n],
            live: None,
        }
    }

    /// The plant, handing its figures of each [`WINDOW`] of the run to `sink` as the loop
    /// goes (`hmas top`): the loop pushes each tick's and control's times, and once a window
    /// the window itself.
    pub fn live(self, sink: LiveSink) -> Self {
        Self {
            live: Some(sink),
            ..self
        }
    }

    /// The plant, keeping the wake-up and reply times of agents `outside` (indices from 0:
    /// processes from outside) apart from the others'.
    pub fn outside(mut self, outside: &[usize]) -> Self {
        for &i in outside {
            if let Some(o) = self.outside.get_mut(i) {
                *o = true;
            }
        }
        self
    }

    /// The plant, telling `report` of every control it refuses that is a fault of its sender
    /// in `mode` ([`Rejection::fault`]); the plant process tells the supervisor, which acts
    /// by the sender's fault policy.
    pub fn reporting(self, report: fn(&Rejection), mode: LoopMode) -> Self {
        let lockstep = mode == LoopMode::Lockstep;
        Self {
            report,
            lockstep,
            ..self
        }
    }

    /// The current tick k.
    pub fn tick(&self) -> u64 {
        self.k
    }

    /// Whether k is the horizon: its controls are collected (for the recording), not applied.
    pub fn at_horizon(&self) -> bool {
        self.k >= self.model.ticks
    }

    /// State(k).
    pub fn x(&self) -> &[Vec3] {
        &self.x
    }

    /// The header of State(k) (or, `stopped`, of the frame that ends the run), carrying the
    /// loop time `loop_ns` of the tick before.
    pub fn header(&self, stopped: bool, loop_ns: u64) -> StateHeader {
        StateHeader {
            tick: self.k,
            t: self.model.time(self.k),
            formation: self.mode.formation,
            coupling: self.mode.coupling,
            status: if stopped {
                STATUS_STOPPED
            } else {
                STATUS_RUNNING
            },
            missed: self.missed,
            rejected: self.rejected,
            _pad: 0,
            loop_ns,
            published_ns: 0,
            scenario_hash: self.hash,
        }
    }

    /// Takes one control frame for tick k.
    pub fn accept(&mut self, c: &Control) -> Accept {
        let i = c.agent as usize;
        if let Some(why) = self.wrong(c) {
            let r = Rejection {
                agent: c.agent,
                tick: self.k,
                why,
            };
            return self.refuse(r);
        }
        if self.held[i] {
            return Accept::Duplicate;
        }
        self.held[i] = true;
        self.waiting -= 1;
        self.controls[i] = c.agent_control();
        Accept::Held
    }

    /// Counts the refused control `r`, and reports it if it is a fault.
    pub fn refuse(&mut self, r: Rejection) -> Accept {
        self.rejected += 1;
        if r.fault(self.lockstep) {
            (self.report)(&r);
        }
        Accept::Rejected(r)
    }

    /// What is wrong with control `c` for tick k, if anything.
    fn wrong(&self, c: &Control) -> Option<Why> {
        let terms = [("coupling", c.coupling), ("u", c.u), ("w", c.w)];
        if let Some((term, v)) = terms.iter().find(|(_, v)| !v.iter().all(|x| x.is_finite())) {
            return Some(Why::NotFinite(term, *v));
        }
        if c.phi_min.is_nan() {
            return Some(Why::NotFinite("phi_min", [c.phi_min; 3]));
        }
        if c.agent as usize >= self.held.len() {
            return Some(Why::NoSuchAgent(self.held.len()));
        }
        (c.tick != self.k).then_some(Why::OtherTick(c.tick))
    }

    /// Whether every agent's control for tick k is held.
    pub fn complete(&self) -> bool {
        self.waiting == 0
    }

    /// The deadline passed: every agent whose control is missing keeps its previous one
    /// (counted as missed, and the tick as late).
    pub fn fill_missing(&mut self) {
        self.missed += self.waiting as u32;
        for (missed, _) in self
            .missed_each
            .iter_mut()
            .zip(&self.held)
            .filter(|(_, &h)| !h)
        {
            *missed += 1;
        }
        self.late += u32::from(self.waiting > 0);
        self.waiting = 0;
    }

    /// Of the controls missed, those of agents from outside.
    fn missed_outside(&self) -> u32 {
        let each = self.missed_each.iter().zip(&self.outside);
        each.filter(|(_, &o)| o).map(|(m, _)| m).sum()
    }

    /// Every control came, but the plant saw them only after the deadline (it was not running
    /// when the deadline passed): the tick is late, and its controls are used, since the
    /// plant could not act before it saw them.
    pub fn overran(&mut self) {
        self.late += 1;
    }

    /// Integrates tick k with the held controls and moves to k + 1 in `next` (Mode(k + 1)).
    pub fn step(&mut self, next: Mode) -> Stepped {
        let f = self.mode.formation as usize;
        plant_step(
            self.model,
            &self.x,
            self.k,
            f,
            &self.controls,
            &mut self.next,
        );
        if self.next.iter().any(|p| !p.iter().all(|c| c.is_finite())) {
            return Stepped::Diverged(self.k + 1);
        }
        std::mem::swap(&mut self.x, &mut self.next);
        self.k += 1;
        self.mode = next;
        self.held.fill(false);
        self.waiting = self.held.len();
        Stepped::Next
    }
}

/// Real time: how long tick 0, the start, waits for its controls before the clock starts. A
/// host's first tick takes 2.4 to 4 ms at N = 256 (release build); an agent that joins later
/// (another host's, a restarted one) costs the start no more than this.
pub const START: Duration = Duration::from_secs(1);

/// How the plant paces the run.
#[derive(Clone, Copy, Debug)]
pub struct Pacing {
    /// lockstep or real time.
    pub mode: LoopMode,
    /// Real time: the wall-clock period of one tick.
    pub period: Duration,
    /// Real time: how long after the state the controls may come.
    pub deadline: Duration,
}

impl Pacing {
    /// Lockstep: a barrier per tick, no period, no deadline.
    pub const LOCKSTEP: Self = Self {
        mode: LoopMode::Lockstep,
        period: Duration::ZERO,
        deadline: Duration::ZERO,
    };
}

type Histogram = hdrhistogram::Histogram<u64>;

/// A histogram of ns from 1 ns to 1 h, 3 significant digits.
fn histogram() -> Histogram {
    Histogram::new_with_bounds(1, 3_600_000_000_000, 3).expect("static bounds are valid")
}

/// Collects the loop latency of every tick and the agents' wake-up and reply times (those
/// of the agents from outside apart).
struct Meter {
    tick: Histogram,
    wake: Histogram,
    reply: Histogram,
    /// The agents from outside's wake-up and reply times, if the run has any.
    outside: Option<(Histogram, Histogram)>,
    ticks: u64,
    start: Instant,
    /// The window being filled and where it goes ([`PlantTask::live`]).
    live: Option<(Window, LiveSink)>,
}

impl Meter {
    fn new(outside: bool, live: Option<LiveSink>, agents: usize) -> Self {
        let window = Window {
            span_ns: (now_ns(), 0),
            ..Window::new(agents)
        };
        Self {
            tick: histogram(),
            wake: histogram(),
            reply: histogram(),
            outside: outside.then(|| (histogram(), histogram())),
            ticks: 0,
            start: Instant::now(),
            live: live.map(|sink| (window, sink)),
        }
    }

    fn measuring(&self) -> bool {
        self.ticks >= WARMUP
    }

    /// A control held for the state published at `published_ns`, from an agent from outside
    /// or not.
    fn control(&mut self, c: &Control, published_ns: u64, outside: bool) {
        if let Some((w, _)) = &mut self.live {
            if c.woke_ns != 0 {
                let wake = c.woke_ns.saturating_sub(published_ns);
                w.push_control((c.agent, wake, c.sent_ns.saturating_sub(c.woke_ns)));
            }
        }
        if self.measuring() && c.woke_ns != 0 {
            let (wake, reply) = match &mut self.outside {
                Some((wake, reply)) if outside => (wake, reply),
                _ => (&mut self.wake, &mut self.reply),
            };
            wake.saturating_record(c.woke_ns.saturating_sub(published_ns).max(1));
            reply.saturating_record(c.sent_ns.saturating_sub(c.woke_ns).max(1));
        }
    }

    /// The tick of `task` took `loop_ns`, ending at `now_ns`.
    fn tick(&mut self, loop_ns: u64, now_ns: u64, task: &PlantTask) {
        if self.measuring() {
            self.tick.saturating_record(loop_ns.max(1));
        }
        self.ticks += 1;
        let Some((w, sink)) = &mut self.live else {
            return;
        };
        w.push_loop(loop_ns);
        // The formation of the last tick seen, kept in the window between its hand-ons.
        if task.k > 0 && task.mode.formation != w.formation {
            w.switches += 1;
        }
        w.formation = task.mode.formation;
        if now_ns.saturating_sub(w.span_ns.0) < WINDOW.as_nanos() as u64 {
            return;
        }
        w.span_ns.1 = now_ns;
        (w.tick, w.t) = (task.k, task.model.time(task.k));
        w.coupling = task.mode.coupling;
        (w.late, w.rejected) = (task.late, task.rejected);
        w.missed.extend_from_slice(&task.missed_each);
        let (formation, switches) = (w.formation, w.switches);
        (sink.0)(w);
        w.clear();
        (w.span_ns, w.formation, w.switches) = ((now_ns, 0), formation, switches);
    }

    fn stats(&self, task: &PlantTask) -> LoopStats {
        LoopStats {
            ticks: self.ticks,
            measured: self.tick.len(),
            seconds: self.start.elapsed().as_secs_f64(),
            missed: task.missed,
            late: task.late,
            rejected: task.rejected,
            loop_us: percentiles(&self.tick),
            wake_us: percentiles(&self.wake),
            reply_us: percentiles(&self.reply),
            outside: self
                .outside
                .as_ref()
                .map(|(wake, reply)| crate::stats::Outside {
                    missed: task.missed_outside(),
                    wake_us: percentiles(wake),
                    reply_us: percentiles(reply),
                }),
        }
    }
}

/// How the plant's run ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The horizon.
    Horizon,
    /// The state would have left the finite numbers at this tick.
    Diverged(u64),
}

/// The plant's loop: waits for its `readers` at the start barrier, then runs to the horizon, a
/// divergence or a stop; it ends every run with a stopped frame, so the others end too (an
/// aborted one when the run failed). `on_tick` sees each tick whose controls are in, with the
/// controls replaced so far (real time). Returns how the run ended, and the loop's figures
/// either way.
pub fn run(
    ports: &mut impl PlantPorts,
    task: &mut PlantTask,
    readers: usize,
    pacing: Pacing,
    timeout: Duration,
    on_tick: &mut dyn FnMut(u64, u32),
) -> (Result<End, LinkError>, LoopStats) {
    if let Err(e) = ports.await_peers(readers) {
        return (Err(e), LoopStats::default());
    }
    let outside = task.outside.contains(&true);
    let mut meter = Meter::new(outside, task.live.take(), task.model.agents());
    // Real time: when State(1) went out, the clock of every later tick (see `bound`).
    let mut clock: Option<Instant> = None;
    let mut loop_ns = 0;
    let result = loop {
        if let Some(start) = clock {
            let due = start + pacing.period.mul_f64(task.tick() as f64 - 1.0);
            if let Some(d) = due.checked_duration_since(Instant::now()) {
                std::thread::sleep(d);
            }
        }
        let mut t0 = now_ns();
        let mut header = task.header(false, loop_ns);
        header.published_ns = t0;
        if let Err(e) = ports.publish(&header, task.x()) {
            break Err(e);
        }
        // The clock starts once State(1) is out: its publish may wait for every reader to
        // have taken State(0) (a link's second barrier), which costs real time nothing.
        if pacing.mode == LoopMode::Realtime && clock.is_none() && task.tick() == 1 {
            clock = Some(Instant::now());
            t0 = now_ns();
        }
        // Tick 0 is the start, in real time too: every control within [`START`], so that no
        // host is still starting (a host's first tick costs it ten), and the clock starts with
        // State(1).
        let on_the_clock = clock.is_some();
        let bound = match pacing.mode {
            LoopMode::Lockstep => timeout,
            LoopMode::Realtime if on_the_clock => pacing.deadline,
            LoopMode::Realtime => START.min(timeout),
        };
        let got = ports.controls(bound, |c| {
            match c.map(|c| (task.accept(c), c)) {
                Ok((Accept::Held, c)) => meter.control(c, t0, task.outside[c.agent as usize]),
                Ok(_) => {}
                Err(r) => {
                    task.refuse(r);
                }
            }
            task.complete()
        });
        let complete = match got {
            Ok(()) => true,
            Err(LinkError::Timeout { .. }) if pacing.mode == LoopMode::Realtime => {
                task.fill_missing();
                false
            }
            Err(e) => break Err(e),
        };
        let now = now_ns();
        loop_ns = now.saturating_sub(t0);
        if complete && on_the_clock && loop_ns > bound.as_nanos() as u64 {
            task.overran();
        }
        meter.tick(loop_ns, now, task);
        on_tick(task.tick(), task.missed);
        if task.at_horizon() {
            break Ok(End::Horizon);
        }
        let mode = match ports.mode(task.tick() + 1) {
            Ok(m) => m,
            Err(e) => break Err(e),
        };
        if let Stepped::Diverged(at) = task.step(mode) {
            break Ok(End::Diverged(at));
        }
    };
    // Whatever ended the run, a stopped frame lets the others end now rather than time out.
    let mut last = task.header(true, loop_ns);
    last.tick += 1;
    if result.is_err() {
        last.status = STATUS_ABORTED;
    }
    let _ = ports.publish(&last, task.x());
    (result, meter.stats(task))
}
