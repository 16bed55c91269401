//! Wait strategies, chosen by the user (`--wait block|spin-then-block|yield|spin`), and the
//! one loop every link waits with.
//!
//! On a 2-vCPU machine the wait strategy and the CPU placement decide the loop latency
//! (docs/architecture.md, "Measured facts about this machine"): a blocking wake-up across
//! cores costs ~70 µs because an idle vCPU halts, busy-polling costs a core per process but
//! ~1 µs, and busy-polling two processes on one core is catastrophic (ms). So the strategy is
//! the user's choice, and it means the same over every link: [`WaitStrategy::wait_for`] is
//! given how to look for the input (`poll`), how to sleep until it may have come (`block`: a
//! listener, a channel, `poll(2)` on a socket) and how to tell a stop (`check`); only how the
//! time between polls is spent differs between the strategies. [`Waiting`] is what every link
//! is given: the strategy, the timeout, the stop flag and the beat between polls, and
//! [`Waiting::until`] is the one wait of every link.

use core::fmt;
use core::str::FromStr;
use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Instant;

/// A wait that ran out of time: after how long, waiting for what.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct TimedOut {
    /// How long it waited.
    pub after: Duration,
    /// For what.
    pub what: &'static str,
}

impl From<TimedOut> for crate::LinkError {
    fn from(t: TimedOut) -> Self {
        Self::Timeout {
            after: t.after,
            what: t.what,
        }
    }
}

/// The longest a blocking wait of any link sleeps before it looks at the stop flag (and beats)
/// again: a stop request is seen within this long, whatever the link.
pub const STOP_SLICE: Duration = Duration::from_millis(10);

/// How long one sleep of a blocking wait with `left` to go may be: at most [`STOP_SLICE`], and
/// at least 1 µs. (iceoryx2 0.10's listener sets its socket's `SO_RCVTIMEO` to the timeout in
/// whole µs, and a zero timeout there means none: a wait with under 1 µs left slept until the
/// next notification, and one that came from nowhere stalled the process — a real-time plant
/// across hosts, silent for a second in `recvfrom`, at tick 11 083. The floor costs the other
/// links nothing.)
pub fn slice(left: Duration) -> Duration {
    left.clamp(Duration::from_micros(1), STOP_SLICE)
}

/// How the ports of a link wait: the strategy, how long before a peer counts as gone, whether
/// a peer may block, the flag that stops every wait, and what to do between polls. Every link
/// takes one (iceoryx2, threads over channels in [`crate::threads`], Unix sockets, zenoh); a
/// run process makes its own from its arguments, with the process's termination flag as
/// `stop` and its liveness beat as `between`.
#[derive(Clone, Debug)]
pub struct Waiting {
    /// Block, spin, …
    pub strategy: WaitStrategy,
    /// The bound of every wait but the plant's control deadline (given per call).
    pub timeout: Duration,
    /// Whether another process of the run may block, whatever this one's strategy: then a
    /// link that wakes blocked readers (iceoryx2's listeners) wakes them after every sample
    /// (`hmas run --coordinator-wait block` beside busy-polling others).
    pub peers_block: bool,
    /// Set, every wait of every port opened with (a clone of) this returns
    /// [`LinkError::Interrupted`](crate::LinkError::Interrupted), and nothing more is
    /// published; a process shares it with its SIGINT/SIGTERM handler.
    pub stop: Arc<AtomicBool>,
    /// Called between the polls of every wait (a process beats to its supervisor there).
    pub between: fn(),
}

impl Waiting {
    /// Waiting with `strategy`, giving up after `timeout`, with a stop flag of its own, no
    /// peer that blocks unless the strategy does, and nothing between polls.
    pub fn new(strategy: WaitStrategy, timeout: Duration) -> Self {
        Self {
            strategy,
            timeout,
            peers_block: false,
            stop: Arc::default(),
            between: || {},
        }
    }

    /// Asks every wait of the ports opened with this flag to end
    /// ([`LinkError::Interrupted`](crate::LinkError::Interrupted)).
    pub fn stop(&self) {
        self.stop.store(true, Ordering::Relaxed);
    }

    /// Whether a stop was asked for: a link publishes nothing after that (a reader that is
    /// ending, the recorder finishing its file, would lose one sample to back-pressure and
    /// take a later one: a gap; stopping keeps a prefix).
    pub fn stopping(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }

    /// [`LinkError::Interrupted`](crate::LinkError::Interrupted) once stopped; calls
    /// [`Waiting::between`] first (every wait's `check`).
    pub fn check(&self) -> Result<(), crate::LinkError> {
        (self.between)();
        match self.stopping() {
            true => Err(crate::LinkError::Interrupted),
            false => Ok(()),
        }
    }

    /// Whether a publisher wakes its readers after each sample: when this process may block
    /// (its peers wait as it does) or a peer may ([`Waiting::peers_block`]).
    pub fn wakes_readers(&self) -> bool {
        self.strategy.may_block() || self.peers_block
    }

    /// Waits with this strategy until `poll` yields, at most `timeout`, checking for a stop
    /// between polls and sleeping with `block` (at most the time given: a
    /// [`slice`] of what is left).
    pub fn until<T>(
        &self,
        timeout: Duration,
        what: &'static str,
        poll: impl FnMut() -> Result<Option<T>, crate::LinkError>,
        mut block: impl FnMut(Duration) -> Result<(), crate::LinkError>,
    ) -> Result<T, crate::LinkError> {
        self.strategy.wait_for(
            timeout,
            what,
            Wait {
                poll,
                check: || self.check(),
                block: |left| block(slice(left)),
            },
        )
    }
}

/// How one wait reaches its input: the link's part of [`WaitStrategy::wait_for`].
pub struct Wait<P, C, B> {
    /// Looks for the input once, without waiting.
    pub poll: P,
    /// Called between polls: an error (a stop request) ends the wait.
    pub check: C,
    /// Sleeps at most the given time or until the input may have come (blocking strategies
    /// only); a spurious wake-up is fine, the input is polled again.
    pub block: B,
}

/// How a process spends the time until its input is there.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum WaitStrategy {
    /// Block until woken (with a timeout, so that a dead peer is noticed). Cheapest in CPU,
    /// slowest across cores.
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

    /// Whether this strategy can end up blocked (then the peers must wake it: notify after
    /// publishing; with [`WaitStrategy::Spin`] and [`WaitStrategy::Yield`] that is optional).
    pub fn may_block(&self) -> bool {
        matches!(self, Self::Block | Self::SpinThenBlock { .. })
    }

    /// Waits until `poll` yields a value, at most `timeout` (then the error made of
    /// [`TimedOut`] naming `what`).
    pub fn wait_for<T, E: From<TimedOut>>(
        &self,
        timeout: Duration,
        what: &'static str,
        mut w: Wait<
            impl FnMut() -> Result<Option<T>, E>,
            impl FnMut() -> Result<(), E>,
            impl FnMut(Duration) -> Result<(), E>,
        >,
    ) -> Result<T, E> {
        let start = Instant::now();
        let expired = || {
            (start.elapsed() > timeout).then_some(TimedOut {
                after: timeout,
                what,
            })
        };
        match *self {
            Self::Spin => loop {
                // Reading the clock costs ~25 ns; look at it only every 256 polls.
                if let Some(v) = spin(256, &mut w.poll)? {
                    return Ok(v);
                }
                (w.check)()?;
                if let Some(t) = expired() {
                    return Err(t.into());
                }
            },
            Self::Yield => loop {
                if let Some(v) = (w.poll)()? {
                    return Ok(v);
                }
                (w.check)()?;
                if let Some(t) = expired() {
                    return Err(t.into());
                }
                std::thread::yield_now();
            },
            Self::SpinThenBlock { spins } => match spin(spins, &mut w.poll)? {
                Some(v) => Ok(v),
                None => block(start, timeout, what, w),
            },
            Self::Block => block(start, timeout, what, w),
        }
    }
}

/// Polls up to `n` times, busily; what came, if anything did.
fn spin<T, E>(n: u32, poll: &mut impl FnMut() -> Result<Option<T>, E>) -> Result<Option<T>, E> {
    for _ in 0..n {
        if let Some(v) = poll()? {
            return Ok(Some(v));
        }
        core::hint::spin_loop();
    }
    Ok(None)
}

/// Polls, and blocks in between, until the input is there or `timeout` from `start` passed.
fn block<T, E: From<TimedOut>>(
    start: Instant,
    timeout: Duration,
    what: &'static str,
    mut w: Wait<
        impl FnMut() -> Result<Option<T>, E>,
        impl FnMut() -> Result<(), E>,
        impl FnMut(Duration) -> Result<(), E>,
    >,
) -> Result<T, E> {
    loop {
        if let Some(v) = (w.poll)()? {
            return Ok(v);
        }
        (w.check)()?;
        let Some(left) = timeout
            .checked_sub(start.elapsed())
            .filter(|d| !d.is_zero())
        else {
            return Err(TimedOut {
                after: timeout,
                what,
            }
            .into());
        };
        (w.block)(left)?;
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
