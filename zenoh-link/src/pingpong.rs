//! The floor under a lockstep tick of a run spanning machines: the round trip of one state out
//! and one control message back over zenoh, between two processes (two hosts, or two network
//! namespaces), their sessions opened as the link opens them ([`Processes::session`]).
//! `hmas bench --hosts` measures it beside the runs it bounds.

use crate::{transport, Endpoints, Processes, Waiting};
use core::time::Duration;
use hmas_runtime::wait::WaitStrategy;
use hmas_runtime::{LinkError, Percentiles};
use std::time::Instant;
use zenoh::pubsub::Publisher;
use zenoh::Session;
use zenoh::Wait as _;

/// What a ping-pong sends: the sizes of a tick's messages, and how many round trips.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Round trips measured.
    pub rounds: usize,
    /// Round trips before them, not measured.
    pub warmup: usize,
    /// Bytes of ping's message: a state (184 is four agents').
    pub state: usize,
    /// Bytes of pong's answer: the controls of a host (224 is two agents').
    pub control: usize,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            rounds: 10_000,
            warmup: 1_000,
            state: 184,
            control: 224,
        }
    }
}

/// Side `name`'s publisher (waiting for room, as the link's) and subscriber, on a session
/// opened on `endpoints` (which closes when dropped).
fn open(
    endpoints: Endpoints,
    name: &str,
) -> Result<(Publisher<'static>, Inbox, Session), LinkError> {
    let link = Processes {
        endpoints,
        run: "ping-pong".into(),
        name: name.to_owned(),
        waiting: Waiting::new(WaitStrategy::Block, Duration::from_secs(30)),
        bridged: None,
        lease: crate::LEASE,
    };
    let (out, inbox) = match name {
        "ping" => ("ping", "pong"),
        _ => ("pong", "ping"),
    };
    let session = link.session()?;
    let publisher = link.publisher(&session, out)?;
    let subscriber = session.declare_subscriber(link.key(inbox)).wait();
    Ok((publisher, subscriber.map_err(transport)?, session))
}

/// A subscriber's default queue.
type Inbox = zenoh::pubsub::Subscriber<zenoh::handlers::FifoChannelHandler<zenoh::sample::Sample>>;

/// The side that answers: sends a `control`-byte message for each one that comes, until none
/// has come for `quiet`.
pub fn pong(endpoints: Endpoints, s: &Settings, quiet: Duration) -> Result<(), LinkError> {
    let (publisher, subscriber, _session) = open(endpoints, "pong")?;
    let payload = vec![0u8; s.control];
    while let Ok(Some(_)) = subscriber.recv_timeout(quiet) {
        publisher.put(payload.clone()).wait().map_err(transport)?;
    }
    Ok(())
}

/// The side that measures: sends a `state`-byte message and waits for the answer, `warmup` then
/// `rounds` times, once pong answers (it may come up later, within `within`); the round
/// trips' percentiles in µs.
pub fn ping(
    endpoints: Endpoints,
    s: &Settings,
    within: Duration,
) -> Result<Percentiles, LinkError> {
    let (publisher, subscriber, _session) = open(endpoints, "ping")?;
    let payload = vec![0u8; s.state];
    let start = Instant::now();
    let answer = |d: Duration| subscriber.recv_timeout(d).map_err(transport);
    loop {
        publisher.put(payload.clone()).wait().map_err(transport)?;
        if answer(Duration::from_millis(100))?.is_some() {
            break;
        }
        if start.elapsed() > within {
            return Err(LinkError::Startup(format!(
                "pong did not answer within {within:?}"
            )));
        }
    }
    // ns, up to a minute.
    let mut h = hdrhistogram::Histogram::<u64>::new_with_bounds(1, 60_000_000_000, 3)
        .expect("the bounds are valid");
    for k in 0..s.warmup + s.rounds {
        let t = Instant::now();
        publisher.put(payload.clone()).wait().map_err(transport)?;
        answer(Duration::from_secs(5))?
            .ok_or_else(|| LinkError::Transport("pong did not answer within 5 s".into()))?;
        if k >= s.warmup {
            h.saturating_record(t.elapsed().as_nanos() as u64);
        }
    }
    Ok(hmas_runtime::stats::percentiles(&h))
}
