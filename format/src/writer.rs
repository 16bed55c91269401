//! The recording writer: one MCAP file per run, protobuf messages in zstd chunks. A chunk closes —
//! and the file is flushed — once it holds `chunk_bytes` of messages or spans `chunk_seconds`
//! of simulated time, so a writer killed at any moment leaves every message up to the last
//! closed chunk readable (and `hmas recover` rebuilds the index). The scenario goes first, as
//! the attachment `scenario.toml` and in the metadata record `hmas`.

use crate::encode::{Encoded, Encoder, Latency, RecordOptions, Tick, Topic};
use crate::mcap_out::{Compression, McapOut};
use crate::schemas::*;
use crate::{nanos, proto, Error, Result};
use hmas_model::automaton::EventRecord;
use hmas_model::sim::TickView;
use hmas_model::Model;
use prost::Message;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// What a finished recording holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    /// Messages written (0 with no file: a live view alone).
    pub messages: u64,
    /// Size of the file in bytes.
    pub bytes: u64,
    /// What the tap said of itself when it closed ([`Tap::close`]), when there was one.
    pub tap: Option<serde_json::Value>,
}

/// Where a [`Recorder`]'s bodies go besides its file: a live view serves them to viewers as
/// they are written, with the file's own bytes (`hmas-recorder`'s live view is one).
pub trait Tap: Send {
    /// Serves what the encoder made of one tick (or of events outside a tick), after the
    /// file has it.
    fn encoded(&self, e: &Encoded);
    /// Ends the tap once the file is finished; its figures (JSON), if it has any.
    fn close(self: Box<Self>) -> Option<serde_json::Value>;
}

/// Channel ids of one recording.
struct Channels {
    state: u16,
    metrics: u16,
    events: u16,
    scene: u16,
    /// Only in a recording of `hmas run`.
    latency: Option<u16>,
}

/// Writes one run as MCAP: an [`Encoder`] makes each tick's bodies, a [`Sink`] writes them, and
/// a [`Tap`], when there is one, serves the same bodies.
pub struct Recorder<W: Write + Seek> {
    /// The file (none: a tap alone).
    sink: Option<Sink<W>>,
    tap: Option<Box<dyn Tap>>,
    encoder: Encoder,
    scratch: Encoded,
    /// The file this one replaced, unlinked but still open (see [`replace`]).
    replaced: Option<File>,
}

/// The MCAP half of a [`Recorder`]: channels, per-channel sequence numbers, chunks that close
/// on a bounded size and a bounded stretch of simulated time, and the closing run log.
pub(crate) struct Sink<W: Write + Seek> {
    out: McapOut<W>,
    path: String,
    ch: Channels,
    chunk_bytes: u64,
    chunk_seconds: f64,
    messages: u64,
    /// Messages so far per channel id (ids count from 1): each channel numbers its own
    /// messages, so that extra channels (latency) leave the others' records unchanged.
    sequences: Vec<u32>,
    /// The log time of the open chunk's first message.
    chunk_start: Option<u64>,
    /// The tick of the last message written.
    last_tick: Option<u64>,
    /// The last tick of the last chunk closed: what survives a writer that fails now.
    kept: Option<u64>,
    log: RunLog,
}

/// What the closing metadata record `hmas.run` says: the last recorded tick, the final
/// metrics, the least clearance and separation over the run, and every event taken. Built
/// from the messages, so a recovered file gets one too.
#[derive(Default)]
pub(crate) struct RunLog {
    last_state: Option<(u64, f64)>,
    last_metrics: Vec<u8>,
    taken: Vec<String>,
    least: Least,
    /// The ticks the recorder recorded as dropped (real time), as `first-last`.
    dropped: Vec<String>,
}

/// The least agent–obstacle clearance and agent–agent separation of a run's metrics, each with
/// the first tick it was met at (none while the figure is undefined: no obstacle, one agent).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub(crate) struct Least {
    clearance: Option<(f64, u64)>,
    separation: Option<(f64, u64)>,
}

impl Least {
    /// Notes the figures of tick `tick` (∞: undefined).
    fn note(&mut self, tick: u64, clearance: f64, separation: f64) {
        for (least, v) in [
            (&mut self.clearance, clearance),
            (&mut self.separation, separation),
        ] {
            if v.is_finite() && least.is_none_or(|(l, _)| v < l) {
                *least = Some((v, tick));
            }
        }
    }

    /// `(value, tick)` as the run record's two keys say them: `none` when undefined.
    fn words(least: Option<(f64, u64)>) -> (String, String) {
        least.map_or(("none".into(), "none".into()), |(v, k)| {
            (v.to_string(), k.to_string())
        })
    }
}

impl RunLog {
    /// Notes a message on `topic` with body `body` (the state's tick and time are noted by
    /// [`RunLog::state`]; a body that does not decode is left out).
    pub(crate) fn observe(&mut self, topic: &str, body: &[u8]) {
        match topic {
            TOPIC_METRICS => {
                self.last_metrics.clear();
                self.last_metrics.extend_from_slice(body);
            }
            TOPIC_EVENTS => {
                if let Ok(e) = proto::Event::decode(body) {
                    let dropped = e.cause == "fault" && e.event == crate::DROPPED;
                    if let Some((a, b)) = crate::dropped_range(&e.reason).filter(|_| dropped) {
                        self.dropped.push(format!("{a}-{b}"));
                    }
                    if e.outcome == "taken" {
                        self.taken.push(format!(
                            "{} at tick {} ({} -> {})",
                            e.event, e.tick, e.from, e.to
                        ));
                    }
                }
            }
            _ => {}
        }
    }

    /// Notes the metrics of tick `tick` (the writer, which has them as numbers: nothing is
    /// decoded on its thread).
    pub(crate) fn metrics(&mut self, tick: u64, m: &hmas_model::metrics::TickMetrics) {
        self.least.note(tick, m.min_clearance, m.min_separation);
    }

    /// Notes a message read back from a file (`hmas recover`, `replay verify`).
    pub(crate) fn observe_message(&mut self, m: &crate::read::Stored) {
        if m.channel.topic == TOPIC_METRICS {
            if let Ok(x) = proto::Metrics::decode(m.data) {
                let undefined = f64::INFINITY;
                let (c, s) = (x.min_clearance, x.min_separation);
                let (c, s) = (c.unwrap_or(undefined), s.unwrap_or(undefined));
                self.least.note(x.tick, c, s);
            }
        }
        if m.channel.topic != TOPIC_STATE {
            return self.observe(&m.channel.topic, m.data);
        }
        if let Ok(s) = proto::State::decode(m.data) {
            self.state(s.tick, s.t);
        }
    }

    /// The tick of the last state noted.
    pub(crate) fn last_state(&self) -> Option<u64> {
        self.last_state.map(|(tick, _)| tick)
    }

    /// Notes the state of tick `tick` at `t`.
    pub(crate) fn state(&mut self, tick: u64, t: f64) {
        self.last_state = Some((tick, t));
    }

    /// The record's key/value pairs: `final_metrics` is the last metrics message as JSON;
    /// `last_tick` and `t_end` are `none` in a recording that holds no state;
    /// `min_clearance` and `min_separation` are the least over the run's metrics, with the
    /// tick each was first met at (`…_tick`), `none` while undefined; `dropped` the ticks the
    /// recorder recorded as dropped, `first-last; …`, empty when none were.
    pub(crate) fn metadata(&self) -> BTreeMap<String, String> {
        let (ticks, t_end) = self
            .last_state
            .map_or(("none".into(), "none".into()), |(k, t)| {
                (k.to_string(), t.to_string())
            });
        let last = proto::Metrics::decode(&self.last_metrics[..]).ok();
        let final_metrics = last.map_or(String::new(), |m| {
            serde_json::to_string(&m).unwrap_or_default()
        });
        let (clearance, clearance_tick) = Least::words(self.least.clearance);
        let (separation, separation_tick) = Least::words(self.least.separation);
        BTreeMap::from([
            ("last_tick".to_string(), ticks),
            ("t_end".to_string(), t_end),
            ("final_metrics".to_string(), final_metrics),
            ("events_taken".to_string(), self.taken.join("; ")),
            ("min_clearance".to_string(), clearance),
            ("min_clearance_tick".to_string(), clearance_tick),
            ("min_separation".to_string(), separation),
            ("min_separation_tick".to_string(), separation_tick),
            ("dropped".to_string(), self.dropped.join("; ")),
        ])
    }
}

impl Recorder<BufWriter<File>> {
    /// Creates `path` (replacing it) for a run of `model`, whose scenario file reads `scenario`.
    pub fn create(path: &Path, model: &Model, scenario: &str, opts: RecordOptions) -> Result<Self> {
        let label = path.display().to_string();
        let (file, replaced) = replace(path).map_err(io_error(&label))?;
        let mut rec = Recorder::new(BufWriter::new(file), label, model, scenario, opts)?;
        rec.replaced = replaced;
        Ok(rec)
    }

    /// A recorder of a run of `model` with no file: the bodies `opts` asks for go to `tap`
    /// alone.
    pub fn tap_only(model: &Model, opts: &RecordOptions, tap: Box<dyn Tap>) -> Self {
        Recorder {
            sink: None,
            tap: Some(tap),
            encoder: Encoder::new(model, opts),
            scratch: Encoded::default(),
            replaced: None,
        }
    }
}

/// A new file at `path`, in place of any file there, and the old file, still open when it
/// could be opened. The old one is unlinked rather than truncated: ext4 flushes a file
/// truncated and written again to the disk when it is closed (`auto_da_alloc`), which made
/// recording over an existing file cost a third more. And it is opened before it is unlinked:
/// the kernel frees the old file's pages when its last handle closes, which for a 6 MB
/// recording took 1 ms in the unlink itself, before the run could start; a [`Background`]
/// recorder closes it on the writer's thread, while the run goes on (BENCHMARKS.md).
///
/// [`Background`]: crate::Background
pub(crate) fn replace(path: &Path) -> std::io::Result<(File, Option<File>)> {
    let replaced = match std::fs::symlink_metadata(path) {
        Ok(m) if m.is_file() => {
            let held = File::open(path).ok();
            std::fs::remove_file(path)?;
            held
        }
        _ => None,
    };
    Ok((File::create(path)?, replaced))
}

/// Starts an hmas recording on `w` (`path` names it in errors), its chunks compressed with
/// `compression`: magic and header.
pub(crate) fn start<W: Write + Seek>(
    w: W,
    path: &str,
    compression: Compression,
) -> Result<McapOut<W>> {
    let library = format!("hmas-recorder {}", env!("CARGO_PKG_VERSION"));
    McapOut::new(w, "hmas", &library, compression).map_err(io_error(path))
}

/// The error of writing `path`.
pub(crate) fn io_error(path: &str) -> impl Fn(std::io::Error) -> Error + '_ {
    move |cause| Error::Io {
        path: path.to_string(),
        cause,
    }
}

impl<W: Write + Seek> Recorder<W> {
    /// A recorder writing to `w`; `path` names it in errors.
    pub fn new(
        w: W,
        path: String,
        model: &Model,
        scenario: &str,
        opts: RecordOptions,
    ) -> Result<Self> {
        let mut out = start(w, &path, opts.compression)?;
        out.attach(ATTACHMENT, "application/toml", scenario.as_bytes())
            .map_err(io_error(&path))?;
        out.metadata(METADATA, &metadata(model, scenario, &opts))
            .map_err(io_error(&path))?;
        let mut channel = |topic| open_channel(&mut out, &path, topic);
        let ch = Channels {
            state: channel(TOPIC_STATE)?,
            metrics: channel(TOPIC_METRICS)?,
            events: channel(TOPIC_EVENTS)?,
            scene: channel(TOPIC_SCENE)?,
            latency: opts
                .run
                .is_some()
                .then(|| channel(TOPIC_LATENCY))
                .transpose()?,
        };
        let sink = Sink {
            out,
            path,
            ch,
            chunk_bytes: opts.chunk_bytes,
            chunk_seconds: opts.chunk_seconds,
            messages: 0,
            sequences: Vec::new(),
            chunk_start: None,
            last_tick: None,
            kept: None,
            log: RunLog::default(),
        };
        Ok(Recorder {
            sink: Some(sink),
            tap: None,
            encoder: Encoder::new(model, &opts),
            scratch: Encoded::default(),
            replaced: None,
        })
    }

    /// Closes the file this recording replaced, if it is still open: its pages are freed on
    /// the calling thread ([`replace`]).
    pub(crate) fn release_replaced(&mut self) {
        self.replaced = None;
    }

    /// Serves every body written on `tap` too, after writing it.
    pub fn with_tap(mut self, tap: Box<dyn Tap>) -> Self {
        self.tap = Some(tap);
        self
    }

    /// The file as named in errors (`live view` when there is none).
    pub fn path(&self) -> &str {
        self.sink.as_ref().map_or("live view", |s| &s.path)
    }

    /// Writes what the scratch holds to the file, then serves it on the tap.
    fn emit(&mut self) -> Result<()> {
        if let Some(sink) = &mut self.sink {
            sink.write(&self.scratch)?;
        }
        if let Some(tap) = &self.tap {
            tap.encoded(&self.scratch);
        }
        Ok(())
    }

    /// Agents of the run recorded.
    pub(crate) fn agents(&self) -> usize {
        self.encoder.agents()
    }

    /// Records one tick: state and scene (decimated), metrics and events (always). The final
    /// state of a run (no controls) is always recorded.
    pub fn tick(&mut self, v: &TickView) -> Result<()> {
        self.tick_parts(&Tick::of(v))
    }

    /// [`Recorder::tick`], given the parts of the tick.
    pub(crate) fn tick_parts(&mut self, v: &Tick) -> Result<()> {
        self.scratch.clear();
        self.encoder.tick_parts(v, &mut self.scratch);
        if let Some(sink) = &mut self.sink {
            sink.log.metrics(v.state.tick, v.metrics);
        }
        self.emit()
    }

    /// Records events outside any tick (see [`Encoder::events`]).
    pub(crate) fn events(&mut self, events: &[EventRecord]) -> Result<()> {
        self.scratch.clear();
        self.encoder.events(events, &mut self.scratch);
        self.emit()
    }

    /// Writes the metadata record `name` with `pairs` now, between the messages (the recorder
    /// of a run with external agents writes `hmas.external` so, once the run has started:
    /// [`crate::external::record`]). The records the writer writes itself, `hmas` and
    /// `hmas.run`, are refused. A recording without a file (a tap alone) ignores it.
    pub fn metadata(&mut self, name: &str, pairs: &BTreeMap<String, String>) -> Result<()> {
        let Some(sink) = &mut self.sink else {
            return Ok(());
        };
        if name == METADATA || name == RUN_METADATA {
            return Err(Error::Invalid {
                path: sink.path.clone(),
                why: format!("the metadata record `{name}` is the writer's own"),
            });
        }
        sink.out
            .metadata(name, pairs)
            .map_err(|cause| sink.failed(cause))
    }

    /// Records the loop figures of one tick on `/hmas/latency` (a recording of a run of
    /// processes, [`RecordOptions::run`]).
    pub fn latency(&mut self, l: &Latency) -> Result<()> {
        self.scratch.clear();
        self.encoder.latency(l, &mut self.scratch);
        self.emit()
    }

    /// Finishes the file: closes the last chunk, writes the summary and index, flushes; then
    /// closes the tap (a live view: each client gets what waits for it, for at most a second).
    pub fn finish(self) -> Result<Written> {
        let file = self.sink.map(Sink::finish).transpose();
        let tap = self.tap.and_then(Tap::close);
        let written = file?.unwrap_or(Written {
            messages: 0,
            bytes: 0,
            tap: None,
        });
        Ok(Written { tap, ..written })
    }
}

impl<W: Write + Seek> Sink<W> {
    /// Writes the messages of `e` in order.
    pub(crate) fn write(&mut self, e: &Encoded) -> Result<()> {
        for (m, body) in e.iter() {
            let channel = match m.topic {
                Topic::State => {
                    self.log.state(m.tick, m.t);
                    self.ch.state
                }
                Topic::Metrics => {
                    self.log.observe(TOPIC_METRICS, body);
                    self.ch.metrics
                }
                Topic::Events => {
                    self.log.observe(TOPIC_EVENTS, body);
                    self.ch.events
                }
                Topic::Scene => self.ch.scene,
                Topic::Latency => self.ch.latency.ok_or_else(|| Error::Invalid {
                    path: self.path.clone(),
                    why: "loop figures for a recording made without /hmas/latency".into(),
                })?,
            };
            if self.last_tick != Some(m.tick) {
                let before = self.last_tick.replace(m.tick);
                if self.close_if_due(m.t_ns)? {
                    self.kept = before;
                }
            }
            self.emit(channel, m.t_ns, body);
        }
        Ok(())
    }

    /// Closes the open chunk before a tick starting at `t_ns` if it is full or spans too much
    /// simulated time: chunks hold whole ticks, so a file cut after any chunk ends on a tick.
    /// Whether it closed one.
    fn close_if_due(&mut self, t_ns: u64) -> Result<bool> {
        let Some(start) = self.chunk_start else {
            return Ok(false);
        };
        let due = self.out.chunk_len() >= self.chunk_bytes
            || t_ns.saturating_sub(start) >= nanos(self.chunk_seconds);
        if due {
            self.chunk_start = None;
            self.out.close_chunk().map_err(|cause| self.failed(cause))?;
        }
        Ok(due)
    }

    /// The error of a write that failed with `cause`: the file, what of it is written and
    /// what `hmas recover` keeps.
    fn failed(&self, cause: std::io::Error) -> Error {
        Error::Write {
            path: self.path.clone(),
            cause,
            bytes: self.out.position(),
            kept: self.kept,
        }
    }

    /// Writes `body` on `channel` at `t_ns` into the open chunk.
    fn emit(&mut self, channel: u16, t_ns: u64, body: &[u8]) {
        let i = usize::from(channel);
        if self.sequences.len() <= i {
            self.sequences.resize(i + 1, 0);
        }
        let sequence = &mut self.sequences[i];
        self.out.message(channel, *sequence, t_ns, t_ns, body);
        *sequence = sequence.wrapping_add(1);
        self.messages += 1;
        self.chunk_start.get_or_insert(t_ns);
    }

    /// Finishes the file: closes the last chunk, writes the run log, the summary and index,
    /// flushes.
    pub(crate) fn finish(mut self) -> Result<Written> {
        let kept = self.last_tick.or(self.kept);
        let metadata = self.out.metadata(RUN_METADATA, &self.log.metadata());
        metadata.map_err(|cause| self.failed(cause))?;
        let (path, bytes_so_far) = (self.path.clone(), self.out.position());
        let (_, bytes) = self.out.finish().map_err(|cause| Error::Write {
            path,
            cause,
            bytes: bytes_so_far,
            kept,
        })?;
        Ok(Written {
            messages: self.messages,
            bytes,
            tap: None,
        })
    }
}

/// Adds `topic` with its schema to `out` (`path` names the file in errors).
fn open_channel<W: Write + Seek>(out: &mut McapOut<W>, path: &str, topic: &str) -> Result<u16> {
    let s = schema(topic).ok_or_else(|| Error::Invalid {
        path: path.to_string(),
        why: format!("no schema for {topic}"),
    })?;
    let id = out
        .add_schema(s.name, ENCODING, &s.data)
        .map_err(io_error(path))?;
    out.add_channel(id, topic, ENCODING).map_err(io_error(path))
}

/// The metadata record `hmas`: tool version, scenario name, its SHA-256 and its text, and
/// what a re-simulation needs to write the same messages (`replay verify`).
fn metadata(model: &Model, scenario: &str, opts: &RecordOptions) -> BTreeMap<String, String> {
    BTreeMap::from([
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("encoding".to_string(), ENCODING.to_string()),
        ("name".to_string(), model.name.clone()),
        ("scenario_sha256".to_string(), sha256_hex(scenario)),
        ("scenario".to_string(), scenario.to_string()),
        ("record_every".to_string(), opts.record_every.to_string()),
        ("scene_hz".to_string(), opts.scene_hz.to_string()),
        (
            "mode".to_string(),
            opts.run.map_or("sim".to_string(), |m| m.to_string()),
        ),
    ])
}

/// The SHA-256 of `text`, in hex, as the metadata record `hmas` holds it.
pub fn sha256_hex(text: &str) -> String {
    hmas_model::model::scenario_hash(text)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}
