//! hmas-bus — the wire between hmas processes: frames, service names, run isolation and wait
//! strategies. It is the only crate that will touch iceoryx2; the runtime issue fills it.
