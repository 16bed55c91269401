//! `hmas`: the command line of hmas. Thin on purpose: it parses arguments, reads files and
//! prints; the model and recorder crates do the work.

mod check;
mod interrupt;
mod load;
mod plot;
mod progress;
mod recover;
mod replay;
mod sim;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// hmas runs the H∞ formation controller of Xue, Yao & Wang (2013) for hybrid multi-agent
/// systems: formations, switching, obstacle avoidance, the H∞ index — and records runs as
/// MCAP for Foxglove and scripts.
#[derive(Parser)]
#[command(name = "hmas", version)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Runs a scenario (or a ρ × δ sweep file) in one process and prints a summary.
    ///
    /// The summary holds the ticks run, the final time and positions, γ_T (the left side of
    /// (13)), the least clearance and separation, penetrations, φ̄ and every event with its
    /// tick and outcome. A sweep file (`[sweep] base = …, rho = […], delta = […]`) runs every
    /// grid point on all cores and prints the γ_T table. With `--out`, the run is recorded as
    /// MCAP (SPEC §7); Ctrl-C or SIGTERM stops the run and still finishes the file.
    Sim {
        /// The scenario or sweep file (TOML).
        scenario: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
        /// Record the run to this MCAP file (for a sweep: a directory, one file per point
        /// plus `sweep.json`).
        #[arg(long, value_name = "FILE")]
        out: Option<PathBuf>,
        /// Record state and scene only every K-th tick (metrics and events: every tick).
        #[arg(long, value_name = "K", default_value_t = 1, value_parser = clap::value_parser!(u64).range(1..))]
        record_every: u64,
    },
    /// Validates a scenario and reports constraint (5), the dt bound, LMI (14) and γ*.
    ///
    /// φ̄ and γ_T for the LMI and the certificate are measured on a full simulated run.
    Check {
        /// The scenario file (TOML).
        scenario: PathBuf,
    },
    /// Rebuilds a valid, indexed recording from a truncated or damaged one.
    Recover {
        /// The broken recording.
        broken: PathBuf,
        /// Where to write the repaired recording.
        #[arg(short, long, value_name = "FIXED")]
        output: PathBuf,
    },
    /// Reads a recording: info, plots, bit-for-bit verification, CSV export.
    Replay {
        #[command(subcommand)]
        what: replay::Replay,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim {
            scenario,
            json,
            out,
            record_every,
        } => sim::run(&scenario, json, out.as_deref(), record_every),
        Command::Check { scenario } => check::run(&scenario).map(|()| ExitCode::SUCCESS),
        Command::Recover { broken, output } => {
            recover::run(&broken, &output).map(|()| ExitCode::SUCCESS)
        }
        Command::Replay { what } => replay::run(what),
    };
    result.unwrap_or_else(|e| {
        eprintln!("hmas: error: {e:#}");
        ExitCode::FAILURE
    })
}
