//! `hmas sim`: one scenario in one process, or a ρ × δ sweep over both cores; either can be
//! recorded as MCAP.

use crate::interrupt::Interrupt;
use crate::load::{self, Input};
use crate::progress::Progress;
use anyhow::{anyhow, Context, Result};
use hmas_format::{Background, RecordOptions, Recorder};
use hmas_model::sim::Summary;
use hmas_model::{Model, Simulation};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Runs `hmas sim FILE [--json] [--out OUT] [--record-every K] [--compression HOW]`.
pub fn run(
    path: &Path,
    json: bool,
    out: Option<&Path>,
    record_every: u64,
    compression: hmas_format::Compression,
) -> Result<ExitCode> {
    let opts = RecordOptions {
        record_every,
        compression,
        ..RecordOptions::default()
    };
    match load::input(path)? {
        Input::Scenario(model, text) => {
            for w in model.warnings() {
                eprintln!("hmas: warning: {w}");
            }
            let (summary, code) = match out {
                Some(out) => record(&model, &text, out, opts)?,
                None => (simulate(&model, true), ExitCode::SUCCESS),
            };
            if json {
                println!(
                    "{}",
                    serde_json::to_string_pretty(&summary_json(&summary)?)?
                );
            } else {
                print_summary(&summary, model.dim);
            }
            if let Some(k) = summary.diverged_at {
                anyhow::bail!(
                    "{}: the state would leave the finite numbers at tick {k} (t = {} s); the run \
                     stopped at tick {}: the scenario diverges (an unstable path `A` over a long \
                     `duration`?)",
                    path.display(),
                    model.time(k),
                    summary.ticks
                );
            }
            Ok(code)
        }
        Input::Sweep {
            base,
            text,
            rho,
            delta,
        } => {
            let table = sweep(&base, &text, &rho, &delta, out, &opts)?;
            if json {
                println!("{}", serde_json::to_string_pretty(&table_json(&table))?);
            } else {
                print_table(&base.name, &rho, &delta, &table);
            }
            if let Some(dir) = out {
                let file = dir.join("sweep.json");
                std::fs::write(&file, serde_json::to_string_pretty(&table_json(&table))?)
                    .with_context(|| format!("cannot write {}", file.display()))?;
            }
            Ok(ExitCode::SUCCESS)
        }
    }
}

/// Simulates `model` to its horizon, with a progress bar when `show_progress`.
pub fn simulate(model: &Model, show_progress: bool) -> Summary {
    let progress = show_progress.then(|| Progress::new(model.ticks, &model.name));
    let summary = Simulation::new(model).run(|tick| {
        if let Some(p) = &progress {
            if tick.k % 4096 == 0 {
                p.set(tick.k);
            }
        }
    });
    if let Some(p) = progress {
        p.finish();
    }
    summary
}

/// Ticks that may wait for the writer thread before the run waits for it.
const QUEUE: usize = 4096;

/// Simulates and records `model` (scenario text `text`) into `out`. SIGINT or SIGTERM stops
/// the run after the current tick; the file is finished either way.
fn record(
    model: &Model,
    text: &str,
    out: &Path,
    opts: RecordOptions,
) -> Result<(Summary, ExitCode)> {
    let interrupt = Interrupt::listen()?;
    let mut rec = Background::spawn(Recorder::create(out, model, text, opts)?, QUEUE);
    let progress = Progress::new(model.ticks, &model.name);
    let mut sim = Simulation::new(model);
    let mut failed = None;
    while failed.is_none() && interrupt.received().is_none() {
        let last = sim.done();
        sim.advance(&mut |tick| {
            if let Err(e) = rec.tick(tick) {
                failed = Some(e);
            }
            if tick.k % 4096 == 0 {
                progress.set(tick.k);
            }
        });
        if last {
            break;
        }
    }
    progress.finish();
    if let Some(e) = failed {
        // The tick's error is the writer's own (a full disk: what is written, what `hmas
        // recover` keeps); finishing after it only says the writer is gone.
        let _ = rec.finish();
        return Err(anyhow!(e).context("the recording failed"));
    }
    let written = rec.finish()?;
    let summary = sim.summary();
    let code = match interrupt.received() {
        Some(sig) => {
            let (name, code) = Interrupt::describe(sig);
            eprintln!(
                "hmas: {name}: stopped at tick {} of {}; {} is finished ({} messages, {} bytes)",
                summary.ticks,
                model.ticks,
                out.display(),
                written.messages,
                written.bytes
            );
            code
        }
        None => {
            eprintln!(
                "hmas: wrote {} ({} messages, {} bytes)",
                out.display(),
                written.messages,
                written.bytes
            );
            ExitCode::SUCCESS
        }
    };
    Ok((summary, code))
}

/// One grid point's result.
struct Point {
    rho: f64,
    delta: f64,
    summary: Summary,
    file: Option<PathBuf>,
}

/// Every (ρ, δ) point of the grid, simulated on all available cores, in grid order; with
/// `out`, each point is recorded as `OUT/<name>-rho<ρ>-delta<δ>.mcap`.
fn sweep(
    base: &Model,
    text: &str,
    rho: &[f64],
    delta: &[f64],
    out: Option<&Path>,
    opts: &RecordOptions,
) -> Result<Vec<Point>> {
    if let Some(dir) = out {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create the directory {}", dir.display()))?;
    }
    let grid: Vec<(f64, f64)> = rho
        .iter()
        .flat_map(|&r| delta.iter().map(move |&d| (r, d)))
        .collect();
    let results: Mutex<Vec<Option<Result<Point>>>> =
        Mutex::new((0..grid.len()).map(|_| None).collect());
    let next = AtomicUsize::new(0);
    let progress = Progress::new(grid.len() as u64, "sweep");
    let workers = std::thread::available_parallelism()
        .map_or(2, |n| n.get())
        .min(grid.len());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(&(r, d)) = grid.get(k) else { break };
                let point = sweep_point(base, text, r, d, out, opts);
                let mut all = results.lock().unwrap_or_else(|e| e.into_inner());
                all[k] = Some(point);
                progress.set(all.iter().filter(|p| p.is_some()).count() as u64);
            });
        }
    });
    progress.finish();
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    results
        .into_iter()
        .map(|p| p.unwrap_or_else(|| Err(anyhow!("a sweep point did not run"))))
        .collect()
}

fn sweep_point(
    base: &Model,
    text: &str,
    rho: f64,
    delta: f64,
    out: Option<&Path>,
    opts: &RecordOptions,
) -> Result<Point> {
    let Some(dir) = out else {
        let summary = simulate(&base.with_avoidance(rho, delta)?, false);
        return Ok(Point {
            rho,
            delta,
            summary,
            file: None,
        });
    };
    let point_text = load::with_avoidance(text, rho, delta)?;
    let model = Model::load(
        &point_text,
        &format!("{} (ρ = {rho}, δ = {delta})", base.name),
    )?;
    let file = dir.join(format!("{}-rho{rho}-delta{delta}.mcap", base.name));
    let mut rec = Recorder::create(&file, &model, &point_text, opts.clone())?;
    let mut failed = None;
    let summary = Simulation::new(&model).run(|tick| {
        if failed.is_none() {
            failed = rec.tick(tick).err();
        }
    });
    if let Some(e) = failed {
        return Err(anyhow!(e));
    }
    rec.finish()?;
    Ok(Point {
        rho,
        delta,
        summary,
        file: Some(file),
    })
}

/// `hmas sim --json`: the summary, with `gamma_infinite` beside `gamma` (README, "Using hmas").
fn summary_json(s: &Summary) -> Result<serde_json::Value> {
    let mut v = serde_json::to_value(s)?;
    if let Some(o) = v.as_object_mut() {
        o.insert("gamma_infinite".into(), gamma_infinite(s.gamma).into());
    }
    Ok(v)
}

/// Whether γ_T is ∞ — no finite γ satisfies (13) — which JSON writes as `null` as it writes a
/// figure that is undefined; the flag tells the two apart.
fn gamma_infinite(gamma: f64) -> bool {
    gamma == f64::INFINITY
}

fn table_json(table: &[Point]) -> serde_json::Value {
    let points: Vec<_> = table
        .iter()
        .map(|p| {
            let g = p.summary.gamma;
            serde_json::json!({"rho": p.rho, "delta": p.delta, "gamma": g,
                "gamma_infinite": gamma_infinite(g), "file": p.file})
        })
        .collect();
    serde_json::Value::Array(points)
}

fn print_table(name: &str, rho: &[f64], delta: &[f64], table: &[Point]) {
    println!("γ_T of {name} over ρ (rows) × δ (columns)");
    print!("{:>10}", "ρ \\ δ");
    for d in delta {
        print!(" {d:>10}");
    }
    println!();
    for (r, row) in rho.iter().zip(table.chunks(delta.len())) {
        print!("{r:>10}");
        for p in row {
            print!(" {:>10.5}", p.summary.gamma);
        }
        println!();
    }
}

fn print_summary(s: &Summary, dim: usize) {
    println!(
        "scenario {}: {} ticks, t_end = {:.3} s",
        s.name, s.ticks, s.t_end
    );
    println!("final positions:");
    for (i, p) in s.final_positions.iter().enumerate() {
        let coords: Vec<String> = p.iter().take(dim).map(|c| format!("{c:.6}")).collect();
        println!("  agent {}: ({})", i + 1, coords.join(", "));
    }
    println!("gamma_T        = {:.6}", s.gamma);
    println!("min clearance  = {:.6}", s.min_clearance);
    println!("min separation = {:.6}", s.min_separation);
    println!("penetrations   = {}", s.penetrations);
    println!("phi_bar        = {:.6e}", s.phi_bar);
    if s.events.is_empty() {
        println!("events: none");
    } else {
        println!("events:");
        for e in &s.events {
            let to = if e.to.is_empty() {
                "-".to_string()
            } else {
                e.to.clone()
            };
            println!(
                "  tick {:>8}  t = {:>9.3}  {:<12} {} -> {}  {:?} ({:?}): {}",
                e.tick, e.t, e.event, e.from, to, e.outcome, e.cause, e.reason
            );
        }
    }
}
