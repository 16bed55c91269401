//! `hmas-plant`: the plant of a run, started by `hmas run`.

use clap::Parser;
use core::time::Duration;
use hmas_bus::process::{self, EXIT_DIVERGED};
use hmas_links::Common;
use hmas_runtime::plant::{End, Pacing};
use std::process::ExitCode;

/// The plant of an hmas run: owns the state, paces the ticks, integrates. Started by
/// `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-plant", version)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Start once this many processes read `state` (the N agents, the coordinator, and the
    /// recorder if there is one).
    #[arg(long)]
    readers: usize,
    /// Real time: simulated seconds per wall-clock second (1 = real time; the period of a
    /// tick is dt / speed).
    #[arg(long, default_value_t = 1.0)]
    speed: f64,
    /// Real time: how long after a state its controls may come, in µs (default: half the
    /// period).
    #[arg(long)]
    deadline_us: Option<u64>,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = process::load(&args.common.scenario)
        .map_err(|e| e.to_string())
        .and_then(|l| {
            if !(args.speed.is_finite() && args.speed > 0.0) {
                return Err(format!("--speed {}: must be a positive number", args.speed));
            }
            let period = Duration::from_secs_f64(l.model.dt / args.speed);
            let pacing = Pacing {
                mode: args.common.mode,
                period,
                deadline: args.deadline_us.map_or(period / 2, Duration::from_micros),
            };
            hmas_plant::run(&args.common, &l, args.readers, pacing, &mut |_| {})
                .map(|end| (end, l.model.dt))
                .map_err(|e| e.to_string())
        });
    match result {
        Ok((End::Diverged(k), dt)) => {
            eprintln!(
                "hmas-plant: the state would leave the finite numbers at tick {k} (t = {} s); the \
                 run stopped at tick {}",
                k as f64 * dt,
                k - 1
            );
            ExitCode::from(EXIT_DIVERGED)
        }
        Ok((End::Horizon, _)) => ExitCode::SUCCESS,
        Err(e) => process::exit("hmas-plant", Err(e)),
    }
}
