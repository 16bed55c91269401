//! A lockstep run over Unix sockets with every role but the plant a process of its own: the
//! example listens, starts itself once as the coordinator and once per agent (`--role`), runs
//! the plant, and checks the final state against `Simulation`, bit for bit.
//!
//! ```text
//! cargo run -p hmas-uds --example processes -- scenarios/paper-fig8.toml
//! ```

use hmas_model::{Model, Simulation};
use hmas_runtime::agent::AgentTask;
use hmas_runtime::coordinator::CoordinatorTask;
use hmas_runtime::plant::{Pacing, PlantTask};
use hmas_runtime::wait::{WaitStrategy, Waiting};
use hmas_uds::{AgentLink, CoordinatorLink, Hub};
use std::error::Error;
use std::path::{Path, PathBuf};
use std::process::{Child, Command};
use std::time::{Duration, Instant};

/// Every wait's bound.
const TIMEOUT: Duration = Duration::from_secs(10);

fn main() -> Result<(), Box<dyn Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (scenario, role) = match args.as_slice() {
        [scenario] => (scenario, None),
        [scenario, flag, socket, role @ ..] if flag == "--socket" => {
            (scenario, Some((PathBuf::from(socket), role)))
        }
        _ => return Err("usage: processes <scenario.toml>".into()),
    };
    let text = std::fs::read_to_string(scenario)?;
    let model = Model::load(&text, scenario)?;
    let hash = hmas_model::model::scenario_hash(&text);
    let waiting = Waiting::new(WaitStrategy::Block, TIMEOUT);
    match role {
        None => plant(scenario, &model, hash, waiting),
        Some((socket, role)) => match role {
            [role] if role == "coordinator" => {
                let mut ports = CoordinatorLink::connect(&socket, hash, waiting)?;
                let mut task = CoordinatorTask::new(&model);
                Ok(hmas_runtime::coordinator::run(
                    &mut ports,
                    &mut task,
                    &mut |_| {},
                )?)
            }
            [role, i] if role == "agent" => {
                let i = i.parse()?;
                let mut ports = AgentLink::connect(&socket, i, hash, waiting)?;
                let task = AgentTask::new(&model, i, hash)?;
                Ok(hmas_runtime::agent::run(
                    &mut ports,
                    std::slice::from_ref(&task),
                    false,
                    &mut |_| {},
                )?)
            }
            _ => Err(format!("unknown role {role:?}").into()),
        },
    }
}

/// The plant: listens, starts the other roles, runs, and compares with the simulator.
fn plant(
    scenario: &str,
    model: &Model,
    hash: [u8; 32],
    waiting: Waiting,
) -> Result<(), Box<dyn Error>> {
    let socket = std::env::temp_dir().join(format!("hmas-uds-example-{}.sock", std::process::id()));
    let mut hub = Hub::bind(&socket, model.agents(), hash, waiting)?;
    let mut roles = vec![start(scenario, &socket, &["coordinator"])?];
    for i in 0..model.agents() {
        roles.push(start(scenario, &socket, &["agent", &i.to_string()])?);
    }
    let mut task = PlantTask::new(model, hash);
    let lockstep = Pacing::LOCKSTEP;
    let start = Instant::now();
    let readers = model.agents() + 1;
    let (end, stats) = hmas_runtime::plant::run(
        &mut hub,
        &mut task,
        readers,
        lockstep,
        TIMEOUT,
        &mut |_, _| {},
    );
    let seconds = start.elapsed().as_secs_f64();
    for mut r in roles {
        let status = r.wait()?;
        if !status.success() {
            return Err(format!("a role exited with {status}").into());
        }
    }
    end?;
    let mut last = Vec::new();
    Simulation::new(model).run(|v| last = v.x.to_vec());
    let same = last.iter().zip(task.x()).all(|(a, b)| {
        a.iter()
            .zip(b.iter())
            .all(|(p, q)| p.to_bits() == q.to_bits())
    });
    println!(
        "{} ticks of {} agents over Unix sockets, {} processes, in {seconds:.2} s (loop p50 {:.1} µs); \
         the final state is the simulator's bit for bit: {same}",
        stats.ticks,
        model.agents(),
        model.agents() + 2,
        stats.loop_us.p50,
    );
    if same {
        Ok(())
    } else {
        Err("the final state differs from the simulator's".into())
    }
}

/// Starts this example again as the role `role` of the plant on `socket`.
fn start(scenario: &str, socket: &Path, role: &[&str]) -> Result<Child, Box<dyn Error>> {
    Ok(Command::new(std::env::current_exe()?)
        .arg(scenario)
        .arg("--socket")
        .arg(socket)
        .args(role)
        .spawn()?)
}
