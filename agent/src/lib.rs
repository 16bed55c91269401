//! hmas-agent — an agent host process: one or more agents of a run ([`hmas_runtime::agent`]: on
//! State(k) the simulator's own `agent_control` for each, then their Control(k)) over the run's
//! link ([`hmas_links::Args::over`]), beating to the run's supervisor every tick. A host of
//! several agents reads each state once and wakes the plant once a tick (`hmas run
//! --agents-per-process K`).

pub mod outside;

use core::fmt;
use core::str::FromStr;
use hmas_links::Args;
use hmas_plumbing::{liveness, Loaded};
use hmas_runtime::agent::{AgentError, AgentTask, RangeError};
use hmas_runtime::ports::{ProcessLink, Role};
use hmas_runtime::{LinkError, LoopMode};
use std::ops::Range;

/// The agents a host runs, on the command line `I` (one) or `I-J` (I to J, both included).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Agents(pub Range<usize>);

impl FromStr for Agents {
    type Err = RangeError;

    fn from_str(s: &str) -> Result<Self, RangeError> {
        hmas_runtime::agent::parse_range(s).map(Agents)
    }
}

impl fmt::Display for Agents {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&hmas_runtime::agent::range_text(&self.0))
    }
}

/// The host process: joins the run, opens its ports, announces itself, then answers every
/// state until the horizon or a stop; `on_tick` sees each tick answered (tests count there).
pub fn run(
    args: &Args,
    agents: &Agents,
    loaded: &Loaded,
    on_tick: &mut dyn FnMut(u64),
) -> Result<(), AgentError> {
    let tasks = agents
        .0
        .clone()
        .map(|i| AgentTask::new(&loaded.model, i, loaded.hash))
        .collect::<Result<Vec<_>, _>>()?;
    let run = args
        .common
        .start(&hmas_runtime::agent::host_name(&agents.0))
        .map_err(LinkError::from)?;
    let host = Host {
        agents: agents.0.clone(),
        tasks: &tasks,
        newest: args.common.mode == LoopMode::Realtime,
        on_tick,
    };
    args.over(&run, loaded.model.agents(), loaded.hash, host)
}

/// The host's role: its ports, and its loop on them.
struct Host<'a> {
    agents: Range<usize>,
    tasks: &'a [AgentTask<'a>],
    /// Real time: answer the newest state.
    newest: bool,
    on_tick: &'a mut dyn FnMut(u64),
}

impl Role for Host<'_> {
    type Out = Result<(), AgentError>;

    fn over<L: ProcessLink>(self, link: L) -> Self::Out {
        let mut ports = link.agents(self.agents)?;
        let on_tick = self.on_tick;
        let out = hmas_runtime::agent::run(&mut ports, self.tasks, self.newest, &mut |k| {
            on_tick(k);
            liveness::progress(k);
        });
        // Done before the ports close: that may wait on a busy machine.
        liveness::done();
        out
    }
}

#[cfg(test)]
mod tests {
    use super::{Agents, RangeError};

    #[test]
    fn one_agent_or_a_range_of_them() {
        assert_eq!("3".parse(), Ok(Agents(3..4)));
        assert_eq!("0-3".parse(), Ok(Agents(0..4)));
        assert_eq!(Agents(0..4).to_string(), "0-3");
        assert_eq!(Agents(5..6).to_string(), "5");
        let e = "3-1".parse::<Agents>().unwrap_err();
        assert_eq!(
            e,
            RangeError::Backwards {
                range: "3-1".into()
            }
        );
        assert!(e.to_string().contains("ends before"), "{e}");
        let e = "x".parse::<Agents>().unwrap_err().to_string();
        assert!(e.contains("`x`"), "{e}");
    }
}
