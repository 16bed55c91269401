//! The recording writer: one MCAP file per run, JSON messages in zstd chunks. A chunk closes —
//! and the file is flushed — once it holds `chunk_bytes` of messages or spans `chunk_seconds`
//! of simulated time, so a writer killed at any moment leaves every message up to the last
//! closed chunk readable (and `hmas recover` rebuilds the index). The scenario goes first, as
//! the attachment `scenario.toml` and in the metadata record `hmas`.

use crate::encode::{Encoded, Encoder, Topic};
use crate::schemas::*;
use crate::{nanos, Error, Result};
use hmas_model::sim::TickView;
use hmas_model::Model;
use mcap::records::MessageHeader;
use mcap::{Attachment, WriteOptions, Writer};
use serde::Serialize;
use std::borrow::Cow;
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{BufWriter, Seek, Write};
use std::path::Path;

/// How a run is recorded.
#[derive(Clone, Debug, PartialEq)]
pub struct RecordOptions {
    /// Write state and scene only every k-th tick (metrics and events are never decimated).
    pub record_every: u64,
    /// Close a chunk once it holds this many bytes of messages.
    pub chunk_bytes: u64,
    /// Close a chunk once it spans this much simulated time (seconds).
    pub chunk_seconds: f64,
    /// At most this many scene updates per simulated second (Foxglove draws at screen rate).
    pub scene_hz: f64,
}

impl Default for RecordOptions {
    fn default() -> Self {
        RecordOptions {
            record_every: 1,
            chunk_bytes: 1 << 20,
            chunk_seconds: 1.0,
            scene_hz: 50.0,
        }
    }
}

/// What a finished recording holds.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Written {
    /// Messages written.
    pub messages: u64,
    /// Size of the file in bytes.
    pub bytes: u64,
}

/// Channel ids of one recording.
struct Channels {
    state: u16,
    metrics: u16,
    events: u16,
    scene: u16,
    /// Added with the first latency figure: a recording of `hmas sim` has none.
    latency: Option<u16>,
}

/// Wall-clock figures of one tick of the multi-process loop, the `/hmas/latency` message
/// (`hmas.Latency`). Not deterministic: the one channel two runs of a scenario differ on.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Latency {
    /// The tick.
    pub tick: u64,
    /// Its simulated time, in ns (the message's log time).
    #[serde(skip)]
    pub t_ns: u64,
    /// State(k) published → every Control(k) held by the plant, ns.
    pub loop_ns: u64,
    /// Controls the plant replaced by the agent's previous one, so far.
    pub misses: u64,
    /// Controls the plant rejected (not finite, wrong tick, unknown agent), so far.
    pub rejected: u64,
    /// Ticks the recorder did not receive (real time only), so far.
    pub dropped: u64,
}

/// Writes one run as MCAP: an [`Encoder`] makes each tick's bodies, a [`Sink`] writes them.
pub struct Recorder<W: Write + Seek> {
    sink: Sink<W>,
    encoder: Encoder,
    scratch: Encoded,
}

/// The MCAP half of a [`Recorder`]: channels, per-channel sequence numbers, chunks that close
/// on a bounded size and a bounded stretch of simulated time, and the closing run log.
pub(crate) struct Sink<W: Write + Seek> {
    out: Writer<W>,
    path: String,
    ch: Channels,
    chunk_bytes: u64,
    chunk_seconds: f64,
    messages: u64,
    /// Messages so far per channel id: each channel numbers its own messages, so that extra
    /// channels (latency) leave the others' records unchanged.
    sequences: BTreeMap<u16, u32>,
    chunk_open: Option<(u64, u64)>,
    log: RunLog,
}

/// What the closing metadata record `hmas.run` says: the last recorded tick, the final
/// metrics and every event taken. Built from the messages, so a recovered file gets one too.
#[derive(Default)]
pub(crate) struct RunLog {
    last_state: Option<(u64, f64)>,
    last_metrics: Vec<u8>,
    taken: Vec<String>,
}

impl RunLog {
    /// Notes a message on `topic` with JSON body `body`.
    pub(crate) fn observe(&mut self, topic: &str, body: &[u8]) {
        match topic {
            TOPIC_STATE => {
                if let Ok(s) = serde_json::from_slice::<crate::read::StateHead>(body) {
                    self.last_state = Some((s.tick, s.t));
                }
            }
            TOPIC_METRICS => {
                self.last_metrics.clear();
                self.last_metrics.extend_from_slice(body);
            }
            TOPIC_EVENTS => {
                if let Ok(e) = serde_json::from_slice::<crate::read::EventMsg>(body) {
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

    /// The record's key/value pairs.
    pub(crate) fn metadata(&self) -> BTreeMap<String, String> {
        let (ticks, t_end) = self.last_state.unwrap_or((0, 0.0));
        BTreeMap::from([
            ("last_tick".to_string(), ticks.to_string()),
            ("t_end".to_string(), t_end.to_string()),
            (
                "final_metrics".to_string(),
                String::from_utf8_lossy(&self.last_metrics).into_owned(),
            ),
            ("events_taken".to_string(), self.taken.join("; ")),
        ])
    }
}

impl Recorder<BufWriter<File>> {
    /// Creates `path` (replacing it) for a run of `model`, whose scenario file reads `scenario`.
    pub fn create(path: &Path, model: &Model, scenario: &str, opts: RecordOptions) -> Result<Self> {
        let label = path.display().to_string();
        let file = File::create(path).map_err(|source| Error::Io {
            path: label.clone(),
            source,
        })?;
        Recorder::new(BufWriter::new(file), label, model, scenario, opts)
    }
}

/// The writer options every hmas recording uses (also for recovered files).
pub fn write_options() -> WriteOptions {
    WriteOptions::new()
        .compression(Some(mcap::Compression::Zstd))
        .compression_level(1)
        .compression_threads(0)
        .chunk_size(None)
        .library(format!("hmas-recorder {}", env!("CARGO_PKG_VERSION")))
        .profile("hmas")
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
        let mcap_err = |what: &str| {
            let path = path.clone();
            let what = what.to_string();
            move |source| Error::Mcap { path, what, source }
        };
        let mut out = write_options()
            .create(w)
            .map_err(mcap_err("starting the file"))?;
        out.attach(&Attachment {
            log_time: 0,
            create_time: 0,
            name: ATTACHMENT.into(),
            media_type: "application/toml".into(),
            data: Cow::Borrowed(scenario.as_bytes()),
        })
        .map_err(mcap_err("attaching the scenario"))?;
        out.write_metadata(&mcap::records::Metadata {
            name: METADATA.into(),
            metadata: metadata(model, scenario),
        })
        .map_err(mcap_err("writing the metadata"))?;
        let mut channel = |topic: &str, name: &str, encoding: &str, schema: &str| -> Result<u16> {
            let id = out
                .add_schema(name, encoding, schema.as_bytes())
                .map_err(mcap_err("adding a schema"))?;
            out.add_channel(id, topic, "json", &BTreeMap::new())
                .map_err(mcap_err("adding a channel"))
        };
        let ch = Channels {
            state: channel(TOPIC_STATE, "hmas.State", "jsonschema", STATE)?,
            metrics: channel(TOPIC_METRICS, "hmas.Metrics", "jsonschema", METRICS)?,
            events: channel(TOPIC_EVENTS, "hmas.Event", "jsonschema", EVENT)?,
            scene: channel(
                TOPIC_SCENE,
                "foxglove.SceneUpdate",
                "jsonschema",
                SCENE_UPDATE,
            )?,
            latency: None,
        };
        let sink = Sink {
            out,
            path,
            ch,
            chunk_bytes: opts.chunk_bytes,
            chunk_seconds: opts.chunk_seconds,
            messages: 0,
            sequences: BTreeMap::new(),
            chunk_open: None,
            log: RunLog::default(),
        };
        Ok(Recorder {
            sink,
            encoder: Encoder::new(model, &opts),
            scratch: Encoded::default(),
        })
    }

    /// Takes the recorder apart: the encoder, the sink, and an empty buffer of messages.
    pub(crate) fn into_parts(self) -> (Encoder, Sink<W>, Encoded) {
        (self.encoder, self.sink, self.scratch)
    }

    /// The file as named in errors.
    pub fn path(&self) -> &str {
        &self.sink.path
    }

    /// Records one tick: state and scene (decimated), metrics and events (always). The final
    /// state of a run (no controls) is always recorded.
    pub fn tick(&mut self, v: &TickView) -> Result<()> {
        self.scratch.clear();
        self.encoder.tick(v, &mut self.scratch, &self.sink.path)?;
        self.sink.write(&self.scratch)
    }

    /// Records the loop figures of one tick on `/hmas/latency` (created on first use).
    pub fn latency(&mut self, l: &Latency) -> Result<()> {
        self.scratch.clear();
        self.encoder
            .latency(l, &mut self.scratch, &self.sink.path)?;
        self.sink.write(&self.scratch)
    }

    /// Finishes the file: closes the last chunk, writes the summary and index, flushes.
    pub fn finish(self) -> Result<Written> {
        self.sink.finish()
    }
}

impl<W: Write + Seek> Sink<W> {
    /// The file as named in errors.
    pub(crate) fn path(&self) -> &str {
        &self.path
    }

    /// Writes the messages of `e` in order.
    pub(crate) fn write(&mut self, e: &Encoded) -> Result<()> {
        for (m, body) in e.iter() {
            let channel = match m.topic {
                Topic::State => {
                    self.log.last_state = Some((m.tick, m.t));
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
                Topic::Latency => self.latency_channel()?,
            };
            self.emit(channel, m.t_ns, body)?;
        }
        Ok(())
    }

    /// The channel `/hmas/latency`, added on first use: a recording of `hmas sim` has none.
    fn latency_channel(&mut self) -> Result<u16> {
        if let Some(c) = self.ch.latency {
            return Ok(c);
        }
        let err = |what: &str| {
            let (path, what) = (self.path.clone(), what.to_string());
            move |source| Error::Mcap { path, what, source }
        };
        let id = self
            .out
            .add_schema("hmas.Latency", "jsonschema", LATENCY.as_bytes())
            .map_err(err("adding a schema"))?;
        let c = self
            .out
            .add_channel(id, TOPIC_LATENCY, "json", &BTreeMap::new())
            .map_err(err("adding a channel"))?;
        Ok(*self.ch.latency.insert(c))
    }

    /// Writes `body` on `channel` at `t_ns`, closing the chunk when it is full or old.
    fn emit(&mut self, channel: u16, t_ns: u64, body: &[u8]) -> Result<()> {
        let sequence = self.sequences.entry(channel).or_insert(0);
        *sequence = sequence.wrapping_add(1);
        let header = MessageHeader {
            channel_id: channel,
            sequence: *sequence - 1,
            log_time: t_ns,
            publish_time: t_ns,
        };
        let path = &self.path;
        self.out
            .write_to_known_channel(&header, body)
            .map_err(|source| Error::Mcap {
                path: path.clone(),
                what: "writing a message".into(),
                source,
            })?;
        self.messages += 1;
        let (start, bytes) = self.chunk_open.get_or_insert((t_ns, 0));
        *bytes += body.len() as u64;
        if *bytes >= self.chunk_bytes || t_ns.saturating_sub(*start) >= nanos(self.chunk_seconds) {
            self.chunk_open = None;
            self.out.flush().map_err(|source| Error::Mcap {
                path: path.clone(),
                what: "closing a chunk".into(),
                source,
            })?;
        }
        Ok(())
    }

    /// Finishes the file: closes the last chunk, writes the run log, the summary and index,
    /// flushes.
    pub(crate) fn finish(mut self) -> Result<Written> {
        let path = self.path.clone();
        let run = mcap::records::Metadata {
            name: crate::read::RUN_METADATA.into(),
            metadata: self.log.metadata(),
        };
        self.out
            .write_metadata(&run)
            .map_err(|source| Error::Mcap {
                path: path.clone(),
                what: "writing the run summary".into(),
                source,
            })?;
        self.out.finish().map_err(|source| Error::Mcap {
            path: path.clone(),
            what: "finishing the file".into(),
            source,
        })?;
        let mut w = self.out.into_inner();
        w.flush().map_err(|source| Error::Io {
            path: path.clone(),
            source,
        })?;
        let bytes = w
            .stream_position()
            .map_err(|source| Error::Io { path, source })?;
        Ok(Written {
            messages: self.messages,
            bytes,
        })
    }
}

/// The metadata record `hmas`: tool version, scenario name, its SHA-256 and its text.
fn metadata(model: &Model, scenario: &str) -> BTreeMap<String, String> {
    let hash: String = hmas_model::model::scenario_hash(scenario)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect();
    BTreeMap::from([
        ("version".to_string(), env!("CARGO_PKG_VERSION").to_string()),
        ("name".to_string(), model.name.clone()),
        ("scenario_sha256".to_string(), hash),
        ("scenario".to_string(), scenario.to_string()),
    ])
}
