//! `hmas-plant`: the plant of a run, started by `hmas run`.

use clap::Parser;
use core::time::Duration;
use hmas_plumbing::Exit;
use hmas_runtime::plant::{End, Pacing};
use std::process::ExitCode;

/// The plant of an hmas run: owns the state, paces the ticks, integrates. Started by
/// `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-plant", version)]
struct Args {
    #[command(flatten)]
    run: hmas_links::Args,
    /// Start once this many processes read `state` (the N agents, the coordinator, and the
    /// recorder if there is one).
    #[arg(long)]
    readers: usize,
    /// Real time: simulated seconds per wall-clock second (1 = real time; the period of a
    /// tick is dt / speed).
    #[arg(long, default_value_t = 1.0, value_parser = positive)]
    speed: f64,
    /// Real time: how long after a state its controls may come, in µs (default: half the
    /// period).
    #[arg(long)]
    deadline_us: Option<u64>,
}

/// A `--speed` that is no positive, finite number: the text given.
#[derive(Debug)]
struct NotPositive(String);

impl core::fmt::Display for NotPositive {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "`{}`: must be a positive number", self.0)
    }
}

impl std::error::Error for NotPositive {}

/// A positive, finite number.
fn positive(s: &str) -> Result<f64, NotPositive> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 => Ok(v),
        _ => Err(NotPositive(s.to_owned())),
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    hmas_plumbing::process::main("hmas-plant", &args.run.common.scenario, |l| {
        let period = Duration::from_secs_f64(l.model.dt / args.speed);
        let pacing = Pacing {
            mode: args.run.common.mode,
            period,
            deadline: args.deadline_us.map_or(period / 2, Duration::from_micros),
        };
        let end = hmas_plant::run(&args.run, l, args.readers, pacing, &mut |_| {})?;
        Ok::<_, hmas_runtime::LinkError>(match end {
            End::Horizon => Exit::Done,
            End::Diverged(k) => Exit::Diverged(format!(
                "the state would leave the finite numbers at tick {k} (t = {} s); the run \
                 stopped at tick {}",
                k as f64 * l.model.dt,
                k - 1
            )),
        })
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_arguments_are_well_formed() {
        <super::Args as clap::CommandFactory>::command().debug_assert();
    }
}
