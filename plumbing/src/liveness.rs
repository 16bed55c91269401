//! Liveness: every process of a run tells the supervisor (`hmas run`) that it is alive and
//! where it is — a datagram on `<run root>/supervisor.sock` at most every [`BEAT`] with its
//! pid, its tick and whether it is working or waiting for a peer. A process that stops (SIGSTOP, a
//! debugger, a loop that never ends) falls silent, so the supervisor knows within a bound it
//! sets which process it is, instead of learning of it from whichever peer times out first.
//!
//! The beats cost a clock reading per tick and a `send` per [`BEAT`]; a process beats from its
//! loop ([`progress`]) and from every wait ([`waiting`], called by the wait strategies and the
//! back-pressure handler), so a process blocked on a peer keeps beating. Nothing here blocks:
//! a supervisor that does not read (or is gone) costs the beats only.
//!
//! A datagram socket queues few datagrams (`net.unix.max_dgram_qlen`, 10 by default) and a
//! sender meets a full queue as an error, not a wait, so neither side may count on one beat
//! arriving: a beat that was not sent is tried again [`RETRY`] later rather than a [`BEAT`]
//! later, and the supervisor reads the socket on a thread of its own that wakes as beats
//! arrive ([`Watch`]), not when its loop comes round. (Seen in CI: a plant declared stalled
//! after 1 s with its beats lost, seven processes beating into a queue of ten.)

use std::collections::BTreeMap;
use std::os::unix::net::UnixDatagram;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU32, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant};

/// The most time between two beats of a live process.
pub const BEAT: Duration = Duration::from_millis(10);

/// How soon a beat that could not be sent (the supervisor's queue full) is tried again.
pub const RETRY: Duration = Duration::from_millis(1);

/// What a process was doing when it beat.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Phase {
    /// Computing a tick.
    Working,
    /// Waiting for a peer's output.
    Waiting,
    /// Done with the run, ending (finishing files, releasing its ports): the supervisor waits
    /// for its exit rather than for beats.
    Done,
}

impl Phase {
    /// In words: `working`, `waiting`, `done`.
    pub fn name(self) -> &'static str {
        match self {
            Self::Working => "working",
            Self::Waiting => "waiting",
            Self::Done => "done",
        }
    }

    /// The byte on the wire.
    fn code(self) -> u8 {
        match self {
            Self::Working => 0,
            Self::Waiting => 1,
            Self::Done => 2,
        }
    }
}

/// One beat as the supervisor reads it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Beat {
    /// The process (its node name: `plant`, `agent-2`, …).
    pub name: String,
    /// Its pid: a beat of a process that was started again in its place, still queued, is
    /// not taken for one of its successor.
    pub pid: u32,
    /// The last tick it finished.
    pub tick: u64,
    /// Controls it replaced so far (the plant in real time; 0 for the others).
    pub misses: u32,
    /// What it was doing.
    pub phase: Phase,
}

impl Beat {
    /// The datagram: tick (8 bytes, little-endian), phase (1 byte), misses (4 bytes,
    /// little-endian), pid (4 bytes, little-endian), name.
    fn encode(&self) -> Vec<u8> {
        let mut b = self.tick.to_le_bytes().to_vec();
        b.push(self.phase.code());
        b.extend_from_slice(&self.misses.to_le_bytes());
        b.extend_from_slice(&self.pid.to_le_bytes());
        b.extend_from_slice(self.name.as_bytes());
        b
    }

    /// The beat in datagram `b`, if it is one.
    fn decode(b: &[u8]) -> Option<Self> {
        let tick = u64::from_le_bytes(b.get(..8)?.try_into().ok()?);
        let phase = match b.get(8)? {
            0 => Phase::Working,
            1 => Phase::Waiting,
            2 => Phase::Done,
            _ => return None,
        };
        let misses = u32::from_le_bytes(b.get(9..13)?.try_into().ok()?);
        let pid = u32::from_le_bytes(b.get(13..17)?.try_into().ok()?);
        let name = std::str::from_utf8(b.get(17..)?).ok()?.to_string();
        Some(Beat {
            name,
            pid,
            tick,
            misses,
            phase,
        })
    }
}

/// The phase byte of a datagram that is a [`Report`], not a beat.
const REPORT: u8 = 3;

/// The most bytes of a report's text.
const REPORT_MAX: usize = 900;

/// A fault one process of the run found in another, for the supervisor to act on by the
/// culprit's fault policy: the plant's word on a control it refused (docs/protocol.md, "What
/// the plant refuses").
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Report {
    /// The process at fault (`agent-1`).
    pub about: String,
    /// The tick it happened at.
    pub tick: u64,
    /// What it did, in words.
    pub what: String,
}

impl Report {
    /// The datagram: tick (8 bytes, little-endian), the byte 3, four zero bytes, the sender's
    /// pid (4 bytes, little-endian), `about`, a zero byte, `what` (cut at [`REPORT_MAX`]).
    fn encode(&self) -> Vec<u8> {
        let mut b = self.tick.to_le_bytes().to_vec();
        b.push(REPORT);
        b.extend_from_slice(&[0; 4]);
        b.extend_from_slice(&std::process::id().to_le_bytes());
        b.extend_from_slice(self.about.as_bytes());
        b.push(0);
        let mut end = self.what.len().min(REPORT_MAX);
        while !self.what.is_char_boundary(end) {
            end -= 1;
        }
        b.extend_from_slice(&self.what.as_bytes()[..end]);
        b
    }

    /// The report in datagram `b`, if it is one.
    fn decode(b: &[u8]) -> Option<Self> {
        let tick = u64::from_le_bytes(b.get(..8)?.try_into().ok()?);
        if *b.get(8)? != REPORT {
            return None;
        }
        let text = std::str::from_utf8(b.get(17..)?).ok()?;
        let (about, what) = text.split_once('\0')?;
        Some(Report {
            about: about.to_owned(),
            tick,
            what: what.to_owned(),
        })
    }
}

/// Tells the supervisor of the fault `what` of process `about` at `tick` (tried for up to
/// [`BEAT`] while its queue is full; nothing without a supervisor).
pub fn report(about: &str, tick: u64, what: &str) {
    let Some(b) = BEATER.get() else {
        return;
    };
    let datagram = Report {
        about: about.to_owned(),
        tick,
        what: what.to_owned(),
    }
    .encode();
    for _ in 0..BEAT.as_micros() / RETRY.as_micros() {
        let Ok(b) = b.lock() else {
            return;
        };
        match b.socket.send_to(&datagram, &b.to) {
            Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => {}
            _ => return,
        }
        drop(b);
        std::thread::sleep(RETRY);
    }
}

/// This process's sending side, once [`start`] ran.
struct Beater {
    socket: UnixDatagram,
    to: PathBuf,
    /// The datagram, its name in place: a beat writes tick and phase and sends it, allocating
    /// nothing (the process loops allocate nothing per tick).
    datagram: Vec<u8>,
}

static BEATER: OnceLock<Mutex<Beater>> = OnceLock::new();
static TICK: AtomicU64 = AtomicU64::new(0);
static MISSES: AtomicU32 = AtomicU32::new(0);
/// Nanoseconds since [`EPOCH`] of the last beat: read without the lock on every call.
static LAST: AtomicU64 = AtomicU64::new(0);
static EPOCH: OnceLock<Instant> = OnceLock::new();

/// Makes this process beat as `name` to the supervisor of the run whose root is `root` (once;
/// later calls do nothing), from its first wait or tick on: until then the process is starting
/// (opening ports, files), which the supervisor bounds by its start-up time, not by the
/// liveness bound. A run without a supervisor (a process started by hand) still works.
pub fn start(root: &Path, name: &str) {
    let Ok(socket) = UnixDatagram::unbound() else {
        return;
    };
    let _ = socket.set_nonblocking(true);
    let _ = EPOCH.set(Instant::now());
    let _ = BEATER.set(Mutex::new(Beater {
        socket,
        to: crate::RunDir::new(root).socket(),
        datagram: Beat {
            name: name.to_string(),
            pid: std::process::id(),
            tick: 0,
            misses: 0,
            phase: Phase::Working,
        }
        .encode(),
    }));
}

/// Notes that this process finished tick `tick`, and beats if one is due.
pub fn progress(tick: u64) {
    TICK.store(tick, Ordering::Relaxed);
    beat_if_due(Phase::Working);
}

/// Notes how many controls this process (the plant) has replaced so far; the next beat says
/// it (`hmas run`'s progress line in real time).
pub fn misses(n: u32) {
    MISSES.store(n, Ordering::Relaxed);
}

/// Beats, if one is due, as a process at work between ticks (the recorder waiting for its own
/// writer thread): not waiting for a peer.
pub fn busy() {
    beat_if_due(Phase::Working);
}

/// Beats, if one is due, as a process waiting for a peer.
pub fn waiting() {
    beat_if_due(Phase::Waiting);
}

/// Says, now, that this process is done with the run and ending: from here on it is not
/// expected to beat (its last files, its exit may take a while on a busy disk). The one beat
/// that says it is tried for up to [`BEAT`] while the supervisor's queue is full.
pub fn done() {
    for _ in 0..BEAT.as_micros() / RETRY.as_micros() {
        if beat(Phase::Done) != Sent::Full {
            return;
        }
        std::thread::sleep(RETRY);
    }
}

fn beat_if_due(phase: Phase) {
    let Some(epoch) = EPOCH.get() else {
        return;
    };
    let now = epoch.elapsed().as_nanos() as u64;
    if now.saturating_sub(LAST.load(Ordering::Relaxed)) >= BEAT.as_nanos() as u64 {
        // Not sent: due again after RETRY, as if the last beat had been that much earlier.
        let last = match beat(phase) {
            Sent::Full => now.saturating_sub((BEAT - RETRY).as_nanos() as u64),
            Sent::Yes | Sent::Nowhere => now,
        };
        LAST.store(last, Ordering::Relaxed);
    }
}

/// What became of a beat.
#[derive(PartialEq)]
enum Sent {
    Yes,
    /// The supervisor's queue is full: worth trying again soon.
    Full,
    /// No supervisor (a process run by hand, or one that is gone), or not started.
    Nowhere,
}

/// Sends one beat now.
fn beat(phase: Phase) -> Sent {
    let Some(b) = BEATER.get() else {
        return Sent::Nowhere;
    };
    let Ok(mut b) = b.lock() else {
        return Sent::Nowhere;
    };
    let b = &mut *b;
    b.datagram[..8].copy_from_slice(&TICK.load(Ordering::Relaxed).to_le_bytes());
    b.datagram[8] = phase.code();
    b.datagram[9..13].copy_from_slice(&MISSES.load(Ordering::Relaxed).to_le_bytes());
    match b.socket.send_to(&b.datagram, &b.to) {
        Ok(_) => Sent::Yes,
        Err(e) if e.kind() == std::io::ErrorKind::WouldBlock => Sent::Full,
        Err(_) => Sent::Nowhere,
    }
}

/// The last beat of each process, and when it arrived; the reports not yet taken.
#[derive(Default)]
struct Board_ {
    beats: BTreeMap<String, (Instant, Beat)>,
    reports: Vec<Report>,
}

/// [`Board_`], shared with the reader thread.
type Board = Arc<Mutex<Board_>>;

/// The supervisor's side: the socket the beats arrive on, read by a thread of its own, and the
/// last beat of each process.
pub struct Watch {
    socket: UnixDatagram,
    path: PathBuf,
    seen: Board,
    reader: Option<std::thread::JoinHandle<()>>,
}

/// What the supervisor knows of one process.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Seen {
    /// Its last beat.
    pub beat: Beat,
    /// How long ago that was.
    pub ago: Duration,
}

impl Watch {
    /// Binds `<root>/supervisor.sock` (readable and writable by the run's user only, as the
    /// root is) and starts reading it.
    pub fn bind(root: &Path) -> std::io::Result<Self> {
        let path = crate::RunDir::new(root).socket();
        let _ = std::fs::remove_file(&path);
        let socket = UnixDatagram::bind(&path)?;
        std::fs::set_permissions(&path, std::os::unix::fs::PermissionsExt::from_mode(0o600))?;
        let seen = Board::default();
        let reader = {
            let (socket, seen) = (socket.try_clone()?, seen.clone());
            std::thread::Builder::new()
                .name("liveness".into())
                .spawn(move || read(&socket, &seen))?
        };
        Ok(Watch {
            socket,
            path,
            seen,
            reader: Some(reader),
        })
    }

    /// What is known of `name`, if it ever beat.
    pub fn seen(&self, name: &str) -> Option<Seen> {
        let seen = self.seen.lock().ok()?;
        seen.beats.get(name).map(|(at, beat)| Seen {
            beat: beat.clone(),
            ago: at.elapsed(),
        })
    }
}

/// Reads beats and reports into `seen` as they arrive, until the socket is shut down.
fn read(socket: &UnixDatagram, seen: &Board) {
    let mut buf = [0u8; 1024];
    while let Ok(n @ 1..) = socket.recv(&mut buf) {
        let Ok(mut seen) = seen.lock() else {
            return;
        };
        if let Some(report) = Report::decode(&buf[..n]) {
            seen.reports.push(report);
        } else if let Some(beat) = Beat::decode(&buf[..n]) {
            seen.beats.insert(beat.name.clone(), (Instant::now(), beat));
        }
    }
}

impl Watch {
    /// The reports that came since the last call, oldest first.
    pub fn reports(&self) -> Vec<Report> {
        self.seen
            .lock()
            .map(|mut s| std::mem::take(&mut s.reports))
            .unwrap_or_default()
    }
}

impl Drop for Watch {
    fn drop(&mut self) {
        // Wakes the reader with an end of input.
        let _ = self.socket.shutdown(std::net::Shutdown::Both);
        if let Some(r) = self.reader.take() {
            let _ = r.join();
        }
        let _ = std::fs::remove_file(&self.path);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_beat_reads_back() {
        for phase in [Phase::Working, Phase::Waiting, Phase::Done] {
            let b = Beat {
                name: "agent-12".into(),
                pid: 4_000_000,
                tick: 1 << 40,
                misses: 70_000,
                phase,
            };
            assert_eq!(Beat::decode(&b.encode()), Some(b));
        }
        assert_eq!(Beat::decode(b"short"), None);
        assert_eq!(Beat::decode(&[0, 0, 0, 0, 0, 0, 0, 0, 7]), None);
        assert_eq!(Beat::decode(&[0, 0, 0, 0, 0, 0, 0, 0, 1, 0, 0]), None);
    }

    /// docs/protocol.md's beat table is the datagram: each field where it says, little-endian.
    #[test]
    fn a_beat_is_as_the_protocol_documents_it() {
        let doc =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../docs/protocol.md"))
                .unwrap();
        let beats = &doc[doc.find("\n## Beats").expect("a Beats section")..];
        let rows: Vec<Vec<&str>> = beats
            .lines()
            .skip_while(|l| !l.starts_with('|'))
            .take_while(|l| l.starts_with('|'))
            .skip(2)
            .map(|r| r.split('|').map(str::trim).collect())
            .collect();
        let at = |field: &str| {
            let row = rows.iter().find(|r| r[3] == format!("`{field}`")).unwrap();
            (
                row[1].parse::<usize>().unwrap(),
                row[2].parse::<usize>().ok(),
            )
        };
        let b = Beat {
            name: "agent-1".into(),
            pid: 0x0A0B_0C0D,
            tick: 0x0102_0304_0506_0708,
            misses: 0x1112_1314,
            phase: Phase::Waiting,
        };
        let bytes = b.encode();
        let field = |name: &str| {
            let (offset, size) = at(name);
            &bytes[offset..size.map_or(bytes.len(), |s| offset + s)]
        };
        assert_eq!(field("tick"), b.tick.to_le_bytes());
        assert_eq!(field("phase"), [1]);
        assert_eq!(field("misses"), b.misses.to_le_bytes());
        assert_eq!(field("pid"), b.pid.to_le_bytes());
        assert_eq!(field("name"), b"agent-1");
    }

    #[test]
    fn a_report_reads_back_and_is_no_beat() {
        let r = Report {
            about: "agent-1".into(),
            tick: 17,
            what: "u[0] is NaN".into(),
        };
        let b = r.encode();
        assert_eq!(Report::decode(&b), Some(r));
        assert_eq!(Beat::decode(&b), None);
        let long = Report {
            what: "é".repeat(REPORT_MAX),
            ..Report::decode(&b).unwrap()
        };
        let cut = Report::decode(&long.encode()).unwrap();
        assert!(cut.what.len() <= REPORT_MAX && cut.what.chars().all(|c| c == 'é'));
    }

    /// The one test that starts this process's beats (once a process): a beat that met a
    /// full queue goes out as soon as there is room, and the watch sees who beats, and when.
    #[test]
    fn beats_reach_the_watch_through_a_full_queue() {
        let dir = std::env::temp_dir().join(format!("hmas-liveness-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = crate::RunDir::new(&dir).socket();
        // A supervisor that does not read, its queue filled.
        let slow = UnixDatagram::bind(&path).unwrap();
        let filler = UnixDatagram::unbound().unwrap();
        filler.set_nonblocking(true).unwrap();
        while filler.send_to(b"x", &path).is_ok() {}
        start(&dir, "plant");
        std::thread::sleep(BEAT);
        progress(7);
        // Room again: the lost beat is due a RETRY on, not a BEAT on.
        slow.set_nonblocking(true).unwrap();
        while slow.recv(&mut [0; 64]).is_ok() {}
        std::thread::sleep(2 * RETRY);
        progress(8);
        let mut buf = [0; 256];
        let n = slow
            .recv(&mut buf)
            .expect("the beat lost to the full queue, sent again");
        let beat = Beat::decode(&buf[..n]).unwrap();
        assert_eq!((beat.tick, beat.pid), (8, std::process::id()));
        drop(slow);

        let w = Watch::bind(&dir).unwrap();
        std::thread::sleep(BEAT);
        progress(42);
        let seen = || w.seen("plant").filter(|s| s.beat.tick == 42);
        let until = Instant::now() + Duration::from_secs(5);
        while seen().is_none() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
        }
        let s = seen().expect("the watch read the beat on its own");
        assert_eq!(s.beat.phase, Phase::Working);
        assert!(s.ago < Duration::from_secs(1));
        assert_eq!(w.seen("agent-0"), None);
        report("agent-1", 9, "a control for tick 8");
        let until = Instant::now() + Duration::from_secs(5);
        let mut reports = w.reports();
        while reports.is_empty() && Instant::now() < until {
            std::thread::sleep(Duration::from_millis(1));
            reports = w.reports();
        }
        assert_eq!(reports.len(), 1);
        assert_eq!((reports[0].about.as_str(), reports[0].tick), ("agent-1", 9));
        assert!(w.reports().is_empty(), "taken once");
        drop(w);
        assert!(!path.exists());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
