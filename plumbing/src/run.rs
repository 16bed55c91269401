//! A run's identity and its directory's life: the run id, the directory `<base>/<id>/` made
//! private for its creator, joined by the run's processes, listed by `hmas ps`, and removed
//! when its creator is gone. What a link keeps for a run outside that directory (iceoryx2's
//! shared memory, its dead nodes) the link removes, through [`Leftovers`], which
//! [`cleanup_stale`] calls for every run it looks at.
//!
//! Every run has a **run id** `<pid>-<hex>` (the pid of the process that created the run, then
//! 32 random bits), e.g. `41237-9f3a0c11`. Its directory holds the files of
//! [`RunDir`](crate::RunDir); a link may keep its own files there too (iceoryx2 keeps its
//! file-backed state under it, as its root path).

use std::fs;
use std::path::{Path, PathBuf};

use crate::run_dir::{private_dir, write_private};
use crate::RunDir;

/// The default base directory of the run directories.
pub const DEFAULT_BASE: &str = "/tmp/hmas";

/// What can go wrong with a run's directory.
#[derive(Debug, thiserror::Error)]
pub enum RunError {
    /// A file operation failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The path operated on.
        path: PathBuf,
        /// The error.
        source: std::io::Error,
    },
    /// A run id that is not `<pid>-<hex>`.
    #[error("`{0}` is not a run id (expected <pid>-<hex>, e.g. 41237-9f3a0c11)")]
    BadRunId(String),
    /// [`Run::join`] of a run that does not exist.
    #[error("no run `{id}` (no directory {})", root.display())]
    NoSuchRun {
        /// The run id.
        id: String,
        /// The directory that is missing.
        root: PathBuf,
    },
}

impl RunError {
    /// The I/O error `e` on `path`.
    pub fn io(path: &Path, e: std::io::Error) -> Self {
        Self::Io {
            path: path.to_owned(),
            source: e,
        }
    }
}

/// Makes `base`, the directory every user's runs live under, if it is not there: like `/tmp`,
/// writable by all with the sticky bit (mode 1777), so that each user can make runs in it and
/// only remove their own. The runs themselves are private ([`private_dir`]).
fn shared_base(base: &Path) -> Result<(), RunError> {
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
            fs::create_dir_all(base).map_err(|e| RunError::io(base, e))?;
            fs::set_permissions(base, shared).map_err(|e| RunError::io(base, e))
        }
    }
}

/// One run: its id, its directory and, for the process that created it, the duty to remove
/// that directory, and what the links keep of the run elsewhere, when it ends.
pub struct Run {
    id: String,
    base: PathBuf,
    dir: RunDir,
    /// The creator's: what to remove at the end besides the directory.
    owner: Option<&'static dyn Leftovers>,
}

impl std::fmt::Debug for Run {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Run")
            .field("id", &self.id)
            .field("root", &self.root())
            .field("owner", &self.owner.is_some())
            .finish()
    }
}

impl Run {
    /// Creates a new run under `base` (usually [`DEFAULT_BASE`]): a fresh id, the directory
    /// `<base>/<id>/` with its owner file ([`RunDir::OWNER`]). The returned run removes that
    /// directory and what `links` keep of the run elsewhere when it is dropped or
    /// [closed](Run::close) (end every process of the run first). Call [`cleanup_stale`]
    /// before, to remove what dead runs left.
    pub fn create(base: &Path, links: &'static dyn Leftovers) -> Result<Run, RunError> {
        let id = new_id();
        let mut run = Self::with_id(base, &id)?;
        shared_base(base)?;
        let root = run.root().to_owned();
        private_dir(&root).map_err(|e| RunError::io(&root, e))?;
        let owner = format!(
            "{} {}\n",
            std::process::id(),
            start_time(std::process::id()).unwrap_or(0)
        );
        let tmp = root.join(".owner.tmp");
        write_private(&tmp, owner.as_bytes()).map_err(|e| RunError::io(&tmp, e))?;
        let dst = run.dir.owner();
        fs::rename(&tmp, &dst).map_err(|e| RunError::io(&dst, e))?;
        run.owner = Some(links);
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
    pub fn join(base: &Path, id: &str) -> Result<Run, RunError> {
        let run = Self::with_id(base, id)?;
        if !run.root().is_dir() {
            return Err(RunError::NoSuchRun {
                id: id.to_owned(),
                root: run.root().to_owned(),
            });
        }
        Ok(run)
    }

    fn with_id(base: &Path, id: &str) -> Result<Run, RunError> {
        if parse_id(id).is_none() {
            return Err(RunError::BadRunId(id.to_owned()));
        }
        Ok(Run {
            id: id.to_owned(),
            base: base.to_owned(),
            dir: RunDir::new(base.join(id)),
            owner: None,
        })
    }

    /// The run id, `<pid>-<hex>`.
    pub fn id(&self) -> &str {
        &self.id
    }

    /// The base directory the run lives under.
    pub fn base(&self) -> &Path {
        &self.base
    }

    /// The run's directory, `<base>/<id>`.
    pub fn root(&self) -> &Path {
        self.dir.root()
    }

    /// The run's directory (the same path) and the files hmas keeps in it.
    pub fn dir(&self) -> &RunDir {
        &self.dir
    }

    /// Whether this process created the run (and removes its directory on drop).
    pub fn is_owner(&self) -> bool {
        self.owner.is_some()
    }

    /// Ends a run this process created, once every process of it has ended: removes what the
    /// links kept of it (a killed process's shared memory too) and its directory. Returns
    /// what could not be removed (nothing, normally).
    pub fn close(mut self) -> Vec<PathBuf> {
        let Some(links) = self.remove() else {
            return Vec::new();
        };
        let mut left = links.left(&self.id);
        if self.root().exists() {
            left.push(self.root().to_owned());
        }
        left
    }

    /// What [`Run::close`] and the drop of the creator's run remove; the links it asked.
    fn remove(&mut self) -> Option<&'static dyn Leftovers> {
        let links = self.owner.take()?;
        links.release(&self.id, self.root());
        let _ = fs::remove_dir_all(self.root());
        links.remove(&self.id);
        Some(links)
    }
}

impl Drop for Run {
    fn drop(&mut self) {
        // A run that was not closed (an early error) goes the same way.
        self.remove();
    }
}

/// What the links keep of a run outside the files hmas names ([`RunDir`]): a link's own
/// files in the run's directory, its shared memory, the ports of its dead processes. The link
/// registry implements it for every link; [`cleanup_stale`] and [`Run::close`] call it.
pub trait Leftovers: Sync {
    /// Releases what the dead processes of run `id` (directory `root`) hold, so that a
    /// process started in their place finds room; how many were released, and whether a
    /// process of the run is still alive as far as the links can tell.
    fn release(&self, id: &str, root: &Path) -> (usize, bool);
    /// Removes what run `id` keeps outside its directory; how many things were removed.
    fn remove(&self, id: &str) -> usize;
    /// What run `id` still keeps outside its directory.
    fn left(&self, id: &str) -> Vec<PathBuf>;
    /// The ids of runs that keep something outside any directory (whose directory is gone).
    fn orphans(&self) -> Vec<String>;
}

/// `<pid>-<hex>` → pid.
pub fn parse_id(id: &str) -> Option<u32> {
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
pub fn start_time(pid: u32) -> Option<u64> {
    let stat = fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces: split after it.
    let rest = &stat[stat.rfind(')')? + 1..];
    rest.split_whitespace().nth(19)?.parse().ok()
}

/// Whether `path` belongs to the user this process runs as: another user's runs are theirs
/// to list and to clean (and their directories are closed to us anyway).
pub fn ours(path: &Path) -> bool {
    use std::os::unix::fs::MetadataExt;
    fs::symlink_metadata(path).is_ok_and(|m| m.uid() == nix::unistd::geteuid().as_raw())
}

/// Whether the process that created run `id` (rooted at `root`) still lives.
pub fn creator_alive(id: &str, root: &Path) -> bool {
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
    /// Dead processes whose ports the links released (those of live runs included).
    pub dead_nodes: usize,
    /// Things the links removed outside the runs' directories (shared memory).
    pub shm_files: usize,
}

/// Removes what dead runs under `base` left behind, at the start of a new run.
///
/// For every run directory `<base>/<id>/` of this user: the links release what the run's dead
/// processes hold ([`Leftovers::release`], which frees their ports in services still in use).
/// When moreover the run's creator process is gone and no process of the run is alive, the
/// run's directory and whatever the links keep of it elsewhere are removed. What the links
/// keep of a run whose directory is already gone is removed when its creator is dead. Live
/// runs are left alone.
pub fn cleanup_stale(base: &Path, links: &dyn Leftovers) -> Result<Cleanup, RunError> {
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
            let (released, alive) = links.release(&id, &root);
            report.dead_nodes += released;
            if !alive && !creator_alive(&id, &root) {
                // Another run starting at the same time may be removing it too (a file gone
                // under this walk fails it): it is an error only if the directory stays.
                if let Err(e) = fs::remove_dir_all(&root).or_else(|_| fs::remove_dir_all(&root)) {
                    if root.exists() {
                        return Err(RunError::io(&root, e));
                    }
                }
                report.shm_files += links.remove(&id);
                report.runs.push(id);
            }
        }
    }
    // What the links keep of runs whose directory is gone (removed by hand, or a base
    // elsewhere).
    for id in links.orphans() {
        if seen.contains(&id) || creator_alive(&id, &base.join(&id)) {
            continue;
        }
        report.shm_files += links.remove(&id);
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
