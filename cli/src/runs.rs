//! `hmas ps` and `hmas event`: the live runs on this machine, and events sent to one of them.
//! A run says what it is in the `info` file `hmas run` writes into its root; `hmas event`
//! needs it for the run's service limits (N and the mode).

use anyhow::{anyhow, bail, Result};
use hmas_bus::process::LoopMode;
use hmas_bus::run::{live_runs, Run};
use hmas_bus::services::Bus;
use hmas_model::automaton::Outcome;
use hmas_runtime::msg::LABEL_CAP;
use hmas_runtime::{RunDir, RunInfo};
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

/// What run `id` under `base` says it is.
fn info(base: &Path, id: &str) -> RunInfo {
    RunDir::new(base.join(id)).info()
}

/// `hmas ps`: one line per live run.
pub fn ps(base: &Path) -> Result<ExitCode> {
    let ids = live_runs(base);
    if ids.is_empty() {
        eprintln!("hmas: no live runs under {}", base.display());
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "{:<20} {:>6} {:<9} {:<16} SCENARIO  (OUT)",
        "RUN", "AGENTS", "MODE", "WAIT"
    );
    for id in ids {
        let i = info(base, &id);
        let get = |v: &Option<String>| v.clone().unwrap_or_else(|| "?".into());
        println!(
            "{id:<20} {:>6} {:<9} {:<16} {}{}",
            i.agents.map_or("?".into(), |n| n.to_string()),
            get(&i.mode),
            get(&i.wait),
            get(&i.scenario),
            i.out.map(|o| format!("  ({o})")).unwrap_or_default()
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The run `hmas event` talks to: the one named, or the only live one.
fn pick_run(base: &Path, id: Option<&str>) -> Result<String> {
    if let Some(id) = id {
        return Ok(id.to_owned());
    }
    let ids = live_runs(base);
    match ids.as_slice() {
        [] => bail!(
            "no live run under {} (start one with `hmas run`)",
            base.display()
        ),
        [one] => Ok(one.clone()),
        many => bail!(
            "{} live runs ({}): name one with --run (see `hmas ps`)",
            many.len(),
            many.join(", ")
        ),
    }
}

/// `hmas event LABEL [--run ID]`: sends the event, prints the coordinator's reply. Exits 0
/// when it was taken or deferred, 1 when refused.
pub fn event(base: &Path, label: &str, run: Option<&str>, timeout: Duration) -> Result<ExitCode> {
    if label.is_empty() || label.len() > LABEL_CAP {
        bail!(
            "event label `{label}`: must be 1 to {LABEL_CAP} bytes long (it is {})",
            label.len()
        );
    }
    let id = pick_run(base, run)?;
    let run = Run::join(base, &id)?;
    if let Some(uid) = run.foreign_owner() {
        bail!(
            "run {id} belongs to another user (uid {uid}): only the user who started a run can send it events"
        );
    }
    if !live_runs(base).contains(&id) {
        bail!("run {id} is not live: the `hmas run` that started it has ended (see `hmas ps`)");
    }
    let i = info(base, &id);
    let agents = i
        .agents
        .ok_or_else(|| anyhow!("run {id}: its info file does not say how many agents it has"))?;
    let mode: LoopMode = i
        .mode
        .and_then(|m| m.parse().ok())
        .unwrap_or(LoopMode::Lockstep);
    let bus = Bus::new(
        &run,
        &format!("event-{}", std::process::id()),
        hmas_bus::services::Limits::of(mode, agents),
    )?;
    let reply =
        hmas_bus::link::raise(&bus, label, timeout).map_err(|e| anyhow!("run {id}: {e}"))?;
    let (word, code) = match reply.outcome() {
        Some(Outcome::Taken) => ("taken", ExitCode::SUCCESS),
        Some(Outcome::Deferred) => ("deferred", ExitCode::SUCCESS),
        Some(Outcome::Refused) => ("refused", ExitCode::FAILURE),
        // The coordinator never answers a request with a fault's outcome.
        Some(Outcome::Noted) | None => ("unknown outcome", ExitCode::FAILURE),
    };
    println!("{label}: {word} at tick {}: {}", reply.tick, reply.reason());
    Ok(code)
}
