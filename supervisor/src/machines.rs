//! Runs that span machines (`hmas run SCENARIO --machines hosts.toml --host NAME`, the same
//! file on every machine): which agents run on which host, and where the hosts' bridges meet
//! over zenoh. The first host listed runs the plant, the coordinator and the recorder; each
//! host runs its agents and one bridge ([`hmas_bridge`]), and the other hosts' bridges connect
//! to the first's.
//!
//! ```toml
//! [[host]]
//! name = "a"
//! listen = "tcp/10.77.0.1:7447"
//! agents = "0-1"
//!
//! [[host]]
//! name = "b"
//! agents = "2-3"
//! ```
//!
//! The first host may leave some of its agents to processes of the user's own
//! (docs/protocol.md): `external = ["agent:2"]`, numbered from 1 as on the command line. They
//! join the first host's run, where the plant and the recorder are (the recording says what
//! they declared); another host's agent from outside is refused, naming the first host.

use anyhow::{bail, Context, Result};
use core::ops::Range;
use std::path::{Path, PathBuf};

/// The file as written.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct File {
    /// The run's key on zenoh; default: derived from this file and the scenario.
    run: Option<String>,
    host: Vec<Entry>,
}

/// One `[[host]]`.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct Entry {
    name: String,
    agents: String,
    listen: Option<String>,
    external: Option<Vec<String>>,
}

/// The agents from outside of host entry `e` (the `i`th, with `agents`), as indices from 0;
/// `at` names a field of the file.
fn external(
    e: &Entry,
    i: usize,
    agents: &Range<usize>,
    at: &dyn Fn(usize, &str) -> String,
) -> Result<Vec<usize>> {
    let mut external = Vec::new();
    for (k, text) in e.external.iter().flatten().enumerate() {
        let field = at(i, &format!("external[{}]", k + 1));
        let Some(j) = hmas_model::model::external_agent(text) else {
            bail!("{field} = {text:?}: an agent is agent:I, I from 1");
        };
        if i > 0 {
            bail!(
                "{field} = {text:?}: an agent from outside joins the first host's run, where \
                 the plant and the recorder are; give it to the first host"
            );
        }
        if !agents.contains(&j) || external.contains(&j) {
            bail!(
                "{field} = {text:?}: host {} runs agents {} (agent:{} to agent:{}), each \
                 named once",
                e.name,
                hmas_runtime::agent::range_text(agents),
                agents.start + 1,
                agents.end
            );
        }
        external.push(j);
    }
    external.sort_unstable();
    Ok(external)
}

/// One machine of a run.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Machine {
    /// Its name (`--host NAME`).
    pub name: String,
    /// Its agents.
    pub agents: Range<usize>,
    /// Those of its agents that are processes of the user's own (indices from 0; the first
    /// host's only).
    pub external: Vec<usize>,
}

/// The machines of a run, and which one this is.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Machines {
    /// The file they come from.
    pub file: PathBuf,
    /// The run's key on zenoh (`hmas/<key>/…`), the same on every machine.
    pub key: String,
    /// Where the first host's bridge listens.
    pub listen: String,
    /// Every machine, the first host first.
    pub hosts: Vec<Machine>,
    /// This machine, by its place in `hosts`.
    pub this: usize,
}

impl Machines {
    /// Reads `path` as the machines of a run of `scenario` (its text), this machine being
    /// `host`; the error names the file, the field, the value and what would do.
    pub fn load(path: &Path, host: &str, scenario: &str) -> Result<Self> {
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read {}", path.display()))?;
        let file: File = toml::from_str(&text)
            .with_context(|| format!("{}: not a machines file", path.display()))?;
        let at = |i: usize, field: &str| format!("{}: host[{i}].{field}", path.display());
        let mut hosts = Vec::new();
        for (i, e) in file.host.iter().enumerate() {
            let name_ok = !e.name.is_empty()
                && e.name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_');
            if !name_ok {
                bail!(
                    "{} = {:?}: a name is letters, digits, `-` and `_`",
                    at(i, "name"),
                    e.name
                );
            }
            if hosts.iter().any(|h: &Machine| h.name == e.name) {
                bail!("{} = {:?}: two hosts have this name", at(i, "name"), e.name);
            }
            let agents = hmas_runtime::agent::parse_range(&e.agents)
                .map_err(|why| anyhow::anyhow!("{} = {:?}: {why}", at(i, "agents"), e.agents))?;
            if i > 0 && e.listen.is_some() {
                bail!(
                    "{}: only the first host listens; the others connect to it",
                    at(i, "listen")
                );
            }
            let external = external(e, i, &agents, &at)?;
            hosts.push(Machine {
                name: e.name.clone(),
                agents,
                external,
            });
        }
        let Some(listen) = file.host.first().map(|h| h.listen.clone()) else {
            bail!(
                "{}: no [[host]]: name at least the first host",
                path.display()
            );
        };
        let Some(listen) = listen else {
            bail!(
                "{}: the first host needs `listen`, the zenoh endpoint its bridge listens on \
                 (e.g. \"tcp/10.0.0.1:7447\")",
                at(0, "listen")
            );
        };
        let Some(this) = hosts.iter().position(|h| h.name == host) else {
            let names: Vec<&str> = hosts.iter().map(|h| h.name.as_str()).collect();
            bail!(
                "--host {host}: {} names {}",
                path.display(),
                names.join(", ")
            );
        };
        let key = file.run.unwrap_or_else(|| {
            let hash = hmas_model::model::scenario_hash(&format!("{text}\n{scenario}"));
            hash[..8].iter().map(|b| format!("{b:02x}")).collect()
        });
        Ok(Self {
            file: path.to_owned(),
            key,
            listen,
            hosts,
            this,
        })
    }

    /// Refuses a layout that does not put each of the `n` agents on exactly one host.
    pub fn check(&self, n: usize) -> Result<()> {
        let mut on = vec![0; n];
        for h in &self.hosts {
            if h.agents.end > n {
                bail!(
                    "{}: host {} runs agents {}, but the scenario has {n} (0 to {})",
                    self.file.display(),
                    h.name,
                    hmas_runtime::agent::range_text(&h.agents),
                    n.saturating_sub(1)
                );
            }
            h.agents.clone().for_each(|i| on[i] += 1);
        }
        if let Some(i) = on.iter().position(|&c| c != 1) {
            let how = if on[i] == 0 { "no host" } else { "two hosts" };
            bail!(
                "{}: agent {i} is on {how}; each agent runs on one",
                self.file.display()
            );
        }
        Ok(())
    }

    /// Whether this machine is the first host (plant, coordinator, recorder).
    pub fn main(&self) -> bool {
        self.this == 0
    }

    /// This machine.
    pub fn here(&self) -> &Machine {
        &self.hosts[self.this]
    }

    /// The hosts but the first.
    pub fn others(&self) -> &[Machine] {
        &self.hosts[1..]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn load(text: &str, host: &str) -> Result<Machines> {
        let dir = std::env::temp_dir().join(format!("hmas-machines-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        static FILES: std::sync::atomic::AtomicUsize = std::sync::atomic::AtomicUsize::new(0);
        let k = FILES.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let path = dir.join(format!("{host}-{k}.toml"));
        std::fs::write(&path, text).unwrap();
        Machines::load(&path, host, "scenario")
    }

    const TWO: &str = "[[host]]\nname = \"a\"\nlisten = \"tcp/10.0.0.1:7447\"\nagents = \"0-1\"\n\
                       [[host]]\nname = \"b\"\nagents = \"2-3\"\n";

    #[test]
    fn every_machine_reads_the_same_run_from_one_file() {
        let (a, b) = (load(TWO, "a").unwrap(), load(TWO, "b").unwrap());
        assert_eq!(a.key, b.key);
        assert!(a.main() && !b.main());
        assert_eq!(b.here().agents, 2..4);
        let ours = TWO.replace(
            "agents = \"0-1\"",
            "agents = \"0-1\"\nexternal = [\"agent:2\"]",
        );
        assert_eq!(load(&ours, "b").unwrap().hosts[0].external, [1]);
        assert_eq!(a.listen, "tcp/10.0.0.1:7447");
        a.check(4).unwrap();
        let e = a.check(5).unwrap_err().to_string();
        assert!(e.contains("agent 4 is on no host"), "{e}");
        let e = a.check(3).unwrap_err().to_string();
        assert!(
            e.contains("host b runs agents 2-3") && e.contains("has 3"),
            "{e}"
        );
    }

    #[test]
    fn a_bad_file_is_named_with_its_field_and_value() {
        let e = load(TWO, "c").unwrap_err().to_string();
        assert!(e.contains("--host c") && e.contains("a, b"), "{e}");
        let e = load(&TWO.replace("2-3", "3-2"), "a")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("host[1].agents = \"3-2\"") && e.contains("ends before"),
            "{e}"
        );
        let e = load(&TWO.replace("listen = \"tcp/10.0.0.1:7447\"\n", ""), "a");
        assert!(e.unwrap_err().to_string().contains("host[0].listen"));
        let e = load(&TWO.replace("\"b\"", "\"a\""), "a")
            .unwrap_err()
            .to_string();
        assert!(e.contains("two hosts have this name"), "{e}");
        let e = load(
            &TWO.replace("agents = \"2-3\"", "agents = \"2-3\"\nlisten = \"x\""),
            "a",
        );
        assert!(e
            .unwrap_err()
            .to_string()
            .contains("only the first host listens"));
        let on_b = TWO.replace(
            "agents = \"2-3\"",
            "agents = \"2-3\"\nexternal = [\"agent:3\"]",
        );
        let e = load(&on_b, "a").unwrap_err().to_string();
        assert!(
            e.contains("host[1].external[1] = \"agent:3\"") && e.contains("first host"),
            "{e}"
        );
        let not_its = TWO.replace(
            "agents = \"0-1\"",
            "agents = \"0-1\"\nexternal = [\"agent:3\"]",
        );
        let e = load(&not_its, "a").unwrap_err().to_string();
        assert!(
            e.contains("host[0].external[1]") && e.contains("agent:1 to agent:2"),
            "{e}"
        );
        let e = load(&format!("{TWO}colour = 1\n"), "a").unwrap_err();
        assert!(format!("{e:#}").contains("colour"), "{e:#}");
    }
}
