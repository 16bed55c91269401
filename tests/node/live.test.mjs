// Watches a real `hmas run --live` with @foxglove/ws-protocol's FoxgloveClient, the client
// Foxglove's and Lichtblick's WebSocket players are built on, over the `ws` package (Node 20
// has no WebSocket of its own). Two clients at once: one offering the protocol's own
// subprotocol as FoxgloveClient does by default (`foxglove.websocket.v1`, with the SDK's name
// after it, as Lichtblick offers them), one offering only the SDK's (`foxglove.sdk.v1`).
// Each checks the advertisement of the four channels, decodes the scene and the metrics from
// the advertised schema as Lichtblick does (base64 → FileDescriptorSet → protobufjs), checks
// that the server's time increases, and calls the event service.
//
//     npm ci --prefix tests/node && node --test tests/node/
//
// HMAS_BIN names the hmas binary (default: target/debug/hmas of this repository).

import { spawn } from "node:child_process";
import fs from "node:fs/promises";
import path from "node:path";
import os from "node:os";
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
// 18 simulated seconds at 3× real time: about 6 s of wall time, long enough to connect and
// watch; the run never waits for a viewer.
const SCENARIO = path.join(REPO, "scenarios", "paper-fig8.toml");
const TOPICS = ["/foxglove/scene", "/hmas/state", "/hmas/metrics", "/hmas/events"];

/** Resolves once something accepts TCP connections on `port` (within `ms`). */
async function listening(port, ms, child) {
  const start = Date.now();
  for (;;) {
    if (await accepts(port)) return;
    if (child.exitCode !== null) throw new Error(`hmas run ended (${child.exitCode}) before the view listened`);
    if (Date.now() - start > ms) throw new Error(`nothing listens on ${port} after ${ms} ms`);
    await new Promise((r) => setTimeout(r, 50));
  }
}

/** The schema of an advertised protobuf channel as Lichtblick reads it: base64 bytes. */
// The live view's URL as `hmas` printed it, with the run's token (the supervisor says it
// before it starts the recorder, so it is there once the view listens).
function liveUrl(stderr, port) {
  const m = stderr.match(/live view: (ws:\/\/127\.0\.0\.1:(\d+)\/\?token=[0-9a-f]{32})/);
  assert.ok(m, `no live view URL with a token in:\n${stderr}`);
  assert.equal(Number(m[2]), port);
  return m[1];
}

function schemaBytes(channel) {
  return new Uint8Array(Buffer.from(channel.schema, "base64"));
}

/**
 * Watches the run on `url` offering `subprotocols`; resolves with what it saw once it has
 * enough of everything (or rejects after `ms`).
 */
function watch(url, subprotocols, ms, trusted = true) {
  return new Promise((resolve, reject) => {
    const ws = new WebSocket(url, subprotocols);
    const client = new FoxgloveClient({ ws });
    const seen = {
      protocol: undefined,
      info: undefined,
      channels: [],
      services: [],
      metrics: [],
      scenes: [],
      times: [],
      answers: new Map(),
      failures: new Map(),
      errors: [],
    };
    const decoders = new Map(); // subscription id → { topic, deserialize }
    const calls = new Map(); // call id → label (or "bad request")
    const timer = setTimeout(() => {
      client.close();
      reject(new Error(`${subprotocols}: not enough after ${ms} ms: ${summary(seen)}`));
    }, ms);
    const done = () =>
      seen.metrics.length >= 20 &&
      seen.scenes.length >= 2 &&
      seen.times.length >= 5 &&
      seen.answers.size + seen.failures.size >= calls.size &&
      calls.size === (trusted ? 3 : 1);
    const check = () => {
      if (done()) {
        clearTimeout(timer);
        client.close();
        resolve(seen);
      }
    };
    client.on("open", () => (seen.protocol = ws.protocol));
    client.on("error", (e) => seen.errors.push(String(e)));
    client.on("close", () => {
      clearTimeout(timer);
      if (!done()) reject(new Error(`${subprotocols}: closed early: ${summary(seen)}`));
    });
    client.on("serverInfo", (info) => (seen.info = info));
    client.on("status", (s) => {
      // A warning that messages were dropped is allowed; an error is what we said wrong.
      if (s.level >= 2) seen.errors.push(`status: ${s.message}`);
    });
    client.on("advertise", (channels) => {
      seen.channels.push(...channels);
      if (!trusted && calls.size === 0) {
        // No service is advertised to a viewer without the token: call one all the same.
        calls.set(1, "untrusted");
        const data = new DataView(new TextEncoder().encode('{"event":"transform1"}').buffer);
        client.sendServiceCallRequest({ serviceId: 1, callId: 1, encoding: "json", data });
      }
      for (const ch of channels) {
        if (ch.topic !== "/foxglove/scene" && ch.topic !== "/hmas/metrics") continue;
        const { deserialize } = parseProtobufSchema(ch.schemaName, schemaBytes(ch));
        const id = client.subscribe(ch.id);
        decoders.set(id, { topic: ch.topic, deserialize });
      }
    });
    client.on("message", ({ subscriptionId, timestamp, data }) => {
      const d = decoders.get(subscriptionId);
      if (!d) return seen.errors.push(`a message for subscription ${subscriptionId}`);
      const m = d.deserialize(new Uint8Array(data.buffer, data.byteOffset, data.byteLength));
      (d.topic === "/hmas/metrics" ? seen.metrics : seen.scenes).push({ timestamp, m });
      check();
    });
    client.on("time", ({ timestamp }) => {
      seen.times.push(timestamp);
      check();
    });
    client.on("advertiseServices", (services) => {
      seen.services.push(...services);
      const event = services.find((s) => s.name === "/hmas/event");
      if (!event) return;
      const enc = new TextEncoder();
      const requests = [
        ["transform1", { event: "transform1" }],
        ["no-such-event", { event: "no-such-event" }],
        ["bad request", { label: "transform1" }],
      ];
      for (const [what, body] of requests) {
        const callId = calls.size + 1;
        calls.set(callId, what);
        client.sendServiceCallRequest({
          serviceId: event.id,
          callId,
          encoding: "json",
          data: new DataView(enc.encode(JSON.stringify(body)).buffer),
        });
      }
    });
    client.on("serviceCallResponse", (r) => {
      const text = new TextDecoder().decode(r.data);
      seen.answers.set(calls.get(r.callId), { encoding: r.encoding, body: JSON.parse(text) });
      check();
    });
    client.on("serviceCallFailure", (f) => {
      seen.failures.set(calls.get(f.callId), f.message);
      check();
    });
  });
}

function summary(seen) {
  return JSON.stringify({
    protocol: seen.protocol,
    channels: seen.channels.map((c) => c.topic),
    services: seen.services.map((s) => s.name),
    metrics: seen.metrics.length,
    scenes: seen.scenes.length,
    times: seen.times.length,
    answers: [...seen.answers.keys()],
    failures: Object.fromEntries(seen.failures),
    errors: seen.errors,
  });
}

/** Checks what one client saw. */
function checkSeen(seen, protocol) {
  assert.equal(seen.protocol, protocol, "the subprotocol the server chose");
  assert.deepEqual(seen.errors, []);
  assert.ok(seen.info.capabilities.includes("time"), JSON.stringify(seen.info));
  assert.ok(seen.info.capabilities.includes("services"), JSON.stringify(seen.info));
  assert.ok(seen.info.supportedEncodings.includes("json"));

  // The four channels, protobuf, with the recording's schema names.
  assert.deepEqual(seen.channels.map((c) => c.topic).sort(), [...TOPICS].sort());
  const names = Object.fromEntries(seen.channels.map((c) => [c.topic, c.schemaName]));
  assert.deepEqual(names, {
    "/foxglove/scene": "foxglove.SceneUpdate",
    "/hmas/state": "hmas.State",
    "/hmas/metrics": "hmas.Metrics",
    "/hmas/events": "hmas.Event",
  });
  for (const c of seen.channels) {
    assert.equal(c.encoding, "protobuf", c.topic);
    assert.equal(c.schemaEncoding, "protobuf", c.topic);
    // Every schema is a FileDescriptorSet Lichtblick can load, whether subscribed or not.
    parseProtobufSchema(c.schemaName, schemaBytes(c));
  }

  // Metrics: consecutive ticks in order (dropped ones would leave gaps, never reorder), each
  // logged at its simulated time.
  const ticks = seen.metrics.map(({ m }) => m.tick);
  for (let i = 1; i < ticks.length; i++) assert.ok(ticks[i] > ticks[i - 1], `metrics ticks ${ticks}`);
  for (const { timestamp, m } of seen.metrics) {
    assert.equal(typeof m.tick, "bigint", "uint64 decodes as bigint, as in Lichtblick");
    assert.equal(timestamp, m.tick * 1_000_000n, "log time = tick · dt (1 ms) in ns");
    assert.equal(typeof m.phi, "number");
    assert.equal(typeof m.e_abs, "number");
  }
  // The scene: Foxglove's SceneUpdate with the agents in it.
  for (const { m } of seen.scenes) {
    assert.ok(Array.isArray(m.entities) && m.entities.length > 0, "scene has entities");
    assert.equal(m.entities[0].frame_id, "world");
  }
  // The server's time: simulated, increasing, and never behind a message already sent... at
  // least not behind the first one.
  for (let i = 1; i < seen.times.length; i++) {
    assert.ok(seen.times[i] > seen.times[i - 1], `times ${seen.times}`);
  }

  // The event service: the run's own answers, as `hmas event` prints them.
  const service = seen.services.find((s) => s.name === "/hmas/event");
  assert.equal(service.request.encoding, "json");
  const ok = seen.answers.get("transform1");
  assert.ok(ok, `transform1 answered: ${summary(seen)}`);
  assert.equal(ok.encoding, "json");
  assert.ok(["taken", "refused", "deferred"].includes(ok.body.outcome), JSON.stringify(ok.body));
  assert.equal(typeof ok.body.tick, "number");
  assert.ok(ok.body.reason.length > 0);
  assert.ok(ok.body.message.startsWith(`transform1: ${ok.body.outcome} at tick ${ok.body.tick}: `));
  const refused = seen.answers.get("no-such-event");
  assert.ok(refused, `no-such-event answered: ${summary(seen)}`);
  assert.equal(refused.body.outcome, "refused");
  assert.ok(refused.body.reason.length > 0, "a refusal says why");
  assert.match(seen.failures.get("bad request"), /`event` is missing/);
}

let child;
after(() => {
  if (child && child.exitCode === null) child.kill("SIGTERM");
});

test("a live hmas run, watched with FoxgloveClient over both subprotocols", async () => {
  await fs.access(HMAS).catch(() => {
    throw new Error(`no hmas binary at ${HMAS} (build it, or set HMAS_BIN)`);
  });
  const port = await freePort();
  const args = ["run", SCENARIO, "--mode", "realtime", "--speed", "3", "--live", `127.0.0.1:${port}`];
  child = spawn(HMAS, args, { stdio: ["ignore", "pipe", "pipe"] });
  let stderr = "";
  child.stderr.on("data", (d) => (stderr += d));
  child.stdout.on("data", () => {});
  const ended = new Promise((resolve) => child.on("exit", (code, signal) => resolve({ code, signal })));

  await listening(port, 30_000, child);
  const url = liveUrl(stderr, port);
  const [byDefault, sdk, stranger] = await Promise.all([
    watch(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL, "foxglove.sdk.v1"], 20_000),
    watch(url, ["foxglove.sdk.v1"], 20_000),
    watch(`ws://127.0.0.1:${port}`, [FoxgloveClient.SUPPORTED_SUBPROTOCOL], 20_000, false),
  ]);
  checkSeen(byDefault, "foxglove.websocket.v1");
  checkSeen(sdk, "foxglove.sdk.v1");
  // Without the run's token: the run is served, but no service is offered, and a call fails.
  assert.ok(!stranger.info.capabilities.includes("services"), JSON.stringify(stranger.info));
  assert.deepEqual(stranger.services, []);
  assert.ok(stranger.metrics.length >= 20, summary(stranger));
  assert.match(stranger.failures.get("untrusted"), /may not call services/);

  const { code, signal } = await ended;
  assert.equal(code, 0, `hmas run ended with ${code ?? signal}:\n${stderr}`);
  // The run prints what each client was sent and what it missed.
  assert.match(stderr, new RegExp(`live view on ws://127\\.0\\.0\\.1:${port}: 3 client\\(s\\)`), stderr);
  assert.match(stderr, /#1 127\.0\.0\.1:\d+ \(foxglove\.(websocket|sdk)\.v1\): \d+ sent, \d+ dropped/, stderr);
  console.log(stderr.split("\n").find((l) => l.includes("live view")));
});

test("a live hmas replay play, watched as a run", async () => {
  const dir = await fs.mkdtemp(path.join(os.tmpdir(), "hmas-play-live-"));
  const file = path.join(dir, "fig8.mcap");
  const sim = spawn(HMAS, ["sim", SCENARIO, "--out", file], { stdio: "ignore" });
  assert.equal(await new Promise((resolve) => sim.on("exit", resolve)), 0, "hmas sim --out");
  const port = await freePort();
  const args = ["replay", "play", file, "--rate", "3", "--live", `127.0.0.1:${port}`];
  child = spawn(HMAS, args, { stdio: ["ignore", "pipe", "pipe"] });
  let stderr = "";
  child.stderr.on("data", (d) => (stderr += d));
  child.stdout.on("data", () => {});
  const ended = new Promise((resolve) => child.on("exit", (code, signal) => resolve({ code, signal })));

  await listening(port, 30_000, child);
  const seen = await watch(liveUrl(stderr, port), [FoxgloveClient.SUPPORTED_SUBPROTOCOL], 20_000);
  checkSeen(seen, "foxglove.websocket.v1");
  // The play answers event requests itself: refused, the events come from the recording.
  assert.equal(seen.answers.get("transform1").body.outcome, "refused");
  assert.match(seen.answers.get("transform1").body.reason, /replays/);

  const { code, signal } = await ended;
  assert.equal(code, 0, `hmas replay play ended with ${code ?? signal}:\n${stderr}`);
  assert.match(stderr, new RegExp(`live view on ws://127\\.0\\.0\\.1:${port}: 1 client\\(s\\)`), stderr);
  await fs.rm(dir, { recursive: true, force: true });
});
