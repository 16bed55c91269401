//! Round trip of one state out and one control message back over zenoh, between two
//! processes (two hosts, or two network namespaces): the floor under a lockstep tick of a run
//! spanning machines ([`hmas_zenoh::pingpong`]; `hmas bench --hosts` measures it too).
//!
//! ```text
//! pong$ ping_pong pong tcp/10.77.0.1:7447
//! ping$ ping_pong ping tcp/10.77.0.1:7447
//! ```
//!
//! pong listens, ping connects; ping prints the round trips' percentiles in µs.

use core::time::Duration;
use hmas_zenoh::pingpong::{self, Settings};
use hmas_zenoh::Endpoints;
use std::process::ExitCode;

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (role, endpoint) = match &args[..] {
        [r, e] => (r.as_str(), e.clone()),
        _ => {
            eprintln!("usage: ping_pong ping|pong ENDPOINT");
            return ExitCode::from(2);
        }
    };
    let s = Settings::default();
    let result = match role {
        "pong" => {
            let listen = Endpoints {
                listen: vec![endpoint],
                ..Endpoints::default()
            };
            pingpong::pong(listen, &s, Duration::from_secs(10))
        }
        _ => {
            let connect = Endpoints {
                connect: vec![endpoint],
                ..Endpoints::default()
            };
            pingpong::ping(connect, &s, Duration::from_secs(30)).map(|p| println!("{p:?}"))
        }
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ping_pong: {e}");
            ExitCode::FAILURE
        }
    }
}
