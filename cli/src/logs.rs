//! `hmas logs [RUN] [--role R] [--follow]`: what the processes of a run wrote on stderr, as
//! the supervisor keeps it (`hmas_supervisor::logs`): from the run's directory while it runs,
//! from the log file beside its recording (`F.log`) after. Every line is prefixed with its
//! process (`agent-2: …`), so the output greps like one log.

use anyhow::{bail, Context, Result};
use hmas_plumbing::run::live_runs;
use hmas_supervisor::logs;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

/// The roles `--role` takes besides a process name (`agent-3`).
const ROLES: [&str; 4] = ["plant", "coordinator", "recorder", "agent"];

/// Whether process `name` is one of `role` (a role, or one process by name).
fn of(role: Option<&str>, name: &str) -> bool {
    match role {
        None => true,
        Some("agent") => name.starts_with("agent-"),
        Some(r) => r == name,
    }
}

/// Refuses a `--role` that names no process a run can have.
fn check_role(role: &str) -> Result<()> {
    let agent = role
        .strip_prefix("agent-")
        .is_some_and(|i| !i.is_empty() && i.bytes().all(|b| b.is_ascii_digit()));
    if !(agent || ROLES.contains(&role)) {
        bail!(
            "--role {role}: not a process of a run; valid: {}, or one agent as agent-I (I from \
             0, as the run names them)",
            ROLES.join(", ")
        );
    }
    Ok(())
}

/// Prints `bytes` of process `name` as prefixed lines; false once stdout has gone away.
fn print(out: &mut impl Write, name: &str, bytes: &[u8]) -> bool {
    out.write_all(&logs::prefixed(name, bytes))
        .and_then(|()| out.flush())
        .is_ok()
}

/// `hmas logs`: the logs of the live run `run` (or the only or newest live one), or of the
/// recording or log file `run` names.
pub fn run(base: &Path, run: Option<&str>, role: Option<&str>, follow: bool) -> Result<ExitCode> {
    if let Some(r) = role {
        check_role(r)?;
    }
    // A recording, its log, or a recording that never got written but left its log.
    if let Some(file) = run
        .map(Path::new)
        .filter(|p| p.is_file() || logs::beside(p).is_file())
    {
        if follow {
            bail!(
                "--follow: {} is a file, and a file does not grow; follow a live run by its id \
                 (see `hmas ps`)",
                file.display()
            );
        }
        return from_file(file, role);
    }
    let id = match crate::runs::live_or_newest(base, run) {
        Ok(id) => id,
        Err(e) if run.is_some() => {
            return Err(e.context(format!(
                "`{}` is neither a live run nor a recording or log file",
                run.unwrap_or_default()
            )))
        }
        Err(e) => return Err(e),
    };
    let root = base.join(&id);
    // Read now: the run's directory goes when it ends.
    let recording = hmas_plumbing::RunDir::new(&root).info().out;
    let mut out = std::io::stdout().lock();
    let mut tail = logs::Tail::new(&root);
    let mut any = false;
    // Per process, the last whole line printed: where the kept file takes up after the run.
    let mut last: BTreeMap<String, Vec<u8>> = BTreeMap::new();
    loop {
        for (name, bytes) in tail.poll() {
            if of(role, &name) {
                any = true;
                if let Some(line) = last_line(&bytes) {
                    last.insert(name.clone(), line.to_vec());
                }
                if !print(&mut out, &name, &bytes) {
                    return Ok(ExitCode::SUCCESS);
                }
            }
        }
        if !follow || !live_runs(base).contains(&id) {
            break;
        }
        std::thread::sleep(Duration::from_millis(100));
    }
    if !follow {
        if !any {
            eprintln!(
                "hmas: run {id}: no process{} has written anything on stderr",
                role.map(|r| format!(" of role {r}")).unwrap_or_default()
            );
        }
        return Ok(ExitCode::SUCCESS);
    }
    // What the processes wrote after the last look, in their last moments, is in the file the
    // run left beside its recording.
    let Some(recording) = recording else {
        eprintln!("hmas: run {id} has ended; it did not record, so its logs are gone");
        return Ok(ExitCode::SUCCESS);
    };
    let log = logs::beside(Path::new(&recording));
    let Ok(text) = std::fs::read(&log) else {
        eprintln!(
            "hmas: run {id} has ended; its logs are in {} (relative to where it was started)",
            log.display()
        );
        return Ok(ExitCode::SUCCESS);
    };
    let mut rest: BTreeMap<&str, Vec<&[u8]>> = BTreeMap::new();
    for line in text.split_inclusive(|&b| b == b'\n') {
        if let Some((name, said)) = split_prefix(line) {
            rest.entry(name).or_default().push(said);
        }
    }
    for (name, lines) in rest.iter().filter(|(n, _)| of(role, n)) {
        let from = last
            .get(*name)
            .and_then(|l| lines.iter().rposition(|s| *s == l.as_slice()))
            .map_or(0, |k| k + 1);
        for said in &lines[from..] {
            if !print(&mut out, name, said) {
                return Ok(ExitCode::SUCCESS);
            }
        }
    }
    eprintln!(
        "hmas: run {id} has ended; its logs are in {}",
        log.display()
    );
    Ok(ExitCode::SUCCESS)
}

/// The last whole line of `bytes` (with its newline), if it has one.
fn last_line(bytes: &[u8]) -> Option<&[u8]> {
    let end = bytes.iter().rposition(|&b| b == b'\n')?;
    let start = bytes[..end]
        .iter()
        .rposition(|&b| b == b'\n')
        .map_or(0, |k| k + 1);
    Some(&bytes[start..=end])
}

/// A line of a kept log split into its process and what it said (`plant: …`).
fn split_prefix(line: &[u8]) -> Option<(&str, &[u8])> {
    let colon = line.windows(2).position(|w| w == b": ")?;
    let name = std::str::from_utf8(&line[..colon]).ok()?;
    Some((name, &line[colon + 2..]))
}

/// The logs kept beside a recording: `file` itself when it is a log (`.log`), else `F.log`.
fn from_file(file: &Path, role: Option<&str>) -> Result<ExitCode> {
    let log = if file.extension().is_some_and(|e| e == "log") && file.is_file() {
        file.to_owned()
    } else {
        logs::beside(file)
    };
    let text = std::fs::read(&log).with_context(|| {
        format!(
            "cannot read {} (the logs `hmas run --out {}` leaves beside its recording)",
            log.display(),
            file.display()
        )
    })?;
    let mut out = std::io::stdout().lock();
    for line in text.split_inclusive(|&b| b == b'\n') {
        let ours = split_prefix(line).is_some_and(|(name, _)| of(role, name));
        if ours && out.write_all(line).is_err() {
            break;
        }
    }
    let _ = out.flush();
    Ok(ExitCode::SUCCESS)
}
