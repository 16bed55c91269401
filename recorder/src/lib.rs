//! hmas-recorder — the recorder process of `hmas run`: an observer of the run on its link,
//! which rebuilds every tick as the simulator shows it and writes it with the recording
//! format's own writer (`hmas-format`), on a thread of its own ([`live`]), and serves it live
//! over the Foxglove WebSocket protocol with the same bodies ([`view`]).

pub mod live;
pub mod view;
