//! `hmas-replay`: a recording put back on a run. A file holds, for every tick, what the
//! run's frames carried (the state, each agent's control in its three terms, the mode, the
//! automaton's events); [`frames`] rebuilds those frames exactly, or says before anything is
//! played which frame the file cannot fill; [`play`] publishes them onto a live bus as a run
//! of its own (`hmas replay play`).

pub mod frames;
pub mod play;

pub use frames::{Recorded, ReplayError, TickFrames};
