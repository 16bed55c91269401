//! `--cpus`: where the processes of a run may run. On this 2-vCPU machine the placement
//! decides the loop latency as much as the wait strategy does (docs/architecture.md), so it is the
//! user's choice: unpinned, one CPU list for all, spread one per CPU in turn, or the hub
//! (plant, coordinator, recorder) on the first CPU and the agents on the others.

use anyhow::{bail, Context, Result};
use core::fmt;
use core::str::FromStr;

/// Where the processes of a run go.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Placement {
    /// Wherever the scheduler puts them.
    Unpinned,
    /// Every process may run on these CPUs (and only these).
    List(Vec<usize>),
    /// Process j (plant, coordinator, recorder, agents in order) on CPU j mod the CPU count.
    Spread,
    /// Plant, coordinator and recorder on the first CPU, the agents on the others.
    Split,
}

impl Placement {
    /// The names and forms `--cpus` accepts.
    pub const HELP: &'static str = "unpinned, spread, split, or a CPU list such as 0 or 0,1 or 0-1";

    /// The CPUs this process may run on (what pinning can choose from).
    pub fn cpus() -> usize {
        std::thread::available_parallelism().map_or(1, |n| n.get())
    }

    /// The CPUs process number `j` (spawn order) named `name` may use.
    fn cpus_of(&self, name: &str, j: usize) -> Option<Vec<usize>> {
        let n = Self::cpus();
        match self {
            Self::Unpinned => None,
            Self::List(l) => Some(l.clone()),
            Self::Spread => Some(vec![j % n]),
            Self::Split if name.starts_with("agent") && n > 1 => Some((1..n).collect()),
            Self::Split => Some(vec![0]),
        }
    }

    /// The CPUs of a role as `hmas run` spawns them: `plant` (first), `coordinator`, then
    /// `agent-<i>` (no recorder: what `hmas bench` runs).
    pub fn cpus_of_role(&self, role: &str) -> Option<Vec<usize>> {
        let j = match role {
            "plant" => 0,
            "coordinator" => 1,
            r => {
                2 + r
                    .strip_prefix("agent-")
                    .and_then(|i| i.parse().ok())
                    .unwrap_or(0)
            }
        };
        self.cpus_of(role, j)
    }

    /// Pins process `pid` (0: the calling thread), the `j`-th spawned, named `name`.
    pub fn pin(&self, pid: u32, name: &str, j: usize) -> Result<()> {
        use nix::sched::{sched_setaffinity, CpuSet};
        let Some(cpus) = self.cpus_of(name, j) else {
            return Ok(());
        };
        let mut set = CpuSet::new();
        for &c in &cpus {
            set.set(c)
                .with_context(|| format!("--cpus: CPU {c} is beyond what this system supports"))?;
        }
        sched_setaffinity(nix::unistd::Pid::from_raw(pid as i32), &set)
            .with_context(|| format!("--cpus {self}: cannot pin {name} to CPUs {cpus:?}"))
    }
}

impl fmt::Display for Placement {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Unpinned => f.write_str("unpinned"),
            Self::Spread => f.write_str("spread"),
            Self::Split => f.write_str("split"),
            Self::List(l) => {
                let s: Vec<String> = l.iter().map(|c| c.to_string()).collect();
                f.write_str(&s.join(","))
            }
        }
    }
}

impl FromStr for Placement {
    type Err = anyhow::Error;

    fn from_str(s: &str) -> Result<Self> {
        Ok(match s {
            "unpinned" => Self::Unpinned,
            "spread" => Self::Spread,
            "split" => Self::Split,
            _ => Self::List(parse_list(s)?),
        })
    }
}

fn parse_list(s: &str) -> Result<Vec<usize>> {
    let n = Placement::cpus();
    let bad = || anyhow::anyhow!("`{s}` is no placement: expected {}", Placement::HELP);
    let mut out = Vec::new();
    for part in s.split(',') {
        let (a, b) = part.split_once('-').unwrap_or((part, part));
        let (a, b): (usize, usize) = (
            a.trim().parse().map_err(|_| bad())?,
            b.trim().parse().map_err(|_| bad())?,
        );
        if a > b {
            bail!(bad());
        }
        for c in a..=b {
            if c >= n {
                bail!(
                    "`{s}`: CPU {c} does not exist (this machine has CPUs 0 to {})",
                    n - 1
                );
            }
            if !out.contains(&c) {
                out.push(c);
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses() {
        assert_eq!(
            "unpinned".parse::<Placement>().unwrap(),
            Placement::Unpinned
        );
        assert_eq!("0".parse::<Placement>().unwrap(), Placement::List(vec![0]));
        assert_eq!(
            "0-0,0".parse::<Placement>().unwrap(),
            Placement::List(vec![0])
        );
        for bad in ["", "x", "1-0", "0,", "99"] {
            let e = bad.parse::<Placement>().unwrap_err().to_string();
            assert!(
                e.contains(bad) && (e.contains("expected") || e.contains("exist")),
                "{e}"
            );
        }
        assert_eq!(Placement::Split.cpus_of("plant", 0), Some(vec![0]));
        assert_eq!(Placement::Unpinned.cpus_of("agent-0", 3), None);
    }
}
