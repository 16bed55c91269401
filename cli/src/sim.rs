//! `hmas sim`: one scenario in one process, or a ρ × δ sweep over both cores.

use crate::load::{self, Input};
use crate::progress::Progress;
use anyhow::Result;
use hmas_model::sim::Summary;
use hmas_model::{Model, Simulation};
use std::path::Path;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Mutex;

/// Runs `hmas sim FILE [--json]`.
pub fn run(path: &Path, json: bool) -> Result<()> {
    match load::input(path)? {
        Input::Scenario(model) => {
            for w in model.warnings() {
                eprintln!("hmas: warning: {w}");
            }
            let summary = simulate(&model, true);
            if json {
                println!("{}", serde_json::to_string_pretty(&summary)?);
            } else {
                print_summary(&summary, model.dim);
            }
        }
        Input::Sweep { base, rho, delta } => {
            let table = sweep(&base, &rho, &delta)?;
            if json {
                let points: Vec<_> = table
                    .iter()
                    .map(|(r, d, s)| serde_json::json!({"rho": r, "delta": d, "gamma": s.gamma}))
                    .collect();
                println!("{}", serde_json::to_string_pretty(&points)?);
            } else {
                print_table(&base.name, &rho, &delta, &table);
            }
        }
    }
    Ok(())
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

/// Every (ρ, δ) point of the grid, simulated on all available cores, in grid order.
fn sweep(base: &Model, rho: &[f64], delta: &[f64]) -> Result<Vec<(f64, f64, Summary)>> {
    let grid: Vec<(f64, f64)> = rho.iter().flat_map(|&r| delta.iter().map(move |&d| (r, d))).collect();
    let models = grid.iter().map(|&(r, d)| base.with_avoidance(r, d)).collect::<Result<Vec<_>, _>>()?;
    let results: Mutex<Vec<Option<Summary>>> = Mutex::new(vec![None; grid.len()]);
    let next = AtomicUsize::new(0);
    let progress = Progress::new(grid.len() as u64, "sweep");
    let workers = std::thread::available_parallelism().map_or(2, |n| n.get()).min(grid.len());
    std::thread::scope(|s| {
        for _ in 0..workers {
            s.spawn(|| loop {
                let k = next.fetch_add(1, Ordering::Relaxed);
                let Some(model) = models.get(k) else { break };
                let summary = simulate(model, false);
                let mut all = results.lock().unwrap_or_else(|e| e.into_inner());
                all[k] = Some(summary);
                progress.set(all.iter().filter(|r| r.is_some()).count() as u64);
            });
        }
    });
    progress.finish();
    let results = results.into_inner().unwrap_or_else(|e| e.into_inner());
    Ok(grid.into_iter().zip(results).filter_map(|((r, d), s)| s.map(|s| (r, d, s))).collect())
}

fn print_table(name: &str, rho: &[f64], delta: &[f64], table: &[(f64, f64, Summary)]) {
    println!("γ_T of {name} over ρ (rows) × δ (columns)");
    print!("{:>10}", "ρ \\ δ");
    for d in delta {
        print!(" {d:>10}");
    }
    println!();
    for (r, row) in rho.iter().zip(table.chunks(delta.len())) {
        print!("{r:>10}");
        for (_, _, s) in row {
            print!(" {:>10.5}", s.gamma);
        }
        println!();
    }
}

fn print_summary(s: &Summary, dim: usize) {
    println!("scenario {}: {} ticks, t_end = {:.3} s", s.name, s.ticks, s.t_end);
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
            let to = if e.to.is_empty() { "-".to_string() } else { e.to.clone() };
            println!(
                "  tick {:>8}  t = {:>9.3}  {:<12} {} -> {}  {:?} ({:?}): {}",
                e.tick, e.t, e.event, e.from, to, e.outcome, e.cause, e.reason
            );
        }
    }
}
