//! `hmas-bridge`: joins a host's part of a run to the other hosts over zenoh, started by
//! `hmas run --machines FILE --host NAME` (see the crate documentation).

use clap::Parser;
use core::fmt;
use hmas_agent::Agents;
use hmas_bridge::{Main, Remote, Side, Zenoh};
use hmas_runtime::agent::RangeError;
use std::process::ExitCode;

/// The bridge of one host of an hmas run spanning hosts: hands the plant's states to the
/// agents of the other hosts and their controls back, over zenoh. Started by `hmas run`.
#[derive(Parser, Debug)]
#[command(name = "hmas-bridge", version)]
struct Args {
    #[command(flatten)]
    run: hmas_links::Args,
    /// This host's name in the launch file.
    #[arg(long)]
    host: String,
    /// The run's key on zenoh, the same on every host.
    #[arg(long)]
    key: String,
    /// The first host: each other host and its agents, `NAME=I-J` (repeat the flag).
    #[arg(long, value_name = "NAME=I-J", conflicts_with = "local", required_unless_present = "local", value_parser = remote)]
    remote: Vec<(String, Agents)>,
    /// Another host: its own agents.
    #[arg(long, value_name = "I|I-J")]
    local: Option<Agents>,
    /// Another host: how many agent processes it runs.
    #[arg(long, default_value_t = 1)]
    processes: usize,
    /// The first host: hold for a host that leaves the run until its bridge is back, rather
    /// than stop the run (`hmas run --on-fault agent=hold`).
    #[arg(long, conflicts_with = "local")]
    hold: bool,
}

/// A `--remote` that is not `NAME=I-J`.
#[derive(Debug)]
enum BadRemote {
    /// No `=`: the text given.
    NoName(String),
    /// The agents are no range.
    Agents(RangeError),
}

impl fmt::Display for BadRemote {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::NoName(s) => write!(f, "`{s}`: expected NAME=I-J (a host and its agents)"),
            Self::Agents(e) => e.fmt(f),
        }
    }
}

impl std::error::Error for BadRemote {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            Self::NoName(_) => None,
            // Said as its own (transparent): its source is the range's.
            Self::Agents(e) => e.source(),
        }
    }
}

/// `--remote NAME=I-J`.
fn remote(s: &str) -> Result<(String, Agents), BadRemote> {
    let (name, agents) = (s.split_once('=')).ok_or_else(|| BadRemote::NoName(s.to_owned()))?;
    let agents = agents.parse().map_err(BadRemote::Agents)?;
    Ok((name.to_owned(), agents))
}

fn main() -> ExitCode {
    let args = Args::parse();
    let zenoh = Zenoh {
        key: args.key.clone(),
        host: args.host.clone(),
        endpoints: args.run.link.endpoints(),
    };
    let side = match &args.local {
        Some(local) => Side::Remote(Remote {
            zenoh,
            local: local.0.clone(),
            processes: args.processes,
        }),
        None => Side::Main(Main {
            zenoh,
            hosts: (args.remote.iter())
                .map(|(h, a)| (h.clone(), a.0.clone()))
                .collect(),
            hold: args.hold,
        }),
    };
    let name = format!("hmas-bridge[{}]", args.host);
    hmas_plumbing::process::main(&name, &args.run.common.scenario, |l| {
        hmas_bridge::run(&args.run, side, l)
    })
}

#[cfg(test)]
mod tests {
    #[test]
    fn the_arguments_are_well_formed() {
        <super::Args as clap::CommandFactory>::command().debug_assert();
    }
}
