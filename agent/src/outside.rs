//! An agent of your own, in Rust: a process you start takes agent I's place in a run that
//! `hmas run SCENARIO --external agent:I` started, following docs/protocol.md — the same
//! loop as hmas's own agent ([`hmas_runtime::agent::run_law`]), with your [`Law`] in place of
//! the paper's. [`Agent::join`] finds the run, checks that it speaks this protocol version and
//! leaves agent I to a process of yours, loads the run's scenario and claims the agent;
//! [`Agent::run`] answers every state until the run ends.
//!
//! ```no_run
//! use hmas_agent::outside::{Agent, Identity, Options};
//! let options = Options::new("41237-9f3a0c11", 2, Identity::new("half-speed", "0.1.0"));
//! let agent = Agent::join(&options)?;
//! let (model, i) = (agent.model().clone(), agent.index());
//! agent.run(move |h: &hmas_runtime::msg::StateHeader, x: &[hmas_model::Vec3]| {
//!     let mut c = hmas_model::sim::agent_control(
//!         &model, i, x, h.t, h.formation as usize, h.coupling as usize,
//!     );
//!     c.u *= 0.5;
//!     c
//! })?;
//! # Ok::<(), hmas_agent::outside::JoinError>(())
//! ```

pub use hmas_runtime::agent::Law;

use hmas_links::{Args, Link, LinkArgs};
use hmas_plumbing::external::{self, ClaimError, Declaration, PROTOCOL};
use hmas_plumbing::{liveness, Common, Loaded, Run, RunDir, RunError};
use hmas_runtime::agent::{AgentError, AgentTask};
use hmas_runtime::ports::{ProcessLink, Role};
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::LoopMode;
use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Duration;

/// What an agent of your own says of itself in its declaration (and the recording keeps).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Identity {
    /// What it is (`half-speed`): printable, at most 64 bytes.
    pub name: String,
    /// Its version.
    pub version: String,
    /// What it is written in.
    pub language: String,
}

impl Identity {
    /// A Rust agent named `name`, of version `version`.
    pub fn new(name: &str, version: &str) -> Self {
        Self {
            name: name.to_owned(),
            version: version.to_owned(),
            language: "rust".to_owned(),
        }
    }
}

/// Which run to join as which agent.
#[derive(Clone, Debug)]
pub struct Options {
    /// The run id `hmas run` printed.
    pub run: String,
    /// The directory the run roots live under (`hmas run --base`).
    pub base: PathBuf,
    /// The agent, numbered from 1 as on `hmas run --external agent:I`.
    pub agent: usize,
    /// What the agent says of itself.
    pub identity: Identity,
    /// How to wait for each state.
    pub wait: WaitStrategy,
}

impl Options {
    /// Agent `agent` (from 1) of run `run` under the default base, blocking between states.
    pub fn new(run: &str, agent: usize, identity: Identity) -> Self {
        Self {
            run: run.to_owned(),
            base: PathBuf::from(hmas_plumbing::DEFAULT_BASE),
            agent,
            identity,
            wait: WaitStrategy::Block,
        }
    }
}

/// Why an agent of your own could not join its run, or left it early.
#[derive(Debug, thiserror::Error)]
pub enum JoinError {
    /// The run is not there.
    #[error(transparent)]
    Run(#[from] RunError),
    /// The run speaks another protocol version.
    #[error(
        "run {run} speaks agent protocol version {theirs}; this hmas-agent speaks version \
         {PROTOCOL}: use the hmas that started the run"
    )]
    Protocol {
        /// The run.
        run: String,
        /// Its version (`?`: its info file says none).
        theirs: String,
    },
    /// The run's link takes no agents from outside.
    #[error("run {run} talks over {link}: an agent from outside joins a run over iceoryx2")]
    Link {
        /// The run.
        run: String,
        /// Its link.
        link: String,
    },
    /// hmas runs this agent itself.
    #[error(
        "agent {agent} is not left to a process of yours in run {run} (external: {external}): \
         start the run with `--external agent:{agent}`"
    )]
    NotExternal {
        /// The agent, from 1.
        agent: usize,
        /// The run.
        run: String,
        /// Its external agents.
        external: String,
    },
    /// The run's scenario could not be loaded, or is not the one the run executes.
    #[error("the run's scenario: {0}")]
    Scenario(String),
    /// The claim failed (another process holds the agent).
    #[error(transparent)]
    Claim(#[from] ClaimError),
    /// `hmas run` refused the claim.
    #[error("hmas run refused agent {agent}: {why}")]
    Refused {
        /// The agent, from 1.
        agent: usize,
        /// Its reason.
        why: String,
    },
    /// The run ended without a final state (its supervisor removed its directory).
    #[error("run {0} is gone (its directory was removed) before it ended")]
    Gone(String),
    /// The agent's loop failed.
    #[error(transparent)]
    Agent(#[from] AgentError),
}

/// An agent of your own that has claimed its place in a run.
pub struct Agent {
    run: Run,
    loaded: Loaded,
    index: usize,
    args: Args,
}

impl Agent {
    /// Joins run `o.run` as agent `o.agent` (docs/protocol.md, "Joining", steps 1 to 3): reads
    /// its info, loads its scenario, claims the agent and starts beating.
    pub fn join(o: &Options) -> Result<Self, JoinError> {
        let run = Run::join(&o.base, &o.run)?;
        let info = run.dir().info();
        let id = o.run.clone();
        if info.protocol != Some(PROTOCOL) {
            let theirs = info.protocol.map_or("?".into(), |v| v.to_string());
            return Err(JoinError::Protocol { run: id, theirs });
        }
        let link = info.link.clone().unwrap_or_default();
        if link != Link::Iceoryx2.name() {
            return Err(JoinError::Link { run: id, link });
        }
        let index = o.agent.saturating_sub(1);
        if o.agent == 0 || !info.external.contains(&index) {
            let external = info.external.iter().map(|i| format!("agent:{}", i + 1));
            return Err(JoinError::NotExternal {
                agent: o.agent,
                run: id,
                external: external.collect::<Vec<_>>().join(", "),
            });
        }
        let scenario = run.root().join(RunDir::SCENARIO);
        let loaded =
            hmas_plumbing::load(&scenario).map_err(|e| JoinError::Scenario(e.to_string()))?;
        let hash = hmas_runtime::agent::hex(&loaded.hash);
        if info.scenario_sha256.as_deref() != Some(hash.as_str()) {
            return Err(JoinError::Scenario(format!(
                "{} hashes to sha256 {hash}, but the run executes {}",
                scenario.display(),
                info.scenario_sha256.unwrap_or_default()
            )));
        }
        external::claim(run.dir(), &declaration(o, index, &hash))?;
        let mode = match info.mode.as_deref() {
            Some("realtime") => LoopMode::Realtime,
            _ => LoopMode::Lockstep,
        };
        let common = Common {
            run: id,
            base: o.base.clone(),
            scenario,
            wait: o.wait,
            peers_block: false,
            mode,
            // The supervisor judges the run's liveness; the run's end comes as a state.
            timeout_ms: 24 * 3600 * 1000,
        };
        let _ = hmas_plumbing::stop::handle_termination();
        liveness::start(run.root(), &external::process_name(index));
        let link = LinkArgs {
            link: Link::Iceoryx2,
            zenoh_listen: Vec::new(),
            zenoh_connect: Vec::new(),
        };
        Ok(Self {
            run,
            loaded,
            index,
            args: Args { common, link },
        })
    }

    /// The run's model (its scenario, loaded and checked).
    pub fn model(&self) -> &hmas_model::Model {
        &self.loaded.model
    }

    /// The agent's index, from 0 (its slot in the state, the `agent` of its controls).
    pub fn index(&self) -> usize {
        self.index
    }

    /// Opens the agent's ports and answers every state with `law` until the run ends
    /// (docs/protocol.md, "Joining" from step 4, "Every tick", "The end of a run").
    pub fn run(self, law: impl Law) -> Result<(), JoinError> {
        let task = AgentTask::new(&self.loaded.model, self.index, self.loaded.hash)?;
        let ended = Watcher::start(self.run.dir().clone(), self.index);
        let role = LawRole {
            task: &task,
            law,
            newest: self.args.common.mode == LoopMode::Realtime,
        };
        let n = self.loaded.model.agents();
        let out = self.args.over(&self.run, n, self.loaded.hash, role);
        let why = ended.stop();
        out.map_err(|e| why.unwrap_or(e.into()))
    }
}

/// The declaration of agent index `index` for options `o`, for the scenario of hash `hash`.
fn declaration(o: &Options, index: usize, hash: &str) -> Declaration {
    Declaration {
        protocol: PROTOCOL,
        run: o.run.clone(),
        index,
        pid: std::process::id(),
        name: o.identity.name.clone(),
        version: o.identity.version.clone(),
        language: o.identity.language.clone(),
        scenario_sha256: hash.to_owned(),
    }
}

/// The agent's role: its ports, and the loop of its law on them.
struct LawRole<'a, L> {
    task: &'a AgentTask<'a>,
    law: L,
    newest: bool,
}

impl<L: Law> Role for LawRole<'_, L> {
    type Out = Result<(), AgentError>;

    fn over<P: ProcessLink>(mut self, link: P) -> Self::Out {
        let i = self.task.index();
        let mut ports = link.agents(i..i + 1)?;
        let on_tick = &mut |k| liveness::progress(k);
        let out = hmas_runtime::agent::run_law(
            &mut ports,
            self.task,
            &mut self.law,
            self.newest,
            on_tick,
        );
        liveness::done();
        out
    }
}

/// How often the watcher looks for a refusal or the run's end.
const LOOK: Duration = Duration::from_millis(20);

/// Ends the agent's waits when `hmas run` refuses its claim or the run's directory goes: a
/// thread that sets the process's stop flag, and why.
struct Watcher {
    why: Arc<Mutex<Option<JoinError>>>,
    done: Arc<std::sync::atomic::AtomicBool>,
}

impl Watcher {
    fn start(dir: RunDir, index: usize) -> Self {
        let why = Arc::new(Mutex::new(None));
        let done = Arc::new(std::sync::atomic::AtomicBool::new(false));
        let (w, d) = (why.clone(), done.clone());
        std::thread::spawn(move || {
            use std::sync::atomic::Ordering::Relaxed;
            while !d.load(Relaxed) {
                let ended = match external::refused(&dir, index) {
                    Some(why) => Some(JoinError::Refused {
                        agent: index + 1,
                        why,
                    }),
                    None if !dir.root().exists() => {
                        let id = dir
                            .root()
                            .file_name()
                            .map(|n| n.to_string_lossy().into_owned());
                        Some(JoinError::Gone(id.unwrap_or_default()))
                    }
                    None => None,
                };
                if let Some(e) = ended {
                    *w.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
                    hmas_plumbing::stop::flag().store(true, Relaxed);
                    return;
                }
                std::thread::sleep(LOOK);
            }
        });
        Self { why, done }
    }

    /// Stops watching; why the run ended for this agent, if the watcher ended it.
    fn stop(self) -> Option<JoinError> {
        self.done.store(true, std::sync::atomic::Ordering::Relaxed);
        self.why.lock().unwrap_or_else(|p| p.into_inner()).take()
    }
}
