//! Which agents share a process, and where each such host runs (`hmas run --hosts
//! 0-127@0,128-255@1`): an explicit layout, for when `--agents-per-process K` (equal hosts in
//! order) and `--cpus` (a placement rule for every process) are not what the user wants.

use core::fmt;
use core::ops::Range;
use core::str::FromStr;

/// One agent host: its agents (a range, as `hmas-agent --index` takes them) and, if given, the
/// CPUs it is pinned to.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Host {
    /// The agents, 0-based.
    pub agents: Range<usize>,
    /// The CPUs it may run on; `None`: as `--cpus` places it.
    pub cpus: Option<Vec<usize>>,
}

/// The agent hosts of a run, in launch order: `I-J@C+C,…` (agents I to J, on CPUs C; `@…` may
/// be left out).
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Hosts(pub Vec<Host>);

/// What a [`Hosts`] text or layout gets wrong.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
#[error("--hosts {text}: {why}")]
pub struct HostsError {
    text: String,
    why: HostsFault,
}

impl HostsError {
    /// What is wrong, without the layout.
    pub fn why(&self) -> &HostsFault {
        &self.why
    }
}

/// What is wrong with one part of a [`Hosts`] layout.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum HostsFault {
    /// A host's agents are no range.
    #[error(transparent)]
    Agents(#[from] hmas_runtime::agent::RangeError),
    /// A CPU that is no number.
    #[error("`{0}` is no CPU (expected e.g. `0-3@0,4-7@1`)")]
    NoCpu(String),
    /// An agent the scenario does not have.
    #[error("agent {agent} is no agent of the scenario (it has {agents}, 0 to {})", agents.saturating_sub(1))]
    NoSuchAgent {
        /// The agent, from 0.
        agent: usize,
        /// N.
        agents: usize,
    },
    /// An agent in two hosts.
    #[error("agent {agent} is in host {first} and in host {second}")]
    TwoHosts {
        /// The agent, from 0.
        agent: usize,
        /// The first host it is in, from 0.
        first: usize,
        /// The second.
        second: usize,
    },
    /// A CPU this machine does not have.
    #[error("CPU {cpu}: this machine has {cpus} (0 to {})", cpus - 1)]
    NoSuchCpu {
        /// The CPU.
        cpu: usize,
        /// The CPUs of this machine.
        cpus: usize,
    },
    /// An agent in no host.
    #[error("agent {agent} is in no host (each of the {agents} agents must be in one)")]
    NoHost {
        /// The agent, from 0.
        agent: usize,
        /// N.
        agents: usize,
    },
}

impl FromStr for Hosts {
    type Err = HostsError;

    fn from_str(s: &str) -> Result<Self, HostsError> {
        let fail = |why: HostsFault| HostsError {
            text: s.to_owned(),
            why,
        };
        let mut hosts = Vec::new();
        for item in s.split(',') {
            let (agents, cpus) = match item.split_once('@') {
                Some((a, c)) => (a, Some(c)),
                None => (item, None),
            };
            let agents = hmas_runtime::agent::parse_range(agents).map_err(|e| fail(e.into()))?;
            let cpus = cpus
                .map(|c| {
                    c.split('+')
                        .map(|c| {
                            c.trim()
                                .parse::<usize>()
                                .map_err(|_| fail(HostsFault::NoCpu(c.to_owned())))
                        })
                        .collect()
                })
                .transpose()?;
            hosts.push(Host { agents, cpus });
        }
        Ok(Hosts(hosts))
    }
}

impl fmt::Display for Hosts {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let items: Vec<String> = self
            .0
            .iter()
            .map(|h| {
                let mut s = hmas_runtime::agent::range_text(&h.agents);
                if let Some(c) = &h.cpus {
                    let c: Vec<String> = c.iter().map(usize::to_string).collect();
                    s += &format!("@{}", c.join("+"));
                }
                s
            })
            .collect();
        f.write_str(&items.join(","))
    }
}

impl Hosts {
    /// Refuses a layout that does not put each of `n` agents in exactly one host, or that
    /// names a CPU this machine does not have.
    pub fn check(&self, n: usize, cpus: usize) -> Result<(), HostsError> {
        let fail = |why: HostsFault| HostsError {
            text: self.to_string(),
            why,
        };
        let mut owner = vec![None; n];
        for (j, h) in self.0.iter().enumerate() {
            for i in h.agents.clone() {
                match owner.get_mut(i) {
                    None => {
                        return Err(fail(HostsFault::NoSuchAgent {
                            agent: i,
                            agents: n,
                        }))
                    }
                    Some(&mut Some(first)) => {
                        return Err(fail(HostsFault::TwoHosts {
                            agent: i,
                            first,
                            second: j,
                        }))
                    }
                    Some(slot) => *slot = Some(j),
                }
            }
            if let Some(&cpu) = h.cpus.iter().flatten().find(|&&c| c >= cpus) {
                return Err(fail(HostsFault::NoSuchCpu { cpu, cpus }));
            }
        }
        match owner.iter().position(Option::is_none) {
            Some(agent) => Err(fail(HostsFault::NoHost { agent, agents: n })),
            None => Ok(()),
        }
    }

    /// The agents of each host of a run of `n` agents laid out by `layout`, else `k` to a
    /// process ([`hmas_runtime::agent::hosts`]).
    pub fn ranges(layout: Option<&Hosts>, k: usize, n: usize) -> Vec<Range<usize>> {
        match layout {
            Some(h) => h.0.iter().map(|h| h.agents.clone()).collect(),
            None => hmas_runtime::agent::hosts(n, k),
        }
    }

    /// The host named `name` (`agent-3`, `agents-0-3`), if it is one of these.
    pub fn named(&self, name: &str) -> Option<&Host> {
        self.0
            .iter()
            .find(|h| hmas_runtime::agent::host_name(&h.agents) == name)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_layout_reads_back_and_must_cover_every_agent_once() {
        let h: Hosts = "0-1@0,2@1+0,3".parse().unwrap();
        assert_eq!(h.to_string(), "0-1@0,2@1+0,3");
        assert_eq!(h.0[1].cpus, Some(vec![1, 0]));
        assert_eq!(h.check(4, 2), Ok(()));
        assert!(h.named("agents-0-1").is_some() && h.named("agent-3").is_some());
        let why = |s: &str, n: usize| {
            s.parse::<Hosts>()
                .unwrap()
                .check(n, 2)
                .unwrap_err()
                .to_string()
        };
        assert!(why("0-1,3", 4).contains("agent 2 is in no host"));
        assert!(why("0-2,2-3", 4).contains("agent 2 is in host 0 and in host 1"));
        assert!(why("0-4", 4).contains("agent 4 is no agent"));
        assert!(why("0-3@2", 4).contains("CPU 2: this machine has 2"));
        assert!("0-x"
            .parse::<Hosts>()
            .unwrap_err()
            .to_string()
            .contains("`x` is no agent index"));
        assert!("3-1"
            .parse::<Hosts>()
            .unwrap_err()
            .to_string()
            .contains("ends before"));
    }
}
