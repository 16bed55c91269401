//! A round trip between two processes over the bus: `ping` sends a [`Control`] frame on
//! `bench.ping`, `pong` echoes it on `bench.pong`, each side waiting with the run's
//! [`WaitStrategy`] (and notifying `bench.ping.ready` / `bench.pong.ready` when the strategy
//! may block). One round trip is two hops, the floor under one lockstep tick; `hmas bench`
//! and `examples/ping_pong.rs` use it.

use core::time::Duration;
use std::time::Instant;

use iceoryx2::prelude::ServiceName;

use crate::frames::ControlWire;
use crate::services::{notify, Listener, Notifier, Service};
use crate::wait::wait_for;
use crate::BusError;
use hmas_plumbing::Run;
use hmas_runtime::msg::Control;
use hmas_runtime::wait::{WaitStrategy, Waiting};
use hmas_runtime::LinkError;

/// `bench.ping`: ping → pong.
pub const PING: &str = "bench.ping";
/// `bench.pong`: pong → ping.
pub const PONG: &str = "bench.pong";
/// The tick that tells pong to stop.
const STOP: u64 = u64::MAX;

/// How to run a ping-pong.
#[derive(Clone, Copy, Debug)]
pub struct Settings {
    /// Round trips measured.
    pub rounds: usize,
    /// Round trips before, not measured.
    pub warmup: usize,
    /// How both sides wait.
    pub wait: WaitStrategy,
    /// How long either side waits for the other before giving up (a dead peer).
    pub timeout: Duration,
}

impl Default for Settings {
    fn default() -> Self {
        Self {
            rounds: 10_000,
            warmup: 1_000,
            wait: WaitStrategy::Block,
            timeout: Duration::from_secs(30),
        }
    }
}

/// Round-trip statistics, in nanoseconds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Stats {
    /// Round trips measured.
    pub n: usize,
    /// Fastest.
    pub min: u64,
    /// Median.
    pub p50: u64,
    /// 90th percentile.
    pub p90: u64,
    /// 99th percentile.
    pub p99: u64,
    /// 99.9th percentile.
    pub p999: u64,
    /// Slowest.
    pub max: u64,
}

impl Stats {
    /// The statistics of `samples` (ns); `None` when empty.
    pub fn of(mut samples: Vec<u64>) -> Option<Self> {
        if samples.is_empty() {
            return None;
        }
        samples.sort_unstable();
        let q = |p: f64| samples[((samples.len() - 1) as f64 * p).round() as usize];
        Some(Self {
            n: samples.len(),
            min: samples[0],
            p50: q(0.5),
            p90: q(0.9),
            p99: q(0.99),
            p999: q(0.999),
            max: samples[samples.len() - 1],
        })
    }
}

impl core::fmt::Display for Stats {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let us = |ns: u64| ns as f64 / 1000.0;
        write!(
            f,
            "n={} round trip µs: min {:.1} p50 {:.1} p90 {:.1} p99 {:.1} p99.9 {:.1} max {:.1}",
            self.n,
            us(self.min),
            us(self.p50),
            us(self.p90),
            us(self.p99),
            us(self.p999),
            us(self.max)
        )
    }
}

type Pub = iceoryx2::port::publisher::Publisher<Service, ControlWire, ()>;
type Sub = iceoryx2::port::subscriber::Subscriber<Service, ControlWire, ()>;

struct Ends {
    // Field order = drop order: ports before the node.
    tx: Pub,
    rx: Sub,
    notifier: Notifier,
    listener: Listener,
    waiting: Waiting,
    _node: iceoryx2::node::Node<Service>,
}

fn name(s: &str) -> Result<ServiceName, BusError> {
    ServiceName::new(s).map_err(|e| BusError::ice("service name", e))
}

fn ends(run: &Run, me: &str, send: &str, recv: &str, s: &Settings) -> Result<Ends, BusError> {
    let node = crate::run::node(run, me)?;
    let pubsub = |s: &str| {
        node.service_builder(&name(s)?)
            .publish_subscribe::<ControlWire>()
            .max_publishers(1)
            .max_subscribers(1)
            .max_nodes(2)
            .subscriber_max_buffer_size(4)
            .open_or_create()
            .map_err(|e| BusError::ice(format!("open service {s}"), e))
    };
    let event = |s: &str| {
        node.service_builder(&name(&format!("{s}.ready"))?)
            .event()
            .max_notifiers(1)
            .max_listeners(1)
            .max_nodes(2)
            .open_or_create()
            .map_err(|e| BusError::ice(format!("open service {s}.ready"), e))
    };
    let tx = pubsub(send)?
        .publisher_builder()
        .create()
        .map_err(|e| BusError::ice("publisher", e))?;
    let rx = pubsub(recv)?
        .subscriber_builder()
        .buffer_size(4)
        .create()
        .map_err(|e| BusError::ice("subscriber", e))?;
    let notifier = event(send)?
        .notifier_builder()
        .create()
        .map_err(|e| BusError::ice("notifier", e))?;
    let listener = event(recv)?
        .listener_builder()
        .create()
        .map_err(|e| BusError::ice("listener", e))?;
    Ok(Ends {
        tx,
        rx,
        notifier,
        listener,
        waiting: Waiting::new(s.wait, s.timeout),
        _node: node,
    })
}

impl Ends {
    fn send(&self, tick: u64) -> Result<(), BusError> {
        let frame = Control {
            tick,
            ..Control::default()
        };
        self.tx
            .send_copy(ControlWire::new(&frame))
            .map_err(|e| BusError::ice("send", e))?;
        if self.waiting.wakes_readers() {
            notify(&self.notifier, "notify")?;
        }
        Ok(())
    }

    /// The next frame's tick.
    fn recv(&self, timeout: Duration) -> Result<u64, LinkError> {
        wait_for(
            &self.waiting,
            &self.listener,
            timeout,
            "ping-pong peer",
            || self.rx.receive().map(|s| s.map(|s| s.payload().get().tick)),
        )
    }
}

/// The pong side: echoes every frame until ping says stop (or is silent for the timeout).
pub fn pong(run: &Run, settings: &Settings) -> Result<(), LinkError> {
    let ends = ends(run, "pong", PONG, PING, settings)?;
    loop {
        let tick = ends.recv(settings.timeout)?;
        if tick == STOP {
            return Ok(());
        }
        ends.send(tick)?;
    }
}

/// The ping side: waits until pong answers, then measures `settings.rounds` round trips
/// (after `settings.warmup`), tells pong to stop and returns the statistics.
pub fn ping(run: &Run, settings: &Settings) -> Result<Stats, LinkError> {
    let ends = ends(run, "ping", PING, PONG, settings)?;
    // Handshake: a frame sent before pong's subscriber exists is lost, so repeat tick 0
    // until it comes back.
    let start = Instant::now();
    loop {
        ends.send(0)?;
        match ends.recv(Duration::from_millis(20)) {
            Ok(0) => break,
            Ok(_) => {}
            Err(LinkError::Timeout { .. }) if start.elapsed() < settings.timeout => {}
            Err(e) => return Err(e),
        }
    }
    let mut samples = Vec::with_capacity(settings.rounds);
    for tick in 1..=(settings.warmup + settings.rounds) as u64 {
        let t0 = Instant::now();
        ends.send(tick)?;
        // Late echoes of the handshake's repeated tick 0 are skipped.
        while ends.recv(settings.timeout)? != tick {}
        let dt = t0.elapsed();
        if tick as usize > settings.warmup {
            samples.push(dt.as_nanos() as u64);
        }
    }
    ends.send(STOP)?;
    Ok(Stats::of(samples).expect("at least one round"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn percentiles() {
        let s = Stats::of((1..=100).collect()).unwrap();
        assert_eq!((s.min, s.p50, s.p99, s.max), (1, 51, 99, 100));
        assert!(Stats::of(vec![]).is_none());
    }
}
