//! hmas-supervisor: what `hmas run` does, as a library. It starts the processes of a run
//! (plant, coordinator, recorder, N agents: the binaries beside `hmas`), watches that each
//! makes progress, acts on a fault by the run's policy, and stops them all cleanly.
//!
//! The children share a new run (its own directory, and on iceoryx2 its own prefix,
//! [`hmas_links::create_run`]) and start
//! in their own process group, so a Ctrl-C on the terminal reaches the supervisor alone; it
//! then sends SIGTERM to every child, each ends at its next wait, and the recorder finishes
//! its file. A child that dies (any signal, any non-zero exit) stops the run the same way
//! unless it is started again. The plant is the start barrier (it waits until every process
//! has opened its ports), so nothing here sleeps. At the end the run's shared memory and root
//! directory are removed, including what a killed child left.
//!
//! The caller fills a plain [`Config`] (the CLI from its arguments, `hmas bench` from its
//! sweep) and gets an [`Outcome`] to report: how the run ended, the plant's figures, the
//! state of the recording.
//!
//! ```no_run
//! let config = hmas_supervisor::Config::new("scenarios/paper-fig3.toml".into());
//! let outcome = hmas_supervisor::execute(&config)?;
//! println!("{}", outcome.end);
//! # Ok::<(), anyhow::Error>(())
//! ```

pub mod best;
pub mod hosts;
mod launch;
pub mod logs;
pub mod machines;
mod outside;
pub mod placement;
pub mod policy;
mod watch;

pub use placement::Placement;
pub use policy::{FaultPolicies, FaultPolicy};

use anyhow::{bail, Context, Result};
use hmas_links::{Capability, Link};
use hmas_plumbing::Run;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::LoopMode;
use launch::{Bins, Launch};
use signal_hook::consts::{SIGCHLD, SIGINT, SIGTERM};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};
use watch::{Faults, Stop, Watching};

/// How to run: what `hmas run` is asked, and what `hmas bench` sets besides.
#[derive(Clone, Debug)]
pub struct Config {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Record the run to this MCAP file (the recorder process).
    pub out: Option<PathBuf>,
    /// Serve the run live over the Foxglove WebSocket protocol on this address (the recorder
    /// process, which runs when `out` or `live` is set).
    pub live: Option<std::net::SocketAddr>,
    /// Record state and scene only every K-th tick.
    pub record_every: u64,
    /// How the recording's chunks are compressed.
    pub compression: hmas_format::Compression,
    /// Lockstep or real time.
    pub mode: LoopMode,
    /// How every process waits for its input (the coordinator: see `coordinator_wait`).
    pub wait: WaitStrategy,
    /// How the coordinator waits, if not as the others (`None`: [`Config::coordinator_wait`]).
    pub coordinator_wait: Option<WaitStrategy>,
    /// What the processes talk over.
    pub link: Link,
    /// Where the processes run.
    pub cpus: Placement,
    /// What to do when a process stops making progress or dies, per role.
    pub on_fault: FaultPolicies,
    /// How long a stopped process may go without a sign of life before it is a fault
    /// (`None`: 100 ms in lockstep; in real time the larger of 100 ms and five periods); one
    /// the kernel still runs gets ten times as long.
    pub liveness: Option<Duration>,
    /// Real time: simulated seconds per wall-clock second.
    pub speed: f64,
    /// Real time: how long after its state a control may come (`None`: half the period).
    pub deadline: Option<Duration>,
    /// How long a process may take from its launch to its first sign of life.
    pub startup: Duration,
    /// The directory run roots live under.
    pub base: PathBuf,
    /// The most ticks a scenario may ask for.
    pub max_ticks: u64,
    /// Print nothing but errors while the run goes (`hmas bench` runs many).
    pub quiet: bool,
    /// Stop the run (cleanly, like SIGTERM) after this long; not an error.
    pub time_limit: Option<Duration>,
    /// Agents per agent process (K): agents 0 to K − 1 in the first, and so on, the last
    /// holding the rest; 1 is a process per agent.
    pub agents_per_process: usize,
    /// Which agents share a process, and the CPUs of each (`--hosts`); `Some` overrides
    /// `agents_per_process`, and a host's CPUs override `cpus` for it.
    pub hosts: Option<hosts::Hosts>,
    /// A run spanning machines (`--machines FILE --host NAME`): this machine's part, and
    /// a bridge to the others over zenoh.
    pub machines: Option<machines::Machines>,
    /// The agents (indices from 0) that are processes of the user's own, which hmas does not
    /// start but waits for (`--external agent:I`, docs/protocol.md).
    pub external: Vec<usize>,
    /// How long an agent from outside may take to declare itself and have its ports up.
    pub attach_timeout: Duration,
    /// Where the run says how far it is while it goes (`hmas run`'s run id on stdout and its
    /// progress line); `None`: nobody asks.
    pub progress: Option<std::sync::Arc<Progress>>,
}

/// How far a run is, while it goes, for a caller on another thread: the run's id once it
/// exists, its horizon, and the last tick the plant beat with (its liveness beats, at most
/// 10 ms old). The supervisor fills it.
#[derive(Debug, Default)]
pub struct Progress {
    id: std::sync::OnceLock<String>,
    ticks: std::sync::atomic::AtomicU64,
    tick: std::sync::atomic::AtomicU64,
    misses: std::sync::atomic::AtomicU32,
}

impl Progress {
    /// The run's id, once the run has been created.
    pub fn id(&self) -> Option<&str> {
        self.id.get().map(String::as_str)
    }

    /// The scenario's horizon in ticks (0 until the run has been created).
    pub fn ticks(&self) -> u64 {
        self.ticks.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The last tick the plant finished, as far as its beats say.
    pub fn tick(&self) -> u64 {
        self.tick.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// Controls the plant replaced so far (real time), as far as its beats say.
    pub fn misses(&self) -> u32 {
        self.misses.load(std::sync::atomic::Ordering::Relaxed)
    }

    /// The plant's last tick is `tick`, with `misses` controls replaced so far.
    pub(crate) fn set_tick(&self, tick: u64, misses: u32) {
        self.tick.store(tick, std::sync::atomic::Ordering::Relaxed);
        self.misses
            .store(misses, std::sync::atomic::Ordering::Relaxed);
    }
}

impl Config {
    /// How the coordinator waits: as asked, else in real time `block`, else as the others.
    ///
    /// The coordinator is off the tick's critical path in real time (the plant needs Mode(k+1)
    /// only after the controls, and no deadline holds it), and a coordinator that busy-polls
    /// keeps both vCPUs of this machine busy all the time. That made most of the late ticks at
    /// N = 256: a kernel thread waking on a busy CPU takes it from the plant or the host, and
    /// the hypervisor takes a vCPU away far more often from a VM that never idles
    /// (BENCHMARKS.md, "Real time at 1 kHz": late ÷ stalls 0.00 to 0.13 with it blocking,
    /// 0.00 to 1.18 with it yielding).
    pub fn coordinator_wait(&self) -> WaitStrategy {
        match (self.coordinator_wait, self.mode) {
            (Some(w), _) => w,
            (None, LoopMode::Realtime) => WaitStrategy::Block,
            (None, LoopMode::Lockstep) => self.wait,
        }
    }

    /// Whether the coordinator may block while the others do not, or the other way round,
    /// or an agent from outside may block (it waits as it likes: docs/protocol.md): then the
    /// plant and the coordinator, whose samples the other side reads, wake their readers
    /// (`--peers-block`). The hosts' readers (the plant, the recorder) wait as they do.
    pub fn peers_block(&self) -> bool {
        self.coordinator_wait().may_block() != self.wait.may_block() || !self.external.is_empty()
    }

    /// `hmas run SCENARIO` with every default: lockstep, blocking waits, unpinned, no
    /// recording, a fault stops the run.
    pub fn new(scenario: PathBuf) -> Self {
        Self {
            scenario,
            out: None,
            live: None,
            record_every: 1,
            compression: hmas_format::Compression::Zstd,
            mode: LoopMode::Lockstep,
            wait: WaitStrategy::Block,
            coordinator_wait: None,
            link: Link::Iceoryx2,
            cpus: Placement::Unpinned,
            on_fault: FaultPolicies::STOP,
            liveness: None,
            speed: 1.0,
            deadline: None,
            startup: Duration::from_secs(10),
            base: PathBuf::from(hmas_plumbing::DEFAULT_BASE),
            max_ticks: DEFAULT_MAX_TICKS,
            quiet: false,
            time_limit: None,
            agents_per_process: 1,
            hosts: None,
            machines: None,
            external: Vec::new(),
            attach_timeout: DEFAULT_ATTACH,
            progress: None,
        }
    }
}

impl Config {
    /// Whether the run has a recorder process: it records (`out`) or serves live (`live`).
    pub fn recorder(&self) -> bool {
        self.out.is_some() || self.live.is_some()
    }
}

/// The default of [`Config::attach_timeout`].
pub const DEFAULT_ATTACH: Duration = Duration::from_secs(30);

/// The default of [`Config::max_ticks`]: 10⁸ ticks, about a minute of simulation for four
/// agents (a `dt` of 1e-9 asks for 10⁹ and more, by a slip of a digit).
pub const DEFAULT_MAX_TICKS: u64 = 100_000_000;

/// How a run ended.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum End {
    /// At the horizon, every process well.
    Finished,
    /// Early: the scenario diverges (the plant said so).
    Diverged,
    /// A signal to the supervisor stopped it.
    Signal(i32),
    /// The time limit stopped it.
    TimeLimit,
    /// A process died and was not started again.
    Died {
        /// Its name (`plant`, `agent-3`, …).
        name: String,
        /// Its pid.
        pid: u32,
        /// Its end in words (`exited with code 1`, `was killed by SIGKILL`).
        how: String,
    },
    /// A process stopped making progress and its policy stopped the run: the fault in words.
    Fault(String),
    /// The supervisor stopped the run for what it was told or found: a control the plant
    /// refused (its sender's policy stop), a claim of an agent from outside it refused, one
    /// that did not attach in time.
    Said(String),
    /// The caller's play ([`execute_beside`]) failed: why.
    Played(String),
}

impl End {
    /// Whether the run is a failure (the exit code is not 0).
    pub fn failed(&self) -> bool {
        !matches!(self, Self::Finished | Self::TimeLimit)
    }
}

impl std::fmt::Display for End {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Finished => f.write_str("the run ended"),
            Self::Diverged => f.write_str("the run stopped early: the scenario diverges"),
            Self::Signal(sig) => write!(
                f,
                "{}: stopped every process of the run",
                launch::signal_name(*sig)
            ),
            Self::TimeLimit => f.write_str("stopped the run at its time limit"),
            Self::Died { name, pid, how } => {
                write!(f, "{name} (pid {pid}) {how}; stopped the rest of the run")
            }
            Self::Fault(what) => write!(f, "{what}; stopped the run (--on-fault stop)"),
            Self::Said(what) => write!(f, "{what}; stopped the run"),
            Self::Played(why) => write!(f, "{why}; stopped the run"),
        }
    }
}

/// What a run gave.
#[derive(Debug)]
pub struct Outcome {
    /// How it ended.
    pub end: End,
    /// The plant's figures (none if the plant never ran).
    pub stats: Option<hmas_runtime::LoopStats>,
    /// From the first launch to the last exit.
    pub elapsed: Duration,
    /// How many processes the run had.
    pub processes: usize,
    /// N.
    pub agents: usize,
    /// The recording after the run, in words (finished, recovered, or what is wrong).
    pub recording: Option<String>,
    /// The live view's figures (every client: what it was sent, what it missed), when the run
    /// was served live and the recorder left them.
    pub live: Option<hmas_view::Stats>,
    /// What of the run's files could not be removed.
    pub leftovers: Vec<PathBuf>,
}

/// `eprintln!` unless the config says quiet.
macro_rules! say {
    ($config:expr, $($arg:tt)*) => {
        if !$config.quiet {
            eprintln!($($arg)*);
        }
    };
}

/// Runs the processes of a run with `config` to the end; what it gave. An error is a run
/// that could not start (a bad scenario or config, a missing binary, no room for its files).
pub fn execute(config: &Config) -> Result<Outcome> {
    let loaded = hmas_plumbing::load(&config.scenario)?;
    let (outcome, _) = host(config, &loaded, None::<(&Beside, NoPlay)>)?;
    Ok(outcome)
}

/// The play of [`execute`], which has none.
type NoPlay = fn(&Run) -> Result<()>;

/// A run some of whose roles a caller plays in its own process, as [`execute_beside`] needs
/// to know it.
#[derive(Clone, Debug)]
pub struct Beside<'a> {
    /// The processes the supervisor starts, by name (`plant`, `coordinator`, `recorder`,
    /// `agent-0` … `agent-<N−1>`); the caller plays the others' ports.
    pub only: Vec<String>,
    /// The scenario's text, when it is not `config.scenario`'s file (a played recording's):
    /// it is written in the run's directory ([`hmas_plumbing::RunDir::SCENARIO`]) and the
    /// processes load it from there.
    pub scenario: Option<&'a str>,
    /// What the run is, said by `hmas ps` in place of a scenario file (`replay of FILE`).
    pub label: Option<String>,
    /// Whether the processes are stopped once the play returns (`rerun`: they would wait for
    /// frames that never come), rather than left to end on the frame that stops the run
    /// (`play`: the recorder finishes its file).
    pub stop_after: bool,
}

impl Beside<'_> {
    /// What errors and `hmas ps` call the run: its label, or the scenario file.
    fn name(&self, config: &Config) -> String {
        self.label
            .clone()
            .unwrap_or_else(|| config.scenario.display().to_string())
    }
}

/// Whether the caller's play ([`execute_beside`]) ended, and how.
pub(crate) struct Played {
    done: std::sync::atomic::AtomicBool,
    failed: std::sync::OnceLock<String>,
    /// [`Beside::stop_after`].
    pub(crate) stop_after: bool,
}

impl Played {
    /// Whether the play has ended.
    pub(crate) fn done(&self) -> bool {
        self.done.load(std::sync::atomic::Ordering::Acquire)
    }

    /// Why the play failed, if it did.
    pub(crate) fn failed(&self) -> Option<&str> {
        self.failed.get().map(String::as_str)
    }
}

/// A run for a caller that plays some of its roles in its own process (`hmas replay play`:
/// plant, coordinator and agents; `hmas replay rerun`: all but one): the supervisor does for
/// it what it does for [`execute`] — removes what dead runs left, creates the run and its
/// info file, starts the processes `beside.only` and watches them (a death named at once, a
/// silent process within the liveness bound), stops the run on SIGINT, SIGTERM, the time
/// limit or a fault, and removes the run's files at the end — and runs `play` on a thread of
/// its own with the run, from the launch to the end. `play` is to stop when
/// [`hmas_plumbing::stop::requested`] says so (the supervisor sets the flag on any
/// stop, not only a signal: a wait of the link then ends with
/// [`hmas_runtime::LinkError::Interrupted`]); an error of `play` stops the run.
pub fn execute_beside<T: Send, E: std::fmt::Display + Send>(
    config: &Config,
    beside: &Beside,
    play: impl FnOnce(&Run) -> std::result::Result<T, E> + Send,
) -> Result<(Outcome, std::result::Result<T, E>)> {
    let loaded = match beside.scenario {
        Some(text) => hmas_plumbing::Loaded {
            model: hmas_model::Model::load(text, &beside.name(config))?,
            text: text.to_owned(),
            hash: hmas_model::model::scenario_hash(text),
        },
        None => hmas_plumbing::load(&config.scenario)?,
    };
    let (outcome, played) = host(config, &loaded, Some((beside, play)))?;
    let played = played.context("the play did not run")?;
    Ok((outcome, played))
}

/// What [`execute`] and [`execute_beside`] share: the run from its start to its cleanup, with
/// the caller's play beside the processes, if there is one. It reads as the run goes: refuse
/// what cannot run, make the run, start and watch its processes (and the play), then end it.
fn host<T: Send, E: std::fmt::Display + Send>(
    config: &Config,
    loaded: &hmas_plumbing::Loaded,
    beside: Option<(
        &Beside,
        impl FnOnce(&Run) -> std::result::Result<T, E> + Send,
    )>,
) -> Result<(Outcome, Option<std::result::Result<T, E>>)> {
    let model = &loaded.model;
    let about = beside.as_ref().map(|(b, _)| *b);
    refuse(config, model, about)?;
    let bins = Bins::find()?;
    if beside.is_some() {
        // The play's waits and back-pressure look at this flag; set on the same signals.
        hmas_plumbing::stop::handle_termination()?;
    }
    let (run, scenario) = make_run(config, loaded, about)?;
    let signals = Signals::forward()?;
    let n = model.agents();
    let mut watching = Watching {
        plant_ended: None,
        watch: hmas_plumbing::liveness::Watch::bind(run.root())
            .with_context(|| format!("cannot listen in {}", run.root().display()))?,
        bound: watch::liveness_bound(config, model.dt),
        startup: config.startup,
        holding: None,
        suspects: Default::default(),
        published: None,
        faults: Faults::open(&run, config, n)?,
        outside: outside::Outside::new(&run, config, &loaded.hash),
        launch: Launch {
            bins: &bins,
            config,
            run: &run,
            n,
            scenario: &scenario,
            only: about.map(|b| b.only.as_slice()),
            zenoh: config
                .link
                .multi_host()
                .then(launch::zenoh_endpoint)
                .transpose()?,
        },
    };
    let started = Instant::now();
    let (watched, played) = watch_and_play(config, &mut watching, &signals.rx, beside);
    drop(watching);
    signals.close();
    let logs = logs::keep(run.root(), config.out.as_deref());
    let (procs, stop) = watched?;
    let outcome = end(config, run, (&procs, stop), started.elapsed(), logs, n);
    Ok((outcome, played))
}

/// Refuses, before anything starts, what cannot be run: a scenario of too many ticks, a
/// config the link or the mode cannot do ([`check`]), a layout of hosts or machines that
/// does not fit the scenario, a play of processes the run does not have. Says the scenario's
/// warnings.
fn refuse(config: &Config, model: &hmas_model::Model, beside: Option<&Beside>) -> Result<()> {
    if model.ticks > config.max_ticks {
        bail!(
            "{}: `duration` / `dt` = {} ticks, more than the limit of {}: lengthen `dt` \
             (it is {:e} s), shorten `duration` (it is {:.3} s), or raise the limit with \
             `hmas --max-ticks N`",
            beside.map_or_else(|| config.scenario.display().to_string(), |b| b.name(config)),
            model.ticks,
            config.max_ticks,
            model.dt,
            model.time(model.ticks)
        );
    }
    for w in model.warnings() {
        say!(config, "hmas: warning: {w}");
    }
    let n = model.agents();
    check(config)?;
    if let Some(i) = config.external.iter().find(|&&i| i >= n) {
        bail!(
            "--external agent:{}: the scenario has {n} agents (agent:1 to agent:{n})",
            i + 1
        );
    }
    if let Some(h) = &config.hosts {
        h.check(n, Placement::cpus())?;
    }
    if let Some(m) = &config.machines {
        m.check(n)?;
        if m.main() && config.on_fault.of("agent") == FaultPolicy::Restart {
            say!(
                config,
                "hmas: warning: --on-fault agent=restart: a host that leaves the run is held for \
                 (its agents cannot be started again from here); start its part again on its \
                 machine and it rejoins"
            );
        }
    }
    if let Some(b) = beside {
        let names = launch::names(config, n);
        if let Some(unknown) = b.only.iter().find(|o| !names.contains(o)) {
            bail!(
                "{unknown} is no process of this run (its processes: {})",
                names.join(", ")
            );
        }
    }
    if let Some(dir) = config.out.as_deref().and_then(Path::parent) {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
    }
    Ok(())
}

/// Makes the run: removes what dead runs left, creates the run with its info file (and, for a
/// play, its scenario's text in the run's directory), says on stderr what it runs, and tells
/// the caller's [`Progress`] its id. The run, and the scenario file its processes load.
fn make_run(
    config: &Config,
    loaded: &hmas_plumbing::Loaded,
    beside: Option<&Beside>,
) -> Result<(Run, PathBuf)> {
    let model = &loaded.model;
    let cleaned = hmas_links::cleanup_stale(&config.base)?;
    if !cleaned.runs.is_empty() {
        say!(
            config,
            "hmas: removed what {} dead run(s) left: {}",
            cleaned.runs.len(),
            cleaned.runs.join(", ")
        );
    }
    let run = hmas_links::create_run(&config.base)?;
    let n = model.agents();
    let label = beside.and_then(|b| b.label.as_deref());
    let copy = run.root().join(hmas_plumbing::RunDir::SCENARIO);
    hmas_plumbing::run_dir::write_private(&copy, loaded.text.as_bytes())
        .with_context(|| format!("cannot write {}", copy.display()))?;
    write_model(&run, model, &loaded.hash)?;
    write_info(&run, config, loaded, label)?;
    let scenario = match beside.and_then(|b| b.scenario) {
        Some(_) => copy,
        None => config.scenario.clone(),
    };
    say!(
        config,
        "hmas: run {} — {}: {n} agents{}, {} ticks, {}, link {}, wait {}, cpus {}",
        run.id(),
        label.unwrap_or(&model.name),
        layout(config),
        model.ticks,
        config.mode,
        config.link,
        config.wait,
        config.cpus
    );
    if let Some(addr) = config.live {
        let token = run.dir().new_view_token().with_context(|| {
            format!(
                "cannot write the live view's secret in {}",
                run.root().display()
            )
        })?;
        say!(
            config,
            "hmas: live view: ws://{addr}/?token={token} (open it in Foxglove or Lichtblick; a \
             viewer without the token sees the run but cannot raise events)"
        );
    }
    for &i in &config.external {
        say!(
            config,
            "hmas: run {id} waits up to {:?} for agent {agent}, a process of yours (docs/protocol.md): \
             start it with --run {id} --agent {agent}{base}, e.g. `python python/examples/paper_law.py \
             --run {id} --agent {agent}{base}`",
            config.attach_timeout,
            id = run.id(),
            agent = i + 1,
            base = if config.base == Path::new(hmas_plumbing::DEFAULT_BASE) {
                String::new()
            } else {
                format!(" --base {}", config.base.display())
            },
        );
    }
    // After the line that names the run: a caller's lines about it come after that one.
    if let Some(p) = &config.progress {
        p.ticks
            .store(model.ticks, std::sync::atomic::Ordering::Relaxed);
        let _ = p.id.set(run.id().to_owned());
    }
    Ok((run, scenario))
}

/// How the run's agents are laid out, as the line that names the run says it.
fn layout(config: &Config) -> String {
    match (&config.machines, &config.hosts, config.agents_per_process) {
        (Some(m), _, _) => format!(
            " (host {} of {}: agents {}, run {} on zenoh)",
            m.here().name,
            m.hosts.len(),
            hmas_runtime::agent::range_text(&m.here().agents),
            m.key
        ),
        (None, Some(h), _) => format!(" (hosts {h})"),
        (None, None, 1) => String::new(),
        (None, None, k) => format!(" ({k} a process)"),
    }
}

/// SIGINT, SIGTERM and SIGCHLD, forwarded to the supervisor's loop from a thread of their
/// own. Made before the first child is started, so that no SIGCHLD of an early child is
/// missed.
struct Signals {
    rx: crossbeam::channel::Receiver<i32>,
    handle: signal_hook::iterator::Handle,
    forwarder: std::thread::JoinHandle<()>,
}

impl Signals {
    fn forward() -> Result<Self> {
        let mut signals = signal_hook::iterator::Signals::new([SIGINT, SIGTERM, SIGCHLD])?;
        let handle = signals.handle();
        let (tx, rx) = crossbeam::channel::unbounded();
        let forwarder = std::thread::spawn(move || {
            for sig in signals.forever() {
                if tx.send(sig).is_err() {
                    break;
                }
            }
        });
        Ok(Self {
            rx,
            handle,
            forwarder,
        })
    }

    /// Stops forwarding (the signals go back to their handling before).
    fn close(self) {
        self.handle.close();
        let _ = self.forwarder.join();
    }
}

/// The processes watched, and how the watch stopped.
type Watched = (Vec<launch::Proc>, Option<Stop>);

/// Starts every process of the run and the caller's play (on a thread of its own, from the
/// launch to the end), and watches them until the run ends ([`watch::supervise`]); how the
/// processes ended, and what the play gave.
fn watch_and_play<T: Send, E: std::fmt::Display + Send>(
    config: &Config,
    watching: &mut Watching,
    signals: &crossbeam::channel::Receiver<i32>,
    beside: Option<(
        &Beside,
        impl FnOnce(&Run) -> std::result::Result<T, E> + Send,
    )>,
) -> (Result<Watched>, Option<std::result::Result<T, E>>) {
    let started = Instant::now();
    let spawned = watching.launch.all();
    let played = Played {
        done: false.into(),
        failed: std::sync::OnceLock::new(),
        stop_after: beside.as_ref().is_some_and(|(b, _)| b.stop_after),
    };
    let run = watching.launch.run;
    std::thread::scope(|s| {
        let (play, spawned) = match (beside, spawned) {
            (Some((_, play)), Ok(procs)) => {
                let played = &played;
                let thread = s.spawn(move || {
                    let r = play(run);
                    if let Err(e) = &r {
                        let _ = played.failed.set(format!("{e:#}"));
                    }
                    played
                        .done
                        .store(true, std::sync::atomic::Ordering::Release);
                    r
                });
                (Some(thread), Ok(procs))
            }
            (_, spawned) => (None, spawned),
        };
        let watched = play.as_ref().map(|_| &played);
        let result = spawned.map(|mut procs| {
            let limit = config.time_limit.map(|d| started + d);
            let stop = watch::supervise(&mut procs, signals, limit, watching, watched);
            (procs, stop)
        });
        let play_result = play.map(|t| t.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
        (result, play_result)
    })
}

/// Ends the run once its processes have: reads the plant's and the live view's figures,
/// removes the run's files, and says how it ended and what the recording holds.
fn end(
    config: &Config,
    run: Run,
    (procs, stop): (&[launch::Proc], Option<Stop>),
    elapsed: Duration,
    logs: Option<std::result::Result<PathBuf, logs::LogsLost>>,
    agents: usize,
) -> Outcome {
    let stats = run.dir().stats();
    let live = config
        .live
        .and(run.dir().view())
        .and_then(|text| serde_json::from_str(&text).ok());
    let leftovers = run.close();
    let end = match stop {
        None | Some(Stop::PlayDone) if procs.iter().any(launch::Proc::diverged) => End::Diverged,
        None | Some(Stop::PlayDone) => End::Finished,
        Some(Stop::Signal(sig)) => End::Signal(sig),
        Some(Stop::TimeLimit) => End::TimeLimit,
        Some(Stop::Died(name, pid, how)) => End::Died { name, pid, how },
        Some(Stop::Fault(f)) => End::Fault(f.describe()),
        Some(Stop::Said(what)) => End::Said(what),
        Some(Stop::Played(why)) => End::Played(why),
    };
    Outcome {
        end,
        stats,
        elapsed,
        processes: procs.len(),
        agents,
        recording: config.out.as_deref().map(|out| {
            let logs = match logs {
                Some(Ok(path)) => format!(" (its processes' stderr: {})", path.display()),
                Some(Err(e)) => format!(" (its processes' stderr is lost: {e})"),
                None => String::new(),
            };
            format!("{}{logs}", recording_state(out))
        }),
        live,
        leftovers,
    }
}

/// Refuses what `config` asks that cannot be run, before anything starts: what the run's
/// link cannot do is refused in the link's own words ([`Link::refuse`]).
fn check(config: &Config) -> Result<()> {
    if config.mode == LoopMode::Realtime && !(config.speed.is_finite() && config.speed > 0.0) {
        bail!("--speed {}: must be a positive number", config.speed);
    }
    if config.on_fault.restarts() {
        let on_fault = format!("--on-fault {}", config.on_fault);
        config
            .link
            .refuse(Capability::Rejoin)
            .with_context(|| on_fault.clone())?;
        if config.mode == LoopMode::Lockstep {
            bail!(
                "{on_fault}: restart is for real time (--mode realtime); in lockstep every tick \
                 waits for every agent, so use hold"
            );
        }
    }
    if let Some(m) = &config.machines {
        let machines = format!("--machines {}", m.file.display());
        config
            .link
            .refuse(Capability::UnderBridge)
            .with_context(|| format!("{machines}: --link {}", config.link))?;
        let wrong = if config.hosts.is_some() {
            Some("--hosts: a host's agents share processes by --agents-per-process".to_owned())
        } else if !m.main() && config.recorder() {
            Some(format!(
                "--out/--live: the recorder runs on the first host ({})",
                m.hosts[0].name
            ))
        } else if config.on_fault.restarts() {
            Some(format!(
                "--on-fault {}: no restart across hosts",
                config.on_fault
            ))
        } else {
            None
        };
        if let Some(why) = wrong {
            bail!("{machines}: {why}");
        }
    }
    if !config.external.is_empty() {
        let external: Vec<String> = config
            .external
            .iter()
            .map(|i| format!("agent:{}", i + 1))
            .collect();
        let external = format!("--external {}", external.join(","));
        config
            .link
            .refuse(Capability::OutsideAgents)
            .with_context(|| external.clone())?;
        if config.on_fault.of("agent") == FaultPolicy::Restart {
            bail!(
                "{external} with --on-fault {}: hmas can start again only the agents it started, \
                 not a process of yours; give agent=hold or agent=stop",
                config.on_fault
            );
        }
        if let Some(m) = config.machines.as_ref() {
            let theirs = config
                .external
                .iter()
                .find(|i| !m.here().agents.contains(i));
            if let Some(i) = theirs {
                bail!(
                    "{external}: agent:{} is not one of this host's ({}); an agent from \
                     outside joins the first host's run ({})",
                    i + 1,
                    m.here().name,
                    m.hosts[0].name
                );
            }
            if !m.main() {
                bail!(
                    "{external}: an agent from outside joins the first host's run ({}), not \
                     host {}'s",
                    m.hosts[0].name,
                    m.here().name
                );
            }
        }
    }
    if config.agents_per_process == 0 {
        bail!("--agents-per-process 0: a process hosts at least one agent");
    }
    let hosted = config.agents_per_process > 1
        || config
            .hosts
            .as_ref()
            .is_some_and(|h| h.0.iter().any(|h| h.agents.len() > 1));
    if hosted {
        let asked = match &config.hosts {
            Some(h) => format!("--hosts {h}"),
            None => format!("--agents-per-process {}", config.agents_per_process),
        };
        config
            .link
            .refuse(Capability::AgentHosts)
            .with_context(|| asked)?;
    }
    Ok(())
}

/// Leaves the model as the run's processes hold it in the run's directory, for agents from
/// outside (docs/protocol.md, "model.json"), before anything starts.
fn write_model(run: &Run, model: &hmas_model::Model, hash: &[u8; 32]) -> Result<()> {
    let path = run.root().join(hmas_plumbing::RunDir::MODEL);
    let json = hmas_plumbing::external::model_json(model, hash);
    hmas_plumbing::run_dir::write_private(&path, json.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

/// Says in the run's directory what it runs, for `hmas runs` and clients: the scenario
/// file, or the `label` of a run played beside.
fn write_info(
    run: &Run,
    config: &Config,
    loaded: &hmas_plumbing::Loaded,
    label: Option<&str>,
) -> Result<()> {
    let (model, hash) = (&loaded.model, &loaded.hash);
    let info = hmas_plumbing::RunInfo {
        scenario: Some(label.map_or_else(|| config.scenario.display().to_string(), str::to_owned)),
        agents: Some(model.agents()),
        mode: Some(config.mode.to_string()),
        wait: Some(config.wait.to_string()),
        link: Some(config.link.to_string()),
        out: config.out.as_deref().map(|p| p.display().to_string()),
        protocol: Some(hmas_plumbing::external::PROTOCOL),
        external: config.external.clone(),
        scenario_sha256: Some(hmas_runtime::agent::hex(hash)),
        ticks: Some(model.ticks),
    };
    run.dir().write_info(&info).with_context(|| {
        format!(
            "cannot write {}",
            run.root().join(hmas_plumbing::RunDir::INFO).display()
        )
    })
}

/// The recording `out` after the run, in words: finished (it opens as it is), or recovered
/// here (a recorder that died leaves a file without its summary: `hmas recover` runs on it in
/// place), or what is wrong with it.
fn recording_state(out: &Path) -> String {
    if hmas_format::read::info(out).is_ok() {
        return format!("{} is finished", out.display());
    }
    let fixed = out.with_extension("recovering.mcap");
    let recovered = hmas_format::recover(out, &fixed).and_then(|_| {
        std::fs::rename(&fixed, out).map_err(|cause| hmas_format::Error::Io {
            path: out.display().to_string(),
            cause,
        })?;
        hmas_format::read::info(out)
    });
    match recovered {
        Ok(info) => format!(
            "{} was not finished by the recorder and is recovered: it holds ticks 0 to {}",
            out.display(),
            info.run.get("last_tick").map_or("?", String::as_str)
        ),
        Err(e) => {
            let _ = std::fs::remove_file(&fixed);
            format!("{} could not be recovered: {e}", out.display())
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_coordinator_blocks_in_real_time_unless_told_and_then_the_others_wake_it() {
        let realtime = |wait, coordinator_wait| Config {
            mode: LoopMode::Realtime,
            wait,
            coordinator_wait,
            ..Config::new(PathBuf::from("s.toml"))
        };
        let c = realtime(WaitStrategy::Yield, None);
        assert_eq!(
            (c.coordinator_wait(), c.peers_block()),
            (WaitStrategy::Block, true)
        );
        let c = realtime(WaitStrategy::Yield, Some(WaitStrategy::Yield));
        assert_eq!(
            (c.coordinator_wait(), c.peers_block()),
            (WaitStrategy::Yield, false)
        );
        // Everyone blocking already wakes everyone.
        let c = realtime(WaitStrategy::Block, None);
        assert!(!c.peers_block());
        // In lockstep the coordinator is in every tick's barrier: it waits as the others.
        let c = Config {
            wait: WaitStrategy::Spin,
            ..Config::new(PathBuf::from("s.toml"))
        };
        assert_eq!(
            (c.coordinator_wait(), c.peers_block()),
            (WaitStrategy::Spin, false)
        );
    }
}
