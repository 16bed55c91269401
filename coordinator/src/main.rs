//! `hmas-coordinator`: the hybrid automaton of a run, started by `hmas run`.

use clap::Parser;
use std::process::ExitCode;

/// The hybrid automaton of an hmas run: State(k) in, Mode(k + 1) and events out, and the
/// answers to `hmas event`. Started by `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-coordinator", version)]
struct Args {
    #[command(flatten)]
    run: hmas_links::Args,
}

fn main() -> ExitCode {
    let args = Args::parse();
    hmas_plumbing::process::main("hmas-coordinator", &args.run.common.scenario, |loaded| {
        hmas_coordinator::run(&args.run, loaded, &mut |_| {})
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_arguments_are_well_formed() {
        <super::Args as clap::CommandFactory>::command().debug_assert();
    }
}
