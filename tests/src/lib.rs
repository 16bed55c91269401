//! Shared helpers of the integration tests in `tests/tests/`: they run the real `hmas`
//! binary (built beside the test executables by `cargo build --workspace`) on the shipped
//! scenarios.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, ExitStatus, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// The workspace root.
pub fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .expect("tests/ sits in the workspace")
        .to_path_buf()
}

/// A fresh directory for the files of test `tag` of suite `suite`, under the system's
/// temporary directory and apart from other test processes.
pub fn out_dir(suite: &str, tag: &str) -> PathBuf {
    let d = std::env::temp_dir().join(format!("hmas-{suite}-{tag}-{}", std::process::id()));
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// A shipped scenario file.
pub fn scenario(name: &str) -> PathBuf {
    root().join("scenarios").join(name)
}

/// paper-fig3 cut to its first `seconds` of simulated time, written into `dir` (as
/// `fig3-<seconds>s.toml`): its path.
pub fn short_fig3(dir: &std::path::Path, seconds: f64) -> PathBuf {
    let text = std::fs::read_to_string(scenario("paper-fig3.toml")).expect("paper-fig3 reads");
    assert!(
        text.contains("duration = 30.0"),
        "paper-fig3's duration changed"
    );
    let text = text.replace("duration = 30.0", &format!("duration = {seconds:?}"));
    let path = dir.join(format!("fig3-{seconds}s.toml"));
    std::fs::write(&path, text).expect("the short scenario is written");
    path
}

/// The `hmas` binary of the same build profile as the running test.
pub fn hmas_bin() -> PathBuf {
    let exe = std::env::current_exe().expect("the test knows where it runs");
    let profile_dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .expect("tests run from target/<profile>/deps");
    let bin = profile_dir.join("hmas");
    assert!(
        bin.exists(),
        "{} is missing: run `cargo build --workspace --bins` first (scripts/test does)",
        bin.display()
    );
    bin
}

/// The example agent of the `hmas-agent` crate (`agent/examples/saturated.rs`), an agent
/// from outside (docs/protocol.md), built beside the tests by `cargo test`.
pub fn example_agent() -> PathBuf {
    let bin = hmas_bin().with_file_name("examples").join("saturated");
    assert!(
        bin.exists(),
        "{} is missing (cargo test builds examples)",
        bin.display()
    );
    bin
}

/// Runs `hmas ARGS…` and returns its output.
pub fn hmas(args: &[&str]) -> Output {
    Command::new(hmas_bin())
        .args(args)
        .output()
        .expect("hmas starts")
}

/// One recorded message: sequence, log time, publish time and body.
pub type Recorded = (u32, u64, u64, Vec<u8>);

/// Every message on `topic` of the recording `path`, in file order (every CRC checked).
pub fn recorded(path: &std::path::Path, topic: &str) -> Vec<Recorded> {
    let rec = hmas_format::Recording::open(path).expect("the recording opens");
    let mut out = Vec::new();
    rec.scan(|m| {
        if m.channel.topic == topic {
            let h = m.header;
            out.push((h.sequence, h.log_time, h.publish_time, m.data.to_vec()));
        }
        Ok(())
    })
    .expect("the recording reads");
    out
}

/// A live `hmas run`, its run id read from its first line, the rest of stderr collected.
pub struct Running {
    /// The `hmas run` process.
    pub child: Child,
    /// Its run id.
    pub id: String,
    lines: mpsc::Receiver<String>,
}

impl Running {
    /// Starts `hmas run ARGS…` and reads its run id.
    pub fn start(args: &[&str]) -> Running {
        Self::command(&["run"], args)
    }

    /// Starts `hmas replay play ARGS…` and reads its run id.
    pub fn play(args: &[&str]) -> Running {
        Self::command(&["replay", "play"], args)
    }

    /// Starts `hmas COMMAND… ARGS…`, a command that makes a run, and reads its run id.
    fn command(command: &[&str], args: &[&str]) -> Running {
        let mut child = Command::new(hmas_bin())
            .args(command)
            .args(args)
            .stderr(Stdio::piped())
            .stdout(Stdio::null())
            .spawn()
            .unwrap();
        let (tx, lines) = mpsc::channel();
        let stderr = child.stderr.take().unwrap();
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines().map_while(Result::ok) {
                let _ = tx.send(line);
            }
        });
        let first = lines
            .recv_timeout(Duration::from_secs(30))
            .expect("the command prints its run id first");
        let id = first
            .strip_prefix("hmas: run ")
            .and_then(|r| r.split_whitespace().next())
            .unwrap_or_else(|| panic!("no run id in `{first}`"))
            .to_owned();
        Running { child, id, lines }
    }

    /// Waits for the end; the exit status and everything printed after the first line.
    pub fn finish(mut self) -> (ExitStatus, String) {
        let status = self.child.wait().unwrap();
        let text: Vec<String> = self.lines.iter().collect();
        (status, text.join("\n"))
    }

    /// The pid of the process of this run whose command line holds every one of `words`.
    pub fn pid_of(&self, words: &[&str]) -> Option<i32> {
        processes_of(&self.id)
            .into_iter()
            .find(|(_, cmd)| words.iter().all(|w| cmd.contains(w)))
            .map(|(pid, _)| pid)
    }
}

/// Processes whose command line mentions run `id`: pid and command line.
pub fn processes_of(id: &str) -> Vec<(i32, String)> {
    let mut out = Vec::new();
    for e in std::fs::read_dir("/proc").unwrap().flatten() {
        let Ok(pid) = e.file_name().to_string_lossy().parse::<i32>() else {
            continue;
        };
        let Ok(cmd) = std::fs::read(e.path().join("cmdline")) else {
            continue;
        };
        let cmd = String::from_utf8_lossy(&cmd).replace('\0', " ");
        if cmd.contains(id) {
            out.push((pid, cmd));
        }
    }
    out
}

/// Nothing of run `id` is left: no shared memory, no run directory, no process.
pub fn assert_nothing_left(id: &str) {
    let prefix = format!("hmas_{id}_");
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .filter(|n| n.starts_with(&prefix))
        .collect();
    assert!(shm.is_empty(), "run {id} left in /dev/shm: {shm:?}");
    let root = Path::new("/tmp/hmas").join(id);
    assert!(!root.exists(), "run {id} left {}", root.display());
    let procs = processes_of(id);
    assert!(procs.is_empty(), "run {id} left processes: {procs:?}");
}

/// A small deterministic generator (xorshift64*), so that every run of a fuzz test makes the
/// same cases.
pub struct Rng(pub u64);

impl Rng {
    /// The next 64 random bits.
    pub fn bits(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// A number below `n` (0 when `n` is 0).
    pub fn below(&mut self, n: usize) -> usize {
        (self.bits() % n.max(1) as u64) as usize
    }
}

/// One tick as an observer saw it, owned: what a run over any link must show exactly as
/// `Simulation` does.
#[derive(Debug, PartialEq)]
pub struct Seen {
    /// The tick.
    pub k: u64,
    /// Its time.
    pub t: f64,
    /// The positions.
    pub x: Vec<hmas_model::Vec3>,
    /// The controls.
    pub controls: Vec<hmas_model::sim::AgentControl>,
    /// Formation and coupling.
    pub mode: (usize, usize),
    /// The metrics.
    pub metrics: hmas_model::metrics::TickMetrics,
    /// What the automaton did.
    pub events: Vec<hmas_model::automaton::EventRecord>,
}

/// Tick `v`, owned.
pub fn seen(v: &hmas_model::sim::TickView) -> Seen {
    Seen {
        k: v.k,
        t: v.t,
        x: v.x.to_vec(),
        controls: v.controls.to_vec(),
        mode: (v.mode.formation, v.mode.coupling),
        metrics: v.metrics,
        events: v.events.to_vec(),
    }
}

/// Waits until the recording `out` has `bytes` on disk (its first chunks closed: the run or
/// play that writes it is under way); fails after a minute.
pub fn wait_for_recording(out: &Path, bytes: u64) {
    let start = Instant::now();
    while std::fs::metadata(out).map_or(0, |m| m.len()) < bytes {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "{} never reached {bytes} bytes: the run did not get going",
            out.display()
        );
        std::thread::sleep(Duration::from_millis(20));
    }
}

/// The channels two runs of one scenario must write identically (docs/recording.md: all but
/// latency).
pub const DETERMINISTIC: [&str; 4] = [
    "/hmas/state",
    "/hmas/metrics",
    "/hmas/events",
    "/foxglove/scene",
];

/// Records the scenario file `scenario` with `hmas sim` into `out`.
pub fn sim_record(scenario: &Path, out: &Path) {
    let o = hmas(&[
        "sim",
        scenario.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
}

/// The messages on `topic` of recording `out` as `replay cat` prints them (their `data`).
pub fn cat(out: &Path, topic: &str) -> Vec<serde_json::Value> {
    let c = hmas(&["replay", "cat", out.to_str().unwrap(), "--topics", topic]);
    assert!(c.status.success(), "{}", String::from_utf8_lossy(&c.stderr));
    String::from_utf8_lossy(&c.stdout)
        .lines()
        .map(|l| serde_json::from_str::<serde_json::Value>(l).unwrap()["data"].clone())
        .collect()
}

/// Each of `topics` of `run` equals that of `sim`, record for record.
pub fn assert_same_topics(sim: &Path, run: &Path, topics: &[&str]) {
    for topic in topics {
        let (x, y) = (recorded(sim, topic), recorded(run, topic));
        assert_eq!(x.len(), y.len(), "{topic}: message counts differ");
        if let Some(i) = (0..x.len()).find(|&i| x[i] != y[i]) {
            panic!(
                "{topic}: message {i} differs:\nsim {:?}\nrun {:?}",
                x[i], y[i]
            );
        }
    }
}

/// Every deterministic channel of `run` equals that of `sim`, record for record; the run
/// also has one latency figure per tick, and `replay verify` vouches for it.
pub fn assert_same_recording(sim: &Path, run: &Path) {
    assert_same_topics(sim, run, &DETERMINISTIC);
    let states = recorded(sim, "/hmas/state").len();
    assert_eq!(recorded(run, "/hmas/latency").len(), states);
    assert!(recorded(sim, "/hmas/latency").is_empty());
    let v = hmas(&["replay", "verify", run.to_str().unwrap()]);
    assert!(v.status.success(), "{}", String::from_utf8_lossy(&v.stderr));
}
