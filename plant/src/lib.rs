//! hmas-plant — the plant process: owns the state, enforces the tick barrier and integrates
//! with [`hmas_model::sim::plant_step`]. The runtime issue fills the loop.
