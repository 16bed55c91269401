//! `replay info` without reading the data: the footer, the summary section (its CRC checked)
//! and the metadata records its index points at, a few seeks and reads whatever the file's
//! size. Every offset and length is checked against the file's size before it is used.

use super::{appended, check_magic, invalid};
use crate::schemas::{EXTERNAL_METADATA, METADATA, RUN_METADATA};
use crate::{Error, Result};
use mcap::records::{op, Record};
use std::collections::BTreeMap;
use std::fs::File;
use std::io::{Read, Seek, SeekFrom};
use std::path::Path;

/// Opcode and length that start every record.
const RECORD_HEAD: u64 = 9;
/// A footer record: its head, summary start, summary offset start, summary CRC.
const FOOTER: u64 = RECORD_HEAD + 20;

/// What `replay info` shows, read from the summary section and the metadata records only.
#[derive(Clone, Debug, PartialEq)]
pub struct Info {
    /// Messages per topic.
    pub channels: BTreeMap<String, u64>,
    /// The schema of each topic.
    pub schemas: BTreeMap<String, String>,
    /// First and last log time, ns.
    pub time_range: (u64, u64),
    /// The metadata record `hmas` (version, name, scenario hash, …) without the scenario text.
    pub hmas: BTreeMap<String, String>,
    /// The closing record `hmas.run` (ticks, events taken, final metrics), if the run finished.
    pub run: BTreeMap<String, String>,
    /// The record `hmas.external` as written (`agent:<I>` → its declaration as JSON; read it
    /// with [`crate::external::Declared::parse`]): empty when no agent of the run was external.
    pub external: BTreeMap<String, String>,
}

/// The file being read, named in errors.
struct Source {
    label: String,
    file: File,
    len: u64,
}

impl Source {
    fn io(&self, cause: std::io::Error) -> Error {
        Error::Io {
            path: self.label.clone(),
            cause,
        }
    }

    /// `len` bytes at `at`, once they are known to lie inside the file.
    fn read(&mut self, at: u64, len: u64, what: &str) -> Result<Vec<u8>> {
        if at.checked_add(len).is_none_or(|end| end > self.len) {
            return Err(invalid(
                &self.label,
                format!(
                    "{what} would lie at bytes {at}..{} of a {}-byte file; the file is damaged or truncated — `hmas recover` can rebuild it",
                    at.saturating_add(len),
                    self.len
                ),
            ));
        }
        let mut buf = vec![0u8; len as usize];
        self.file
            .seek(SeekFrom::Start(at))
            .map_err(|e| self.io(e))?;
        self.file.read_exact(&mut buf).map_err(|e| self.io(e))?;
        Ok(buf)
    }
}

/// Reads the summary of `path` with a few seeks, never scanning the data.
pub fn info(path: &Path) -> Result<Info> {
    let label = path.display().to_string();
    let file = File::open(path).map_err(|cause| Error::Io {
        path: label.clone(),
        cause,
    })?;
    let len = file
        .metadata()
        .map_err(|cause| Error::Io {
            path: label.clone(),
            cause,
        })?
        .len();
    let mut src = Source { label, file, len };
    let head = src.read(0, len.min(8), "the magic")?;
    check_magic(&src.label, &head, len)?;
    let summary = summary(&mut src)?;
    read_info(&mut src, &summary)
}

/// The records of the summary section, its CRC checked.
fn summary(src: &mut Source) -> Result<Vec<u8>> {
    let magic = mcap::MAGIC.len() as u64;
    let unfinished = |src: &Source, why: &str| {
        invalid(
            &src.label,
            format!(
                "{why}: the file is truncated or was never finished; `hmas recover` can rebuild it"
            ),
        )
    };
    if src.len < 2 * magic + FOOTER {
        return Err(unfinished(src, "is too short to hold a footer"));
    }
    let footer_at = src.len - magic - FOOTER;
    let tail = src.read(footer_at, FOOTER + magic, "the footer")?;
    if &tail[FOOTER as usize..] != mcap::MAGIC || tail[0] != op::FOOTER {
        if let Some(end) = closing_magic(src)? {
            return Err(invalid(
                &src.label,
                format!(
                    "the recording is truncated or damaged ({})",
                    appended(end, src.len)
                ),
            ));
        }
        return Err(unfinished(
            src,
            "does not end with a footer and the MCAP magic",
        ));
    }
    let field = |at: usize| u64::from_le_bytes(tail[at..at + 8].try_into().expect("8 bytes"));
    let (record_len, summary_start) = (field(1), field(9));
    let crc = u32::from_le_bytes(tail[25..29].try_into().expect("4 bytes"));
    if record_len != FOOTER - RECORD_HEAD {
        return Err(unfinished(src, "has a footer record of the wrong length"));
    }
    if summary_start == 0 {
        return Err(unfinished(src, "has no summary section"));
    }
    if summary_start < magic || summary_start > footer_at {
        return Err(invalid(
            &src.label,
            format!("the footer puts the summary at byte {summary_start}, outside the file's data; the file is damaged — `hmas recover` can rebuild it"),
        ));
    }
    let covered = src.read(
        summary_start,
        footer_at - summary_start + FOOTER - 4,
        "the summary",
    )?;
    if crc != 0 && crc32fast::hash(&covered) != crc {
        return Err(invalid(
            &src.label,
            "the summary section's CRC does not match its bytes: the file is damaged — `hmas recover` can rebuild it",
        ));
    }
    let mut records = covered;
    records.truncate((footer_at - summary_start) as usize);
    Ok(records)
}

/// How far back from the end of a file that does not end with the MCAP magic a reader looks
/// for its closing magic (something appended after a whole recording).
const APPENDED_WITHIN: u64 = 1 << 20;

/// Where a footer and the closing magic end, within [`APPENDED_WITHIN`] of the end of the
/// file, if they do: the file is a whole recording with bytes after it.
fn closing_magic(src: &mut Source) -> Result<Option<u64>> {
    let magic = mcap::MAGIC.len();
    let from = src.len.saturating_sub(APPENDED_WITHIN);
    let tail = src.read(from, src.len - from, "the end of the file")?;
    let footer = FOOTER as usize;
    let at = (footer..tail.len().saturating_sub(magic))
        .rev()
        .find(|&i| &tail[i..i + magic] == mcap::MAGIC && tail[i - footer] == op::FOOTER);
    Ok(at.map(|i| from + (i + magic) as u64))
}

/// The parsed records of `summary`, each length checked against what is left.
fn records<'a>(label: &str, mut summary: &'a [u8]) -> Result<Vec<Record<'a>>> {
    let mut out = Vec::new();
    while !summary.is_empty() {
        let bad = |why: String| invalid(label, format!("the summary section is damaged: {why}"));
        if summary.len() < RECORD_HEAD as usize {
            return Err(bad("it ends inside a record".into()));
        }
        let opcode = summary[0];
        let len = u64::from_le_bytes(summary[1..9].try_into().expect("8 bytes"));
        let rest = &summary[RECORD_HEAD as usize..];
        if len > rest.len() as u64 {
            return Err(bad(format!(
                "a record claims {len} bytes where {} are left",
                rest.len()
            )));
        }
        let (body, after) = rest.split_at(len as usize);
        out.push(mcap::parse_record(opcode, body).map_err(|e| bad(e.to_string()))?);
        summary = after;
    }
    Ok(out)
}

/// The figures of `summary`, and the metadata records it indexes.
fn read_info(src: &mut Source, summary: &[u8]) -> Result<Info> {
    let mut topics = BTreeMap::new();
    let mut schema_names = BTreeMap::new();
    let (mut stats, mut indexes) = (None, Vec::new());
    for r in records(&src.label, summary)? {
        match r {
            Record::Schema { header, .. } => {
                schema_names.insert(header.id, header.name);
            }
            Record::Channel(c) => {
                topics.insert(c.id, (c.topic, c.schema_id));
            }
            Record::Statistics(s) => stats = Some(s),
            Record::MetadataIndex(m) => indexes.push(m),
            _ => {}
        }
    }
    let stats = stats.ok_or_else(|| {
        invalid(
            &src.label,
            "the summary has no statistics record: not written by hmas",
        )
    })?;
    let count = |id: &u16| stats.channel_message_counts.get(id).copied().unwrap_or(0);
    let channels = topics
        .iter()
        .map(|(id, (topic, _))| (topic.clone(), count(id)))
        .collect();
    let schemas = topics
        .values()
        .map(|(topic, schema)| {
            let name = schema_names.get(schema).cloned().unwrap_or_default();
            (topic.clone(), name)
        })
        .collect();
    let mut metadata = BTreeMap::new();
    for idx in indexes {
        let at = format!("the metadata record `{}`", idx.name);
        let bytes = src.read(idx.offset, idx.length, &at)?;
        match records(&src.label, &bytes)?.pop() {
            Some(Record::Metadata(m)) => {
                metadata.insert(m.name, m.metadata);
            }
            _ => {
                return Err(invalid(
                    &src.label,
                    format!("the summary's index points at no metadata record for {at}"),
                ))
            }
        }
    }
    let mut hmas = metadata.remove(METADATA).ok_or_else(|| {
        invalid(
            &src.label,
            "has no `hmas` metadata record: not an hmas recording",
        )
    })?;
    hmas.remove("scenario");
    Ok(Info {
        channels,
        schemas,
        time_range: (stats.message_start_time, stats.message_end_time),
        hmas,
        run: metadata.remove(RUN_METADATA).unwrap_or_default(),
        external: metadata.remove(EXTERNAL_METADATA).unwrap_or_default(),
    })
}
