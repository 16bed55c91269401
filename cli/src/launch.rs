//! `hmas run`: its command line, filled into the supervisor's [`Config`], and what it prints
//! of the [`Outcome`] (the supervisor, `hmas_supervisor`, does the work): the run id on stdout
//! first, so that a script can take it (`hmas run … | head -1`), a progress line on a
//! terminal while the run goes, and how it ended.

use crate::value::BadValue;
use anyhow::{anyhow, Context, Result};
use hmas_links::Link;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::LoopMode;
use hmas_supervisor::hosts::{Hosts, HostsError};
use hmas_supervisor::{Config, End, FaultPolicies, Outcome, Placement};
use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Duration;

/// The command line of `hmas run`.
#[derive(clap::Args, Clone, Debug)]
pub struct Options {
    /// The scenario file (TOML).
    pub scenario: PathBuf,
    /// Record the run to this MCAP file (the recorder process).
    #[arg(long, value_name = "FILE")]
    pub out: Option<PathBuf>,
    /// Serve the run live over the Foxglove WebSocket protocol (Foxglove, Lichtblick: open
    /// ws://ADDR): the scene, state, metrics and events channels as recorded, the simulated
    /// time, and the service /hmas/event (on a link that takes event requests from outside
    /// the run: iceoryx2). Without a value:
    /// 127.0.0.1:8765. A viewer never slows the run: what a client cannot take is dropped
    /// and counted, and the counts are printed at the end.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = hmas_view::DEFAULT_ADDR)]
    pub live: Option<SocketAddr>,
    /// Record state and scene only every K-th tick (metrics, events, latency: every tick).
    #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
    pub record_every: u64,
    /// How the recording's chunks are compressed: zstd (the default), lz4 or none; the
    /// messages are the same (BENCHMARKS.md, "Compression", says what each costs).
    #[arg(long, value_name = "HOW", default_value = "zstd", value_parser = clap::value_parser!(hmas_format::Compression))]
    pub compression: hmas_format::Compression,
    /// lockstep: a barrier per tick, deterministic. realtime: one tick per dt / SPEED of
    /// wall-clock time, with a deadline for the controls (a missed one is replaced by the
    /// agent's previous control, counted and recorded).
    #[arg(long, default_value = "lockstep", value_name = "MODE")]
    pub mode: LoopMode,
    /// How every process waits for its input: block, spin-then-block[:SPINS], yield, spin.
    /// Default: the fastest measured for the run's size (yield; BENCHMARKS.md), said on
    /// stderr.
    #[arg(long, value_name = "STRATEGY")]
    pub wait: Option<WaitStrategy>,
    /// How the coordinator waits, if not as the others. Default: block in real time (it is
    /// off the tick's critical path there, and an idle CPU keeps the machine's own threads and
    /// the hypervisor off the busy ones: BENCHMARKS.md), else as --wait.
    #[arg(long, value_name = "STRATEGY")]
    pub coordinator_wait: Option<WaitStrategy>,
    /// What the processes talk over: iceoryx2 (shared memory, zero-copy), uds (Unix domain
    /// sockets through the plant) or zenoh (TCP through a router at the plant, every process a
    /// session of its own); the last two take no `hmas event` and no restart, and uds hosts
    /// one agent a process. Across machines see --machines.
    #[arg(long, default_value = "iceoryx2", value_name = "LINK")]
    pub link: Link,
    /// Where the processes run: unpinned, spread, split (plant, coordinator and recorder
    /// on CPU 0, agents on the rest), or a CPU list such as 0 or 0,1. Default: the fastest
    /// measured for the run's size and wait strategy (spread with yield), said on stderr.
    #[arg(long, value_name = "PLACEMENT")]
    pub cpus: Option<Placement>,
    /// Agents per agent process: agents 0 to K − 1 share the first, and so on (the last takes
    /// the rest). A host reads each state once and wakes the plant once a tick, so fewer
    /// processes switch on the CPUs; the results are the same bits for every K. A host is
    /// placed by --cpus as one process. iceoryx2 and zenoh (uds takes one agent a
    /// connection). Default: the scenario's
    /// `[launch]` (agents_per_process or hosts), else 1.
    #[arg(long, value_name = "K", value_parser = agents_per_process)]
    pub agents_per_process: Option<usize>,
    /// Which agents share a process, and where each runs: hosts separated by commas, each
    /// `I-J` (agents I to J, 0-based) or `I`, with `@C` or `@C+C…` to pin it to those CPUs
    /// (else --cpus places it): `--hosts 0-127@0,128-255@1`. Every agent in exactly one host.
    /// Hosts of several agents need iceoryx2 or zenoh. Given either of the two, the
    /// scenario's `[launch]` is not used.
    #[arg(long, value_name = "LAYOUT", conflicts_with = "agents_per_process")]
    pub hosts: Option<Hosts>,
    /// A run spanning machines: the file (the same on every machine) that says which agents
    /// run on which host and where the first host's bridge listens for the others' (zenoh,
    /// TCP); with --host, this machine's part of the run is started. The first host runs the
    /// plant, the coordinator and the recorder (--out there) and waits for every host. A host
    /// that leaves the run is its agents lost: `--on-fault agent=hold` (or restart) on the
    /// first host waits until its part is started again, and it rejoins; DISTRIBUTED.md.
    #[arg(long, value_name = "FILE", requires = "host")]
    pub machines: Option<PathBuf>,
    /// With --machines: which of its hosts this machine is.
    #[arg(long, value_name = "NAME", requires = "machines")]
    pub host: Option<String>,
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
    /// says it is stopped. One it still runs is a fault once it has run that long on a CPU
    /// without a sign of life (one that gets no CPU waits for one: a fault after
    /// --timeout-ms); one asleep in the kernel gets ten times as long (most likely a lock), one
    /// in uninterruptible sleep (the disk) --timeout-ms.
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
    /// Agents that are processes of your own, which the run waits for instead of starting
    /// them (`agent:2`, or `agent:2,agent:4`; agents numbered from 1): your law in any
    /// language that follows docs/protocol.md, e.g. the Python package in python/. The run
    /// prints how to attach. iceoryx2 only. Default: the scenario's `[launch]` `external`.
    #[arg(long, value_name = "agent:I[,agent:J…]", value_parser = external)]
    pub external: Option<External>,
    /// How long an agent from outside may take to declare itself and have its ports up
    /// before the run stops, naming it, in seconds.
    #[arg(long, value_name = "S", default_value_t = 30.0, value_parser = seconds)]
    pub attach_timeout: f64,
    /// After the run, print the loop latency summary as one JSON object on stdout (after the
    /// run id's line):
    /// agents, ticks, mode, wait, cpus, loop_us {p50, p90, p99, p999, max}.
    #[arg(long)]
    pub stats: bool,
}

/// `--external`: the agent indices (from 0), ascending, each once.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct External(pub Vec<usize>);

/// `--external agent:I[,agent:J…]`, agents numbered from 1.
pub fn external(s: &str) -> Result<External, BadValue> {
    indices(s.split(',').map(str::trim))
        .map(External)
        .ok_or_else(|| {
            BadValue::new(
                s,
                "is no list of agents: give agent:I (I from 1), or several separated by commas \
                 (agent:2,agent:4)",
            )
        })
}

/// The indices (from 0) of agents written `agent:I`, ascending, each once; `None` if one is
/// written otherwise.
fn indices<'a>(agents: impl Iterator<Item = &'a str>) -> Option<Vec<usize>> {
    let mut indices = agents
        .map(hmas_model::model::external_agent)
        .collect::<Option<Vec<usize>>>()?;
    indices.sort_unstable();
    indices.dedup();
    Some(indices)
}

/// `--attach-timeout S`: a positive number of seconds.
pub fn seconds(s: &str) -> Result<f64, BadValue> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(BadValue::new(s, "is not a positive number of seconds")),
    }
}

/// `--agents-per-process K`: a whole number, at least 1.
pub fn agents_per_process(s: &str) -> Result<usize, BadValue> {
    match s.parse::<usize>() {
        Ok(k) if k > 0 => Ok(k),
        _ => Err(BadValue::new(
            s,
            "is no number of agents for a process: give a whole number from 1 (1 is a process \
             per agent)",
        )),
    }
}

impl Options {
    /// The supervisor's config for these options: the agents laid out as the command line
    /// says, else as the scenario's `[launch]`; the wait strategy and placement not given
    /// taken from what is measured fastest ([`hmas_supervisor::best`]), and the sentence that
    /// says so. A scenario that does not load gets the library's defaults here: the run then
    /// refuses it with the loader's error.
    pub fn config(&self) -> Result<(Config, Option<String>)> {
        let defaults = Config::new(self.scenario.clone());
        let model = hmas_plumbing::load(&self.scenario).ok().map(|l| l.model);
        let (agents_per_process, hosts) = self.layout(model.as_ref())?;
        let (wait, cpus, chosen) = match (&model, self.wait, &self.cpus) {
            (Some(m), _, _) if self.wait.is_none() || self.cpus.is_none() => {
                let recorder = self.out.is_some() || self.live.is_some();
                let hosts = Hosts::ranges(hosts.as_ref(), agents_per_process, m.agents()).len();
                let processes = hosts + 2 + usize::from(recorder);
                hmas_supervisor::best::choose(
                    self.wait,
                    self.cpus.clone(),
                    hosts,
                    processes,
                    Placement::cpus(),
                )
            }
            _ => (
                self.wait.unwrap_or(defaults.wait),
                self.cpus.clone().unwrap_or_else(|| defaults.cpus.clone()),
                None,
            ),
        };
        let machines = match (&self.machines, &self.host) {
            (Some(file), Some(host)) => {
                let text = std::fs::read_to_string(&self.scenario)
                    .with_context(|| format!("cannot read {}", self.scenario.display()))?;
                Some(hmas_supervisor::machines::Machines::load(
                    file, host, &text,
                )?)
            }
            _ => None,
        };
        let listed = model.as_ref().and_then(|m| m.launch.external.as_ref());
        let external = match (&machines, &self.external, listed) {
            (Some(m), None, None) => match m.main() {
                true => m.hosts[0].external.clone(),
                false => Vec::new(),
            },
            (Some(m), _, _) => anyhow::bail!(
                "{}: with --machines the agents from outside are the machines file's to say \
                 (external = [\"agent:I\"] in the first host's [[host]]), not --external's \
                 or the scenario's [launch]",
                m.file.display()
            ),
            (None, Some(e), _) => e.0.clone(),
            (None, None, Some(listed)) => {
                indices(listed.iter().map(String::as_str)).unwrap_or_default()
            }
            (None, None, None) => Vec::new(),
        };
        let config = Config {
            machines,
            external,
            attach_timeout: Duration::from_secs_f64(self.attach_timeout),
            out: self.out.clone(),
            live: self.live,
            record_every: self.record_every,
            compression: self.compression,
            mode: self.mode,
            wait,
            coordinator_wait: self.coordinator_wait,
            link: self.link,
            cpus,
            agents_per_process,
            hosts,
            on_fault: self.on_fault,
            liveness: self.liveness_ms.map(Duration::from_millis),
            speed: self.speed,
            deadline: self.deadline_us.map(Duration::from_micros),
            startup: Duration::from_millis(self.timeout_ms),
            max_ticks: *crate::load::MAX_TICKS
                .get()
                .unwrap_or(&hmas_supervisor::DEFAULT_MAX_TICKS),
            ..defaults
        };
        Ok((config, chosen))
    }

    /// Agents per process and the hosts' layout: the command line's, else the scenario's
    /// `[launch]` (a layout there checked against the scenario and this machine, the error
    /// naming the file and the field).
    fn layout(&self, model: Option<&hmas_model::Model>) -> Result<(usize, Option<Hosts>)> {
        let model = match model {
            Some(m) if self.agents_per_process.is_none() && self.hosts.is_none() => m,
            _ => return Ok((self.agents_per_process.unwrap_or(1), self.hosts.clone())),
        };
        let launch = &model.launch;
        let hosts = launch.hosts.as_ref().map(|text| {
            let at = || format!("{}: launch.hosts = \"{text}\"", self.scenario.display());
            let hosts: Hosts = text
                .parse()
                .map_err(|e: HostsError| anyhow!("{}: {}", at(), e.why()))?;
            hosts
                .check(model.agents(), Placement::cpus())
                .map_err(|e| anyhow!("{}: {}", at(), e.why()))?;
            Ok::<_, anyhow::Error>(hosts)
        });
        Ok((launch.agents_per_process.unwrap_or(1), hosts.transpose()?))
    }
}

/// Runs `hmas run` with `opts`.
pub fn run(opts: &Options) -> Result<ExitCode> {
    let progress = std::sync::Arc::new(hmas_supervisor::Progress::default());
    let (config, chosen) = opts.config()?;
    let config = Config {
        progress: Some(progress.clone()),
        ..config
    };
    let (over, ended) = crossbeam::channel::bounded::<()>(0);
    let what = match config.mode {
        LoopMode::Lockstep => "lockstep".to_owned(),
        LoopMode::Realtime => format!("real time ×{}", config.speed),
    };
    let realtime = config.mode == LoopMode::Realtime;
    let shown =
        std::thread::spawn(move || show(&progress, (&what, realtime), chosen.as_deref(), &ended));
    let outcome = hmas_supervisor::execute(&config);
    drop(over);
    let _ = shown.join();
    let outcome = outcome?;
    if let (true, Some(s)) = (opts.stats, &outcome.stats) {
        let row = crate::bench::row(&config, outcome.agents, s, false, None);
        println!("{}", serde_json::to_string(&row)?);
    }
    Ok(report(&outcome))
}

/// While the run goes (until `ended` is closed): prints its id on stdout as soon as it has one,
/// then the wait strategy and placement `chosen` for it if it was given none (on stderr, after
/// the supervisor's line that names the run), and on a terminal a progress line (`run ID
/// (lockstep) [===>  ] ticks/horizon, ticks/s, time left`; in real time also the controls
/// missed so far, once there are any).
fn show(
    progress: &hmas_supervisor::Progress,
    (what, realtime): (&str, bool),
    chosen: Option<&str>,
    ended: &crossbeam::channel::Receiver<()>,
) {
    use std::io::Write;
    let mut bar: Option<crate::progress::Progress> = None;
    loop {
        let over = !matches!(
            ended.recv_timeout(Duration::from_millis(50)),
            Err(crossbeam::channel::RecvTimeoutError::Timeout)
        );
        match (&bar, progress.id()) {
            (None, Some(id)) => {
                // A reader that went away (`| head -1`) is no reason to stop the run.
                let mut out = std::io::stdout().lock();
                let _ = writeln!(out, "{id}").and_then(|()| out.flush());
                if let Some(chosen) = chosen {
                    eprintln!("hmas: {chosen}");
                }
                bar = Some(crate::progress::Progress::new(
                    progress.ticks(),
                    &format!("run {id} ({what})"),
                ));
            }
            (Some(b), Some(id)) => {
                b.set(progress.tick());
                if realtime && progress.misses() > 0 {
                    b.say(&format!("run {id} ({what}, {} missed)", progress.misses()));
                }
            }
            (Some(_), None) | (None, None) => {}
        }
        if over {
            break;
        }
    }
    if let Some(b) = bar {
        b.finish();
    }
}

/// Prints what every run leaves to say whatever its end (files it could not remove, the live
/// view's counts); returns the recording's state as the tail of the closing line.
pub fn aftermath(outcome: &Outcome) -> String {
    for p in &outcome.leftovers {
        eprintln!("hmas: warning: could not remove {}", p.display());
    }
    if let Some(live) = &outcome.live {
        eprintln!("hmas: {live}");
    }
    outcome
        .recording
        .as_deref()
        .map(|r| format!("; {r}"))
        .unwrap_or_default()
}

/// Says how the run went (a failure always, the rest unless quiet); its exit code.
pub fn report(outcome: &Outcome) -> ExitCode {
    let recording = aftermath(outcome);
    match (&outcome.end, &outcome.stats) {
        (End::Finished, Some(s)) => {
            let l = &s.loop_us;
            eprintln!(
                "hmas: ran {} ticks with {} processes in {:.3} s ({:.0} ticks/s); loop p50 {:.1} \
                 µs, p99 {:.1} µs, max {:.1} µs; {} missed, {} rejected{recording}",
                s.ticks,
                outcome.processes,
                s.seconds,
                s.ticks as f64 / s.seconds,
                l.p50,
                l.p99,
                l.max,
                s.missed,
                s.rejected
            );
        }
        (End::Finished, None) => {
            eprintln!("hmas: the run ended in {:.3?}{recording}", outcome.elapsed)
        }
        (end, _) => eprintln!("hmas: {end}{recording}"),
    }
    match outcome.end {
        End::Signal(sig) => ExitCode::from(128 + sig as u8),
        ref end if end.failed() => ExitCode::from(1),
        _ => ExitCode::SUCCESS,
    }
}
