//! `hmas-replay`: a recording put back on a run. A file holds, for every tick, what the
//! run's frames carried (the state, each agent's control in its three terms, the mode, the
//! automaton's events); [`frames`] rebuilds those frames exactly, or says before anything is
//! played which frame the file cannot fill. [`rerun`] feeds those frames to one role's real
//! process and compares what it sends with what the file holds; [`set`] changes the
//! recording's scenario first.

pub mod frames;
pub mod rerun;
pub mod set;

pub use frames::{Recorded, ReplayError, TickFrames};
