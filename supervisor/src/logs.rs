//! A run's logs: what each child process writes on stderr. The children's stderr used to go
//! straight to the terminal and was lost with it; now it goes through a pipe to a thread of the
//! supervisor, which passes it on to the supervisor's own stderr (the terminal shows what it
//! always showed) and keeps it in the run's directory, one file per process, bounded:
//! `<root>/logs/<process>.log`, which becomes `<process>.log.1` once it holds [`HALF`] bytes
//! (the one before is dropped), so a process keeps at most [`KEEP`] bytes and at least the last
//! [`HALF`]. `hmas logs` reads them while the run goes ([`read`], [`Tail`]); when the run ends
//! they are copied beside its recording, as `F.log` ([`keep`]), since the run's directory goes.

use std::fs::{self, File};
use std::io::{self, Read, Write};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

/// The directory of the logs in a run's root.
pub const DIR: &str = "logs";

/// The most bytes of one process's stderr a run keeps.
pub const KEEP: u64 = 1 << 20;

/// The size at which a process's log file is set aside as `.log.1` and a new one begun.
pub const HALF: u64 = KEEP / 2;

/// The logs of a run could not be kept beside its recording.
#[derive(Debug, thiserror::Error)]
#[error("cannot write {}: {source}", path.display())]
pub struct LogsLost {
    /// The file they were to go to.
    pub path: PathBuf,
    /// Why they could not.
    pub source: io::Error,
}

/// The threads copying a child's stderr, with the run root they write into.
static COPIERS: Mutex<Vec<(PathBuf, JoinHandle<()>)>> = Mutex::new(Vec::new());

/// Starts `command` (the child `name` of the run rooted at `root`) with its stderr kept: a
/// thread passes it on to this process's stderr and into `<root>/logs/<name>.log`, appending
/// (a process started again keeps its file).
pub(crate) fn spawn(mut command: Command, root: &Path, name: &str) -> io::Result<Child> {
    command.stderr(Stdio::piped());
    let mut child = command.spawn()?;
    let Some(stderr) = child.stderr.take() else {
        return Ok(child);
    };
    let log = Log {
        dir: root.join(DIR),
        name: name.to_owned(),
        file: None,
        size: 0,
    };
    let copier = std::thread::Builder::new()
        .name(format!("log-{name}"))
        .spawn(move || log.copy(stderr));
    match copier {
        Ok(handle) => {
            let mut copiers = COPIERS.lock().unwrap_or_else(|p| p.into_inner());
            copiers.push((root.to_owned(), handle));
            Ok(child)
        }
        Err(e) => {
            let _ = child.kill();
            let _ = child.wait();
            Err(e)
        }
    }
}

/// One process's log file, as its copier writes it.
struct Log {
    dir: PathBuf,
    name: String,
    file: Option<File>,
    size: u64,
}

impl Log {
    /// Copies `stderr` to this process's stderr and to the file until the child closes it. A
    /// file that cannot be written loses the log, never the terminal's copy.
    fn copy(mut self, mut stderr: impl Read) {
        let mut buf = [0u8; 8192];
        loop {
            let n = match stderr.read(&mut buf) {
                Ok(0) => return,
                Ok(n) => n,
                Err(e) if e.kind() == io::ErrorKind::Interrupted => continue,
                Err(_) => return,
            };
            // A closed or full terminal must not stop the child, nor the log.
            let _ = io::stderr().write_all(&buf[..n]);
            let _ = self.write(&buf[..n]);
        }
    }

    /// Appends `bytes`, setting the file aside first when it would grow past [`HALF`].
    fn write(&mut self, bytes: &[u8]) -> io::Result<()> {
        let path = self.dir.join(format!("{}.log", self.name));
        if self.file.is_some() && self.size + bytes.len() as u64 > HALF {
            self.file = None;
            fs::rename(&path, self.dir.join(format!("{}.log.1", self.name)))?;
        }
        if self.file.is_none() {
            match hmas_plumbing::run_dir::private_dir(&self.dir) {
                Err(e) if e.kind() != io::ErrorKind::AlreadyExists => return Err(e),
                _ => {}
            }
            use std::os::unix::fs::OpenOptionsExt;
            let file = fs::OpenOptions::new()
                .append(true)
                .create(true)
                .mode(0o600)
                .open(&path)?;
            self.size = file.metadata()?.len();
            self.file = Some(file);
        }
        if let Some(file) = &mut self.file {
            file.write_all(bytes)?;
            self.size += bytes.len() as u64;
        }
        Ok(())
    }
}

/// Where process `name` comes in a run's launch order (plant, coordinator, recorder, agents by
/// index), for listing logs in that order.
fn launch_order(name: &str) -> (usize, usize) {
    match name {
        "plant" => (0, 0),
        "coordinator" => (1, 0),
        "recorder" => (2, 0),
        _ => match name.strip_prefix("agent-").and_then(|i| i.parse().ok()) {
            Some(i) => (3, i),
            None => (4, 0),
        },
    }
}

/// The processes with a log in the run rooted at `root`, in launch order.
fn names(root: &Path) -> Vec<String> {
    let mut names: Vec<String> = fs::read_dir(root.join(DIR))
        .map(|d| {
            d.filter_map(Result::ok)
                .filter_map(|e| {
                    let file = e.file_name().to_string_lossy().into_owned();
                    file.strip_suffix(".log").map(str::to_owned)
                })
                .collect()
        })
        .unwrap_or_default();
    names.sort_by_key(|n| (launch_order(n), n.clone()));
    names
}

/// What every process of the run rooted at `root` has written on stderr (as far as the run
/// keeps it), in launch order: its name and the bytes.
pub fn read(root: &Path) -> Vec<(String, Vec<u8>)> {
    names(root)
        .into_iter()
        .map(|name| {
            let dir = root.join(DIR);
            let mut bytes = fs::read(dir.join(format!("{name}.log.1"))).unwrap_or_default();
            bytes.extend(fs::read(dir.join(format!("{name}.log"))).unwrap_or_default());
            (name, bytes)
        })
        .collect()
}

/// Follows the logs of a live run (`hmas logs --follow`): each [`Tail::poll`] gives what the
/// processes wrote since the last one, including a file set aside meanwhile.
pub struct Tail {
    root: PathBuf,
    /// Per process: the identity (device, inode) of the file read, and how far.
    read: std::collections::BTreeMap<String, ((u64, u64), u64)>,
}

impl Tail {
    /// Follows the run rooted at `root` from the start of what it keeps.
    pub fn new(root: &Path) -> Self {
        Self {
            root: root.to_owned(),
            read: Default::default(),
        }
    }

    /// What each process wrote since the last poll, in launch order (those that wrote nothing
    /// left out).
    pub fn poll(&mut self) -> Vec<(String, Vec<u8>)> {
        use std::os::unix::fs::MetadataExt;
        let dir = self.root.join(DIR);
        let mut out = Vec::new();
        for name in names(&self.root) {
            let current = dir.join(format!("{name}.log"));
            let old = dir.join(format!("{name}.log.1"));
            let id = |p: &Path| fs::metadata(p).ok().map(|m| (m.dev(), m.ino()));
            let mut bytes = Vec::new();
            let now = id(&current);
            let got = match (self.read.get(&name).copied(), now) {
                // The same file: what was added.
                (Some((seen, at)), Some(now)) if seen == now => {
                    let got = from(&current, at);
                    (at + got.len() as u64, got)
                }
                // Set aside since: the rest of it, then the new file.
                (Some((seen, at)), _) => {
                    if id(&old) == Some(seen) {
                        bytes.extend(from(&old, at));
                    }
                    let got = from(&current, 0);
                    (got.len() as u64, got)
                }
                // New to us: all that is kept.
                (None, _) => {
                    bytes.extend(from(&old, 0));
                    let got = from(&current, 0);
                    (got.len() as u64, got)
                }
            };
            let (at, got) = got;
            bytes.extend(got);
            if let Some(now) = now {
                self.read.insert(name.clone(), (now, at));
            }
            if !bytes.is_empty() {
                out.push((name, bytes));
            }
        }
        out
    }
}

/// The bytes of `path` from `offset` on (none when it is missing).
fn from(path: &Path, offset: u64) -> Vec<u8> {
    use std::io::Seek;
    let mut bytes = Vec::new();
    if let Ok(mut f) = File::open(path) {
        if f.seek(io::SeekFrom::Start(offset)).is_ok() {
            let _ = f.read_to_end(&mut bytes);
        }
    }
    bytes
}

/// The log file kept beside the recording `out`: `out` with `.log` appended
/// (`run.mcap.log`).
pub fn beside(out: &Path) -> PathBuf {
    let mut name = out.as_os_str().to_owned();
    name.push(".log");
    PathBuf::from(name)
}

/// `bytes` of process `name` as lines of a combined log: each line prefixed `name: `.
pub fn prefixed(name: &str, bytes: &[u8]) -> Vec<u8> {
    let mut out = Vec::with_capacity(bytes.len() + 16);
    for line in bytes.split_inclusive(|&b| b == b'\n') {
        out.extend_from_slice(name.as_bytes());
        out.extend_from_slice(b": ");
        out.extend_from_slice(line);
        if !line.ends_with(b"\n") {
            out.push(b'\n');
        }
    }
    out
}

/// The error process `name` of the run rooted at `root` ended with: its last line on stderr
/// if that is one (`hmas-bridge[a]: error: host b left the run …`), once its copier has
/// drained the pipe (200 ms at most).
pub(crate) fn last_words(root: &Path, name: &str) -> Option<String> {
    let thread = format!("log-{name}");
    let deadline = Instant::now() + Duration::from_millis(200);
    let copying = || {
        let copiers = COPIERS.lock().unwrap_or_else(|p| p.into_inner());
        copiers.iter().any(|(r, h)| {
            r == root && h.thread().name() == Some(thread.as_str()) && !h.is_finished()
        })
    };
    while copying() && Instant::now() < deadline {
        std::thread::sleep(Duration::from_millis(2));
    }
    let bytes = fs::read(root.join(DIR).join(format!("{name}.log"))).ok()?;
    let text = String::from_utf8_lossy(&bytes);
    let line = text.lines().rev().find(|l| !l.trim().is_empty())?;
    line.contains(": error: ").then(|| line.trim().to_owned())
}

/// At the end of the run rooted at `root` (every child has ended): waits for the copiers to
/// drain the children's last words (a second at most), then, when the run recorded to `out`,
/// writes every process's log into [`beside`]`(out)`, each line prefixed with the process's
/// name, in launch order. The file written, or why it could not be.
pub(crate) fn keep(root: &Path, out: Option<&Path>) -> Option<Result<PathBuf, LogsLost>> {
    let mine: Vec<JoinHandle<()>> = {
        let mut copiers = COPIERS.lock().unwrap_or_else(|p| p.into_inner());
        let (mine, others) = copiers.drain(..).partition(|(r, _)| r == root);
        *copiers = others;
        mine.into_iter().map(|(_, h)| h).collect()
    };
    let deadline = Instant::now() + Duration::from_secs(1);
    for h in mine {
        while !h.is_finished() && Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(5));
        }
        if h.is_finished() {
            let _ = h.join();
        }
    }
    let path = beside(out?);
    let mut text = Vec::new();
    for (name, bytes) in read(root) {
        text.extend(prefixed(&name, &bytes));
    }
    Some(
        fs::write(&path, text)
            .map(|()| path.clone())
            .map_err(|source| LogsLost { path, source }),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scratch(tag: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("hmas-logs-{tag}-{}", std::process::id()));
        let _ = fs::remove_dir_all(&d);
        fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn a_log_keeps_at_most_keep_bytes_and_at_least_the_last_half() {
        let root = scratch("bound");
        let mut log = Log {
            dir: root.join(DIR),
            name: "agent-1".into(),
            file: None,
            size: 0,
        };
        let line = |i: u32| format!("line {i:07}\n");
        let mut tail = Tail::new(&root);
        let mut followed = Vec::new();
        for i in 0..200_000 {
            log.write(line(i).as_bytes()).unwrap();
            if i % 10_000 == 0 {
                followed.extend(tail.poll().into_iter().flat_map(|(_, b)| b));
            }
        }
        followed.extend(tail.poll().into_iter().flat_map(|(_, b)| b));
        let [(name, kept)] = read(&root).try_into().unwrap();
        assert_eq!(name, "agent-1");
        assert!(
            kept.len() as u64 <= KEEP && kept.len() as u64 >= HALF,
            "{}",
            kept.len()
        );
        let text = String::from_utf8(kept).unwrap();
        assert!(text.ends_with(&line(199_999)));
        // Whole lines, in order, up to the last.
        let numbers: Vec<u32> = text
            .lines()
            .map(|l| l.strip_prefix("line ").unwrap().parse().unwrap())
            .collect();
        assert!(numbers.windows(2).all(|w| w[1] == w[0] + 1));
        // Following while the file was set aside twice over lost nothing it was given in time.
        let followed = String::from_utf8(followed).unwrap();
        assert!(followed.ends_with(&line(199_999)));
        assert!(followed.len() > text.len());
    }

    #[test]
    fn lines_are_prefixed_with_their_process_and_listed_in_launch_order() {
        assert_eq!(prefixed("plant", b"a\nb"), b"plant: a\nplant: b\n".to_vec());
        let root = scratch("order");
        fs::create_dir_all(root.join(DIR)).unwrap();
        for name in ["agent-10", "agent-2", "recorder", "plant"] {
            fs::write(root.join(DIR).join(format!("{name}.log")), name).unwrap();
        }
        let names: Vec<String> = read(&root).into_iter().map(|(n, _)| n).collect();
        assert_eq!(names, ["plant", "recorder", "agent-2", "agent-10"]);
        assert_eq!(beside(Path::new("out/r.mcap")), Path::new("out/r.mcap.log"));
    }
}
