//! Reading recordings back: the summary alone (for `replay info`, without scanning the file),
//! the attached scenario, and the typed messages of each channel (for `replay plot`, `verify`
//! and `export`). Every failure names the file and says what is wrong with it.

use crate::schemas::*;
use crate::{Error, Result};
use mcap::sans_io::summary_reader::{SummaryReadEvent, SummaryReader};
use serde::{Deserialize, Serialize};
use std::collections::BTreeMap;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// The name of the metadata record that closes a recording: what `replay info` shows.
pub const RUN_METADATA: &str = "hmas.run";

/// One agent of an `hmas.State` message.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct AgentMsg {
    /// 1-based agent id.
    pub id: usize,
    /// Position.
    pub x: Vec<f64>,
    /// Own control (coupling + formation law).
    pub u: Vec<f64>,
    /// Obstacle term.
    pub w: Vec<f64>,
}

/// An `hmas.State` message.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct StateMsg {
    /// Tick.
    pub tick: u64,
    /// Simulated time.
    pub t: f64,
    /// Formation in force.
    pub formation: String,
    /// Coupling matrix in force.
    pub coupling: String,
    /// Every agent.
    pub agents: Vec<AgentMsg>,
}

/// The head of an `hmas.State` message (tick and time only).
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct StateHead {
    /// Tick.
    pub tick: u64,
    /// Simulated time.
    pub t: f64,
}

/// An `hmas.Metrics` message (written and read): infinite figures (no obstacle, one agent)
/// are `null`.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct MetricsMsg {
    /// Tick.
    pub tick: u64,
    /// Simulated time.
    pub t: f64,
    /// Φ (12).
    pub phi: f64,
    /// e (40).
    pub e: f64,
    /// Σ|…| twin of e.
    pub e_abs: f64,
    /// Least clearance (None without obstacles).
    pub min_clearance: Option<f64>,
    /// Least separation.
    pub min_separation: Option<f64>,
    /// Agent–obstacle pairs in penetration.
    pub penetrations: u32,
}

impl MetricsMsg {
    /// The message for tick `tick` at `t`.
    pub fn new(tick: u64, t: f64, m: &hmas_model::metrics::TickMetrics) -> Self {
        let finite = |v: f64| v.is_finite().then_some(v);
        MetricsMsg {
            tick,
            t,
            phi: m.phi,
            e: m.e,
            e_abs: m.e_abs,
            min_clearance: finite(m.min_clearance),
            min_separation: finite(m.min_separation),
            penetrations: m.penetrations,
        }
    }
}

/// An `hmas.Event` message.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub struct EventMsg {
    /// Decision tick.
    pub tick: u64,
    /// Its time.
    pub t: f64,
    /// Label.
    pub event: String,
    /// Formation it was raised in.
    pub from: String,
    /// Formation it leads to.
    pub to: String,
    /// time, guard or external.
    pub cause: String,
    /// taken, refused or deferred.
    pub outcome: String,
    /// Why.
    pub reason: String,
}

/// A whole recording in memory.
pub struct Recording {
    path: String,
    bytes: Vec<u8>,
}

fn invalid(path: &str, why: impl Into<String>) -> Error {
    Error::Invalid {
        path: path.to_string(),
        why: why.into(),
    }
}

/// Checks that `head` starts like an MCAP file.
fn check_magic(path: &str, head: &[u8], len: u64) -> Result<()> {
    if len == 0 {
        return Err(invalid(path, "the file is empty, not an MCAP recording"));
    }
    if !head.starts_with(mcap::MAGIC) {
        return Err(invalid(
            path,
            "not an MCAP file (it does not start with the MCAP magic bytes)",
        ));
    }
    Ok(())
}

impl Recording {
    /// Reads `path` whole.
    pub fn open(path: &Path) -> Result<Self> {
        let label = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: label.clone(),
            source,
        })?;
        check_magic(&label, &bytes, bytes.len() as u64)?;
        Ok(Recording { path: label, bytes })
    }

    /// The file as the user named it.
    pub fn path(&self) -> &str {
        &self.path
    }

    fn damaged(&self, e: mcap::McapError) -> Error {
        invalid(
            &self.path,
            format!("the recording is truncated or damaged ({e}); `hmas recover` can rebuild it"),
        )
    }

    /// The attached scenario file, as text.
    pub fn scenario(&self) -> Result<String> {
        let mut stream = mcap::read::LinearReader::new(&self.bytes).map_err(|e| self.damaged(e))?;
        let found = stream.find_map(|r| match r {
            Ok(mcap::records::Record::Attachment { header, data, .. })
                if header.name == ATTACHMENT =>
            {
                Some(Ok(data.into_owned()))
            }
            Ok(_) => None,
            Err(e) => Some(Err(e)),
        });
        let data = found.ok_or_else(|| {
            invalid(
                &self.path,
                format!("has no attachment `{ATTACHMENT}`: not an hmas recording"),
            )
        })?;
        let data = data.map_err(|e| self.damaged(e))?;
        String::from_utf8(data).map_err(|_| {
            invalid(
                &self.path,
                format!("the attachment `{ATTACHMENT}` is not UTF-8 text"),
            )
        })
    }

    /// Every message on `topic`, decoded as `T`, in file order.
    pub fn messages<T: serde::de::DeserializeOwned>(&self, topic: &str) -> Result<Vec<T>> {
        self.raw(topic)?
            .iter()
            .map(|m| {
                serde_json::from_slice(&m.data).map_err(|e| {
                    invalid(
                        &self.path,
                        format!(
                            "a message on {topic} (log time {} ns) is not valid: {e}",
                            m.log_time
                        ),
                    )
                })
            })
            .collect()
    }

    /// Every message on `topic` as stored (chunk CRCs checked), in file order.
    pub fn raw(&self, topic: &str) -> Result<Vec<RawMessage>> {
        let checked = mcap::read::Options::ValidateChunkCrcs.into();
        let stream = mcap::MessageStream::new_with_options(&self.bytes, checked)
            .map_err(|e| self.damaged(e))?;
        let mut out = Vec::new();
        for m in stream {
            let m = m.map_err(|e| self.damaged(e))?;
            if m.channel.topic == topic {
                out.push(RawMessage {
                    sequence: m.sequence,
                    log_time: m.log_time,
                    publish_time: m.publish_time,
                    data: m.data.into_owned(),
                });
            }
        }
        Ok(out)
    }
}

/// One message as stored: its record's header fields and its undecoded bytes.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct RawMessage {
    /// The sequence number (per channel).
    pub sequence: u32,
    /// Log time, ns of simulated time.
    pub log_time: u64,
    /// Publish time, ns of simulated time.
    pub publish_time: u64,
    /// The JSON body.
    pub data: Vec<u8>,
}

/// What `replay info` shows, read from the summary section and the closing metadata only.
#[derive(Clone, Debug, PartialEq)]
pub struct Info {
    /// Messages per topic.
    pub channels: BTreeMap<String, u64>,
    /// First and last log time, ns.
    pub time_range: (u64, u64),
    /// The metadata record `hmas` (version, name, scenario hash, …) without the scenario text.
    pub hmas: BTreeMap<String, String>,
    /// The closing record `hmas.run` (ticks, events taken, final metrics), if the run finished.
    pub run: BTreeMap<String, String>,
}

/// Reads the summary of `path` with a few seeks, never scanning the data.
pub fn info(path: &Path) -> Result<Info> {
    let label = path.display().to_string();
    let io = |source| Error::Io {
        path: label.clone(),
        source,
    };
    let mut file = std::fs::File::open(path).map_err(io)?;
    let len = file.metadata().map_err(io)?.len();
    let mut head = [0u8; 8];
    let n = file.read(&mut head).map_err(io)?;
    check_magic(&label, &head[..n], len)?;
    let mut reader = SummaryReader::new_with_options(
        mcap::sans_io::summary_reader::SummaryReaderOptions::default().with_file_size(len),
    );
    while let Some(event) = reader.next_event() {
        match event.map_err(|e| invalid(&label, format!("cannot read the summary ({e}); the file may be truncated — `hmas recover` can rebuild it")))? {
            SummaryReadEvent::ReadRequest(need) => {
                let got = file.read(reader.insert(need)).map_err(io)?;
                reader.notify_read(got);
            }
            SummaryReadEvent::SeekRequest(to) => reader.notify_seeked(file.seek(to).map_err(io)?),
        }
    }
    let summary = reader.finish().ok_or_else(|| {
        invalid(
            &label,
            "has no summary section (an unfinished recording?); `hmas recover` can rebuild it",
        )
    })?;
    let stats = summary.stats.clone().unwrap_or_default();
    let channels = summary
        .channels
        .values()
        .map(|c| {
            (
                c.topic.clone(),
                stats
                    .channel_message_counts
                    .get(&c.id)
                    .copied()
                    .unwrap_or(0),
            )
        })
        .collect();
    let mut records = BTreeMap::new();
    for idx in &summary.metadata_indexes {
        file.seek(SeekFrom::Start(idx.offset)).map_err(io)?;
        let mut buf = vec![0u8; idx.length as usize];
        file.read_exact(&mut buf).map_err(io)?;
        let body = buf
            .get(9..)
            .ok_or_else(|| invalid(&label, "a metadata record is cut short"))?;
        if let Ok(mcap::records::Record::Metadata(m)) =
            mcap::parse_record(mcap::records::op::METADATA, body)
        {
            records.insert(m.name.clone(), m.metadata);
        }
    }
    let mut hmas = records.remove(METADATA).ok_or_else(|| {
        invalid(
            &label,
            "has no `hmas` metadata record: not an hmas recording",
        )
    })?;
    hmas.remove("scenario");
    Ok(Info {
        channels,
        time_range: (stats.message_start_time, stats.message_end_time),
        hmas,
        run: records.remove(RUN_METADATA).unwrap_or_default(),
    })
}
