//! Round trip of one state out and one control message back over zenoh, between two
//! processes (two hosts, or two network namespaces): the floor under a lockstep tick of a run
//! spanning machines, sessions opened as the link opens them.
//!
//! ```text
//! pong$ ping_pong pong --listen tcp/10.77.0.1:7447
//! ping$ ping_pong ping --connect tcp/10.77.0.1:7447 [--rounds N] [--warmup N] [--state B] [--control B]
//! ```
//!
//! `ping` puts a `--state`-byte payload (default 184: a state of four agents) on `ping` and
//! waits for pong's `--control`-byte answer (default 224: two controls) on `pong`; it prints
//! the round trips' p50, p90, p99 and max in µs as one line of JSON.

use core::time::Duration;
use hmas_zenoh::{Endpoints, Processes, Waiting};
use std::process::ExitCode;
use std::time::Instant;
use zenoh::Wait as _;

fn main() -> ExitCode {
    match run() {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("ping_pong: {e}");
            ExitCode::from(2)
        }
    }
}

/// The flags, as `(name, value)` pairs after the role.
fn flags(args: &[String]) -> Result<Vec<(&str, &str)>, String> {
    args.chunks(2)
        .map(|c| match c {
            [f, v] => Ok((f.as_str(), v.as_str())),
            _ => Err(format!("`{}` needs a value", c[0])),
        })
        .collect()
}

fn run() -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let role = args
        .first()
        .ok_or("usage: ping_pong ping|pong --listen E|--connect E …")?;
    let mut endpoints = Endpoints::default();
    let (mut rounds, mut warmup, mut state, mut control) = (10_000, 1_000, 184, 224);
    for (flag, value) in flags(&args[1..])? {
        match flag {
            "--listen" => endpoints.listen.push(value.to_owned()),
            "--connect" => endpoints.connect.push(value.to_owned()),
            "--rounds" => rounds = value.parse()?,
            "--warmup" => warmup = value.parse()?,
            "--state" => state = value.parse()?,
            "--control" => control = value.parse()?,
            _ => return Err(format!("unknown flag `{flag}`").into()),
        }
    }
    let link = Processes {
        endpoints,
        run: "ping-pong".into(),
        name: role.clone(),
        waiting: Waiting::new(
            hmas_runtime::wait::WaitStrategy::Block,
            Duration::from_secs(30),
        ),
        bridged: None,
    };
    let session = link.session()?;
    let (out, inbox, size) = match role.as_str() {
        "ping" => ("hmas/ping-pong/ping", "hmas/ping-pong/pong", state),
        "pong" => ("hmas/ping-pong/pong", "hmas/ping-pong/ping", control),
        r => return Err(format!("unknown role `{r}`: ping or pong").into()),
    };
    let publisher = session
        .declare_publisher(out)
        .congestion_control(zenoh::qos::CongestionControl::Block)
        .express(true)
        .wait()?;
    let subscriber = session.declare_subscriber(inbox).wait()?;
    let payload = vec![0u8; size];
    if role == "pong" {
        // Answers until ping has gone quiet for a while.
        while let Ok(Some(_)) = subscriber.recv_timeout(Duration::from_secs(10)) {
            publisher.put(payload.clone()).wait()?;
        }
        return Ok(());
    }
    // Until pong answers (it may come up later).
    loop {
        publisher.put(payload.clone()).wait()?;
        if subscriber
            .recv_timeout(Duration::from_millis(100))?
            .is_some()
        {
            break;
        }
    }
    let mut rtt = Vec::with_capacity(rounds);
    for k in 0..warmup + rounds {
        let t = Instant::now();
        publisher.put(payload.clone()).wait()?;
        subscriber
            .recv_timeout(Duration::from_secs(5))?
            .ok_or("pong did not answer within 5 s")?;
        if k >= warmup {
            rtt.push(t.elapsed().as_secs_f64() * 1e6);
        }
    }
    rtt.sort_by(f64::total_cmp);
    let q = |p: f64| rtt[((rtt.len() - 1) as f64 * p) as usize];
    println!(
        "{{\"rounds\":{rounds},\"state_bytes\":{state},\"control_bytes\":{control},\
         \"rtt_us\":{{\"p50\":{:.1},\"p90\":{:.1},\"p99\":{:.1},\"max\":{:.1}}}}}",
        q(0.5),
        q(0.9),
        q(0.99),
        rtt[rtt.len() - 1]
    );
    Ok(())
}
