//! Per-run isolation and the cleanup of what dead runs left behind.
//!
//! Every run has a **run id** `<pid>-<hex>` (the pid of the process that created the run, then
//! 32 random bits), e.g. `41237-9f3a0c11`, and from it
//!
//! * its own iceoryx2 **prefix** `hmas_<id>_` ([`Run::prefix`]): iceoryx2 starts the name of
//!   every file and shared-memory object it creates with the prefix, so two runs never see
//!   each other's services or nodes, and
//! * its own iceoryx2 **root path** `<base>/<id>/` ([`Run::root`], the base is
//!   [`DEFAULT_BASE`] = `/tmp/hmas` unless chosen otherwise), under which iceoryx2 keeps its
//!   file-backed state.
//!
//! What iceoryx2 0.10 creates for a run (seen with `ls` during and after
//! `examples/ping_pong.rs`; `<h>` is a hash, `<id>` a node, port or service id):
//!
//! * under the root path: `nodes/<prefix><node id>.node_monitor` (+ `…_context`,
//!   `…_owner_lock`: the lock whose holder being gone marks the node dead),
//!   `nodes/<node id>/<prefix>node.details`, `nodes/<node id>/<prefix><h>.service_tag` (one per
//!   service the node opened), `nodes/<node id>/<prefix><id>.port_tag` (one per port),
//!   `services/<prefix><h>.service` (static service config) and `<prefix><id>.event` (a
//!   listener's socket);
//! * in `/dev/shm` (POSIX shared memory, whatever the root path):
//!   `<prefix><h>_<id>.dynamic` (dynamic service config), `<prefix><h>_<id>.data` (a
//!   publisher's data segment), `<prefix><h>_<id>_<id>.connection` (a publisher→subscriber
//!   queue), `<prefix><h>_<id>.event_mgmt` (a listener), and
//!   `<prefix><h>_node.0_10_0.global_mgmt`, the per-prefix node counter: a *persistent*
//!   segment that iceoryx2 never removes, not even when the last node ends.
//!
//! When every node ends cleanly iceoryx2 removes all of it except the empty `nodes/` and
//! `services/` directories and the `global_mgmt` segment; the owner's [`Run`] removes those
//! on drop. A SIGKILLed process leaves everything; [`cleanup_stale`] removes it.
//!
//! Every one of these names starts with the run's prefix, which is what makes
//! [`cleanup_stale`] safe: it only ever touches names that carry the prefix of a run whose
//! creator process is gone.

use std::fs;
use std::path::{Path, PathBuf};

use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::prelude::{
    ipc, CallbackProgression, FileName, NodeName, SemanticString, SignalHandlingMode,
};

use crate::BusError;
use hmas_runtime::run_dir::{private_dir, write_private};
use hmas_runtime::RunDir;

/// The default base directory of the per-run root paths.
pub const DEFAULT_BASE: &str = "/tmp/hmas";

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// Makes `base`, the directory every user's runs live under, if it is not there: like `/tmp`,
/// writable by all with the sticky bit (mode 1777), so that each user can make runs in it and
/// only remove their own. The runs themselves are private ([`private_dir`]).
fn shared_base(base: &Path) -> Result<(), BusError> {
    use std::os::unix::fs::{MetadataExt, PermissionsExt};
    let shared = fs::Permissions::from_mode(0o1777);
    match fs::metadata(base) {
        // An older hmas made it 0755: open it up if it is ours (best effort).
        Ok(m) if m.is_dir() => {
            if m.uid() == nix::unistd::geteuid().as_raw() && m.mode() & 0o7777 != 0o1777 {
                let _ = fs::set_permissions(base, shared);
            }
            Ok(())
        }
        _ => {
            fs::create_dir_all(base).map_err(|e| BusError::io(base, e))?;
            fs::set_permissions(base, shared).map_err(|e| BusError::io(base, e))
        }
    }
}

/// One run: its id, its iceoryx2 configuration (prefix and root path) and, for the process
/// that created it, the duty to remove its root path when it ends.
#[derive(Debug)]
pub struct Run {
    id: String,
    base: PathBuf,
    dir: RunDir,
    config: Config,
    owner: bool,
}

impl Run {
    /// Creates a new run under `base` (usually [`DEFAULT_BASE`]): a fresh id, the directory
    /// `<base>/<id>/` with its owner file ([`RunDir::OWNER`]). The returned run removes that directory when
    /// dropped (drop every iceoryx2 node of the run first). Call [`cleanup_stale`] before,
    /// to remove what dead runs left.
    pub fn create(base: &Path) -> Result<Run, BusError> {
        let id = new_id();
        let mut run = Self::with_id(base, &id)?;
        shared_base(base)?;
        let root = run.root().to_owned();
        private_dir(&root).map_err(|e| BusError::io(&root, e))?;
        let owner = format!(
            "{} {}\n",
            std::process::id(),
            start_time(std::process::id()).unwrap_or(0)
        );
        let tmp = root.join(".owner.tmp");
        write_private(&tmp, owner.as_bytes()).map_err(|e| BusError::io(&tmp, e))?;
        let dst = run.dir.owner();
        fs::rename(&tmp, &dst).map_err(|e| BusError::io(&dst, e))?;
        run.owner = true;
        Ok(run)
    }

    /// The uid of the user this run belongs to, if that is not the user this process runs as
    /// (the run's files are closed to this process then).
    pub fn foreign_owner(&self) -> Option<u32> {
        use std::os::unix::fs::MetadataExt;
        let uid = fs::symlink_metadata(self.root()).ok()?.uid();
        (uid != nix::unistd::geteuid().as_raw()).then_some(uid)
    }

    /// Joins the existing run `id` under `base` (a process started by the run's launcher,
    /// which passes it the id). The run's directory is left in place when dropped.
    pub fn join(base: &Path, id: &str) -> Result<Run, BusError> {
        let run = Self::with_id(base, id)?;
        if !run.root().is_dir() {
            return Err(BusError::NoSuchRun {
                id: id.to_owned(),
                root: run.root().to_owned(),
            });
        }
        Ok(run)
    }

    fn with_id(base: &Path, id: &str) -> Result<Run, BusError> {
        if parse_id(id).is_none() {
            return Err(BusError::BadRunId(id.to_owned()));
        }
        let root = base.join(id);
        let config = config_for(&root, &prefix_of(id))?;
        Ok(Run {
            id: id.to_owned(),
            base: base.to_owned(),
            dir: RunDir::new(root),
            config,
            owner: false,
        })
    }

    /// The run id, `<pid>-<hex>`.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The iceoryx2 prefix of the run, `hmas_<id>_`.
    pub fn prefix(&self) -> String {
        prefix_of(&self.id)
    }

    /// The base directory the run lives under.
    pub fn base(&self) -> &Path {
        &self.base
    }

    /// The run's iceoryx2 root path, `<base>/<id>`.
    pub fn root(&self) -> &Path {
        self.dir.root()
    }

    /// The run's directory (the same path) and the files hmas keeps in it.
    pub fn dir(&self) -> &RunDir {
        &self.dir
    }

    /// The run's iceoryx2 configuration: the defaults, with the run's prefix and root path.
    pub fn config(&self) -> &Config {
        &self.config
    }

    /// Whether this process created the run (and removes its directory on drop).
    pub fn is_owner(&self) -> bool {
        self.owner
    }

    /// A new iceoryx2 node of this run, named `name` (e.g. `plant`, `agent-3`).
    pub fn node(&self, name: &str) -> Result<Node<ipc::Service>, BusError> {
        let node_name = NodeName::new(name).map_err(|e| BusError::ice("node name", e))?;
        NodeBuilder::new()
            .name(&node_name)
            .config(&self.config)
            // SIGINT/SIGTERM are ours: see `wait::handle_termination`.
            .signal_handling_mode(SignalHandlingMode::Disabled)
            .create::<ipc::Service>()
            .map_err(|e| BusError::ice("node", e))
    }

    /// Releases what the run's dead iceoryx2 nodes hold (a killed process's ports, so that a
    /// process started in its place finds room in every service); how many were released.
    pub fn release_dead_nodes(&self) -> Result<usize, BusError> {
        remove_dead_nodes(&self.config).map(|(removed, _)| removed)
    }

    /// The names under [`SHM_DIR`] that carry this run's prefix (what the run still holds in
    /// shared memory; empty once every node of the run is gone).
    pub fn shm_leftovers(&self) -> Vec<PathBuf> {
        prefixed_in(Path::new(SHM_DIR), &self.prefix())
    }
}

impl Run {
    /// Ends a run this process created, once every process of it has ended: removes what
    /// their iceoryx2 nodes left (a killed process's too), the run's shared memory and its
    /// root path. Returns what could not be removed (nothing, normally).
    pub fn close(mut self) -> Vec<PathBuf> {
        self.remove();
        let mut left = self.shm_leftovers();
        if self.root().exists() {
            left.push(self.root().to_owned());
        }
        left
    }

    /// What [`Run::close`] and the drop of an owner remove.
    fn remove(&mut self) {
        if std::mem::take(&mut self.owner) {
            let _ = remove_dead_nodes(&self.config);
            let _ = fs::remove_dir_all(self.root());
            for p in self.shm_leftovers() {
                let _ = fs::remove_file(p);
            }
        }
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        // Whatever a node of this process left (none if all were dropped first).
        self.remove();
    }
}

/// Sets iceoryx2's process-wide configuration to its defaults, quietly: hmas gives every node
/// its own configuration, but iceoryx2 0.10 still reads the global one in places (cleaning a
/// dead node), and the first read warns "No config file was loaded" on stderr. The log level
/// goes back to iceoryx2's default, `Info`, which hmas never changes.
fn quiet_global_config() {
    use iceoryx2::prelude::{set_log_level, LogLevel};
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        set_log_level(LogLevel::Error);
        let _ = Config::global_config();
        set_log_level(LogLevel::Info);
    });
}

/// How long a process opening a service waits for another that is creating it
/// (`global.creation_timeout`; iceoryx2's default is 1 s). On two CPUs with eight runs
/// starting at once an agent opening `control.ready` while the plant created it met
/// `DoesNotExist` after that second; a run's processes start together, so they wait longer.
const CREATION_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(5);

/// The iceoryx2 configuration of a run: [`Config::default`] (no config file is read) with the
/// given root path and prefix, and [`CREATION_TIMEOUT`].
fn config_for(root: &Path, prefix: &str) -> Result<Config, BusError> {
    quiet_global_config();
    let mut config = Config::default();
    let mut root_str = root.to_string_lossy().into_owned();
    if !root_str.ends_with('/') {
        root_str.push('/');
    }
    let root_path = iceoryx2::prelude::Path::new(root_str.as_bytes())
        .map_err(|e| BusError::ice("root path", e))?;
    config.global.set_root_path(&root_path);
    config.global.prefix =
        FileName::new(prefix.as_bytes()).map_err(|e| BusError::ice("prefix", e))?;
    config.global.creation_timeout = CREATION_TIMEOUT;
    Ok(config)
}

fn prefix_of(id: &str) -> String {
    format!("hmas_{id}_")
}

/// `<pid>-<hex>` → pid.
fn parse_id(id: &str) -> Option<u32> {
    let (pid, rand) = id.split_once('-')?;
    let ok = !rand.is_empty() && rand.len() <= 16 && rand.bytes().all(|b| b.is_ascii_hexdigit());
    if !ok || pid.is_empty() || !pid.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    pid.parse().ok()
}

fn new_id() -> String {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    h.write_u128(
        std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0),
    );
    format!("{}-{:08x}", std::process::id(), h.finish() as u32)
}

/// The start time of process `pid` (field 22 of `/proc/<pid>/stat`), `None` when it is gone.
fn start_time(pid: u32) -> Option<u64> {
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// Whether the process that created run `id` (rooted at `root`) still lives.
/// Whether `path` belongs to the user this process runs as: another user's runs are theirs
/// to list and to clean (and their directories are closed to us anyway).
fn ours(path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    fs::symlink_metadata(path).is_ok_and(|m| m.uid() == nix::unistd::geteuid().as_raw())
}

fn creator_alive(id: &str, root: &Path) -> bool {
    let Some(pid) = parse_id(id) else {
        return false;
    };
    let Some(now) = start_time(pid) else {
        return false;
    };
    match fs::read_to_string(RunDir::new(root).owner()) {
        Ok(s) => {
            let mut it = s.split_whitespace();
            let same_pid = it.next().and_then(|p| p.parse::<u32>().ok()) == Some(pid);
            let t = it.next().and_then(|t| t.parse::<u64>().ok());
            // A recorded start time of 0 means "unknown": trust the pid alone.
            same_pid && (t == Some(0) || t == Some(now))
        }
        // No owner file (yet, or the directory is gone): the pid alone decides.
        Err(_) => true,
    }
}

fn prefixed_in(dir: &Path, prefix: &str) -> Vec<PathBuf> {
    let Ok(rd) = fs::read_dir(dir) else {
        return Vec::new();
    };
    rd.filter_map(|e| e.ok())
        .filter(|e| e.file_name().to_string_lossy().starts_with(prefix))
        .map(|e| e.path())
        .collect()
}

/// Removes the stale resources of every dead iceoryx2 node under `config`; returns
/// `(removed, alive)`.
fn remove_dead_nodes(config: &Config) -> Result<(usize, usize), BusError> {
    let mut dead = Vec::new();
    let mut alive = 0;
    Node::<ipc::Service>::list(config, |state| {
        match state {
            NodeState::Dead(view) => dead.push(view),
            NodeState::Alive(_) => alive += 1,
            // Another user's node, or one half created: leave it to its owner.
            NodeState::Inaccessible(_) | NodeState::Undefined(_) => alive += 1,
        }
        CallbackProgression::Continue
    })
    .map_err(|e| BusError::ice("node list", e))?;
    let mut removed = 0;
    for view in dead {
        if view.try_remove_stale_resources().is_ok() {
            removed += 1;
        }
    }
    Ok((removed, alive))
}

/// The ids of the live runs under `base` that belong to this user (their creator process
/// still runs), sorted.
pub fn live_runs(base: &Path) -> Vec<String> {
    let Ok(rd) = fs::read_dir(base) else {
        return Vec::new();
    };
    let mut ids: Vec<String> = rd
        .filter_map(|e| e.ok())
        .filter(|e| e.path().is_dir())
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|id| {
            let root = base.join(id);
            parse_id(id).is_some() && ours(&root) && creator_alive(id, &root)
        })
        .collect();
    ids.sort();
    ids
}

/// What [`cleanup_stale`] removed.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Cleanup {
    /// The ids of the dead runs whose files were removed.
    pub runs: Vec<String>,
    /// Dead iceoryx2 nodes whose stale resources were removed (dead nodes of live runs
    /// included).
    pub dead_nodes: usize,
    /// Files removed under [`SHM_DIR`] (after the iceoryx2 cleanup).
    pub shm_files: usize,
}

/// Removes what dead runs under `base` left behind, at the start of a new run.
///
/// For every run directory `<base>/<id>/`: dead iceoryx2 nodes of that run are cleaned up
/// through iceoryx2 (`Node::list` under the run's config, `DeadNodeView::
/// try_remove_stale_resources`), which also releases their ports in services still in use.
/// When moreover the run's creator process is gone and no node of the run is alive, the run
/// directory and every `/dev/shm/hmas_<id>_*` object are removed. Shared memory of a run whose
/// directory is already gone is removed when its creator is dead. Live runs are left alone.
pub fn cleanup_stale(base: &Path) -> Result<Cleanup, BusError> {
    let mut report = Cleanup::default();
    let mut seen = std::collections::HashSet::new();
    if let Ok(rd) = fs::read_dir(base) {
        for entry in rd.filter_map(|e| e.ok()) {
            let id = entry.file_name().to_string_lossy().into_owned();
            if parse_id(&id).is_none() || !entry.path().is_dir() {
                continue;
            }
            seen.insert(id.clone());
            if !ours(&entry.path()) {
                continue;
            }
            let root = entry.path();
            let config = config_for(&root, &prefix_of(&id))?;
            let (removed, alive) = remove_dead_nodes(&config).unwrap_or((0, 1));
            report.dead_nodes += removed;
            if alive == 0 && !creator_alive(&id, &root) {
                // Another run starting at the same time may be removing it too (a file gone
                // under this walk fails it): it is an error only if the directory stays.
                if let Err(e) = fs::remove_dir_all(&root).or_else(|_| fs::remove_dir_all(&root)) {
                    if root.exists() {
                        return Err(BusError::io(&root, e));
                    }
                }
                for p in prefixed_in(Path::new(SHM_DIR), &prefix_of(&id)) {
                    if fs::remove_file(&p).is_ok() {
                        report.shm_files += 1;
                    }
                }
                report.runs.push(id);
            }
        }
    }
    // Shared memory whose run directory is gone (removed by hand, or a base elsewhere).
    let mut orphans = std::collections::BTreeMap::<String, Vec<PathBuf>>::new();
    for p in prefixed_in(Path::new(SHM_DIR), "hmas_") {
        let name = p
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let Some(id) = name["hmas_".len()..].split('_').next() else {
            continue;
        };
        if parse_id(id).is_some() && !seen.contains(id) && ours(&p) {
            orphans.entry(id.to_owned()).or_default().push(p);
        }
    }
    for (id, files) in orphans {
        if creator_alive(&id, &base.join(&id)) {
            continue;
        }
        for p in files {
            if fs::remove_file(&p).is_ok() {
                report.shm_files += 1;
            }
        }
        report.runs.push(id);
    }
    Ok(report)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ids_parse() {
        assert_eq!(parse_id("41237-9f3a0c11"), Some(41237));
        for bad in ["", "x-1", "12-", "-ab", "12-xyz", "12_ab"] {
            assert_eq!(parse_id(bad), None, "{bad}");
        }
        let id = new_id();
        assert_eq!(parse_id(&id), Some(std::process::id()), "{id}");
    }

    #[test]
    fn own_process_is_alive() {
        assert!(start_time(std::process::id()).is_some());
        let id = format!("{}-0", std::process::id());
        assert!(creator_alive(&id, Path::new("/nonexistent")));
        // pid 0 never names a process in /proc.
        assert!(!creator_alive("0-0", Path::new("/nonexistent")));
    }
}
