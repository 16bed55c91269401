//! `hmas replay rerun`: the real process of one role — `hmas-agent`, `hmas-coordinator` or
//! `hmas-plant`, as `hmas run` starts it, over iceoryx2 in a run of its own — fed the recorded
//! inputs, open loop, its outputs compared with the recorded outputs bit for bit. It is how a
//! new build, or a changed law parameter (`--set`), is checked against a known recording.
//!
//! This thread plays the other roles' ports from the recording ([`hmas_format::frames`]):
//!
//! * agents: State(k) with Mode(k) in its header out; every rerun agent's Control(k) in,
//!   compared term by term (coupling, u, w, phi_min). Without an index every agent's process
//!   runs at once, each answering the same recorded states.
//! * the coordinator: before State(k), a `trigger` request for every external event the
//!   recording says was raised on tick k (so the coordinator takes it on that tick; an event
//!   it deferred comes back by itself); then its events of tick k (every field) and Mode(k + 1)
//!   in, compared with the recorded events and the next state's formation and coupling.
//! * the plant: it publishes State(k); every agent's recorded Control(k) and the recorded
//!   Mode(k + 1) go back; State(k + 1) in, its time and positions compared.
//!
//! The process is started and watched by the supervisor ([`hmas_supervisor::execute_beside`]):
//! a process that dies is named at once, one that stops making progress within the liveness
//! bound, and one that lives but does not answer within [`Config::timeout`]; Ctrl-C stops it,
//! and the run's shared memory and directory are removed whatever happens.
//!
//! With [`Config::exec`] (`--role agent:I --exec CMD`) agent I's process is one of the user's
//! own, following docs/protocol.md: the run is made with agent I external
//! ([`hmas_supervisor::Config::external`]: its `info` says `external=<index>`, the supervisor
//! checks the command's declaration and watches it by its beats), no hmas process is started,
//! and this harness starts the command itself ([`exec`]: its words, its placeholders,
//! its output) once the run is there, plays the recorded states to it as to hmas-agent, and
//! ends it (SIGTERM, then SIGKILL, and reaps it) when the rerun ends, whatever ends it. A
//! command that ends before the rerun is done is named with its exit and its last line on
//! stderr.

pub mod exec;

use crate::set::{self, SetError};
use core::fmt;
use core::str::FromStr;
use core::time::Duration;
use exec::{Ended, Started};
use hmas_format::frames::{Recorded, ReplayError, TickFrames};
use hmas_iceoryx2::link::{Client, Processes};
use hmas_iceoryx2::services::{Bus, Limits};
use hmas_model::automaton::{Cause, Outcome};
use hmas_model::{Model, Vec3};
use hmas_plumbing::{Run, RunDir};
use hmas_runtime::msg::{Control, EventFrame, StateHeader, STATUS_STOPPED};
use hmas_runtime::ports::{AgentPorts, CoordinatorPorts, PlantPorts, ProcessLink};
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::{LinkError, LoopMode};
use hmas_supervisor::End;
use std::path::PathBuf;
use std::time::Instant;

/// The role whose process is rerun.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Role {
    /// Agent i, numbered from 1 as in the paper and the recording; `None`: every agent, all
    /// their processes at once.
    Agent(Option<usize>),
    /// The coordinator (the automaton).
    Coordinator,
    /// The plant.
    Plant,
}

impl fmt::Display for Role {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Agent(Some(i)) => write!(f, "agent {i}"),
            Self::Agent(None) => f.write_str("every agent"),
            Self::Coordinator => f.write_str("the coordinator"),
            Self::Plant => f.write_str("the plant"),
        }
    }
}

/// A `--role` that is none.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("unknown role `{0}`: expected agent, agent:I (I from 1), coordinator or plant")]
pub struct ParseRoleError(pub String);

impl FromStr for Role {
    type Err = ParseRoleError;

    fn from_str(s: &str) -> Result<Self, ParseRoleError> {
        let bad = || ParseRoleError(s.to_owned());
        Ok(match s {
            "agent" => Self::Agent(None),
            "coordinator" => Self::Coordinator,
            "plant" => Self::Plant,
            _ => {
                let i = s.strip_prefix("agent:").ok_or_else(bad)?;
                Self::Agent(Some(i.parse().ok().filter(|&i| i >= 1).ok_or_else(bad)?))
            }
        })
    }
}

/// What to rerun, and how.
#[derive(Clone, Debug)]
pub struct Config {
    /// The recording.
    pub file: PathBuf,
    /// Whose process.
    pub role: Role,
    /// `KEY=VALUE` changes to the recording's scenario ([`crate::set`]).
    pub set: Vec<String>,
    /// Compare at most this many ticks (from tick 0).
    pub ticks: Option<u64>,
    /// How the process and this harness wait for their input.
    pub wait: WaitStrategy,
    /// How long the harness waits for an output of a process that is alive (it beats) but
    /// does not answer, before calling it silent.
    pub timeout: Duration,
    /// The directory run roots live under.
    pub base: PathBuf,
    /// The most ticks the (changed) scenario may ask for (`hmas --max-ticks`).
    pub max_ticks: u64,
    /// `--exec`: a command line of the user's own to run as agent I in hmas-agent's place
    /// (only with [`Role::Agent`] of one agent; [`exec`] says how it is split and what
    /// it is given).
    pub exec: Option<String>,
    /// With `exec`: how long the command may take to declare itself and have its ports up
    /// before the rerun stops, naming how far it got.
    pub attach_timeout: Duration,
}

impl Config {
    /// Reruns `role` of `file` over every tick, unchanged, with blocking waits.
    pub fn new(file: PathBuf, role: Role) -> Self {
        Self {
            file,
            role,
            set: Vec::new(),
            ticks: None,
            wait: WaitStrategy::Block,
            timeout: Duration::from_secs(10),
            base: PathBuf::from(hmas_plumbing::DEFAULT_BASE),
            max_ticks: hmas_supervisor::DEFAULT_MAX_TICKS,
            exec: None,
            attach_timeout: hmas_supervisor::DEFAULT_ATTACH,
        }
    }
}

/// The first output of the rerun process that is not the recorded one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Divergence {
    /// The tick whose input the output answered (for the plant: the state's tick).
    pub tick: u64,
    /// Whose output: `agent 2`, `the coordinator`, `the plant`.
    pub who: String,
    /// Which field: `u[0]`, `event 1 (transform1): reason`, `agent 3's x[1]`.
    pub field: String,
    /// The recorded value.
    pub recorded: String,
    /// The rerun's.
    pub rerun: String,
}

impl fmt::Display for Divergence {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} diverges at tick {}: {} recorded {}, rerun {}",
            self.who, self.tick, self.field, self.recorded, self.rerun
        )
    }
}

/// What a changed scenario has otherwise than the recorded one, which the recorded frames
/// cannot feed: both values, as the messages write them.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error("the {what} would be {changed}, the recording's are {recorded}")]
pub struct Mismatch {
    /// What differs: `number of agents`, `dimension`, `formations`, `coupling matrices`.
    pub what: &'static str,
    /// The recorded scenario's.
    pub recorded: String,
    /// The changed scenario's.
    pub changed: String,
}

/// What a rerun found.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Verdict {
    /// Every output over `ticks` ticks was the recorded one, bit for bit.
    Identical {
        /// Ticks compared (from tick 0).
        ticks: u64,
    },
    /// The first that was not.
    Diverged(Divergence),
}

/// Why a rerun could not say whether the process reproduces the recording.
#[derive(Debug, thiserror::Error)]
pub enum RerunError {
    /// The file is no recording, or cannot fill the frames of a run.
    #[error(transparent)]
    Replay(#[from] ReplayError),
    /// A `--set` does not apply, or the changed scenario does not load.
    #[error(transparent)]
    Set(#[from] SetError),
    /// `--role agent:I` with an I the scenario does not have.
    #[error(
        "--role agent:{index}: {file}'s scenario has {agents} agents (agent:1 to agent:{agents})"
    )]
    NoSuchAgent {
        /// The recording.
        file: String,
        /// The agent asked for.
        index: usize,
        /// N.
        agents: usize,
    },
    /// The changed scenario no longer fits the recorded frames.
    #[error("{file}: --set {set}: {why}; the recorded frames cannot feed it")]
    Incompatible {
        /// The recording.
        file: String,
        /// The assignments.
        set: String,
        /// What changed.
        why: Mismatch,
    },
    /// The (changed) scenario asks for more ticks than the limit.
    #[error(
        "{file}: its scenario asks for {ticks} ticks (`duration` / `dt`), more than the limit \
         of {max}: raise the limit with `hmas --max-ticks N`"
    )]
    TooLong {
        /// The recording (and the --set).
        file: String,
        /// The scenario's ticks.
        ticks: u64,
        /// The limit.
        max: u64,
    },
    /// The run could not start (a missing binary, no room for its files).
    #[error("{0:#}")]
    Start(anyhow::Error),
    /// The rerun process died, stopped making progress, or ended too early.
    #[error("rerun of {role}: {what}")]
    Process {
        /// The role rerun.
        role: Role,
        /// What happened, naming the process.
        what: String,
    },
    /// The process is alive but did not send what the harness waited for.
    #[error("rerun of {role}: no {what} within {after:?}, though the process is alive")]
    Silent {
        /// The role rerun.
        role: Role,
        /// The output waited for.
        what: String,
        /// How long.
        after: Duration,
    },
    /// The harness's own ports failed.
    #[error("rerun of {role}: {cause}")]
    Link {
        /// The role rerun.
        role: Role,
        /// The link's error.
        cause: LinkError,
    },
    /// `--exec` with a role other than one agent.
    #[error(
        "--exec runs a process of yours in place of one agent's, so it needs --role agent:I \
         (I from 1), not {role}: hmas's own process is rerun for that without --exec"
    )]
    ExecRole {
        /// The role asked for.
        role: Role,
    },
    /// `--exec`'s command cannot be split, or its program cannot be started.
    #[error("--exec `{command}`: {why}")]
    Exec {
        /// The command line as given.
        command: String,
        /// What is wrong with it.
        why: String,
    },
    /// `--exec`'s process ended before the rerun was done.
    #[error(
        "rerun of {role}: --exec `{command}` (pid {pid}) {how} {when}{}",
        words.as_ref().map_or_else(String::new, |w| format!("; its last line on stderr: {w}"))
    )]
    ExecEnded {
        /// The role rerun.
        role: Role,
        /// The command line as given.
        command: String,
        /// Its pid.
        pid: u32,
        /// How it ended: `exited with code 1`.
        how: String,
        /// When: `before it attached`, `while the rerun waited for Control(3) of agent 2`.
        when: String,
        /// Its last line on stderr.
        words: Option<String>,
    },
    /// SIGINT or SIGTERM stopped the rerun (its number).
    #[error("rerun of {role}: stopped by {signal}")]
    Interrupted {
        /// The role rerun.
        role: Role,
        /// The signal's name.
        signal: String,
        /// Its number.
        number: i32,
    },
}

/// Reruns `config.role`'s process against `config.file`: identical over how many ticks, or
/// the first divergence.
pub fn rerun(config: &Config) -> Result<Verdict, RerunError> {
    let exec = match (&config.exec, config.role) {
        (None, _) => None,
        (Some(line), Role::Agent(Some(_))) => {
            let refused = |why: exec::CommandError| RerunError::Exec {
                command: line.clone(),
                why: why.to_string(),
            };
            let command = exec::Command::parse(line).map_err(refused)?;
            // Before any run is made: a mistyped program leaves nothing behind.
            command.check().map_err(refused)?;
            Some((line.as_str(), command))
        }
        (Some(_), role) => return Err(RerunError::ExecRole { role }),
    };
    let file = config.file.display().to_string();
    let rec = Recorded::load(&config.file)?;
    let attached = format!("{file} (attached scenario.toml)");
    let (text, model) = set::apply(&rec.scenario, &config.set, &attached)?;
    fits(&rec.model, &model).map_err(|why| RerunError::Incompatible {
        file: file.clone(),
        set: config.set.join(" --set "),
        why,
    })?;
    if model.ticks > config.max_ticks {
        return Err(RerunError::TooLong {
            file: attached,
            ticks: model.ticks,
            max: config.max_ticks,
        });
    }
    let n = model.agents();
    let names: Vec<String> = match config.role {
        Role::Agent(Some(i)) if i > n => {
            return Err(RerunError::NoSuchAgent {
                file,
                index: i,
                agents: n,
            })
        }
        // Agent i is external: the supervisor starts nothing, the harness starts the command.
        Role::Agent(Some(_)) if exec.is_some() => Vec::new(),
        Role::Agent(Some(i)) => vec![format!("agent-{}", i - 1)],
        Role::Agent(None) => (0..n).map(|i| format!("agent-{i}")).collect(),
        Role::Coordinator => vec!["coordinator".into()],
        Role::Plant => vec!["plant".into()],
    };
    let last = rec.ticks.len() as u64 - 1;
    let ticks = last.min(model.ticks).min(config.ticks.unwrap_or(u64::MAX));
    let mut sup = hmas_supervisor::Config::new(config.file.clone());
    sup.wait = config.wait;
    sup.base = config.base.clone();
    sup.quiet = true;
    sup.max_ticks = config.max_ticks;
    if let (Some(_), Role::Agent(Some(i))) = (&exec, config.role) {
        sup.external = vec![i - 1];
        sup.attach_timeout = config.attach_timeout;
    }
    let harness = Harness {
        rec: &rec,
        model: &model,
        hash: hmas_model::model::scenario_hash(&text),
        ticks,
        wait: config.wait,
        timeout: config.timeout,
        // An agent of the user's own may sleep on `state.ready` whatever this harness does.
        peers_block: exec.is_some(),
    };
    let role = config.role;
    let beside = hmas_supervisor::Beside {
        only: names,
        scenario: Some(&text),
        label: Some(format!("rerun of {file}")),
        stop_after: true,
    };
    let play = |run: &Run| {
        let started = match (&exec, role) {
            (Some((_, command)), Role::Agent(Some(i))) => Some(
                command
                    .start(run.id(), i, &config.base)
                    .map_err(Halt::Exec)?,
            ),
            _ => None,
        };
        let played = harness.play(run, role, started.as_ref());
        if let Some(s) = &started {
            // After a verdict the process got the final state: it ends by itself, in time.
            s.end(if played.is_ok() {
                exec::LEAVE
            } else {
                Duration::ZERO
            });
        }
        played
    };
    let (outcome, played) =
        hmas_supervisor::execute_beside(&sup, &beside, play).map_err(RerunError::Start)?;
    let command = exec.as_ref().map_or("", |(line, _)| *line);
    // The supervisor names agents' processes from 0 (`agent-1`); say which agent that is.
    let process = |what: String| {
        let agent = what
            .split_whitespace()
            .next()
            .and_then(|name| name.strip_prefix("agent-"))
            .and_then(|i| i.parse::<usize>().ok());
        let what = match agent {
            Some(i) => format!("{what} (agent-{i} is agent {})", i + 1),
            None => what,
        };
        RerunError::Process { role, what }
    };
    match (played, outcome.end) {
        (_, End::Signal(number)) => Err(RerunError::Interrupted {
            role,
            signal: nix::sys::signal::Signal::try_from(number)
                .map_or_else(|_| format!("signal {number}"), |s| s.as_str().to_owned()),
            number,
        }),
        (Ok(verdict), _) => Ok(verdict),
        (Err(Halt::Exec(why)), _) => Err(RerunError::Exec {
            command: command.to_owned(),
            why,
        }),
        (Err(Halt::Ended(ended, when)), _) => Err(RerunError::ExecEnded {
            role,
            command: command.to_owned(),
            pid: ended.pid,
            how: ended.how,
            when,
            words: ended.words,
        }),
        (Err(Halt::Silent(what)), _) => Err(RerunError::Silent {
            role,
            what,
            after: config.timeout,
        }),
        (Err(Halt::Link(cause)), _) => Err(RerunError::Link { role, cause }),
        (Err(Halt::Stopped), End::Died { name, pid, how }) => {
            Err(process(format!("{name} (pid {pid}) {how}")))
        }
        (Err(Halt::Stopped), End::Fault(what)) => Err(process(what)),
        (Err(Halt::Stopped), end @ End::Diverged) => Err(process(end.to_string())),
        // A declaration the supervisor refused, an agent that did not attach in time.
        (Err(Halt::Stopped), End::Said(what)) => Err(process(what)),
        (Err(Halt::Stopped), _) => Err(process("it ended before the rerun was done".into())),
    }
}

/// Whether `changed` can be fed the frames recorded for `recorded`: the same agents,
/// dimension, formations and coupling matrices (frames name them by index).
fn fits(recorded: &Model, changed: &Model) -> Result<(), Mismatch> {
    let formations = |m: &Model| {
        m.formations
            .iter()
            .map(|f| f.name.clone())
            .collect::<Vec<_>>()
    };
    let matrices = |m: &Model| {
        m.coupling
            .matrices
            .iter()
            .map(|c| c.name.clone())
            .collect::<Vec<_>>()
    };
    let same = |what, recorded: String, changed: String| {
        (recorded == changed).then_some(()).ok_or(Mismatch {
            what,
            recorded,
            changed,
        })
    };
    same(
        "number of agents",
        recorded.agents().to_string(),
        changed.agents().to_string(),
    )?;
    same(
        "dimension",
        recorded.dim.to_string(),
        changed.dim.to_string(),
    )?;
    same(
        "formations",
        formations(recorded).join(", "),
        formations(changed).join(", "),
    )?;
    same(
        "coupling matrices",
        matrices(recorded).join(", "),
        matrices(changed).join(", "),
    )
}

/// How the harness's play ended short of a verdict.
enum Halt {
    /// The run was stopped (the outcome says why).
    Stopped,
    /// The process did not send this in time.
    Silent(String),
    /// The harness's ports failed.
    Link(LinkError),
    /// `--exec`'s command could not be started: why.
    Exec(String),
    /// `--exec`'s process ended before the rerun was done: how, and when.
    Ended(Ended, String),
}

impl From<LinkError> for Halt {
    fn from(e: LinkError) -> Self {
        match e {
            // The supervisor stopped the run (its outcome says why).
            LinkError::Interrupted => Self::Stopped,
            e => Self::Link(e),
        }
    }
}

impl fmt::Display for Halt {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Stopped => write!(f, "the run was stopped"),
            Self::Silent(what) => write!(f, "no {what} came"),
            Self::Link(e) => write!(f, "the harness's ports failed: {e}"),
            Self::Exec(why) => write!(f, "--exec: {why}"),
            Self::Ended(e, when) => write!(f, "--exec's process (pid {}) {} {when}", e.pid, e.how),
        }
    }
}

/// How long one wait of the harness lasts before it looks whether the run was stopped.
const SLICE: Duration = Duration::from_millis(20);

/// The recording's side of the run.
struct Harness<'a> {
    rec: &'a Recorded,
    model: &'a Model,
    /// The hash of the scenario the process runs (the changed one with `--set`).
    hash: [u8; 32],
    /// Ticks to compare.
    ticks: u64,
    wait: WaitStrategy,
    timeout: Duration,
    /// Whether the processes may block while the harness does not ([`Waiting::peers_block`]).
    ///
    /// [`Waiting::peers_block`]: hmas_runtime::wait::Waiting::peers_block
    peers_block: bool,
}

impl Harness<'_> {
    /// Plays the ports of every role but `role` on `run` until the verdict; `exec`: the
    /// process of the user's own that plays agent I, watched for an early end at every wait.
    fn play(&self, run: &Run, role: Role, exec: Option<&Started>) -> Result<Verdict, Halt> {
        let patience = Patience {
            bound: self.timeout,
            exec,
        };
        match role {
            Role::Agent(one) => {
                let which: Vec<usize> = match one {
                    Some(i) => vec![i - 1],
                    None => (0..self.model.agents()).collect(),
                };
                self.agents(run, &patience, &which)
            }
            Role::Coordinator => self.coordinator(run, &patience),
            Role::Plant => self.plant(run, &patience),
        }
    }

    /// The link of the harness's ports: waits of one [`SLICE`].
    fn link<'r>(&self, run: &'r Run) -> Processes<'r> {
        Processes {
            run,
            limits: Limits::of(LoopMode::Lockstep, self.model.agents()),
            waiting: hmas_plumbing::stop::waiting(self.wait, SLICE, self.peers_block),
        }
    }

    fn frames(&self, k: u64) -> &TickFrames {
        &self.rec.ticks[k as usize]
    }

    /// The frame that ends the run after tick `k`, so that the processes end at once.
    fn stopped(&self, k: u64) -> StateHeader {
        let mut h = self.frames(k).header(self.hash);
        h.tick = k + 1;
        h.status = STATUS_STOPPED;
        h
    }

    /// Plays the plant for the agents `which` (from 0).
    fn agents(&self, run: &Run, p: &Patience, which: &[usize]) -> Result<Verdict, Halt> {
        let mut plant = self.link(run).plant()?;
        p.forever(|| plant.await_peers(which.len()))?;
        let n = self.model.agents();
        let mut verdict = Verdict::Identical { ticks: self.ticks };
        let mut k = 0;
        'ticks: while k < self.ticks {
            let f = self.frames(k);
            if k == 1 {
                // The plant's port waits one slice for the second barrier before State(1); an
                // agent may say it took State(0) only after its Control(0) (docs/protocol.md,
                // "Joining"), and a slow one later than that.
                let attached = || run.dir().announced(RunDir::ATTACHED).len() >= which.len();
                p.wait(
                    || format!("{} to say it took State(0)", agents(which)),
                    || match attached() {
                        true => Ok(()),
                        false => {
                            std::thread::sleep(Duration::from_millis(1));
                            Err(LinkError::Timeout {
                                after: Duration::from_millis(1),
                                what: "attached",
                            })
                        }
                    },
                )?;
            }
            plant.publish(&f.header(self.hash), &f.x)?;
            let mut got: Vec<Option<Control>> = vec![None; n];
            let mut stray = None;
            let mut refused = None;
            let mut left = which.len();
            let what = || format!("Control({k}) of {}", agents(which));
            p.wait(what, || {
                plant.controls(SLICE, |c| {
                    let c = match c {
                        Ok(c) => c,
                        Err(r) => {
                            refused = Some(r);
                            return true;
                        }
                    };
                    let i = c.agent as usize;
                    match got.get_mut(i) {
                        Some(slot @ None) if c.tick == k && which.contains(&i) => {
                            *slot = Some(*c);
                            left -= 1;
                        }
                        _ => stray = Some(*c),
                    }
                    left == 0 || stray.is_some()
                })
            })?;
            if let Some(r) = refused {
                verdict = Verdict::Diverged(Divergence {
                    tick: k,
                    who: r
                        .culprit(n)
                        .map_or("a process".into(), |i| format!("agent {}", i + 1)),
                    field: "the control's agent".into(),
                    recorded: "its own".into(),
                    rerun: format!("agent {} ({r})", r.agent as u64 + 1),
                });
                break 'ticks;
            }
            if let Some(c) = stray {
                verdict = Verdict::Diverged(Divergence {
                    tick: k,
                    who: format!("agent {}", c.agent as u64 + 1),
                    field: "the control's tick".into(),
                    recorded: k.to_string(),
                    rerun: format!("{} (a second or late control)", c.tick),
                });
                break 'ticks;
            }
            for &i in which {
                let rerun = got[i].expect("every control was taken");
                if let Some(d) = control(k, i, &f.control(i), &rerun) {
                    verdict = Verdict::Diverged(d);
                    break 'ticks;
                }
            }
            k += 1;
        }
        let end = k.min(self.ticks.saturating_sub(1));
        plant.publish(&self.stopped(end), &self.frames(end).x)?;
        Ok(verdict)
    }

    /// Plays the plant and `hmas event` for the coordinator.
    fn coordinator(&self, run: &Run, p: &Patience) -> Result<Verdict, Halt> {
        let mut plant = self.link(run).plant()?;
        let limits = Limits::of(LoopMode::Lockstep, self.model.agents());
        let waiting = hmas_plumbing::stop::waiting(self.wait, SLICE, false);
        let bus = Bus::new(run, "rerun", limits, waiting).map_err(LinkError::from)?;
        let mut client = Client::open(bus).map_err(LinkError::from)?;
        p.forever(|| plant.await_peers(1))?;
        let raised = external(self.rec, self.model.automaton.dwell);
        let mut verdict = Verdict::Identical { ticks: self.ticks };
        let mut k = 0;
        while k < self.ticks {
            let f = self.frames(k);
            for label in raised.iter().filter(|(t, _)| *t == k).map(|(_, l)| l) {
                client.raise(label)?;
            }
            plant.publish(&f.header(self.hash), &f.x)?;
            let mode = p.wait(
                || format!("Mode({}) from the coordinator", k + 1),
                || plant.mode(k + 1),
            )?;
            let mut events = Vec::new();
            client.events(|e| {
                if e.cause() != Some(Cause::Fault) {
                    events.push(*e);
                }
            })?;
            let recorded: Vec<EventFrame> = f.event_frames().collect();
            let next = self.frames(k + 1).mode();
            let names = |formation: u32, coupling: u32| {
                let formation = &self.model.formations[formation as usize].name;
                let coupling = &self.model.coupling.matrices[coupling as usize].name;
                format!("{formation} with {coupling}")
            };
            let diverged = self.events(k, &recorded, &events).or_else(|| {
                (mode != next).then(|| Divergence {
                    tick: k,
                    who: "the coordinator".into(),
                    field: format!("Mode({}) (formation with coupling)", k + 1),
                    recorded: names(next.formation, next.coupling),
                    rerun: names(mode.formation, mode.coupling),
                })
            });
            if let Some(d) = diverged {
                verdict = Verdict::Diverged(d);
                break;
            }
            k += 1;
        }
        let end = k.min(self.ticks.saturating_sub(1));
        plant.publish(&self.stopped(end), &self.frames(end).x)?;
        Ok(verdict)
    }

    /// The first difference between the events of tick `k` as recorded and as rerun.
    fn events(&self, k: u64, recorded: &[EventFrame], rerun: &[EventFrame]) -> Option<Divergence> {
        let at = |field: String, recorded: String, rerun: String| Divergence {
            tick: k,
            who: "the coordinator".into(),
            field,
            recorded,
            rerun,
        };
        let said = |e: &EventFrame| {
            let outcome = e.outcome().map_or("?", Outcome::as_str);
            format!("`{}` ({outcome})", e.label())
        };
        for j in 0..recorded.len().max(rerun.len()) {
            let field = |name: &str| format!("event {} of the tick: {name}", j + 1);
            let (a, b) = match (recorded.get(j), rerun.get(j)) {
                (Some(a), Some(b)) => (a, b),
                (a, b) => {
                    let none = || "none".to_string();
                    return Some(at(
                        field("the event"),
                        a.map_or_else(none, said),
                        b.map_or_else(none, said),
                    ));
                }
            };
            for (name, text) in EVENT_FIELDS {
                // `t` as its shortest exact form: equal text is equal bits (t is never NaN).
                let same = text(a) == text(b);
                if !same {
                    return Some(at(field(name), text(a), text(b)));
                }
            }
        }
        None
    }

    /// Plays the agents and the coordinator for the plant.
    fn plant(&self, run: &Run, p: &Patience) -> Result<Verdict, Halt> {
        let n = self.model.agents();
        let mut agents = (0..n)
            .map(|i| self.link(run).agents(i..i + 1))
            .collect::<Result<Vec<_>, _>>()?;
        let mut coordinator = self.link(run).coordinator()?;
        for k in 0..=self.ticks {
            let f = self.frames(k);
            let what = || format!("State({k}) from the plant");
            let (h, x) = p.wait(what, || agents[0].state(false, |(h, x)| (*h, x.to_vec())))?;
            for a in &mut agents[1..] {
                p.wait(what, || a.state(false, |_| ()))?;
            }
            p.wait(what, || coordinator.state(|_, _| ()))?;
            if let Some(d) = state(k, f, &h, &x, self.hash) {
                return Ok(Verdict::Diverged(d));
            }
            if k == self.ticks {
                break;
            }
            for (i, a) in agents.iter_mut().enumerate() {
                a.controls(&[f.control(i)])?;
            }
            coordinator.mode(&self.frames(k + 1).mode())?;
        }
        Ok(Verdict::Identical { ticks: self.ticks })
    }
}

/// Every field of an event frame, named, as text for messages: what the coordinator's events
/// are compared by.
const EVENT_FIELDS: [EventField; 8] = [
    ("tick", |e| e.tick.to_string()),
    ("t", |e| float(e.t)),
    ("event", |e| format!("{:?}", e.label())),
    ("from", |e| format!("{:?}", e.from())),
    ("to", |e| format!("{:?}", e.to())),
    ("cause", |e| e.cause().map_or("?", Cause::as_str).to_owned()),
    ("outcome", |e| {
        e.outcome().map_or("?", Outcome::as_str).to_owned()
    }),
    ("reason", |e| format!("{:?}", e.reason())),
];

/// A field of an event frame: its name, and its value as text.
type EventField = (&'static str, fn(&EventFrame) -> String);

/// `agent 2`, `agents 1, 2, 3`: the agents `which` (from 0) for messages.
fn agents(which: &[usize]) -> String {
    let list: Vec<String> = which.iter().map(|i| (i + 1).to_string()).collect();
    match list.len() {
        1 => format!("agent {}", list[0]),
        _ => format!("agents {}", list.join(", ")),
    }
}

/// An `f64` for messages: its shortest form that reads back to the same bits.
fn float(v: f64) -> String {
    format!("{v:?}")
}

/// The first of `a`'s components that is not `b`'s, bit for bit, as `name[j]`.
fn components(name: &str, a: &[f64], b: &[f64]) -> Option<(String, String, String)> {
    a.iter().zip(b).enumerate().find_map(|(j, (x, y))| {
        (x.to_bits() != y.to_bits()).then(|| {
            let (fx, fy) = (float(*x), float(*y));
            let (fx, fy) = if fx == fy {
                (
                    format!("{fx} ({:#x})", x.to_bits()),
                    format!("{fy} ({:#x})", y.to_bits()),
                )
            } else {
                (fx, fy)
            };
            (format!("{name}[{j}]"), fx, fy)
        })
    })
}

/// The first difference between agent `i`'s recorded and rerun Control(k).
fn control(k: u64, i: usize, recorded: &Control, rerun: &Control) -> Option<Divergence> {
    let terms: [(&str, &[f64], &[f64]); 4] = [
        ("coupling", &recorded.coupling, &rerun.coupling),
        ("u", &recorded.u, &rerun.u),
        ("w", &recorded.w, &rerun.w),
        (
            "phi_min",
            core::slice::from_ref(&recorded.phi_min),
            core::slice::from_ref(&rerun.phi_min),
        ),
    ];
    terms.iter().find_map(|(name, a, b)| {
        components(name, a, b).map(|(field, recorded, rerun)| Divergence {
            tick: k,
            who: format!("agent {}", i + 1),
            field: if *name == "phi_min" {
                "phi_min".into()
            } else {
                field
            },
            recorded,
            rerun,
        })
    })
}

/// The first difference between recorded State(k) `f` and the plant's (`h`, `x`).
fn state(
    k: u64,
    f: &TickFrames,
    h: &StateHeader,
    x: &[Vec3],
    hash: [u8; 32],
) -> Option<Divergence> {
    let at = |field: String, recorded: String, rerun: String| Divergence {
        tick: k,
        who: "the plant".into(),
        field,
        recorded,
        rerun,
    };
    if h.stopped() {
        return Some(at(
            "the state's status".into(),
            "running".into(),
            format!("stopped (the plant ended its run at tick {})", h.tick),
        ));
    }
    if h.tick != k {
        return Some(at(
            "the state's tick".into(),
            k.to_string(),
            h.tick.to_string(),
        ));
    }
    if h.scenario_hash != hash {
        return Some(at(
            "the state's scenario hash".into(),
            hmas_runtime::agent::hex(&hash),
            hmas_runtime::agent::hex(&h.scenario_hash),
        ));
    }
    if let Some((_, a, b)) = components("t", &[f.t], &[h.t]) {
        return Some(at("t".into(), a, b));
    }
    if x.len() != f.x.len() {
        return Some(at(
            "the state's agents".into(),
            f.x.len().to_string(),
            x.len().to_string(),
        ));
    }
    f.x.iter().zip(x).enumerate().find_map(|(i, (a, b))| {
        components("x", a.as_slice(), b.as_slice())
            .map(|(field, a, b)| at(format!("agent {}'s {field}", i + 1), a, b))
    })
}

/// The external events to raise, (tick, label) in order: every event of cause external the
/// recording holds, but those that are a deferred event coming back (the coordinator raises
/// those itself, first on their tick, at the end of the dwell time: the tick after the last
/// switch's effective tick plus `dwell`, less one).
fn external(rec: &Recorded, dwell: u64) -> Vec<(u64, String)> {
    let mut raised = Vec::new();
    let mut deferred: Vec<(String, u64)> = Vec::new();
    let mut last_switch: Option<u64> = None;
    for f in &rec.ticks {
        for e in &f.events {
            if e.cause == Cause::External {
                let due = deferred
                    .iter()
                    .position(|(label, retry)| *label == e.event && *retry <= e.tick);
                match due {
                    Some(j) => {
                        deferred.remove(j);
                    }
                    None => raised.push((e.tick, e.event.clone())),
                }
            }
            match e.outcome {
                Outcome::Taken => last_switch = Some(e.tick + 1),
                Outcome::Deferred if e.cause == Cause::External => {
                    let earliest = last_switch.map_or(0, |s| s + dwell);
                    deferred.push((e.event.clone(), earliest.saturating_sub(1)));
                }
                _ => {}
            }
        }
    }
    raised
}

/// How long the harness waits for the process (until the supervisor stops the run: its
/// termination flag ends every wait of the bus).
struct Patience<'e> {
    /// The bound for one output of a live process.
    bound: Duration,
    /// `--exec`'s process, whose end ends every wait.
    exec: Option<&'e Started>,
}

impl Patience<'_> {
    /// Waits for `f` (one [`SLICE`] a call) until it gives, the run stops, `--exec`'s process
    /// ends, or `bound` passed (then `what` was not sent).
    fn wait<T>(
        &self,
        what: impl Fn() -> String,
        mut f: impl FnMut() -> Result<T, LinkError>,
    ) -> Result<T, Halt> {
        let start = Instant::now();
        loop {
            let failed = match f() {
                Ok(v) => return Ok(v),
                Err(LinkError::Timeout { .. }) => None,
                Err(e) => Some(e),
            };
            // Before the stop: the supervisor stops the run when the process is gone, and the
            // process's own exit says more.
            self.ended(|| format!("while the rerun waited for {}", what()))?;
            if let Some(e) = failed {
                return Err(e.into());
            }
            if hmas_plumbing::stop::requested() {
                return Err(Halt::Stopped);
            }
            if start.elapsed() >= self.bound {
                return Err(Halt::Silent(what()));
            }
        }
    }

    /// Waits for the process to come up until it does or the run stops: the supervisor
    /// bounds a start (a process that does not start is named by it, an agent of the user's
    /// own that does not attach too).
    fn forever(&self, mut f: impl FnMut() -> Result<(), LinkError>) -> Result<(), Halt> {
        loop {
            let failed = match f() {
                Ok(()) => return Ok(()),
                Err(LinkError::Startup(_) | LinkError::Timeout { .. }) => None,
                Err(e) => Some(e),
            };
            self.ended(|| "before it attached (its ports up, docs/protocol.md)".to_owned())?;
            if let Some(e) = failed {
                return Err(e.into());
            }
            if hmas_plumbing::stop::requested() {
                return Err(Halt::Stopped);
            }
        }
    }

    /// The halt, if `--exec`'s process has ended; `when`: the moment, in words.
    fn ended(&self, when: impl FnOnce() -> String) -> Result<(), Halt> {
        match self.exec.and_then(Started::ended) {
            Some(e) => Err(Halt::Ended(e, when())),
            None => Ok(()),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn roles_parse_and_refuse() {
        assert_eq!("agent".parse(), Ok(Role::Agent(None)));
        assert_eq!("agent:2".parse(), Ok(Role::Agent(Some(2))));
        assert_eq!("coordinator".parse(), Ok(Role::Coordinator));
        assert_eq!("plant".parse(), Ok(Role::Plant));
        for bad in ["agent:0", "agent:x", "agent:", "recorder", ""] {
            let e = bad.parse::<Role>().unwrap_err().to_string();
            assert!(e.contains("agent:I") && e.contains(bad), "{e}");
        }
    }

    #[test]
    fn components_name_the_first_difference_bit_for_bit() {
        assert_eq!(components("u", &[1.0, 2.0], &[1.0, 2.0]), None);
        let (f, a, b) = components("u", &[1.0, 0.0], &[1.0, -0.0]).unwrap();
        assert_eq!(
            (f.as_str(), a.as_str(), b.as_str()),
            ("u[1]", "0.0", "-0.0")
        );
        let nan = f64::from_bits(f64::NAN.to_bits() | 1);
        let (_, a, b) = components("w", &[f64::NAN], &[nan]).unwrap();
        assert!(a.starts_with("NaN (0x") && a != b, "{a} {b}");
    }
}
