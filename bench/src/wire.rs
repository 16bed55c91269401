//! The wire of the [`uds`](mod@crate::uds) baseline: three fixed-layout little-endian frames
//! over a Unix stream socket, and reading and writing them with a [`WaitStrategy`].
//!
//! It exists so that the plant side (in the library) and the agent side (the
//! `hmas-uds-agent` binary) share one definition of every byte. Frames have a fixed size —
//! the state frame's from N, which both sides know from the scenario — so a stream socket
//! needs no length prefix: a frame is "the next `len` bytes". f64s travel as their IEEE bits
//! (`to_le_bytes`), so nothing is rounded on the way and the run stays bit-for-bit equal to
//! the simulator.
//!
//! | frame | direction | layout (offset: field) |
//! | --- | --- | --- |
//! | hello, [`HELLO_LEN`] = 48 | agent → plant, once, on connect | 0: magic `b"HMSH"`, 4: version u32 = 1, 8: agent index u64, 16: SHA-256 of the scenario text, 32 bytes |
//! | state, [`state_len`]`(N)` = 40 + 24 N | plant → every agent, every tick | 0: magic `b"HMSS"`, 4: flags u32 (bit 0: [`FLAG_STOP`]), 8: tick u64, 16: t f64, 24: formation u32, 28: coupling u32, 32: N u32, 36: zero u32, 40: N × (x, y, z) f64 |
//! | control, [`CONTROL_LEN`] = 96 | agent → plant, every tick | 0: tick u64, 8: agent u64, 16: coupling (3 f64), 40: u (3 f64), 64: w (3 f64), 88: φ_min f64 |
//!
//! The run ends with a state frame whose [`FLAG_STOP`] is set (tick = the ticks run,
//! positions = the final state); an agent that reads it exits 0 and closes its socket.

use std::io::{self, ErrorKind, Read, Write};
use std::os::fd::AsFd;
use std::os::unix::net::UnixStream;
use std::time::{Duration, Instant};

use hmas_bus::wait::WaitStrategy;
use hmas_model::sim::AgentControl;
use hmas_model::Vec3;
use nix::poll::{PollFd, PollFlags, PollTimeout};

/// The first four bytes of a state frame.
pub const STATE_MAGIC: [u8; 4] = *b"HMSS";
/// The first four bytes of a hello frame.
pub const HELLO_MAGIC: [u8; 4] = *b"HMSH";
/// The version a hello frame carries.
pub const VERSION: u32 = 1;
/// Bytes of a state frame before the positions.
pub const STATE_HEADER_LEN: usize = 40;
/// Bytes of a control frame.
pub const CONTROL_LEN: usize = 96;
/// Bytes of a hello frame.
pub const HELLO_LEN: usize = 48;
/// State flag: the run is over, exit.
pub const FLAG_STOP: u32 = 1;

/// Bytes of a state frame of `n` agents.
pub const fn state_len(n: usize) -> usize {
    STATE_HEADER_LEN + 24 * n
}

/// The header of a state frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StateHeader {
    /// [`FLAG_STOP`] or 0.
    pub flags: u32,
    /// k.
    pub tick: u64,
    /// t_k.
    pub t: f64,
    /// Mode(k): the formation index.
    pub formation: u32,
    /// Mode(k): the coupling-matrix index.
    pub coupling: u32,
    /// N.
    pub n: u32,
}

impl StateHeader {
    /// Whether this frame ends the run.
    pub fn stop(&self) -> bool {
        self.flags & FLAG_STOP != 0
    }
}

fn u32_at(b: &[u8], at: usize) -> u32 {
    let mut a = [0; 4];
    a.copy_from_slice(&b[at..at + 4]);
    u32::from_le_bytes(a)
}

fn u64_at(b: &[u8], at: usize) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[at..at + 8]);
    u64::from_le_bytes(a)
}

fn f64_at(b: &[u8], at: usize) -> f64 {
    f64::from_bits(u64_at(b, at))
}

fn vec3_at(b: &[u8], at: usize) -> Vec3 {
    Vec3::new(f64_at(b, at), f64_at(b, at + 8), f64_at(b, at + 16))
}

fn put_vec3(out: &mut Vec<u8>, v: &Vec3) {
    for c in v.iter() {
        out.extend_from_slice(&c.to_le_bytes());
    }
}

/// Writes the state frame `h` + `x` into `out` (cleared first; its capacity is kept).
pub fn encode_state(h: &StateHeader, x: &[Vec3], out: &mut Vec<u8>) {
    out.clear();
    out.extend_from_slice(&STATE_MAGIC);
    out.extend_from_slice(&h.flags.to_le_bytes());
    out.extend_from_slice(&h.tick.to_le_bytes());
    out.extend_from_slice(&h.t.to_le_bytes());
    out.extend_from_slice(&h.formation.to_le_bytes());
    out.extend_from_slice(&h.coupling.to_le_bytes());
    out.extend_from_slice(&h.n.to_le_bytes());
    out.extend_from_slice(&0u32.to_le_bytes());
    for p in x {
        put_vec3(out, p);
    }
}

/// Reads the header of the state frame `frame` of `n` agents, and its positions into `x`
/// (`x.len()` must be `n`). Errors say what is wrong with the frame.
pub fn decode_state(frame: &[u8], n: usize, x: &mut [Vec3]) -> Result<StateHeader, String> {
    if frame.len() != state_len(n) || x.len() != n {
        return Err(format!(
            "a state frame of {} bytes, expected {} for {n} agents",
            frame.len(),
            state_len(n)
        ));
    }
    if frame[..4] != STATE_MAGIC {
        return Err(format!(
            "a state frame starting with {:02x?}, expected {STATE_MAGIC:02x?}",
            &frame[..4]
        ));
    }
    let h = StateHeader {
        flags: u32_at(frame, 4),
        tick: u64_at(frame, 8),
        t: f64_at(frame, 16),
        formation: u32_at(frame, 24),
        coupling: u32_at(frame, 28),
        n: u32_at(frame, 32),
    };
    if h.n as usize != n {
        return Err(format!("a state of {} agents, the scenario has {n}", h.n));
    }
    for (i, p) in x.iter_mut().enumerate() {
        *p = vec3_at(frame, STATE_HEADER_LEN + 24 * i);
    }
    Ok(h)
}

/// One agent's Control(k) as it travels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ControlFrame {
    /// k.
    pub tick: u64,
    /// The agent's index (from 0).
    pub agent: u64,
    /// What the agent computed.
    pub control: AgentControl,
}

/// The bytes of `c`.
pub fn encode_control(c: &ControlFrame) -> [u8; CONTROL_LEN] {
    let mut v = Vec::with_capacity(CONTROL_LEN);
    v.extend_from_slice(&c.tick.to_le_bytes());
    v.extend_from_slice(&c.agent.to_le_bytes());
    put_vec3(&mut v, &c.control.coupling);
    put_vec3(&mut v, &c.control.u);
    put_vec3(&mut v, &c.control.w);
    v.extend_from_slice(&c.control.phi_min.to_le_bytes());
    let mut out = [0; CONTROL_LEN];
    out.copy_from_slice(&v);
    out
}

/// The control frame in `b` (exactly [`CONTROL_LEN`] bytes; shorter or longer is an error).
pub fn decode_control(b: &[u8]) -> Result<ControlFrame, String> {
    if b.len() != CONTROL_LEN {
        return Err(format!(
            "a control frame of {} bytes, expected {CONTROL_LEN}",
            b.len()
        ));
    }
    Ok(ControlFrame {
        tick: u64_at(b, 0),
        agent: u64_at(b, 8),
        control: AgentControl {
            coupling: vec3_at(b, 16),
            u: vec3_at(b, 40),
            w: vec3_at(b, 64),
            phi_min: f64_at(b, 88),
        },
    })
}

/// The bytes of the hello of agent `index` that loaded a scenario hashing to `hash`.
pub fn encode_hello(index: u64, hash: &[u8; 32]) -> [u8; HELLO_LEN] {
    let mut out = [0; HELLO_LEN];
    out[..4].copy_from_slice(&HELLO_MAGIC);
    out[4..8].copy_from_slice(&VERSION.to_le_bytes());
    out[8..16].copy_from_slice(&index.to_le_bytes());
    out[16..].copy_from_slice(hash);
    out
}

/// The agent index and scenario hash of a hello frame.
pub fn decode_hello(b: &[u8; HELLO_LEN]) -> Result<(u64, [u8; 32]), String> {
    if b[..4] != HELLO_MAGIC || u32_at(b, 4) != VERSION {
        return Err(format!(
            "not an hmas-uds-agent hello of version {VERSION} (starts with {:02x?})",
            &b[..8]
        ));
    }
    let mut hash = [0; 32];
    hash.copy_from_slice(&b[16..]);
    Ok((u64_at(b, 8), hash))
}

/// Why a read or write of a frame failed.
#[derive(Debug)]
pub enum LinkError {
    /// Nothing (or not all of it) within the timeout.
    Timeout(Duration),
    /// The peer closed its end (it exited, or died).
    Closed,
    /// Any other error of the socket or of poll(2).
    Io(io::Error),
}

impl std::fmt::Display for LinkError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Self::Timeout(d) => write!(f, "timed out after {d:?}"),
            Self::Closed => f.write_str("the peer closed the connection"),
            Self::Io(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for LinkError {}

fn io_err(e: io::Error) -> LinkError {
    match e.kind() {
        ErrorKind::UnexpectedEof | ErrorKind::BrokenPipe | ErrorKind::ConnectionReset => {
            LinkError::Closed
        }
        _ => LinkError::Io(e),
    }
}

/// Sets `stream` up for `wait`: blocking with read and write timeouts for
/// [`WaitStrategy::Block`], non-blocking for the others. Returns whether it is non-blocking.
pub fn configure(stream: &UnixStream, wait: WaitStrategy, timeout: Duration) -> io::Result<bool> {
    let nonblocking = wait != WaitStrategy::Block;
    stream.set_nonblocking(nonblocking)?;
    if !nonblocking {
        // A zero timeout would mean "none" to the kernel but is an error to std.
        let t = Some(timeout.max(Duration::from_millis(1)));
        stream.set_read_timeout(t)?;
        stream.set_write_timeout(t)?;
    }
    Ok(nonblocking)
}

/// Writes all of `bytes` to `stream`. On a non-blocking stream a full socket buffer is
/// waited out `wait`'s way (busy, or yielding), at most `timeout`.
pub fn send_frame(
    stream: &mut UnixStream,
    bytes: &[u8],
    nonblocking: bool,
    wait: WaitStrategy,
    timeout: Duration,
) -> Result<(), LinkError> {
    if !nonblocking {
        return stream.write_all(bytes).map_err(|e| match e.kind() {
            ErrorKind::WouldBlock | ErrorKind::TimedOut => LinkError::Timeout(timeout),
            _ => io_err(e),
        });
    }
    let mut done = 0;
    let mut start = None;
    while done < bytes.len() {
        match stream.write(&bytes[done..]) {
            Ok(0) => return Err(LinkError::Closed),
            Ok(k) => done += k,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) if e.kind() == ErrorKind::WouldBlock => {
                let since = *start.get_or_insert_with(Instant::now);
                if since.elapsed() > timeout {
                    return Err(LinkError::Timeout(timeout));
                }
                if wait == WaitStrategy::Spin {
                    core::hint::spin_loop();
                } else {
                    std::thread::yield_now();
                }
            }
            Err(e) => return Err(io_err(e)),
        }
    }
    Ok(())
}

/// One frame being read from one stream: the bytes so far of a frame of fixed length.
#[derive(Debug)]
pub struct Inbox {
    /// The stream the frames come on.
    pub stream: UnixStream,
    buf: Vec<u8>,
    filled: usize,
}

impl Inbox {
    /// Frames of `len` bytes from `stream`.
    pub fn new(stream: UnixStream, len: usize) -> Self {
        Self {
            stream,
            buf: vec![0; len],
            filled: 0,
        }
    }

    /// Whether the frame is complete.
    pub fn full(&self) -> bool {
        self.filled == self.buf.len()
    }

    /// The complete frame.
    pub fn frame(&self) -> &[u8] {
        &self.buf
    }

    /// Forgets the frame: the next read starts a new one.
    pub fn reset(&mut self) {
        self.filled = 0;
    }

    /// Reads what is there without waiting (non-blocking stream); whether the frame is
    /// complete.
    fn try_fill(&mut self) -> Result<bool, LinkError> {
        while !self.full() {
            match self.stream.read(&mut self.buf[self.filled..]) {
                Ok(0) => return Err(LinkError::Closed),
                Ok(k) => self.filled += k,
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::WouldBlock => return Ok(false),
                Err(e) => return Err(io_err(e)),
            }
        }
        Ok(true)
    }

    /// Reads the rest of the frame, blocking (blocking stream with a read timeout).
    fn fill_blocking(&mut self, timeout: Duration) -> Result<(), LinkError> {
        let filled = self.filled;
        self.stream
            .read_exact(&mut self.buf[filled..])
            .map_err(|e| match e.kind() {
                ErrorKind::WouldBlock | ErrorKind::TimedOut => LinkError::Timeout(timeout),
                _ => io_err(e),
            })?;
        self.filled = self.buf.len();
        Ok(())
    }
}

/// One pass of non-blocking reads over every incomplete inbox; whether all are complete.
fn round(inboxes: &mut [Inbox]) -> Result<bool, (usize, LinkError)> {
    let mut all = true;
    for (i, b) in inboxes.iter_mut().enumerate() {
        if !b.full() {
            all &= b.try_fill().map_err(|e| (i, e))?;
        }
    }
    Ok(all)
}

/// Reads until every inbox holds a complete frame, waiting `wait`'s way, each wait at most
/// `timeout` (from the call). The streams must have been set up by [`configure`] for the
/// same `wait`. An error names the index of the inbox it came from.
///
/// * `Block`: blocking reads, one inbox after the other;
/// * `Spin`: non-blocking reads over all inboxes in a busy loop;
/// * `Yield`: the same, `sched_yield` between passes;
/// * `SpinThenBlock { spins }`: `spins` passes of non-blocking reads, then poll(2) on the
///   incomplete streams (blocking) and a pass of reads each time it returns.
pub fn receive_all(
    inboxes: &mut [Inbox],
    wait: WaitStrategy,
    timeout: Duration,
) -> Result<(), (usize, LinkError)> {
    let start = Instant::now();
    let late = |i: usize| {
        if start.elapsed() > timeout {
            Err((i, LinkError::Timeout(timeout)))
        } else {
            Ok(())
        }
    };
    let first_pending = |inboxes: &[Inbox]| inboxes.iter().position(|b| !b.full()).unwrap_or(0);
    match wait {
        WaitStrategy::Block => {
            for (i, b) in inboxes.iter_mut().enumerate() {
                if !b.full() {
                    b.fill_blocking(timeout).map_err(|e| (i, e))?;
                }
            }
            Ok(())
        }
        WaitStrategy::Spin => loop {
            for _ in 0..64 {
                if round(inboxes)? {
                    return Ok(());
                }
                core::hint::spin_loop();
            }
            late(first_pending(inboxes))?;
        },
        WaitStrategy::Yield => loop {
            if round(inboxes)? {
                return Ok(());
            }
            late(first_pending(inboxes))?;
            std::thread::yield_now();
        },
        WaitStrategy::SpinThenBlock { spins } => {
            for _ in 0..spins {
                if round(inboxes)? {
                    return Ok(());
                }
                core::hint::spin_loop();
            }
            loop {
                if round(inboxes)? {
                    return Ok(());
                }
                let pending = first_pending(inboxes);
                let left = timeout.saturating_sub(start.elapsed());
                if left.is_zero() {
                    return Err((pending, LinkError::Timeout(timeout)));
                }
                // Whole milliseconds, rounded up (poll(2) takes ms), at most a second a call.
                let ms = left.as_micros().div_ceil(1000).min(1000) as u16;
                let mut fds: Vec<PollFd> = inboxes
                    .iter()
                    .filter(|b| !b.full())
                    .map(|b| PollFd::new(b.stream.as_fd(), PollFlags::POLLIN))
                    .collect();
                match nix::poll::poll(&mut fds, PollTimeout::from(ms)) {
                    Ok(_) | Err(nix::errno::Errno::EINTR) => {}
                    Err(e) => return Err((pending, LinkError::Io(e.into()))),
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frames_round_trip_bit_for_bit() {
        let x = vec![
            Vec3::new(0.1, -2.5e-300, f64::MIN_POSITIVE),
            Vec3::new(-0.0, 1.0 / 3.0, 7.0),
        ];
        let h = StateHeader {
            flags: FLAG_STOP,
            tick: 42,
            t: 0.042,
            formation: 3,
            coupling: 1,
            n: 2,
        };
        let mut buf = Vec::new();
        encode_state(&h, &x, &mut buf);
        assert_eq!(buf.len(), state_len(2));
        let mut y = vec![Vec3::zeros(); 2];
        assert_eq!(decode_state(&buf, 2, &mut y).unwrap(), h);
        for (a, b) in x.iter().zip(&y) {
            for (p, q) in a.iter().zip(b.iter()) {
                assert_eq!(p.to_bits(), q.to_bits());
            }
        }
        assert!(decode_state(&buf, 3, &mut y).is_err());
        buf[0] = b'X';
        assert!(decode_state(&buf, 2, &mut y)
            .unwrap_err()
            .contains("starting"));

        let c = ControlFrame {
            tick: 7,
            agent: 3,
            control: AgentControl {
                coupling: Vec3::new(1.0, 2.0, 3.0),
                u: Vec3::new(-1.0, 0.5, 0.0),
                w: Vec3::new(1e-9, 0.0, -0.0),
                phi_min: f64::INFINITY,
            },
        };
        assert_eq!(decode_control(&encode_control(&c)).unwrap(), c);
        assert!(decode_control(&[0; 10]).is_err());

        let hash = [7; 32];
        assert_eq!(decode_hello(&encode_hello(5, &hash)).unwrap(), (5, hash));
        assert!(decode_hello(&[0; HELLO_LEN]).is_err());
    }

    #[test]
    fn receive_all_reads_split_frames_with_every_strategy() {
        for wait in [
            WaitStrategy::Block,
            WaitStrategy::Spin,
            WaitStrategy::Yield,
            WaitStrategy::SpinThenBlock { spins: 3 },
        ] {
            let (mut a, b) = UnixStream::pair().unwrap();
            let t = Duration::from_secs(5);
            configure(&b, wait, t).unwrap();
            let mut inbox = [Inbox::new(b, 8)];
            let writer = std::thread::spawn(move || {
                a.write_all(&[1, 2, 3]).unwrap();
                std::thread::sleep(Duration::from_millis(2));
                a.write_all(&[4, 5, 6, 7, 8]).unwrap();
                a
            });
            receive_all(&mut inbox, wait, t).unwrap();
            assert_eq!(inbox[0].frame(), &[1, 2, 3, 4, 5, 6, 7, 8]);
            let a = writer.join().unwrap();
            drop(a);
            inbox[0].reset();
            let e = receive_all(&mut inbox, wait, t).unwrap_err();
            assert!(matches!(e, (0, LinkError::Closed)), "{wait}: {e:?}");
        }
    }

    #[test]
    fn receive_all_times_out() {
        for wait in [
            WaitStrategy::Block,
            WaitStrategy::Yield,
            WaitStrategy::SpinThenBlock { spins: 3 },
        ] {
            let (_a, b) = UnixStream::pair().unwrap();
            let t = Duration::from_millis(20);
            configure(&b, wait, t).unwrap();
            let mut inbox = [Inbox::new(b, 8)];
            let e = receive_all(&mut inbox, wait, t).unwrap_err();
            assert!(matches!(e, (0, LinkError::Timeout(_))), "{wait}: {e:?}");
        }
    }
}
