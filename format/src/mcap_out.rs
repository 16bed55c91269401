//! An MCAP writer for hmas's recordings: the records of the MCAP specification
//! (<https://mcap.dev/spec>), each framed by direct appends, and each chunk compressed with
//! zstd in one call when it closes. The mcap crate's writer frames every message with several
//! small writes into a streaming zstd encoder; measured on paper-fig3's 61 503 messages, that
//! cost 48 ms against 31 ms for this writer, and decided whether recording stays within 1.5×
//! the run (BENCHMARKS.md). The files are read by the mcap crate (every reader of hmas), the
//! official Python reader and `@mcap/core` in the tests, CRCs and indexes checked.
//!
//! What it writes: magic, header; schema and channel records outside chunks; messages in
//! zstd chunks, each followed by its message indexes; attachments and metadata outside chunks;
//! data end with the data section's CRC; a summary (schemas, channels, statistics, chunk,
//! attachment and metadata indexes) with its offsets; footer with the summary's CRC; magic.

use std::collections::BTreeMap;
use std::io::{self, Seek, Write};

/// Record opcodes (MCAP specification, "Records").
mod op {
    pub const HEADER: u8 = 0x01;
    pub const FOOTER: u8 = 0x02;
    pub const SCHEMA: u8 = 0x03;
    pub const CHANNEL: u8 = 0x04;
    pub const MESSAGE: u8 = 0x05;
    pub const CHUNK: u8 = 0x06;
    pub const MESSAGE_INDEX: u8 = 0x07;
    pub const CHUNK_INDEX: u8 = 0x08;
    pub const ATTACHMENT: u8 = 0x09;
    pub const ATTACHMENT_INDEX: u8 = 0x0A;
    pub const STATISTICS: u8 = 0x0B;
    pub const METADATA: u8 = 0x0C;
    pub const METADATA_INDEX: u8 = 0x0D;
    pub const SUMMARY_OFFSET: u8 = 0x0E;
    pub const DATA_END: u8 = 0x0F;
}

/// The zstd level of every chunk: one of zstd's fast levels. Measured on paper-fig3 (callgrind,
/// BENCHMARKS.md): level 1 costs 290 M instructions, 1.09× the whole simulation, for a 5.5 MB
/// file; −3 costs 190 M for 6.1 MB (JSON recordings were 6.7 MB).
const LEVEL: i32 = -3;

/// How every chunk of a file is compressed (`--compression`): zstd at [`LEVEL`] (the
/// default: BENCHMARKS.md, "Compression"), lz4 (frames, its default level) or none. Every
/// MCAP reader hmas is tested against reads all three.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Compression {
    /// zstd, [`LEVEL`].
    #[default]
    Zstd,
    /// lz4 frames.
    Lz4,
    /// Uncompressed chunks.
    None,
}

impl Compression {
    /// The names `--compression` takes.
    pub const NAMES: [&'static str; 3] = ["zstd", "lz4", "none"];

    /// Its name in a chunk record (MCAP: `zstd`, `lz4`, or empty for none).
    fn chunk_name(self) -> &'static str {
        match self {
            Self::Zstd => "zstd",
            Self::Lz4 => "lz4",
            Self::None => "",
        }
    }
}

impl core::fmt::Display for Compression {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        let i = [Self::Zstd, Self::Lz4, Self::None]
            .iter()
            .position(|c| c == self);
        f.write_str(Self::NAMES[i.unwrap_or(0)])
    }
}

impl core::str::FromStr for Compression {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "zstd" => Ok(Self::Zstd),
            "lz4" => Ok(Self::Lz4),
            "none" => Ok(Self::None),
            _ => Err(format!(
                "`{s}` is no compression hmas writes: {}",
                Self::NAMES.join(", ")
            )),
        }
    }
}

/// A record body being built: little-endian fields, strings and byte arrays with their length
/// prefixes, as the specification lays them out.
#[derive(Default)]
struct Body(Vec<u8>);

impl Body {
    fn u8(&mut self, v: u8) -> &mut Self {
        self.0.push(v);
        self
    }
    fn u16(&mut self, v: u16) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u32(&mut self, v: u32) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn u64(&mut self, v: u64) -> &mut Self {
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
    fn str(&mut self, s: &str) -> &mut Self {
        self.u32(s.len() as u32);
        self.0.extend_from_slice(s.as_bytes());
        self
    }
    /// A `Bytes` field with a `uint32` length prefix.
    fn bytes32(&mut self, b: &[u8]) -> &mut Self {
        self.u32(b.len() as u32);
        self.0.extend_from_slice(b);
        self
    }
    /// A `Map<string, string>`: its length in bytes, then the pairs in key order.
    fn string_map(&mut self, m: &BTreeMap<String, String>) -> &mut Self {
        let mut inner = Body::default();
        for (k, v) in m {
            inner.str(k).str(v);
        }
        self.bytes32(&inner.0)
    }
}

/// Appends a record (opcode, length, body) to `out`.
fn record(out: &mut Vec<u8>, opcode: u8, body: &[u8]) {
    out.push(opcode);
    out.extend_from_slice(&(body.len() as u64).to_le_bytes());
    out.extend_from_slice(body);
}

/// The open chunk: its records, uncompressed, and what its indexes need. Cleared when it is
/// written, keeping its memory.
#[derive(Default)]
struct Chunk {
    records: Vec<u8>,
    start: u64,
    end: u64,
    /// Per channel id: (log time, offset in `records`) of each message. A vector, not a map:
    /// channel ids count from 1, and a lookup per message showed in the writer's profile.
    index: Vec<Vec<(u64, u64)>>,
}

/// The entry of channel `id` in `v`, which grows to hold it.
fn slot<T: Default>(v: &mut Vec<T>, id: u16) -> &mut T {
    let i = usize::from(id);
    if v.len() <= i {
        v.resize_with(i + 1, T::default);
    }
    &mut v[i]
}

/// A writer of one MCAP file to `W`.
pub struct McapOut<W: Write + Seek> {
    out: W,
    /// Bytes written so far.
    position: u64,
    /// The CRC of the data section so far.
    data_crc: crc32fast::Hasher,
    compression: Compression,
    compressor: zstd::bulk::Compressor<'static>,
    /// The compressed bytes of the last chunk (kept for its memory).
    compressed: Vec<u8>,
    chunk: Chunk,
    /// Records repeated in the summary, by kind.
    schemas: Vec<u8>,
    channels: Vec<u8>,
    chunk_indexes: Vec<u8>,
    attachment_indexes: Vec<u8>,
    metadata_indexes: Vec<u8>,
    counts: Counts,
}

/// What the statistics record counts.
#[derive(Default)]
struct Counts {
    schemas: u16,
    channels: u32,
    attachments: u32,
    metadata: u32,
    chunks: u32,
    /// Messages per channel id.
    messages: Vec<u64>,
    time: Option<(u64, u64)>,
}

impl<W: Write + Seek> McapOut<W> {
    /// Starts a file on `out` whose chunks are compressed with `compression`: magic and
    /// header (`profile`, `library`).
    pub fn new(out: W, profile: &str, library: &str, compression: Compression) -> io::Result<Self> {
        let mut w = McapOut {
            out,
            position: 0,
            data_crc: crc32fast::Hasher::new(),
            compression,
            compressor: zstd::bulk::Compressor::new(LEVEL)?,
            compressed: Vec::new(),
            chunk: Chunk::default(),
            schemas: Vec::new(),
            channels: Vec::new(),
            chunk_indexes: Vec::new(),
            attachment_indexes: Vec::new(),
            metadata_indexes: Vec::new(),
            counts: Counts::default(),
        };
        let mut head = mcap::MAGIC.to_vec();
        record(
            &mut head,
            op::HEADER,
            &Body::default().str(profile).str(library).0,
        );
        w.emit(&head)?;
        Ok(w)
    }

    /// Writes `bytes` to the data section.
    fn emit(&mut self, bytes: &[u8]) -> io::Result<()> {
        self.out.write_all(bytes)?;
        self.data_crc.update(bytes);
        self.position += bytes.len() as u64;
        Ok(())
    }

    /// Writes one record outside any chunk (closing the open chunk first); returns its offset.
    fn emit_record(&mut self, opcode: u8, body: &[u8]) -> io::Result<u64> {
        self.close_chunk()?;
        let at = self.position;
        let mut r = Vec::with_capacity(body.len() + 9);
        record(&mut r, opcode, body);
        self.emit(&r)?;
        Ok(at)
    }

    /// Adds a schema; returns its id (from 1).
    pub fn add_schema(&mut self, name: &str, encoding: &str, data: &[u8]) -> io::Result<u16> {
        self.counts.schemas += 1;
        let id = self.counts.schemas;
        let mut body = Body::default();
        body.u16(id).str(name).str(encoding).bytes32(data);
        self.emit_record(op::SCHEMA, &body.0)?;
        record(&mut self.schemas, op::SCHEMA, &body.0);
        Ok(id)
    }

    /// Adds a channel on schema `schema`; returns its id (from 1).
    pub fn add_channel(&mut self, schema: u16, topic: &str, encoding: &str) -> io::Result<u16> {
        self.counts.channels += 1;
        let id = self.counts.channels as u16;
        let mut body = Body::default();
        body.u16(id)
            .u16(schema)
            .str(topic)
            .str(encoding)
            .string_map(&BTreeMap::new());
        self.emit_record(op::CHANNEL, &body.0)?;
        record(&mut self.channels, op::CHANNEL, &body.0);
        Ok(id)
    }

    /// Appends a message on `channel` to the open chunk.
    pub fn message(
        &mut self,
        channel: u16,
        sequence: u32,
        log_time: u64,
        publish_time: u64,
        data: &[u8],
    ) {
        let c = &mut self.chunk;
        if c.records.is_empty() {
            (c.start, c.end) = (log_time, log_time);
        }
        (c.start, c.end) = (c.start.min(log_time), c.end.max(log_time));
        let offset = c.records.len() as u64;
        slot(&mut c.index, channel).push((log_time, offset));
        c.records.reserve(31 + data.len());
        c.records.push(op::MESSAGE);
        c.records
            .extend_from_slice(&(22 + data.len() as u64).to_le_bytes());
        c.records.extend_from_slice(&channel.to_le_bytes());
        c.records.extend_from_slice(&sequence.to_le_bytes());
        c.records.extend_from_slice(&log_time.to_le_bytes());
        c.records.extend_from_slice(&publish_time.to_le_bytes());
        c.records.extend_from_slice(data);
        *slot(&mut self.counts.messages, channel) += 1;
        let t = self.counts.time.get_or_insert((log_time, log_time));
        *t = (t.0.min(log_time), t.1.max(log_time));
    }

    /// Bytes handed to the file so far (the header, every closed chunk and record).
    pub fn position(&self) -> u64 {
        self.position
    }

    /// Bytes of records in the open chunk, not yet compressed.
    pub fn chunk_len(&self) -> u64 {
        self.chunk.records.len() as u64
    }

    /// Closes the open chunk, if it holds anything: compresses it, writes it and its message
    /// indexes, and flushes the file, so everything up to here survives the writer.
    pub fn close_chunk(&mut self) -> io::Result<()> {
        if self.chunk.records.is_empty() {
            return Ok(());
        }
        let mut compressed = std::mem::take(&mut self.compressed);
        compressed.clear();
        let c = &self.chunk;
        match self.compression {
            Compression::Zstd => {
                compressed.reserve(zstd::zstd_safe::compress_bound(c.records.len()));
                self.compressor
                    .compress_to_buffer(&c.records[..], &mut compressed)?;
            }
            Compression::Lz4 => {
                let mut e = lz4::EncoderBuilder::new().build(compressed)?;
                e.write_all(&c.records)?;
                let (done, result) = e.finish();
                result?;
                compressed = done;
            }
            Compression::None => compressed.extend_from_slice(&c.records),
        }
        let name = self.compression.chunk_name();
        let (size, packed) = (c.records.len() as u64, compressed.len() as u64);
        let mut head = Body::default();
        head.u64(c.start)
            .u64(c.end)
            .u64(size)
            .u32(crc32fast::hash(&c.records))
            .str(name)
            .u64(packed);
        let (start, end) = (c.start, c.end);
        let chunk_at = self.position;
        let chunk_length = 9 + head.0.len() as u64 + packed;
        let mut r = vec![op::CHUNK];
        r.extend_from_slice(&(chunk_length - 9).to_le_bytes());
        r.extend_from_slice(&head.0);
        self.emit(&r)?;
        self.emit(&compressed)?;
        self.compressed = compressed;
        let mut offsets = Body::default();
        let mut indexes = Vec::new();
        for (channel, entries) in (0u16..).zip(&self.chunk.index) {
            if entries.is_empty() {
                continue;
            }
            offsets
                .u16(channel)
                .u64(self.position + indexes.len() as u64);
            let mut idx = Body::default();
            idx.u16(channel).u32(16 * entries.len() as u32);
            for (t, at) in entries {
                idx.u64(*t).u64(*at);
            }
            record(&mut indexes, op::MESSAGE_INDEX, &idx.0);
        }
        self.emit(&indexes)?;
        self.out.flush()?;
        let mut ci = Body::default();
        ci.u64(start)
            .u64(end)
            .u64(chunk_at)
            .u64(chunk_length)
            .bytes32(&offsets.0)
            .u64(indexes.len() as u64)
            .str(name)
            .u64(packed)
            .u64(size);
        record(&mut self.chunk_indexes, op::CHUNK_INDEX, &ci.0);
        self.counts.chunks += 1;
        self.chunk.records.clear();
        self.chunk.index.iter_mut().for_each(Vec::clear);
        Ok(())
    }

    /// Writes an attachment.
    pub fn attach(&mut self, name: &str, media_type: &str, data: &[u8]) -> io::Result<()> {
        let mut body = Body::default();
        body.u64(0)
            .u64(0)
            .str(name)
            .str(media_type)
            .u64(data.len() as u64);
        body.0.extend_from_slice(data);
        let crc = crc32fast::hash(&body.0);
        body.u32(crc);
        let at = self.emit_record(op::ATTACHMENT, &body.0)?;
        let mut idx = Body::default();
        idx.u64(at)
            .u64(body.0.len() as u64 + 9)
            .u64(0)
            .u64(0)
            .u64(data.len() as u64)
            .str(name)
            .str(media_type);
        record(&mut self.attachment_indexes, op::ATTACHMENT_INDEX, &idx.0);
        self.counts.attachments += 1;
        Ok(())
    }

    /// Writes a metadata record.
    pub fn metadata(&mut self, name: &str, pairs: &BTreeMap<String, String>) -> io::Result<()> {
        let mut body = Body::default();
        body.str(name).string_map(pairs);
        let at = self.emit_record(op::METADATA, &body.0)?;
        let mut idx = Body::default();
        idx.u64(at).u64(body.0.len() as u64 + 9).str(name);
        record(&mut self.metadata_indexes, op::METADATA_INDEX, &idx.0);
        self.counts.metadata += 1;
        Ok(())
    }

    /// Finishes the file: the last chunk, data end, summary, summary offsets, footer, magic.
    /// Returns the writer and the file's size.
    pub fn finish(mut self) -> io::Result<(W, u64)> {
        self.close_chunk()?;
        let crc = self.data_crc.clone().finalize();
        self.emit_record(op::DATA_END, &Body::default().u32(crc).0)?;
        let summary_start = self.position;
        let mut summary = Vec::new();
        let mut offsets = Body::default();
        let stats = self.statistics();
        let groups: [(u8, &[u8]); 6] = [
            (op::SCHEMA, &self.schemas),
            (op::CHANNEL, &self.channels),
            (op::STATISTICS, &stats),
            (op::CHUNK_INDEX, &self.chunk_indexes),
            (op::ATTACHMENT_INDEX, &self.attachment_indexes),
            (op::METADATA_INDEX, &self.metadata_indexes),
        ];
        for (opcode, group) in groups {
            if !group.is_empty() {
                offsets
                    .u8(opcode)
                    .u64(summary_start + summary.len() as u64)
                    .u64(group.len() as u64);
                summary.extend_from_slice(group);
            }
        }
        let summary_offset_start = summary_start + summary.len() as u64;
        let mut o = offsets.0.chunks(17).fold(Vec::new(), |mut r, one| {
            record(&mut r, op::SUMMARY_OFFSET, one);
            r
        });
        summary.append(&mut o);
        let mut footer = Body::default();
        footer.u64(summary_start).u64(summary_offset_start);
        let mut tail = summary;
        tail.push(op::FOOTER);
        tail.extend_from_slice(&20u64.to_le_bytes());
        tail.extend_from_slice(&footer.0);
        let summary_crc = crc32fast::hash(&tail);
        tail.extend_from_slice(&summary_crc.to_le_bytes());
        tail.extend_from_slice(mcap::MAGIC);
        self.out.write_all(&tail)?;
        self.out.flush()?;
        let size = summary_start + tail.len() as u64;
        Ok((self.out, size))
    }

    /// The statistics record.
    fn statistics(&self) -> Vec<u8> {
        let c = &self.counts;
        let (start, end) = c.time.unwrap_or((0, 0));
        let mut map = Body::default();
        for (channel, n) in (0u16..).zip(&c.messages) {
            if *n > 0 {
                map.u16(channel).u64(*n);
            }
        }
        let mut body = Body::default();
        body.u64(c.messages.iter().sum())
            .u16(c.schemas)
            .u32(c.channels)
            .u32(c.attachments)
            .u32(c.metadata)
            .u32(c.chunks)
            .u64(start)
            .u64(end)
            .bytes32(&map.0);
        let mut r = Vec::new();
        record(&mut r, op::STATISTICS, &body.0);
        r
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Cursor;

    /// A message as written: channel, sequence, log time, body.
    type Sent = (u16, u32, u64, Vec<u8>);

    /// A file with two channels over several chunks, an attachment and two metadata records.
    fn file() -> (Vec<u8>, Vec<Sent>) {
        let mut w =
            McapOut::new(Cursor::new(Vec::new()), "hmas", "test", Compression::Zstd).unwrap();
        w.attach("scenario.toml", "application/toml", b"name = \"x\"")
            .unwrap();
        let meta = BTreeMap::from([("k".to_string(), "v".to_string())]);
        w.metadata("hmas", &meta).unwrap();
        let s = w
            .add_schema("hmas.State", "protobuf", b"descriptor")
            .unwrap();
        let (a, b) = (
            w.add_channel(s, "/a", "protobuf").unwrap(),
            w.add_channel(s, "/b", "protobuf").unwrap(),
        );
        let mut sent = Vec::new();
        for k in 0..1000u64 {
            let (ch, body) = if k % 3 == 0 {
                (b, vec![k as u8; 40])
            } else {
                (a, vec![1; 7])
            };
            let seq = sent.iter().filter(|m: &&Sent| m.0 == ch).count() as u32;
            w.message(ch, seq, k * 1000, k * 1000, &body);
            sent.push((ch, seq, k * 1000, body));
            if k % 300 == 299 {
                w.close_chunk().unwrap();
            }
        }
        w.metadata("hmas.run", &meta).unwrap();
        let (out, size) = w.finish().unwrap();
        let bytes = out.into_inner();
        assert_eq!(size, bytes.len() as u64);
        (bytes, sent)
    }

    #[test]
    fn the_mcap_crate_reads_every_message_with_every_crc_checked() {
        let (bytes, sent) = file();
        let read: Vec<Sent> = mcap::MessageStream::new_with_options(
            &bytes,
            mcap::read::Options::ValidateChunkCrcs.into(),
        )
        .unwrap()
        .map(|m| {
            let m = m.unwrap();
            (m.channel.id, m.sequence, m.log_time, m.data.into_owned())
        })
        .collect();
        assert_eq!(read, sent);
        let checked = mcap::sans_io::linear_reader::LinearReaderOptions::default()
            .with_validate_data_section_crc(true)
            .with_validate_summary_section_crc(true)
            .with_prevalidate_chunk_crcs(true);
        let mut r = mcap::sans_io::linear_reader::LinearReader::new_with_options(checked);
        let mut fed = 0;
        while let Some(e) = r.next_event() {
            if let mcap::sans_io::linear_reader::LinearReadEvent::ReadRequest(n) = e.unwrap() {
                let n = n.min(bytes.len() - fed);
                r.insert(n).copy_from_slice(&bytes[fed..fed + n]);
                r.notify_read(n);
                fed += n;
            }
        }
        assert_eq!(fed, bytes.len());
    }

    #[test]
    fn the_summary_and_indexes_point_at_what_is_there() {
        let (bytes, sent) = file();
        let summary = mcap::Summary::read(&bytes).unwrap().unwrap();
        let stats = summary.stats.clone().unwrap();
        assert_eq!(stats.message_count, 1000);
        assert_eq!(stats.chunk_count, 4);
        assert_eq!((stats.schema_count, stats.channel_count), (1, 2));
        assert_eq!((stats.attachment_count, stats.metadata_count), (1, 2));
        assert_eq!(
            (stats.message_start_time, stats.message_end_time),
            (0, 999_000)
        );
        assert_eq!(stats.channel_message_counts.values().sum::<u64>(), 1000);
        assert_eq!(summary.chunk_indexes.len(), 4);
        let mut found = 0;
        for ci in &summary.chunk_indexes {
            for (channel, entries) in summary.read_message_indexes(&bytes, ci).unwrap() {
                for e in entries {
                    let m = summary.seek_message(&bytes, ci, &e).unwrap();
                    assert_eq!(m.channel.id, channel.id);
                    assert_eq!(m.log_time, e.log_time);
                    assert!(sent
                        .iter()
                        .any(|s| s.0 == channel.id && s.2 == e.log_time && s.3[..] == m.data[..]));
                    found += 1;
                }
            }
        }
        assert_eq!(found, 1000);
        let a = &summary.attachment_indexes[0];
        let att = mcap::read::attachment(&bytes, a).unwrap();
        assert_eq!(
            (att.name.as_str(), &att.data[..]),
            ("scenario.toml", &b"name = \"x\""[..])
        );
        let names: Vec<String> = summary
            .metadata_indexes
            .iter()
            .map(|i| mcap::read::metadata(&bytes, i).unwrap().name)
            .collect();
        assert_eq!(names, ["hmas", "hmas.run"]);
    }
}
