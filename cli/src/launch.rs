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
    /// When a process stops making progress (silent for longer than --liveness-ms: stopped,
    /// hung): `stop` ends the run (finishes the file, exits 1 naming it); `hold` (lockstep)
    /// waits for it, saying so, and the run goes on when it does. A process that dies always
    /// stops the run.
    #[arg(long, default_value = "stop", value_name = "POLICY")]
    pub on_fault: FaultPolicy,
    /// How long a process may go without a sign of life before it is a fault, ms (default:
    /// 100 in lockstep; in real time the larger of 100 and five periods).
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

/// What `hmas run` does when a process stops making progress.
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum FaultPolicy {
    /// Stop the run: finish the recording, exit non-zero naming the process.
    Stop,
    /// Lockstep: wait for the process, saying so; the run goes on when it does.
    Hold,
}

/// What a run gave.
#[derive(Debug)]
pub struct Outcome {
    /// The exit code `hmas run` reports.
    pub code: ExitCode,
    /// The plant's figures (none if the plant never ran).
    pub stats: Option<hmas_plant::LoopStats>,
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

/// The file in a run's root that says what the run is (read by `hmas ps` and `hmas event`).
pub const INFO_FILE: &str = "info";

/// One child process.
struct Proc {
    name: String,
    child: Child,
    status: Option<ExitStatus>,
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
    /// What the kernel says it is doing.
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

/// What the kernel says process `pid` is doing (`/proc/<pid>/stat`), in words.
fn kernel_state(pid: u32) -> &'static str {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).unwrap_or_default();
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, rest)| rest.trim_start().chars().next());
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
        started: Instant::now(),
        policy: opts.on_fault,
        quiet: opts.quiet,
        holding: None,
    };
    let started = Instant::now();
    let spawned = spawn_all(&bins, opts, &run, n);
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
    let stats = hmas_plant::read_stats(run.root());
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
    let info = format!(
        "scenario={}\nagents={n}\nmode={}\nwait={}\nout={}\n",
        opts.scenario.display(),
        opts.mode,
        opts.wait,
        opts.out
            .as_deref()
            .map(|p| p.display().to_string())
            .unwrap_or_default()
    );
    let path = run.root().join(INFO_FILE);
    hmas_bus::run::write_private(&path, info.as_bytes())
        .with_context(|| format!("cannot write {}", path.display()))
}

fn spawn_all(bins: &Bins, opts: &Options, run: &Run, n: usize) -> Result<Vec<Proc>> {
    let common = |bin: &Path| {
        let mut c = Command::new(bin);
        c.arg("--run")
            .arg(run.id())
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
        c
    };
    let mut jobs: Vec<(String, Command)> = Vec::new();
    let readers = n + 1 + usize::from(opts.out.is_some());
    let mut plant = common(&bins.plant);
    plant.arg("--readers").arg(readers.to_string());
    plant.arg("--speed").arg(opts.speed.to_string());
    if let Some(d) = opts.deadline_us {
        plant.arg("--deadline-us").arg(d.to_string());
    }
    jobs.push(("plant".into(), plant));
    jobs.push(("coordinator".into(), common(&bins.coordinator)));
    if let Some(out) = &opts.out {
        let mut rec = common(&bins.recorder);
        rec.arg("--out")
            .arg(out)
            .arg("--record-every")
            .arg(opts.record_every.to_string());
        jobs.push(("recorder".into(), rec));
    }
    for i in 0..n {
        let mut a = common(&bins.agent);
        a.arg("--index").arg(i.to_string());
        jobs.push((format!("agent-{i}"), a));
    }
    let mut procs: Vec<Proc> = Vec::with_capacity(jobs.len());
    for (j, (name, mut cmd)) in jobs.into_iter().enumerate() {
        let child = match cmd.spawn() {
            Ok(c) => c,
            Err(e) => {
                terminate(&mut procs, nix::sys::signal::Signal::SIGKILL);
                for p in &mut procs {
                    let _ = p.child.wait();
                }
                bail!("cannot start {name}: {e}");
            }
        };
        opts.cpus.pin(child.id(), &name, j)?;
        procs.push(Proc {
            name,
            child,
            status: None,
        });
    }
    Ok(procs)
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

/// How the supervisor watches the children.
struct Watching {
    watch: hmas_bus::liveness::Watch,
    bound: Duration,
    startup: Duration,
    started: Instant,
    policy: FaultPolicy,
    quiet: bool,
    /// The process held for (policy hold), and since when.
    holding: Option<(String, Instant)>,
}

impl Watching {
    /// The first child that stopped making progress, if one did.
    fn fault(&mut self, procs: &[Proc]) -> Option<Fault> {
        self.watch.collect();
        procs.iter().filter(|p| p.status.is_none()).find_map(|p| {
            let seen = self.watch.seen(&p.name);
            let late = match &seen {
                None => self.started.elapsed() > self.startup,
                Some(s) => s.ago > self.bound,
            };
            late.then(|| Fault {
                name: p.name.clone(),
                pid: p.child.id(),
                seen,
                state: kernel_state(p.child.id()),
            })
        })
    }

    /// Looks at the children: a fault to stop the run for, under the policy (hold: says so
    /// once, and again when the process is back).
    fn look(&mut self, procs: &[Proc]) -> Option<Stop> {
        let fault = self.fault(procs);
        if self.policy == FaultPolicy::Stop || fault.as_ref().is_some_and(|f| f.seen.is_none()) {
            return fault.map(Stop::Fault);
        }
        match (&self.holding, fault) {
            (None, Some(f)) => {
                if !self.quiet {
                    eprintln!(
                        "hmas: {}; holding the run for it (--on-fault hold)",
                        f.describe()
                    );
                }
                self.holding = Some((f.name, Instant::now()));
            }
            (Some((name, since)), None) => {
                if !self.quiet {
                    eprintln!(
                        "hmas: {name} is making progress again; the run goes on after {:.1} s held",
                        since.elapsed().as_secs_f64()
                    );
                }
                self.holding = None;
            }
            _ => {}
        }
        None
    }
}

/// Waits until every child has ended; stops them all as soon as one fails, stops making
/// progress (under the stop policy) or a signal comes.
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
        for p in procs.iter_mut().filter(|p| p.status.is_none()) {
            let Ok(Some(status)) = p.child.try_wait() else {
                continue;
            };
            p.status = Some(status);
            let expected = status.success()
                || (p.name == "plant" && status.code() == Some(EXIT_DIVERGED as i32));
            if stop.is_none() && !expected {
                stop = Some(Stop::Died(p.name.clone(), p.child.id(), status));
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
    stats: Option<hmas_plant::LoopStats>,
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
