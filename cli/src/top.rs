//! `hmas top`: picks the run and prints or shows what `hmas_top` sees of it.

use anyhow::Result;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;

/// `hmas top [RUN] [--once [--json]]`.
pub fn run(
    base: &Path,
    id: Option<&str>,
    once: bool,
    json: bool,
    interval: Duration,
) -> Result<ExitCode> {
    let id = crate::runs::live_or_newest(base, id)?;
    let mut sampler = hmas_top::Sampler::open(base, &id)?;
    if !once {
        if hmas_top::view::show(&mut sampler, interval)? {
            eprintln!("hmas: run {id} ended");
        }
        return Ok(ExitCode::SUCCESS);
    }
    let s = hmas_top::once(&mut sampler);
    if json {
        println!("{}", serde_json::to_string(&s)?);
        return Ok(ExitCode::SUCCESS);
    }
    println!(
        "run {}: tick {} / {}, t = {:.3} s, {:.0} ticks/s, formation {}, events {}, late {}, \
         missed {}",
        s.run, s.tick, s.ticks, s.t, s.ticks_per_s, s.formation, s.events, s.late, s.missed
    );
    for r in &s.processes {
        let times = r.loop_us.or(r.reply_us);
        println!(
            "{:<16} pid {:<8} CPU {:>4} %  {:<8} beat {:>4.0} ms  p50/p99 {:>16}  {}",
            r.name,
            r.pid,
            r.cpu_percent.map_or("—".into(), |c| format!("{c:.0}")),
            r.phase,
            r.beat_age_ms,
            times.map_or("—".into(), |t| format!("{:.1} / {:.1} µs", t.p50, t.p99)),
            r.state
        );
    }
    Ok(ExitCode::SUCCESS)
}
