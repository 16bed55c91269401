//! `hmas run`: starts the processes of a run (plant, coordinator, recorder, N agents — the
//! binaries beside `hmas`), supervises them and stops them cleanly.
//!
//! The children share a new run (its own iceoryx2 prefix and root, [`Run::create`]) and start
//! in their own process group, so a Ctrl-C on the terminal reaches `hmas run` alone; it then
//! sends SIGTERM to every child, each ends at its next wait, and the recorder finishes its
//! file. A child that dies (any signal, any non-zero exit) stops the run the same way, and
//! `hmas run` exits non-zero naming it. The plant is the start barrier (it waits until every
//! process has opened its ports), so nothing here sleeps. At the end the run's shared memory
//! and root directory are removed, including what a killed child left.

use crate::placement::Placement;
use anyhow::{bail, Context, Result};
use hmas_bus::liveness::Phase;
use hmas_bus::process::{LoopMode, EXIT_DIVERGED};
use hmas_bus::run::{cleanup_stale, Run};
use hmas_bus::wait::WaitStrategy;
use signal_hook::consts::{SIGCHLD, SIGINT, SIGTERM};
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitCode, ExitStatus};
use std::time::{Duration, Instant};

/// How to run: the command line of `hmas run`, and what `hmas bench` sets besides.
#[derive(clap::Args, Clone, Debug)]
pub struct Options {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Record the run to this MCAP file (the recorder process).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Record state and scene only every K-th tick (metrics, events, latency: every tick).
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub record_every: u64,
    /// lockstep: a barrier per tick, deterministic. realtime: one tick per dt / SPEED of
    /// wall-clock time, with a deadline for the controls (a missed one is replaced by the
    /// agent's previous control, counted and recorded).
    #[arg(long, default_value = "lockstep", value_name = "MODE")]
    pub mode: LoopMode,
    /// How every process waits for its input: block, spin-then-block[:SPINS], yield, spin.
    #[arg(long, default_value = "block", value_name = "STRATEGY")]
    pub wait: WaitStrategy,
    /// Where the processes run: unpinned, spread, split (plant, coordinator and recorder
    /// on CPU 0, agents on the rest), or a CPU list such as 0 or 0,1.
    #[arg(long, default_value = "unpinned", value_name = "PLACEMENT")]
    pub cpus: Placement,
    /// What to do when a process stops making progress (silent for longer than
    /// --liveness-ms: stopped, hung) or dies: `stop` ends the run (finishes the file, exits 1
    /// naming it); `hold` waits for a silent process, saying so, and the run goes on when it
    /// does; `restart` (agents, real time) starts a dead or silent agent again, which rejoins
    /// at the current state (the ticks it missed count as misses). Per role:
    /// `hold,agent=restart`, `recorder=hold`; roles: plant, coordinator, recorder, agent. A
    /// bare `restart` is `agent=restart`. A death stops the run unless it is restarted. Every
    /// action is an event (cause fault) in the recording.
    #[arg(long, default_value = "stop", value_name = "POLICY")]
    pub on_fault: FaultPolicies,
    /// How long a process may go without a sign of life before it is a fault, ms (default:
    /// 100 in lockstep; in real time the larger of 100 and five periods), when the kernel
    /// says it is stopped; one it still runs, or that waits in the kernel, gets ten times as
    /// long (on a busy machine it most likely waits for a CPU, the disk or a lock).
    #[arg(long, value_name = "MS")]
    pub liveness_ms: Option<u64>,
    /// Real time: simulated seconds per wall-clock second.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Real time: how long after its state a control may come, µs (default: half the
    /// period).
    #[arg(long, value_name = "US")]
    pub deadline_us: Option<u64>,
    /// How long a process may take to start (from its launch to its first sign of life), ms.
    #[arg(long, default_value_t = 10_000, value_name = "MS")]
    pub timeout_ms: u64,
    /// After the run, print the loop latency summary as one JSON object on stdout:
    /// agents, ticks, mode, wait, cpus, loop_us {p50, p90, p99, p999, max}.
    #[arg(long)]
    pub stats: bool,
    /// The directory run roots live under.
    #[arg(skip = PathBuf::from(hmas_bus::run::DEFAULT_BASE))]
    pub base: PathBuf,
    /// Print nothing but errors (`hmas bench` runs many).
    #[arg(skip)]
    pub quiet: bool,
    /// Stop the run (cleanly, like SIGTERM) after this long; not an error.
    #[arg(skip)]
    pub time_limit: Option<Duration>,
}

/// What `hmas run` does about a fault of one process.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum FaultPolicy {
    /// Stop the run: finish the recording, exit non-zero naming the process.
    Stop,
    /// Wait for a silent process, saying so; the run goes on when it does.
    Hold,
    /// Start the process again (agents in real time); it rejoins at the current state.
    Restart,
}

impl FaultPolicy {
    /// Every policy.
    const ALL: [Self; 3] = [Self::Stop, Self::Hold, Self::Restart];

    /// Its name on the command line.
    fn name(self) -> &'static str {
        match self {
            Self::Stop => "stop",
            Self::Hold => "hold",
            Self::Restart => "restart",
        }
    }

    fn parse(s: &str) -> Result<Self, String> {
        Self::ALL
            .into_iter()
            .find(|p| p.name() == s)
            .ok_or_else(|| format!("unknown policy `{s}`: expected stop, hold or restart"))
    }
}

/// The roles a policy is given to.
const ROLES: [&str; 4] = ["plant", "coordinator", "recorder", "agent"];

/// `--on-fault`: a policy per role.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct FaultPolicies {
    /// Per role, in the order of [`ROLES`].
    by_role: [FaultPolicy; 4],
}

impl FaultPolicies {
    /// Every role stops the run.
    pub const STOP: Self = Self {
        by_role: [FaultPolicy::Stop; 4],
    };

    /// The policy for the process named `name` (`plant`, `agent-3`, …).
    fn of(&self, name: &str) -> FaultPolicy {
        let role = name.split('-').next().unwrap_or(name);
        ROLES
            .iter()
            .position(|r| *r == role)
            .map_or(FaultPolicy::Stop, |i| self.by_role[i])
    }

    /// Whether any role restarts.
    fn restarts(&self) -> bool {
        self.by_role.contains(&FaultPolicy::Restart)
    }
}

impl std::str::FromStr for FaultPolicies {
    type Err = String;

    /// `POLICY` (every role), `ROLE=POLICY`, or a comma-separated list of them, later items
    /// winning; `restart` alone is `agent=restart`.
    fn from_str(s: &str) -> Result<Self, String> {
        let mut p = Self::STOP;
        for item in s.split(',').map(str::trim) {
            match item.split_once('=') {
                None if item == "restart" => p.by_role[3] = FaultPolicy::Restart,
                None => p.by_role = [FaultPolicy::parse(item)?; 4],
                Some((role, policy)) => {
                    let i = ROLES
                        .iter()
                        .position(|r| *r == role.trim())
                        .ok_or_else(|| {
                            format!(
                                "unknown role `{role}` in `{item}`: expected {}",
                                ROLES.join(", ")
                            )
                        })?;
                    let policy = FaultPolicy::parse(policy.trim())?;
                    if policy == FaultPolicy::Restart && i != 3 {
                        return Err(format!(
                            "`{item}`: only agents restart (a new {role} would not have the \
                             run's state)"
                        ));
                    }
                    p.by_role[i] = policy;
                }
            }
        }
        Ok(p)
    }
}

impl std::fmt::Display for FaultPolicies {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let items: Vec<String> = ROLES
            .iter()
            .zip(self.by_role)
            .map(|(r, p)| format!("{r}={}", p.name()))
            .collect();
        f.write_str(&items.join(","))
    }
}

/// What a run gave.
#[derive(Debug)]
pub struct Outcome {
    /// The exit code `hmas run` reports.
    pub code: ExitCode,
    /// The plant's figures (none if the plant never ran).
    pub stats: Option<hmas_runtime::LoopStats>,
    /// A signal to `hmas` stopped the run.
    pub interrupted: bool,
    /// The time limit stopped the run.
    pub limited: bool,
}

/// `eprintln!` unless the options say quiet.
macro_rules! say {
    ($opts:expr, $($arg:tt)*) => {
        if !$opts.quiet {
            eprintln!($($arg)*);
        }
    };
}

/// One child process.
struct Proc {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
    /// When it was launched: its startup grace runs from here.
    launched: Instant,
    /// How often it was started again (`--on-fault restart`).
    restarts: u32,
}

/// Why a run stopped before its end.
enum Stop {
    Signal(i32),
    Died(String, u32, ExitStatus),
    TimeLimit,
    Fault(Fault),
}

/// A process that stopped making progress.
struct Fault {
    name: String,
    pid: u32,
    /// Its last beat (none: it never started).
    seen: Option<hmas_bus::liveness::Seen>,
    /// What the kernel says it is doing, in words.
    state: &'static str,
}

impl Fault {
    /// The fault in words: who, since when, at which tick, in which state.
    fn describe(&self) -> String {
        match &self.seen {
            None => format!(
                "{} (pid {}) did not start: no sign of life since it was launched ({})",
                self.name, self.pid, self.state
            ),
            Some(s) if s.beat.phase == Phase::Done => format!(
                "{} (pid {}) said it was done after tick {} but has not exited for {} s ({})",
                self.name,
                self.pid,
                s.beat.tick,
                s.ago.as_secs(),
                self.state
            ),
            Some(s) => format!(
                "{} (pid {}) stopped making progress after tick {}: no sign of life for {} ms ({})",
                self.name,
                self.pid,
                s.beat.tick,
                s.ago.as_millis(),
                self.state
            ),
        }
    }
}

/// What the kernel says process `pid` is doing: the state letter of `/proc/<pid>/stat`.
fn kernel_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = stat.rsplit_once(')')?;
    rest.trim_start().chars().next()
}

/// A [`kernel_state`] in words.
fn in_words(state: Option<char>) -> &'static str {
    match state {
        Some('T') => "it is stopped: SIGSTOP, or a debugger",
        Some('t') => "it is stopped by a debugger",
        Some('R') => "it is running, but not through its loop",
        Some('S') => "it sleeps in the kernel",
        Some('D') => "it waits in the kernel, uninterruptibly",
        Some('Z') | Some('X') => "it has exited",
        _ => "its state is unknown",
    }
}

/// How many liveness bounds a silent process that is not stopped may stay silent. One the
/// kernel calls stopped (SIGSTOP, a debugger) is a fault after the bound; one it still runs,
/// or that waits in the kernel, on a busy machine most likely waits for a CPU, the disk or a
/// lock a peer's cleanup holds (seen on two CPUs: 118 ms runnable with seven runs at once,
/// 103 ms in `D` for a recorder ending, 102 ms asleep for a plant while an agent was started
/// again), so it is a fault only after this much longer. A loop or a lock that never ends is
/// still found, later.
const RUNNABLE_GRACE: u32 = 10;

/// How long a process that said it is done with the run ([`Phase::Done`]: finishing its
/// files, releasing its ports) may take to exit before that is a fault.
const DONE_GRACE: Duration = Duration::from_secs(60);

fn signal_name(sig: i32) -> String {
    nix::sys::signal::Signal::try_from(sig)
        .map(|s| s.as_str().to_owned())
        .unwrap_or_else(|_| format!("signal {sig}"))
}

/// A child's end in words: `exited with code 1`, `was killed by SIGKILL`.
fn describe(status: &ExitStatus) -> String {
    match (status.code(), status.signal()) {
        (Some(c), _) => format!("exited with code {c}"),
        (None, Some(s)) => format!("was killed by {}", signal_name(s)),
        _ => "ended".to_owned(),
    }
}

/// The binary `name` beside the running `hmas`.
fn sibling(name: &str) -> Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot locate the hmas binary")?;
    let path = exe.with_file_name(name);
    if !path.is_file() {
        bail!(
            "cannot find {name} next to {} (build every binary: `cargo build --release --bins`)",
            exe.display()
        );
    }
    Ok(path)
}

/// Runs `hmas run` with `opts`.
pub fn run(opts: &Options) -> Result<ExitCode> {
    execute(opts).map(|o| o.code)
}

/// Runs the processes of a run with `opts` to the end; what it gave.
pub fn execute(opts: &Options) -> Result<Outcome> {
    let loaded = hmas_bus::process::load(&opts.scenario).map_err(anyhow::Error::msg)?;
    let model = &loaded.model;
    crate::load::within_limit(model, &opts.scenario.display().to_string())?;
    for w in model.warnings() {
        say!(opts, "hmas: warning: {w}");
    }
    let n = model.agents();
    if opts.mode == LoopMode::Realtime && !(opts.speed.is_finite() && opts.speed > 0.0) {
        bail!("--speed {}: must be a positive number", opts.speed);
    }
    if opts.mode == LoopMode::Lockstep && opts.on_fault.restarts() {
        bail!(
            "--on-fault {}: restart is for real time (--mode realtime); in lockstep every tick \
             waits for every agent, so use hold",
            opts.on_fault
        );
    }
    if let Some(dir) = opts.out.as_deref().and_then(Path::parent) {
        if !dir.as_os_str().is_empty() {
            std::fs::create_dir_all(dir)
                .with_context(|| format!("cannot create directory {}", dir.display()))?;
        }
    }
    let bins = Bins::find()?;
    let cleaned = cleanup_stale(&opts.base)?;
    if !cleaned.runs.is_empty() {
        say!(
            opts,
            "hmas: removed what {} dead run(s) left: {}",
            cleaned.runs.len(),
            cleaned.runs.join(", ")
        );
    }
    let run = Run::create(&opts.base)?;
    write_info(&run, opts, n)?;
    say!(
        opts,
        "hmas: run {} — {}: {n} agents, {} ticks, {}, wait {}, cpus {}",
        run.id(),
        model.name,
        model.ticks,
        opts.mode,
        opts.wait,
        opts.cpus
    );
    // Signals first, so that no SIGCHLD of an early child is missed.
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
    let mut watching = Watching {
        watch: hmas_bus::liveness::Watch::bind(run.root())
            .with_context(|| format!("cannot listen in {}", run.root().display()))?,
        bound: liveness_bound(opts, model.dt),
        startup: Duration::from_millis(opts.timeout_ms),
        holding: None,
        faults: Faults::open(&run, opts, n)?,
        launch: Launch {
            bins: &bins,
            opts,
            run: &run,
            n,
        },
    };
    let started = Instant::now();
    let spawned = watching.launch.all();
    let result = spawned.map(|mut procs| {
        let limit = opts.time_limit.map(|d| started + d);
        let stop = supervise(&mut procs, &rx, limit, &mut watching);
        (procs, stop)
    });
    drop(watching);
    handle.close();
    let _ = forwarder.join();
    let (procs, stop) = result?;
    let elapsed = started.elapsed();
    let stats = run.dir().stats();
    let leftovers = run.close();
    if let (true, Some(s)) = (opts.stats, &stats) {
        let row = crate::bench::row(opts, n, s, false, None);
        println!("{}", serde_json::to_string(&row)?);
    }
    let interrupted = matches!(stop, Some(Stop::Signal(_)));
    let limited = matches!(stop, Some(Stop::TimeLimit));
    let code = report(opts, &procs, stop, elapsed, stats, leftovers);
    Ok(Outcome {
        code,
        stats,
        interrupted,
        limited,
    })
}

/// The process binaries.
struct Bins {
    agent: PathBuf,
    plant: PathBuf,
    coordinator: PathBuf,
    recorder: PathBuf,
}

impl Bins {
    fn find() -> Result<Self> {
        Ok(Self {
            agent: sibling("hmas-agent")?,
            plant: sibling("hmas-plant")?,
            coordinator: sibling("hmas-coordinator")?,
            recorder: sibling("hmas-recorder")?,
        })
    }
}

fn write_info(run: &Run, opts: &Options, n: usize) -> Result<()> {
    let info = hmas_runtime::RunInfo {
        scenario: Some(opts.scenario.display().to_string()),
        agents: Some(n),
        mode: Some(opts.mode.to_string()),
        wait: Some(opts.wait.to_string()),
        out: opts.out.as_deref().map(|p| p.display().to_string()),
    };
    run.dir().write_info(&info).with_context(|| {
        format!(
            "cannot write {}",
            run.root().join(hmas_runtime::RunDir::INFO).display()
        )
    })
}

/// How to start the processes of a run (and one of them again).
struct Launch<'a> {
    bins: &'a Bins,
    opts: &'a Options,
    run: &'a Run,
    n: usize,
}

impl Launch<'_> {
    /// The processes of the run, in launch order: plant, coordinator, recorder, agents.
    fn names(&self) -> Vec<String> {
        let mut names = vec!["plant".to_string(), "coordinator".to_string()];
        if self.opts.out.is_some() {
            names.push("recorder".into());
        }
        names.extend((0..self.n).map(|i| format!("agent-{i}")));
        names
    }

    /// The command line of process `name`.
    fn command(&self, name: &str) -> Command {
        let (opts, bins) = (self.opts, self.bins);
        let bin = match name {
            "plant" => &bins.plant,
            "coordinator" => &bins.coordinator,
            "recorder" => &bins.recorder,
            _ => &bins.agent,
        };
        let mut c = Command::new(bin);
        c.arg("--run")
            .arg(self.run.id())
            .arg("--base")
            .arg(&opts.base)
            .arg("--scenario")
            .arg(&opts.scenario)
            .arg("--wait")
            .arg(opts.wait.to_string())
            .arg("--mode")
            .arg(opts.mode.to_string())
            .arg("--timeout-ms")
            .arg(CHILD_TIMEOUT_MS.to_string());
        // Their own process group: a terminal's Ctrl-C reaches `hmas run` only.
        c.process_group(0);
        match (name, &opts.out) {
            ("plant", _) => {
                let readers = self.n + 1 + usize::from(opts.out.is_some());
                c.arg("--readers").arg(readers.to_string());
                c.arg("--speed").arg(opts.speed.to_string());
                if let Some(d) = opts.deadline_us {
                    c.arg("--deadline-us").arg(d.to_string());
                }
            }
            ("recorder", Some(out)) => {
                c.arg("--out")
                    .arg(out)
                    .arg("--record-every")
                    .arg(opts.record_every.to_string());
            }
            (agent, _) => {
                if let Some(i) = agent.strip_prefix("agent-") {
                    c.arg("--index").arg(i);
                }
            }
        }
        c
    }

    /// Starts process `name`, the `j`-th of the run (for its CPU placement).
    fn one(&self, name: &str, j: usize) -> Result<Proc> {
        let child = self
            .command(name)
            .spawn()
            .with_context(|| format!("cannot start {name}"))?;
        let proc = Proc {
            name: name.to_string(),
            child,
            status: None,
            launched: Instant::now(),
            restarts: 0,
        };
        if let Err(e) = self.opts.cpus.pin(proc.child.id(), name, j) {
            let mut proc = proc;
            let _ = proc.child.kill();
            let _ = proc.child.wait();
            return Err(e);
        }
        Ok(proc)
    }

    /// Starts every process; if one cannot start, kills those started.
    fn all(&self) -> Result<Vec<Proc>> {
        let names = self.names();
        let mut procs: Vec<Proc> = Vec::with_capacity(names.len());
        for (j, name) in names.iter().enumerate() {
            match self.one(name, j) {
                Ok(p) => procs.push(p),
                Err(e) => {
                    terminate(&mut procs, nix::sys::signal::Signal::SIGKILL);
                    for p in &mut procs {
                        let _ = p.child.wait();
                    }
                    return Err(e);
                }
            }
        }
        Ok(procs)
    }
}

fn terminate(procs: &mut [Proc], sig: nix::sys::signal::Signal) {
    for p in procs.iter().filter(|p| p.status.is_none()) {
        let pid = nix::unistd::Pid::from_raw(p.child.id() as i32);
        let _ = nix::sys::signal::kill(pid, sig);
    }
}

/// How long the children get to end after SIGTERM before SIGKILL.
const GRACE: Duration = Duration::from_secs(5);

/// The children's own wait timeout: a day. The supervisor watches them (a silent process is a
/// fault within --liveness-ms, a child that never starts one after --timeout-ms), so a child
/// must not give up on a peer the supervisor is holding for.
const CHILD_TIMEOUT_MS: u64 = 24 * 3600 * 1000;

/// How often the supervisor looks at its children.
const LOOK: Duration = Duration::from_millis(10);

/// The liveness bound of `opts`: `--liveness-ms`, or 100 ms in lockstep and the larger of
/// 100 ms and five periods in real time.
fn liveness_bound(opts: &Options, dt: f64) -> Duration {
    let floor = Duration::from_millis(100);
    match (opts.liveness_ms, opts.mode) {
        (Some(ms), _) => Duration::from_millis(ms),
        (None, LoopMode::Lockstep) => floor,
        (None, LoopMode::Realtime) => floor.max(Duration::from_secs_f64(5.0 * dt / opts.speed)),
    }
}

/// How often one agent is started again before its faults stop the run.
const MAX_RESTARTS: u32 = 5;

/// The supervisor's reports on `events` (cause fault), which the recorder records.
struct Faults {
    reports: hmas_bus::link::Reports,
    quiet: bool,
}

impl Faults {
    /// Joins the run's bus as `hmas-run` to report faults.
    fn open(run: &Run, opts: &Options, n: usize) -> Result<Self> {
        let limits = hmas_bus::services::Limits::of(opts.mode, n);
        let bus = hmas_bus::services::Bus::new(run, "hmas-run", limits)?;
        Ok(Self {
            reports: hmas_bus::link::Reports::open(bus)?,
            quiet: opts.quiet,
        })
    }

    /// Reports `action` (stop, hold, resume, restart) with `what` as its reason, and says it
    /// on stderr unless quiet (a stop the final report says); `tick`: the last tick of the
    /// process concerned.
    fn note(&self, action: &str, tick: u64, what: &str) {
        use hmas_model::automaton::{Cause, Outcome};
        if !self.quiet && action != "stop" {
            eprintln!("hmas: {what}");
        }
        let frame = hmas_runtime::msg::EventFrame::new(
            tick,
            0.0,
            action,
            "",
            "",
            Cause::Fault,
            Outcome::Noted,
            what,
        );
        // A recording without the report is the lesser loss than a supervisor that stalls.
        self.reports.report(&frame);
    }
}

/// How the supervisor watches the children.
struct Watching<'a> {
    watch: hmas_bus::liveness::Watch,
    bound: Duration,
    startup: Duration,
    /// The process held for (policy hold), and since when.
    holding: Option<(String, Instant)>,
    faults: Faults,
    launch: Launch<'a>,
}

impl Watching<'_> {
    /// The first child that stopped making progress, if one did: its index and the fault.
    fn fault(&mut self, procs: &[Proc]) -> Option<(usize, Fault)> {
        self.watch.collect();
        procs.iter().enumerate().find_map(|(j, p)| {
            if p.status.is_some() {
                return None;
            }
            let seen = self.watch.seen(&p.name);
            let late = match &seen {
                None => p.launched.elapsed() > self.startup,
                Some(s) if s.beat.phase == Phase::Done => s.ago > DONE_GRACE,
                Some(s) => s.ago > self.bound,
            };
            if !late {
                return None;
            }
            let state = kernel_state(p.child.id());
            let starved = !matches!(state, Some('T' | 't'))
                && seen
                    .as_ref()
                    .is_some_and(|s| s.ago <= self.bound * RUNNABLE_GRACE);
            let f = Fault {
                name: p.name.clone(),
                pid: p.child.id(),
                seen,
                state: in_words(state),
            };
            (!starved).then_some((j, f))
        })
    }

    /// Looks at the children and acts on a fault by its process's policy: a fault to stop the
    /// run for, if there is one.
    fn look(&mut self, procs: &mut [Proc]) -> Option<Stop> {
        let Some((j, f)) = self.fault(procs) else {
            if let Some((name, since)) = self.holding.take() {
                let what = format!(
                    "{name} is making progress again; the run goes on after {:.1} s held",
                    since.elapsed().as_secs_f64()
                );
                self.faults.note("resume", self.tick_of(&name), &what);
            }
            return None;
        };
        let tick = f.seen.as_ref().map_or(0, |s| s.beat.tick);
        let policy = self.launch.opts.on_fault.of(&f.name);
        match policy {
            // One that never started will not start by waiting or starting it again.
            _ if f.seen.is_none() => return self.stop(f, tick),
            FaultPolicy::Stop => return self.stop(f, tick),
            FaultPolicy::Hold if self.holding.is_none() => {
                let what = format!("{}; holding the run for it (--on-fault hold)", f.describe());
                self.faults.note("hold", tick, &what);
                self.holding = Some((f.name, Instant::now()));
            }
            FaultPolicy::Hold => {}
            FaultPolicy::Restart => {
                let why = f.describe();
                if let Err(e) = self.restart(&mut procs[j], &why, tick) {
                    self.faults.note("stop", tick, &e);
                    return Some(Stop::Fault(f));
                }
            }
        }
        None
    }

    /// Reports the stop for fault `f`.
    fn stop(&self, f: Fault, tick: u64) -> Option<Stop> {
        let what = format!("{}; stopping the run (--on-fault stop)", f.describe());
        self.faults.note("stop", tick, &what);
        Some(Stop::Fault(f))
    }

    /// The last tick `name` beat with.
    fn tick_of(&self, name: &str) -> u64 {
        self.watch.seen(name).map_or(0, |s| s.beat.tick)
    }

    /// A child ended with `status`: whether the run goes on without stopping (it ended well,
    /// or it was started again), else the stop.
    fn ended(&mut self, procs: &mut [Proc], j: usize, status: ExitStatus) -> Option<Stop> {
        let p = &procs[j];
        let expected =
            status.success() || (p.name == "plant" && status.code() == Some(EXIT_DIVERGED as i32));
        if expected {
            return None;
        }
        let (pid, tick) = (p.child.id(), self.tick_of(&p.name));
        let why = format!("{} (pid {pid}) {}", p.name, describe(&status));
        if self.launch.opts.on_fault.of(&p.name) == FaultPolicy::Restart {
            match self.restart(&mut procs[j], &why, tick) {
                Ok(()) => return None,
                Err(e) => self.faults.note("stop", tick, &e),
            }
        } else {
            self.faults
                .note("stop", tick, &format!("{why}; stopping the run"));
        }
        Some(Stop::Died(procs[j].name.clone(), pid, status))
    }

    /// Starts `p` again (`why`: its fault), killing it first if it still runs; the reason to
    /// stop the run instead, if it cannot be.
    fn restart(&mut self, p: &mut Proc, why: &str, tick: u64) -> Result<(), String> {
        if p.restarts >= MAX_RESTARTS {
            return Err(format!(
                "{why}; it was started again {MAX_RESTARTS} times already: stopping the run"
            ));
        }
        if p.status.is_none() {
            let _ = p.child.kill();
            let _ = p.child.wait();
        }
        // The dead process's ports, so that its successor finds room in every service.
        let _ = self.launch.run.release_dead_nodes();
        let j = self.launch.names().iter().position(|n| *n == p.name);
        let fresh = self
            .launch
            .one(&p.name, j.unwrap_or(0))
            .map_err(|e| format!("{why}; {e:#}: stopping the run"))?;
        let restarts = p.restarts + 1;
        *p = Proc { restarts, ..fresh };
        self.watch.forget(&p.name);
        let what = format!(
            "{why}; started it again as pid {} (--on-fault restart, {restarts} of {MAX_RESTARTS})",
            p.child.id()
        );
        self.faults.note("restart", tick, &what);
        Ok(())
    }
}

/// Waits until every child has ended; stops them all as soon as one fails (unless it is
/// started again), stops making progress (by its policy) or a signal comes.
fn supervise(
    procs: &mut [Proc],
    signals: &crossbeam::channel::Receiver<i32>,
    limit: Option<Instant>,
    watching: &mut Watching,
) -> Option<Stop> {
    use nix::sys::signal::Signal;
    let mut stop: Option<Stop> = None;
    let mut kill_at: Option<Instant> = None;
    loop {
        for j in 0..procs.len() {
            let p = &mut procs[j];
            let Ok(Some(status)) = p.status.map_or_else(|| p.child.try_wait(), |_| Ok(None)) else {
                continue;
            };
            p.status = Some(status);
            if stop.is_none() {
                stop = watching.ended(procs, j, status);
            }
        }
        if procs.iter().all(|p| p.status.is_some()) {
            return stop;
        }
        if stop.is_none() {
            stop = watching.look(procs);
        }
        if stop.is_none() && limit.is_some_and(|t| Instant::now() >= t) {
            stop = Some(Stop::TimeLimit);
        }
        if stop.is_some() && kill_at.is_none() {
            terminate(procs, Signal::SIGTERM);
            // A stopped process acts on SIGTERM only once it runs again.
            terminate(procs, Signal::SIGCONT);
            kill_at = Some(Instant::now() + GRACE);
        }
        match signals.recv_timeout(LOOK) {
            Ok(sig) if sig == SIGINT || sig == SIGTERM => {
                if stop.is_none() {
                    stop = Some(Stop::Signal(sig));
                } else {
                    // A second Ctrl-C: stop waiting for anyone.
                    terminate(procs, Signal::SIGKILL);
                }
            }
            _ => {
                if kill_at.is_some_and(|t| Instant::now() >= t) {
                    terminate(procs, Signal::SIGKILL);
                }
            }
        }
    }
}

fn report(
    opts: &Options,
    procs: &[Proc],
    stop: Option<Stop>,
    elapsed: Duration,
    stats: Option<hmas_runtime::LoopStats>,
    leftovers: Vec<PathBuf>,
) -> ExitCode {
    for p in &leftovers {
        say!(opts, "hmas: warning: could not remove {}", p.display());
    }
    let recording = opts
        .out
        .as_deref()
        .map(|o| format!("; {}", recording_state(o)))
        .unwrap_or_default();
    let diverged = procs.iter().any(|p| {
        p.name == "plant" && p.status.and_then(|s| s.code()) == Some(EXIT_DIVERGED as i32)
    });
    match stop {
        None if diverged => {
            say!(
                opts,
                "hmas: the run stopped early: the scenario diverges{recording}"
            );
            ExitCode::from(1)
        }
        None => {
            let Some(s) = stats else {
                say!(opts, "hmas: the run ended in {elapsed:.3?}{recording}");
                return ExitCode::SUCCESS;
            };
            let l = &s.loop_us;
            say!(
                opts,
                "hmas: ran {} ticks with {} processes in {:.3} s ({:.0} ticks/s); loop p50 {:.1} \
                 µs, p99 {:.1} µs, max {:.1} µs; {} missed, {} rejected{recording}",
                s.ticks,
                procs.len(),
                s.seconds,
                s.ticks as f64 / s.seconds,
                l.p50,
                l.p99,
                l.max,
                s.missed,
                s.rejected
            );
            ExitCode::SUCCESS
        }
        Some(Stop::Signal(sig)) => {
            eprintln!(
                "hmas: {}: stopped every process of the run{recording}",
                signal_name(sig)
            );
            ExitCode::from(128 + sig as u8)
        }
        Some(Stop::TimeLimit) => {
            say!(opts, "hmas: stopped the run at its time limit{recording}");
            ExitCode::SUCCESS
        }
        Some(Stop::Died(name, pid, status)) => {
            eprintln!(
                "hmas: {name} (pid {pid}) {}; stopped the rest of the run{recording}",
                describe(&status)
            );
            ExitCode::from(1)
        }
        Some(Stop::Fault(f)) => {
            eprintln!(
                "hmas: {}; stopped the run (--on-fault stop){recording}",
                f.describe()
            );
            ExitCode::from(1)
        }
    }
}

/// The recording `out` after the run, in words: finished (it opens as it is), or recovered
/// here (a recorder that died leaves a file without its summary: `hmas recover` runs on it in
/// place), or what is wrong with it.
fn recording_state(out: &Path) -> String {
    if hmas_recorder::read::info(out).is_ok() {
        return format!("{} is finished", out.display());
    }
    let fixed = out.with_extension("recovering.mcap");
    let recovered = hmas_recorder::recover(out, &fixed).and_then(|_| {
        std::fs::rename(&fixed, out).map_err(|cause| hmas_recorder::Error::Io {
            path: out.display().to_string(),
            cause,
        })?;
        hmas_recorder::read::info(out)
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
    fn policies_parse_per_role() {
        let p: FaultPolicies = "hold,agent=restart".parse().unwrap();
        assert_eq!(p.of("plant"), FaultPolicy::Hold);
        assert_eq!(p.of("recorder"), FaultPolicy::Hold);
        assert_eq!(p.of("agent-3"), FaultPolicy::Restart);
        let bare: FaultPolicies = "restart".parse().unwrap();
        assert_eq!(bare.of("coordinator"), FaultPolicy::Stop);
        assert_eq!(bare.of("agent-0"), FaultPolicy::Restart);
        assert_eq!(
            bare.to_string(),
            "plant=stop,coordinator=stop,recorder=stop,agent=restart"
        );
        let later: FaultPolicies = "recorder=hold,stop".parse().unwrap();
        assert_eq!(later, FaultPolicies::STOP);
        for bad in ["coordinator=restart", "pause", "robot=hold", "agent="] {
            assert!(bad.parse::<FaultPolicies>().is_err(), "{bad}");
        }
    }
}
