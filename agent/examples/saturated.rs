//! A law of your own as agent I of a run, in Rust: the paper's formation law, with the
//! agent's whole velocity command (`coupling + u + c_i w`, what the plant holds over a tick)
//! saturated at a top speed, as a vehicle with a speed limit would follow it.
//!
//!     hmas run scenarios/paper-fig3.toml --external agent:2 --out run.mcap &
//!     cargo run -p hmas-agent --example saturated -- --run <ID> --agent 2 --max-speed 1.5
//!
//! docs/protocol.md is what it follows; `hmas_agent::outside` does the joining.

use clap::Parser;
use hmas_agent::outside::{Agent, Identity, Options};
use hmas_model::sim::{agent_control, AgentControl};
use hmas_model::Vec3;
use hmas_runtime::msg::StateHeader;
use std::process::ExitCode;

/// Agent I of an hmas run, following the paper's law with its speed limited.
#[derive(Parser)]
struct Args {
    /// The run id `hmas run` printed.
    #[arg(long)]
    run: String,
    /// The agent, numbered from 1 (`hmas run --external agent:I`).
    #[arg(long)]
    agent: usize,
    /// The directory the run roots live under (`hmas run --base`).
    #[arg(long, default_value = hmas_plumbing::DEFAULT_BASE)]
    base: std::path::PathBuf,
    /// The top speed, in scenario units per second.
    #[arg(long, default_value_t = 1.5)]
    max_speed: f64,
}

/// The paper's control `c`, unchanged while its command `coupling + u + c w` is at most `max`
/// long; above, the command scaled down to `max`, all of it in `u`.
fn saturated(c: AgentControl, gain: f64, max: f64) -> AgentControl {
    let v: Vec3 = c.coupling + c.u + c.w * gain;
    let speed = v.norm();
    if speed <= max {
        return c;
    }
    AgentControl {
        coupling: Vec3::zeros(),
        u: v * (max / speed),
        w: Vec3::zeros(),
        phi_min: c.phi_min,
    }
}

fn main() -> ExitCode {
    let args = Args::parse();
    let identity = Identity::new("saturated (Rust example)", env!("CARGO_PKG_VERSION"));
    let options = Options {
        base: args.base.clone(),
        ..Options::new(&args.run, args.agent, identity)
    };
    let joined = Agent::join(&options).and_then(|agent| {
        let (model, i) = (agent.model().clone(), agent.index());
        let gain = model.c[i];
        agent.run(move |h: &StateHeader, x: &[Vec3]| {
            let (q, j) = (h.formation as usize, h.coupling as usize);
            saturated(agent_control(&model, i, x, h.t, q, j), gain, args.max_speed)
        })
    });
    match joined {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("saturated: agent {}: {e}", args.agent);
            ExitCode::FAILURE
        }
    }
}
