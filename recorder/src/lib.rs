//! hmas-recorder — writes runs as MCAP (SPEC §7). The recordings issue fills it.
