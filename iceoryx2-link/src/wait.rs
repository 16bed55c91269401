//! The wait strategies ([`hmas_runtime::wait`]) over iceoryx2: a blocking wait sleeps on a
//! listener, in [slices](hmas_runtime::wait::slice) of at most the stop slice.
//!
//! Every strategy waits for the same condition, "the poll closure yields a value (typically
//! `subscriber.receive()` returned a sample) or, while blocking, a notification arrived on the
//! listener, after which the closure is polled again"; only how the time in between is spent
//! differs. A notification that arrives between a poll and the blocking call is not lost:
//! iceoryx2 latches event ids in the listener until they are collected.
//!
//! A process that may block needs its peers to notify after publishing
//! ([`Waiting::wakes_readers`]).
//!
//! A wait that a signal interrupts (SIGCONT after SIGSTOP, say) is not an error: it polls and
//! waits again. A stop request is the [`Waiting::stop`] flag, looked at between polls.

use core::time::Duration;

use hmas_runtime::wait::Waiting;
use hmas_runtime::LinkError;

use crate::BusError;
use iceoryx2::port::listener::{Listener, ListenerWaitError};

/// Waits as `w` says until `poll` yields a value, at most `timeout` (then
/// [`LinkError::Timeout`] naming `what`). `listener` is the `*.ready` listener that the
/// producers of the awaited input notify (a [`services::Listener`](crate::services::Listener)
/// in a run); `poll` is typically `|| subscriber.receive()` (an error of `poll` is a
/// [`BusError::Iceoryx`] in a [`LinkError::Transport`]).
pub fn wait_for<S, T, E>(
    w: &Waiting,
    listener: &Listener<S>,
    timeout: Duration,
    what: &'static str,
    mut poll: impl FnMut() -> Result<Option<T>, E>,
) -> Result<T, LinkError>
where
    S: iceoryx2::service::Service,
    E: std::error::Error + Send + Sync + 'static,
{
    w.until(
        timeout,
        what,
        move || poll().map_err(|e| BusError::ice(what, e).into()),
        |slice: Duration| sleep(listener, slice, what),
    )
}

/// Sleeps on `listener` for at most `slice` (a [`hmas_runtime::wait::slice`]: never under
/// 1 µs, which iceoryx2 0.10 would take for no timeout at all); a signal ends the sleep early.
pub(crate) fn sleep<S: iceoryx2::service::Service>(
    listener: &Listener<S>,
    slice: Duration,
    what: &'static str,
) -> Result<(), LinkError> {
    match listener.timed_wait(|_| {}, slice) {
        // A signal (SIGCONT after SIGSTOP, SIGCHLD, …) woke the wait: look again.
        Ok(_) | Err(ListenerWaitError::InterruptSignal) => Ok(()),
        Err(e) => Err(BusError::ice(what, e).into()),
    }
}
