//! `hmas replay play`: a recording published onto a live bus as a run of its own. A
//! recording holds every frame of its run ([`hmas_format::frames`]); this module opens, in one
//! process, the plant's, the coordinator's and every agent's ports of the iceoryx2 link and
//! sends those frames in the run's own order — State(k), every Control(k), the events of k,
//! Mode(k + 1) — then the stopped frame, under a run that the supervisor creates, records
//! (`--out`, the run's own recorder process) and cleans up as it does for `hmas run`
//! ([`hmas_supervisor::execute_beside`]). So `hmas ps`, `hmas event`, the Python client and
//! the recorder see a run.
//!
//! The part that decides what is published when is free of the bus and the clock, so tests
//! drive it directly: [`Window`] (which ticks `--from`/`--to` select), [`Schedule`] (the order
//! of the frames, seeks, and the tick numbers of `--loop`'s passes and of what follows a seek)
//! and [`Pacer`] (the recording's simulated time × `--rate`, pause, step and seek).
//!
//! With `--live` the player serves the recording itself ([`crate::view`]): a viewer's play,
//! pause, seek and speed drive the [`Pacer`] and the [`Schedule`], and the play's state goes
//! back to every viewer.

use crate::view::{Stored, View};
use anyhow::{bail, Context, Result};
use hmas_format::frames::{Recorded, TickFrames};
use hmas_iceoryx2::link::{AgentLink, CoordinatorLink, PlantLink, Processes};
use hmas_iceoryx2::services::Limits;
use hmas_model::automaton::{EventRecord, Outcome as EventOutcome};
use hmas_plumbing::stop::requested as termination_requested;
use hmas_plumbing::Run;
use hmas_runtime::msg::{Control, Mode, StateHeader, TriggerReply, STATUS_ABORTED, STATUS_STOPPED};
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, PlantPorts, ProcessLink};
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::{LinkError, LoopMode};
use hmas_view::protocol::{PlaybackCommand, PlaybackState, PlaybackStatus};
use std::path::PathBuf;
use std::str::FromStr;
use std::time::{Duration, Instant};

/// How fast to play: the recording's simulated time × a factor, or as fast as the bus takes
/// it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Rate {
    /// Simulated seconds per wall-clock second (1: real time).
    Times(f64),
    /// No pacing: each tick as soon as the last one is taken (lockstep: the slowest reader,
    /// the recorder, sets the pace).
    Max,
}

/// A `--rate` that is neither a positive number nor `max`: the text given.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "`{0}` is not a rate: expected a positive number of simulated seconds per second (1 is real \
     time, 0.1 ten times slower) or `max`"
)]
pub struct NotARate(pub String);

impl FromStr for Rate {
    type Err = NotARate;

    fn from_str(s: &str) -> Result<Self, NotARate> {
        if s == "max" {
            return Ok(Self::Max);
        }
        match s.parse::<f64>() {
            Ok(x) if x.is_finite() && x > 0.0 => Ok(Self::Times(x)),
            _ => Err(NotARate(s.to_owned())),
        }
    }
}

impl std::fmt::Display for Rate {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Times(x) => write!(f, "×{x}"),
            Self::Max => f.write_str("max"),
        }
    }
}

/// Which of the run's services a play publishes on.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Topics {
    /// `state`: State(k), and the frame that stops the run.
    pub state: bool,
    /// `control`: every agent's Control(k).
    pub control: bool,
    /// `mode`: Mode(k + 1).
    pub mode: bool,
    /// `events`: what the automaton did at k.
    pub events: bool,
}

impl Topics {
    /// Every topic (the default).
    pub const ALL: Self = Self {
        state: true,
        control: true,
        mode: true,
        events: true,
    };

    /// The names `--topics` takes.
    pub const NAMES: [&'static str; 4] = ["state", "control", "mode", "events"];

    /// The selected names, comma-separated.
    pub fn names(&self) -> String {
        let on = [self.state, self.control, self.mode, self.events];
        Self::NAMES
            .iter()
            .zip(on)
            .filter(|(_, on)| *on)
            .map(|(n, _)| *n)
            .collect::<Vec<_>>()
            .join(",")
    }
}

/// A `--topics` list naming a topic that is none of [`Topics::NAMES`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown topic `{name}` in `{list}`: expected a comma-separated list of {}",
    Topics::NAMES.join(", ")
)]
pub struct UnknownTopic {
    /// The name.
    pub name: String,
    /// The list it is in, as given.
    pub list: String,
}

impl FromStr for Topics {
    type Err = UnknownTopic;

    /// A comma-separated list of [`Topics::NAMES`].
    fn from_str(s: &str) -> Result<Self, UnknownTopic> {
        let mut t = Self {
            state: false,
            control: false,
            mode: false,
            events: false,
        };
        for name in s.split(',').map(str::trim) {
            match name {
                "state" => t.state = true,
                "control" => t.control = true,
                "mode" => t.mode = true,
                "events" => t.events = true,
                _ => {
                    return Err(UnknownTopic {
                        name: name.to_owned(),
                        list: s.to_owned(),
                    })
                }
            }
        }
        Ok(t)
    }
}

/// Where a play goes besides the bus: the run's recorder process, and the player's own live
/// view.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Recording {
    /// The MCAP file the run's recorder writes (`--out`), as `hmas run --out` does: the run as
    /// played (after a seek its ticks go on, as after a `--loop` pass).
    pub out: Option<PathBuf>,
    /// Where the player serves the recording over the Foxglove WebSocket protocol (`--live`),
    /// with ranged playback ([`crate::view`]).
    pub live: Option<std::net::SocketAddr>,
}

impl Recording {
    /// Whether the play has a recorder process (a file to write).
    pub fn recorder(&self) -> bool {
        self.out.is_some()
    }
}

/// What to play, and how: `hmas replay play`'s options as a plain struct.
#[derive(Clone, Debug)]
pub struct PlayConfig {
    /// The recording.
    pub file: PathBuf,
    /// The pace.
    pub rate: Rate,
    /// Play again from the start at the end, until stopped.
    pub looping: bool,
    /// Start paused (on a terminal: space plays, s steps one tick; a viewer's play).
    pub start_paused: bool,
    /// The first simulated second played (the first tick at or after it).
    pub from: Option<f64>,
    /// The last simulated second played (the last tick at or before it).
    pub to: Option<f64>,
    /// The services published on.
    pub topics: Topics,
    /// The run's recorder.
    pub recording: Recording,
    /// How every port of the run waits (the recorder's too).
    pub wait: WaitStrategy,
    /// The directory run roots live under.
    pub base: PathBuf,
    /// Print nothing but errors (the supervisor's lines).
    pub quiet: bool,
    /// The most ticks the recording's scenario may ask for (`hmas --max-ticks`).
    pub max_ticks: u64,
}

impl PlayConfig {
    /// Playing `file` once at real time, every topic, no recording, blocking waits.
    pub fn new(file: PathBuf) -> Self {
        Self {
            file,
            rate: Rate::Times(1.0),
            looping: false,
            start_paused: false,
            from: None,
            to: None,
            topics: Topics::ALL,
            recording: Recording::default(),
            wait: WaitStrategy::Block,
            base: PathBuf::from(hmas_plumbing::DEFAULT_BASE),
            quiet: false,
            max_ticks: hmas_supervisor::DEFAULT_MAX_TICKS,
        }
    }

    /// Refuses what cannot be played, before the file is read: a recorder that could not
    /// rebuild a tick from the topics published.
    pub fn check(&self) -> Result<()> {
        let t = &self.topics;
        if !(t.state || t.control || t.mode || t.events) {
            bail!(
                "--topics: nothing selected; expected some of {}",
                Topics::NAMES.join(", ")
            );
        }
        if let (Some(out), false) = (&self.recording.out, t.state && t.control) {
            bail!(
                "--topics {} with --out {}: the recorder makes tick k from State(k), every \
                 Control(k) and the state after it, so state and control must be published \
                 (events may be left out: then there are no /hmas/events; mode it does not \
                 read)",
                t.names(),
                out.display(),
            );
        }
        Ok(())
    }
}

/// A key pressed during a play.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    /// Pause, or play on (space).
    Pause,
    /// Publish one tick while paused (s).
    Step,
    /// Seek [`SEEK_KEY`] back (←), playing or paused.
    Back,
    /// Seek [`SEEK_KEY`] forward (→), playing or paused.
    Forward,
    /// End the play after this tick (q).
    Quit,
}

/// How far ← and → seek, in simulated seconds.
pub const SEEK_KEY: f64 = 1.0;

/// Where a play is, for a progress line.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Progress {
    /// The tick last published (numbered as published: see [`Schedule`]).
    pub tick: u64,
    /// Its simulated time in the recording.
    pub t: f64,
    /// Ticks of the window published in this pass.
    pub done: u64,
    /// Ticks in the window.
    pub total: u64,
    /// The pass (from 0; more than one with `--loop`).
    pub pass: u64,
    /// Whether the play is paused.
    pub paused: bool,
}

/// The play's terminal, or none: keys in, progress out.
pub trait Console: Send {
    /// A key pressed since the last call, if any.
    fn key(&mut self) -> Option<Key>;
    /// Where the play is (called at most every [`PROGRESS_EVERY`], and on every pause and
    /// step).
    fn progress(&mut self, p: &Progress);
    /// The play has ended: remove the progress line.
    fn finish(&mut self);
}

/// How often a play shows its progress.
pub const PROGRESS_EVERY: Duration = Duration::from_millis(100);

/// No terminal: no keys, no progress (a play in a pipe or a test).
pub struct Quiet;

impl Console for Quiet {
    fn key(&mut self) -> Option<Key> {
        None
    }
    fn progress(&mut self, _: &Progress) {}
    fn finish(&mut self) {}
}

/// The ticks `--from` and `--to` select: indices into [`Recorded::ticks`], first and last
/// included.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Window {
    /// The first.
    pub first: usize,
    /// The last.
    pub last: usize,
}

/// A `--from`/`--to` window that selects no tick of a recording; `end` is the time of its last
/// state, in seconds.
#[derive(Clone, Copy, Debug, PartialEq, thiserror::Error)]
pub enum WindowError {
    /// A bound that is no time of the recording.
    #[error(
        "{flag} {value}: expected simulated seconds from 0 to {end} (the recording's last state)"
    )]
    NoTime {
        /// `--from` or `--to`.
        flag: &'static str,
        /// The value given.
        value: f64,
        /// The last state's time.
        end: f64,
    },
    /// `--from` after `--to`.
    #[error("--from {from} is after --to {to}: the window would be empty")]
    Reversed {
        /// `--from`.
        from: f64,
        /// `--to`.
        to: f64,
    },
    /// `--from` after the last state.
    #[error("--from {from}: after the recording's last state (t = {end} s); expected 0 to {end}")]
    AfterEnd {
        /// `--from`.
        from: f64,
        /// The last state's time.
        end: f64,
    },
    /// No state between `--from` and `--to`.
    #[error(
        "--from {from} --to {to}: no state of the recording lies between them (its states are \
         {step} s apart)"
    )]
    Between {
        /// `--from`.
        from: f64,
        /// `--to`.
        to: f64,
        /// The time between two states.
        step: f64,
    },
}

impl Window {
    /// The ticks whose time `t` (in order, as in a recording) lies in `[from, to]`; an error
    /// names the flag, the value and the range that is valid.
    pub fn select(times: &[f64], from: Option<f64>, to: Option<f64>) -> Result<Self, WindowError> {
        let end = times.last().copied().unwrap_or(0.0);
        for (flag, v) in [("--from", from), ("--to", to)] {
            if let Some(value) = v.filter(|v| !(v.is_finite() && *v >= 0.0)) {
                return Err(WindowError::NoTime { flag, value, end });
            }
        }
        let (from, to) = (from.unwrap_or(0.0), to.unwrap_or(f64::INFINITY));
        if from > to {
            return Err(WindowError::Reversed { from, to });
        }
        let Some(first) = times.iter().position(|&t| t >= from) else {
            return Err(WindowError::AfterEnd { from, end });
        };
        match times.iter().rposition(|&t| t <= to) {
            Some(last) if first <= last => Ok(Self { first, last }),
            _ => Err(WindowError::Between {
                from,
                to,
                step: times.get(1).map_or(0.0, |t1| t1 - times[0]),
            }),
        }
    }

    /// How many ticks it holds.
    pub fn ticks(&self) -> u64 {
        (self.last - self.first + 1) as u64
    }
}

/// The frames of a play in order, and the tick each is published as.
///
/// Until the first jump the play publishes the window's ticks under their own numbers: the
/// recording bit for bit. A run's ticks only increase, so after a jump — `--loop` starting
/// the window over, a seek in either direction — the frames go on under the tick after the
/// last one published, at time tick · dt: with `--loop` pass p publishes frame k as tick
/// `k + p · L` (L: the ticks in the window). The ticks run on without a gap or a repeat, as if
/// the run went on, while positions, controls and modes jump.
#[derive(Clone, Debug)]
pub struct Schedule {
    window: Window,
    looping: bool,
    /// The next frame, if any is left.
    next: Option<usize>,
    /// The pass of the next frame (of the last one, once none is left).
    pass: u64,
    /// Where the frames since the last jump began: frame `f` went out as tick `k`, and frame
    /// `f + n` goes as `k + n`.
    anchor: (usize, u64),
    /// The tick last taken.
    last: Option<u64>,
}

/// A frame to publish: which, in which pass, as which tick.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Slot {
    /// The frame (an index into the recording's ticks).
    pub frame: usize,
    /// The pass (from 0; more than one with `--loop`).
    pub pass: u64,
    /// The tick it is published as.
    pub tick: u64,
}

impl Schedule {
    /// The window's frames, once or (`looping`) for ever.
    pub fn new(window: Window, looping: bool) -> Self {
        Self {
            window,
            looping,
            next: Some(window.first),
            pass: 0,
            anchor: (window.first, window.first as u64),
            last: None,
        }
    }

    /// The next frame to publish and its pass, if there is one left (without taking it).
    pub fn peek(&self) -> Option<(usize, u64)> {
        self.next.map(|i| (i, self.pass))
    }

    /// Takes the next frame.
    pub fn take(&mut self) -> Option<Slot> {
        let frame = self.next?;
        let (f, k) = self.anchor;
        let slot = Slot {
            frame,
            pass: self.pass,
            tick: k + (frame - f) as u64,
        };
        self.last = Some(slot.tick);
        self.next = if frame < self.window.last {
            Some(frame + 1)
        } else if self.looping {
            self.pass += 1;
            self.anchor = (self.window.first, slot.tick + 1);
            Some(self.window.first)
        } else {
            None
        };
        Some(slot)
    }

    /// Makes `frame` (clamped to the window) the next, in the same pass; a play that has
    /// ended goes on from it.
    pub fn seek(&mut self, frame: usize) {
        let frame = frame.clamp(self.window.first, self.window.last);
        self.next = Some(frame);
        self.anchor = (frame, self.last.map_or(frame as u64, |k| k + 1));
    }
}

/// What the pacer says to do now.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Pace {
    /// Publish the next tick.
    Go,
    /// Not yet: look again within this long.
    Wait(Duration),
    /// Paused: wait for a key.
    Paused,
}

/// When each tick is due: the recording's simulated time × the rate, counted from the moment
/// the play started or last resumed, so a pause shifts everything after it. A tick is never
/// skipped: behind its time (a slow reader), the play publishes at once until it is back on
/// time.
#[derive(Clone, Debug)]
pub struct Pacer {
    rate: Rate,
    /// Simulated seconds per tick.
    dt: f64,
    paused: bool,
    /// Steps asked for while paused, not yet taken.
    steps: u64,
    /// The moment the pace is counted from, and how many ticks had been published then.
    anchor: (Instant, u64),
}

impl Pacer {
    /// A pacer for ticks of `dt` seconds at `rate`, starting (paused or not) at `now`.
    pub fn new(rate: Rate, dt: f64, paused: bool, now: Instant) -> Self {
        Self {
            rate,
            dt,
            paused,
            steps: 0,
            anchor: (now, 0),
        }
    }

    /// Whether it is paused.
    pub fn paused(&self) -> bool {
        self.paused
    }

    /// The pace.
    pub fn rate(&self) -> Rate {
        self.rate
    }

    /// Plays on at `rate` from `now`, `published` ticks into the play.
    pub fn set_rate(&mut self, rate: Rate, now: Instant, published: u64) {
        self.rate = rate;
        self.anchor = (now, published);
    }

    /// Plays (on) from `now`, `published` ticks into the play; nothing if it plays.
    pub fn play(&mut self, now: Instant, published: u64) {
        if self.paused {
            self.paused = false;
            self.steps = 0;
            self.anchor = (now, published);
        }
    }

    /// Pauses; nothing if it is paused.
    pub fn pause(&mut self) {
        self.paused = true;
    }

    /// The play jumped at `now`, `published` ticks into it: the frame sought goes out at once
    /// (paused, as the one step; playing, with the pace counted from it).
    pub fn seeked(&mut self, now: Instant, published: u64) {
        if self.paused {
            self.steps = 1;
        } else {
            self.anchor = (now, published);
        }
    }

    /// Takes a key pressed at `now`, `published` ticks into the play (quit and the seeks are
    /// the caller's).
    pub fn key(&mut self, key: Key, now: Instant, published: u64) {
        match key {
            Key::Pause if self.paused => self.play(now, published),
            Key::Pause => self.pause(),
            Key::Step if self.paused => self.steps += 1,
            // A step while playing: nothing to do.
            Key::Step | Key::Back | Key::Forward | Key::Quit => {}
        }
    }

    /// What to do at `now`, `published` ticks into the play.
    pub fn pace(&self, now: Instant, published: u64) -> Pace {
        if self.paused {
            return if self.steps > 0 {
                Pace::Go
            } else {
                Pace::Paused
            };
        }
        let Rate::Times(rate) = self.rate else {
            return Pace::Go;
        };
        let (at, base) = self.anchor;
        let after = Duration::try_from_secs_f64((published - base) as f64 * self.dt / rate);
        // Further away than a clock can say (a rate of 1e-300): as good as never.
        let Some(due) = after.ok().and_then(|d| at.checked_add(d)) else {
            return Pace::Wait(Duration::MAX);
        };
        match due.checked_duration_since(now) {
            Some(left) if !left.is_zero() => Pace::Wait(left),
            _ => Pace::Go,
        }
    }

    /// A tick was published (a step, if paused).
    pub fn published(&mut self) {
        self.steps = self.steps.saturating_sub(u64::from(self.paused));
    }
}

/// How a play ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum PlayEnd {
    /// The window was played (once: no `--loop`).
    Finished,
    /// Quit from the keyboard.
    Quit,
    /// A stop request (SIGINT, SIGTERM, or the supervisor stopping the run).
    Stopped,
}

/// What a play did.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Played {
    /// Ticks published.
    pub ticks: u64,
    /// Passes begun.
    pub passes: u64,
    /// From the first tick published to the stopped frame, wall-clock seconds.
    pub seconds: f64,
    /// How it ended.
    pub end: PlayEnd,
}

/// A play's result: the run, as the supervisor saw it, and the play itself.
#[derive(Debug)]
pub struct Report {
    /// How the run ended, the state of the recording, what could not be removed.
    pub outcome: hmas_supervisor::Outcome,
    /// What the play did, or why it failed.
    pub played: Result<Played>,
    /// The live view's figures (every viewer: what it was sent, what it missed), with
    /// `--live`.
    pub view: Option<hmas_view::Stats>,
}

/// Plays `config.file` onto a run of its own (see the module's documentation), with keys
/// from and progress to `console`. An error is a play that could not start: a recording that
/// cannot fill the frames ([`crate::ReplayError::Unfillable`]), a window or a topic selection
/// that cannot be played, a run that could not be made.
pub fn play(config: &PlayConfig, console: &mut dyn Console) -> Result<Report> {
    config.check()?;
    let rec = Recorded::load(&config.file)?;
    let times: Vec<f64> = rec.ticks.iter().map(|f| f.t).collect();
    let window = Window::select(&times, config.from, config.to)
        .map_err(|e| anyhow::anyhow!("{}: {e}", config.file.display()))?;
    let stored = (config.recording.live)
        .map(|_| Stored::load(&config.file, rec.ticks.len()))
        .transpose()?;
    let file = config.file.display().to_string();
    let supervisor = hmas_supervisor::Config {
        out: config.recording.out.clone(),
        // The player serves the view itself (crate::view), not the run's recorder.
        live: None,
        wait: config.wait,
        base: config.base.clone(),
        quiet: config.quiet,
        max_ticks: config.max_ticks,
        ..hmas_supervisor::Config::new(config.file.clone())
    };
    let beside = hmas_supervisor::Beside {
        only: (config.recording.recorder())
            .then(|| "recorder".to_string())
            .into_iter()
            .collect(),
        scenario: Some(&rec.scenario),
        label: Some(format!("replay of {file}")),
        stop_after: false,
    };
    let player = Player {
        rec: &rec,
        config,
        schedule: Schedule::new(window, config.looping),
        window,
        refusal: format!("this run replays {file}: its events come from the recording"),
        stored,
    };
    let mut view = None;
    let (outcome, played) = hmas_supervisor::execute_beside(&supervisor, &beside, |run| {
        player.run(run, console, &mut view)
    })?;
    Ok(Report {
        outcome,
        played,
        view,
    })
}

/// The wait bound of the play's own ports: a day, as for every process of a run (the
/// supervisor decides when a peer is gone, and stops the play by its flag).
const WAIT: Duration = Duration::from_secs(24 * 3600);

/// The longest the player sleeps between two looks at its keys, requests and stop flag.
const SLICE: Duration = Duration::from_millis(5);

/// One play: the recording, and what of it is published when.
struct Player<'a> {
    rec: &'a Recorded,
    config: &'a PlayConfig,
    schedule: Schedule,
    window: Window,
    /// The reason every event request is refused with.
    refusal: String,
    /// What the live view serves, until it is served (`--live`).
    stored: Option<Stored>,
}

/// Every port of the run but the recorder's, in one process.
struct Ports {
    plant: PlantLink,
    /// Every agent, in one host.
    agents: AgentLink,
    coordinator: CoordinatorLink,
}

/// The tick last published: its header, its frame and its pass.
#[derive(Clone, Copy)]
struct Last {
    header: StateHeader,
    frame: usize,
    pass: u64,
}

impl Player<'_> {
    /// Opens the ports and the live view (`--live`), plays, and leaves the view's figures in
    /// `figures` once it is closed.
    fn run(
        mut self,
        run: &Run,
        console: &mut dyn Console,
        figures: &mut Option<hmas_view::Stats>,
    ) -> Result<Played> {
        let n = self.rec.model.agents();
        let link = || Processes {
            run,
            limits: Limits::of(LoopMode::Lockstep, n),
            waiting: hmas_plumbing::stop::waiting(self.config.wait, WAIT, false),
        };
        let mut ports = Ports {
            plant: link().plant()?,
            agents: link().agents(0..n)?,
            coordinator: link().coordinator()?,
        };
        let view = match (self.stored.take(), self.config.recording.live) {
            (Some(stored), Some(addr)) => Some(self.serve(run, stored, addr)?),
            _ => None,
        };
        let played = self.play(&mut ports, view.as_ref(), console);
        *figures = view.map(View::close);
        played
    }

    /// Serves `stored` on `addr`, for viewers with the run's token to control; says where.
    fn serve(&self, run: &Run, stored: Stored, addr: std::net::SocketAddr) -> Result<View> {
        let token = run.dir().new_view_token().with_context(|| {
            format!(
                "cannot write the live view's secret in {}",
                run.root().display()
            )
        })?;
        if !self.config.quiet {
            eprintln!(
                "hmas: live view: ws://{addr}/?token={token} (open it in Foxglove or \
                 Lichtblick; with the token, Foxglove's timeline plays, pauses, seeks and sets \
                 the speed of this play; without it a viewer watches and controls nothing)"
            );
        }
        let w = self.window;
        let name = format!("hmas replay play {}", self.config.file.display());
        View::serve(
            stored,
            (w.first, w.last),
            addr,
            &name,
            token,
            self.refusal.clone(),
        )
    }

    /// Waits for the recorder, publishes every frame the schedule gives as the pacer, the
    /// keys and the viewers say, then the stopped frame.
    fn play(
        &mut self,
        ports: &mut Ports,
        view: Option<&View>,
        console: &mut dyn Console,
    ) -> Result<Played> {
        let recorder = usize::from(self.config.recording.recorder());
        let mut played = Played {
            ticks: 0,
            passes: 0,
            seconds: 0.0,
            end: PlayEnd::Stopped,
        };
        // The agents' host, the coordinator, the recorder.
        match ports.plant.await_peers(2 + recorder) {
            Err(LinkError::Interrupted) => return Ok(played),
            r => r.context("waiting for the run's recorder")?,
        }
        let start = Instant::now();
        let mut pacer = Pacer::new(
            self.config.rate,
            self.rec.model.dt,
            self.config.start_paused,
            start,
        );
        let mut last: Option<Last> = None;
        let mut shown = start;
        // The frame the play is at: the last published, or the one sought.
        let mut at = self.window.first;
        // Whether a viewer has controlled the play: then its end holds, for a seek back.
        let mut controlled = false;
        // Whether the viewers were told that the play is at its end.
        let mut told_end = false;
        let failed = loop {
            if termination_requested() {
                break None;
            }
            let mut quit = false;
            while let Some(key) = console.key() {
                let now = Instant::now();
                match key {
                    Key::Quit => quit = true,
                    Key::Back | Key::Forward => {
                        let by = if key == Key::Back {
                            -SEEK_KEY
                        } else {
                            SEEK_KEY
                        };
                        at = self.frame_at(self.rec.ticks[at].t + by);
                        self.schedule.seek(at);
                        pacer.seeked(now, played.ticks);
                        told_end = false;
                        self.tell(view, &pacer, at, true, None);
                    }
                    Key::Pause => {
                        pacer.key(key, now, played.ticks);
                        self.tell(view, &pacer, at, false, None);
                    }
                    Key::Step => pacer.key(key, now, played.ticks),
                }
                console.progress(&self.progress(last, pacer.paused()));
            }
            if quit {
                played.end = PlayEnd::Quit;
                break None;
            }
            while let Some(r) = view.and_then(View::request) {
                controlled = true;
                let now = Instant::now();
                match r.command {
                    PlaybackCommand::Play => pacer.play(now, played.ticks),
                    PlaybackCommand::Pause => pacer.pause(),
                }
                pacer.set_rate(Rate::Times(f64::from(r.speed)), now, played.ticks);
                let seek = (r.seek_ns.zip(view))
                    .map(|(ns, v)| v.stored().frame_at(ns, self.window.first, self.window.last));
                if let Some(frame) = seek {
                    at = frame;
                    self.schedule.seek(frame);
                    pacer.seeked(now, played.ticks);
                    told_end = false;
                }
                self.tell(view, &pacer, at, seek.is_some(), Some(r.request_id));
                console.progress(&self.progress(last, pacer.paused()));
            }
            let tick = last.map_or(0, |l| l.header.tick);
            if self.schedule.peek().is_none() {
                if !told_end {
                    told_end = true;
                    self.tell(view, &pacer, at, false, None);
                }
                if controlled {
                    // A viewer drives the play: it stays at its end for the viewer to seek.
                    self.idle(ports, tick, SLICE)?;
                    continue;
                }
                played.end = PlayEnd::Finished;
                break None;
            }
            match pacer.pace(Instant::now(), played.ticks) {
                Pace::Go => {}
                Pace::Wait(left) => {
                    self.idle(ports, tick, left.min(SLICE))?;
                    continue;
                }
                Pace::Paused => {
                    self.idle(ports, tick, SLICE)?;
                    continue;
                }
            }
            let Some(slot) = self.schedule.take() else {
                continue;
            };
            match self.tick(ports, slot) {
                Ok(header) => {
                    if let Some(v) = view {
                        v.serve_frame(slot.frame, header.tick);
                    }
                    if last.is_some_and(|l| l.pass < slot.pass) {
                        // --loop went back to the start of the window.
                        self.tell(view, &pacer, slot.frame, true, None);
                    }
                    at = slot.frame;
                    last = Some(Last {
                        header,
                        frame: slot.frame,
                        pass: slot.pass,
                    })
                }
                Err(LinkError::Interrupted) => break None,
                Err(e) => break Some(e),
            }
            played.ticks += 1;
            played.passes = played.passes.max(slot.pass + 1);
            pacer.published();
            if pacer.paused() || shown.elapsed() >= PROGRESS_EVERY {
                shown = Instant::now();
                console.progress(&self.progress(last, pacer.paused()));
            }
        };
        played.seconds = start.elapsed().as_secs_f64();
        self.stop(ports, last, played.end == PlayEnd::Stopped);
        console.finish();
        match failed {
            Some(e) => Err(e).context(format!(
                "publishing tick {}",
                last.map_or(0, |l| l.header.tick + 1)
            )),
            None => Ok(played),
        }
    }

    /// The last frame of the window at or before simulated time `t` (its first if none is).
    fn frame_at(&self, t: f64) -> usize {
        let w = self.window;
        let ticks = &self.rec.ticks[w.first..=w.last];
        // A nanosecond's tolerance: 2.0 − 1.0 finds the tick at 1.0.
        w.first + ticks.partition_point(|f| f.t <= t + 1e-9).saturating_sub(1)
    }

    /// Tells the viewers where the play is: at frame `at`, jumped there or not, in answer to
    /// `request_id` or of its own.
    fn tell(
        &self,
        view: Option<&View>,
        pacer: &Pacer,
        at: usize,
        did_seek: bool,
        request_id: Option<String>,
    ) {
        let Some(v) = view else {
            return;
        };
        let status = match (self.schedule.peek(), pacer.paused()) {
            (None, _) => PlaybackStatus::Ended,
            (Some(_), true) => PlaybackStatus::Paused,
            (Some(_), false) => PlaybackStatus::Playing,
        };
        v.state(&PlaybackState {
            status,
            current_ns: v.stored().time_ns(at),
            speed: match pacer.rate() {
                Rate::Times(x) => x as f32,
                // No pacing: no speed to say.
                Rate::Max => 0.0,
            },
            did_seek,
            request_id,
        });
    }

    /// Where the play is, after `last`.
    fn progress(&self, last: Option<Last>, paused: bool) -> Progress {
        let w = self.window;
        Progress {
            tick: last.map_or(0, |l| l.header.tick),
            t: self.rec.ticks[last.map_or(w.first, |l| l.frame)].t,
            done: last.map_or(0, |l| (l.frame - w.first + 1) as u64),
            total: w.ticks(),
            pass: last.map_or(0, |l| l.pass),
            paused,
        }
    }

    /// Waits up to `slice`, answering the event requests that came meanwhile.
    fn idle(&self, ports: &mut Ports, tick: u64, slice: Duration) -> Result<()> {
        self.refuse(ports, tick)
            .context("answering event requests")?;
        std::thread::sleep(slice);
        Ok(())
    }

    /// Answers every waiting event request: refused, the events come from the recording.
    fn refuse(&self, ports: &mut Ports, tick: u64) -> Result<(), LinkError> {
        let reason = &self.refusal;
        ports
            .coordinator
            .answer_now(|_| TriggerReply::new(tick, EventOutcome::Refused, reason))
    }

    /// Publishes `slot`'s frame as tick k as the run's processes do, in their order: State(k)
    /// (the agents' and the coordinator's ports take it, as theirs would), every Control(k),
    /// the events of k, Mode(k + 1) of the frame that follows (none after the last), the
    /// replies to event requests (refused); then the plant's ports take the controls and the mode.
    /// Returns State(k)'s header.
    fn tick(&self, ports: &mut Ports, slot: Slot) -> Result<StateHeader, LinkError> {
        let topics = self.config.topics;
        let f: &TickFrames = &self.rec.ticks[slot.frame];
        let k = slot.tick;
        // Under its own number (no jump yet): the recording's time, bit for bit.
        let own = k == f.tick;
        let t = if own { f.t } else { self.rec.model.time(k) };
        let header = StateHeader {
            tick: k,
            t,
            ..f.header(self.rec.hash)
        };
        if topics.state {
            ports.plant.publish(&header, &f.x)?;
            ports.agents.state(false, |_| ())?;
            ports.coordinator.state(|_, _| ())?;
        }
        if topics.control {
            let controls: Vec<Control> = (0..)
                .zip(&f.controls)
                .map(|(j, c)| Control::new(k, j, c))
                .collect();
            ports.agents.controls(&controls)?;
        }
        if topics.events && !f.events.is_empty() {
            let shifted: Vec<EventRecord>;
            let events = if own {
                &f.events
            } else {
                shifted = f
                    .events
                    .iter()
                    .map(|e| EventRecord {
                        tick: k,
                        t,
                        ..e.clone()
                    })
                    .collect();
                &shifted
            };
            ports.coordinator.events(events)?;
        }
        let next = self.schedule.peek().map(|(j, _)| &self.rec.ticks[j]);
        if let (true, Some(next)) = (topics.mode, next) {
            ports.coordinator.mode(&Mode {
                effective_tick: k + 1,
                ..next.mode()
            })?;
        }
        self.refuse(ports, k)?;
        if topics.control {
            let mut held = 0;
            ports.plant.controls(WAIT, |c| {
                held += usize::from(c.is_ok_and(|c| c.tick == k));
                held == f.controls.len()
            })?;
        }
        if let (true, Some(_)) = (topics.mode, next) {
            ports.plant.mode(k + 1)?;
        }
        Ok(header)
    }

    /// Ends the run as the plant does: one more state frame after `last`, `stopped` (the
    /// window played, or quit) or `aborted` (a stop request), so that every reader ends now;
    /// and the event requests still waiting are answered.
    fn stop(&self, ports: &mut Ports, last: Option<Last>, aborted: bool) {
        let frame = &self.rec.ticks[last.map_or(self.window.first, |l| l.frame)];
        let mut h = last.map_or_else(|| frame.header(self.rec.hash), |l| l.header);
        if last.is_some() {
            h.tick += 1;
        }
        h.status = if aborted {
            STATUS_ABORTED
        } else {
            STATUS_STOPPED
        };
        if self.config.topics.state {
            // Nobody may be left to take it (a stop request gives up on full buffers).
            let _ = ports.plant.publish(&h, &frame.x);
        }
        let _ = self.refuse(ports, h.tick);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn rates_and_topics_parse_and_say_what_is_valid() {
        assert_eq!("max".parse::<Rate>(), Ok(Rate::Max));
        assert_eq!("0.5".parse::<Rate>(), Ok(Rate::Times(0.5)));
        for bad in ["0", "-1", "inf", "NaN", "fast", ""] {
            let e = bad.parse::<Rate>().unwrap_err();
            assert_eq!(e, NotARate(bad.into()));
            let e = e.to_string();
            assert!(e.contains(&format!("`{bad}`")) && e.contains("max"), "{e}");
        }
        assert_eq!(
            "state,control,mode,events".parse::<Topics>(),
            Ok(Topics::ALL)
        );
        let t: Topics = "state, control".parse().unwrap();
        assert!(t.state && t.control && !t.mode && !t.events);
        assert_eq!(t.names(), "state,control");
        let e = "state,metrics".parse::<Topics>().unwrap_err();
        assert_eq!(e.name, "metrics");
        let e = e.to_string();
        assert!(e.contains("`metrics`") && e.contains("events"), "{e}");
    }

    #[test]
    fn a_recorder_needs_state_and_control() {
        let mut c = PlayConfig::new("a.mcap".into());
        c.recording.out = Some("b.mcap".into());
        c.topics = "state,control".parse().unwrap();
        assert!(c.check().is_ok(), "events and mode may be left out");
        c.topics = "state,events".parse().unwrap();
        let e = c.check().unwrap_err().to_string();
        assert!(
            e.contains("--topics state,events") && e.contains("b.mcap"),
            "{e}"
        );
        c.recording.out = None;
        assert!(c.check().is_ok(), "without a recorder any subset plays");
    }

    /// Ticks of 0.1 s from 0 to 1 s.
    fn times() -> Vec<f64> {
        (0..=10).map(|k| k as f64 * 0.1).collect()
    }

    #[test]
    fn the_window_holds_the_ticks_between_from_and_to() {
        let t = times();
        assert_eq!(
            Window::select(&t, None, None),
            Ok(Window { first: 0, last: 10 })
        );
        let w = Window::select(&t, Some(0.25), Some(0.5)).unwrap();
        assert_eq!((w.first, w.last, w.ticks()), (3, 5, 3));
        assert_eq!(
            Window::select(&t, Some(1.0), None),
            Ok(Window {
                first: 10,
                last: 10
            })
        );
        for (from, to, says) in [
            (Some(2.0), None, "after the recording's last state"),
            (Some(0.5), Some(0.2), "after --to"),
            (Some(-1.0), None, "--from -1"),
            (None, Some(f64::NAN), "--to NaN"),
            (
                Some(0.31),
                Some(0.39),
                "no state of the recording lies between",
            ),
        ] {
            let e = Window::select(&t, from, to).unwrap_err().to_string();
            assert!(e.contains(says), "{from:?} {to:?}: {e}");
        }
    }

    #[test]
    fn a_loop_numbers_its_passes_on_from_the_last_tick() {
        let w = Window { first: 3, last: 5 };
        let mut once = Schedule::new(w, false);
        let got: Vec<_> = std::iter::from_fn(|| once.take())
            .map(|s| (s.frame, s.pass, s.tick))
            .collect();
        assert_eq!(got, [(3, 0, 3), (4, 0, 4), (5, 0, 5)]);
        let mut looped = Schedule::new(w, true);
        let ticks: Vec<u64> = (0..8).map(|_| looped.take().unwrap().tick).collect();
        // Frames 3, 4, 5 and again, as ticks that only increase, without a gap.
        assert_eq!(ticks, [3, 4, 5, 6, 7, 8, 9, 10]);
        assert_eq!(looped.peek(), Some((5, 2)));
    }

    #[test]
    fn a_seek_goes_on_from_the_frame_sought_under_the_next_tick() {
        let w = Window { first: 2, last: 9 };
        let mut s = Schedule::new(w, false);
        // Before anything is published a seek keeps the frames' own numbers.
        s.seek(5);
        assert_eq!(
            s.take(),
            Some(Slot {
                frame: 5,
                pass: 0,
                tick: 5
            })
        );
        assert_eq!(s.take().map(|s| s.tick), Some(6));
        // Back: frame 3 goes out as tick 7, and on from there.
        s.seek(3);
        let got: Vec<_> = (0..2).map(|_| s.take().unwrap()).collect();
        assert_eq!(
            got,
            [
                Slot {
                    frame: 3,
                    pass: 0,
                    tick: 7
                },
                Slot {
                    frame: 4,
                    pass: 0,
                    tick: 8
                }
            ]
        );
        // Forward, beyond the window: clamped to its last frame, then the end.
        s.seek(100);
        assert_eq!(
            s.take(),
            Some(Slot {
                frame: 9,
                pass: 0,
                tick: 9
            })
        );
        assert_eq!(s.peek(), None);
        // A play at its end goes on from a seek; before the window: its first frame.
        s.seek(0);
        assert_eq!(
            s.take(),
            Some(Slot {
                frame: 2,
                pass: 0,
                tick: 10
            })
        );
    }

    #[test]
    fn the_pacer_follows_simulated_time_times_the_rate() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        // dt 10 ms at half speed: a tick every 20 ms.
        let p = Pacer::new(Rate::Times(0.5), 0.01, false, t0);
        assert_eq!(p.pace(t0, 0), Pace::Go);
        assert_eq!(p.pace(t0, 1), Pace::Wait(ms(20)));
        assert_eq!(p.pace(t0 + ms(15), 1), Pace::Wait(ms(5)));
        assert_eq!(p.pace(t0 + ms(20), 1), Pace::Go);
        // Late (a slow reader): every tick due is published at once, none skipped.
        assert_eq!(p.pace(t0 + ms(100), 2), Pace::Go);
        let crawl = Pacer::new(Rate::Times(1e-300), 0.01, false, t0);
        assert_eq!(crawl.pace(t0, 1), Pace::Wait(Duration::MAX));
        let max = Pacer::new(Rate::Max, 0.01, false, t0);
        assert_eq!(max.pace(t0, 1_000_000), Pace::Go);
    }

    #[test]
    fn pause_step_and_resume() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut p = Pacer::new(Rate::Times(1.0), 0.01, true, t0);
        assert_eq!(p.pace(t0 + ms(500), 0), Pace::Paused);
        p.key(Key::Step, t0 + ms(500), 0);
        p.key(Key::Step, t0 + ms(500), 0);
        assert_eq!(p.pace(t0 + ms(500), 0), Pace::Go);
        p.published();
        assert_eq!(p.pace(t0 + ms(500), 1), Pace::Go);
        p.published();
        assert_eq!(p.pace(t0 + ms(500), 2), Pace::Paused);
        // Resumed at 1 s: the pace counts from there, not from the start.
        p.key(Key::Pause, t0 + ms(1000), 2);
        assert_eq!(p.pace(t0 + ms(1000), 2), Pace::Go);
        assert_eq!(p.pace(t0 + ms(1000), 3), Pace::Wait(ms(10)));
        p.key(Key::Step, t0 + ms(1000), 3);
        p.key(Key::Pause, t0 + ms(1000), 3);
        assert_eq!(
            p.pace(t0 + ms(1010), 3),
            Pace::Paused,
            "a step while playing is no step"
        );
        p.key(Key::Quit, t0 + ms(1010), 3);
        assert!(p.paused(), "quit is the caller's");
    }

    #[test]
    fn a_viewer_plays_pauses_seeks_and_sets_the_speed() {
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        let mut p = Pacer::new(Rate::Max, 0.01, false, t0);
        // Paused, a seek publishes the frame sought, once.
        p.pause();
        p.pause();
        assert!(p.paused(), "pause twice is paused");
        p.seeked(t0, 7);
        assert_eq!(p.pace(t0, 7), Pace::Go);
        p.published();
        assert_eq!(p.pace(t0, 8), Pace::Paused);
        // Playing at 2×: the pace counts from the moment of the request.
        p.play(t0 + ms(100), 8);
        p.set_rate(Rate::Times(2.0), t0 + ms(100), 8);
        assert_eq!(p.rate(), Rate::Times(2.0));
        assert_eq!(p.pace(t0 + ms(100), 8), Pace::Go);
        assert_eq!(p.pace(t0 + ms(100), 9), Pace::Wait(ms(5)));
        // A seek while playing: the frame sought at once, the pace from it.
        p.seeked(t0 + ms(500), 30);
        assert_eq!(p.pace(t0 + ms(500), 30), Pace::Go);
        assert_eq!(p.pace(t0 + ms(500), 31), Pace::Wait(ms(5)));
        p.play(t0 + ms(900), 31);
        assert_eq!(
            p.pace(t0 + ms(900), 31),
            Pace::Go,
            "play while playing keeps the pace"
        );
    }
}
