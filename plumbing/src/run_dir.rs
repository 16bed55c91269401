//! A run's directory, `<base>/<id>/`, and every file hmas keeps in it, named in one place. The
//! run's processes and its supervisor write them; `hmas ps`, `hmas event` and the Python
//! client read them without joining the run's bus. Every directory is its user's alone (0700)
//! and every file too (0600), so another user can neither read nor write a run.
//!
//! | name | written by | holds |
//! | --- | --- | --- |
//! | `owner` | the run's creator | `<pid> <start time>`: whose run it is, alive or not |
//! | `info` | `hmas run` | what it runs ([`RunInfo`]) |
//! | `ready/<process>` | each process, once its ports are up | nothing: the start barrier counts them |
//! | `attached/<process>` | each process but the plant, once it took State(0) | nothing: the plant counts them before State(1) |
//! | `supervisor.sock` | `hmas run` | the socket the processes beat to |
//! | `plant-stats.json` | the plant, at its end | its [`LoopStats`] |
//! | `live-plant.json` | the plant, every second | its figures of the last second, for `hmas top` ([`crate::live::PlantLive`]) |
//! | `live-processes.json` | `hmas run`, five times a second | what it knows of every process, for `hmas top` ([`crate::live::Processes`]) |
//! | `scenario.toml` | `hmas run` | the run's scenario text (a played recording's, which its processes load) |
//! | `view-token` | `hmas run --live` | the live view's secret: a viewer with it may raise events |
//! | `model.json` | `hmas run` | the model as the run's processes hold it, for agents from outside ([`crate::external`]) |
//! | `declared/agent-<i>.json` | an agent from outside | its claim on agent index i ([`crate::external::Declaration`]) |
//! | `refused/agent-<i>` | `hmas run` | why it refused that claim |

use hmas_runtime::LoopStats;
use std::fs;
use std::io::{self, Write};
use std::path::{Path, PathBuf};

/// Creates the directory `path` readable, writable and searchable by its owner only (0700).
pub fn private_dir(path: &Path) -> io::Result<()> {
    use std::os::unix::fs::DirBuilderExt;
    fs::DirBuilder::new().mode(0o700).create(path)
}

/// Writes `bytes` to `path` (replacing it), readable and writable by its owner only (0600).
pub fn write_private(path: &Path, bytes: &[u8]) -> io::Result<()> {
    use std::os::unix::fs::OpenOptionsExt;
    fs::OpenOptions::new()
        .write(true)
        .create(true)
        .truncate(true)
        .mode(0o600)
        .open(path)?
        .write_all(bytes)
}

/// The directory of one run: its path, and the paths and contents of the files in it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RunDir {
    root: PathBuf,
}

impl RunDir {
    /// The file naming the process that created the run.
    pub const OWNER: &'static str = "owner";
    /// The file saying what the run is.
    pub const INFO: &'static str = "info";
    /// The directory of the processes whose ports are up (the start barrier).
    pub const READY: &'static str = "ready";
    /// The directory of the processes that took State(0), every one of their subscribers
    /// then joined to every publisher of the run (the second barrier, before State(1)).
    pub const ATTACHED: &'static str = "attached";
    /// The supervisor's socket.
    pub const SOCKET: &'static str = "supervisor.sock";
    /// The plant's figures.
    pub const STATS: &'static str = "plant-stats.json";
    /// The scenario text of the run (`hmas run` leaves a copy: a played recording's, which
    /// the run's processes load, or the file's, for agents from outside).
    pub const SCENARIO: &'static str = "scenario.toml";

    /// The live view's figures (JSON, written by the recorder).
    pub const VIEW: &'static str = "view-stats.json";

    /// The model as the run's processes hold it (JSON, written by `hmas run` for agents from
    /// outside: docs/protocol.md, "model.json").
    pub const MODEL: &'static str = "model.json";

    /// The claims of agents from outside: `agent-<i>.json`, each a
    /// [`crate::external::Declaration`].
    pub const DECLARED: &'static str = "declared";

    /// Why `hmas run` refused a claim: `agent-<i>`, the reason as text.
    pub const REFUSED: &'static str = "refused";

    /// The live view's secret (written by `hmas run`): a viewer that connects with it in its
    /// URL may raise events; the file is the owner's alone, as the run's directory is.
    pub const VIEW_TOKEN: &'static str = "view-token";

    /// The run directory at `root` (it need not exist yet).
    pub fn new(root: impl Into<PathBuf>) -> Self {
        Self { root: root.into() }
    }

    /// Its path.
    pub fn root(&self) -> &Path {
        &self.root
    }

    /// The path of the owner file.
    pub fn owner(&self) -> PathBuf {
        self.root.join(Self::OWNER)
    }

    /// The path of the supervisor's socket.
    pub fn socket(&self) -> PathBuf {
        self.root.join(Self::SOCKET)
    }

    /// Says that the process `name` has passed `barrier` ([`RunDir::READY`] or
    /// [`RunDir::ATTACHED`]): an empty file in that directory.
    pub fn announce(&self, barrier: &str, name: &str) -> io::Result<PathBuf> {
        let dir = self.root.join(barrier);
        match private_dir(&dir) {
            Err(e) if e.kind() != io::ErrorKind::AlreadyExists => return Err(e),
            _ => {}
        }
        let file = dir.join(name);
        write_private(&file, b"")?;
        Ok(file)
    }

    /// The processes that have said they passed `barrier`, sorted.
    pub fn announced(&self, barrier: &str) -> Vec<String> {
        let mut names: Vec<String> = fs::read_dir(self.root.join(barrier))
            .map(|d| {
                d.filter_map(|e| e.ok())
                    .map(|e| e.file_name().to_string_lossy().into_owned())
                    .collect()
            })
            .unwrap_or_default();
        names.sort();
        names
    }

    /// Writes what the run is.
    pub fn write_info(&self, info: &RunInfo) -> io::Result<()> {
        write_private(&self.root.join(Self::INFO), info.to_text().as_bytes())
    }

    /// What the run is, as far as its info file says (nothing when it has none yet).
    pub fn info(&self) -> RunInfo {
        RunInfo::parse(&fs::read_to_string(self.root.join(Self::INFO)).unwrap_or_default())
    }

    /// Leaves the plant's figures.
    pub fn write_stats(&self, stats: &LoopStats) -> io::Result<()> {
        let text = serde_json::to_string(stats).map_err(io::Error::other)?;
        write_private(&self.root.join(Self::STATS), text.as_bytes())
    }

    /// Leaves the live view's figures, `json`, for `hmas run`.
    pub fn write_view(&self, json: &str) -> io::Result<()> {
        write_private(&self.root.join(Self::VIEW), json.as_bytes())
    }

    /// The live view's figures the recorder left (JSON), if it left them.
    pub fn view(&self) -> Option<String> {
        fs::read_to_string(self.root.join(Self::VIEW)).ok()
    }

    /// Makes the live view's secret: 128 random bits, hex, left in [`RunDir::VIEW_TOKEN`].
    pub fn new_view_token(&self) -> io::Result<String> {
        use std::io::Read;
        let mut bits = [0u8; 16];
        fs::File::open("/dev/urandom")?.read_exact(&mut bits)?;
        let token: String = bits.iter().map(|b| format!("{b:02x}")).collect();
        write_private(&self.root.join(Self::VIEW_TOKEN), token.as_bytes())?;
        Ok(token)
    }

    /// The live view's secret, if `hmas run` made one.
    pub fn view_token(&self) -> Option<String> {
        let token = fs::read_to_string(self.root.join(Self::VIEW_TOKEN)).ok()?;
        Some(token.trim().to_owned()).filter(|t| !t.is_empty())
    }

    /// The figures the plant left, if it left them.
    pub fn stats(&self) -> Option<LoopStats> {
        let text = fs::read_to_string(self.root.join(Self::STATS)).ok()?;
        serde_json::from_str(&text).ok()
    }
}

/// What a run is, as its info file says: `key=value` lines (`scenario`, `agents`, `mode`,
/// `wait`, `link`, `out`, and for agents from outside `protocol`, `external`,
/// `scenario-sha256`, `ticks`: docs/protocol.md, "Finding the run"), read by `hmas ps`,
/// `hmas event`, the Python client and external agents. A key the file lacks is `None` (or
/// empty).
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunInfo {
    /// The scenario file.
    pub scenario: Option<String>,
    /// N.
    pub agents: Option<usize>,
    /// `lockstep` or `realtime`.
    pub mode: Option<String>,
    /// The wait strategy.
    pub wait: Option<String>,
    /// The link the run's processes talk over (`iceoryx2`, `uds`, `zenoh`).
    pub link: Option<String>,
    /// The recording, if the run records.
    pub out: Option<String>,
    /// The version of the agent protocol the run speaks ([`crate::external::PROTOCOL`]).
    pub protocol: Option<u32>,
    /// The agents (indices from 0) that wait for a process from outside, ascending.
    pub external: Vec<usize>,
    /// The SHA-256 of the scenario text, hex.
    pub scenario_sha256: Option<String>,
    /// The horizon K.
    pub ticks: Option<u64>,
}

impl RunInfo {
    /// The file's text.
    fn to_text(&self) -> String {
        let s = |v: &Option<String>| v.clone().unwrap_or_default();
        let n = |v: Option<String>| v.unwrap_or_default();
        let external: Vec<String> = self.external.iter().map(usize::to_string).collect();
        [
            ("scenario", s(&self.scenario)),
            ("agents", n(self.agents.map(|v| v.to_string()))),
            ("mode", s(&self.mode)),
            ("wait", s(&self.wait)),
            ("link", s(&self.link)),
            ("out", s(&self.out)),
            ("protocol", n(self.protocol.map(|v| v.to_string()))),
            ("external", external.join(",")),
            ("scenario-sha256", s(&self.scenario_sha256)),
            ("ticks", n(self.ticks.map(|v| v.to_string()))),
        ]
        .iter()
        .map(|(k, v)| format!("{k}={v}\n"))
        .collect()
    }

    /// The info in `text`; empty values are absent.
    fn parse(text: &str) -> Self {
        let mut info = Self::default();
        for (key, value) in text.lines().filter_map(|l| l.split_once('=')) {
            let value = (!value.is_empty()).then(|| value.to_string());
            match key {
                "scenario" => info.scenario = value,
                "agents" => info.agents = value.and_then(|v| v.parse().ok()),
                "mode" => info.mode = value,
                "wait" => info.wait = value,
                "link" => info.link = value,
                "out" => info.out = value,
                "protocol" => info.protocol = value.and_then(|v| v.parse().ok()),
                "external" => {
                    let v = value.unwrap_or_default();
                    info.external = v.split(',').filter_map(|i| i.parse().ok()).collect();
                }
                "scenario-sha256" => info.scenario_sha256 = value,
                "ticks" => info.ticks = value.and_then(|v| v.parse().ok()),
                _ => {}
            }
        }
        info
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn info_reads_back_what_was_written() {
        let dir = std::env::temp_dir().join(format!("hmas-run-dir-{}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        private_dir(&dir).unwrap();
        let run = RunDir::new(&dir);
        let info = RunInfo {
            scenario: Some("scenarios/paper-fig3.toml".into()),
            agents: Some(4),
            mode: Some("lockstep".into()),
            wait: Some("block".into()),
            link: Some("uds".into()),
            out: None,
            protocol: Some(1),
            external: vec![1, 3],
            scenario_sha256: Some("ab".repeat(32)),
            ticks: Some(30_000),
        };
        run.write_info(&info).unwrap();
        assert_eq!(run.info(), info);
        assert_eq!(run.announced(RunDir::READY), Vec::<String>::new());
        run.announce(RunDir::READY, "plant").unwrap();
        run.announce(RunDir::READY, "agent-0").unwrap();
        run.announce(RunDir::ATTACHED, "agent-0").unwrap();
        assert_eq!(run.announced(RunDir::READY), ["agent-0", "plant"]);
        assert_eq!(run.announced(RunDir::ATTACHED), ["agent-0"]);
        assert_eq!(run.stats(), None);
        let stats = LoopStats {
            ticks: 7,
            ..LoopStats::default()
        };
        run.write_stats(&stats).unwrap();
        assert_eq!(run.stats(), Some(stats));
        use std::os::unix::fs::PermissionsExt;
        for f in [RunDir::INFO, RunDir::STATS, "ready/plant"] {
            let mode = fs::metadata(dir.join(f)).unwrap().permissions().mode() & 0o777;
            assert_eq!(mode, 0o600, "{f}");
        }
        fs::remove_dir_all(&dir).unwrap();
    }
}
