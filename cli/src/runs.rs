//! `hmas ps`, `hmas event` and `hmas stop`: the live runs on this machine, events sent to one
//! of them, and stopping one as Ctrl-C does. A run says what it is in the `info` file
//! `hmas run` writes into its root (`hmas event` needs it for the run's service limits: N and
//! the mode), and whose it is in its `owner` file (the pid and start time of the `hmas`
//! process that supervises it, which `hmas stop` signals).

use anyhow::{anyhow, bail, Result};
use hmas_links::Link;
use hmas_model::automaton::Outcome;
use hmas_model::error::{printable, unprintable};
use hmas_plumbing::run::live_runs;
use hmas_plumbing::{Run, RunDir, RunInfo};
use hmas_runtime::msg::LABEL_CAP;
use hmas_runtime::LoopMode;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

/// What run `id` under `base` says it is.
fn info(base: &Path, id: &str) -> RunInfo {
    RunDir::new(base.join(id)).info()
}

/// One live run as `hmas ps --json` prints it.
#[derive(serde::Serialize)]
struct Listed {
    id: String,
    /// The supervising `hmas` process.
    pid: Option<u32>,
    agents: Option<usize>,
    mode: Option<String>,
    wait: Option<String>,
    scenario: Option<String>,
    out: Option<String>,
}

/// `hmas ps`: one line per live run, or (`json`) one JSON array of them.
pub fn ps(base: &Path, json: bool) -> Result<ExitCode> {
    let ids = live_runs(base);
    if json {
        let runs: Vec<Listed> = ids
            .into_iter()
            .map(|id| {
                let i = info(base, &id);
                Listed {
                    pid: owner(base, &id).map(|(pid, _)| pid),
                    id,
                    agents: i.agents,
                    mode: i.mode,
                    wait: i.wait,
                    scenario: i.scenario,
                    out: i.out,
                }
            })
            .collect();
        println!("{}", serde_json::to_string(&runs)?);
        return Ok(ExitCode::SUCCESS);
    }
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
            printable(&get(&i.mode)),
            printable(&get(&i.wait)),
            printable(&get(&i.scenario)),
            i.out
                .map(|o| format!("  ({})", printable(&o)))
                .unwrap_or_default()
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
    if let Some(why) = unprintable(label) {
        bail!("event label `{}`: {why}", printable(label));
    }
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
    // A run that does not say its link is of an hmas before links were named: iceoryx2.
    let link: Link = i
        .link
        .as_deref()
        .map_or(Ok(Link::Iceoryx2), str::parse)
        .map_err(|e| anyhow!("run {id}: its info file names {e}"))?;
    let to = hmas_links::Outside {
        run: &run,
        link,
        mode,
        agents,
    };
    let name = format!("event-{}", std::process::id());
    let reply =
        hmas_links::raise(&to, &name, label, timeout).map_err(|e| anyhow!("run {id}: {e}"))?;
    let (word, code) = match reply.outcome() {
        Some(Outcome::Taken) => ("taken", ExitCode::SUCCESS),
        Some(Outcome::Deferred) => ("deferred", ExitCode::SUCCESS),
        Some(Outcome::Refused) => ("refused", ExitCode::FAILURE),
        // The coordinator never answers a request with a fault's outcome.
        Some(Outcome::Noted) | None => ("unknown outcome", ExitCode::FAILURE),
    };
    println!(
        "{label}: {word} at tick {}: {}",
        reply.tick,
        printable(reply.reason())
    );
    Ok(code)
}

/// The live run `id`, or when none is named the only live run or the newest of several (by
/// the start time of its `hmas` process).
pub fn live_or_newest(base: &Path, id: Option<&str>) -> Result<String> {
    let ids = live_runs(base);
    match id {
        Some(id) if ids.iter().any(|i| i == id) => Ok(id.to_owned()),
        Some(id) => bail!(
            "run {id} is not live under {} (live runs: {}; see `hmas ps`)",
            base.display(),
            if ids.is_empty() {
                "none".to_owned()
            } else {
                ids.join(", ")
            }
        ),
        None => ids
            .iter()
            .max_by_key(|i| owner(base, i).map(|(_, start)| start))
            .cloned()
            .ok_or_else(|| {
                anyhow!(
                    "no live run under {} (start one with `hmas run`)",
                    base.display()
                )
            }),
    }
}

/// The supervising process of run `id`, as its owner file says: its pid and start time (0 when
/// the start time was not known).
fn owner(base: &Path, id: &str) -> Option<(u32, u64)> {
    let text = std::fs::read_to_string(RunDir::new(base.join(id)).owner()).ok()?;
    let mut words = text.split_whitespace();
    let pid = words.next()?.parse().ok()?;
    let start = words.next().and_then(|t| t.parse().ok()).unwrap_or(0);
    Some((pid, start))
}

/// Whether process `pid`, started at `start` (field 22 of `/proc/<pid>/stat`; 0: unknown, the
/// pid alone decides), still lives: a pid reused by another process is not it.
fn alive(pid: u32, start: u64) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let now = stat
        .rfind(')')
        .and_then(|end| stat[end + 1..].split_whitespace().nth(19))
        .and_then(|t| t.parse::<u64>().ok());
    // A zombie (state Z) has ended; only its parent has yet to collect it.
    let zombie = stat
        .rfind(')')
        .is_some_and(|end| stat[end + 1..].trim_start().starts_with('Z'));
    !zombie && (start == 0 || now == Some(start))
}

/// `hmas stop [RUN]`: stops run `id` (or, when none is named, the only live run or the newest
/// of several) as Ctrl-C does: SIGINT to the `hmas` process that supervises it, which stops
/// every process at its next wait and finishes the recording. Waits up to `timeout` for that
/// process to end.
pub fn stop(base: &Path, id: Option<&str>, timeout: Duration) -> Result<ExitCode> {
    let id = live_or_newest(base, id)?;
    let (pid, start) = owner(base, &id).ok_or_else(|| {
        anyhow!(
            "run {id}: cannot read {} (the run has ended, or is not yours)",
            RunDir::new(base.join(&id)).owner().display()
        )
    })?;
    let target = nix::unistd::Pid::from_raw(pid as i32);
    nix::sys::signal::kill(target, nix::sys::signal::Signal::SIGINT).map_err(|e| {
        anyhow!("run {id}: cannot send SIGINT to its hmas process (pid {pid}): {e}")
    })?;
    eprintln!(
        "hmas: sent SIGINT to run {id} (pid {pid}), as Ctrl-C does; waiting up to {} s for it \
         to finish its recording and end",
        timeout.as_secs_f64()
    );
    let begun = std::time::Instant::now();
    while alive(pid, start) {
        if begun.elapsed() > timeout {
            bail!(
                "run {id} (pid {pid}) has not ended {:.1} s after SIGINT: it may still be \
                 finishing its recording (wait longer with --timeout-s, or look at `hmas logs \
                 {id}`); a second `hmas stop {id}` kills its processes at once, as a second \
                 Ctrl-C does",
                timeout.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    println!("stopped run {id}");
    Ok(ExitCode::SUCCESS)
}
