//! `hmas`: the command line of hmas. Thin on purpose: it parses arguments, reads files and
//! prints; the model crate does the work.

mod check;
mod load;
mod progress;
mod sim;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

/// hmas runs the H∞ formation controller of Xue, Yao & Wang (2013) for hybrid multi-agent
/// systems: formations, switching, obstacle avoidance, the H∞ index.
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
    /// grid point on all cores and prints the γ_T table.
    Sim {
        /// The scenario or sweep file (TOML).
        scenario: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Validates a scenario and reports constraint (5), the dt bound, LMI (14) and γ*.
    ///
    /// φ̄ and γ_T for the LMI and the certificate are measured on a full simulated run.
    Check {
        /// The scenario file (TOML).
        scenario: PathBuf,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sim { scenario, json } => sim::run(&scenario, json),
        Command::Check { scenario } => check::run(&scenario),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("hmas: error: {e:#}");
            ExitCode::FAILURE
        }
    }
}
