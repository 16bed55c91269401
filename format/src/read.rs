//! Reading recordings back: one pass over the whole file with every CRC checked (chunks, the
//! data section, the summary section) and every length bounded by the bytes that are there, so
//! that no damaged or hostile file can make a reader allocate what the file does not hold, or
//! panic; the summary alone for `replay info` ([`info`]). Every failure names the file and
//! says what is wrong with it.

mod summary;

use crate::proto;
use crate::schemas::*;
use crate::{Error, Result, Undecodable};
use mcap::records::{MessageHeader, Record};
use mcap::sans_io::linear_reader::{LinearReadEvent, LinearReader, LinearReaderOptions};
use std::collections::BTreeMap;
use std::path::Path;

pub use summary::{info, Info};

/// The longest record a reader accepts inside a chunk, and the largest chunk it decompresses
/// (when the file itself is smaller): hmas closes its chunks at 1 MiB of messages.
const RECORD_LIMIT: usize = 64 << 20;

/// A whole recording in memory.
pub struct Recording {
    path: String,
    bytes: Vec<u8>,
}

/// A channel of a recording, as its channel and schema records describe it.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Channel {
    /// Its topic.
    pub topic: String,
    /// Its message encoding (`protobuf` for every hmas channel).
    pub message_encoding: String,
    /// The name of its schema (`hmas.State`, `foxglove.SceneUpdate`, …).
    pub schema: String,
    /// The schema's encoding (`protobuf`).
    pub schema_encoding: String,
    /// The schema's data: a serialized FileDescriptorSet.
    pub schema_data: Vec<u8>,
}

/// One message as stored, with its channel.
#[derive(Clone, Copy, Debug)]
pub struct Stored<'a> {
    /// Its channel.
    pub channel: &'a Channel,
    /// Its record's header: channel id, sequence, log and publish time.
    pub header: MessageHeader,
    /// Its body, undecoded.
    pub data: &'a [u8],
}

/// What a pass over a recording met, apart from the messages.
#[derive(Clone, Debug, Default)]
pub struct Contents {
    /// The channels, by id.
    pub channels: BTreeMap<u16, Channel>,
    /// The attachments, in file order: name and bytes.
    pub attachments: Vec<(String, Vec<u8>)>,
    /// The metadata records of the data section, in file order: name and pairs.
    pub metadata: Vec<(String, BTreeMap<String, String>)>,
    /// Messages per channel id.
    pub counts: BTreeMap<u16, u64>,
    /// First and last log time of any message, if there was one.
    pub time_range: Option<(u64, u64)>,
    /// Chunks met.
    pub chunks: u32,
    /// Schema records met in the data section.
    pub schemas: u16,
    /// The summary's Statistics record, if the file has one.
    pub statistics: Option<mcap::records::Statistics>,
    /// Channel ids the summary section describes, with their topics.
    pub summary_channels: BTreeMap<u16, String>,
    /// Whether the pass reached the end of the file (footer and closing magic).
    pub finished: bool,
}

impl Contents {
    /// The metadata record named `name`, if there is one.
    pub fn metadata(&self, name: &str) -> Option<&BTreeMap<String, String>> {
        self.metadata
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, m)| m)
    }

    /// The attachment named `name`, if there is one.
    pub fn attachment(&self, name: &str) -> Option<&[u8]> {
        self.attachments
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, d)| &d[..])
    }
}

fn invalid(path: &str, why: impl Into<String>) -> Error {
    Error::Invalid {
        path: path.to_string(),
        why: why.into(),
    }
}

/// What is wrong with a file whose closing magic ends at byte `end` of `len`: the same words
/// from every reader (`replay info` sees it from the end of the file, the others from its
/// start).
fn appended(end: u64, len: u64) -> String {
    format!(
        "{} bytes follow its closing magic at byte {end} of {len}: something was appended to the \
         recording (another file, or garbage)",
        len - end
    )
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

/// How a pass treats the end of the file.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum End {
    /// The file must be whole: summary, footer and closing magic.
    Whole,
    /// The file may stop anywhere (a writer killed mid-run): `hmas recover`.
    Anywhere,
}

/// Why a pass stopped early.
#[derive(Debug)]
pub enum Stop<E> {
    /// The file is damaged, truncated or not what hmas writes (the reason, in words).
    Damaged(String),
    /// The visitor refused a record.
    Visitor(E),
}

impl Recording {
    /// Reads `path` whole.
    pub fn open(path: &Path) -> Result<Self> {
        let label = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|cause| Error::Io {
            path: label.clone(),
            cause,
        })?;
        check_magic(&label, &bytes, bytes.len() as u64)?;
        Ok(Recording { path: label, bytes })
    }

    /// The file as the user named it.
    pub fn path(&self) -> &str {
        &self.path
    }

    fn damaged(&self, why: &str) -> Error {
        invalid(
            &self.path,
            format!("the recording is truncated or damaged ({why}); `hmas recover` can rebuild what precedes the damage"),
        )
    }

    /// Reads the whole file, every CRC checked, showing each message to `visit` in file order;
    /// returns everything else it met. The file must be a whole hmas recording with protobuf
    /// channels (an older JSON one gets an error that says so).
    pub fn scan(&self, mut visit: impl FnMut(Stored) -> Result<()>) -> Result<Contents> {
        let mut contents = Contents::default();
        match self.pass(End::Whole, &mut contents, &mut visit) {
            Ok(()) => Ok(contents),
            Err(Stop::Visitor(e)) => Err(e),
            Err(Stop::Damaged(why)) => Err(self.damaged(&why)),
        }
    }

    /// Reads the file from the start with every CRC checked, filling `contents` and showing
    /// each message to `visit`, until the end (`End::Whole`: the closing magic must be there)
    /// or the first damage. The channels must be protobuf.
    pub fn pass<E>(
        &self,
        end: End,
        contents: &mut Contents,
        mut visit: impl FnMut(Stored) -> std::result::Result<(), E>,
    ) -> std::result::Result<(), Stop<E>> {
        let limit = RECORD_LIMIT.max(self.bytes.len());
        let options = LinearReaderOptions::default()
            .with_skip_end_magic(end == End::Anywhere)
            .with_prevalidate_chunk_crcs(true)
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_record_length_limit(limit);
        let mut reader = LinearReader::new_with_options(options);
        let mut fed = 0usize;
        let mut schemas: BTreeMap<u16, (String, String, Vec<u8>)> = BTreeMap::new();
        let mut in_summary = false;
        while let Some(event) = reader.next_event() {
            let event = event.map_err(|e| match e {
                mcap::McapError::UnsupportedCompression(c) => Stop::Damaged(format!(
                    "its chunks are compressed with `{c}`, which hmas does not read (it reads zstd, lz4 and uncompressed chunks)"
                )),
                e => Stop::Damaged(e.to_string()),
            })?;
            let (opcode, data) = match event {
                LinearReadEvent::ReadRequest(n) => {
                    let take = n.min(self.bytes.len() - fed);
                    reader
                        .insert(take)
                        .copy_from_slice(&self.bytes[fed..fed + take]);
                    reader.notify_read(take);
                    fed += take;
                    continue;
                }
                LinearReadEvent::Record { opcode, data } => (opcode, data),
            };
            let record =
                mcap::parse_record(opcode, data).map_err(|e| Stop::Damaged(e.to_string()))?;
            match record {
                Record::Schema { header, data } if !in_summary => {
                    contents.schemas += 1;
                    schemas.insert(header.id, (header.name, header.encoding, data.into_owned()));
                }
                Record::Channel(c) if !in_summary => {
                    let channel = (self.channel(&c, &schemas))
                        .map_err(|why| Stop::Damaged(why.to_string()))?;
                    contents.channels.insert(c.id, channel);
                }
                Record::Channel(c) => {
                    contents.summary_channels.insert(c.id, c.topic);
                }
                Record::Message { header, data } => {
                    *contents.counts.entry(header.channel_id).or_insert(0) += 1;
                    let t = header.log_time;
                    let range = contents.time_range.get_or_insert((t, t));
                    *range = (range.0.min(t), range.1.max(t));
                    let channel = contents.channels.get(&header.channel_id).ok_or_else(|| {
                        Stop::Damaged(format!(
                            "a message names channel {}, which no channel record defines",
                            header.channel_id
                        ))
                    })?;
                    visit(Stored {
                        channel,
                        header,
                        data: &data,
                    })
                    .map_err(Stop::Visitor)?;
                }
                Record::Attachment { header, data, .. } => {
                    contents.attachments.push((header.name, data.into_owned()));
                }
                Record::Metadata(m) if !in_summary => {
                    contents.metadata.push((m.name, m.metadata));
                }
                Record::Statistics(s) => contents.statistics = Some(s),
                Record::DataEnd(_) => in_summary = true,
                Record::Footer(_) => contents.finished = true,
                _ => {}
            }
        }
        contents.chunks = self.chunks();
        if end == End::Whole && !contents.finished {
            return Err(Stop::Damaged("the file ends before its footer".into()));
        }
        if end == End::Whole && fed < self.bytes.len() {
            return Err(Stop::Damaged(appended(fed as u64, self.bytes.len() as u64)));
        }
        Ok(())
    }

    /// The chunk records of the data section, counted without decompressing them (as far as
    /// the file reads: the pass that decompresses them reports any damage).
    fn chunks(&self) -> u32 {
        let records = mcap::read::LinearReader::new_with_options(
            &self.bytes,
            mcap::read::Options::IgnoreEndMagic.into(),
        );
        records.map_or(0, |r| {
            r.map_while(|r| r.ok())
                .filter(|r| matches!(r, Record::Chunk { .. }))
                .count() as u32
        })
    }

    /// The channel `c` describes, with its schema; refuses what an hmas reader cannot decode.
    fn channel(
        &self,
        c: &mcap::records::Channel,
        schemas: &BTreeMap<u16, (String, String, Vec<u8>)>,
    ) -> std::result::Result<Channel, Undecodable> {
        let topic = || c.topic.clone();
        if c.message_encoding != ENCODING {
            return Err(Undecodable::Encoding {
                topic: topic(),
                encoding: c.message_encoding.clone(),
            });
        }
        let (name, encoding, data) =
            schemas
                .get(&c.schema_id)
                .ok_or_else(|| Undecodable::NoSchema {
                    topic: topic(),
                    schema_id: c.schema_id,
                })?;
        if name == "hmas.State" && !splits_the_control(data) {
            return Err(Undecodable::SplitControl { topic: topic() });
        }
        Ok(Channel {
            topic: c.topic.clone(),
            message_encoding: c.message_encoding.clone(),
            schema: name.clone(),
            schema_encoding: encoding.clone(),
            schema_data: data.clone(),
        })
    }

    /// The attached scenario file, as text.
    pub fn scenario(&self) -> Result<String> {
        let contents = self.scan(|_| Ok(()))?;
        self.scenario_in(&contents)
    }

    /// The scenario file attached to the recording whose pass met `contents`, as text.
    pub fn scenario_in(&self, contents: &Contents) -> Result<String> {
        let data = contents.attachment(ATTACHMENT).ok_or_else(|| {
            invalid(
                &self.path,
                format!("has no attachment `{ATTACHMENT}`: not an hmas recording"),
            )
        })?;
        String::from_utf8(data.to_vec()).map_err(|_| {
            invalid(
                &self.path,
                format!("the attachment `{ATTACHMENT}` is not UTF-8 text"),
            )
        })
    }

    /// Every message on `topic` decoded as `T` (a message of `proto/hmas.proto`), in file
    /// order.
    pub fn messages<T: prost::Message + Default>(&self, topic: &str) -> Result<Vec<T>> {
        let mut out = Vec::new();
        self.scan(|m| {
            if m.channel.topic == topic {
                out.push(self.decode(&m)?);
            }
            Ok(())
        })?;
        Ok(out)
    }

    /// The body of `m` decoded as `T`; an error names the file, the channel and the message.
    pub fn decode<T: prost::Message + Default>(&self, m: &Stored) -> Result<T> {
        decode(m).map_err(|why| invalid(&self.path, why.to_string()))
    }
}

/// The body of `m` decoded as `T`; an error names the channel and the message.
pub fn decode<T: prost::Message + Default>(m: &Stored) -> std::result::Result<T, Undecodable> {
    T::decode(m.data).map_err(|cause| Undecodable::Message {
        sequence: m.header.sequence,
        topic: m.channel.topic.clone(),
        log_time: m.header.log_time,
        schema: m.channel.schema.clone(),
        cause,
    })
}

/// The decoded messages `hmas replay plot` draws.
pub struct Run {
    /// Every state.
    pub states: Vec<proto::State>,
    /// Every metrics message.
    pub metrics: Vec<proto::Metrics>,
    /// Every event.
    pub events: Vec<proto::Event>,
}

impl Recording {
    /// The states, metrics and events of the recording, in one pass.
    pub fn run(&self) -> Result<Run> {
        let mut run = Run {
            states: Vec::new(),
            metrics: Vec::new(),
            events: Vec::new(),
        };
        self.scan(|m| {
            match m.channel.topic.as_str() {
                TOPIC_STATE => run.states.push(self.decode(&m)?),
                TOPIC_METRICS => run.metrics.push(self.decode(&m)?),
                TOPIC_EVENTS => run.events.push(self.decode(&m)?),
                _ => {}
            }
            Ok(())
        })?;
        Ok(run)
    }
}

/// Whether an `hmas.State` schema (a FileDescriptorSet) gives each agent its control's terms
/// apart (`coupling` beside `u`, as hmas 0.3 writes them). A schema that does not decode is
/// let through: decoding its messages reports that.
fn splits_the_control(schema: &[u8]) -> bool {
    prost_reflect::DescriptorPool::decode(schema).map_or(true, |pool| {
        pool.get_message_by_name("hmas.Agent")
            .is_some_and(|a| a.get_field_by_name("coupling").is_some())
    })
}
