//! `hmas echo` and `hmas hz`: a live channel's messages as `replay cat` prints them, and its
//! rate, read from the run's tap ([`hmas_top::watch`]), which never waits for them.

use crate::replay::Line;
use anyhow::{bail, Result};
use hmas_format::dynamic::{Decoder, Json};
use hmas_format::read::Channel;
use std::io::Write;
use std::ops::ControlFlow;
use std::path::Path;
use std::process::ExitCode;
use std::time::{Duration, Instant};

/// Which live channel `echo` and `hz` read.
#[derive(clap::Args, Debug)]
pub struct LiveChannel {
    /// `[RUN] CHANNEL`: the run (see `hmas ps`; default: the only or the newest live run) and
    /// the channel.
    #[arg(num_args = 1..=2, value_name = "[RUN] CHANNEL", required = true)]
    words: Vec<String>,
}

/// `[RUN] CHANNEL` as given: the run (none: the only or newest live one) and the channel.
fn run_and_channel(words: &[String]) -> Result<(Option<&str>, &'static str)> {
    let (run, channel) = match words {
        [channel] => (None, channel),
        [run, channel] => (Some(run.as_str()), channel),
        _ => bail!("give a channel, after a run if you name one: [RUN] CHANNEL"),
    };
    Ok((run, hmas_top::watch::topic(channel)?))
}

/// The channel of `topic` as a recording declares it, for the decoder.
fn channel(topic: &str) -> Channel {
    let schema = hmas_format::schemas::schema(topic).expect("a run's topics have schemas");
    Channel {
        topic: topic.to_owned(),
        message_encoding: hmas_format::schemas::ENCODING.to_owned(),
        schema: schema.name.to_owned(),
        schema_encoding: hmas_format::schemas::ENCODING.to_owned(),
        schema_data: schema.data.into_owned(),
    }
}

/// Says on stderr what the watcher missed, if anything.
fn missed(w: &hmas_top::watch::Watched) {
    if w.missed > 0 {
        eprintln!(
            "hmas: {} of {} ticks went by unread (this watcher fell behind the run; the run did \
             not wait)",
            w.missed,
            w.ticks + w.missed
        );
    }
}

/// `hmas echo [RUN] CHANNEL [--json] [--count N]`.
pub fn echo(base: &Path, live: &LiveChannel, json: bool, count: Option<u64>) -> Result<ExitCode> {
    let (run, topic) = run_and_channel(&live.words)?;
    let id = crate::runs::live_or_newest(base, run)?;
    hmas_plumbing::stop::handle_termination()?;
    let channel = channel(topic);
    let mut decoder = Decoder::default();
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let (mut sequence, mut failed) = (0u32, None);
    let watched = hmas_top::watch::watch(base, &id, |encoded, _| {
        for (t, t_ns, body) in encoded.messages().filter(|(t, ..)| *t == topic) {
            let data = match decoder.decode(&channel, body) {
                Ok(d) => d,
                Err(e) => {
                    failed = Some(anyhow::anyhow!("{t} at {t_ns} ns: {e}"));
                    return ControlFlow::Break(());
                }
            };
            let written = if json {
                let line = Line {
                    topic: t,
                    sequence,
                    log_time: t_ns,
                    publish_time: t_ns,
                    data: Json(&data),
                };
                serde_json::to_writer(&mut out, &line).map_err(std::io::Error::from)
            } else {
                write!(out, "{t} t = {:.6} s ", t_ns as f64 / 1e9).and_then(|()| {
                    serde_json::to_writer(&mut out, &Json(&data)).map_err(std::io::Error::from)
                })
            };
            // Each line as it comes: a watcher is read live.
            let written = written
                .and_then(|()| writeln!(out))
                .and_then(|()| out.flush());
            if let Err(e) = written {
                if e.kind() != std::io::ErrorKind::BrokenPipe {
                    failed = Some(e.into());
                }
                return ControlFlow::Break(());
            }
            sequence += 1;
            if count.is_some_and(|n| u64::from(sequence) >= n) {
                return ControlFlow::Break(());
            }
        }
        ControlFlow::Continue(())
    })?;
    missed(&watched);
    match failed {
        Some(e) => Err(e),
        None => Ok(ExitCode::SUCCESS),
    }
}

/// One report of `hmas hz`: the messages of a window and the intervals between them, by the
/// plant's clock when it published each.
#[derive(Debug, Default, serde::Serialize)]
pub struct Rate {
    /// The channel.
    pub topic: &'static str,
    /// Messages in the window.
    pub messages: usize,
    /// Messages per second.
    pub hz: f64,
    /// The intervals' shortest, longest, mean and standard deviation, ms.
    pub min_ms: f64,
    /// The longest interval, ms.
    pub max_ms: f64,
    /// The mean interval, ms.
    pub mean_ms: f64,
    /// The intervals' standard deviation, ms.
    pub std_ms: f64,
}

impl Rate {
    /// The rate of messages published at `times` (ns, in order).
    pub fn of(topic: &'static str, times: &[u64]) -> Self {
        let gaps: Vec<f64> = times
            .windows(2)
            .map(|w| w[1].saturating_sub(w[0]) as f64 / 1e6)
            .collect();
        if gaps.is_empty() {
            return Self {
                topic,
                messages: times.len(),
                ..Self::default()
            };
        }
        let n = gaps.len() as f64;
        let mean = gaps.iter().sum::<f64>() / n;
        let var = gaps.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / n;
        Self {
            topic,
            messages: times.len(),
            hz: if mean > 0.0 { 1e3 / mean } else { 0.0 },
            min_ms: gaps.iter().copied().fold(f64::INFINITY, f64::min),
            max_ms: gaps.iter().copied().fold(0.0, f64::max),
            mean_ms: mean,
            std_ms: var.sqrt(),
        }
    }
}

/// How often `hmas hz` reports.
const REPORT_EVERY: Duration = Duration::from_secs(1);

/// `hmas hz [RUN] CHANNEL [--json] [--count N]`: a report a second of the window since the
/// last one (its first message the last of the window before).
pub fn hz(base: &Path, live: &LiveChannel, json: bool, count: Option<u64>) -> Result<ExitCode> {
    let (run, topic) = run_and_channel(&live.words)?;
    let id = crate::runs::live_or_newest(base, run)?;
    hmas_plumbing::stop::handle_termination()?;
    let mut times: Vec<u64> = Vec::new();
    let (mut reports, mut next) = (0u64, Instant::now() + REPORT_EVERY);
    let watched = hmas_top::watch::watch(base, &id, |encoded, published| {
        let on = encoded.messages().filter(|(t, ..)| *t == topic).count();
        times.extend(std::iter::repeat_n(published, on));
        if Instant::now() < next {
            return ControlFlow::Continue(());
        }
        next += REPORT_EVERY;
        let rate = Rate::of(topic, &times);
        if json {
            println!("{}", serde_json::to_string(&rate).unwrap_or_default());
        } else {
            println!(
                "{topic}: {:.1} Hz over {} messages, interval min {:.3} ms, max {:.3} ms, mean \
                 {:.3} ms, std {:.3} ms",
                rate.hz, rate.messages, rate.min_ms, rate.max_ms, rate.mean_ms, rate.std_ms
            );
        }
        times.drain(..times.len().saturating_sub(1));
        reports += 1;
        match count.is_some_and(|n| reports >= n) {
            true => ControlFlow::Break(()),
            false => ControlFlow::Continue(()),
        }
    })?;
    missed(&watched);
    Ok(ExitCode::SUCCESS)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_rate_is_the_mean_interval_and_its_spread() {
        let ms = 1_000_000;
        let r = Rate::of("/hmas/metrics", &[0, 10 * ms, 20 * ms, 32 * ms]);
        assert_eq!(r.messages, 4);
        assert!((r.mean_ms - 32.0 / 3.0).abs() < 1e-9);
        assert!((r.hz - 3e3 / 32.0).abs() < 1e-9);
        assert_eq!((r.min_ms, r.max_ms), (10.0, 12.0));
        assert!(r.std_ms > 0.9 && r.std_ms < 1.0);
        assert_eq!(Rate::of("/hmas/metrics", &[5]).hz, 0.0);
    }

    #[test]
    fn a_channel_a_run_does_not_have_is_named_with_those_it_has() {
        let words = ["/hmas/nope".to_owned()];
        let e = run_and_channel(&words).unwrap_err().to_string();
        assert!(
            e.contains("/hmas/nope") && e.contains("/hmas/metrics"),
            "{e}"
        );
        let words = ["41-ab".to_owned(), "/hmas/state".to_owned()];
        assert_eq!(
            run_and_channel(&words).unwrap(),
            (Some("41-ab"), "/hmas/state")
        );
    }
}
