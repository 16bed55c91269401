//! `hmas-replay`: a recording put back on a run. A file holds, for every tick, what the
//! run's frames carried (the state, each agent's control in its three terms, the mode, the
//! automaton's events); `hmas-format`'s [`frames`](hmas_format::frames) rebuilds those frames
//! exactly, or says before anything is played which frame the file cannot fill. [`play`]
//! publishes them onto a live run of its own (`hmas replay play`; with `--live` the player
//! serves the file to viewers itself, [`view`]); [`rerun`] feeds them to one
//! role's real process and compares what it sends with what the file holds, after [`set`] has
//! changed the recording's scenario if asked.
//!
//! Both play over iceoryx2, the one link whose roles a single process can play beside the
//! run's own processes and that takes event requests from outside (a played coordinator
//! answers them), so this crate names the iceoryx2 link itself; the supervisor starts the
//! processes.

pub mod play;
pub mod rerun;
pub mod set;
pub mod view;

pub use hmas_format::frames::{Recorded, ReplayError, TickFrames};
