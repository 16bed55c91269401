//! hmas-agent — one agent process: waits for State(k) and Mode(k), computes its control with
//! [`hmas_model::sim::agent_control`], publishes Control(k). The runtime issue fills the loop.
