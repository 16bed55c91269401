//! hmas-coordinator — the coordinator process: owns the hybrid automaton and runs
//! [`hmas_model::sim::coordinator_step`] on every State(k). The runtime issue fills the loop.
