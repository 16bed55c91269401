//! Watching the processes of a run: who stopped making progress (liveness beats and what the
//! kernel says of the process), what its policy says to do, and the reports of every action
//! on the run's events, which the recorder records.

use crate::launch::{describe, terminate, Launch, Proc, GRACE};
use crate::policy::FaultPolicy;
use crate::Config;
use anyhow::Result;
use hmas_plumbing::liveness::Phase;
use hmas_plumbing::process::EXIT_DIVERGED;
use hmas_plumbing::Run;
use hmas_runtime::LoopMode;
use signal_hook::consts::{SIGINT, SIGTERM};
use std::process::ExitStatus;
use std::time::{Duration, Instant};

/// Why a run stopped before its end.
pub(crate) enum Stop {
    /// The caller's play is done, and the processes beside it are to stop
    /// ([`crate::Beside::stop_after`]).
    PlayDone,
    Signal(i32),
    Died(String, u32, String),
    TimeLimit,
    Fault(Fault),
    /// A fault the supervisor was told of (the plant's word on a refused control), or a
    /// refusal of an agent from outside: what, in words.
    Said(String),
    /// The caller's play failed: why.
    Played(String),
}

/// A process that stopped making progress.
pub(crate) struct Fault {
    name: String,
    pid: u32,
    /// Its last beat (none: it never started).
    seen: Option<hmas_plumbing::liveness::Seen>,
    /// What the kernel says it is doing, in words (and in which system call it waits).
    state: String,
    /// How long ago the plant ended, when this process still waits for a peer: nothing will
    /// come ([`stranded`]).
    stranded: Option<Duration>,
    /// Whether it is an agent from outside (docs/protocol.md), which its user knows by its
    /// number rather than its process's name.
    external: bool,
}

impl Fault {
    /// Who: `agent-1 (pid 812)`, or for an agent from outside `agent-1 (pid 812; agent 2,
    /// yours)`.
    fn who(&self) -> String {
        match self.external {
            true => format!(
                "{} (pid {}; {}, yours)",
                self.name,
                self.pid,
                person(&self.name)
            ),
            false => format!("{} (pid {})", self.name, self.pid),
        }
    }

    /// The fault in words: who, since when, at which tick, in which state.
    pub(crate) fn describe(&self) -> String {
        match (&self.seen, self.stranded) {
            (Some(s), Some(ago)) => format!(
                "{} still waits for a peer after tick {}, but the plant ended {} ms ago \
                 and nothing more will come ({})",
                self.who(),
                s.beat.tick,
                ago.as_millis(),
                self.state
            ),
            (None, _) => format!(
                "{} did not start: no sign of life since it was launched ({})",
                self.who(),
                self.state
            ),
            (Some(s), _) if s.beat.phase == Phase::Done => format!(
                "{} said it was done after tick {} but has not exited for {} s ({})",
                self.who(),
                s.beat.tick,
                s.ago.as_secs(),
                self.state
            ),
            (Some(s), None) => format!(
                "{} stopped making progress after tick {}: no sign of life for {} ms ({})",
                self.who(),
                s.beat.tick,
                s.ago.as_millis(),
                self.state
            ),
        }
    }
}

/// The agent a process of one agent is to people (`agent-1` is `agent 2`, numbered from 1 as
/// on the command line), or its name.
fn person(name: &str) -> String {
    name.strip_prefix("agent-")
        .and_then(|i| i.parse::<usize>().ok())
        .map_or_else(|| name.to_owned(), |i| format!("agent {}", i + 1))
}

/// What the kernel says process `pid` is doing: the state letter of `/proc/<pid>/stat`.
fn kernel_state(pid: u32) -> Option<char> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = stat.rsplit_once(')')?;
    rest.trim_start().chars().next()
}

/// The system call process `pid`'s main thread is in (`/proc/<pid>/syscall`), by name where
/// it is one a run's process waits in, so that a fault says what a sleeping process waits for
/// (a lock, a timer, a socket); `None` when it runs in user space or the kernel does not say.
fn syscall(pid: u32) -> Option<String> {
    let text = std::fs::read_to_string(format!("/proc/{pid}/syscall")).ok()?;
    let number: i64 = text.split_whitespace().next()?.parse().ok()?;
    Some(syscall_name(number).map_or_else(|| format!("system call {number}"), str::to_owned))
}

/// The name of an x86-64 system call a process of a run may wait in.
fn syscall_name(number: i64) -> Option<&'static str> {
    if !cfg!(target_arch = "x86_64") {
        return None;
    }
    Some(match number {
        0 => "read",
        1 => "write",
        7 => "poll",
        23 => "select",
        35 => "nanosleep",
        61 => "wait4",
        202 => "futex (a lock or a condition)",
        230 => "clock_nanosleep (a timer)",
        232 => "epoll_wait",
        270 => "pselect6",
        271 => "ppoll",
        281 => "epoll_pwait",
        _ => return None,
    })
}

/// A process's kernel state in words, with the system call it waits in when it sleeps.
fn described(pid: u32) -> (Option<char>, String) {
    let state = kernel_state(pid);
    let words = in_words(state);
    let call = matches!(state, Some('S' | 'D'))
        .then(|| syscall(pid))
        .flatten();
    let text = match call {
        Some(c) => format!("{words}, in {c}"),
        None => words.to_owned(),
    };
    (state, text)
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

/// The CPU time process `pid` has used so far, all its threads, user and system
/// (`/proc/<pid>/stat`, in clock ticks: 10 ms on Linux).
fn cpu_time(pid: u32) -> Option<Duration> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    let (_, rest) = stat.rsplit_once(')')?;
    // After the name: state (field 3), …, utime (14), stime (15).
    let mut fields = rest.split_whitespace().skip(11);
    let ticks: u64 = fields.next()?.parse::<u64>().ok()? + fields.next()?.parse::<u64>().ok()?;
    let hz = nix::unistd::sysconf(nix::unistd::SysconfVar::CLK_TCK).ok()??;
    Some(Duration::from_secs_f64(ticks as f64 / hz as f64))
}

/// How many liveness bounds a silent process that sleeps in the kernel may stay silent: on a
/// busy machine it most likely waits for a lock a peer's cleanup holds (seen on two CPUs: 102 ms
/// asleep for a plant while an agent was started again), so it is a fault only after this much
/// longer. A lock that never ends is still found, later. One the kernel calls stopped
/// (SIGSTOP, a debugger) is a fault after the bound; one in uninterruptible sleep (`D`: the
/// kernel's own I/O, seen from 103 ms for a recorder ending to 4 s in `rmdir` for 258 processes
/// ending at once) after the start-up bound (`--timeout-ms`); one it calls runnable, see
/// [`Suspect`].
const ASLEEP_GRACE: u32 = 10;

/// A runnable process found silent, watched for evidence: a runnable process that does not
/// beat either runs a loop that never beats (a fault) or waits for a CPU (on an overloaded
/// machine: seen on two CPUs with eight runs at once, processes runnable and silent for over a
/// second while they got no CPU). So it is a fault once it has run for a liveness bound on a
/// CPU since it was found silent without beating, or once it was silent for the start-up
/// bound (`--timeout-ms`) whatever it ran.
pub(crate) struct Suspect {
    /// When it was found silent.
    since: Instant,
    /// Its CPU time then.
    cpu: Duration,
}

/// How long a process that said it is done with the run ([`Phase::Done`]: finishing its
/// files, releasing its ports) may take to exit before that is a fault.
const DONE_GRACE: Duration = Duration::from_secs(60);

/// How often the supervisor looks at its children.
const LOOK: Duration = Duration::from_millis(10);

/// How often the supervisor leaves the processes' live figures for `hmas top`.
const PUBLISH: Duration = Duration::from_millis(200);

/// The liveness bound of `config`: its own, or 100 ms in lockstep and the larger of
/// 100 ms and five periods in real time.
pub(crate) fn liveness_bound(config: &Config, dt: f64) -> Duration {
    let floor = Duration::from_millis(100);
    match (config.liveness, config.mode) {
        (Some(bound), _) => bound,
        (None, LoopMode::Lockstep) => floor,
        (None, LoopMode::Realtime) => floor.max(Duration::from_secs_f64(5.0 * dt / config.speed)),
    }
}

/// How long ago the plant ended (`plant_ended`), if a process whose last beat is `seen` still
/// waits for a peer more than `bound` after that: every process waits, in the end, for the
/// plant's next state or what it causes, so one still waiting then is stuck (seen once: a
/// recorder waiting for a control that never came, with a day left of its own bound).
fn stranded(
    plant_ended: Option<Instant>,
    seen: &Option<hmas_plumbing::liveness::Seen>,
    bound: Duration,
) -> Option<Duration> {
    let ago = plant_ended?.elapsed();
    let waits = seen
        .as_ref()
        .is_some_and(|s| s.beat.phase == Phase::Waiting);
    (waits && ago > bound).then_some(ago)
}

/// How often one agent is started again before its faults stop the run.
const MAX_RESTARTS: u32 = 5;

/// Why a process that failed was not started again, which stops the run; `why` is its fault.
#[derive(Debug, thiserror::Error)]
pub(crate) enum Unrestarted {
    /// It was started again [`MAX_RESTARTS`] times already.
    #[error("{why}; it was started again {MAX_RESTARTS} times already: stopping the run")]
    TooOften { why: String },
    /// It could not be started (`cause` is not the error's `source()`: the message says it,
    /// with its causes, before its end).
    #[error("{why}; {cause:#}: stopping the run")]
    Start { why: String, cause: anyhow::Error },
}

/// The supervisor's reports on `events` (cause fault), which the recorder records.
pub(crate) struct Faults {
    reports: hmas_links::Reports,
    quiet: bool,
}

impl Faults {
    /// Joins the run as `hmas-run` to report faults (on a link that carries no reports, they
    /// go to stderr only).
    pub(crate) fn open(run: &Run, config: &Config, n: usize) -> Result<Self> {
        let to = hmas_links::Outside {
            run,
            link: config.link,
            mode: config.mode,
            agents: n,
        };
        Ok(Self {
            reports: hmas_links::Reports::open(&to, "hmas-run")?,
            quiet: config.quiet,
        })
    }

    /// Reports `action` (stop, hold, resume, restart) with `what` as its reason, and says it
    /// on stderr unless quiet (a stop the final report says); `tick`: the last tick of the
    /// process concerned.
    pub(crate) fn note(&self, action: &str, tick: u64, what: &str) {
        if !self.quiet && action != "stop" {
            eprintln!("hmas: {what}");
        }
        let frame = hmas_runtime::msg::EventFrame::fault(tick, action, what);
        // A recording without the report is the lesser loss than a supervisor that stalls.
        self.reports.report(&frame);
    }
}

/// How the supervisor watches the children.
pub(crate) struct Watching<'a> {
    /// When the plant ended (none while it runs): after it, no process has a peer to wait for.
    pub(crate) plant_ended: Option<Instant>,
    /// The children's beats.
    pub(crate) watch: hmas_plumbing::liveness::Watch,
    /// The liveness bound.
    pub(crate) bound: Duration,
    /// How long a child may take to its first beat.
    pub(crate) startup: Duration,
    /// The process held for (policy hold), and since when.
    pub(crate) holding: Option<(String, Instant)>,
    /// Runnable processes found silent, by pid.
    pub(crate) suspects: std::collections::BTreeMap<u32, Suspect>,
    /// When the processes' live figures were last left for `hmas top` ([`PUBLISH`]).
    pub(crate) published: Option<Instant>,
    /// Where actions are reported.
    pub(crate) faults: Faults,
    /// The agents from outside: their claims, checked, and how long they may take to attach.
    pub(crate) outside: crate::outside::Outside,
    /// How to start a child again.
    pub(crate) launch: Launch<'a>,
}

impl Watching<'_> {
    /// The first child that stopped making progress, if one did: its index and the fault.
    fn fault(&mut self, procs: &[Proc]) -> Option<(usize, Fault)> {
        procs.iter().enumerate().find_map(|(j, p)| {
            if p.status.is_some() {
                return None;
            }
            // An agent from outside that has not declared itself is watched by
            // `Outside::look`.
            let pid = p.pid()?;
            // A beat of a predecessor (started again in its place) is not one of this process.
            let seen = self.watch.seen(&p.name).filter(|s| s.beat.pid == pid);
            let stranded = stranded(self.plant_ended, &seen, self.startup);
            let startup = match p.external() {
                true => self.outside.attach,
                false => self.startup,
            };
            let late = match &seen {
                _ if stranded.is_some() => true,
                None => p.launched.elapsed() > startup,
                Some(s) if s.beat.phase == Phase::Done => s.ago > DONE_GRACE,
                Some(s) => s.ago > self.bound,
            };
            if !late {
                self.suspects.remove(&pid);
                return None;
            }
            let (state, mut words) = described(pid);
            let fault = match (&seen, state) {
                _ if stranded.is_some() => true,
                (None, _) | (_, Some('T' | 't')) => true,
                (Some(s), _) if s.beat.phase == Phase::Done => true,
                (Some(s), Some('R')) => {
                    let (ran, since) = self.ran_since_silent(pid);
                    words = format!(
                        "{words}: it ran {} ms on a CPU in the {} ms since it was found silent",
                        ran.as_millis(),
                        since.as_millis()
                    );
                    ran >= self.bound || s.ago > self.startup
                }
                // Uninterruptible: the kernel's own I/O (seen: 4 s in `rmdir` with 258
                // processes ending at once), not a wait of the process's making.
                (Some(s), Some('D')) => s.ago > self.startup,
                (Some(s), _) => s.ago > self.bound * ASLEEP_GRACE,
            };
            fault.then(|| {
                let f = Fault {
                    name: p.name.clone(),
                    pid,
                    seen,
                    state: words,
                    stranded,
                    external: p.external(),
                };
                (j, f)
            })
        })
    }

    /// How long runnable process `pid` has run on a CPU since it was first found silent, and
    /// how long ago that was (from now on, if it is now).
    fn ran_since_silent(&mut self, pid: u32) -> (Duration, Duration) {
        let cpu = cpu_time(pid).unwrap_or_default();
        let s = self.suspects.entry(pid).or_insert(Suspect {
            since: Instant::now(),
            cpu,
        });
        (cpu.saturating_sub(s.cpu), s.since.elapsed())
    }

    /// Looks at the children and acts on a fault by its process's policy: a fault to stop the
    /// run for, if there is one.
    fn look(&mut self, procs: &mut [Proc]) -> Option<Stop> {
        if let Some(stop) = self.outside.look(procs, &self.faults) {
            return Some(stop);
        }
        for r in self.watch.reports() {
            if let Some(stop) = self.reported(procs, r) {
                return Some(stop);
            }
        }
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
        let policy = self.launch.config.on_fault.of(&f.name);
        match policy {
            // One that never started will not start by waiting or starting it again, nor will
            // one whose plant ended get what it waits for.
            _ if f.seen.is_none() || f.stranded.is_some() => return self.stop(f, tick),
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
                    self.faults.note("stop", tick, &e.to_string());
                    return Some(Stop::Fault(f));
                }
            }
        }
        None
    }

    /// Acts on report `r` (a control the plant refused) by its culprit's policy: the stop, if
    /// it stops the run.
    fn reported(&mut self, procs: &mut [Proc], r: hmas_plumbing::liveness::Report) -> Option<Stop> {
        let culprit = procs.iter().position(|p| hosts(&p.name, &r.about));
        let policy = culprit.map(|j| self.launch.config.on_fault.of(&procs[j].name));
        match (culprit, policy) {
            (Some(_), Some(FaultPolicy::Hold)) => {
                let what = format!(
                    "{}; the run goes on (--on-fault hold): in lockstep it waits for a control \
                     the plant can take, in real time the agent's previous one stands in",
                    r.what
                );
                self.faults.note("hold", r.tick, &what);
                None
            }
            (Some(j), Some(FaultPolicy::Restart)) => {
                let e = self.restart(&mut procs[j], &r.what, r.tick).err()?;
                self.faults.note("stop", r.tick, &e.to_string());
                Some(Stop::Said(e.to_string()))
            }
            _ => {
                let what = format!("{}; stopping the run (--on-fault stop)", r.what);
                self.faults.note("stop", r.tick, &what);
                Some(Stop::Said(r.what))
            }
        }
    }

    /// Ends the watch of the agents from outside that are gone, of every one once the run is
    /// being stopped (`over`), of those that never came once the plant ended, and of those
    /// still there a grace after the plant ended: hmas does not stop them, they end on the
    /// run's final state or its directory's removal. The stop, if one is gone before it said it
    /// was done while the run goes on.
    fn outside_ended(&mut self, procs: &mut [Proc], over: bool) -> Option<Stop> {
        let lingered = self.plant_ended.is_some_and(|t| t.elapsed() > GRACE);
        let mut stop = None;
        for p in procs
            .iter_mut()
            .filter(|p| p.external() && p.status.is_none())
        {
            let tick = self.tick_of(&p.name);
            let done = self
                .watch
                .seen(&p.name)
                .is_some_and(|s| s.beat.phase == Phase::Done);
            let ended = match p.declared {
                Some(pid) if !crate::outside::alive(pid) => {
                    if !done && !over && self.plant_ended.is_none() && stop.is_none() {
                        let how = format!(
                            "is gone after tick {tick} without saying it was done ({}, a \
                             process of yours: hmas cannot start it again)",
                            person(&p.name)
                        );
                        let why = format!("{} (pid {pid}) {how}", p.name);
                        self.faults
                            .note("stop", tick, &format!("{why}; stopping the run"));
                        stop = Some(Stop::Died(p.name.clone(), pid, how));
                    }
                    true
                }
                None => over || self.plant_ended.is_some(),
                // A run being stopped publishes nothing more: the agent learns of the end by
                // the run's directory going, which waits for nothing of it.
                Some(_) if over => true,
                Some(pid) if lingered => {
                    eprintln!(
                        "hmas: {} (pid {pid}, from outside) still runs after the run ended; left \
                         alone",
                        p.name
                    );
                    true
                }
                Some(_) => false,
            };
            if ended {
                p.status = Some(std::os::unix::process::ExitStatusExt::from_raw(0));
            }
        }
        stop
    }

    /// Reports the stop for fault `f`.
    fn stop(&self, f: Fault, tick: u64) -> Option<Stop> {
        let what = format!("{}; stopping the run (--on-fault stop)", f.describe());
        self.faults.note("stop", tick, &what);
        Some(Stop::Fault(f))
    }

    /// Leaves what the supervisor knows of every process for `hmas top`
    /// ([`hmas_plumbing::live::Processes`]), at most every [`PUBLISH`].
    fn publish(&mut self, procs: &[Proc]) {
        use hmas_plumbing::live::{ProcessLive, Processes};
        if self.published.is_some_and(|t| t.elapsed() < PUBLISH) {
            return;
        }
        self.published = Some(Instant::now());
        let holding = self.holding.as_ref().map(|(name, _)| name.as_str());
        let processes = procs
            .iter()
            .map(|p| {
                let seen = self.watch.seen(&p.name);
                let state = match p.status {
                    Some(s) if s.success() => "ended".to_owned(),
                    Some(s) => format!("ended ({s})"),
                    None if holding == Some(p.name.as_str()) => "held".to_owned(),
                    None if p.restarts > 0 => format!("ok (restarted {}×)", p.restarts),
                    None => "ok".to_owned(),
                };
                ProcessLive {
                    name: p.name.clone(),
                    pid: p.pid().unwrap_or(0),
                    tick: seen.as_ref().map_or(0, |s| s.beat.tick),
                    phase: seen
                        .as_ref()
                        .map_or("starting", |s| s.beat.phase.name())
                        .to_owned(),
                    beat_age_ms: seen.as_ref().map_or(0.0, |s| s.ago.as_secs_f64() * 1e3),
                    state,
                    external: p.external(),
                }
            })
            .collect();
        let snapshot = Processes { processes };
        let dir = self.launch.run.dir();
        let _ = hmas_plumbing::live::write(dir, hmas_plumbing::live::PROCESSES, &snapshot);
    }

    /// The last tick `name` beat with.
    fn tick_of(&self, name: &str) -> u64 {
        self.watch.seen(name).map_or(0, |s| s.beat.tick)
    }

    /// The controls process `name` (the plant) last said it replaced.
    fn misses_of(&self, name: &str) -> u32 {
        self.watch.seen(name).map_or(0, |s| s.beat.misses)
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
        let (pid, tick) = (p.pid().unwrap_or(0), self.tick_of(&p.name));
        let mut how = describe(&status);
        if let Some(words) = crate::logs::last_words(self.launch.run.root(), &p.name) {
            how = format!("{how} ({words})");
        }
        let why = format!("{} (pid {pid}) {how}", p.name);
        if self.launch.config.on_fault.of(&p.name) == FaultPolicy::Restart {
            match self.restart(&mut procs[j], &why, tick) {
                Ok(()) => return None,
                Err(e) => self.faults.note("stop", tick, &e.to_string()),
            }
        } else {
            self.faults
                .note("stop", tick, &format!("{why}; stopping the run"));
        }
        Some(Stop::Died(procs[j].name.clone(), pid, how))
    }

    /// Starts `p` again (`why`: its fault), killing it first if it still runs; the reason to
    /// stop the run instead, if it cannot be.
    fn restart(&mut self, p: &mut Proc, why: &str, tick: u64) -> Result<(), Unrestarted> {
        if p.restarts >= MAX_RESTARTS {
            let why = why.to_owned();
            return Err(Unrestarted::TooOften { why });
        }
        if p.status.is_none() {
            crate::launch::kill(&mut p.child);
        }
        // The dead process's ports, so that its successor finds room in every service.
        let _ = hmas_links::release_dead(self.launch.config.link, self.launch.run);
        let j = self.launch.names().iter().position(|n| *n == p.name);
        let fresh =
            self.launch
                .one(&p.name, j.unwrap_or(0))
                .map_err(|cause| Unrestarted::Start {
                    why: why.to_owned(),
                    cause,
                })?;
        let restarts = p.restarts + 1;
        *p = Proc { restarts, ..fresh };
        if p.name == "plant" {
            self.plant_ended = None;
        }
        let what = format!(
            "{why}; started it again as pid {} (--on-fault restart, {restarts} of {MAX_RESTARTS})",
            p.pid().unwrap_or(0)
        );
        self.faults.note("restart", tick, &what);
        Ok(())
    }
}

/// Whether the process named `name` hosts the agent whose process name is `agent`
/// (`agent-3`): it is that process, or a host of several agents among which is agent 3.
fn hosts(name: &str, agent: &str) -> bool {
    let index = |n: &str, prefix| n.strip_prefix(prefix).map(hmas_runtime::agent::parse_range);
    match (index(name, "agents-"), index(agent, "agent-")) {
        _ if name == agent => true,
        (Some(Ok(range)), Some(Ok(one))) => range.contains(&one.start),
        _ => false,
    }
}

/// Waits until every child has ended, and the caller's play beside them if there is one;
/// stops them all as soon as one fails (unless it is started again), stops making progress
/// (by its policy), the play fails, or a signal comes. A stop stops the play too (its
/// termination flag, [`hmas_plumbing::stop::flag`]).
pub(crate) fn supervise(
    procs: &mut [Proc],
    signals: &crossbeam::channel::Receiver<i32>,
    limit: Option<Instant>,
    watching: &mut Watching,
    beside: Option<&crate::Played>,
) -> Option<Stop> {
    use nix::sys::signal::Signal;
    let mut stop: Option<Stop> = None;
    let mut kill_at: Option<Instant> = None;
    loop {
        for j in 0..procs.len() {
            let p = &mut procs[j];
            let Some(child) = p.child.as_mut().filter(|_| p.status.is_none()) else {
                continue;
            };
            let Ok(Some(status)) = child.try_wait() else {
                continue;
            };
            p.status = Some(status);
            if p.name == "plant" {
                watching.plant_ended = Some(Instant::now());
            }
            if stop.is_none() {
                stop = watching.ended(procs, j, status);
            }
        }
        if let Some(gone) = watching.outside_ended(procs, stop.is_some() || kill_at.is_some()) {
            stop = stop.or(Some(gone));
        }
        let played = beside.is_none_or(crate::Played::done);
        if played && procs.iter().all(|p| p.status.is_some()) {
            return stop;
        }
        if stop.is_none() {
            stop = watching.look(procs);
        }
        watching.publish(procs);
        if let Some(p) = &watching.launch.config.progress {
            p.set_tick(watching.tick_of("plant"), watching.misses_of("plant"));
        }
        if stop.is_none() {
            stop = beside
                .and_then(crate::Played::failed)
                .map(|why| Stop::Played(why.to_owned()));
        }
        if stop.is_none() && limit.is_some_and(|t| Instant::now() >= t) {
            stop = Some(Stop::TimeLimit);
        }
        if stop.is_none() && beside.is_some_and(|b| b.done() && b.stop_after) {
            stop = Some(Stop::PlayDone);
        }
        if stop.is_some() && kill_at.is_none() {
            if beside.is_some() {
                hmas_plumbing::stop::flag().store(true, std::sync::atomic::Ordering::Relaxed);
            }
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A process still waiting for a peer once the plant has ended is stuck after the bound;
    /// one at work (a recorder whose writer is behind), one done, or any while the plant runs
    /// is not.
    #[test]
    fn one_waiting_after_the_plant_ended_is_stranded_after_the_bound() {
        let seen = |phase| {
            Some(hmas_plumbing::liveness::Seen {
                beat: hmas_plumbing::liveness::Beat {
                    name: "recorder".into(),
                    pid: 1,
                    tick: 7,
                    misses: 0,
                    phase,
                },
                ago: Duration::ZERO,
            })
        };
        let bound = Duration::from_millis(50);
        let long_ago = Instant::now().checked_sub(Duration::from_millis(80));
        let found = stranded(long_ago, &seen(Phase::Waiting), bound);
        assert!(found.is_some_and(|ago| ago >= Duration::from_millis(80)));
        assert_eq!(
            stranded(Some(Instant::now()), &seen(Phase::Waiting), bound),
            None
        );
        assert_eq!(stranded(None, &seen(Phase::Waiting), bound), None);
        for phase in [Phase::Working, Phase::Done] {
            assert_eq!(stranded(long_ago, &seen(phase), bound), None);
        }
        assert_eq!(stranded(long_ago, &None, bound), None);
    }

    /// A process's CPU time is read as it grows: spinning here shows, in clock ticks.
    #[test]
    fn cpu_time_counts_what_a_process_ran() {
        let pid = std::process::id();
        let before = cpu_time(pid).unwrap();
        let start = Instant::now();
        while cpu_time(pid).unwrap() < before + Duration::from_millis(50) {
            assert!(
                start.elapsed() < Duration::from_secs(60),
                "no CPU time counted"
            );
            for _ in 0..100_000 {
                std::hint::black_box(0u64);
            }
        }
        assert_eq!(cpu_time(u32::MAX), None);
    }

    /// A process asleep on a timer is described as such, with the call it sleeps in.
    #[test]
    fn a_sleeping_process_is_described_with_its_system_call() {
        let mut child = std::process::Command::new("sleep")
            .arg("5")
            .spawn()
            .unwrap();
        let pid = child.id();
        let deadline = Instant::now() + Duration::from_secs(5);
        let mut seen = described(pid);
        while seen.0 != Some('S') && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(10));
            seen = described(pid);
        }
        child.kill().unwrap();
        child.wait().unwrap();
        assert!(seen.1.starts_with("it sleeps in the kernel"), "{}", seen.1);
        if cfg!(target_arch = "x86_64") {
            assert!(seen.1.contains("nanosleep"), "{}", seen.1);
        }
    }
}
