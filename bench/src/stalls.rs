//! The machine's own floor for real time: how often a CPU stops running the program at all.
//!
//! A deadline of a few hundred µs can only be held if the CPUs running the loop keep running
//! it. On a virtual machine they do not always: the hypervisor deschedules a vCPU (steal
//! time), and the guest cannot see it coming or move the work away in time. [`probe`] pins one
//! thread to each CPU, reads `CLOCK_MONOTONIC` in a tight loop for a while, and counts the
//! gaps between two consecutive readings — time in which that thread did not run. With
//! nothing else busy on the machine, gaps longer than the deadline are stalls no wait
//! strategy or placement can hide: the floor a real-time run's misses are held against.

use std::time::Duration;

use crate::BenchError;
use hmas_runtime::msg::now_ns;
use nix::sched::{sched_setaffinity, CpuSet};
use nix::unistd::Pid;

/// Gaps shorter than this are the loop itself, a timer interrupt or a cache miss: not counted.
pub const NOISE: Duration = Duration::from_micros(20);

/// What one CPU's probe thread saw.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CpuStalls {
    /// The CPU.
    pub cpu: usize,
    /// Gaps longer than [`NOISE`].
    pub gaps: u64,
    /// Gaps longer than the deadline.
    pub over_deadline: u64,
    /// The longest gap, µs.
    pub max_us: f64,
    /// The time lost in gaps longer than [`NOISE`], as a share of the probe's duration (%).
    pub lost_pct: f64,
}

/// What [`probe`] measured.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Stalls {
    /// How long each CPU was probed, s.
    pub seconds: f64,
    /// The deadline the gaps were held against, µs.
    pub deadline_us: f64,
    /// One entry per CPU probed.
    pub cpus: Vec<CpuStalls>,
}

impl Stalls {
    /// Gaps longer than the deadline on any CPU, per 100 000 ms (100 000 ticks at 1 kHz).
    pub fn over_deadline_per_100k_ms(&self) -> f64 {
        let n: u64 = self.cpus.iter().map(|c| c.over_deadline).sum();
        n as f64 * 100.0 / self.seconds.max(1e-9)
    }

    /// The longest gap on any CPU, µs.
    pub fn max_us(&self) -> f64 {
        self.cpus.iter().map(|c| c.max_us).fold(0.0, f64::max)
    }
}

/// The stall probe's role name in its errors.
const PROBE: &str = "the stall probe";

/// Probes each of `cpus` for `duration` at once, one pinned thread per CPU, counting the gaps
/// longer than `deadline`. Fails naming the CPU that cannot be pinned.
pub fn probe(cpus: &[usize], duration: Duration, deadline: Duration) -> Result<Stalls, BenchError> {
    let results = std::thread::scope(|s| {
        let threads: Vec<_> = cpus
            .iter()
            .map(|&cpu| s.spawn(move || probe_one(cpu, duration, deadline)))
            .collect();
        threads
            .into_iter()
            .map(|t| {
                t.join()
                    .unwrap_or_else(|_| Err(BenchError::Panicked { role: PROBE.into() }))
            })
            .collect::<Result<Vec<_>, BenchError>>()
    })?;
    Ok(Stalls {
        seconds: duration.as_secs_f64(),
        deadline_us: deadline.as_secs_f64() * 1e6,
        cpus: results,
    })
}

/// One CPU's probe: runs on the calling thread, pinned to `cpu`.
fn probe_one(cpu: usize, duration: Duration, deadline: Duration) -> Result<CpuStalls, BenchError> {
    let mut set = CpuSet::new();
    set.set(cpu)
        .and_then(|_| sched_setaffinity(Pid::from_raw(0), &set))
        .map_err(|source| BenchError::Pin {
            role: PROBE.into(),
            cpus: vec![cpu],
            source,
        })?;
    let (noise, deadline) = (NOISE.as_nanos() as u64, deadline.as_nanos() as u64);
    let start = now_ns();
    let end = start + duration.as_nanos() as u64;
    let (mut last, mut out, mut lost) = (
        start,
        CpuStalls {
            cpu,
            ..CpuStalls::default()
        },
        0,
    );
    while last < end {
        let now = now_ns();
        let gap = now.saturating_sub(last);
        if gap > noise {
            out.gaps += 1;
            out.over_deadline += u64::from(gap > deadline);
            out.max_us = out.max_us.max(gap as f64 / 1e3);
            lost += gap;
        }
        last = now;
    }
    out.lost_pct = lost as f64 * 100.0 / (last - start).max(1) as f64;
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_short_probe_counts_consistently() {
        let s = probe(&[0], Duration::from_millis(50), Duration::from_micros(500)).unwrap();
        let c = s.cpus[0];
        assert_eq!((s.cpus.len(), c.cpu), (1, 0));
        assert!(c.over_deadline <= c.gaps);
        assert!(c.lost_pct >= 0.0 && c.lost_pct <= 100.0);
        assert!((s.over_deadline_per_100k_ms() - c.over_deadline as f64 * 2000.0).abs() < 1e-6);
    }

    #[test]
    fn an_impossible_cpu_is_named() {
        let e = probe(
            &[100_000],
            Duration::from_millis(1),
            Duration::from_micros(500),
        );
        let e = e.unwrap_err().to_string();
        assert!(e.contains("stall probe") && e.contains("[100000]"), "{e}");
    }
}
