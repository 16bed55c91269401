// Records real `hmas sim` runs and checks them as Lichtblick would decode them
// (check_recording.mjs), plus negative tests that show the checker catches a damaged file.
//
//     npm ci --prefix tests/node && node --test tests/node/
//
// HMAS_BIN names the hmas binary (default: target/debug/hmas of this repository).

import { execFile } from "node:child_process";
import fs from "node:fs/promises";
import os from "node:os";
import path from "node:path";
import { after, before, describe, test } from "node:test";
import assert from "node:assert/strict";
import { fileURLToPath } from "node:url";
import { promisify } from "node:util";

import { McapIndexedReader, McapWriter } from "@mcap/core";
import * as wasmZstd from "@lichtblick/wasm-zstd";

import { checkRecording } from "./check_recording.mjs";
import { loadDecompressHandlers, parseProtobufSchema, protobufjs } from "./lichtblick.mjs";

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..", "..");
const HMAS = process.env.HMAS_BIN ?? path.join(REPO, "target", "debug", "hmas");
const SCENARIOS = path.join(REPO, "scenarios");
const run = promisify(execFile);

let tmp;
before(async () => {
  tmp = await fs.mkdtemp(path.join(os.tmpdir(), "hmas-node-"));
});
after(async () => {
  if (tmp) await fs.rm(tmp, { recursive: true, force: true });
});

/** Records a scenario with `hmas sim SCENARIO --out FILE [ARGS…]`; the file's path. */
async function record(name, args = [], tag = name) {
  await fs.access(HMAS).catch(() => {
    throw new Error(`no hmas binary at ${HMAS} (build it, or set HMAS_BIN)`);
  });
  const out = path.join(tmp, `${tag}.mcap`);
  await run(HMAS, ["sim", path.join(SCENARIOS, `${name}.toml`), "--out", out, ...args], {
    timeout: 60_000,
    maxBuffer: 16 * 1024 * 1024,
  });
  return out;
}

function assertClean(report) {
  assert.ok(
    report.ok,
    `${report.file}: ${report.problemCount} problem(s):\n  - ${report.problems.join("\n  - ")}`,
  );
}

// Recordings are made once and shared by the tests that need them.
const recordings = new Map();
function recording(name) {
  if (!recordings.has(name)) recordings.set(name, record(name));
  return recordings.get(name);
}

describe("hmas sim recordings decode as in Lichtblick", () => {
  test("paper-fig3 (2D, obstacles)", async () => {
    const file = await recording("paper-fig3");
    const report = await checkRecording(file, { scenario: path.join(SCENARIOS, "paper-fig3.toml") });
    assertClean(report);
    assert.equal(report.channels >= 4, true);
    const metrics = report.first["/hmas/metrics"];
    assert.equal(typeof metrics.min_clearance, "number", "min_clearance present with obstacles");
    assert.equal(typeof metrics.tick, "bigint", "uint64 decodes as bigint, as in Lichtblick");
    const state = report.last["/hmas/state"];
    assert.equal(state.agents.length, 4);
    assert.equal(state.agents[0].x.length, 2);
    const scene = report.first["/foxglove/scene"];
    assert.ok(Array.isArray(scene.entities) && scene.entities.length > 0, "scene has entities");
    console.log(`paper-fig3: checked ${report.messages} messages on ${report.channels} channels`);
  });

  for (const [how, inFile] of [["lz4", "lz4"], ["none", ""]]) {
    test(`paper-fig3 with --compression ${how}: the same messages, chunks "${inFile}"`, async () => {
      const scenario = path.join(SCENARIOS, "paper-fig3.toml");
      const file = await record("paper-fig3", ["--compression", how], `paper-fig3-${how}`);
      const report = await checkRecording(file, { scenario, compression: inFile });
      assertClean(report);
      const zstd = await checkRecording(await recording("paper-fig3"), { scenario });
      assert.equal(report.messages, zstd.messages);
      assert.deepEqual(report.counts, zstd.counts);
      assert.deepEqual(report.last, zstd.last);
      assert.deepEqual([...report.compressions], [inFile]);
    });
  }

  test("paper-fig1 (2D, no obstacle: min_clearance absent, not 0)", async () => {
    const file = await recording("paper-fig1");
    const report = await checkRecording(file, { scenario: path.join(SCENARIOS, "paper-fig1.toml") });
    assertClean(report);
    for (const which of ["first", "last"]) {
      const metrics = report[which]["/hmas/metrics"];
      assert.equal("min_clearance" in metrics, false, `${which} metrics: min_clearance must be absent`);
      assert.equal(metrics.min_clearance, undefined);
      assert.equal(typeof metrics.min_separation, "number");
    }
    console.log(`paper-fig1: checked ${report.messages} messages on ${report.channels} channels`);
  });

  test("octahedron-box (3D)", async () => {
    const file = await recording("octahedron-box");
    const report = await checkRecording(file, {
      scenario: path.join(SCENARIOS, "octahedron-box.toml"),
    });
    assertClean(report);
    const state = report.first["/hmas/state"];
    assert.equal(state.agents.length, 6);
    for (const a of state.agents) {
      assert.deepEqual([a.x.length, a.u.length, a.w.length, a.coupling.length], [3, 3, 3, 3]);
    }
    assert.equal(typeof report.first["/hmas/metrics"].min_clearance, "number");
    console.log(`octahedron-box: checked ${report.messages} messages on ${report.channels} channels`);
  });
});

describe("hmas run recordings decode as in Lichtblick", () => {
  test("paper-fig3 as processes (with /hmas/latency)", async () => {
    await fs.access(HMAS);
    const out = path.join(tmp, "run-fig3.mcap");
    const scenario = path.join(SCENARIOS, "paper-fig3.toml");
    await run(HMAS, ["run", scenario, "--out", out], { timeout: 120_000, maxBuffer: 16 << 20 });
    const report = await checkRecording(out, { scenario });
    assertClean(report);
    const latency = report.last["/hmas/latency"];
    assert.equal(typeof latency.tick, "bigint", "uint64 decodes as bigint, as in Lichtblick");
    assert.equal(typeof latency.loop_ns, "bigint");
    console.log(`hmas run paper-fig3: checked ${report.messages} messages on ${report.channels} channels`);
  });
});

describe("the checker catches damaged files", () => {
  test("a truncated file", async () => {
    const file = await recording("octahedron-box");
    const bytes = await fs.readFile(file);
    const cut = path.join(tmp, "truncated.mcap");
    await fs.writeFile(cut, bytes.subarray(0, Math.floor(bytes.length * 0.6)));
    const report = await checkRecording(cut);
    assert.equal(report.ok, false);
    assert.ok(
      report.problems.some((p) => /truncated|footer|magic/i.test(p)),
      report.problems.join("\n"),
    );
  });

  test("a message body byte changed (copy written with @mcap/core's McapWriter)", async () => {
    const file = await recording("octahedron-box");
    const scenario = path.join(SCENARIOS, "octahedron-box.toml");

    // The copy itself is sound: unchanged, it passes.
    const same = path.join(tmp, "copy.mcap");
    await rewrite(file, same, () => undefined);
    assertClean(await checkRecording(same, { scenario }));

    // The tag of the first field of one state message becomes that of a field number hmas.State
    // does not have (same wire type): Lichtblick would skip it silently, the checker must not.
    const unknown = path.join(tmp, "unknown-field.mcap");
    let done = false;
    await rewrite(file, unknown, (topic, data) => {
      if (done || topic !== "/hmas/state" || data.length < 2) return undefined;
      done = true;
      const copy = new Uint8Array(data);
      copy[0] = (15 << 3) | (copy[0] & 7);
      return copy;
    });
    let report = await checkRecording(unknown, { scenario });
    assert.equal(report.ok, false);
    assert.ok(
      report.problems.some((p) => /field 15 .*not in hmas\.State/.test(p)),
      report.problems.join("\n"),
    );

    // One byte of a metrics message's `t` (a double, field 2) changes: it still decodes, but
    // its time no longer matches the log time.
    const shifted = path.join(tmp, "changed-t.mcap");
    let count = 0;
    await rewrite(file, shifted, (topic, data) => {
      if (topic !== "/hmas/metrics" || ++count !== 100) return undefined;
      const at = valueOffset(data, 2); // field 2, t: a little-endian double
      assert.ok(at !== undefined, "metrics message has t");
      const copy = new Uint8Array(data);
      copy[at + 6] ^= 0x01; // a high mantissa bit: t moves by about 1/16 of itself
      return copy;
    });
    report = await checkRecording(shifted, { scenario });
    assert.equal(report.ok, false);
    assert.ok(
      report.problems.some((p) => /\/hmas\/metrics .*(log_time|t = )/.test(p)),
      report.problems.join("\n"),
    );
  });
});

test("Lichtblick's decode: proto3 optional absent stays undefined, present 0 stays 0", async () => {
  // hmas.proto compiled by protobufjs into a FileDescriptorSet, then decoded the Lichtblick way.
  const text = await fs.readFile(path.join(REPO, "format", "proto", "hmas.proto"), "utf8");
  const root = protobufjs.parse(text, { keepCase: true }).root;
  const fds = protobufjs.descriptor.FileDescriptorSet.encode(root.toDescriptor("proto3")).finish();
  const { deserialize, rootType } = parseProtobufSchema("hmas.Metrics", fds);
  const absent = deserialize(rootType.encode({ tick: 7, t: 0.007, phi: 1.5 }).finish());
  assert.equal("min_clearance" in absent, false);
  assert.equal("min_separation" in absent, false);
  assert.equal(absent.e, 0, "a plain proto3 field gets its default");
  assert.equal(absent.tick, 7n);
  const zero = deserialize(rootType.encode({ tick: 0, min_clearance: 0 }).finish());
  assert.equal(zero.min_clearance, 0);
  assert.equal(zero.tick, 0n, "an absent uint64 defaults to 0n (bigint)");
});

/** Offset of the value of the first occurrence of field `number` in a message's bytes. */
function valueOffset(data, number) {
  const reader = protobufjs.Reader.create(data);
  while (reader.pos < reader.len) {
    const tag = reader.uint32();
    if (tag >>> 3 === number) return reader.pos;
    reader.skipType(tag & 7);
  }
  return undefined;
}

/**
 * Copies an MCAP file with @mcap/core's McapWriter (zstd chunks), passing every message body
 * through `change(topic, data)`, which returns the new body or undefined to keep it.
 */
async function rewrite(from, to, change) {
  const decompressHandlers = await loadDecompressHandlers();
  const handle = await fs.open(from, "r");
  const stat = await handle.stat();
  const reader = await McapIndexedReader.Initialize({
    decompressHandlers,
    readable: {
      size: async () => BigInt(stat.size),
      read: async (offset, size) => {
        const buffer = new Uint8Array(Number(size));
        await handle.read(buffer, 0, buffer.length, Number(offset));
        return buffer;
      },
    },
  });
  await wasmZstd.isLoaded;
  const chunks = [];
  let position = 0n;
  const writer = new McapWriter({
    writable: {
      position: () => position,
      write: async (buffer) => {
        chunks.push(buffer.slice());
        position += BigInt(buffer.byteLength);
      },
    },
    compressChunk: (data) => ({ compression: "zstd", compressedData: wasmZstd.compress(data, 3) }),
  });
  try {
    await writer.start({ profile: reader.header.profile, library: reader.header.library });
    const schemaIds = new Map();
    for (const schema of reader.schemasById.values()) {
      schemaIds.set(schema.id, await writer.registerSchema({ name: schema.name, encoding: schema.encoding, data: schema.data }));
    }
    const channelIds = new Map();
    for (const channel of reader.channelsById.values()) {
      const { id, schemaId, ...rest } = channel;
      channelIds.set(id, await writer.registerChannel({ ...rest, schemaId: schemaIds.get(schemaId) ?? 0 }));
    }
    for await (const m of reader.readMetadata()) await writer.addMetadata(m);
    for await (const a of reader.readAttachments()) await writer.addAttachment(a);
    for await (const m of reader.readMessages()) {
      const topic = reader.channelsById.get(m.channelId).topic;
      const data = change(topic, m.data) ?? m.data;
      await writer.addMessage({ ...m, channelId: channelIds.get(m.channelId), data });
    }
    await writer.end();
  } finally {
    await handle.close();
  }
  await fs.writeFile(to, Buffer.concat(chunks));
}
