//! `hmas replay`: what a recording holds (`info`, from the summary alone), its messages as
//! JSON lines (`cat`), its figures (`plot`), a bit-for-bit re-simulation of everything
//! deterministic (`verify`), CSV for spreadsheets (`export`) and the recording put back on a
//! live bus as a run (`play`: the work is `hmas_replay::play`).

use crate::progress::Progress;
use crate::value::BadValue;
use anyhow::{anyhow, bail, Context, Result};
use clap::{Args, Subcommand};
use hmas_format::dynamic::{Decoder, Json};
use hmas_format::external::Declared;
use hmas_format::proto;
use hmas_format::read::{self, Stored};
use hmas_format::schemas::{ATTACHMENT, TOPIC_EVENTS, TOPIC_METRICS, TOPIC_STATE};
use hmas_format::Recording;
use hmas_model::Model;
use hmas_replay::play::{PlayConfig, Rate, Topics};
use hmas_supervisor::End;
use std::collections::BTreeMap;
use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

/// The replay subcommands.
#[derive(Subcommand)]
pub enum Replay {
    /// Scenario name, duration, ticks, channels and message counts, events taken and final
    /// metrics — read from the file's summary (its CRC checked), without scanning the data.
    Info {
        /// The recording.
        file: PathBuf,
        /// Print one JSON object instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Prints every message as one JSON object per line (jq-friendly), decoded with the
    /// schema the file carries: `{"topic", "sequence", "log_time", "publish_time", "data"}`,
    /// times in ns of simulated time, `data` in protobuf's JSON mapping with the `.proto`
    /// field names (an absent optional field is left out).
    Cat {
        /// The recording.
        file: PathBuf,
        #[command(flatten)]
        select: Select,
    },
    /// Draws the paper's figures as SVG and PNG: trajectories with obstacles and formation
    /// snapshots, e(t) and Φ(t); for a sweep's `sweep.json`, γ_T against ρ and δ.
    Plot {
        /// The recording (or a sweep's `sweep.json`).
        file: PathBuf,
        /// Directory for the figures (default: `<file stem>-plots` beside the file).
        #[arg(short, long, value_name = "DIR")]
        output: Option<PathBuf>,
    },
    /// Vouches for a recording: re-simulates the attached scenario and compares every
    /// message of every deterministic channel (state, metrics, events, scene) byte for byte,
    /// checks that no tick is missing or repeated, the scenario attachment against the
    /// metadata's text and SHA-256, and the summary against the data. Names the first
    /// difference (channel, tick, field, agent, both values) and exits 1. A run with external
    /// agents (`hmas run --external`) is re-simulated with their recorded controls as its
    /// inputs, and says per external agent at how many ticks it left the paper's law.
    Verify {
        /// The recording.
        file: PathBuf,
    },
    /// Writes states, metrics and events as CSV (`states.csv`, `metrics.csv`, `events.csv`).
    Export {
        /// The recording.
        file: PathBuf,
        /// CSV (the only format so far).
        #[arg(long, required = true)]
        csv: bool,
        /// Directory for the CSV files (default: the current directory).
        #[arg(short, long, value_name = "DIR", default_value = ".")]
        output: PathBuf,
        /// Only these topics (default: /hmas/state, /hmas/metrics and /hmas/events).
        #[arg(long, value_delimiter = ',', num_args = 1.., value_name = "TOPIC")]
        topics: Vec<String>,
    },
    /// Runs the real process of one role (hmas-agent, hmas-coordinator or hmas-plant, over
    /// iceoryx2 in a run of its own) against the recorded inputs, open loop, and compares its
    /// outputs with the recorded ones bit for bit: "identical over K ticks" (exit 0), or the
    /// first divergence — tick, field, agent, both values (exit 1).
    ///
    /// An agent is fed State(k) with Mode(k) and its Control(k) compared (coupling, u, w,
    /// phi_min); the coordinator is fed State(k) and the recorded external events (`hmas
    /// event`) on their ticks, its events and Mode(k + 1) compared; the plant is fed every
    /// Control(k) and Mode(k + 1), its State(k + 1) compared. A process that dies, hangs or
    /// does not answer is named.
    ///
    /// With `--role agent:I --exec CMD` agent I is a process of your own (docs/protocol.md)
    /// in hmas-agent's place: the rerun's run has agent I external, hmas starts CMD with
    /// `--run ID --agent I --base DIR` appended, plays it the recorded states and compares its
    /// controls in the same way, then ends it. Against a recording of the paper's law, a law of
    /// your own diverges where it departs from it (tick 0 for most); against a recording made
    /// with that same agent from outside (`hmas run --external agent:I`), a deterministic one
    /// is identical.
    Rerun(Rerun),
    /// Publishes a recording onto a live bus as a run of its own: the services, frames and
    /// run directory of `hmas run`, so `hmas ps`, `hmas event`, the Python client and a
    /// recorder see a run.
    ///
    /// For every tick, in the run's own order: State(k), every agent's Control(k), the events
    /// of tick k, Mode(k + 1); then the frame that stops the run. The frames are the file's,
    /// bit for bit; a file that cannot fill them (recorded with --record-every above 1, a tick
    /// missing) is refused before anything plays. The run is lockstep: a reader that does not
    /// keep up (the recorder, an observer) holds the play back, nothing is dropped. On a
    /// terminal: space pauses and plays on, s steps one tick while paused, ← and → seek one
    /// simulated second back and forward (playing or paused: the tick sought is published at
    /// once), q ends the play (the run ends as at the end of the file), and a progress line;
    /// quiet otherwise. After a seek (or a --loop pass) the ticks go on from the last one
    /// published, as with --loop: the frames are the file's, the tick numbers and times run on
    /// (--out records the run as played). An event
    /// request (`hmas event`) is answered at once: refused, the events come from the
    /// recording. Ctrl-C or SIGTERM stops the play, finishes the --out file, leaves nothing in
    /// /dev/shm or /tmp/hmas, and exits 130 or 143.
    Play(Play),
}

/// `hmas replay rerun`'s arguments.
#[derive(Args)]
pub struct Rerun {
    /// The recording (every state: not one made with --record-every above 1).
    file: PathBuf,
    /// Whose process: `agent:I` (agent I, numbered from 1 as in the recording), `agent`
    /// (every agent's process at once), `coordinator` or `plant`.
    #[arg(long, value_name = "ROLE")]
    role: hmas_replay::rerun::Role,
    /// Change the recording's scenario before the process runs it: KEY is a dotted path as
    /// in the scenario file (`law.l_a`, `agents[2].position`, elements from 1), VALUE is TOML
    /// (`1.0`, `[0.0, 1.0]`, `"J2"`; a bare word is a string). Repeat for several.
    #[arg(long, value_name = "KEY=VALUE")]
    set: Vec<String>,
    /// Compare only the first N ticks (default: every tick of the recording).
    #[arg(long, value_name = "N", value_parser = clap::value_parser!(u64).range(1..))]
    ticks: Option<u64>,
    /// How the process and the harness wait for their input: block, spin-then-block[:N],
    /// yield or spin.
    #[arg(long, default_value = "block")]
    wait: hmas_runtime::wait::WaitStrategy,
    /// How long to wait for an output of a process that is alive but does not answer, in
    /// milliseconds (one that dies is named at once, one that stops within 100 ms).
    #[arg(long, default_value_t = 10_000, value_name = "MS")]
    timeout_ms: u64,
    /// Rerun a process of your own as agent I (only with --role agent:I), following
    /// docs/protocol.md, instead of hmas-agent. CMD is one command line, split as a shell
    /// splits a simple one (blanks; '…' and "…" quote; \ escapes) but run without a shell:
    /// an unquoted | & ; < > ( ) $ ` is refused (give `sh -c '…'` for those). hmas appends
    /// `--run ID --agent I --base DIR` (I from 1), unless CMD holds {run}, {agent} or {base}:
    /// then those are replaced and nothing is appended. The process's stdout and stderr go to
    /// hmas's stderr (stdout is the verdict's). When the rerun ends (verdict, error, Ctrl-C) it
    /// has 2 s to end by itself after the final state, then gets SIGTERM (its process group),
    /// SIGKILL 3 s later, and is reaped. A program that is not there, or a process that ends
    /// before the rerun is done, is an error naming the command, its exit and its last line on
    /// stderr.
    #[arg(long, value_name = "CMD")]
    exec: Option<String>,
    /// With --exec: how long the process may take to declare itself and have its ports up,
    /// in seconds (default 30).
    #[arg(long, value_name = "S", requires = "exec", value_parser = crate::launch::seconds)]
    attach_timeout: Option<f64>,
}

/// The options of `hmas replay play`.
#[derive(Args)]
pub struct Play {
    /// The recording (MCAP, as `hmas sim --out` or `hmas run --out` write it).
    file: PathBuf,
    /// Simulated seconds per wall-clock second: 1 plays in real time, 0.1 ten times slower,
    /// 10 ten times faster; `max` as fast as the bus takes it (lockstep: the slowest reader
    /// sets the pace).
    #[arg(long, default_value = "1", value_name = "X|max")]
    rate: Rate,
    /// At the end, play again from the start (of --from), until q, Ctrl-C or SIGTERM. A run's
    /// ticks only increase, so pass p publishes tick k of the file as k + p·L (L: the ticks
    /// played per pass), at time (k + p·L)·dt: the ticks go on, positions and modes start
    /// over.
    #[arg(long = "loop")]
    looping: bool,
    /// Start paused: nothing is published until space or a viewer's play, s (one tick) or a
    /// seek (the tick sought).
    #[arg(long)]
    start_paused: bool,
    /// Begin at the first tick at or after this simulated time, in seconds (it keeps its
    /// tick number).
    #[arg(long, value_name = "T", value_parser = seconds)]
    from: Option<f64>,
    /// End after the last tick at or before this simulated time, in seconds.
    #[arg(long, value_name = "T", value_parser = seconds)]
    to: Option<f64>,
    /// Which services are published on, comma-separated, of state, control, mode and events
    /// (default: all). With --out, state and control are needed: the recorder writes tick k
    /// from State(k), every Control(k) and the state after it; leaving out events leaves the
    /// file's /hmas/events empty; mode the recorder does not read (it rides in the state).
    #[arg(long, default_value = "state,control,mode,events", value_name = "LIST")]
    topics: Topics,
    /// Record the played run to this MCAP file with the run's recorder process, as `hmas run
    /// --out` does: on a fresh `hmas sim --out` file played whole, every deterministic channel
    /// (state, metrics, events, scene) equals the original's.
    #[arg(long, value_name = "FILE")]
    out: Option<PathBuf>,
    /// Serve the recording live over the Foxglove WebSocket protocol (Foxglove, Lichtblick:
    /// open the ws://ADDR/?token=… it prints). This process serves it, from the file: for each
    /// tick played, the file's scene, state, metrics and events messages at their recorded
    /// times, and that time as the server's; /hmas/event answers refused. To a viewer with the
    /// token it offers ranged playback (capability playbackControl, over the window's times):
    /// Foxglove's play, pause, seek (either way) and speed drive the play, and every change
    /// (a key, a --loop pass, the end) is sent back as a playback state. Once a viewer has
    /// done so, the end of the window holds (status ended) until a seek, q, Ctrl-C or SIGTERM,
    /// instead of ending the run. A seek outside the window is clamped to it, with a warning
    /// naming both. --rate max is reported as speed 0. Lichtblick has no playback control: it
    /// follows the time, back too. Without a value: 127.0.0.1:8765. A viewer never slows the
    /// play: what a client cannot take is dropped and counted, and the counts are printed at
    /// the end.
    #[arg(long, value_name = "ADDR", num_args = 0..=1, default_missing_value = hmas_view::DEFAULT_ADDR)]
    live: Option<std::net::SocketAddr>,
    /// How every port of the run waits for its input: block, spin-then-block[:SPINS], yield,
    /// spin (as `hmas run --wait`; yield is the fastest on two CPUs).
    #[arg(long, default_value = "block", value_name = "STRATEGY")]
    wait: hmas_runtime::wait::WaitStrategy,
}

/// Which messages `cat` prints.
#[derive(Args)]
pub struct Select {
    /// Only these topics (comma-separated or repeated; default: every topic).
    #[arg(long, value_delimiter = ',', num_args = 1.., value_name = "TOPIC")]
    topics: Vec<String>,
    /// Only messages at or after this simulated time, in seconds.
    #[arg(long, value_name = "T", value_parser = seconds)]
    from: Option<f64>,
    /// Only messages at or before this simulated time, in seconds.
    #[arg(long, value_name = "T", value_parser = seconds)]
    to: Option<f64>,
}

/// A time in seconds: a finite number ≥ 0.
fn seconds(s: &str) -> std::result::Result<f64, BadValue> {
    match s.parse::<f64>() {
        Ok(v) if v.is_finite() && v >= 0.0 => Ok(v),
        _ => Err(BadValue::new(
            s,
            "is not a time: give seconds of simulated time, a number ≥ 0 (e.g. 12.5)",
        )),
    }
}

/// Runs one replay subcommand.
pub fn run(what: Replay) -> Result<ExitCode> {
    match what {
        Replay::Info { file, json } => info(&file, json),
        Replay::Cat { file, select } => cat(&file, &select),
        Replay::Plot { file, output } => plot(&file, output),
        Replay::Verify { file } => verify(&file),
        Replay::Export {
            file,
            output,
            topics,
            ..
        } => export(&file, &output, &topics),
        Replay::Rerun(args) => rerun(args),
        Replay::Play(args) => play(&args),
    }
}

/// `hmas replay play`: the options into a [`PlayConfig`], the play, what it did.
fn play(args: &Play) -> Result<ExitCode> {
    let config = PlayConfig {
        rate: args.rate,
        looping: args.looping,
        start_paused: args.start_paused,
        from: args.from,
        to: args.to,
        topics: args.topics,
        recording: hmas_replay::play::Recording {
            out: args.out.clone(),
            live: args.live,
        },
        wait: args.wait,
        max_ticks: *crate::load::MAX_TICKS
            .get()
            .unwrap_or(&hmas_supervisor::DEFAULT_MAX_TICKS),
        ..PlayConfig::new(args.file.clone())
    };
    let mut terminal = crate::console::Terminal::open();
    let report = hmas_replay::play::play(&config, &mut terminal)?;
    drop(terminal);
    let outcome = &report.outcome;
    if let Some(view) = &report.view {
        eprintln!("hmas: {view}");
    }
    let recording = crate::launch::aftermath(outcome);
    let played = match &report.played {
        Ok(p) => {
            let passes = if p.passes > 1 {
                format!(" in {} passes", p.passes)
            } else {
                String::new()
            };
            format!(
                "played {} ticks{passes} in {:.3} s ({:.0} ticks/s)",
                p.ticks,
                p.seconds,
                p.ticks as f64 / p.seconds.max(1e-9)
            )
        }
        Err(e) => format!("the play failed: {e:#}"),
    };
    match &outcome.end {
        // A failed play is its error, said once.
        End::Finished | End::Played(_) => eprintln!("hmas: {played}{recording}"),
        end => eprintln!("hmas: {end}; {played}{recording}"),
    }
    Ok(match outcome.end {
        End::Signal(sig) => ExitCode::from(128 + sig as u8),
        ref end if end.failed() || report.played.is_err() => ExitCode::FAILURE,
        _ => ExitCode::SUCCESS,
    })
}

fn info(file: &Path, json: bool) -> Result<ExitCode> {
    let info = read::info(file)?;
    if json {
        let final_metrics: serde_json::Value = info
            .run
            .get("final_metrics")
            .and_then(|m| serde_json::from_str(m).ok())
            .unwrap_or(serde_json::Value::Null);
        let mut run: serde_json::Map<String, serde_json::Value> = info
            .run
            .iter()
            .map(|(k, v)| (k.clone(), v.clone().into()))
            .collect();
        run.insert("final_metrics".into(), final_metrics);
        let channels: BTreeMap<&String, serde_json::Value> = info
            .channels
            .iter()
            .map(|(topic, n)| {
                let schema = info.schemas.get(topic).cloned().unwrap_or_default();
                (
                    topic,
                    serde_json::json!({ "messages": n, "schema": schema }),
                )
            })
            .collect();
        let out = serde_json::json!({
            "file": file.display().to_string(),
            "hmas": info.hmas,
            "run": if info.run.is_empty() { serde_json::Value::Null } else { run.into() },
            "time_range_ns": [info.time_range.0, info.time_range.1],
            "channels": channels,
            "external": external_json(&info.external),
        });
        return print_lines(std::iter::once(out.to_string()));
    }
    let get =
        |m: &BTreeMap<String, String>, k: &str| m.get(k).cloned().unwrap_or_else(|| "-".into());
    let mut lines = vec![
        file.display().to_string(),
        format!(
            "scenario:  {} (sha256 {})",
            get(&info.hmas, "name"),
            get(&info.hmas, "scenario_sha256")
        ),
        format!("written by hmas {}", get(&info.hmas, "version")),
    ];
    let (start, end) = info.time_range;
    lines.push(format!(
        "duration:  {:.3} s of simulated time ({start} ns to {end} ns)",
        end.saturating_sub(start) as f64 * 1e-9
    ));
    if info.run.is_empty() {
        lines.push("run:       no closing record: the run did not finish".into());
    } else {
        lines.push(format!(
            "ticks:     {} (last recorded tick; t_end = {} s)",
            get(&info.run, "last_tick"),
            get(&info.run, "t_end")
        ));
        if info.run.contains_key("recovered") {
            lines.push("           (rebuilt by `hmas recover`)".into());
        }
        if let Some(dropped) = info.run.get("dropped").filter(|d| !d.is_empty()) {
            lines.push(format!(
                "dropped:   ticks {} (they never reached the recorder)",
                dropped.replace('-', " to ")
            ));
        }
        let taken = get(&info.run, "events_taken");
        lines.push(format!(
            "events taken: {}",
            if taken.is_empty() { "none" } else { &taken }
        ));
        lines.extend(final_metrics(&get(&info.run, "final_metrics")));
        lines.extend(least(&info.run));
    }
    lines.extend(external_lines(&info.external));
    lines.push("channels:".into());
    for (topic, count) in &info.channels {
        let schema = info.schemas.get(topic).map_or("", String::as_str);
        lines.push(format!("  {topic:<18} {count:>10} messages  {schema}"));
    }
    print_lines(lines)
}

/// The external agents of `replay info` (the record `hmas.external`): one line each, or the
/// entry as written and what is wrong with it.
fn external_lines(record: &BTreeMap<String, String>) -> Vec<String> {
    if record.is_empty() {
        return Vec::new();
    }
    let mut lines = vec!["external agents (processes of the user's own):".to_string()];
    for (key, value) in record {
        lines.push(match Declared::parse(key, value) {
            Ok(d) => format!("  agent {}: {}", d.index + 1, d.who()),
            Err(e) => format!("  {e}"),
        });
    }
    lines
}

/// The record `hmas.external` as JSON: each key's declaration as an object, or its value as
/// written when that is not JSON.
fn external_json(record: &BTreeMap<String, String>) -> serde_json::Value {
    let entries = record.iter().map(|(key, value)| {
        let parsed = serde_json::from_str(value);
        (key.clone(), parsed.unwrap_or_else(|_| value.clone().into()))
    });
    serde_json::Value::Object(entries.collect())
}

/// The closing record's final metrics (the last `hmas.Metrics` message, as JSON) as labelled
/// lines; a figure the recording leaves out is said to be undefined.
fn final_metrics(json: &str) -> Vec<String> {
    let Ok(m) = serde_json::from_str::<serde_json::Value>(json) else {
        return vec!["final metrics: none recorded".into()];
    };
    let num = |key: &str| m.get(key).and_then(serde_json::Value::as_f64);
    let fmt = |key: &str, undefined: &str| {
        num(key).map_or_else(|| format!("undefined ({undefined})"), figure)
    };
    vec![
        format!(
            "final metrics (tick {}, t = {} s):",
            m.get("tick").map_or("?".into(), |v| v.to_string()),
            num("t").map_or("?".into(), |v| v.to_string())
        ),
        format!("  Φ (12):          {}", fmt("phi", "not recorded")),
        format!(
            "  e (40):          {}   |e| {}",
            fmt("e", "not recorded"),
            fmt("e_abs", "not recorded")
        ),
        format!("  clearance:       {}", fmt("min_clearance", "no obstacle")),
        format!("  separation:      {}", fmt("min_separation", "one agent")),
        format!(
            "  penetrations:    {}",
            m.get("penetrations").map_or("0".into(), |v| v.to_string())
        ),
    ]
}

/// A figure of `replay info`: six decimals, small and large values in scientific notation.
fn figure(v: f64) -> String {
    if v == 0.0 || (1e-3..1e6).contains(&v.abs()) {
        format!("{v:.6}")
    } else {
        format!("{v:.5e}")
    }
}

/// The least clearance and separation over the run, as the closing record says them (with
/// the tick each was first met at), or that an older hmas did not record them.
fn least(run: &BTreeMap<String, String>) -> Vec<String> {
    let Some(clearance) = run.get("min_clearance") else {
        return vec![
            "over the run: not in this recording (written before hmas recorded it)".into(),
        ];
    };
    let say = |value: &str, tick: Option<&String>, undefined: &str| match value.parse() {
        Ok(v) => format!("{} (tick {})", figure(v), tick.map_or("?", String::as_str)),
        Err(_) => format!("undefined ({undefined})"),
    };
    let separation = run.get("min_separation").map_or("none", String::as_str);
    vec![
        "over the run:".into(),
        format!(
            "  min clearance:   {}",
            say(clearance, run.get("min_clearance_tick"), "no obstacle")
        ),
        format!(
            "  min separation:  {}",
            say(separation, run.get("min_separation_tick"), "one agent")
        ),
    ]
}

/// Prints `lines` to stdout; a reader that went away (`| head`) ends the output quietly.
fn print_lines(lines: impl IntoIterator<Item = String>) -> Result<ExitCode> {
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let written = lines
        .into_iter()
        .try_for_each(|l| writeln!(out, "{}", hmas_model::error::printable(&l)))
        .and_then(|()| out.flush());
    match written {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(ExitCode::SUCCESS),
    }
}

fn cat(file: &Path, select: &Select) -> Result<ExitCode> {
    if let (Some(from), Some(to)) = (select.from, select.to) {
        if from > to {
            bail!("--from {from} is after --to {to}: give a start at or before the end");
        }
    }
    let rec = Recording::open(file)?;
    let contents = rec.scan(|_| Ok(()))?;
    let known: Vec<&str> = contents
        .channels
        .values()
        .map(|c| c.topic.as_str())
        .collect();
    if let Some(t) = select.topics.iter().find(|t| !known.contains(&t.as_str())) {
        bail!(
            "{}: has no topic {t}; its topics are {}",
            file.display(),
            known.join(", ")
        );
    }
    let ns = |s: f64| (s * 1e9).round() as u64;
    let (from, to) = (select.from.map(ns), select.to.map(ns));
    let wanted = |m: &Stored| {
        (select.topics.is_empty() || select.topics.contains(&m.channel.topic))
            && from.is_none_or(|f| m.header.log_time >= f)
            && to.is_none_or(|t| m.header.log_time <= t)
    };
    let mut out = std::io::BufWriter::new(std::io::stdout().lock());
    let mut decoder = Decoder::default();
    let mut gone = false;
    let scanned = rec.scan(|m| {
        if gone || !wanted(&m) {
            return Ok(());
        }
        let data =
            decoder
                .decode(m.channel, m.data)
                .map_err(|why| hmas_format::Error::Invalid {
                    path: rec.path().to_string(),
                    why: format!("{why} (log time {} ns)", m.header.log_time),
                })?;
        let line = Line {
            topic: &m.channel.topic,
            sequence: m.header.sequence,
            log_time: m.header.log_time,
            publish_time: m.header.publish_time,
            data: Json(&data),
        };
        let written = serde_json::to_writer(&mut out, &line)
            .map_err(std::io::Error::from)
            .and_then(|()| writeln!(out));
        if let Err(e) = written {
            gone = e.kind() == std::io::ErrorKind::BrokenPipe;
            if !gone {
                return Err(hmas_format::Error::Io {
                    path: "stdout".into(),
                    cause: e,
                });
            }
        }
        Ok(())
    });
    scanned?;
    print_done(out.flush())
}

/// One line of `cat` (and `hmas echo --json`), in the key names and order of the official
/// `mcap cat --json`.
#[derive(serde::Serialize)]
pub(crate) struct Line<'a> {
    pub(crate) topic: &'a str,
    pub(crate) sequence: u32,
    pub(crate) log_time: u64,
    pub(crate) publish_time: u64,
    pub(crate) data: Json<'a>,
}

/// The end of a stream to stdout: a reader that went away is not an error.
fn print_done(flushed: std::io::Result<()>) -> Result<ExitCode> {
    match flushed {
        Err(e) if e.kind() != std::io::ErrorKind::BrokenPipe => Err(e.into()),
        _ => Ok(ExitCode::SUCCESS),
    }
}

/// The model a recording was made from, loaded from its attachment.
fn attached_model(rec: &Recording) -> Result<Model> {
    let text = rec.scenario()?;
    Model::load(&text, &format!("{} (attached {ATTACHMENT})", rec.path())).map_err(|e| anyhow!(e))
}

fn plot(file: &Path, output: Option<PathBuf>) -> Result<ExitCode> {
    let stem = file
        .file_stem()
        .map_or("recording".into(), |s| s.to_string_lossy().into_owned());
    let dir = output.unwrap_or_else(|| file.with_file_name(format!("{stem}-plots")));
    std::fs::create_dir_all(&dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let written = if file.extension().is_some_and(|e| e == "json") {
        hmas_plot::plot_sweep_table(file, &dir)?
    } else {
        let progress = Progress::new(hmas_plot::PLOT_STEPS, "plot");
        let written = hmas_plot::plot_recording_with(file, &dir, &|k, what| {
            progress.set(k);
            progress.say(&format!("plot: {what}"));
        });
        progress.finish();
        written?
    };
    print_lines(written.iter().map(|p| format!("wrote {}", p.display())))
}

fn verify(file: &Path) -> Result<ExitCode> {
    let rec = Recording::open(file)?;
    let messages: u64 = read::info(file).map_or(0, |i| i.channels.values().sum());
    let progress = Progress::new(2 * messages, "verify (messages read, twice)");
    let v = hmas_format::verify_with(&rec, &|n| progress.set(n));
    progress.finish();
    let v = v?;
    let total: u64 = v.compared.values().sum();
    let per: Vec<String> = v
        .compared
        .iter()
        .map(|(topic, n)| format!("{topic} {n}"))
        .collect();
    let inputs = if v.external.is_empty() {
        String::new()
    } else {
        let agents: Vec<String> = (v.external.iter())
            .map(|a| (a.declared.index + 1).to_string())
            .collect();
        let s = if agents.len() == 1 { "" } else { "s" };
        format!(
            " with the recorded controls of agent{s} {} (external) as its inputs",
            agents.join(", ")
        )
    };
    let why = match v.unreproduced {
        Some(hmas_format::Unreproduced::Decimated { every }) => format!(
            "a run with external agents that records one state in {every} (--record-every {every}): their controls of the ticks between, a re-simulation's inputs, are not in it, so no re-simulation reproduces it"
        ),
        _ => "a real-time run, which no re-simulation reproduces (late controls were replaced by the agents' previous ones)".to_string(),
    };
    let mut lines = vec![if v.reproducible {
        format!(
            "{}: verified {total} messages bit for bit against a re-simulation of the attached scenario{inputs} ({}), ticks 0 to {}",
            file.display(),
            per.join(", "),
            v.last_tick
        )
    } else {
        format!(
            "{}: {why}: checked that every tick is there, once and in order, at its time, in {total} messages ({}), ticks 0 to {}, and the file's summary, metadata and closing record",
            file.display(),
            per.join(", "),
            v.last_tick
        )
    }];
    lines.extend(v.external.iter().map(external_verdict));
    if v.faults > 0 && v.reproducible {
        lines.push(format!(
            "and {} fault event(s) of the run's supervisor (cause fault: no re-simulation has them), each checked in its place",
            v.faults
        ));
    }
    for (first, last) in &v.dropped {
        lines.push(format!(
            "ticks {first} to {last} are not in it: the recorder recorded them as dropped (they never reached it)"
        ));
    }
    if v.partial {
        lines.push(format!(
            "the recording stops at tick {} of {} (a stopped run or a recovered file): what it holds is verified, nothing after it",
            v.last_tick, v.horizon
        ));
    }
    print_lines(lines)
}

/// `replay verify`'s line on an external agent: who it is, and how its controls compare with
/// the paper's law.
fn external_verdict(a: &hmas_format::ExternalAgent) -> String {
    let who = format!(
        "agent {} (external: {})",
        a.declared.index + 1,
        a.declared.who()
    );
    let Some(law) = a.law else {
        return format!(
            "{who}: its controls were the run's inputs; not compared with the paper's law (the run was not re-simulated)"
        );
    };
    let compared = if law.follows() {
        format!("follow the paper's law at every tick ({} ticks)", law.ticks)
    } else {
        format!(
            "differ from the paper's law at {} of {} ticks (first at tick {}, largest difference {})",
            law.differing,
            law.ticks,
            law.first.map_or("?".into(), |k| k.to_string()),
            significant(law.largest)
        )
    };
    format!("{who}: its controls {compared}; every other role re-derived bit for bit")
}

/// `v` to three significant digits: plain between 1e-3 and 1e6, else in scientific notation.
fn significant(v: f64) -> String {
    let short = format!("{v:.2e}");
    match short.parse::<f64>() {
        Ok(r) if r == 0.0 || (1e-3..1e6).contains(&r.abs()) => r.to_string(),
        _ => short,
    }
}

/// The topics `export` writes, and their files.
const EXPORTS: [(&str, &str); 3] = [
    (TOPIC_STATE, "states.csv"),
    (TOPIC_METRICS, "metrics.csv"),
    (TOPIC_EVENTS, "events.csv"),
];

fn export(file: &Path, dir: &Path, topics: &[String]) -> Result<ExitCode> {
    if let Some(t) = topics.iter().find(|t| !EXPORTS.iter().any(|(e, _)| e == t)) {
        let valid: Vec<&str> = EXPORTS.iter().map(|(t, _)| *t).collect();
        bail!(
            "--topics: `{t}` cannot be exported as CSV; valid: {}",
            valid.join(", ")
        );
    }
    let rec = Recording::open(file)?;
    let model = attached_model(&rec)?;
    std::fs::create_dir_all(dir).with_context(|| format!("cannot create {}", dir.display()))?;
    let chosen = |t: &str| topics.is_empty() || topics.iter().any(|x| x == t);
    let mut csv = Csv::create(dir, model.dim, &chosen)?;
    let messages: u64 = read::info(file).map_or(0, |i| i.channels.values().sum());
    let progress = Progress::new(messages, "export (messages)");
    let mut read = 0u64;
    let scanned = rec.scan(|m| {
        read += 1;
        if read.is_multiple_of(4096) {
            progress.set(read);
        }
        csv.row(&rec, &m)
    });
    progress.finish();
    scanned?;
    let report = csv.finish()?;
    print_lines(std::iter::once(format!("wrote {}", report.join(" and "))))
}

/// The CSV files of `export`, each with its rows so far.
struct Csv {
    files: BTreeMap<&'static str, (PathBuf, std::io::BufWriter<std::fs::File>, u64)>,
}

impl Csv {
    /// Creates the files of the topics `chosen` selects, in `dir`, with their header rows.
    fn create(dir: &Path, dim: usize, chosen: &dyn Fn(&str) -> bool) -> Result<Self> {
        let axes = ["x", "y", "z"];
        let mut state = vec!["tick", "t", "formation", "coupling", "agent"]
            .into_iter()
            .map(String::from)
            .collect::<Vec<_>>();
        for v in ["x", "u", "w", "coupling"] {
            state.extend(axes[..dim].iter().map(|a| format!("{v}_{a}")));
        }
        state.push("phi_min".into());
        let headers = [
            state.join(","),
            "tick,t,phi,e,e_abs,min_clearance,min_separation,penetrations".into(),
            "tick,t,event,from,to,cause,outcome,reason".into(),
        ];
        let mut files = BTreeMap::new();
        for ((topic, name), header) in EXPORTS.iter().zip(headers) {
            if chosen(topic) {
                let path = dir.join(name);
                let f = std::fs::File::create(&path)
                    .with_context(|| format!("cannot create {}", path.display()))?;
                let mut w = std::io::BufWriter::new(f);
                writeln!(w, "{header}").with_context(|| format!("writing {}", path.display()))?;
                files.insert(*topic, (path, w, 0));
            }
        }
        Ok(Csv { files })
    }

    /// Writes the rows of message `m`, if its topic is exported.
    fn row(&mut self, rec: &Recording, m: &Stored) -> hmas_format::Result<()> {
        let Some((path, w, rows)) = self.files.get_mut(m.channel.topic.as_str()) else {
            return Ok(());
        };
        let io = |cause| hmas_format::Error::Io {
            path: path.display().to_string(),
            cause,
        };
        let f = |v: &f64| format!("{v:?}");
        let opt = |v: Option<f64>| v.map_or(String::new(), |v| format!("{v:?}"));
        match m.channel.topic.as_str() {
            TOPIC_STATE => {
                let s: proto::State = rec.decode(m)?;
                for a in &s.agents {
                    let vectors = [&a.x, &a.u, &a.w, &a.coupling];
                    let nums: Vec<String> = vectors.into_iter().flatten().map(f).collect();
                    let line = format!(
                        "{},{:?},{},{},{},{},{}",
                        s.tick,
                        s.t,
                        quote(&s.formation),
                        quote(&s.coupling),
                        a.id,
                        nums.join(","),
                        opt(a.phi_min)
                    );
                    writeln!(w, "{line}").map_err(io)?;
                    *rows += 1;
                }
            }
            TOPIC_METRICS => {
                let x: proto::Metrics = rec.decode(m)?;
                let line = format!(
                    "{},{:?},{:?},{:?},{:?},{},{},{}",
                    x.tick,
                    x.t,
                    x.phi,
                    x.e,
                    x.e_abs,
                    opt(x.min_clearance),
                    opt(x.min_separation),
                    x.penetrations
                );
                writeln!(w, "{line}").map_err(io)?;
                *rows += 1;
            }
            _ => {
                let e: proto::Event = rec.decode(m)?;
                let texts = [&e.event, &e.from, &e.to, &e.cause, &e.outcome, &e.reason];
                let texts: Vec<String> = texts.iter().map(|s| quote(s)).collect();
                writeln!(w, "{},{:?},{}", e.tick, e.t, texts.join(",")).map_err(io)?;
                *rows += 1;
            }
        }
        Ok(())
    }

    /// Flushes every file; says what was written.
    fn finish(self) -> Result<Vec<String>> {
        let mut report = Vec::new();
        for (_, (path, mut w, rows)) in self.files {
            w.flush()
                .with_context(|| format!("writing {}", path.display()))?;
            report.push(format!("{} ({rows} rows)", path.display()));
        }
        Ok(report)
    }
}

/// A CSV field: as is, or quoted (RFC 4180) when it holds a comma, a quote or a line break.
fn quote(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// `hmas replay rerun`: the verdict on stdout; an error (a process that died, hung or did not
/// answer; a bad file, role or --set) is the caller's one line on stderr.
fn rerun(args: Rerun) -> Result<ExitCode> {
    use hmas_replay::rerun::{Config, RerunError, Verdict};
    let role = args.role;
    let defaults = Config::new(args.file, role);
    let config = Config {
        set: args.set,
        ticks: args.ticks,
        wait: args.wait,
        timeout: std::time::Duration::from_millis(args.timeout_ms),
        max_ticks: *crate::load::MAX_TICKS
            .get()
            .unwrap_or(&crate::load::DEFAULT_MAX_TICKS),
        exec: args.exec,
        attach_timeout: args
            .attach_timeout
            .map_or(defaults.attach_timeout, std::time::Duration::from_secs_f64),
        ..defaults
    };
    match hmas_replay::rerun::rerun(&config) {
        Ok(Verdict::Identical { ticks }) => {
            println!("{role}: identical over {ticks} ticks");
            Ok(ExitCode::SUCCESS)
        }
        Ok(Verdict::Diverged(d)) => {
            println!("{d}");
            if let Some(note) = external_note(&config) {
                eprintln!("hmas: {note}");
            }
            Ok(ExitCode::FAILURE)
        }
        Err(e @ RerunError::Interrupted { number, .. }) => {
            eprintln!("hmas: {e}");
            Ok(ExitCode::from(128 + number as u8))
        }
        Err(e) => Err(e.into()),
    }
}

/// After a divergence of hmas's own agent process: whether the recording's agent was a
/// process of the user's own (its record `hmas.external`), whose law hmas-agent does not
/// follow, so that a divergence is expected and `--exec` is the rerun to give.
fn external_note(config: &hmas_replay::rerun::Config) -> Option<String> {
    let hmas_replay::rerun::Role::Agent(Some(i)) = config.role else {
        return None;
    };
    if config.exec.is_some() {
        return None;
    }
    let info = read::info(&config.file).ok()?;
    let value = info.external.get(&format!("agent:{i}"))?;
    let who = Declared::parse(&format!("agent:{i}"), value)
        .map_or_else(|_| "a process of the user's own".to_owned(), |d| d.who());
    Some(format!(
        "agent {i} of {} was external ({who}): hmas-agent follows the paper's law, not its own; \
         give --exec CMD to rerun that process",
        config.file.display()
    ))
}
