//! A run on iceoryx2: its own prefix and root path, its nodes, and what dead nodes leave.
//!
//! From a run's id (`hmas-plumbing`'s [`Run`]) come
//!
//! * its own iceoryx2 **prefix** `hmas_<id>_` ([`prefix`]): iceoryx2 starts the name of every
//!   file and shared-memory object it creates with the prefix, so two runs never see each
//!   other's services or nodes, and
//! * its own iceoryx2 **root path**, the run's directory `<base>/<id>/`, under which iceoryx2
//!   keeps its file-backed state.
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
//! `services/` directories and the `global_mgmt` segment; the run's creator removes those when
//! the run ends ([`Leftovers`], which `hmas-plumbing` calls). A SIGKILLed process leaves
//! everything; the next run's cleanup removes it. Every one of these names starts with the
//! run's prefix, which is what makes that safe: it only ever touches names that carry the
//! prefix of a run whose creator process is gone.

use std::fs;
use std::path::{Path, PathBuf};

use hmas_plumbing::run::{ours, parse_id};
use hmas_plumbing::Run;
use iceoryx2::config::Config;
use iceoryx2::node::{Node, NodeBuilder, NodeState};
use iceoryx2::prelude::{
    ipc, CallbackProgression, FileName, NodeName, SemanticString, SignalHandlingMode,
};

use crate::BusError;

/// Where POSIX shared memory lives on Linux.
pub const SHM_DIR: &str = "/dev/shm";

/// The iceoryx2 prefix of run `id`, `hmas_<id>_`.
pub fn prefix(id: &str) -> String {
    format!("hmas_{id}_")
}

/// A new iceoryx2 node of `run`, named `name` (e.g. `plant`, `agent-3`).
pub fn node(run: &Run, name: &str) -> Result<Node<ipc::Service>, BusError> {
    let node_name = NodeName::new(name).map_err(|e| BusError::ice("node name", e))?;
    NodeBuilder::new()
        .name(&node_name)
        .config(&config(run.root(), run.id())?)
        // SIGINT/SIGTERM are the process's: see `hmas_plumbing::stop`.
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<ipc::Service>()
        .map_err(|e| BusError::ice("node", e))
}

/// Releases what the run's dead iceoryx2 nodes hold (a killed process's ports, so that a
/// process started in its place finds room in every service); how many were released.
pub fn release_dead_nodes(run: &Run) -> Result<usize, BusError> {
    remove_dead_nodes(&config(run.root(), run.id())?).map(|(removed, _)| removed)
}

/// The names under [`SHM_DIR`] that carry run `id`'s prefix (what the run still holds in
/// shared memory; empty once every node of the run is gone).
pub fn shm_leftovers(id: &str) -> Vec<PathBuf> {
    prefixed_in(Path::new(SHM_DIR), &prefix(id))
}

/// What iceoryx2 keeps of a run outside the files hmas names: the dead nodes' ports under
/// the run's root, and its shared memory.
#[derive(Clone, Copy, Debug, Default)]
pub struct Leftovers;

impl hmas_plumbing::run::Leftovers for Leftovers {
    fn release(&self, id: &str, root: &Path) -> (usize, bool) {
        config(root, id)
            .and_then(|c| remove_dead_nodes(&c))
            .map_or((0, true), |(removed, alive)| (removed, alive > 0))
    }

    fn remove(&self, id: &str) -> usize {
        shm_leftovers(id)
            .into_iter()
            .filter(|p| fs::remove_file(p).is_ok())
            .count()
    }

    fn left(&self, id: &str) -> Vec<PathBuf> {
        shm_leftovers(id)
    }

    fn orphans(&self) -> Vec<String> {
        let mut ids: Vec<String> = prefixed_in(Path::new(SHM_DIR), "hmas_")
            .into_iter()
            .filter(|p| ours(p))
            .filter_map(|p| {
                let name = p.file_name()?.to_string_lossy().into_owned();
                let id = name["hmas_".len()..].split('_').next()?.to_owned();
                parse_id(&id).map(|_| id)
            })
            .collect();
        ids.sort();
        ids.dedup();
        ids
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

/// The iceoryx2 configuration of run `id` rooted at `root`: [`Config::default`] (no config
/// file is read) with the run's root path and prefix, and [`CREATION_TIMEOUT`].
pub fn config(root: &Path, id: &str) -> Result<Config, BusError> {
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
        FileName::new(prefix(id).as_bytes()).map_err(|e| BusError::ice("prefix", e))?;
    config.global.creation_timeout = CREATION_TIMEOUT;
    Ok(config)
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
