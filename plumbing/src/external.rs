//! Agents from outside: a process hmas did not start takes an agent's place in a run by
//! following docs/protocol.md. This module holds what both sides share of it and no link
//! needs: the protocol version, the declaration by which a process claims an agent index (its
//! file, written so that two processes cannot both claim one), the checks `hmas run` makes on
//! it, and the file by which it refuses one.

use crate::run_dir::{private_dir, write_private};
use crate::RunDir;
use hmas_model::error::printable;
use std::io;
use std::path::{Path, PathBuf};

/// The version of the agent protocol this hmas speaks (docs/protocol.md).
pub const PROTOCOL: u32 = 1;

/// The most bytes of a declaration's text fields.
pub const TEXT_MAX: usize = 64;

/// The process name of agent index `index` (from 0): `agent-1` for agent 2. Its node, its
/// beats, its barrier files and its declaration are named so.
pub fn process_name(index: usize) -> String {
    format!("agent-{index}")
}

/// A claim on an agent index: the JSON object of `declared/agent-<index>.json`
/// (docs/protocol.md, "The claim: a declaration").
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct Declaration {
    /// The protocol version the process speaks.
    pub protocol: u32,
    /// The run id.
    pub run: String,
    /// The agent's index, from 0.
    pub index: usize,
    /// The process's pid.
    pub pid: u32,
    /// What the agent is (`saturated.py`).
    pub name: String,
    /// Its version.
    pub version: String,
    /// What it is written in (`python 3.11.7`).
    pub language: String,
    /// The SHA-256 of the scenario text it was written for, hex.
    pub scenario_sha256: String,
}

impl Declaration {
    /// The agent as people number it (from 1) and what it is: `agent 2 (saturated.py 0.1.0,
    /// python 3.11.7)`.
    pub fn who(&self) -> String {
        format!(
            "agent {} ({} {}, {})",
            self.index + 1,
            printable(&self.name),
            printable(&self.version),
            printable(&self.language)
        )
    }

    /// Checks the declaration against the run it claims an agent of.
    pub fn check(&self, run: &Expected) -> Result<(), Refusal> {
        let agent = self.index + 1;
        if self.protocol != PROTOCOL {
            let theirs = self.protocol;
            return Err(Refusal::Protocol { agent, theirs });
        }
        if self.run != run.id {
            let theirs = printable(&self.run).into_owned();
            return Err(Refusal::Run {
                agent,
                theirs,
                ours: run.id.to_owned(),
            });
        }
        if !run.external.contains(&self.index) {
            let external = run.external.iter().map(|i| format!("agent:{}", i + 1));
            return Err(Refusal::NotExternal {
                agent,
                external: external.collect::<Vec<_>>().join(", "),
            });
        }
        if self.scenario_sha256 != run.scenario_sha256 {
            return Err(Refusal::Scenario {
                agent,
                theirs: printable(&self.scenario_sha256).into_owned(),
                ours: run.scenario_sha256.to_owned(),
            });
        }
        for (field, value) in [
            ("name", &self.name),
            ("version", &self.version),
            ("language", &self.language),
        ] {
            if value.len() > TEXT_MAX || value.chars().any(char::is_control) || value.is_empty() {
                return Err(Refusal::Text {
                    agent,
                    field,
                    value: printable(value).into_owned(),
                });
            }
        }
        if !Path::new("/proc").join(self.pid.to_string()).exists() {
            let pid = self.pid;
            return Err(Refusal::NoProcess { agent, pid });
        }
        Ok(())
    }
}

/// What a declaration must agree with: the run's id, its external agents, its scenario.
#[derive(Clone, Copy, Debug)]
pub struct Expected<'a> {
    /// The run id.
    pub id: &'a str,
    /// The indices (from 0) of the agents that wait for a process from outside.
    pub external: &'a [usize],
    /// The SHA-256 of the scenario text, hex.
    pub scenario_sha256: &'a str,
}

/// Why `hmas run` refuses a declaration; each message names the agent (from 1) and what would
/// be valid.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum Refusal {
    /// The file is no declaration.
    #[error(
        "agent {agent}'s declaration {path} is not a declaration of protocol {PROTOCOL}: {why}"
    )]
    Unreadable {
        /// The agent, from 1.
        agent: usize,
        /// The file.
        path: String,
        /// What is wrong with it.
        why: String,
    },
    /// It is named for another index than it declares.
    #[error("{path} declares index {index}: the file of index {index} is agent-{index}.json")]
    Misnamed {
        /// The file.
        path: String,
        /// The index it declares.
        index: usize,
    },
    /// Another protocol version.
    #[error(
        "agent {agent} speaks protocol version {theirs}; this run speaks version {PROTOCOL} \
         (docs/protocol.md of this hmas)"
    )]
    Protocol {
        /// The agent, from 1.
        agent: usize,
        /// The version it declares.
        theirs: u32,
    },
    /// Another run.
    #[error("agent {agent} declares the run `{theirs}`, but its file is in run {ours}")]
    Run {
        /// The agent, from 1.
        agent: usize,
        /// The run it declares.
        theirs: String,
        /// This run.
        ours: String,
    },
    /// An index that hmas runs itself.
    #[error(
        "agent {agent} is not external in this run (hmas runs it; external: {external}): \
         give `--external agent:{agent}` to `hmas run` to leave it to a process of yours"
    )]
    NotExternal {
        /// The agent, from 1.
        agent: usize,
        /// The run's external agents.
        external: String,
    },
    /// Another scenario.
    #[error(
        "agent {agent} was written for the scenario of sha256 {theirs}, but the run executes \
         sha256 {ours}"
    )]
    Scenario {
        /// The agent, from 1.
        agent: usize,
        /// The hash it declares.
        theirs: String,
        /// The run's.
        ours: String,
    },
    /// A text field that is empty, too long or not printable.
    #[error(
        "agent {agent}'s declaration: `{field}` = \"{value}\" must be printable text of 1 to \
         {TEXT_MAX} bytes"
    )]
    Text {
        /// The agent, from 1.
        agent: usize,
        /// The field.
        field: &'static str,
        /// Its value, escaped.
        value: String,
    },
    /// A pid that is no live process.
    #[error("agent {agent}'s declaration names pid {pid}, which is no live process")]
    NoProcess {
        /// The agent, from 1.
        agent: usize,
        /// The pid declared.
        pid: u32,
    },
}

/// Why a process could not claim its agent.
#[derive(Debug, thiserror::Error)]
pub enum ClaimError {
    /// Another process claimed it first.
    #[error(
        "agent {} of run {run} is claimed already{}: one process an agent",
        index + 1,
        by.as_ref().map_or_else(String::new, |d| format!(" by pid {} ({})", d.pid, d.who()))
    )]
    Claimed {
        /// The index.
        index: usize,
        /// The run.
        run: String,
        /// The claimant's declaration, if it could be read.
        by: Option<Box<Declaration>>,
    },
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
}

/// `model.json` (docs/protocol.md, "model.json: what a law needs"): `model` as the run's
/// processes hold it, for a law of another language; `hash` is its scenario text's SHA-256.
pub fn model_json(model: &hmas_model::Model, hash: &[u8; 32]) -> String {
    use hmas_model::obstacle::{Motion, Shape};
    use serde_json::json;
    let v = |p: &hmas_model::Vec3| json!([p.x, p.y, p.z]);
    let vs = |ps: &[hmas_model::Vec3]| ps.iter().map(v).collect::<Vec<_>>();
    let formations = model
        .formations
        .iter()
        .map(|q| json!({"name": q.name, "offsets": vs(&q.offsets), "group_of": q.group_of}));
    let matrices = model.coupling.matrices.iter().map(|m| {
        let rows: Vec<&[f64]> = m.entries.chunks(m.n.max(1)).collect();
        json!({"name": m.name, "rows": rows})
    });
    let variant = match model.coupling.variant {
        hmas_model::scenario::CouplingVariant::RelativePosition => "relative-position",
        hmas_model::scenario::CouplingVariant::FormationError => "formation-error",
    };
    let obstacles = model.obstacles.iter().map(|o| {
        let shape = match &o.shape {
            Shape::Point(p) => json!({ "point": v(p) }),
            Shape::Polygon(ps) => json!({ "polygon": vs(ps) }),
            Shape::Polyhedron { vertices, faces } => {
                json!({"polyhedron": {"vertices": vs(vertices), "faces": faces}})
            }
        };
        let motion = match &o.motion {
            Motion::Static => json!("static"),
            Motion::Velocity(u) => json!({ "velocity": v(u) }),
            Motion::Waypoints { points, speed } => {
                json!({"waypoints": {"points": vs(points), "speed": speed}})
            }
        };
        json!({"name": o.name, "shape": shape, "motion": motion})
    });
    let law = &model.law;
    json!({
        "protocol": PROTOCOL,
        "name": model.name,
        "scenario_sha256": hmas_runtime::agent::hex(hash),
        "dim": model.dim,
        "dt": model.dt,
        "ticks": model.ticks,
        "agents": model.agents(),
        "x0": vs(&model.x0),
        "c": model.c,
        "law": {"s_a": law.s_a, "l_a": law.l_a, "s_r": law.s_r, "l_r": law.l_r},
        "formations": formations.collect::<Vec<_>>(),
        "couplings": {
            "variant": variant,
            "range": model.coupling.range_sq.map(f64::sqrt),
            "matrices": matrices.collect::<Vec<_>>(),
        },
        "avoidance": {
            "enabled": model.avoidance.enabled,
            "rho": model.avoidance.rho,
            "delta": model.avoidance.delta,
        },
        "obstacles": obstacles.collect::<Vec<_>>(),
    })
    .to_string()
}

/// The declaration file of agent index `index` in `dir`.
pub fn declaration_path(dir: &RunDir, index: usize) -> PathBuf {
    dir.root()
        .join(RunDir::DECLARED)
        .join(format!("{}.json", process_name(index)))
}

/// Claims `d.index` in `dir` with the declaration `d`: the whole file is written under a name
/// of this process's, then linked to its name (which fails when the index is claimed), so that
/// no reader ever sees half a declaration and two processes never both hold an index.
pub fn claim(dir: &RunDir, d: &Declaration) -> Result<PathBuf, ClaimError> {
    let io = |path: &Path| {
        let path = path.to_owned();
        move |source| ClaimError::Io { path, source }
    };
    let declared = dir.root().join(RunDir::DECLARED);
    match private_dir(&declared) {
        Err(e) if e.kind() != io::ErrorKind::AlreadyExists => return Err(io(&declared)(e)),
        _ => {}
    }
    let path = declaration_path(dir, d.index);
    let own = declared.join(format!(".{}.json.{}", process_name(d.index), d.pid));
    let text = serde_json::to_string(d).map_err(|e| io(&own)(io::Error::other(e)))?;
    write_private(&own, text.as_bytes()).map_err(io(&own))?;
    let linked = std::fs::hard_link(&own, &path);
    let _ = std::fs::remove_file(&own);
    match linked {
        Ok(()) => Ok(path),
        Err(e) if e.kind() == io::ErrorKind::AlreadyExists => Err(ClaimError::Claimed {
            index: d.index,
            run: d.run.clone(),
            by: read(&path).ok().map(Box::new),
        }),
        Err(e) => Err(io(&path)(e)),
    }
}

/// The declaration in `path`, or why it is none.
pub fn read(path: &Path) -> Result<Declaration, Refusal> {
    let unreadable = |why: String| Refusal::Unreadable {
        agent: index_of(path).map_or(0, |i| i + 1),
        path: path.display().to_string(),
        why,
    };
    let text = std::fs::read_to_string(path).map_err(|e| unreadable(e.to_string()))?;
    let d: Declaration = serde_json::from_str(&text).map_err(|e| unreadable(e.to_string()))?;
    if index_of(path) != Some(d.index) {
        let path = path.display().to_string();
        return Err(Refusal::Misnamed {
            path,
            index: d.index,
        });
    }
    Ok(d)
}

/// The index a declaration file is named for: `agent-1.json` is index 1.
fn index_of(path: &Path) -> Option<usize> {
    let name = path.file_name()?.to_str()?;
    name.strip_prefix("agent-")?
        .strip_suffix(".json")?
        .parse()
        .ok()
}

/// Every declaration file in `dir` (not the ones being written), by index, with what it holds.
pub fn declared(dir: &RunDir) -> Vec<(usize, Result<Declaration, Refusal>)> {
    let Ok(entries) = std::fs::read_dir(dir.root().join(RunDir::DECLARED)) else {
        return Vec::new();
    };
    let mut found: Vec<_> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter_map(|p| index_of(&p).map(|i| (i, read(&p))))
        .collect();
    found.sort_by_key(|(i, _)| *i);
    found
}

/// Leaves `why` in `refused/agent-<index>`, for the process whose claim is refused.
pub fn refuse(dir: &RunDir, index: usize, why: &str) -> io::Result<()> {
    let refused = dir.root().join(RunDir::REFUSED);
    match private_dir(&refused) {
        Err(e) if e.kind() != io::ErrorKind::AlreadyExists => return Err(e),
        _ => {}
    }
    write_private(&refused.join(process_name(index)), why.as_bytes())
}

/// Why `hmas run` refused the claim on agent index `index`, if it did.
pub fn refused(dir: &RunDir, index: usize) -> Option<String> {
    let path = dir.root().join(RunDir::REFUSED).join(process_name(index));
    std::fs::read_to_string(path).ok()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn dir(tag: &str) -> RunDir {
        let root = std::env::temp_dir().join(format!("hmas-external-{tag}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&root);
        private_dir(&root).unwrap();
        RunDir::new(root)
    }

    fn declaration(index: usize) -> Declaration {
        Declaration {
            protocol: PROTOCOL,
            run: "1-00000001".into(),
            index,
            pid: std::process::id(),
            name: "law.py".into(),
            version: "0.1.0".into(),
            language: "python 3.11.7".into(),
            scenario_sha256: "ab".repeat(32),
        }
    }

    #[test]
    fn one_claim_an_index_the_second_is_told_who_holds_it() {
        let dir = dir("claim");
        let d = declaration(1);
        let path = claim(&dir, &d).unwrap();
        assert_eq!(read(&path), Ok(d.clone()));
        let again = claim(
            &dir,
            &Declaration {
                pid: 1,
                ..d.clone()
            },
        )
        .unwrap_err();
        let text = again.to_string();
        assert!(
            text.contains("agent 2 of run 1-00000001 is claimed already"),
            "{text}"
        );
        assert!(text.contains(&format!("pid {}", d.pid)), "{text}");
        let found = declared(&dir);
        assert_eq!(found, vec![(1, Ok(d))]);
        std::fs::remove_dir_all(dir.root()).unwrap();
    }

    #[test]
    fn a_declaration_is_checked_against_its_run() {
        let hash = "ab".repeat(32);
        let run = Expected {
            id: "1-00000001",
            external: &[1],
            scenario_sha256: &hash,
        };
        assert_eq!(declaration(1).check(&run), Ok(()));
        let wrong = |f: fn(&mut Declaration)| {
            let mut d = declaration(1);
            f(&mut d);
            d.check(&run).unwrap_err().to_string()
        };
        let e = wrong(|d| d.protocol = 2);
        assert!(
            e.contains("protocol version 2") && e.contains("version 1"),
            "{e}"
        );
        let e = wrong(|d| d.index = 0);
        assert!(
            e.contains("agent 1 is not external") && e.contains("agent:2"),
            "{e}"
        );
        let e = wrong(|d| d.scenario_sha256 = "cd".repeat(32));
        assert!(e.contains(&"cd".repeat(32)) && e.contains(&hash), "{e}");
        let e = wrong(|d| d.run = "2-00000002".into());
        assert!(e.contains("2-00000002") && e.contains("1-00000001"), "{e}");
        let e = wrong(|d| d.name = "a\u{1b}[2J".into());
        assert!(e.contains("`name`") && e.contains("\\u{1b}"), "{e}");
        let e = wrong(|d| d.pid = u32::MAX);
        assert!(e.contains("no live process"), "{e}");
    }

    #[test]
    fn a_file_that_is_no_declaration_is_named() {
        let dir = dir("bad");
        let declared = dir.root().join(RunDir::DECLARED);
        private_dir(&declared).unwrap();
        std::fs::write(declared.join("agent-2.json"), "{\"protocol\": 1").unwrap();
        let json = serde_json::to_string(&declaration(1)).unwrap();
        std::fs::write(declared.join("agent-3.json"), json).unwrap();
        std::fs::write(declared.join(".agent-4.json.77"), "half").unwrap();
        let found = declared_texts(&dir);
        assert_eq!(found.len(), 2, "{found:?}");
        assert!(found[0].contains("agent 3's declaration"), "{}", found[0]);
        assert!(found[1].contains("declares index 1"), "{}", found[1]);
        refuse(&dir, 2, "because").unwrap();
        assert_eq!(refused(&dir, 2).as_deref(), Some("because"));
        assert_eq!(refused(&dir, 3), None);
        std::fs::remove_dir_all(dir.root()).unwrap();
    }

    /// model.json holds the model's numbers exactly, names resolved to indices.
    #[test]
    fn model_json_is_the_model() {
        let text = std::fs::read_to_string("../scenarios/paper-fig3.toml").unwrap();
        let model = hmas_model::Model::load(&text, "paper-fig3.toml").unwrap();
        let hash = hmas_model::model::scenario_hash(&text);
        let j: serde_json::Value = serde_json::from_str(&model_json(&model, &hash)).unwrap();
        assert_eq!(j["protocol"], 1);
        assert_eq!(j["agents"], 4);
        assert_eq!(j["ticks"], model.ticks);
        assert_eq!(j["law"]["s_a"].as_f64(), Some(8.1));
        let offsets = &j["formations"][0]["offsets"];
        assert_eq!(
            offsets[1][0].as_f64(),
            Some(model.formations[0].offsets[1].x)
        );
        assert_eq!(
            j["couplings"]["matrices"][1]["rows"][0][0].as_f64(),
            Some(-0.9)
        );
        assert_eq!(j["couplings"]["range"], serde_json::Value::Null);
        assert_eq!(j["obstacles"][1]["shape"]["point"][1].as_f64(), Some(15.9));
        assert_eq!(j["obstacles"][0]["motion"], "static");
        assert_eq!(j["scenario_sha256"], hmas_runtime::agent::hex(&hash));
    }

    fn declared_texts(dir: &RunDir) -> Vec<String> {
        declared(dir)
            .into_iter()
            .map(|(_, r)| r.unwrap_err().to_string())
            .collect()
    }
}
