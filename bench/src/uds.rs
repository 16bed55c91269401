//! The multi-process baseline without zero-copy: a plant and N `hmas-uds-agent` processes
//! over Unix domain sockets, the way one would write it with the standard library.
//!
//! Socket type: `SOCK_STREAM` (`std::os::unix::net`). It is what std offers for a
//! connection, the connection gives each agent's liveness for free (a dead agent is an EOF or
//! `EPIPE`, not a silent timeout), and every frame has a fixed size both sides know
//! ([`crate::wire`]), so framing needs nothing but "read the next `len` bytes". Unix stream
//! sockets keep no Nagle-style coalescing, so a small frame goes out on its `write`.
//! (`SOCK_SEQPACKET` would keep message boundaries too, but std has no API for it, and the
//! fixed sizes make boundaries moot.)
//!
//! One listening socket in a fresh temporary directory: listen first, then spawn the agents,
//! then accept N connections (poll(2) with a timeout; an agent that exits before it connects
//! fails the run at once, with its stderr). Each agent opens with a hello (its index and the
//! SHA-256 of the scenario it loaded, checked against the plant's). Per tick k the plant
//! encodes State(k) once (header + N × 3 f64, little endian), writes it to every agent's
//! socket, reads one control frame from every socket, decodes them, then — on its own thread,
//! outside the measured latency — runs the coordinator step and integrates. The loop latency
//! of tick k runs from the start of encoding State(k) to the last control decoded: the
//! serialisation is part of what this transport costs. As the runtime's plant, it collects
//! the controls of the horizon's state too (and applies none), and leaves the first
//! [`WARMUP`] ticks out of the figures. The run ends with a stop frame; the plant waits for
//! every agent's EOF (it exited), reaps it, and removes the directory.
//!
//! It is a hand-written loop, not the runtime's tasks: its controls carry no times, so of the
//! runtime's figures it has the loop latency only.
//!
//! Wait strategies (the plant for controls, the agents for states): `Block` = blocking reads
//! (socket timeouts = `Settings::timeout`; the plant reads the agents' sockets one after the
//! other); `Spin` / `Yield` = non-blocking reads over every socket in a busy / yielding loop;
//! `SpinThenBlock { spins }` = `spins` passes of non-blocking reads, then poll(2).

use std::fs::File;
use std::io::{ErrorKind, Read};
use std::os::fd::AsFd;
use std::os::unix::net::{UnixListener, UnixStream};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant, SystemTime, UNIX_EPOCH};

use hmas_bus::process::Loaded;
use hmas_model::automaton::ModeState;
use hmas_model::sim::{coordinator_step, plant_step, AgentControl};
use hmas_model::Vec3;
use hmas_runtime::agent::hex;
use hmas_runtime::plant::End;
use hmas_runtime::stats::{percentiles, WARMUP};
use hmas_runtime::LoopStats;
use nix::poll::{PollFd, PollFlags, PollTimeout};

use crate::wire::{
    configure, decode_control, decode_hello, encode_state, receive_all, send_frame, Inbox,
    StateHeader, CONTROL_LEN, FLAG_STOP, HELLO_LEN,
};
use crate::PLANT_ROLE;
use crate::{agent_role, cpu_set, pin, Baseline, BenchError, CpuPlace, Placement, Settings};

/// The agent binary's file name.
pub const AGENT_BIN: &str = "hmas-uds-agent";

/// Where `hmas-uds-agent` is: beside the current executable (`target/<profile>/` for the
/// `hmas` binary), or, for a test or example executable in `target/<profile>/deps/` or
/// `target/<profile>/examples/`, one level up.
pub fn agent_exe() -> Result<PathBuf, BenchError> {
    let exe = std::env::current_exe()
        .map_err(|e| BenchError::Uds(format!("cannot tell where this executable is: {e}")))?;
    let beside = exe.with_file_name(AGENT_BIN);
    if beside.is_file() {
        return Ok(beside);
    }
    let dir = exe.parent();
    if let Some(up) = dir
        .filter(|d| {
            d.file_name()
                .is_some_and(|n| n == "deps" || n == "examples")
        })
        .and_then(Path::parent)
        .map(|p| p.join(AGENT_BIN))
        .filter(|p| p.is_file())
    {
        return Ok(up);
    }
    Err(BenchError::Uds(format!(
        "{} is missing: the uds baseline needs the agent binary beside {} (build it with \
         `cargo build -p hmas-bench --bins`, with the same profile)",
        beside.display(),
        exe.display()
    )))
}

/// Runs the uds baseline: [`uds_with_agent`] with the agent binary [`agent_exe`] finds.
/// `scenario` is the file `loaded` was loaded from (the agents load it themselves).
pub fn uds(
    scenario: &Path,
    loaded: &Loaded,
    s: &Settings,
    place: &Placement,
) -> Result<Baseline, BenchError> {
    uds_with_agent(&agent_exe()?, scenario, loaded, s, place)
}

/// A temporary directory, removed (with what is in it) when dropped.
struct TempDir(PathBuf);

impl TempDir {
    fn new() -> Result<Self, String> {
        static SEQ: AtomicU64 = AtomicU64::new(0);
        let base = std::env::temp_dir();
        let mut last = None;
        for _ in 0..16 {
            let nanos = SystemTime::now()
                .duration_since(UNIX_EPOCH)
                .map_or(0, |d| d.subsec_nanos());
            let seq = SEQ.fetch_add(1, Ordering::Relaxed);
            let dir = base.join(format!(
                "hmas-bench-uds-{}-{seq}-{nanos:08x}",
                std::process::id()
            ));
            match std::fs::create_dir(&dir) {
                Ok(()) => return Ok(Self(dir)),
                Err(e) if e.kind() == ErrorKind::AlreadyExists => last = Some(e),
                Err(e) => {
                    return Err(format!(
                        "cannot create a directory in {}: {e}",
                        base.display()
                    ))
                }
            }
        }
        Err(format!(
            "cannot create a fresh directory in {}: {}",
            base.display(),
            last.map_or_else(String::new, |e| e.to_string())
        ))
    }
}

impl Drop for TempDir {
    fn drop(&mut self) {
        let _ = std::fs::remove_dir_all(&self.0);
    }
}

/// The agent processes; any still running when this is dropped are killed (by pid: only
/// these children) and reaped.
struct Agents {
    children: Vec<Child>,
    logs: Vec<PathBuf>,
}

impl Agents {
    /// The last lines agent `i` wrote on its stderr.
    fn log(&self, i: usize) -> String {
        let text = self
            .logs
            .get(i)
            .and_then(|p| std::fs::read_to_string(p).ok())
            .unwrap_or_default();
        let lines: Vec<&str> = text.lines().rev().take(5).collect();
        let tail: Vec<&str> = lines.into_iter().rev().collect();
        if tail.is_empty() {
            "(nothing on its stderr)".into()
        } else {
            tail.join(" | ")
        }
    }

    /// An error if some agent has exited (before the run was over).
    fn check_alive(&mut self) -> Result<(), String> {
        for i in 0..self.children.len() {
            if let Ok(Some(status)) = self.children[i].try_wait() {
                return Err(format!(
                    "{} exited early ({status}): {}",
                    agent_role(i),
                    self.log(i)
                ));
            }
        }
        Ok(())
    }

    /// Waits for every agent to exit (they were told to stop); an error if one failed.
    fn reap(&mut self) -> Result<(), String> {
        let mut errors = Vec::new();
        for i in 0..self.children.len() {
            match self.children[i].wait() {
                Ok(st) if st.success() => {}
                Ok(st) => errors.push(format!("{} {st}: {}", agent_role(i), self.log(i))),
                Err(e) => errors.push(format!("cannot reap {}: {e}", agent_role(i))),
            }
        }
        if errors.is_empty() {
            Ok(())
        } else {
            Err(errors.join("; "))
        }
    }
}

impl Drop for Agents {
    fn drop(&mut self) {
        for c in &mut self.children {
            if matches!(c.try_wait(), Ok(None)) {
                let _ = c.kill();
            }
            let _ = c.wait();
        }
    }
}

/// Accepts the N agents' connections and hellos; `streams[i]` is agent i's.
fn accept_all(
    listener: &UnixListener,
    agents: &mut Agents,
    loaded: &Loaded,
    timeout: Duration,
) -> Result<Vec<UnixStream>, String> {
    let n = loaded.model.agents();
    let mut slots: Vec<Option<UnixStream>> = (0..n).map(|_| None).collect();
    let mut got = 0;
    let start = Instant::now();
    while got < n {
        match listener.accept() {
            Ok((mut stream, _)) => {
                // Accepted sockets do not inherit the listener's O_NONBLOCK on Linux; be sure.
                stream
                    .set_nonblocking(false)
                    .and_then(|()| stream.set_read_timeout(Some(timeout)))
                    .map_err(|e| format!("accepted connection: {e}"))?;
                let mut hello = [0; HELLO_LEN];
                stream
                    .read_exact(&mut hello)
                    .map_err(|e| format!("an agent connected but sent no hello: {e}"))?;
                let (i, hash) = decode_hello(&hello)?;
                let i = usize::try_from(i).ok().filter(|&i| i < n).ok_or_else(|| {
                    format!("an agent says it is agent {i}; the scenario has {n} agents")
                })?;
                if hash != loaded.hash {
                    return Err(format!(
                        "{} loaded another scenario (sha256 {}) than the plant (sha256 {})",
                        agent_role(i),
                        hex(&hash),
                        hex(&loaded.hash)
                    ));
                }
                if slots[i].replace(stream).is_some() {
                    return Err(format!("{} connected twice", agent_role(i)));
                }
                got += 1;
            }
            Err(e) if e.kind() == ErrorKind::WouldBlock || e.kind() == ErrorKind::Interrupted => {
                agents.check_alive()?;
                let left = timeout.saturating_sub(start.elapsed());
                if left.is_zero() {
                    return Err(format!(
                        "only {got} of {n} agents connected within {timeout:?}"
                    ));
                }
                // Woken at once by a connection; the slice only bounds how late an agent that
                // died before connecting is noticed.
                let ms = left.as_millis().clamp(1, 50) as u16;
                let mut fds = [PollFd::new(listener.as_fd(), PollFlags::POLLIN)];
                match nix::poll::poll(&mut fds, PollTimeout::from(ms)) {
                    Ok(_) | Err(nix::errno::Errno::EINTR) => {}
                    Err(e) => return Err(format!("poll on the plant's socket: {e}")),
                }
            }
            Err(e) => return Err(format!("accept on the plant's socket: {e}")),
        }
    }
    Ok(slots.into_iter().flatten().collect())
}

/// Collects the loop latency of every tick after the warm-up.
struct Meter {
    hist: hdrhistogram::Histogram<u64>,
    start: Instant,
}

impl Meter {
    /// A histogram of ns from 1 ns to 1 h, 3 significant digits (as the runtime's plant).
    fn new() -> Self {
        Self {
            hist: hdrhistogram::Histogram::new_with_bounds(1, 3_600_000_000_000, 3)
                .expect("static bounds are valid"),
            start: Instant::now(),
        }
    }

    /// Tick `k` took `loop_ns`.
    #[inline]
    fn record(&mut self, k: u64, loop_ns: u64) {
        if k >= WARMUP {
            self.hist.saturating_record(loop_ns.max(1));
        }
    }

    /// The figures of `loops` ticks, till now.
    fn stats(&self, loops: u64) -> LoopStats {
        LoopStats {
            ticks: loops,
            measured: self.hist.len(),
            seconds: self.start.elapsed().as_secs_f64(),
            loop_us: percentiles(&self.hist),
            ..LoopStats::default()
        }
    }
}

/// Whether every coordinate of `x` is finite.
fn finite(x: &[Vec3]) -> bool {
    x.iter().all(|p| p.iter().all(|c| c.is_finite()))
}

/// The plant's ticks over the connected agents; ends with a stop frame and every agent's EOF.
fn plant_loop(loaded: &Loaded, streams: Vec<UnixStream>, s: &Settings) -> Result<Baseline, String> {
    let model = &loaded.model;
    let n = model.agents();
    let mut nonblocking = false;
    for (i, st) in streams.iter().enumerate() {
        nonblocking = configure(st, s.wait, s.timeout)
            .map_err(|e| format!("socket of {}: {e}", agent_role(i)))?;
    }
    let mut inboxes: Vec<Inbox> = streams
        .into_iter()
        .map(|st| Inbox::new(st, CONTROL_LEN))
        .collect();
    let ticks = s.ticks.min(model.ticks);
    let mut mode = ModeState::initial(model);
    let mut x = model.x0.clone();
    let mut next = model.x0.clone();
    let mut controls = vec![AgentControl::default(); n];
    let mut frame = Vec::new();
    let mut end = End::Horizon;
    // The tick of `x`, and the loops run.
    let (mut at, mut loops) = (0, 0);
    let header = |k: u64, mode: &ModeState, flags| StateHeader {
        flags,
        tick: k,
        t: model.time(k),
        formation: mode.formation as u32,
        coupling: mode.coupling as u32,
        n: n as u32,
    };
    let mut meter = Meter::new();
    for k in 0..=ticks {
        let t0 = Instant::now();
        encode_state(&header(k, &mode, 0), &x, &mut frame);
        for (i, b) in inboxes.iter_mut().enumerate() {
            send_frame(&mut b.stream, &frame, nonblocking, s.wait, s.timeout)
                .map_err(|e| format!("tick {k}: sending the state to {}: {e}", agent_role(i)))?;
        }
        receive_all(&mut inboxes, s.wait, s.timeout).map_err(|(i, e)| {
            format!(
                "tick {k}: waiting for the control of {}: {e}",
                agent_role(i)
            )
        })?;
        for (i, b) in inboxes.iter_mut().enumerate() {
            let c = decode_control(b.frame())?;
            b.reset();
            if c.tick != k || c.agent != i as u64 {
                return Err(format!(
                    "tick {k}: on the socket of {} a control of tick {} from agent {}",
                    agent_role(i),
                    c.tick,
                    c.agent
                ));
            }
            controls[i] = c.control;
        }
        meter.record(k, t0.elapsed().as_nanos() as u64);
        loops = k + 1;
        if k == ticks {
            // The horizon: its controls are collected, not applied.
            break;
        }
        let step = coordinator_step(model, &mode, k, &x, &[]);
        plant_step(model, &x, k, mode.formation, &controls, &mut next);
        if !finite(&next) {
            end = End::Diverged(k + 1);
            break;
        }
        mode = step.next;
        std::mem::swap(&mut x, &mut next);
        at = k + 1;
    }
    let stats = meter.stats(loops);
    encode_state(&header(at, &mode, FLAG_STOP), &x, &mut frame);
    for (i, b) in inboxes.iter_mut().enumerate() {
        send_frame(&mut b.stream, &frame, nonblocking, s.wait, s.timeout)
            .map_err(|e| format!("sending stop to {}: {e}", agent_role(i)))?;
    }
    // An agent that read the stop frame exits; its socket then reads as EOF.
    for (i, b) in inboxes.iter_mut().enumerate() {
        let st = &mut b.stream;
        st.set_nonblocking(false)
            .and_then(|()| st.set_read_timeout(Some(s.timeout)))
            .map_err(|e| format!("socket of {}: {e}", agent_role(i)))?;
        let mut sink = [0; CONTROL_LEN];
        loop {
            match st.read(&mut sink) {
                Ok(0) => break,
                Ok(_) => {}
                Err(e) if e.kind() == ErrorKind::Interrupted => {}
                Err(e) if e.kind() == ErrorKind::ConnectionReset => break,
                Err(e) => {
                    return Err(format!("waiting for {} to exit: {e}", agent_role(i)));
                }
            }
        }
    }
    Ok(Baseline {
        stats,
        per_control: false,
        final_x: x,
        end,
    })
}

/// Runs the uds baseline with the agent binary `agent_exe`: N agent processes on the
/// scenario file `scenario` (which `loaded` was loaded from), to State(`s.ticks`) (at most the
/// horizon) in lockstep with `s.wait`, placed by `place` (the plant on a thread of its own;
/// each agent process pinned right after it is spawned).
pub fn uds_with_agent(
    agent_exe: &Path,
    scenario: &Path,
    loaded: &Loaded,
    s: &Settings,
    place: &Placement,
) -> Result<Baseline, BenchError> {
    let model = &loaded.model;
    let n = model.agents();
    let uds = BenchError::Uds;
    if !agent_exe.is_file() {
        return Err(uds(format!(
            "{} is missing: build it with `cargo build -p hmas-bench --bins`",
            agent_exe.display()
        )));
    }
    if !scenario.is_file() {
        return Err(uds(format!(
            "scenario file {} does not exist (the agents load it)",
            scenario.display()
        )));
    }
    let plant_place = cpu_set(place, PLANT_ROLE)?;
    let agent_places = (0..n)
        .map(|i| cpu_set(place, &agent_role(i)))
        .collect::<Result<Vec<_>, _>>()?;
    let dir = TempDir::new().map_err(uds)?;
    let socket = dir.0.join("plant.sock");
    // sun_path holds 108 bytes, the terminating NUL included.
    if socket.as_os_str().len() >= 108 {
        return Err(uds(format!(
            "socket path {} is too long for a Unix socket (set TMPDIR to a shorter directory)",
            socket.display()
        )));
    }
    let listener = UnixListener::bind(&socket)
        .map_err(|e| uds(format!("cannot listen on {}: {e}", socket.display())))?;
    listener
        .set_nonblocking(true)
        .map_err(|e| uds(format!("{}: {e}", socket.display())))?;
    let mut agents = Agents {
        children: Vec::with_capacity(n),
        logs: Vec::with_capacity(n),
    };
    let timeout_ms = s.timeout.as_millis().clamp(1, u64::MAX as u128) as u64;
    for (i, agent_place) in agent_places.iter().enumerate() {
        let log = dir.0.join(format!("{}.stderr", agent_role(i)));
        let err = File::create(&log).map_err(|e| uds(format!("{}: {e}", log.display())))?;
        let child = Command::new(agent_exe)
            .arg("--socket")
            .arg(&socket)
            .arg("--scenario")
            .arg(scenario)
            .arg("--index")
            .arg(i.to_string())
            .arg("--wait")
            .arg(s.wait.to_string())
            .arg("--timeout-ms")
            .arg(timeout_ms.to_string())
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(err)
            .spawn()
            .map_err(|e| uds(format!("cannot start {}: {e}", agent_exe.display())))?;
        let pid = child.id();
        agents.children.push(child);
        agents.logs.push(log);
        pin_child(pid, &agent_role(i), agent_place)?;
    }
    let result = std::thread::scope(|scope| {
        let agents = &mut agents;
        std::thread::Builder::new()
            .name(PLANT_ROLE.into())
            .spawn_scoped(scope, move || {
                pin(0, PLANT_ROLE, &plant_place)?;
                let streams = accept_all(&listener, agents, loaded, s.timeout).map_err(uds)?;
                drop(listener);
                plant_loop(loaded, streams, s).map_err(uds)
            })
            .map_err(|source| BenchError::Spawn {
                role: PLANT_ROLE.into(),
                source,
            })?
            .join()
            .unwrap_or_else(|_| {
                Err(BenchError::Panicked {
                    role: PLANT_ROLE.into(),
                })
            })
    });
    match result {
        Ok(b) => {
            agents.reap().map_err(uds)?;
            Ok(b)
        }
        // An agent's own account of what went wrong beats a broken pipe.
        Err(BenchError::Uds(e)) => match agents.check_alive() {
            Err(dead) if !e.contains(&dead) => Err(uds(format!("{e} ({dead})"))),
            _ => Err(uds(e)),
        },
        Err(e) => Err(e),
    }
}

/// Pins the agent process `pid` to `place`.
fn pin_child(pid: u32, role: &str, place: &Option<CpuPlace>) -> Result<(), BenchError> {
    let pid = i32::try_from(pid)
        .map_err(|_| BenchError::Uds(format!("{role}: pid {pid} out of range")))?;
    pin(pid, role, place)
}
