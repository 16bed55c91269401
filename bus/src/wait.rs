//! Wait strategies, chosen by the user (`--wait block|spin-then-block|yield|spin`).
//!
//! On this 2-vCPU machine the wait strategy and the CPU placement decide the loop latency
//! (docs/architecture.md, "Measured facts about this machine"): a blocking wake-up across
//! cores costs ~70 µs because an idle vCPU halts, busy-polling costs a core per process but
//! ~1 µs, and busy-polling two processes on one core is catastrophic (ms). So the strategy is
//! the user's choice.
//!
//! Every strategy waits for the same condition, "the poll closure yields a value (typically
//! `subscriber.receive()` returned a sample) or, while blocking, a notification arrived on the
//! listener, after which the closure is polled again"; only how the time in between is spent
//! differs. A notification that arrives between a poll and the blocking call is not lost:
//! iceoryx2 latches event ids in the listener until they are collected.
//!
//! A process that may block ([`WaitStrategy::may_block`]) needs its peers to notify after
//! publishing; with [`WaitStrategy::Spin`] and [`WaitStrategy::Yield`] notifying is optional.
//! All processes of one run use one strategy, so a sender can use `may_block` of its own
//! strategy to decide.
//!
//! A wait that a signal interrupts (SIGCONT after SIGSTOP, say) is not an error: it polls and
//! waits again.
//!
//! SIGINT and SIGTERM: iceoryx2's own handler is off (it would be installed only on a
//! process's first blocking wait, so a spinning process would die by the default action). A
//! process calls [`handle_termination`] once; from then on a signal only sets a flag, every
//! strategy looks at it between polls (a blocking wait sleeps in slices of at most
//! [`STOP_SLICE`]) and returns [`BusError::Interrupted`], and the process ends cleanly — a
//! recorder finishes its file.

use core::fmt;
use core::str::FromStr;
use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Instant;

use crate::services::Listener;
use crate::BusError;
use iceoryx2::port::listener::ListenerWaitError;

/// The longest a blocking wait sleeps before it looks at the termination flag again.
pub const STOP_SLICE: Duration = Duration::from_millis(10);

static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Makes SIGINT and SIGTERM set this process's termination flag instead of ending it (call it
/// once, early; later calls do nothing). Every wait then returns [`BusError::Interrupted`].
pub fn handle_termination() -> Result<(), BusError> {
    if STOP.get().is_some() {
        return Ok(());
    }
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&flag))
            .map_err(|e| BusError::io(std::path::Path::new("signal handler"), e))?;
    }
    let _ = STOP.set(flag);
    Ok(())
}

/// Whether SIGINT or SIGTERM has arrived (after [`handle_termination`]).
pub fn termination_requested() -> bool {
    STOP.get().is_some_and(|f| f.load(Ordering::Relaxed))
}

/// [`BusError::Interrupted`] once a termination was requested; called between polls, so it
/// also beats ([`crate::liveness::waiting`]).
pub(crate) fn check_stop() -> Result<(), BusError> {
    crate::liveness::waiting();
    if termination_requested() {
        Err(BusError::Interrupted)
    } else {
        Ok(())
    }
}

/// How a process spends the time until its input is there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Block on the listener (with a timeout, so that a dead peer is noticed). Cheapest in
    /// CPU, slowest across cores.
    Block,
    /// Busy-poll `spins` times, then block.
    SpinThenBlock {
        /// How many polls before blocking.
        spins: u32,
    },
    /// Poll, and `sched_yield` between polls: good when processes share a core.
    Yield,
    /// Busy-poll: fastest with a core per process, disastrous when processes share a core.
    Spin,
}

impl WaitStrategy {
    /// The names [`FromStr`] accepts (`spin-then-block` also as `spin-then-block:<spins>`).
    pub const NAMES: [&'static str; 4] = ["block", "spin-then-block", "yield", "spin"];

    /// The spins of `spin-then-block` without an explicit count. One poll of a subscriber
    /// costs ~0.15 µs here, so 200 spins are ~30 µs: longer than a busy-polled round trip
    /// (~1.3 µs across cores), shorter than a cross-core wake-up (~60 µs), and short enough
    /// not to starve a peer on the same core for long (measured: 10 000 spins made a one-core
    /// round trip 1.45 ms, 200 spins 37 µs).
    pub const DEFAULT_SPINS: u32 = 200;

    /// Whether this strategy can end up blocked on a listener (then the peers must notify).
    pub fn may_block(&self) -> bool {
        matches!(self, Self::Block | Self::SpinThenBlock { .. })
    }

    /// Waits until `poll` yields a value, at most `timeout` (then [`BusError::Timeout`] naming
    /// `what`). `listener` is the `*.ready` listener that the producers of the awaited input
    /// notify; `poll` is typically `|| subscriber.receive()` (an error of `poll` is returned
    /// as [`BusError::Iceoryx`]).
    pub fn wait_for<T, E>(
        &self,
        listener: &Listener,
        timeout: Duration,
        what: &'static str,
        mut poll: impl FnMut() -> Result<Option<T>, E>,
    ) -> Result<T, BusError>
    where
        E: std::error::Error + Send + Sync + 'static,
    {
        let mut poll = move || poll().map_err(|e| BusError::ice(what, e));
        let start = Instant::now();
        match *self {
            Self::Spin => loop {
                // Reading the clock costs ~25 ns; look at it only every 256 polls.
                for _ in 0..256 {
                    if let Some(v) = poll()? {
                        return Ok(v);
                    }
                    core::hint::spin_loop();
                }
                check_stop()?;
                if start.elapsed() > timeout {
                    return Err(BusError::Timeout(timeout, what));
                }
            },
            Self::Yield => loop {
                if let Some(v) = poll()? {
                    return Ok(v);
                }
                check_stop()?;
                if start.elapsed() > timeout {
                    return Err(BusError::Timeout(timeout, what));
                }
                std::thread::yield_now();
            },
            Self::SpinThenBlock { spins } => {
                for _ in 0..spins {
                    if let Some(v) = poll()? {
                        return Ok(v);
                    }
                    core::hint::spin_loop();
                }
                block(listener, start, timeout, what, poll)
            }
            Self::Block => block(listener, start, timeout, what, poll),
        }
    }
}

fn block<T>(
    listener: &Listener,
    start: Instant,
    timeout: Duration,
    what: &'static str,
    mut poll: impl FnMut() -> Result<Option<T>, BusError>,
) -> Result<T, BusError> {
    loop {
        if let Some(v) = poll()? {
            return Ok(v);
        }
        check_stop()?;
        let Some(left) = timeout
            .checked_sub(start.elapsed())
            .filter(|d| !d.is_zero())
        else {
            return Err(BusError::Timeout(timeout, what));
        };
        match listener.timed_wait(|_| {}, left.min(STOP_SLICE)) {
            // A signal (SIGCONT after SIGSTOP, SIGCHLD, …) woke the wait: look again.
            Ok(_) | Err(ListenerWaitError::InterruptSignal) => {}
            Err(e) => return Err(BusError::ice(what, e)),
        }
    }
}

impl fmt::Display for WaitStrategy {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Self::Block => f.write_str("block"),
            Self::SpinThenBlock { spins } if *spins == Self::DEFAULT_SPINS => {
                f.write_str("spin-then-block")
            }
            Self::SpinThenBlock { spins } => write!(f, "spin-then-block:{spins}"),
            Self::Yield => f.write_str("yield"),
            Self::Spin => f.write_str("spin"),
        }
    }
}

/// A name that is no [`WaitStrategy`].
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown wait strategy `{0}`: expected one of block, spin-then-block (or \
     spin-then-block:<spins>), yield, spin"
)]
pub struct ParseWaitError(pub String);

impl FromStr for WaitStrategy {
    type Err = ParseWaitError;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let bad = || ParseWaitError(s.to_owned());
        Ok(match s {
            "block" => Self::Block,
            "spin-then-block" => Self::SpinThenBlock {
                spins: Self::DEFAULT_SPINS,
            },
            "yield" => Self::Yield,
            "spin" => Self::Spin,
            _ => match s.strip_prefix("spin-then-block:") {
                Some(n) => Self::SpinThenBlock {
                    spins: n.parse().map_err(|_| bad())?,
                },
                None => return Err(bad()),
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for name in WaitStrategy::NAMES {
            let w: WaitStrategy = name.parse().unwrap();
            assert_eq!(w.to_string(), name);
        }
        let w: WaitStrategy = "spin-then-block:50".parse().unwrap();
        assert_eq!(w, WaitStrategy::SpinThenBlock { spins: 50 });
        assert_eq!(w.to_string(), "spin-then-block:50");
        let e = "busy".parse::<WaitStrategy>().unwrap_err().to_string();
        for name in WaitStrategy::NAMES {
            assert!(e.contains(name), "{e}");
        }
        assert!("spin-then-block:x".parse::<WaitStrategy>().is_err());
        assert!(WaitStrategy::Block.may_block() && !WaitStrategy::Spin.may_block());
    }
}
