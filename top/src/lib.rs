//! hmas-top — watching a live run. `hmas top`: what each process of a live run is doing right now (its role, pid,
//! CPU and memory, its loop or reply time over the last second, late ticks and missed
//! controls, its last beat, its fault state) and the run's progress, as a terminal view
//! refreshed a few times a second ([`view`]) or one JSON snapshot for scripts ([`once`]).
//!
//! The figures are the run's own: the plant sums up each second of its loop and the
//! supervisor what it knows of every process, each into a file of the run's directory
//! (`hmas_plumbing::live`); `top` reads those files and the kernel's `/proc`, and never joins
//! the run's bus, so watching costs the run nothing but the reads of two small files.
//! `hmas echo` and `hmas hz` read a channel's messages as they go ([`watch`]), from the
//! plant's tap, which never waits for them.

pub mod snapshot;
pub mod view;
pub mod watch;

pub use snapshot::{Row, Sampler, Snapshot};

use std::time::Duration;

/// How long [`once`] looks, so that a process's CPU share has two readings to come from.
pub const CPU_SPAN: Duration = Duration::from_millis(300);

/// One snapshot of `sampler`'s run: looks twice, [`CPU_SPAN`] apart.
pub fn once(sampler: &mut Sampler) -> Snapshot {
    sampler.sample();
    std::thread::sleep(CPU_SPAN);
    sampler.sample()
}
