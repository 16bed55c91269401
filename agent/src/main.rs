//! `hmas-agent`: one agent of a run, started by `hmas run` (see the crate documentation).

use clap::Parser;
use hmas_bus::process;
use hmas_links::Common;
use std::process::ExitCode;

/// One agent of an hmas run: reads State(k), publishes its Control(k). Started by `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-agent", version)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Which agent this process is (0-based, scenario order).
    #[arg(long)]
    index: usize,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let name = format!("hmas-agent[{}]", args.index);
    let result = process::load(&args.common.scenario)
        .map_err(|e| e.to_string())
        .and_then(|l| {
            hmas_agent::run(&args.common, args.index, &l, &mut |_| {}).map_err(|e| e.to_string())
        });
    process::exit(&name, result)
}
