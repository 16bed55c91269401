//! How a run process is asked to stop: SIGINT and SIGTERM set one flag of the process, which
//! every wait of every link looks at between polls (it is the [`Waiting::stop`] of the ports
//! the process opens, [`waiting`]), so the process leaves its loop at its next wait and ends
//! cleanly — a recorder finishes its file.
//!
//! The flag, not the signals' default action: iceoryx2 installs a handler of its own only on a
//! process's first blocking wait, so a spinning process would die by the default action, and
//! every link would need its own way to hear of a stop. iceoryx2's handling is turned off
//! (`hmas-iceoryx2` makes its nodes without it); this is the one handler.

use hmas_runtime::wait::{WaitStrategy, Waiting};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{Arc, OnceLock};
use std::time::Duration;

static STOP: OnceLock<Arc<AtomicBool>> = OnceLock::new();

/// Makes SIGINT and SIGTERM set this process's termination flag instead of ending it (call it
/// once, early; later calls do nothing).
pub fn handle_termination() -> std::io::Result<()> {
    if STOP.get().is_some() {
        return Ok(());
    }
    let flag = Arc::new(AtomicBool::new(false));
    for sig in [signal_hook::consts::SIGINT, signal_hook::consts::SIGTERM] {
        signal_hook::flag::register(sig, Arc::clone(&flag))?;
    }
    let _ = STOP.set(flag);
    Ok(())
}

/// The termination flag itself (after [`handle_termination`]; before, a flag nothing sets).
pub fn flag() -> Arc<AtomicBool> {
    STOP.get().cloned().unwrap_or_default()
}

/// Whether SIGINT or SIGTERM has arrived (after [`handle_termination`]).
pub fn requested() -> bool {
    STOP.get().is_some_and(|f| f.load(Ordering::Relaxed))
}

/// How the ports of this process wait: `strategy`, giving up on a peer after `timeout`, waking
/// readers after every sample when `peers_block`, stopped by the termination flag and beating
/// to the run's supervisor between polls ([`crate::liveness::waiting`]).
pub fn waiting(strategy: WaitStrategy, timeout: Duration, peers_block: bool) -> Waiting {
    Waiting {
        peers_block,
        stop: flag(),
        between: crate::liveness::waiting,
        ..Waiting::new(strategy, timeout)
    }
}
