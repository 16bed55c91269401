//! The wait strategies ([`hmas_runtime::wait`]) over iceoryx2: a blocking wait sleeps on a
//! listener, and a stop is a signal to the process.
//!
//! Every strategy waits for the same condition, "the poll closure yields a value (typically
//! `subscriber.receive()` returned a sample) or, while blocking, a notification arrived on the
//! listener, after which the closure is polled again"; only how the time in between is spent
//! differs. A notification that arrives between a poll and the blocking call is not lost:
//! iceoryx2 latches event ids in the listener until they are collected.
//!
//! A process that may block ([`WaitStrategy::may_block`]) needs its peers to notify after
//! publishing. All processes of one run use one strategy, so a sender can use `may_block` of
//! its own strategy to decide.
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

use core::time::Duration;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};

use hmas_runtime::wait::Wait;
pub use hmas_runtime::wait::{ParseWaitError, WaitStrategy};

use crate::BusError;
use iceoryx2::port::listener::{Listener, ListenerWaitError};

/// The longest a blocking wait sleeps before it looks at the termination flag again.
pub const STOP_SLICE: Duration = Duration::from_millis(10);

/// How long one sleep of a blocking wait with `left` to go may be: at most [`STOP_SLICE`], and
/// at least 1 µs. iceoryx2 0.10's listener sets its socket's `SO_RCVTIMEO` to the timeout in
/// whole µs, and a zero timeout there means none: a wait with under 1 µs left slept until the
/// next notification, and one that came from nowhere stalled the process (a real-time plant
/// across hosts, silent for a second in `recvfrom`, at tick 11 083).
pub fn slice(left: Duration) -> Duration {
    left.clamp(Duration::from_micros(1), STOP_SLICE)
}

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

/// The termination flag itself (after [`handle_termination`]), for a link that waits on its
/// own: set once SIGINT or SIGTERM has arrived.
pub fn termination_flag() -> Arc<AtomicBool> {
    STOP.get().cloned().unwrap_or_default()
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

/// Waits as `strategy` says until `poll` yields a value, at most `timeout` (then
/// [`BusError::Timeout`] naming `what`). `listener` is the `*.ready` listener that the
/// producers of the awaited input notify (a [`services::Listener`](crate::services::Listener)
/// in a run); `poll` is typically `|| subscriber.receive()` (an error of `poll` is returned as
/// [`BusError::Iceoryx`]).
pub fn wait_for<S, T, E>(
    strategy: WaitStrategy,
    listener: &Listener<S>,
    timeout: Duration,
    what: &'static str,
    mut poll: impl FnMut() -> Result<Option<T>, E>,
) -> Result<T, BusError>
where
    S: iceoryx2::service::Service,
    E: std::error::Error + Send + Sync + 'static,
{
    strategy.wait_for(
        timeout,
        what,
        Wait {
            poll: move || poll().map_err(|e| BusError::ice(what, e)),
            check: check_stop,
            block: |left: Duration| match listener.timed_wait(|_| {}, slice(left)) {
                // A signal (SIGCONT after SIGSTOP, SIGCHLD, …) woke the wait: look again.
                Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
                Err(e) => Err(BusError::ice(what, e)),
            },
        },
    )
}
