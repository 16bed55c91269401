//! `hmas recover`: rebuilds a valid, indexed recording from a truncated or damaged one (a
//! writer killed mid-run, a copy cut short). Everything before the first record that cannot
//! be read is kept — the attachment, the metadata and every message of every whole chunk
//! whose CRC holds — and a closing record `hmas.run` is written from the messages if the
//! file had none.

use crate::read::{Contents, End, Recording, Stop};
use crate::schemas::{ENCODING, RUN_METADATA};
use crate::writer::{io_error, start, RunLog};
use crate::{Compression, Error, Result};
use std::collections::BTreeMap;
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
    let rec = Recording::open(broken).map_err(|e| match e {
        Error::Invalid { path, why } => Error::Invalid {
            path,
            why: format!("{why}; nothing to recover"),
        },
        e => e,
    })?;
    let outp = fixed.display().to_string();
    let err = io_error(&outp);
    let file = File::create(fixed).map_err(&err)?;
    let mut out = start(BufWriter::new(file), &outp, Compression::default())?;
    let mut ids: BTreeMap<u16, u16> = BTreeMap::new();
    let mut log = RunLog::default();
    let mut messages = 0;
    let mut contents = Contents::default();
    let stopped = rec.pass(End::Anywhere, &mut contents, |m| {
        let id = match ids.get(&m.header.channel_id) {
            Some(id) => *id,
            None => {
                let c = m.channel;
                let schema = out
                    .add_schema(&c.schema, &c.schema_encoding, &c.schema_data)
                    .map_err(&err)?;
                let id = out.add_channel(schema, &c.topic, ENCODING).map_err(&err)?;
                *ids.entry(m.header.channel_id).or_insert(id)
            }
        };
        log.observe_message(&m);
        let h = m.header;
        out.message(id, h.sequence, h.log_time, h.publish_time, m.data);
        messages += 1;
        if out.chunk_len() >= 1 << 20 {
            out.close_chunk().map_err(&err)?;
        }
        Ok(())
    });
    let stopped = match stopped {
        Ok(()) => None,
        Err(Stop::Damaged(why)) => Some(why),
        Err(Stop::Visitor(e)) => return Err(e),
    };
    for (old, c) in &contents.channels {
        if !ids.contains_key(old) {
            let schema = out
                .add_schema(&c.schema, &c.schema_encoding, &c.schema_data)
                .map_err(&err)?;
            out.add_channel(schema, &c.topic, ENCODING).map_err(&err)?;
        }
    }
    for (name, data) in &contents.attachments {
        out.attach(name, "application/toml", data).map_err(&err)?;
    }
    for (name, metadata) in &contents.metadata {
        out.metadata(name, metadata).map_err(&err)?;
    }
    if contents.metadata(RUN_METADATA).is_none() {
        let mut metadata = log.metadata();
        metadata.insert("recovered".into(), "true".into());
        out.metadata(RUN_METADATA, &metadata).map_err(&err)?;
    }
    out.finish().map_err(&err)?;
    Ok(Recovered {
        messages,
        attachments: contents.attachments.len() as u64,
        stopped,
    })
}
