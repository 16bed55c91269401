//! The agents from outside of a run (`--external agent:I`, docs/protocol.md): processes hmas
//! did not start, which claim their index with a declaration in the run's directory. The
//! supervisor checks each claim as it appears (refusing one that does not fit the run, in a
//! file the claimant reads), takes the declared pid as the process's from then on, and stops
//! the run when one does not attach in time. Once declared, an agent from outside is watched by
//! its beats as any process is.

use crate::launch::Proc;
use crate::watch::{Faults, Stop};
use hmas_plumbing::external::{self, process_name, Expected};
use hmas_plumbing::{Run, RunDir};
use std::collections::BTreeSet;
use std::time::{Duration, Instant};

/// How long a refused claimant has to read why (`refused/agent-<i>`) and end before the run
/// ends and its directory goes.
const READ_REFUSAL: Duration = Duration::from_secs(2);

/// What the supervisor knows of a run's agents from outside.
pub(crate) struct Outside {
    dir: RunDir,
    id: String,
    /// The scenario's SHA-256, hex.
    hash: String,
    /// The indices (from 0) of the agents from outside.
    external: Vec<usize>,
    /// How long each may take to declare itself and have its ports up (`--attach-timeout`).
    pub(crate) attach: Duration,
    /// The indices whose declaration was taken or refused.
    seen: BTreeSet<usize>,
    quiet: bool,
}

impl Outside {
    /// The agents from outside of `run`, as `config` says, for the scenario of hash `hash`.
    pub(crate) fn new(run: &Run, config: &crate::Config, hash: &[u8; 32]) -> Self {
        Self {
            dir: run.dir().clone(),
            id: run.id().to_owned(),
            hash: hmas_runtime::agent::hex(hash),
            external: config.external.clone(),
            attach: config.attach_timeout,
            seen: BTreeSet::new(),
            quiet: config.quiet,
        }
    }

    /// Takes the declarations that came, and looks at the agents not yet attached: the stop,
    /// if a claim is refused or an agent did not attach in time.
    pub(crate) fn look(&mut self, procs: &mut [Proc], faults: &Faults) -> Option<Stop> {
        for (index, read) in external::declared(&self.dir) {
            if !self.seen.insert(index) {
                continue;
            }
            let run = Expected {
                id: &self.id,
                external: &self.external,
                scenario_sha256: &self.hash,
            };
            let name = process_name(index);
            let slot = procs.iter_mut().find(|p| p.external() && p.name == name);
            let claimant = read.as_ref().ok().map(|d| d.pid);
            match (read.and_then(|d| d.check(&run).map(|()| d)), slot) {
                (Ok(d), Some(p)) => {
                    if !self.quiet {
                        eprintln!("hmas: {} attached as pid {}", d.who(), d.pid);
                    }
                    p.declared = Some(d.pid);
                    p.launched = Instant::now();
                }
                (Ok(_), None) => {}
                (Err(refusal), _) => {
                    let stop = self.refuse(index, &refusal.to_string(), faults);
                    // The run's directory goes with the run: let the claimant read why first.
                    let until = Instant::now() + READ_REFUSAL;
                    while claimant.is_some_and(alive) && Instant::now() < until {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    return Some(stop);
                }
            }
        }
        let late = procs
            .iter()
            .filter(|p| p.external() && p.status.is_none() && p.launched.elapsed() > self.attach)
            .find_map(|p| self.not_attached(p))?;
        faults.note("stop", 0, &format!("{late}; stopping the run"));
        Some(Stop::Said(late))
    }

    /// Refuses the claim on `index` for `why`: the claimant's file, the report, the stop.
    fn refuse(&self, index: usize, why: &str, faults: &Faults) -> Stop {
        let what = match external::refuse(&self.dir, index, why) {
            Ok(()) => format!("refused the claim on agent {}: {why}", index + 1),
            Err(e) => format!(
                "refused the claim on agent {}: {why} (and could not tell it so in {}: {e})",
                index + 1,
                self.dir.root().join(RunDir::REFUSED).display()
            ),
        };
        faults.note("stop", 0, &format!("{what}; stopping the run"));
        Stop::Said(what)
    }

    /// How far agent from outside `p` got, when its time to attach has passed without its
    /// ports up; `None` when they are.
    fn not_attached(&self, p: &Proc) -> Option<String> {
        let agent = p.name.strip_prefix("agent-")?.parse::<usize>().ok()? + 1;
        let within = format!("{:?}", self.attach);
        let attach = format!(
            "start it with --run {} --agent {agent} (docs/protocol.md), or give more time with \
             --attach-timeout",
            self.id
        );
        match p.declared {
            None => Some(format!(
                "agent {agent} (from outside) did not attach within {within}: no declaration \
                 {}; {attach}",
                self.dir
                    .root()
                    .join(RunDir::DECLARED)
                    .join(format!("{}.json", p.name))
                    .display()
            )),
            Some(_) if self.dir.announced(RunDir::READY).contains(&p.name) => None,
            Some(pid) => Some(format!(
                "agent {agent} (pid {pid}, from outside) declared itself but its ports were not \
                 up within {within} (no {})",
                self.dir.root().join(RunDir::READY).join(&p.name).display()
            )),
        }
    }
}

/// Whether process `pid` lives (a zombie, ended but not yet reaped by its parent, does not).
pub(crate) fn alive(pid: u32) -> bool {
    let Ok(stat) = std::fs::read_to_string(format!("/proc/{pid}/stat")) else {
        return false;
    };
    let state = stat
        .rsplit_once(')')
        .and_then(|(_, r)| r.trim_start().chars().next());
    !matches!(state, Some('Z' | 'X') | None)
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_process_lives_until_it_is_a_zombie() {
        assert!(super::alive(std::process::id()));
        let mut child = std::process::Command::new("true").spawn().unwrap();
        let pid = child.id();
        let until = std::time::Instant::now() + std::time::Duration::from_secs(5);
        while super::alive(pid) && std::time::Instant::now() < until {
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert!(!super::alive(pid), "ended, not yet reaped");
        child.wait().unwrap();
        assert!(!super::alive(pid));
    }
}
