//! `hmas-coordinator`: the hybrid automaton of a run, started by `hmas run`.

use clap::Parser;
use hmas_bus::process;
use hmas_links::Common;
use std::process::ExitCode;

/// The hybrid automaton of an hmas run: State(k) in, Mode(k + 1) and events out, and the
/// answers to `hmas event`. Started by `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-coordinator", version)]
struct Args {
    #[command(flatten)]
    common: Common,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let result = process::load(&args.common.scenario)
        .map_err(|e| e.to_string())
        .and_then(|l| {
            hmas_coordinator::run(&args.common, &l, &mut |_| {}).map_err(|e| e.to_string())
        });
    process::exit("hmas-coordinator", result)
}
