// Drives a real `hmas replay play --live` from its viewer's timeline, as Foxglove does: play,
// pause, seek back and forth, speed, a seek beyond the data, bad requests. The channels, the
// time and the decoding go through @foxglove/ws-protocol's FoxgloveClient (0.8.0, the newest
// published; Lichtblick's too). That client has no playback control (nor has any other
// published client: the Foxglove SDK's Python and Rust packages are servers), so the Playback
// Control Request is written and the Playback State read here, on the same socket, as the
// Foxglove SDK lays them out (rust/foxglove/src/protocol/common/{client/
// playback_control_request.rs, server/playback_state.rs}; opcodes 0x03 and 0x05).
//
//     npm ci --prefix tests/node && node --test tests/node/
//
// HMAS_BIN names the hmas binary (default: target/debug/hmas of this repository).

import { spawn } from "node:child_process";
import fs from "node:fs/promises";
import os from "node:os";
import path from "node:path";
import { after, test } from "node:test";
import assert from "node:assert/strict";
import { fileURLToPath } from "node:url";

import wsProtocol from "@foxglove/ws-protocol"; // CommonJS: no named exports for ESM
import WebSocket from "ws";

import { accepts, freePort } from "./net.mjs";
import { parseProtobufSchema } from "./lichtblick.mjs";

const { FoxgloveClient } = wsProtocol;

const REPO = path.resolve(path.dirname(fileURLToPath(import.meta.url)), "..", "..");
const HMAS = process.env.HMAS_BIN ?? path.join(REPO, "target", "debug", "hmas");
// 18 simulated seconds, ticks of 1 ms.
const SCENARIO = path.join(REPO, "scenarios", "paper-fig8.toml");
const S = 1_000_000_000n; // ns in a second

const PLAY = 0;
const PAUSE = 1;
const STATUS = ["playing", "paused", "buffering", "ended"];

/** A Playback Control Request: opcode 3, command, speed (f32), had seek, seek ns, id. */
function request(command, speed, seekNs, id) {
  const idBytes = Buffer.from(id, "utf8");
  const b = Buffer.alloc(19 + idBytes.length);
  b.writeUInt8(0x03, 0);
  b.writeUInt8(command, 1);
  b.writeFloatLE(speed, 2);
  b.writeUInt8(seekNs === undefined ? 0 : 1, 6);
  b.writeBigUInt64LE(seekNs ?? 0n, 7);
  b.writeUInt32LE(idBytes.length, 15);
  idBytes.copy(b, 19);
  return b;
}

/** A Playback State (opcode 5), or undefined for any other message. */
function playbackState(data) {
  const b = Buffer.from(data);
  if (b.length < 19 || b[0] !== 0x05) return undefined;
  const len = b.readUInt32LE(15);
  return {
    status: STATUS[b[1]],
    time: b.readBigUInt64LE(2),
    speed: b.readFloatLE(10),
    didSeek: b[14] !== 0,
    id: len === 0 ? undefined : b.subarray(19, 19 + len).toString("utf8"),
  };
}

/** Resolves with the live view's URL once hmas has printed it and the view listens. */
async function liveUrl(child, out, port) {
  const start = Date.now();
  for (;;) {
    const m = out.stderr.match(/live view: (ws:\/\/127\.0\.0\.1:\d+\/\?token=[0-9a-f]{32})/);
    if (m) {
      if (await accepts(port)) return m[1];
    }
    if (child.exitCode !== null) throw new Error(`hmas ended (${child.exitCode}):\n${out.stderr}`);
    if (Date.now() - start > 30_000) throw new Error(`no live view after 30 s:\n${out.stderr}`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

const sleep = (ms) => new Promise((r) => setTimeout(r, ms));

let child;
after(() => {
  if (child && child.exitCode === null) child.kill("SIGKILL");
});

test("a viewer plays, pauses, seeks back and forth and sets the speed of hmas replay play --live", async () => {
  await fs.access(HMAS).catch(() => {
    throw new Error(`no hmas binary at ${HMAS} (build it, or set HMAS_BIN)`);
  });
  const dir = await fs.mkdtemp(path.join(os.tmpdir(), "hmas-playback-"));
  const file = path.join(dir, "fig8.mcap");
  const sim = spawn(HMAS, ["sim", SCENARIO, "--out", file], { stdio: "ignore" });
  assert.equal(await new Promise((resolve) => sim.on("exit", resolve)), 0, "hmas sim --out");

  const port = await freePort();
  const args = ["replay", "play", file, "--start-paused", "--live", `127.0.0.1:${port}`];
  child = spawn(HMAS, args, { stdio: ["ignore", "pipe", "pipe"] });
  const out = { stderr: "" };
  child.stderr.on("data", (d) => (out.stderr += d));
  child.stdout.on("data", () => {});
  const ended = new Promise((resolve) => child.on("exit", (code, signal) => resolve({ code, signal })));
  const url = await liveUrl(child, out, port);

  // Everything the viewer gets, in order.
  const log = [];
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  const client = new FoxgloveClient({ ws });
  ws.on("message", (data, isBinary) => {
    const s = isBinary ? playbackState(data) : undefined;
    if (s) log.push({ kind: "state", ...s });
  });
  const errors = [];
  // FoxgloveClient 0.8.0 does not know opcode 5 and says so; anything else is an error.
  client.on("error", (e) => /opcode.*: 5$/.test(String(e)) || errors.push(String(e)));
  let info;
  const decoders = new Map();
  client.on("serverInfo", (i) => (info = i));
  client.on("status", (s) => log.push({ kind: "status", level: s.level, message: s.message }));
  client.on("time", ({ timestamp }) => log.push({ kind: "time", t: timestamp }));
  client.on("advertise", (channels) => {
    for (const c of channels) {
      if (c.topic !== "/hmas/metrics") continue;
      const { deserialize } = parseProtobufSchema(c.schemaName, Buffer.from(c.schema, "base64"));
      decoders.set(client.subscribe(c.id), deserialize);
    }
  });
  client.on("message", ({ subscriptionId, timestamp, data }) => {
    const m = decoders.get(subscriptionId)(data);
    log.push({ kind: "metrics", t: timestamp, tick: m.tick });
  });

  /** The first entry from `from` on that `pred` takes, within `ms`: [index, entry]. */
  async function next(pred, what, from = 0, ms = 10_000) {
    const start = Date.now();
    for (;;) {
      const i = log.findIndex((e, j) => j >= from && pred(e));
      if (i >= 0) return [i, log[i]];
      if (Date.now() - start > ms) {
        const tail = log.slice(-8).map((e) => JSON.stringify(e, (_, v) => (typeof v === "bigint" ? `${v}` : v)));
        throw new Error(`no ${what} after ${ms} ms; the last of ${log.length}:\n${tail.join("\n")}`);
      }
      await sleep(10);
    }
  }
  const state = (id) => (e) => e.kind === "state" && e.id === id;
  const metricsAt = (t) => (e) => e.kind === "metrics" && e.t === t;

  // The server info: ranged playback over the recording's times.
  while (!info || decoders.size === 0) await sleep(10);
  assert.ok(info.capabilities.includes("playbackControl"), JSON.stringify(info));
  assert.ok(info.capabilities.includes("time"));
  assert.deepEqual(info.dataStartTime, { sec: 0, nsec: 0 });
  const endNs = BigInt(info.dataEndTime.sec) * S + BigInt(info.dataEndTime.nsec);
  assert.ok(endNs >= 17n * S, JSON.stringify(info.dataEndTime));

  // Started paused: nothing is published.
  await sleep(400);
  assert.equal(log.filter((e) => e.kind === "metrics").length, 0, "paused: no data");

  // Seek to 5 s, paused: the state says so, and the tick at 5 s is served, alone.
  ws.send(request(PAUSE, 1, 5n * S, "seek5"));
  let [i, s] = await next(state("seek5"), "state seek5");
  assert.deepEqual(
    { status: s.status, time: s.time, didSeek: s.didSeek, speed: s.speed },
    { status: "paused", time: 5n * S, didSeek: true, speed: 1 },
  );
  let [j, m] = await next(metricsAt(5n * S), "metrics at 5 s", i);
  assert.equal(m.tick, 5000n, "the tick at 5 s, as recorded");
  await next((e) => e.kind === "time" && e.t === 5n * S, "time 5 s", i);
  await sleep(400);
  assert.equal(log.slice(j + 1).filter((e) => e.kind === "metrics").length, 0, "paused after the seek");

  // Play at 2×: the play goes on from 5 s, twice as fast as real time.
  ws.send(request(PLAY, 2, undefined, "play2"));
  [i, s] = await next(state("play2"), "state play2");
  assert.deepEqual(
    { status: s.status, time: s.time, didSeek: s.didSeek, speed: s.speed },
    { status: "playing", time: 5n * S, didSeek: false, speed: 2 },
  );
  const t0 = Date.now();
  await sleep(1500);
  const played = log.slice(i).filter((e) => e.kind === "metrics");
  assert.ok(played.length > 0, "playing: data");
  const simulated = Number(played.at(-1).t - 5n * S) / 1e9;
  const wall = (Date.now() - t0) / 1000;
  assert.ok(simulated > 0.5 * 2 * wall && simulated < 1.5 * 2 * wall + 0.2, `${simulated} s in ${wall} s at 2×`);
  for (let k = 1; k < played.length; k++) assert.ok(played[k].t > played[k - 1].t, "in order");

  // Seek back to 2 s while playing: the state first, then the data from 2 s on, the time too.
  ws.send(request(PLAY, 2, 2n * S, "back2"));
  [i, s] = await next(state("back2"), "state back2");
  assert.deepEqual(
    { status: s.status, time: s.time, didSeek: s.didSeek },
    { status: "playing", time: 2n * S, didSeek: true },
  );
  [j, m] = await next((e) => e.kind === "metrics", "metrics after the seek back", i + 1);
  assert.equal(m.t, 2n * S, "the first message after the state is the one at 2 s");
  await next((e) => e.kind === "time" && e.t < 3n * S, "the time back near 2 s", i);
  await next((e) => e.kind === "metrics" && e.t > 2n * S, "playing on from 2 s", j);

  // Pause, then seek forward beyond the data: clamped to its end, with a warning, then ended.
  ws.send(request(PAUSE, 1, undefined, "pause"));
  [i, s] = await next(state("pause"), "state pause");
  assert.equal(s.status, "paused");
  assert.equal(s.didSeek, false);
  ws.send(request(PAUSE, 1, 100n * S, "far"));
  const [, warning] = await next((e) => e.kind === "status" && /seek to 100000000000 ns/.test(e.message), "the clamp warning", i);
  assert.equal(warning.level, 1);
  assert.match(warning.message, new RegExp(`0 ns \\(0 s\\) to ${endNs} ns`));
  [i, s] = await next(state("far"), "state far", i);
  assert.equal(s.time, endNs);
  await next(metricsAt(endNs), "the last tick", i);
  [i, s] = await next((e) => e.kind === "state" && e.status === "ended", "the ended state", i);
  assert.equal(s.id, undefined, "a change of the player's own carries no request id");
  assert.equal(s.time, endNs);

  // Bad requests: an error status each, and the play goes on.
  ws.send(request(PLAY, Number.NaN, undefined, "nan"));
  await next((e) => e.kind === "status" && e.level === 2 && /speed NaN/.test(e.message), "the NaN refusal", i);
  ws.send(request(PLAY, 1, undefined, "short").subarray(0, 10));
  await next((e) => e.kind === "status" && e.level === 2 && /too short/.test(e.message), "the short refusal", i);
  assert.equal(log.slice(i + 1).filter((e) => e.kind === "state").length, 0, "refused requests get no state");

  // At its end the play held for the viewer: seek back to 1 s and play at 1×.
  ws.send(request(PLAY, 1, 1n * S, "again"));
  [i, s] = await next(state("again"), "state again");
  assert.deepEqual(
    { status: s.status, time: s.time, didSeek: s.didSeek, speed: s.speed },
    { status: "playing", time: 1n * S, didSeek: true, speed: 1 },
  );
  await next(metricsAt(1n * S), "metrics at 1 s", i);
  await next((e) => e.kind === "metrics" && e.t > 1n * S, "playing on from 1 s", i);
  assert.deepEqual(errors, []);

  // A viewer drives it: the play ends by Ctrl-C, the recording's run as for any play.
  child.kill("SIGINT");
  const { code, signal } = await ended;
  client.close();
  assert.equal(code, 130, `hmas replay play ended with ${code ?? signal}:\n${out.stderr}`);
  assert.match(out.stderr, new RegExp(`live view on ws://127\\.0\\.0\\.1:${port}: 1 client\\(s\\)`), out.stderr);
  await fs.rm(dir, { recursive: true, force: true });
});
