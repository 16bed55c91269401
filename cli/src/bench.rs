//! `hmas bench`: the control-loop latency of the real runtime (the processes of `hmas run`) on
//! a generated scenario, next to what bounds it and what it competes with, measured in the
//! same invocation with the same wait strategy and CPU placement:
//!
//! * the floor — a two-process iceoryx2 ping-pong (`hmas bench-pong` is the other process);
//!   half its round trip is one hop of this machine;
//! * the runtime's own tasks as threads of one process over crossbeam channels
//!   (`hmas_bench::threads`: the same program over another transport);
//! * the same protocol over Unix domain sockets between processes (`hmas_bench::uds`, a
//!   hand-written loop).
//!
//! The baselines report what the runtime's plant reports (loop, and where the controls carry
//! times wake-up and reply percentiles), over the same ticks unless the budget cuts them.
//!
//! One measurement by default; `--sweep` runs N × wait strategy × placement and writes the
//! table as JSON and markdown and the latency-against-N plots into `--out`. Ctrl-C stops the
//! sweep after the current measurement and still writes what was measured.

mod hosts;
mod report;

pub use hosts::zenoh;

use crate::value::BadValue;
use anyhow::{anyhow, bail, Context, Result};
use hmas_iceoryx2::pingpong;
use hmas_links::{cleanup_stale, Link};
use hmas_plumbing::Run;
use hmas_runtime::stats::WARMUP;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::LoopMode;
use hmas_runtime::{LoopStats, Percentiles};
use hmas_supervisor::{Config, End, Placement};
use serde::Serialize;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitCode};
use std::time::Duration;

/// What `hmas bench` was asked (its command line).
#[derive(clap::Args, Clone, Debug)]
pub struct Args {
    /// Agents N.
    #[arg(long, default_value_t = 4, value_parser = clap::value_parser!(u16).range(1..=1024))]
    pub agents: u16,
    /// Ticks per measurement (after the warm-up of 100).
    #[arg(long, default_value_t = 100_000, value_parser = clap::value_parser!(u64).range(1..))]
    pub ticks: u64,
    /// lockstep, or realtime (1 kHz).
    #[arg(long, default_value = "lockstep", value_name = "MODE")]
    pub mode: LoopMode,
    /// How every process waits (the default is the fastest on this 2-vCPU machine).
    #[arg(long, default_value = "yield", value_name = "STRATEGY")]
    pub wait: WaitStrategy,
    /// How the coordinator waits (`hmas run --coordinator-wait`). Default: block in real time,
    /// else as --wait.
    #[arg(long, value_name = "STRATEGY")]
    pub coordinator_wait: Option<WaitStrategy>,
    /// Where the processes run: unpinned, spread, split, or a CPU list (the default is the
    /// best on this 2-vCPU machine).
    #[arg(long, default_value = "spread", value_name = "PLACEMENT")]
    pub cpus: Placement,
    /// Agents per agent process (`hmas run --agents-per-process`). Without it, a pilot of
    /// each K in 1, 2, 4, … and N measures the loop, and the fastest is measured and reported.
    #[arg(long, value_name = "K", value_parser = crate::launch::agents_per_process)]
    pub agents_per_process: Option<usize>,
    /// Print one JSON object: agents, ticks, mode, wait, cpus, loop_us {p50, p90, p99, p999,
    /// max}, and more.
    #[arg(long)]
    pub json: bool,
    /// Measure N = 1, 4, 16, 64 × every wait strategy × placements 0, spread, unpinned, split
    /// (a process per agent); then N = 16, 64, 256 × K = 1, 4, 16, N/2 agents per process
    /// with this --wait and --cpus.
    #[arg(long)]
    pub sweep: bool,
    /// Leave out the baselines (floor, threads, Unix sockets).
    #[arg(long)]
    pub no_baselines: bool,
    /// The longest one measurement may run, s; a hopeless combination (busy-polling processes
    /// outnumbering the CPUs) is cut short and says so.
    #[arg(long = "budget-s", default_value = "20", value_name = "S", value_parser = seconds)]
    pub budget: Duration,
    /// Measure a run spanning two hosts, made of this machine (needs root): two network
    /// namespaces joined by a veth pair, each with its own shared memory. Agents N/2 to N − 1
    /// go to host b, the rest stay with the plant on host a (`hmas run --machines`); measured
    /// against every agent on one host and against the zenoh round trip over the same pair
    /// (the floor), interleaved, --rounds times. Lockstep, --wait block, unpinned: both hosts
    /// share the CPUs.
    #[arg(long, conflicts_with_all = ["sweep", "agents_per_process", "mode", "wait", "cpus"])]
    pub hosts: bool,
    /// With --hosts: how many times each is measured.
    #[arg(long, default_value_t = 3, value_parser = clap::value_parser!(u32).range(1..), requires = "hosts")]
    pub rounds: u32,
    /// Where `--sweep` writes its files.
    #[arg(long, default_value = "out/bench", value_name = "DIR")]
    pub out: PathBuf,
    /// Make the last agent a process from outside in LANG (docs/protocol.md): `python` runs
    /// the paper's law of the Python package (`PYTHON -m hmas_agent`, `pip install ./python`),
    /// and its reply time (state in hand → control sent, as it stamps them) is reported
    /// against hmas's own agents' in the same run. One process an agent, no baselines.
    #[arg(long, value_name = "LANG", conflicts_with_all = ["sweep", "hosts", "agents_per_process"])]
    pub external: Option<Language>,
    /// With --external python: the interpreter, with the package installed.
    #[arg(
        long,
        default_value = "python3",
        value_name = "PYTHON",
        requires = "external"
    )]
    pub python: PathBuf,
}

/// The language of an agent from outside that `hmas bench --external` measures.
#[derive(clap::ValueEnum, Clone, Copy, Debug, PartialEq, Eq)]
pub enum Language {
    /// The Python package in python/ (`hmas_agent`), the paper's law in numpy.
    Python,
}

/// A positive number of seconds.
fn seconds(s: &str) -> Result<Duration, BadValue> {
    match s.parse::<f64>() {
        Ok(v) if v > 0.0 && v.is_finite() => Ok(Duration::from_secs_f64(v)),
        _ => Err(BadValue::new(s, "is not a positive number of seconds")),
    }
}

/// One measured combination.
#[derive(Clone, Debug, Serialize)]
pub struct Row {
    /// N.
    pub agents: usize,
    /// Agents per agent process (K).
    pub agents_per_process: usize,
    /// Ticks in the percentiles.
    pub ticks: u64,
    /// The mode.
    pub mode: String,
    /// The wait strategy.
    pub wait: String,
    /// The coordinator's wait strategy.
    pub coordinator_wait: String,
    /// The placement.
    pub cpus: String,
    /// The runtime's loop latency.
    pub loop_us: Percentiles,
    /// State published → agent awake.
    pub wake_us: Percentiles,
    /// Agent awake → control sent.
    pub reply_us: Percentiles,
    /// Ticks per second of the runtime.
    pub ticks_per_s: f64,
    /// Controls replaced by the previous one (real time: not in by the deadline).
    pub missed: u32,
    /// Ticks whose deadline passed before the plant held every control (real time).
    pub late: u32,
    /// Controls the plant rejected (not finite, another tick, unknown agent).
    pub rejected: u32,
    /// Deadline misses per 100 000 ticks (real time): late ticks.
    pub misses_per_100k: f64,
    /// Real time: the machine's floor, measured just before the run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub stalls: Option<StallFloor>,
    /// Cut short by the budget.
    pub cut_short: bool,
    /// The baselines, same strategy and placement.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub baselines: Option<Baselines>,
    /// The agent from outside (`--external`), against hmas's own agents of the same run.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub outside: Option<OutsideFigures>,
}

/// What the agents from outside measured in a run, beside hmas's own agents.
#[derive(Clone, Debug, Serialize)]
pub struct OutsideFigures {
    /// Their language (`python`), where hmas started them (`hmas bench --external`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub language: Option<String>,
    /// Which agents they were, from 1.
    pub agents: Vec<usize>,
    /// Their controls missing at the deadline (real time), of the row's `missed`.
    pub missed: u32,
    /// State published → they have it.
    pub wake_us: Percentiles,
    /// They have the state → they send their control (the law and the publish).
    pub reply_us: Percentiles,
    /// Their reply p50 ÷ hmas's own agents' reply p50.
    pub reply_over_own: f64,
}

/// What one link measured: the runtime's figures of a run over it.
#[derive(Clone, Debug, Serialize)]
pub struct LinkFigures {
    /// Ticks in the percentiles.
    pub ticks: u64,
    /// Ticks per second.
    pub ticks_per_s: f64,
    /// The loop latency: State(k) published → every Control(k) held.
    pub loop_us: Percentiles,
    /// State published → agent awake.
    pub wake_us: Percentiles,
    /// Agent awake → control sent.
    pub reply_us: Percentiles,
}

impl LinkFigures {
    /// The figures of the plant's `s`.
    fn of(s: &LoopStats) -> Self {
        Self {
            ticks: s.measured,
            ticks_per_s: s.ticks as f64 / s.seconds,
            loop_us: s.loop_us,
            wake_us: s.wake_us,
            reply_us: s.reply_us,
        }
    }
}

/// The baselines of one combination, and the runtime against them.
#[derive(Clone, Debug, Serialize)]
pub struct Baselines {
    /// One hop of the floor (half the ping-pong round trip), µs.
    pub hop_us: Percentiles,
    /// The runtime's tasks over threads and crossbeam channels.
    pub threads: Option<LinkFigures>,
    /// The hand-written loop over Unix sockets.
    pub uds: Option<LinkFigures>,
    /// Runtime p50 ÷ one-hop p50.
    pub over_hop: f64,
    /// The target: p50 ≤ 1.5 × (N + 1) × one-hop p50.
    pub hop_target_met: bool,
    /// Runtime p50 ÷ threads p50.
    pub over_threads: Option<f64>,
    /// Runtime p50 ÷ Unix-socket p50.
    pub over_uds: Option<f64>,
}

/// How often the machine's CPUs stopped running a busy thread for longer than the deadline
/// (`hmas_bench::probe`, every CPU at once, nothing else running): misses no strategy can avoid.
#[derive(Clone, Debug, Serialize)]
pub struct StallFloor {
    /// How long each CPU was probed, s.
    pub seconds: f64,
    /// The deadline, µs.
    pub deadline_us: f64,
    /// Gaps longer than the deadline, all CPUs together, per 100 000 ms.
    pub per_100k_ms: f64,
    /// The longest gap, µs.
    pub max_us: f64,
    /// Per CPU, the share of the time lost in gaps over 20 µs, %.
    pub lost_pct: Vec<f64>,
    /// The run's late ticks per 100 000 ÷ `per_100k_ms`: how many misses the run adds to those
    /// no strategy can avoid (BENCHMARKS.md's real-time target is ≤ 0.1). None when no stall
    /// was counted.
    pub late_over_stalls: Option<f64>,
}

impl StallFloor {
    /// Probes every CPU of the machine for `seconds` against `deadline`.
    fn measure(seconds: f64, deadline: Duration) -> Result<Self> {
        let n = std::thread::available_parallelism().map_or(1, |n| n.get());
        let cpus: Vec<usize> = (0..n).collect();
        eprintln!(
            "hmas bench: probing CPUs {cpus:?} for stalls over {deadline:?} ({seconds:.1} s)"
        );
        let s = hmas_bench::probe(&cpus, Duration::from_secs_f64(seconds), deadline)?;
        Ok(StallFloor {
            seconds: s.seconds,
            deadline_us: s.deadline_us,
            per_100k_ms: s.over_deadline_per_100k_ms(),
            max_us: s.max_us(),
            lost_pct: s.cpus.iter().map(|c| c.lost_pct).collect(),
            late_over_stalls: None,
        })
    }

    /// This floor held against a run's late ticks per 100 000.
    fn against(self, late_per_100k: f64) -> Self {
        let late_over_stalls = (self.per_100k_ms > 0.0).then(|| late_per_100k / self.per_100k_ms);
        Self {
            late_over_stalls,
            ..self
        }
    }
}

/// The period of a real-time run: 1 kHz.
const PERIOD: Duration = Duration::from_millis(1);

/// Ticks of the pilot run that sizes a baseline to the budget.
const PILOT: u64 = 50;

/// Runs `hmas bench`.
pub fn run(args: &Args) -> Result<ExitCode> {
    if args.hosts {
        return hosts::run(args);
    }
    let interrupt = crate::interrupt::Interrupt::listen()?;
    let rows = if args.sweep {
        sweep(args, &interrupt)?
    } else {
        let n = args.agents.into();
        let k = match args.agents_per_process {
            Some(k) => k,
            None if args.external.is_some() => 1,
            None => best_k(args, n)?,
        };
        let at = Combination {
            n,
            k,
            wait: args.wait,
            cpus: &args.cpus,
        };
        let row = measure(args, &at, args.ticks)?;
        vec![row.ok_or_else(|| anyhow!("interrupted"))?]
    };
    if args.json && !args.sweep {
        println!("{}", serde_json::to_string(&rows[0])?);
    } else {
        print!("{}", report::markdown(&rows));
    }
    if args.sweep {
        report::write(&args.out, &rows)?;
        eprintln!(
            "hmas: wrote {0}/bench.json, {0}/bench.md and the plots in {0}/",
            args.out.display()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// What one measurement runs: N agents, K to a process, how they wait and where.
struct Combination<'a> {
    n: usize,
    k: usize,
    wait: WaitStrategy,
    cpus: &'a Placement,
}

/// Ticks of each pilot that [`best_k`] runs.
const K_PILOT: u64 = 2_000;

/// The K (agents per process) for `n` agents with `args`' wait and placement, each candidate
/// measured on a pilot of [`K_PILOT`] ticks without baselines: in lockstep the lowest loop p50;
/// in real time the fewest late ticks, then the lowest p99. (At N = 256 two hosts of 128 have
/// the lower p50, 246 against 291 to 307 µs, but a tick then needs both CPUs, and it is late ten
/// times as often as with one host of 256: BENCHMARKS.md, "Real time at 1 kHz".)
fn best_k(args: &Args, n: usize) -> Result<usize> {
    let quiet = Args {
        no_baselines: true,
        ..args.clone()
    };
    let rank = |r: &Row| match args.mode {
        LoopMode::Lockstep => (0, r.loop_us.p50),
        LoopMode::Realtime => (r.late, r.loop_us.p99),
    };
    let mut best: Option<(usize, (u32, f64))> = None;
    let mut said = Vec::new();
    for k in k_candidates(n) {
        let at = Combination {
            n,
            k,
            wait: args.wait,
            cpus: &args.cpus,
        };
        let Some(row) = measure(&quiet, &at, K_PILOT.min(args.ticks))? else {
            bail!("interrupted");
        };
        if row.ticks == 0 {
            said.push(format!("K = {k}: no tick within the budget"));
            continue;
        }
        said.push(match args.mode {
            LoopMode::Lockstep => format!("K = {k}: p50 {:.1} µs", row.loop_us.p50),
            LoopMode::Realtime => {
                format!("K = {k}: {} late, p99 {:.1} µs", row.late, row.loop_us.p99)
            }
        });
        if best.is_none_or(|(_, b)| rank(&row) < b) {
            best = Some((k, rank(&row)));
        }
    }
    let (k, _) = best.ok_or_else(|| anyhow!("no K ran a tick: {}", said.join("; ")))?;
    eprintln!(
        "hmas bench: {n} agents, agents per process chosen by {K_PILOT}-tick pilots: K = {k} \
         ({})",
        said.join(", ")
    );
    Ok(k)
}

/// The K a pilot tries for `n` agents: 1, 2, 4, … below `n`, and `n`.
fn k_candidates(n: usize) -> Vec<usize> {
    let mut ks: Vec<usize> = std::iter::successors(Some(1), |k| Some(k * 2))
        .take_while(|&k| k < n)
        .collect();
    ks.push(n);
    ks
}

/// The sweep: N = 1, 4, 16, 64 × every wait strategy × four placements (a process per agent),
/// then N = 16, 64, 256 × K = 1, 4, 16, N/2 agents per process with `args`' wait and placement.
fn sweep(args: &Args, interrupt: &crate::interrupt::Interrupt) -> Result<Vec<Row>> {
    let waits: Vec<WaitStrategy> = WaitStrategy::NAMES
        .iter()
        .map(|w| w.parse().expect("the names parse"))
        .collect();
    let places = [
        Placement::List(vec![0]),
        Placement::Spread,
        Placement::Unpinned,
        Placement::Split,
    ];
    let mut plan: Vec<Combination> = Vec::new();
    for n in [1, 4, 16, 64] {
        for wait in &waits {
            for cpus in &places {
                plan.push(Combination {
                    n,
                    k: 1,
                    wait: *wait,
                    cpus,
                });
            }
        }
    }
    for n in [16, 64, 256] {
        let mut ks = vec![1, 4, 16, n / 2];
        ks.dedup();
        for k in ks {
            plan.push(Combination {
                n,
                k,
                wait: args.wait,
                cpus: &args.cpus,
            });
        }
    }
    let mut rows = Vec::new();
    for (j, at) in plan.iter().enumerate() {
        eprintln!(
            "hmas bench: [{}/{}] {} agents, {} a process, wait {}, cpus {}",
            j + 1,
            plan.len(),
            at.n,
            at.k,
            at.wait,
            at.cpus
        );
        match measure(args, at, args.ticks)? {
            Some(row) if interrupt.received().is_none() => rows.push(row),
            _ => {
                eprintln!("hmas bench: interrupted; writing what was measured");
                return Ok(rows);
            }
        }
    }
    Ok(rows)
}

/// One combination: the runtime, then (unless left out) its baselines. `None` when Ctrl-C
/// stopped it.
fn measure(args: &Args, at: &Combination, ticks: u64) -> Result<Option<Row>> {
    let (n, wait, cpus) = (at.n, at.wait, at.cpus);
    // The horizon's state is a tick too: ticks + WARMUP states in all, `ticks` measured.
    let (text, model) = hmas_bench::scenario::generate(n, ticks + hmas_runtime::stats::WARMUP - 1)?;
    let dir = std::env::temp_dir().join(format!("hmas-bench-{}", std::process::id()));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let file = dir.join(format!("bench-{n}.toml"));
    std::fs::write(&file, &text).with_context(|| format!("cannot write {}", file.display()))?;
    let config = Config {
        mode: args.mode,
        wait,
        coordinator_wait: args.coordinator_wait,
        cpus: cpus.clone(),
        agents_per_process: at.k,
        // Real time at 1 kHz whatever dt the scenario needed.
        speed: model.dt / PERIOD.as_secs_f64(),
        // The sweep oversubscribes the CPUs on purpose (64 spinning agents on 2): a process
        // may wait its turn far longer than the default bound, and that is what is measured.
        liveness: Some(Duration::from_secs(10)),
        quiet: true,
        time_limit: Some(args.budget),
        // --external: the last agent is a process from outside (started by beside_outside).
        external: args.external.map_or_else(Vec::new, |_| vec![n - 1]),
        ..Config::new(file.clone())
    };
    // The real-time floor first, on a quiet machine: as long as the run, within the budget.
    let stalls = if args.mode == LoopMode::Realtime && !args.no_baselines {
        let run_s = ticks as f64 * PERIOD.as_secs_f64();
        // The plant's default deadline: half the period.
        let deadline = PERIOD / 2;
        Some(StallFloor::measure(
            run_s.min(args.budget.as_secs_f64()),
            deadline,
        )?)
    } else {
        None
    };
    let outcome = match args.external {
        Some(language) => beside_outside(args, config.clone(), language)?,
        None => hmas_supervisor::execute(&config)?,
    };
    match &outcome.end {
        End::Signal(_) => return Ok(None),
        end if end.failed() => eprintln!("hmas: {end}"),
        _ => {}
    }
    let stats = outcome
        .stats
        .ok_or_else(|| anyhow!("the run of {n} agents gave no figures"))?;
    let baselines =
        if args.no_baselines || args.mode == LoopMode::Realtime || args.external.is_some() {
            None
        } else {
            Some(baselines(&config, n, ticks, args.budget, &stats)?)
        };
    let limited = outcome.end == End::TimeLimit;
    let mut row = row(&config, n, &stats, limited, baselines);
    row.stalls = stalls.map(|f| f.against(row.misses_per_100k));
    if let (Some(o), Some(language)) = (&mut row.outside, args.external) {
        o.language = Some(format!("{language:?}").to_lowercase());
    }
    Ok(Some(row))
}

/// Runs `config`, whose one agent from outside is a process in `language` that this starts
/// once the run exists and ends with the run: the run's outcome.
fn beside_outside(
    args: &Args,
    config: Config,
    language: Language,
) -> Result<hmas_supervisor::Outcome> {
    let Language::Python = language;
    let progress = std::sync::Arc::new(hmas_supervisor::Progress::default());
    let n = config.external[0] + 1;
    let config = Config {
        progress: Some(progress.clone()),
        ..config
    };
    std::thread::scope(|s| {
        let run = s.spawn(|| hmas_supervisor::execute(&config));
        let id = loop {
            if let Some(id) = progress.id() {
                break id.to_owned();
            }
            if run.is_finished() {
                break String::new();
            }
            std::thread::sleep(Duration::from_millis(5));
        };
        let mut agent = (!id.is_empty())
            .then(|| {
                Command::new(&args.python)
                    .args(["-m", "hmas_agent", "--run", &id, "--agent", &n.to_string()])
                    .arg("--base")
                    .arg(&config.base)
                    .spawn()
                    .with_context(|| {
                        format!(
                            "cannot start `{} -m hmas_agent` (--python: an interpreter with \
                             `pip install ./python`)",
                            args.python.display()
                        )
                    })
            })
            .transpose();
        let outcome = run.join().unwrap_or_else(|p| std::panic::resume_unwind(p));
        if let Ok(Some(child)) = &mut agent {
            let until = std::time::Instant::now() + Duration::from_secs(5);
            while child.try_wait().ok().flatten().is_none() && std::time::Instant::now() < until {
                std::thread::sleep(Duration::from_millis(10));
            }
            let _ = child.kill();
            let _ = child.wait();
        }
        agent?;
        outcome
    })
}

/// The row of one run of `config` with `n` agents: what `hmas bench` reports, and what
/// `hmas run --stats` prints.
pub fn row(
    config: &Config,
    n: usize,
    s: &LoopStats,
    cut_short: bool,
    baselines: Option<Baselines>,
) -> Row {
    Row {
        agents: n,
        agents_per_process: config.agents_per_process,
        ticks: s.measured,
        mode: config.mode.to_string(),
        wait: config.wait.to_string(),
        coordinator_wait: config.coordinator_wait().to_string(),
        cpus: config.cpus.to_string(),
        loop_us: s.loop_us,
        wake_us: s.wake_us,
        reply_us: s.reply_us,
        ticks_per_s: s.ticks as f64 / s.seconds,
        missed: s.missed,
        late: s.late,
        rejected: s.rejected,
        misses_per_100k: s.late as f64 * 1e5 / s.ticks.max(1) as f64,
        stalls: None,
        cut_short,
        baselines,
        outside: s.outside.map(|o| OutsideFigures {
            language: None,
            agents: config.external.iter().map(|i| i + 1).collect(),
            missed: o.missed,
            wake_us: o.wake_us,
            reply_us: o.reply_us,
            reply_over_own: o.reply_us.p50 / s.reply_us.p50,
        }),
    }
}

/// The baselines of the run of `config` (`n` agents, `ticks` measured) that gave `hmas`: the
/// floor, the same tasks over threads, the same processes over Unix sockets.
fn baselines(
    config: &Config,
    n: usize,
    ticks: u64,
    budget: Duration,
    hmas: &LoopStats,
) -> Result<Baselines> {
    let (wait, cpus) = (config.wait, &config.cpus);
    let hop = floor(wait, cpus, budget)?;
    let loaded = hmas_plumbing::load(&config.scenario)?;
    let owned = cpus.clone();
    let place = move |role: &str| owned.cpus_of_role(role);
    let settings = |ticks: u64| hmas_bench::Settings {
        ticks,
        wait,
        timeout: Duration::from_secs(10),
    };
    // A pilot of a few ticks sizes each baseline to the budget: a catastrophic combination
    // (busy-polling threads outnumbering the CPUs) is measured on fewer ticks. Otherwise it
    // runs the runtime's horizon: `ticks` measured after the warm-up.
    let sized = |f: &dyn Fn(u64) -> Result<hmas_bench::Baseline, hmas_bench::BenchError>| {
        let pilot = f(PILOT)?.stats;
        let per_tick = pilot.seconds / pilot.ticks.max(1) as f64;
        let fit = ((budget.as_secs_f64() / per_tick.max(1e-9)) as u64).saturating_sub(WARMUP);
        let k = ticks.min(fit).max(PILOT.min(ticks));
        let b = f(k + WARMUP - 1)?;
        Ok::<_, anyhow::Error>(LinkFigures::of(&b.stats))
    };
    let threads = sized(&|k| hmas_bench::threads(&loaded.model, &settings(k), &place))
        .context("the threads baseline")?;
    let uds = uds(config, n)?;
    let p50 = hmas.loop_us.p50;
    Ok(Baselines {
        over_hop: p50 / hop.p50,
        hop_target_met: p50 <= 1.5 * (n as f64 + 1.0) * hop.p50,
        hop_us: hop,
        over_threads: Some(p50 / threads.loop_us.p50),
        over_uds: Some(p50 / uds.loop_us.p50),
        threads: Some(threads),
        uds: Some(uds),
    })
}

/// The figures of the processes of `config` over Unix sockets (`hmas run --link uds`).
fn uds(config: &Config, n: usize) -> Result<LinkFigures> {
    // The hub takes one agent a connection: a process per agent.
    let outcome = hmas_supervisor::execute(&Config {
        link: Link::Uds,
        agents_per_process: 1,
        ..config.clone()
    })?;
    if outcome.end.failed() {
        bail!("the run of {n} agents over uds: {}", outcome.end);
    }
    let stats = outcome
        .stats
        .ok_or_else(|| anyhow!("the run of {n} agents over uds gave no figures"))?;
    Ok(LinkFigures::of(&stats))
}

/// One hop of this machine with this strategy and placement: half the round trip of a
/// two-process iceoryx2 ping-pong (ping on the plant's CPUs, pong on agent 0's).
fn floor(wait: WaitStrategy, cpus: &Placement, budget: Duration) -> Result<Percentiles> {
    // A pilot sizes the measurement to the budget (a busy-polling pair on one CPU takes
    // milliseconds a round trip).
    let pilot = ping_pong(wait, cpus, 200, 50)?;
    let per_round = pilot.p50 as f64 * 1e-9;
    let rounds = ((budget.as_secs_f64() / 2.0 / per_round.max(1e-9)) as usize).clamp(200, 20_000);
    let stats = ping_pong(wait, cpus, rounds, (rounds / 20).max(50))?;
    let us = |ns: u64| ns as f64 / 2e3;
    Ok(Percentiles {
        p50: us(stats.p50),
        p90: us(stats.p90),
        p99: us(stats.p99),
        p999: us(stats.p999),
        max: us(stats.max),
    })
}

/// One ping-pong of `rounds` round trips after `warmup`.
fn ping_pong(
    wait: WaitStrategy,
    cpus: &Placement,
    rounds: usize,
    warmup: usize,
) -> Result<pingpong::Stats> {
    let base = PathBuf::from(hmas_plumbing::DEFAULT_BASE);
    cleanup_stale(&base)?;
    let run = hmas_links::create_run(&base)?;
    let exe = std::env::current_exe().context("cannot locate the hmas binary")?;
    let mut pong = Command::new(exe)
        .args(["bench-pong", "--run", run.id(), "--wait", &wait.to_string()])
        .spawn()
        .context("cannot start the ping-pong partner")?;
    cpus.pin(pong.id(), "agent-0", 2)?;
    let settings = pingpong::Settings {
        rounds,
        warmup,
        wait,
        timeout: Duration::from_secs(10),
    };
    let stats = std::thread::scope(|s| {
        s.spawn(|| -> Result<pingpong::Stats> {
            cpus.pin(0, "plant", 0)?;
            Ok(pingpong::ping(&run, &settings)?)
        })
        .join()
        .map_err(|_| anyhow!("the ping thread panicked"))?
    });
    let _ = pong.wait();
    drop(run);
    stats
}

/// `hmas bench-pong --run ID --wait W`: the floor's second process.
pub fn pong(run_id: &str, wait: WaitStrategy) -> Result<ExitCode> {
    let run = Run::join(Path::new(hmas_plumbing::DEFAULT_BASE), run_id)?;
    let settings = pingpong::Settings {
        wait,
        timeout: Duration::from_secs(30),
        ..pingpong::Settings::default()
    };
    pingpong::pong(&run, &settings)?;
    Ok(ExitCode::SUCCESS)
}
