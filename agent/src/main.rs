//! `hmas-agent`: one agent of a run, started by `hmas run` (see the crate documentation).

use clap::Parser;
use std::process::ExitCode;

/// One or more agents of an hmas run: reads State(k), publishes their Control(k). Started by
/// `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-agent", version)]
struct Args {
    #[command(flatten)]
    run: hmas_links::Args,
    /// Which agents this process hosts (0-based, scenario order): `3`, or `0-3` for agents 0 to
    /// 3 in one process.
    #[arg(long, value_name = "I|I-J")]
    index: hmas_agent::Agents,
}

fn main() -> ExitCode {
    let args = Args::parse();
    let name = format!("hmas-agent[{}]", args.index);
    hmas_plumbing::process::main(&name, &args.run.common.scenario, |loaded| {
        hmas_agent::run(&args.run, &args.index, loaded, &mut |_| {})
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_arguments_are_well_formed() {
        <super::Args as clap::CommandFactory>::command().debug_assert();
    }
}
