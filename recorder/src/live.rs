//! The recorder process of `hmas run`: it subscribes to `state`, `control` and `events`,
//! rebuilds each tick as the simulator shows it ([`TickView`]) and hands it to the same
//! [`Recorder`] `hmas sim --out` uses, on a writer thread ([`Background`], a bounded
//! crossbeam channel). So a lockstep run and `hmas sim` write the same bytes on every
//! deterministic channel; the loop figures of each tick go to `/hmas/latency`.
//!
//! Tick k is complete once State(k + 1) (or the frame that stops the run) is in: the plant
//! publishes it only after it holds every Control(k) and Mode(k + 1), and the coordinator
//! publishes the events of tick k before Mode(k + 1). In lockstep nothing is dropped: a full
//! buffer makes the publishers wait (bounded back-pressure) and the loop slows. In real time a
//! tick whose state never arrived is counted as dropped.
//!
//! With a live view ([`Outputs::live`]) the writer thread also serves every body it made on a
//! Foxglove WebSocket server ([`crate::view`]), file or no file; the view drops what a client
//! cannot take, so it never holds the run back. On a link that takes event requests from
//! outside the run (iceoryx2) the view offers the service `/hmas/event`, which raises events as
//! `hmas event` does; on the others nobody can send the coordinator an event, so the service is
//! not offered.

use crate::view::{EventAnswer, Events, LiveView, MakeEvents, RaiseError};
use hmas_format::{nanos, Background, Latency, RecordOptions, Recorder, Written};
use hmas_links::Args;
use hmas_model::automaton::{Cause, EventRecord, ModeState};
use hmas_model::metrics::tick_metrics;
use hmas_model::sim::{AgentControl, TickView};
use hmas_model::{Model, Vec3};
use hmas_plumbing::{liveness, Loaded};
use hmas_runtime::msg::{Control, EventFrame, StateHeader};
use hmas_runtime::ports::{ObserverPorts, ProcessLink, Role};
use hmas_runtime::LinkError;
use std::collections::VecDeque;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Ticks of controls held at once: more than any link lets the agents run ahead of the state
/// an observer is reading. Over zenoh a state queue of 256 lies between them, and controls
/// that came that far ahead overwrote those of ticks not yet shown in a ring of 16 (a
/// lockstep recording over zenoh then waited for a control it had lost: 1 run in 2 of the
/// conformance test).
const RING: usize = 512;

/// The controls received for one tick.
#[derive(Clone, Debug)]
struct Slot {
    tick: Option<u64>,
    controls: Vec<AgentControl>,
    have: Vec<bool>,
}

impl Slot {
    /// Whether this slot holds every agent's control for `tick`.
    fn complete(&self, tick: u64) -> bool {
        self.tick == Some(tick) && self.have.iter().all(|&b| b)
    }
}

/// The state of a tick waiting for the next state (which completes it).
#[derive(Debug)]
struct Pending {
    header: StateHeader,
    x: Vec<Vec3>,
}

/// The recorder's assembly of ticks from frames, free of the transport (tests feed it frames).
#[derive(Debug)]
pub struct LiveTask<'m> {
    model: &'m Model,
    ring: Vec<Slot>,
    last: Vec<AgentControl>,
    events: VecDeque<EventRecord>,
    /// Faults the supervisor reported, for the next tick completed.
    faults: Vec<EventRecord>,
    /// The last tick shown: its tick, time and formation.
    shown: (u64, f64, usize),
    pending: Option<Pending>,
    mode: ModeState,
    dropped: u64,
}

impl<'m> LiveTask<'m> {
    /// Nothing received yet.
    pub fn new(model: &'m Model) -> Self {
        let n = model.agents();
        let slot = Slot {
            tick: None,
            controls: vec![AgentControl::default(); n],
            have: vec![false; n],
        };
        Self {
            model,
            ring: vec![slot; RING],
            last: vec![AgentControl::default(); n],
            events: VecDeque::new(),
            faults: Vec::new(),
            shown: (0, 0.0, 0),
            pending: None,
            mode: ModeState::initial(model),
            dropped: 0,
        }
    }

    /// Takes one control frame (one of an unknown agent or an old tick is ignored: the plant
    /// counts those).
    pub fn control(&mut self, c: &Control) {
        let i = c.agent as usize;
        let old = self
            .pending
            .as_ref()
            .is_some_and(|p| c.tick < p.header.tick);
        if i >= self.last.len() || old {
            return;
        }
        let slot = &mut self.ring[(c.tick % RING as u64) as usize];
        if slot.tick != Some(c.tick) {
            slot.tick = Some(c.tick);
            slot.have.fill(false);
        }
        if !slot.have[i] {
            slot.have[i] = true;
            slot.controls[i] = c.agent_control();
        }
    }

    /// Takes one event frame. A fault (the supervisor's, [`Cause::Fault`]) carries no tick of
    /// the run: it is recorded with the next tick completed.
    pub fn event(&mut self, e: &EventFrame) {
        if let (Some(cause), Some(outcome)) = (e.cause(), e.outcome()) {
            let record = EventRecord {
                tick: e.tick,
                t: e.t,
                event: e.label().to_owned(),
                from: e.from().to_owned(),
                to: e.to().to_owned(),
                cause,
                outcome,
                reason: e.reason().to_owned(),
            };
            match cause {
                Cause::Fault => self.faults.push(record),
                _ => self.events.push_back(record),
            }
        }
    }

    /// The faults received since the last tick shown, stamped with `(tick, t, formation)`.
    fn faults_at(&mut self, (tick, t, formation): (u64, f64, usize)) -> Vec<EventRecord> {
        let from = self.model.formations.get(formation).map(|f| &f.name);
        self.faults
            .drain(..)
            .map(|f| EventRecord {
                tick,
                t,
                from: from.cloned().unwrap_or_default(),
                ..f
            })
            .collect()
    }

    /// The faults no tick was left to carry (the run stopped): stamped with the last tick
    /// shown.
    pub fn leftover_faults(&mut self) -> Vec<EventRecord> {
        self.faults_at(self.shown)
    }

    /// Whether the tick that State `next` completes still lacks a control that will come: in
    /// lockstep the plant holds every Control(k) before it publishes State(k + 1), but one
    /// send reaches its subscribers one after the other, so an agent descheduled between the
    /// plant's queue and the recorder's delivers here late.
    pub fn awaiting_controls(&self, next: &StateHeader) -> bool {
        let Some(p) = &self.pending else {
            return false;
        };
        if next.aborted() {
            return false;
        }
        !self.ring[(p.header.tick % RING as u64) as usize].complete(p.header.tick)
    }

    /// Takes one state: shows the tick it completes to `out` (with its loop figures), and
    /// returns whether the run is over.
    pub fn state(
        &mut self,
        header: &StateHeader,
        x: &[Vec3],
        mut out: impl FnMut(&TickView, Latency),
    ) -> bool {
        match self.pending.take() {
            Some(p) => {
                self.complete(&p, header, &mut out);
                self.lost(p.header.tick + 1, header.tick);
                self.pending = Some(p);
            }
            None => self.lost(0, header.tick),
        }
        if header.stopped() {
            return true;
        }
        match &mut self.pending {
            Some(p) => {
                p.header = *header;
                p.x.clear();
                p.x.extend_from_slice(x);
            }
            None => {
                self.pending = Some(Pending {
                    header: *header,
                    x: x.to_vec(),
                })
            }
        }
        false
    }

    /// Ticks `from` up to `to` (excluded) never came (real time: overwritten in the buffer):
    /// counted, and recorded as a `dropped` event with the next tick shown.
    fn lost(&mut self, from: u64, to: u64) {
        if to <= from {
            return;
        }
        self.dropped += to - from;
        let why = "in real time they were overwritten in its buffer (it was held, stopped or \
                   slower than the run for longer than the buffer holds)";
        self.faults.push(EventRecord {
            tick: from,
            t: 0.0,
            event: hmas_format::DROPPED.to_owned(),
            from: String::new(),
            to: String::new(),
            cause: Cause::Fault,
            outcome: hmas_model::automaton::Outcome::Noted,
            reason: hmas_format::dropped_reason(from, to - 1, why),
        });
    }

    /// Shows pending tick `p` to `out` once `next` (the state after it) is in. A tick the run
    /// was stopped in the middle of (controls missing) is left out; in real time a missing
    /// control is the agent's previous one, as in the plant.
    fn complete(
        &mut self,
        p: &Pending,
        next: &StateHeader,
        out: &mut impl FnMut(&TickView, Latency),
    ) {
        let h = &p.header;
        let slot = &mut self.ring[(h.tick % RING as u64) as usize];
        let fresh = slot.tick == Some(h.tick);
        if next.aborted() && !slot.complete(h.tick) {
            return;
        }
        for (i, last) in self.last.iter_mut().enumerate() {
            if fresh && slot.have[i] {
                *last = slot.controls[i];
            }
        }
        slot.tick = None;
        while self.events.front().is_some_and(|e| e.tick < h.tick) {
            self.events.pop_front();
        }
        let n = self.events.iter().take_while(|e| e.tick == h.tick).count();
        let mut events: Vec<EventRecord> = self.events.drain(..n).collect();
        self.shown = (h.tick, h.t, h.formation as usize);
        events.extend(self.faults_at(self.shown));
        (self.mode.formation, self.mode.coupling) = (h.formation as usize, h.coupling as usize);
        let m = self.model;
        let view = TickView {
            k: h.tick,
            t: h.t,
            x: &p.x,
            controls: &self.last,
            mode: &self.mode,
            metrics: tick_metrics(m, &m.formations[self.mode.formation], &p.x, h.t),
            events: &events,
        };
        let latency = Latency {
            tick: h.tick,
            t_ns: nanos(h.t),
            loop_ns: next.loop_ns,
            misses: next.missed as u64,
            rejected: next.rejected as u64,
            dropped: self.dropped,
        };
        out(&view, latency);
    }
}

/// Ticks that may wait for the writer thread before the loop waits for it.
const QUEUE: usize = 4096;

/// Why recording a live run stopped short.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Joining the run failed.
    #[error("joining the run: {0}")]
    Join(#[from] hmas_plumbing::StartError),
    /// A port failed (a peer gone, a timeout, the transport).
    #[error("receiving: {0}")]
    Link(#[from] LinkError),
    /// In lockstep, a control the plant held did not come to the recorder in time.
    #[error("a control the plant held never reached the recorder")]
    ControlLost,
    /// In lockstep, a state never came to the recorder: the recording would have a gap.
    #[error(
        "the state of tick {} never reached the recorder (the next one was of tick {next}); \
         in lockstep nothing may be dropped, so the recording holds the ticks before {after}",
        after + 1
    )]
    StateLost {
        /// The last tick whose state came.
        after: u64,
        /// The tick of the state that came next.
        next: u64,
    },
    /// Writing the recording failed.
    #[error(transparent)]
    Record(#[from] hmas_format::Error),
    /// The live view could not listen.
    #[error("live view on {addr}: {cause}")]
    View {
        /// The address asked for.
        addr: SocketAddr,
        /// Why.
        cause: std::io::Error,
    },
    /// Neither a file nor a live view was asked for.
    #[error("nothing to do: give --out FILE, --live ADDR or both")]
    Nothing,
    /// The run failed; the file is finished all the same.
    #[error("{cause} ({} is finished)", out.display())]
    Finished {
        /// Why the run failed.
        cause: Box<LiveError>,
        /// The recording.
        out: std::path::PathBuf,
    },
}

/// Where the recorder process sends a run: a file, a live view, or both.
#[derive(Clone, Copy, Debug, Default)]
pub struct Outputs<'a> {
    /// The MCAP file (replaced if it exists).
    pub out: Option<&'a Path>,
    /// The address to serve the run on over the Foxglove WebSocket protocol.
    pub live: Option<SocketAddr>,
}

/// How often the writer thread gets a batch when the run is served live.
const LIVE_BATCH_INTERVAL: std::time::Duration = std::time::Duration::from_millis(20);

/// The recorder process: joins the run, opens its ports, announces itself, and records until
/// the run stops (or this process is asked to stop: the file is finished either way, and that
/// is a success). The live view's figures go to the run's directory too (`RunDir::VIEW`), for
/// `hmas run`.
pub fn run(
    args: &Args,
    loaded: &Loaded,
    outputs: Outputs,
    opts: RecordOptions,
) -> Result<Written, LiveError> {
    if outputs.out.is_none() && outputs.live.is_none() {
        return Err(LiveError::Nothing);
    }
    let common = &args.common;
    let run = common.start("recorder")?;
    let events = args
        .link
        .link
        .outside_events()
        .then(|| trigger(args, loaded));
    let recording = Recording {
        loaded,
        outputs,
        events,
        name: format!("hmas {} (run {})", loaded.model.name, common.run),
        root: run.root().to_owned(),
        secret: run.dir().view_token(),
        opts,
        lockstep: common.mode == hmas_runtime::LoopMode::Lockstep,
        timeout: common.timeout(),
    };
    args.over(&run, loaded.model.agents(), loaded.hash, recording)
}

/// How the live view raises events: as a client of the run from outside its processes, a
/// node of its own made on the view's event thread, asking the coordinator as `hmas event`
/// does ([`hmas_links::raise`]).
fn trigger(args: &Args, loaded: &Loaded) -> MakeEvents {
    let (base, id) = (args.common.base.clone(), args.common.run.clone());
    let (link, mode, agents) = (args.link.link, args.common.mode, loaded.model.agents());
    Box::new(move || -> Box<dyn Events> {
        let run = hmas_plumbing::Run::join(&base, &id).map_err(std::sync::Arc::new);
        Box::new(Trigger {
            run,
            link,
            mode,
            agents,
        })
    })
}

/// The live view's way to the coordinator: the run (or why it cannot be reached), its link,
/// mode and N.
struct Trigger {
    run: Result<hmas_plumbing::Run, std::sync::Arc<hmas_plumbing::RunError>>,
    link: hmas_links::Link,
    mode: hmas_runtime::LoopMode,
    agents: usize,
}

/// How long a call of `/hmas/event` waits for the coordinator (as `hmas event` by default).
const EVENT_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

impl Events for Trigger {
    fn raise(&mut self, label: &str) -> Result<EventAnswer, RaiseError> {
        use hmas_model::automaton::Outcome;
        let run = (self.run.as_ref()).map_err(|e| RaiseError::Unreachable(e.clone()))?;
        let to = hmas_links::Outside {
            run,
            link: self.link,
            mode: self.mode,
            agents: self.agents,
        };
        let reply = hmas_links::raise(&to, "recorder-view", label, EVENT_TIMEOUT)?;
        let outcome = match reply.outcome() {
            Some(o @ (Outcome::Taken | Outcome::Deferred | Outcome::Refused)) => o.as_str(),
            Some(Outcome::Noted) | None => return Err(RaiseError::NoOutcome),
        };
        Ok(EventAnswer {
            outcome: outcome.into(),
            tick: reply.tick,
            reason: reply.reason().to_owned(),
        })
    }
}

/// The recorder's role: an observer's ports, and where the ticks go.
struct Recording<'a> {
    loaded: &'a Loaded,
    outputs: Outputs<'a>,
    events: Option<MakeEvents>,
    /// The live view's name.
    name: String,
    /// The run's root, where the view's figures go.
    root: PathBuf,
    /// The live view's secret (`hmas run` left it in the run's directory).
    secret: Option<String>,
    opts: RecordOptions,
    lockstep: bool,
    timeout: std::time::Duration,
}

impl Role for Recording<'_> {
    type Out = Result<Written, LiveError>;

    fn over<L: ProcessLink>(self, link: L) -> Self::Out {
        let model = &self.loaded.model;
        // The view listens before the run can start, so a viewer sees it from tick 0; a run
        // never waits for one.
        let view = match self.outputs.live {
            Some(addr) => Some(
                LiveView::serve(addr, &self.name, self.events, self.secret, None)
                    .map_err(|cause| LiveError::View { addr, cause })?,
            ),
            None => None,
        };
        // The file and its writer thread are up before the ports announce the recorder, so
        // that a run never starts while its recorder is still making its file (in real time
        // that cost the first ticks).
        let rec = match (self.outputs.out, view) {
            (Some(out), view) => {
                let rec = Recorder::create(out, model, &self.loaded.text, self.opts)?;
                match view {
                    Some(v) => rec.with_tap(Box::new(v)),
                    None => rec,
                }
            }
            (None, Some(view)) => Recorder::tap_only(model, &self.opts, Box::new(view)),
            (None, None) => return Err(LiveError::Nothing),
        };
        let mut rec = Background::spawn(rec, QUEUE).while_waiting(liveness::busy);
        if self.outputs.live.is_some() {
            rec = rec.every(LIVE_BATCH_INTERVAL);
        }
        let failed = match link.observer() {
            Ok(mut ports) => {
                let dir = hmas_plumbing::RunDir::new(&self.root);
                record(
                    &mut ports,
                    (model, &dir),
                    &mut rec,
                    self.lockstep,
                    self.timeout,
                )
                .err()
            }
            Err(e) => Some(e.into()),
        };
        // Finishing the file may take a while on a busy disk: the supervisor waits for the exit.
        liveness::done();
        // A writer that failed (a full disk) said why on the way: that is the cause to report.
        let written = match rec.finish() {
            Ok(w) => w,
            Err(e) => return Err(failed.unwrap_or(e.into())),
        };
        if let Some(stats) = &written.tap {
            let text = stats.to_string();
            if let Err(e) = hmas_plumbing::RunDir::new(&self.root).write_view(&text) {
                eprintln!("hmas-recorder: cannot leave the live view's figures: {e}; {text}");
            }
        }
        // Asked to stop, the recorder finished its file all the same: that is a success.
        let failed = failed.filter(|_| !hmas_plumbing::stop::requested());
        match (failed, self.outputs.out) {
            (Some(cause), Some(out)) => Err(LiveError::Finished {
                cause: Box::new(cause),
                out: out.to_owned(),
            }),
            (Some(cause), None) => Err(cause),
            (None, _) => Ok(written),
        }
    }
}

/// Records every tick the run shows `ports` into `rec` until the run stops (or is being
/// stopped: then what came is recorded, the faults reported with the stop included). With
/// the first tick, the agents from outside of the run in `dir` (every one has declared itself
/// by then: the plant's start barrier waited for them) go into `hmas.external`.
fn record(
    ports: &mut impl ObserverPorts,
    (model, dir): (&Model, &hmas_plumbing::RunDir),
    rec: &mut Background,
    lockstep: bool,
    timeout: std::time::Duration,
) -> Result<(), LiveError> {
    let mut first = true;
    let (result, faults) = observe(ports, model, lockstep, timeout, |v, l| {
        if std::mem::take(&mut first) {
            let outside = external(dir);
            if !outside.is_empty() {
                let record = hmas_format::external::record(&outside);
                rec.metadata(hmas_format::schemas::EXTERNAL_METADATA, record);
            }
        }
        rec.tick_with(v, Some(l))
    });
    rec.events(&faults);
    result
}

/// The agents from outside of the run in `dir`, as their declarations say.
fn external(dir: &hmas_plumbing::RunDir) -> Vec<hmas_format::external::Declared> {
    let external = dir.info().external;
    let declared = hmas_plumbing::external::declared(dir).into_iter();
    let taken = declared.filter(|(i, _)| external.contains(i));
    taken
        .filter_map(|(_, d)| d.ok())
        .map(|d| hmas_format::external::Declared {
            index: d.index,
            name: d.name,
            version: d.version,
            language: d.language,
            protocol: d.protocol,
        })
        .collect()
}

/// Shows every tick the run shows `ports` to `out`, as the simulator shows it, until the run
/// stops, is being stopped, or `out` fails; then the faults no tick was left to carry.
/// `lockstep`: every control of a tick comes (waited for up to `timeout`), and every state
/// (a tick missing is an error, [`LiveError::StateLost`]).
pub fn observe(
    ports: &mut impl ObserverPorts,
    model: &Model,
    lockstep: bool,
    timeout: std::time::Duration,
    mut out: impl FnMut(&TickView, Latency) -> hmas_format::Result<()>,
) -> (Result<(), LiveError>, Vec<EventRecord>) {
    let mut task = LiveTask::new(model);
    // The state's positions, copied out of the port's view (no allocation once warm), so that
    // the controls can be drained while the state waits to be shown.
    let mut x: Vec<Vec3> = Vec::with_capacity(model.agents());
    let mut last: Option<u64> = None;
    let result = (|| loop {
        let got = ports.state(|(header, view)| {
            x.clear();
            x.extend_from_slice(view);
            *header
        });
        let header = match got {
            Ok(h) => h,
            Err(LinkError::Interrupted) => return Ok(()),
            Err(e) => return Err(e.into()),
        };
        liveness::progress(header.tick);
        match last {
            Some(after) if lockstep && !header.stopped() && header.tick != after + 1 => {
                let next = header.tick;
                return Err(LiveError::StateLost { after, next });
            }
            _ => last = Some(header.tick),
        }
        drain(ports, &mut task)?;
        // Rare: a control still on its way (see `awaiting_controls`); it comes within
        // microseconds, so poll for it, yielding, and beating (on a busy machine the agent that
        // sends it may wait long for a CPU: this process waits for a peer, it is not stalled).
        let start = std::time::Instant::now();
        while lockstep && task.awaiting_controls(&header) {
            if start.elapsed() > timeout || hmas_plumbing::stop::requested() {
                return Err(LiveError::ControlLost);
            }
            liveness::waiting();
            std::thread::yield_now();
            drain(ports, &mut task)?;
        }
        let mut failed = None;
        let end = task.state(&header, &x, |v, l| {
            if failed.is_none() {
                failed = out(v, l).err();
            }
        });
        if let Some(e) = failed {
            return Err(e.into());
        }
        if end {
            return Ok(());
        }
    })();
    // The faults that came with the stop (the supervisor reports, then stops the run).
    let _ = drain(ports, &mut task);
    (result, task.leftover_faults())
}

/// Hands every control and event that came to `task`.
fn drain(ports: &mut impl ObserverPorts, task: &mut LiveTask) -> Result<(), LinkError> {
    let task = std::cell::RefCell::new(task);
    ports.drain(
        |c| task.borrow_mut().control(c),
        |e| task.borrow_mut().event(e),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use hmas_model::sim::AgentControl;
    use hmas_runtime::msg::{Control, StateHeader, STATUS_RUNNING};
    use hmas_runtime::ports::StateView;

    /// An observer's ports that show the states of `ticks` in turn, each with every agent's
    /// control of the tick before: what a run shows a recorder, here with a tick left out.
    struct Shown {
        ticks: Vec<u64>,
        at: usize,
        agents: u32,
        x: Vec<Vec3>,
    }

    impl ObserverPorts for Shown {
        fn state<R>(&mut self, f: impl FnOnce(StateView) -> R) -> Result<R, LinkError> {
            let Some(&tick) = self.ticks.get(self.at) else {
                return Err(LinkError::Interrupted);
            };
            self.at += 1;
            let header = StateHeader {
                tick,
                t: tick as f64 * 1e-3,
                status: STATUS_RUNNING,
                ..StateHeader::default()
            };
            Ok(f((&header, &self.x)))
        }

        fn drain(
            &mut self,
            mut control: impl FnMut(&Control),
            _event: impl FnMut(&EventFrame),
        ) -> Result<(), LinkError> {
            let tick = self.ticks[self.at - 1];
            for i in 0..self.agents {
                control(&Control::new(tick, i, &AgentControl::default()));
            }
            Ok(())
        }
    }

    #[test]
    fn a_state_missing_in_lockstep_is_an_error_that_names_it() {
        let text = include_str!("../../scenarios/paper-fig3.toml");
        let model = Model::load(text, "paper-fig3").unwrap();
        let n = model.agents();
        let shown = |ticks: Vec<u64>| Shown {
            ticks,
            at: 0,
            agents: n as u32,
            x: model.x0.clone(),
        };
        let timeout = std::time::Duration::from_secs(5);
        let mut ticks = 0;
        let mut ports = shown(vec![0, 1, 2, 3, 5, 6]);
        let (r, _) = observe(&mut ports, &model, true, timeout, |_, _| {
            ticks += 1;
            Ok(())
        });
        let e = r.unwrap_err();
        assert!(
            matches!(e, LiveError::StateLost { after: 3, next: 5 }),
            "{e}"
        );
        assert!(
            e.to_string()
                .starts_with("the state of tick 4 never reached"),
            "{e}"
        );
        assert_eq!(ticks, 3, "ticks 0 to 2 shown, 3 waits for State(4)");
        // In real time the same gap is a tick counted as dropped, and the run goes on.
        let mut dropped = 0;
        let mut ports = shown(vec![0, 1, 2, 3, 5, 6]);
        let (r, _) = observe(&mut ports, &model, false, timeout, |_, l| {
            dropped = l.dropped;
            Ok(())
        });
        r.unwrap();
        assert_eq!(dropped, 1);
    }

    /// In real time every gap, a late first state included, is a `dropped` event naming its
    /// ticks, recorded with the next tick shown.
    #[test]
    fn a_gap_in_real_time_is_recorded_as_dropped_with_its_ticks() {
        let text = include_str!("../../scenarios/paper-fig3.toml");
        let model = Model::load(text, "paper-fig3").unwrap();
        let mut ports = Shown {
            ticks: vec![3, 4, 8, 9, 10],
            at: 0,
            agents: model.agents() as u32,
            x: model.x0.clone(),
        };
        let mut seen = Vec::new();
        let timeout = std::time::Duration::from_secs(5);
        let (r, _) = observe(&mut ports, &model, false, timeout, |v, l| {
            let drops = v.events.iter().filter(|e| e.event == hmas_format::DROPPED);
            seen.extend(drops.map(|e| (v.k, hmas_format::dropped_range(&e.reason), l.dropped)));
            Ok(())
        });
        r.unwrap();
        assert_eq!(
            seen,
            [(3, Some((0, 2)), 3), (8, Some((5, 7)), 6)],
            "tick shown, the range its event names, drops counted so far"
        );
    }
}
