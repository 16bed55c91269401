//! `hmas-agent`: one agent of a run, started by `hmas run` (see the crate documentation).

use clap::Parser;
use hmas_bus::process;
use hmas_links::Common;
use std::process::ExitCode;

/// One or more agents of an hmas run: reads State(k), publishes their Control(k). Started by
/// `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-agent", version)]
struct Args {
    #[command(flatten)]
    common: Common,
    /// Which agents this process hosts (0-based, scenario order): `3`, or `0-3` for agents 0 to
    /// 3 in one process.
    #[arg(long, value_name = "I|I-J")]
    index: hmas_agent::Agents,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let name = format!("hmas-agent[{}]", args.index);
    let result = process::load(&args.common.scenario)
        .map_err(|e| e.to_string())
        .and_then(|l| {
            hmas_agent::run(&args.common, &args.index, &l, &mut |_| {}).map_err(|e| e.to_string())
        });
    process::exit(&name, result)
}
