#!/usr/bin/env node
// Checks an hmas recording (MCAP with protobuf messages) the way Lichtblick and Foxglove read
// one: with nothing but the file — the FileDescriptorSet in each channel's schema record,
// decoded by protobufjs as Lichtblick's parseProtobufSchema does (lichtblick.mjs) — and with
// the official TypeScript MCAP library (@mcap/core).
//
//     node check_recording.mjs FILE.mcap [--scenario SCENARIO.toml]
//
// Two passes over the file, both with CRC validation:
//
// * A linear pass with McapStreamReader from the magic to the footer and closing magic (a
//   truncated file fails here); every chunk must have the compression asked for (zstd unless
//   said: `hmas --compression` writes zstd, lz4 or none, "" in the file); on every channel, log times must not
//   decrease in file order; the data-section CRC (DataEnd) is checked too.
// * An indexed pass with McapIndexedReader (summary CRC, chunk indexes, message indexes,
//   readMessages/readAttachments/readMetadata as Lichtblick's indexed source uses them).
//
// For every channel: message encoding and schema encoding `protobuf`; the schema data decodes
// as a google.protobuf.FileDescriptorSet that is self-contained (every import is in it) and
// defines a message with the schema's full name, which is the one its topic calls for. Every
// message decodes with Lichtblick's deserializer, has no field the schema does not know (the
// wire bytes are walked field by field, nested messages included) and re-encodes to the same
// bytes. Both passes see the same messages. Per-channel counts, and the other counts and the
// time range of the summary statistics, match what was read.
//
// On /hmas/state, /hmas/metrics and /hmas/events: log_time == publish_time == round(t * 1e9),
// ticks increase, t == tick * dt. State: agents 1..N in order (N as in the scenario), x/u/w/coupling of
// one dimension (2 or 3, the scenario's dim) throughout. Metrics: min_clearance absent
// (undefined after decoding, not 0) exactly when the scenario has no [[obstacles]],
// min_separation absent exactly with one agent. The attachment scenario.toml and the metadata
// record `hmas` (version, name, scenario_sha256, scenario, record_every, scene_hz) agree: the
// SHA-256 of the attachment's bytes, the text, the name; with --scenario, the attachment is
// that file's bytes.
//
// Prints `checked N messages on K channels` and exits 0, or prints the problems and exits 1.
// The tests import checkRecording() from here.

import { createHash } from "node:crypto";
import fs from "node:fs/promises";
import path from "node:path";
import { pathToFileURL } from "node:url";
import { crc32 } from "node:zlib";

import { McapIndexedReader, McapStreamReader } from "@mcap/core";

import { loadDecompressHandlers, parseChannel, protobufjs } from "./lichtblick.mjs";

/** Topic -> schema name, for the channels every recording has (/hmas/events may be empty). */
export const REQUIRED_CHANNELS = {
  "/hmas/state": "hmas.State",
  "/hmas/metrics": "hmas.Metrics",
  "/hmas/events": "hmas.Event",
  "/foxglove/scene": "foxglove.SceneUpdate",
};
/** Channels a recording may have. */
export const OPTIONAL_CHANNELS = { "/hmas/latency": "hmas.Latency" };
const NON_EMPTY = ["/hmas/state", "/hmas/metrics", "/foxglove/scene"];
/** Channels whose messages carry the simulated time `t`. */
const TIMED = ["/hmas/state", "/hmas/metrics", "/hmas/events"];
const ATTACHMENT = "scenario.toml";
const METADATA = "hmas";
const METADATA_KEYS = ["version", "name", "scenario_sha256", "scenario", "record_every", "scene_hz"];
const EVENT_CAUSES = new Set(["time", "guard", "external", "fault"]);
const EVENT_OUTCOMES = new Set(["taken", "refused", "deferred", "noted"]);
// What the supervisor of `hmas run` does about a fault (cause fault, outcome noted).
const FAULT_ACTIONS = new Set(["stop", "hold", "resume", "restart"]);
const MAX_PROBLEMS = 40;
const STREAM_PIECE = 256 * 1024; // bytes handed to the stream reader at a time

class Problems {
  list = [];
  count = 0;
  add(text) {
    this.count += 1;
    if (this.list.length < MAX_PROBLEMS) this.list.push(text);
  }
}

/** Lichtblick's BlobReadable, on a file. */
class FileReadable {
  constructor(handle, size) {
    this.handle = handle;
    this.fileSize = size;
  }
  async size() {
    return BigInt(this.fileSize);
  }
  async read(offset, size) {
    if (offset + size > BigInt(this.fileSize)) {
      throw new Error(`read of ${size} bytes at ${offset} is past the end (${this.fileSize} bytes)`);
    }
    const buffer = new Uint8Array(Number(size));
    const { bytesRead } = await this.handle.read(buffer, 0, buffer.length, Number(offset));
    if (bytesRead !== buffer.length) throw new Error(`short read at ${offset}`);
    return buffer;
  }
}

// --- the scenario text (no TOML library: the few facts the checks need) --------------------

/** dim, dt, name (top-level keys), agent count and whether there is an obstacle. */
export function scenarioFacts(text) {
  const lines = text.split(/\r?\n/);
  const firstTable = lines.findIndex((l) => /^\s*\[/.test(l));
  const top = (firstTable < 0 ? lines : lines.slice(0, firstTable)).join("\n");
  const key = (k) => new RegExp(`^\\s*${k}\\s*=\\s*(.+?)\\s*(#.*)?$`, "m").exec(top)?.[1];
  const num = (k) => (key(k) === undefined ? undefined : Number(key(k)));
  const str = key("name")?.match(/^"(.*)"$/)?.[1];
  const agents = lines.filter((l) => /^\s*\[\[agents\]\]\s*(#.*)?$/.test(l)).length;
  return {
    dim: num("dim"),
    dt: num("dt"),
    name: str,
    agents: agents > 0 ? agents : undefined,
    hasObstacles: lines.some((l) => /^\s*\[\[obstacles\]\]\s*(#.*)?$/.test(l)),
  };
}

// --- schemas ---------------------------------------------------------------------------------

/** Full names (no leading dot) of every message type a FileDescriptorSet defines. */
function messageNames(fds) {
  const names = new Set();
  const walk = (prefix, types) => {
    for (const t of types ?? []) {
      const full = prefix ? `${prefix}.${t.name}` : t.name;
      names.add(full);
      walk(full, t.nestedType);
    }
  };
  for (const file of fds.file) walk(file.package ?? "", file.messageType);
  return names;
}

/** Problems of a schema record as a FileDescriptorSet, apart from what Lichtblick does. */
function checkDescriptorSet(where, schema, problems) {
  let fds;
  try {
    fds = protobufjs.descriptor.FileDescriptorSet.decode(schema.data);
  } catch (err) {
    problems.add(`${where}: schema data is not a FileDescriptorSet: ${err.message}`);
    return;
  }
  if (fds.file.length === 0) {
    problems.add(`${where}: schema's FileDescriptorSet has no file`);
    return;
  }
  const files = new Set(fds.file.map((f) => f.name));
  for (const f of fds.file) {
    for (const dep of f.dependency ?? []) {
      if (!files.has(dep)) problems.add(`${where}: ${f.name} imports ${dep}, which the set lacks`);
    }
  }
  if (!messageNames(fds).has(schema.name)) {
    problems.add(`${where}: schema's FileDescriptorSet defines no message ${schema.name}`);
  }
}

// --- wire-level checks -----------------------------------------------------------------------

const WIRE = protobufjs.types.basic; // scalar type -> wire type

/**
 * Fields on the wire that the type does not define, or with a wire type that does not fit it
 * (protobufjs skips the former silently and misreads the latter), nested messages included.
 */
function wireProblems(type, reader, end, at, out) {
  while (reader.pos < end) {
    const tag = reader.uint32();
    const number = tag >>> 3;
    const wireType = tag & 7;
    const field = type.fieldsById[number];
    if (field === undefined) {
      out.push(`${at}: field ${number} (wire type ${wireType}) is not in ${type.fullName.slice(1)}`);
      reader.skipType(wireType);
      continue;
    }
    const name = `${at}.${field.name}`;
    if (field.map) {
      if (wireType !== 2) out.push(`${name}: map entry with wire type ${wireType}`);
      reader.skipType(wireType);
    } else if (field.resolvedType instanceof protobufjs.Type) {
      if (wireType !== 2) {
        out.push(`${name}: message field with wire type ${wireType}`);
        reader.skipType(wireType);
        continue;
      }
      const length = reader.uint32();
      const subEnd = reader.pos + length;
      if (subEnd > end) {
        out.push(`${name}: length ${length} runs past its message`);
        return;
      }
      wireProblems(field.resolvedType, reader, subEnd, name, out);
      reader.pos = subEnd;
    } else {
      const expected = field.resolvedType instanceof protobufjs.Enum ? 0 : WIRE[field.type];
      const packed = field.repeated && wireType === 2 && protobufjs.types.packed[field.type] !== undefined;
      if (wireType !== expected && !packed) {
        out.push(`${name}: ${field.type} field with wire type ${wireType} (expected ${expected})`);
      }
      reader.skipType(wireType);
    }
    if (reader.pos > end) {
      out.push(`${name}: runs past its message`);
      return;
    }
  }
}

function equalBytes(a, b) {
  if (a.length !== b.length) return false;
  for (let i = 0; i < a.length; i++) if (a[i] !== b[i]) return false;
  return true;
}

/** Order-independent digest of a channel's messages (sum of per-message SHA-256). */
function messageDigest(message) {
  const h = createHash("sha256");
  const head = Buffer.alloc(16);
  head.writeBigUInt64LE(message.logTime, 0);
  head.writeBigUInt64LE(message.publishTime, 8);
  h.update(head);
  h.update(message.data);
  return BigInt(`0x${h.digest("hex")}`);
}

// --- per-topic checks of decoded messages ----------------------------------------------------

function timeNs(t) {
  return BigInt(Math.round(t * 1e9));
}

class TopicChecks {
  constructor(problems, scenario) {
    this.problems = problems;
    this.scenario = scenario; // scenarioFacts of the recording's scenario text, or undefined
    this.lastTick = new Map();
    this.stateShape = undefined; // {n, dim} of the first state
  }

  check(topic, value, message) {
    if (!TIMED.includes(topic)) return;
    const p = this.problems;
    const where = `${topic} tick ${value.tick}`;
    if (typeof value.tick !== "bigint") p.add(`${where}: tick decodes as ${typeof value.tick}, not bigint`);
    if (typeof value.t !== "number" || !Number.isFinite(value.t)) {
      p.add(`${where}: t is ${value.t}`);
      return;
    }
    const expected = timeNs(value.t);
    if (message.logTime !== expected) {
      p.add(`${where}: log_time ${message.logTime} != round(t * 1e9) = ${expected}`);
    }
    if (message.publishTime !== message.logTime) {
      p.add(`${where}: publish_time ${message.publishTime} != log_time ${message.logTime}`);
    }
    const dt = this.scenario?.dt;
    if (dt !== undefined && Number.isFinite(dt)) {
      const want = Number(value.tick) * dt;
      if (Math.abs(value.t - want) > 1e-9 * Math.max(1, Math.abs(want))) {
        p.add(`${where}: t = ${value.t} but tick × dt = ${want}`);
      }
    }
    if (topic !== "/hmas/events") {
      const last = this.lastTick.get(topic);
      if (last !== undefined && value.tick <= last) p.add(`${where}: tick does not increase (after ${last})`);
      this.lastTick.set(topic, value.tick);
    }
    if (topic === "/hmas/state") this.checkState(where, value);
    else if (topic === "/hmas/metrics") this.checkMetrics(where, value);
    else this.checkEvent(where, value);
  }

  checkState(where, value) {
    const p = this.problems;
    const agents = value.agents;
    if (!Array.isArray(agents) || agents.length === 0) {
      p.add(`${where}: no agents`);
      return;
    }
    const ids = agents.map((a) => a.id);
    if (!ids.every((id, i) => id === i + 1)) p.add(`${where}: agent ids ${ids.join(",")}, expected 1..${ids.length}`);
    const n = this.scenario?.agents;
    if (n !== undefined && agents.length !== n) p.add(`${where}: ${agents.length} agents, the scenario has ${n}`);
    const dim = agents[0].x?.length;
    if (dim !== 2 && dim !== 3) p.add(`${where}: agent 1's x has ${dim} components (not 2 or 3)`);
    if (this.scenario?.dim !== undefined && dim !== this.scenario.dim) {
      p.add(`${where}: dimension ${dim}, the scenario's dim is ${this.scenario.dim}`);
    }
    for (const a of agents) {
      for (const k of ["x", "u", "w", "coupling"]) {
        if (!Array.isArray(a[k]) || a[k].length !== dim) {
          p.add(`${where}: agent ${a.id}'s ${k} has ${a[k]?.length} components, x has ${dim}`);
        } else if (!a[k].every(Number.isFinite)) {
          p.add(`${where}: agent ${a.id}'s ${k} is not finite: ${a[k]}`);
        }
      }
    }
    if (this.stateShape === undefined) this.stateShape = { n: agents.length, dim };
    else if (this.stateShape.n !== agents.length || this.stateShape.dim !== dim) {
      p.add(`${where}: ${agents.length} agents in ${dim}D, the first state had ${this.stateShape.n} in ${this.stateShape.dim}D`);
    }
    for (const k of ["formation", "coupling"]) {
      if (typeof value[k] !== "string" || value[k] === "") p.add(`${where}: ${k} is ${JSON.stringify(value[k])}`);
    }
  }

  checkMetrics(where, value) {
    const p = this.problems;
    for (const k of ["phi", "e", "e_abs"]) {
      if (typeof value[k] !== "number") p.add(`${where}: ${k} is ${value[k]}`);
    }
    if (this.scenario !== undefined) {
      const { hasObstacles } = this.scenario;
      if (hasObstacles && typeof value.min_clearance !== "number") {
        p.add(`${where}: min_clearance is ${value.min_clearance}, the scenario has obstacles`);
      }
      if (!hasObstacles && "min_clearance" in value) {
        p.add(`${where}: min_clearance is ${value.min_clearance}, the scenario has no obstacle (it must be absent)`);
      }
      const n = this.scenario.agents ?? this.stateShape?.n;
      if (n !== undefined) {
        if (n >= 2 && typeof value.min_separation !== "number") {
          p.add(`${where}: min_separation is ${value.min_separation} with ${n} agents`);
        }
        if (n < 2 && "min_separation" in value) p.add(`${where}: min_separation present with one agent`);
      }
    }
    if (typeof value.penetrations !== "number") p.add(`${where}: penetrations is ${value.penetrations}`);
  }

  checkEvent(where, value) {
    const p = this.problems;
    if (!value.event) p.add(`${where}: event has no label`);
    if (!EVENT_CAUSES.has(value.cause)) p.add(`${where}: cause ${JSON.stringify(value.cause)}`);
    if (!EVENT_OUTCOMES.has(value.outcome)) p.add(`${where}: outcome ${JSON.stringify(value.outcome)}`);
    if (value.outcome === "refused" && value.to !== "") p.add(`${where}: refused, yet to = ${JSON.stringify(value.to)}`);
    if ((value.cause === "fault") !== (value.outcome === "noted")) p.add(`${where}: cause ${value.cause} with outcome ${value.outcome}`);
    if (value.cause === "fault" && (!FAULT_ACTIONS.has(value.event) || value.to !== "")) p.add(`${where}: fault event ${JSON.stringify(value.event)} to ${JSON.stringify(value.to)}`);
  }
}

// --- the check -------------------------------------------------------------------------------

/**
 * Checks one recording. Returns a report: { file, messages, channels, counts (topic ->
 * messages), schemas (topic -> schema name), metadata (the `hmas` record as an object),
 * attachment (bytes), first/last (topic -> first/last decoded message, as Lichtblick shows
 * it), chunks, compressions, problems (strings), problemCount, ok }.
 */
export async function checkRecording(file, { scenario: scenarioFile, compression = "zstd" } = {}) {
  const problems = new Problems();
  const report = {
    file,
    messages: 0,
    channels: 0,
    counts: {},
    schemas: {},
    metadata: undefined,
    attachment: undefined,
    first: {},
    last: {},
    chunks: 0,
    compressions: new Set(),
  };
  const bytes = new Uint8Array(await fs.readFile(file));
  const scenarioBytes = scenarioFile === undefined ? undefined : new Uint8Array(await fs.readFile(scenarioFile));
  const decompressHandlers = await loadDecompressHandlers();

  const stream = streamPass(bytes, decompressHandlers, problems, compression);
  report.compressions = stream.compressions;
  report.chunks = stream.chunks;

  const handle = await fs.open(file, "r");
  try {
    await indexedPass(new FileReadable(handle, bytes.length), bytes, decompressHandlers, stream, scenarioBytes, problems, report, compression);
  } finally {
    await handle.close();
  }
  report.problems = problems.list;
  report.problemCount = problems.count;
  report.ok = problems.count === 0;
  return report;
}

/** Lichtblick's parseChannel for a channel, with the extra schema checks; undefined if it fails. */
function openChannel(channel, schema, problems) {
  const where = `channel ${channel.id} (${channel.topic})`;
  const want = REQUIRED_CHANNELS[channel.topic] ?? OPTIONAL_CHANNELS[channel.topic];
  if (want === undefined) problems.add(`${where}: not a topic of an hmas recording`);
  if (channel.messageEncoding !== "protobuf") {
    problems.add(`${where}: message encoding ${JSON.stringify(channel.messageEncoding)}, not "protobuf"`);
  }
  if (schema === undefined) {
    problems.add(`${where}: no schema (schema id ${channel.schemaId})`);
    return undefined;
  }
  if (schema.encoding !== "protobuf") {
    problems.add(`${where}: schema encoding ${JSON.stringify(schema.encoding)}, not "protobuf"`);
  }
  if (want !== undefined && schema.name !== want) problems.add(`${where}: schema ${schema.name}, expected ${want}`);
  checkDescriptorSet(where, schema, problems);
  try {
    return parseChannel({ messageEncoding: channel.messageEncoding, schema });
  } catch (err) {
    problems.add(`${where}: Lichtblick would fail on this channel: ${err.message}`);
    return undefined;
  }
}

/** Decodes one message as Lichtblick does, and checks its wire bytes; the value or undefined. */
function decodeMessage(where, parsed, message, problems) {
  let value;
  try {
    value = parsed.deserialize(message.data);
  } catch (err) {
    problems.add(`${where}: does not decode: ${err.message}`);
    return undefined;
  }
  const wire = [];
  try {
    wireProblems(parsed.rootType, protobufjs.Reader.create(message.data), message.data.length, parsed.rootType.name, wire);
  } catch (err) {
    wire.push(`wire walk failed: ${err.message}`);
  }
  for (const w of wire.slice(0, 3)) problems.add(`${where}: ${w}`);
  if (wire.length === 0) {
    const again = parsed.rootType.encode(parsed.rootType.decode(message.data)).finish();
    if (!equalBytes(again, message.data)) {
      problems.add(`${where}: re-encodes to ${again.length} bytes, not the ${message.data.length} read (fields the schema does not account for)`);
    }
  }
  return value;
}

function streamPass(bytes, decompressHandlers, problems, compression) {
  const out = {
    schemas: new Map(),
    channels: new Map(),
    counts: new Map(), // channel id -> messages
    digests: new Map(), // channel id -> digest
    attachments: [],
    metadata: [],
    chunks: 0,
    compressions: new Set(),
    dataEnd: undefined,
    footer: undefined,
    complete: false,
  };
  const parsedById = new Map();
  const lastLogTime = new Map();
  const reader = new McapStreamReader({ decompressHandlers, validateCrcs: true, includeChunks: true });
  const fail = (err) => problems.add(`streaming read (McapStreamReader): ${err.message}`);
  try {
    for (let offset = 0; offset < bytes.length; offset += STREAM_PIECE) {
      reader.append(bytes.subarray(offset, Math.min(bytes.length, offset + STREAM_PIECE)));
      for (let record; (record = reader.nextRecord()); ) {
        switch (record.type) {
          case "Schema": {
            const prev = out.schemas.get(record.id);
            if (prev && (prev.name !== record.name || !equalBytes(prev.data, record.data))) {
              problems.add(`streaming read: differing schemas for id ${record.id}`);
            }
            out.schemas.set(record.id, record);
            break;
          }
          case "Channel": {
            if (out.channels.has(record.id)) break;
            out.channels.set(record.id, record);
            const schema = record.schemaId === 0 ? undefined : out.schemas.get(record.schemaId);
            const where = `channel ${record.id} (${record.topic})`;
            if (record.schemaId !== 0 && schema === undefined) {
              problems.add(`streaming read: ${where} comes before its schema ${record.schemaId}`);
              break;
            }
            // Lichtblick's unindexed source parses the channel here; the indexed pass reports
            // why it fails, so only the success matters.
            try {
              parsedById.set(record.id, parseChannel({ messageEncoding: record.messageEncoding, schema }));
            } catch {
              // reported by the indexed pass
            }
            break;
          }
          case "Message": {
            const channel = out.channels.get(record.channelId);
            if (channel === undefined) {
              problems.add(`streaming read: message on channel ${record.channelId} before the channel`);
              break;
            }
            out.counts.set(record.channelId, (out.counts.get(record.channelId) ?? 0) + 1);
            out.digests.set(record.channelId, (out.digests.get(record.channelId) ?? 0n) + messageDigest(record));
            const last = lastLogTime.get(record.channelId);
            if (last !== undefined && record.logTime < last) {
              problems.add(`${channel.topic}: log_time ${record.logTime} after ${last} in file order`);
            }
            lastLogTime.set(record.channelId, record.logTime);
            const parsed = parsedById.get(record.channelId);
            if (parsed !== undefined) {
              try {
                parsed.deserialize(record.data);
              } catch (err) {
                problems.add(`streaming read: ${channel.topic} message at log_time ${record.logTime} does not decode: ${err.message}`);
              }
            }
            break;
          }
          case "Chunk":
            out.chunks += 1;
            out.compressions.add(record.compression);
            break;
          case "Attachment":
            out.attachments.push(record);
            break;
          case "Metadata":
            out.metadata.push(record);
            break;
          case "DataEnd":
            out.dataEnd = record;
            break;
          case "Footer":
            out.footer = record;
            break;
          default:
            break;
        }
      }
    }
    out.complete = reader.done();
    if (!out.complete) {
      problems.add(`streaming read: the file ends before its footer and closing magic (${reader.bytesRemaining()} bytes left unparsed; truncated?)`);
    }
  } catch (err) {
    fail(err);
  }
  for (const c of out.compressions) {
    if (c !== compression) problems.add(`chunk compression ${JSON.stringify(c)}, expected ${JSON.stringify(compression)}`);
  }
  if (out.complete && out.chunks === 0) problems.add("the file has no chunk");
  return out;
}

async function indexedPass(readable, bytes, decompressHandlers, stream, scenarioBytes, problems, report, compression) {
  let reader;
  try {
    reader = await McapIndexedReader.Initialize({ readable, decompressHandlers });
  } catch (err) {
    problems.add(`indexed read (McapIndexedReader): ${err.message}`);
    return;
  }
  if (reader.footer.summaryCrc === 0) problems.add("the footer has no summary CRC");
  if (reader.chunkIndexes.length === 0) problems.add("the summary has no chunk index");
  if (reader.statistics === undefined) problems.add("the summary has no statistics");
  if (reader.attachmentIndexes.length === 0) problems.add("the summary has no attachment index");
  if (reader.metadataIndexes.length === 0) problems.add("the summary has no metadata index");
  for (const ci of reader.chunkIndexes) {
    if (ci.compression !== compression) problems.add(`chunk at ${ci.chunkStartOffset}: compression ${JSON.stringify(ci.compression)}, expected ${JSON.stringify(compression)}`);
  }
  // Data-section CRC: every byte before the DataEnd record.
  if (reader.dataSectionCrc !== undefined && reader.dataSectionCrc !== 0) {
    const crc = crc32(bytes.subarray(0, Number(reader.dataEndOffset)));
    if (crc !== reader.dataSectionCrc) problems.add(`data section CRC ${crc} != ${reader.dataSectionCrc} in DataEnd`);
  } else {
    problems.add("DataEnd has no data section CRC");
  }

  // Metadata and attachment first: the checks of the messages need the scenario text.
  const metadataRecords = [];
  try {
    for await (const m of reader.readMetadata()) metadataRecords.push(m);
  } catch (err) {
    problems.add(`readMetadata: ${err.message}`);
  }
  const attachments = [];
  try {
    for await (const a of reader.readAttachments({ validateCrcs: true })) attachments.push(a);
  } catch (err) {
    problems.add(`readAttachments: ${err.message}`);
  }
  const scenarioText = checkMetadata(metadataRecords, attachments, scenarioBytes, problems, report);
  const facts = scenarioText === undefined ? undefined : scenarioFacts(scenarioText);

  // Channels, as Lichtblick's indexed source opens them.
  const parsedById = new Map();
  const topics = new Set();
  for (const channel of reader.channelsById.values()) {
    if (topics.has(channel.topic)) problems.add(`two channels on ${channel.topic}`);
    topics.add(channel.topic);
    const schema = reader.schemasById.get(channel.schemaId);
    report.schemas[channel.topic] = schema?.name;
    const parsed = openChannel(channel, schema, problems);
    if (parsed !== undefined) parsedById.set(channel.id, parsed);
  }
  for (const topic of Object.keys(REQUIRED_CHANNELS)) {
    if (!topics.has(topic)) problems.add(`no channel ${topic}`);
  }

  const counts = new Map();
  const digests = new Map();
  const checks = new TopicChecks(problems, facts);
  let total = 0;
  let minTime;
  let maxTime;
  try {
    for await (const message of reader.readMessages({ validateCrcs: true })) {
      total += 1;
      counts.set(message.channelId, (counts.get(message.channelId) ?? 0) + 1);
      digests.set(message.channelId, (digests.get(message.channelId) ?? 0n) + messageDigest(message));
      if (minTime === undefined || message.logTime < minTime) minTime = message.logTime;
      if (maxTime === undefined || message.logTime > maxTime) maxTime = message.logTime;
      const channel = reader.channelsById.get(message.channelId);
      const parsed = parsedById.get(message.channelId);
      if (channel === undefined || parsed === undefined) continue;
      const where = `${channel.topic} message at log_time ${message.logTime}`;
      const value = decodeMessage(where, parsed, message, problems);
      if (value === undefined) continue;
      report.first[channel.topic] ??= value;
      report.last[channel.topic] = value;
      checks.check(channel.topic, value, message);
    }
  } catch (err) {
    problems.add(`readMessages: ${err.message}`);
  }

  // Counts: summary statistics, the two passes.
  const stats = reader.statistics;
  for (const channel of reader.channelsById.values()) {
    const n = counts.get(channel.id) ?? 0;
    report.counts[channel.topic] = n;
    if (stats !== undefined) {
      // A channel without messages may be left out of channel_message_counts.
      const s = stats.channelMessageCounts.get(channel.id) ?? 0n;
      if (s !== BigInt(n)) problems.add(`${channel.topic}: ${n} messages read, the statistics say ${s}`);
    }
    if (stream.complete) {
      const ns = stream.counts.get(channel.id) ?? 0;
      if (ns !== n) problems.add(`${channel.topic}: ${n} messages in the indexed read, ${ns} in the streaming read`);
      else if ((stream.digests.get(channel.id) ?? 0n) !== (digests.get(channel.id) ?? 0n)) {
        problems.add(`${channel.topic}: the indexed and the streaming read see different messages`);
      }
    }
  }
  for (const topic of NON_EMPTY) {
    if (topics.has(topic) && !report.counts[topic]) problems.add(`${topic} has no message`);
  }
  if (stream.complete && stream.channels.size !== reader.channelsById.size) {
    problems.add(`${stream.channels.size} channels in the data section, ${reader.channelsById.size} in the summary`);
  }
  if (stats !== undefined) {
    const want = [
      ["messageCount", BigInt(total)],
      ["channelCount", reader.channelsById.size],
      ["schemaCount", reader.schemasById.size],
      ["attachmentCount", attachments.length],
      ["metadataCount", metadataRecords.length],
    ];
    if (stream.complete) want.push(["chunkCount", stream.chunks]);
    for (const [k, v] of want) {
      if (stats[k] !== v) problems.add(`statistics ${k} = ${stats[k]}, read ${v}`);
    }
    if (total > 0 && (stats.messageStartTime !== minTime || stats.messageEndTime !== maxTime)) {
      problems.add(`statistics time range ${stats.messageStartTime}..${stats.messageEndTime}, read ${minTime}..${maxTime}`);
    }
  }
  report.messages = total;
  report.channels = reader.channelsById.size;
}

/** Checks the `hmas` metadata record and the scenario attachment; the scenario text or undefined. */
function checkMetadata(metadataRecords, attachments, scenarioBytes, problems, report) {
  const hmas = metadataRecords.filter((m) => m.name === METADATA);
  if (hmas.length !== 1) {
    problems.add(`${hmas.length} metadata records named ${METADATA}, expected 1`);
  }
  const scen = attachments.filter((a) => a.name === ATTACHMENT);
  if (scen.length !== 1) problems.add(`${scen.length} attachments named ${ATTACHMENT}, expected 1`);
  const attachment = scen[0]?.data;
  report.attachment = attachment;
  if (hmas.length === 0) return attachment === undefined ? undefined : new TextDecoder().decode(attachment);
  const meta = Object.fromEntries(hmas[0].metadata);
  report.metadata = meta;
  for (const k of METADATA_KEYS) {
    if (typeof meta[k] !== "string" || meta[k] === "") problems.add(`metadata ${METADATA} has no ${k}`);
  }
  for (const k of ["record_every", "scene_hz"]) {
    if (meta[k] !== undefined && !(Number(meta[k]) > 0)) problems.add(`metadata ${k} = ${JSON.stringify(meta[k])}`);
  }
  if (attachment !== undefined) {
    const sha = createHash("sha256").update(attachment).digest("hex");
    if (meta.scenario_sha256 !== sha) {
      problems.add(`metadata scenario_sha256 ${meta.scenario_sha256} != SHA-256 of the attachment ${sha}`);
    }
    const text = new TextDecoder().decode(attachment);
    if (meta.scenario !== undefined && meta.scenario !== text) problems.add("metadata scenario differs from the attachment's text");
  }
  if (scenarioBytes !== undefined && attachment !== undefined && !equalBytes(scenarioBytes, attachment)) {
    problems.add("the attachment is not the scenario file's bytes");
  }
  const text = meta.scenario ?? (attachment === undefined ? undefined : new TextDecoder().decode(attachment));
  if (text !== undefined) {
    const name = scenarioFacts(text).name;
    if (name !== undefined && meta.name !== undefined && meta.name !== name) {
      problems.add(`metadata name ${JSON.stringify(meta.name)}, the scenario's is ${JSON.stringify(name)}`);
    }
  }
  return text;
}

// --- command line ----------------------------------------------------------------------------

async function main(argv) {
  const usage = "usage: node check_recording.mjs FILE.mcap [--scenario SCENARIO.toml]";
  let file;
  let scenario;
  for (let i = 0; i < argv.length; i++) {
    if (argv[i] === "--scenario") scenario = argv[++i];
    else if (argv[i] === "-h" || argv[i] === "--help") {
      console.log(usage);
      return 0;
    } else if (file === undefined) file = argv[i];
    else {
      console.error(usage);
      return 2;
    }
  }
  if (file === undefined || (argv.includes("--scenario") && scenario === undefined)) {
    console.error(usage);
    return 2;
  }
  const report = await checkRecording(file, { scenario });
  if (!report.ok) {
    console.error(`${file}: ${report.problemCount} problem(s)`);
    for (const p of report.problems) console.error(`  - ${p}`);
    if (report.problemCount > report.problems.length) {
      console.error(`  ... and ${report.problemCount - report.problems.length} more`);
    }
    return 1;
  }
  console.log(`checked ${report.messages} messages on ${report.channels} channels`);
  return 0;
}

if (import.meta.url === pathToFileURL(path.resolve(process.argv[1] ?? "")).href) {
  main(process.argv.slice(2)).then(
    (code) => process.exit(code),
    (err) => {
      console.error(err?.code ? err.message : (err?.stack ?? String(err)));
      process.exit(1);
    },
  );
}
