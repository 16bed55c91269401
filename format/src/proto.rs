//! The protobuf messages of a recording — `hmas.State`, `hmas.Metrics`, `hmas.Event`,
//! `hmas.Latency` — generated at build time from `proto/hmas.proto` (see `build.rs`), and the
//! FileDescriptorSet that is the schema of every `hmas.*` channel. The field docs are the
//! `.proto` file's comments.
#![allow(missing_docs, clippy::all)]

include!(concat!(env!("OUT_DIR"), "/hmas.rs"));

/// The FileDescriptorSet of `proto/hmas.proto` (protobuf-encoded): the schema data of every
/// `hmas.*` channel.
pub const DESCRIPTORS: &[u8] = include_bytes!(concat!(env!("OUT_DIR"), "/hmas.fds"));
