//! `hmas-replay`: a recording put back on a run. A file holds, for every tick, what the
//! run's frames carried (the state, each agent's control in its three terms, the mode, the
//! automaton's events); [`frames`] rebuilds those frames exactly, or says before anything is
//! played which frame the file cannot fill. [`play`] publishes them onto a live bus as a run
//! of its own (`hmas replay play`); [`rerun`] feeds them to one role's real process and
//! compares what it sends with what the file holds, after [`set`] has changed the recording's
//! scenario if asked.

pub mod frames;
pub mod play;
pub mod rerun;
pub mod set;

pub use frames::{Recorded, ReplayError, TickFrames};
