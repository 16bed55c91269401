//! Ctrl-C and SIGTERM during a recorded run: the first one asks the run to stop at the end of
//! the current tick, so the recording is finished rather than cut; the run then exits with
//! the conventional 128 + signal number.

use signal_hook::consts::{SIGINT, SIGTERM};
use std::process::ExitCode;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::sync::Arc;

/// Which signal arrived (0 = none yet).
#[derive(Clone)]
pub struct Interrupt(Arc<AtomicUsize>);

impl Interrupt {
    /// Starts listening for SIGINT and SIGTERM.
    pub fn listen() -> anyhow::Result<Self> {
        let flag = Arc::new(AtomicUsize::new(0));
        for sig in [SIGINT, SIGTERM] {
            signal_hook::flag::register_usize(sig, Arc::clone(&flag), sig as usize)?;
        }
        Ok(Interrupt(flag))
    }

    /// The signal received so far, if any.
    pub fn received(&self) -> Option<i32> {
        match self.0.load(Ordering::Relaxed) {
            0 => None,
            s => Some(s as i32),
        }
    }

    /// The signal's name and the exit code a process stopped by it reports.
    pub fn describe(sig: i32) -> (&'static str, ExitCode) {
        let name = if sig == SIGINT { "SIGINT" } else { "SIGTERM" };
        (name, ExitCode::from(128 + sig as u8))
    }
}
