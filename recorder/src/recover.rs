//! `hmas recover`: rebuilds a valid, indexed recording from a truncated one (a writer killed
//! mid-run, a copy cut short). Everything up to the first record that cannot be read is kept:
//! the attachment, the metadata and every message of every complete chunk.

use crate::writer::{write_options, RunLog};
use crate::{Error, Result};
use mcap::read::{ChunkFlattener, Options};
use mcap::records::{MessageHeader, Record};
use std::collections::{BTreeMap, HashMap};
use std::fs::File;
use std::io::BufWriter;
use std::path::Path;

/// What recovery kept.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Recovered {
    /// Messages kept.
    pub messages: u64,
    /// Attachments kept.
    pub attachments: u64,
    /// Why reading stopped early, if it did (the damage).
    pub stopped: Option<String>,
}

/// Reads what it can of `broken` and writes it, indexed and finished, to `fixed`.
pub fn recover(broken: &Path, fixed: &Path) -> Result<Recovered> {
    let (inp, outp) = (broken.display().to_string(), fixed.display().to_string());
    let bytes = std::fs::read(broken).map_err(|source| Error::Io {
        path: inp.clone(),
        source,
    })?;
    if !bytes.starts_with(mcap::MAGIC) {
        return Err(Error::Invalid {
            path: inp,
            why:
                "not an MCAP file (it does not start with the MCAP magic bytes); nothing to recover"
                    .into(),
        });
    }
    let mcap_err = |what: &'static str| {
        let path = outp.clone();
        move |source| Error::Mcap {
            path,
            what: what.into(),
            source,
        }
    };
    let file = File::create(fixed).map_err(|source| Error::Io {
        path: outp.clone(),
        source,
    })?;
    let mut out = write_options()
        .create(BufWriter::new(file))
        .map_err(mcap_err("starting the file"))?;
    let records = ChunkFlattener::new_with_options(&bytes, Options::IgnoreEndMagic.into())
        .map_err(|e| Error::Invalid {
            path: inp.clone(),
            why: format!("cannot start reading: {e}"),
        })?;
    let mut kept = Recovered {
        messages: 0,
        attachments: 0,
        stopped: None,
    };
    let mut schemas: HashMap<u16, u16> = HashMap::new();
    let mut channels: HashMap<u16, (u16, String)> = HashMap::new();
    let mut log = RunLog::default();
    let mut has_run = false;
    for record in records {
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                kept.stopped = Some(e.to_string());
                break;
            }
        };
        match record {
            Record::Schema { header, data } => {
                let id = out
                    .add_schema(&header.name, &header.encoding, &data)
                    .map_err(mcap_err("adding a schema"))?;
                schemas.insert(header.id, id);
            }
            Record::Channel(c) => {
                let schema = schemas.get(&c.schema_id).copied().unwrap_or(0);
                let id = out
                    .add_channel(schema, &c.topic, &c.message_encoding, &c.metadata)
                    .map_err(mcap_err("adding a channel"))?;
                channels.insert(c.id, (id, c.topic));
            }
            Record::Message { header, data } => {
                let Some((id, topic)) = channels.get(&header.channel_id) else {
                    continue;
                };
                log.observe(topic, &data);
                let h = MessageHeader {
                    channel_id: *id,
                    ..header
                };
                out.write_to_known_channel(&h, &data)
                    .map_err(mcap_err("writing a message"))?;
                kept.messages += 1;
            }
            Record::Attachment { header, data, .. } => {
                let a = mcap::Attachment {
                    log_time: header.log_time,
                    create_time: header.create_time,
                    name: header.name,
                    media_type: header.media_type,
                    data,
                };
                out.attach(&a).map_err(mcap_err("writing an attachment"))?;
                kept.attachments += 1;
            }
            Record::Metadata(m) => {
                has_run |= m.name == crate::read::RUN_METADATA;
                out.write_metadata(&m)
                    .map_err(mcap_err("writing metadata"))?;
            }
            _ => {}
        }
    }
    if !has_run {
        let run = mcap::records::Metadata {
            name: crate::read::RUN_METADATA.into(),
            metadata: with_note(log.metadata()),
        };
        out.write_metadata(&run)
            .map_err(mcap_err("writing the run summary"))?;
    }
    out.finish().map_err(mcap_err("finishing the file"))?;
    Ok(kept)
}

fn with_note(mut m: BTreeMap<String, String>) -> BTreeMap<String, String> {
    m.insert("recovered".into(), "true".into());
    m
}
