//! Starting the processes of a run: the binaries beside `hmas`, their command lines, their
//! CPUs, and stopping them by signal.

use crate::hosts::Hosts;
use crate::machines::Machines;
use crate::policy::FaultPolicy;
use crate::Config;
use anyhow::{bail, Context, Result};
use hmas_plumbing::process::EXIT_DIVERGED;
use hmas_plumbing::Run;
use std::os::unix::process::{CommandExt, ExitStatusExt};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus};
use std::time::{Duration, Instant};

/// One process of the run: a child, or an agent from outside that hmas did not start
/// (docs/protocol.md).
pub(crate) struct Proc {
    /// Its name in the run (`plant`, `agent-3`, …).
    pub(crate) name: String,
    /// The child (`None`: an agent from outside).
    pub(crate) child: Option<Child>,
    /// An agent from outside: its pid, once it declared itself.
    pub(crate) declared: Option<u32>,
    /// How it ended, once it has.
    pub(crate) status: Option<ExitStatus>,
    /// When it was launched: its startup grace runs from here.
    pub(crate) launched: Instant,
    /// How often it was started again (`--on-fault restart`).
    pub(crate) restarts: u32,
}

impl Proc {
    /// An agent from outside, named `name`, not declared yet; its attach time runs from now.
    pub(crate) fn outside(name: String) -> Self {
        Self {
            name,
            child: None,
            declared: None,
            status: None,
            launched: Instant::now(),
            restarts: 0,
        }
    }

    /// Its pid: the child's, or the one an agent from outside declared.
    pub(crate) fn pid(&self) -> Option<u32> {
        self.child.as_ref().map(Child::id).or(self.declared)
    }

    /// Whether it is an agent from outside.
    pub(crate) fn external(&self) -> bool {
        self.child.is_none()
    }

    /// Whether this is a plant that ended saying the scenario diverges.
    pub(crate) fn diverged(&self) -> bool {
        self.name == "plant" && self.status.and_then(|s| s.code()) == Some(EXIT_DIVERGED as i32)
    }
}

/// A signal's name (`SIGTERM`).
pub(crate) fn signal_name(sig: i32) -> String {
    nix::sys::signal::Signal::try_from(sig)
        .map(|s| s.as_str().to_owned())
        .unwrap_or_else(|_| format!("signal {sig}"))
}

/// A child's end in words: `exited with code 1`, `was killed by SIGKILL`.
pub(crate) fn describe(status: &ExitStatus) -> String {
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

/// The process binaries.
pub(crate) struct Bins {
    agent: PathBuf,
    plant: PathBuf,
    coordinator: PathBuf,
    recorder: PathBuf,
    bridge: PathBuf,
}

impl Bins {
    pub(crate) fn find() -> Result<Self> {
        Ok(Self {
            agent: sibling("hmas-agent")?,
            plant: sibling("hmas-plant")?,
            coordinator: sibling("hmas-coordinator")?,
            recorder: sibling("hmas-recorder")?,
            bridge: sibling("hmas-bridge")?,
        })
    }
}

/// Every process of a run of `config` with `n` agents on this machine that hmas starts, in
/// launch order: plant, coordinator, recorder (on the first host), agent hosts (`agent-3`,
/// or `agents-0-3` for several in one process), the bridge (a run spanning machines). The
/// agents from outside ([`Config::external`]) are not among them.
pub(crate) fn names(config: &Config, n: usize) -> Vec<String> {
    let mut names = Vec::new();
    if config.machines.as_ref().is_none_or(Machines::main) {
        names.extend(["plant".to_string(), "coordinator".to_string()]);
        if config.recorder() {
            names.push("recorder".into());
        }
    }
    let hosts = agent_hosts(config, n);
    names.extend(hosts.iter().map(hmas_runtime::agent::host_name));
    if config.machines.as_ref().is_some_and(|m| m.hosts.len() > 1) {
        names.push("bridge".into());
    }
    names
}

/// The agent hosts on this machine: this machine's agents of a run spanning machines, K to a
/// process; else every agent, as the layout says; the agents from outside taken out of them
/// (a host of agents 0 to 3 without agent 2 is the hosts 0-1 and 3).
fn agent_hosts(config: &Config, n: usize) -> Vec<core::ops::Range<usize>> {
    let outside = |i: &usize| config.external.contains(i);
    let mut hosts = Vec::new();
    for h in laid_out(config, n) {
        let mut start = h.start;
        for i in h.clone().filter(outside) {
            hosts.extend((start < i).then_some(start..i));
            start = i + 1;
        }
        hosts.extend((start < h.end).then_some(start..h.end));
    }
    hosts
}

/// The agent hosts as the layout says, every agent in one.
fn laid_out(config: &Config, n: usize) -> Vec<core::ops::Range<usize>> {
    let k = config.agents_per_process;
    match &config.machines {
        Some(m) => {
            let mine = m.here().agents.clone();
            let hosts = hmas_runtime::agent::hosts(mine.len(), k).into_iter();
            hosts
                .map(|h| h.start + mine.start..h.end + mine.start)
                .collect()
        }
        None => Hosts::ranges(config.hosts.as_ref(), k, n),
    }
}

/// The bridge's own arguments: its host, the run's key, and the first host's endpoint (which
/// it listens on, there, or connects to) with the remote agents (there) or its own.
fn bridge_args(c: &mut Command, config: &Config, m: &Machines, local_processes: usize) {
    let text = hmas_runtime::agent::range_text;
    c.arg("--host").arg(&m.here().name).arg("--key").arg(&m.key);
    if m.main() {
        c.arg("--zenoh-listen").arg(&m.listen);
        // A lost host is its agents lost: held for as they would be (restarting them is up to
        // their own machine, so that holds too).
        if config.on_fault.of("agent") != FaultPolicy::Stop {
            c.arg("--hold");
        }
        for h in m.others() {
            c.arg("--remote")
                .arg(format!("{}={}", h.name, text(&h.agents)));
        }
    } else {
        c.arg("--zenoh-connect").arg(&m.listen);
        c.arg("--local").arg(text(&m.here().agents));
        c.arg("--processes").arg(local_processes.to_string());
    }
}

/// The processes of a run that read its states: every one but the plant, the agents from
/// outside too.
fn readers(config: &Config, n: usize) -> usize {
    names(config, n).len() - 1 + config.external.len()
}

/// How to start the processes of a run (and one of them again).
pub(crate) struct Launch<'a> {
    pub(crate) bins: &'a Bins,
    pub(crate) config: &'a Config,
    pub(crate) run: &'a Run,
    /// N.
    pub(crate) n: usize,
    /// The scenario file the processes load: the config's, or the copy of a played
    /// recording's scenario in the run's directory.
    pub(crate) scenario: &'a Path,
    /// Only these processes, by name; the caller plays the others ([`crate::execute_beside`]).
    pub(crate) only: Option<&'a [String]>,
    /// The zenoh link: the endpoint the plant listens on and the others connect to.
    pub(crate) zenoh: Option<String>,
}

/// A TCP endpoint on this machine for a run's zenoh sessions: a port the kernel has free now.
pub(crate) fn zenoh_endpoint() -> std::io::Result<String> {
    let port = std::net::TcpListener::bind("127.0.0.1:0")?
        .local_addr()?
        .port();
    Ok(format!("tcp/127.0.0.1:{port}"))
}

impl Launch<'_> {
    /// The processes it starts, in launch order: plant, coordinator, recorder, agents (those
    /// of `only`, if given).
    pub(crate) fn names(&self) -> Vec<String> {
        let mut names = names(self.config, self.n);
        if let Some(only) = self.only {
            names.retain(|n| only.contains(n));
        }
        names
    }

    /// The command line of process `name`.
    fn command(&self, name: &str) -> Command {
        let (config, bins) = (self.config, self.bins);
        let bin = match name {
            "plant" => &bins.plant,
            "coordinator" => &bins.coordinator,
            "recorder" => &bins.recorder,
            "bridge" => &bins.bridge,
            _ => &bins.agent,
        };
        let mut c = Command::new(bin);
        c.arg("--run")
            .arg(self.run.id())
            .arg("--base")
            .arg(&config.base)
            .arg("--scenario")
            .arg(self.scenario)
            .arg("--wait")
            .arg(
                match name {
                    "coordinator" => config.coordinator_wait(),
                    _ => config.wait,
                }
                .to_string(),
            )
            .arg("--link")
            .arg(config.link.to_string())
            .arg("--mode")
            .arg(config.mode.to_string())
            .arg("--timeout-ms")
            .arg(CHILD_TIMEOUT_MS.to_string());
        if let Some(e) = &self.zenoh {
            let side = if name == "plant" {
                "--zenoh-listen"
            } else {
                "--zenoh-connect"
            };
            c.arg(side).arg(e);
        }
        if config.peers_block() && matches!(name, "plant" | "coordinator") {
            c.arg("--peers-block");
        }
        // Their own process group: a terminal's Ctrl-C reaches `hmas run` only.
        c.process_group(0);
        match name {
            "plant" => {
                c.arg("--readers").arg(readers(config, self.n).to_string());
                c.arg("--speed").arg(config.speed.to_string());
                if let Some(d) = config.deadline {
                    c.arg("--deadline-us").arg(d.as_micros().to_string());
                }
            }
            "recorder" => {
                if let Some(out) = &config.out {
                    c.arg("--out").arg(out);
                }
                if let Some(addr) = config.live {
                    c.arg("--live").arg(addr.to_string());
                }
                c.arg("--record-every").arg(config.record_every.to_string());
                c.arg("--compression").arg(config.compression.to_string());
            }
            "bridge" => {
                if let Some(m) = &config.machines {
                    bridge_args(&mut c, config, m, agent_hosts(config, self.n).len());
                }
            }
            host => {
                // `agent-3` hosts agent 3, `agents-0-3` agents 0 to 3: `--index 3`, `--index 0-3`.
                if let Some(i) = host
                    .strip_prefix("agents-")
                    .or_else(|| host.strip_prefix("agent-"))
                {
                    c.arg("--index").arg(i);
                }
            }
        }
        c
    }

    /// Starts process `name`, the `j`-th of the run (for its CPU placement).
    pub(crate) fn one(&self, name: &str, j: usize) -> Result<Proc> {
        let child = crate::logs::spawn(self.command(name), self.run.root(), name)
            .with_context(|| format!("cannot start {name}"))?;
        let proc = Proc {
            name: name.to_string(),
            child: Some(child),
            declared: None,
            status: None,
            launched: Instant::now(),
            restarts: 0,
        };
        // A host given its CPUs (`--hosts 0-3@1`) runs there, whatever `--cpus` says.
        let own = self
            .config
            .hosts
            .as_ref()
            .and_then(|h| h.named(name)?.cpus.clone());
        let pid = proc.pid().unwrap_or(0);
        let pinned = match own {
            Some(cpus) => crate::Placement::List(cpus).pin(pid, name, j),
            None => self.config.cpus.pin(pid, name, j),
        };
        if let Err(e) = pinned {
            let mut proc = proc;
            kill(&mut proc.child);
            return Err(e);
        }
        Ok(proc)
    }

    /// Starts every process, then adds the agents from outside, which it does not start; if
    /// one cannot start, kills those started.
    pub(crate) fn all(&self) -> Result<Vec<Proc>> {
        let names = self.names();
        let mut procs: Vec<Proc> = Vec::with_capacity(names.len());
        for (j, name) in names.iter().enumerate() {
            match self.one(name, j) {
                Ok(p) => procs.push(p),
                Err(e) => {
                    for p in &mut procs {
                        kill(&mut p.child);
                    }
                    return Err(e);
                }
            }
        }
        let outside = self.config.external.iter();
        procs.extend(outside.map(|&i| Proc::outside(hmas_plumbing::external::process_name(i))));
        Ok(procs)
    }
}

/// Kills `child` and reaps it, if there is one.
pub(crate) fn kill(child: &mut Option<Child>) {
    if let Some(c) = child {
        let _ = c.kill();
        let _ = c.wait();
    }
}

/// Sends `sig` to every child that runs (never to an agent from outside: its process is the
/// user's, and it ends on the run's final state).
pub(crate) fn terminate(procs: &mut [Proc], sig: nix::sys::signal::Signal) {
    let children = procs.iter().filter(|p| p.status.is_none());
    for child in children.filter_map(|p| p.child.as_ref()) {
        let pid = nix::unistd::Pid::from_raw(child.id() as i32);
        let _ = nix::sys::signal::kill(pid, sig);
    }
}

/// How long the children get to end after SIGTERM before SIGKILL.
pub(crate) const GRACE: Duration = Duration::from_secs(5);

/// The children's own wait timeout: a day. The supervisor watches them (a silent process is a
/// fault within --liveness-ms, a child that never starts one after --timeout-ms), so a child
/// must not give up on a peer the supervisor is holding for.
const CHILD_TIMEOUT_MS: u64 = 24 * 3600 * 1000;
