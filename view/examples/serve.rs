//! A Foxglove WebSocket server with one JSON channel, its time and one service, for a few
//! seconds: open `ws://127.0.0.1:8765` in Foxglove or Lichtblick, plot `/counter.n`, and call
//! `/echo` from a Service Call panel.
//!
//!     cargo run -p hmas-view --example serve -- [ADDR] [SECONDS]

use hmas_view::{Call, Channel, Options, Responder, Server, Service, ServiceSchema};
use std::sync::Arc;
use std::time::{Duration, Instant};

fn main() -> std::io::Result<()> {
    let mut args = std::env::args().skip(1);
    let addr = args
        .next()
        .unwrap_or_else(|| hmas_view::DEFAULT_ADDR.into());
    let seconds: u64 = args.next().and_then(|s| s.parse().ok()).unwrap_or(30);
    let object = |props: &str| format!(r#"{{"type":"object","properties":{props}}}"#).into_bytes();
    let counter = Channel {
        topic: "/counter".into(),
        encoding: "json".into(),
        schema_name: "Counter".into(),
        schema_encoding: "jsonschema".into(),
        schema: object(r#"{"n":{"type":"number"}}"#),
    };
    let schema = |name: &str| ServiceSchema {
        encoding: "json".into(),
        schema_name: name.into(),
        schema_encoding: "jsonschema".into(),
        schema: object(r#"{"text":{"type":"string"}}"#),
    };
    // The answer comes from the calling client's thread here: echoing takes no time.
    let echo = Service {
        name: "/echo".into(),
        kind: "Echo".into(),
        request: schema("EchoRequest"),
        response: schema("EchoResponse"),
        handler: Arc::new(|call: Call, r: Responder| r.respond(&call.payload)),
    };
    let options = Options {
        services: vec![echo],
        ..Options::new("hmas-view example", vec![counter])
    };
    let server = Server::bind(addr.as_str(), options)?;
    println!("serving on ws://{} for {seconds} s", server.local_addr());
    let start = Instant::now();
    let mut n = 0u64;
    while start.elapsed() < Duration::from_secs(seconds) {
        let t = start.elapsed().as_nanos() as u64;
        server.publish(1, t, format!(r#"{{"n":{n}}}"#).as_bytes());
        server.time(t);
        n += 1;
        std::thread::sleep(Duration::from_millis(20));
    }
    println!("{}", server.close());
    Ok(())
}
