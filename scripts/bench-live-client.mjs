// The viewer of scripts/bench-live: connects to a live view (retrying until it listens),
// subscribes to every channel, counts what it gets without decoding it, and prints one JSON
// line when the server closes: {messages, bytes, times}. Uses tests/node's packages (run
// `npm ci --prefix tests/node` first).
//
//     node scripts/bench-live-client.mjs ws://127.0.0.1:PORT

import { createRequire } from "node:module";
import path from "node:path";
import { fileURLToPath } from "node:url";

const here = path.dirname(fileURLToPath(import.meta.url));
const require = createRequire(path.join(here, "..", "tests", "node", "package.json"));
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");

const url = process.argv[2];
const counts = { messages: 0, bytes: 0, times: 0 };

function connect(triesLeft) {
  const ws = new WebSocket(url, [FoxgloveClient.SUPPORTED_SUBPROTOCOL]);
  let opened = false;
  ws.on("error", () => {
    if (!opened && triesLeft > 0) setTimeout(() => connect(triesLeft - 1), 50);
  });
  ws.on("open", () => (opened = true));
  const client = new FoxgloveClient({ ws });
  client.on("advertise", (channels) => channels.forEach((c) => client.subscribe(c.id)));
  client.on("message", ({ data }) => {
    counts.messages += 1;
    counts.bytes += data.byteLength;
  });
  client.on("time", () => (counts.times += 1));
  client.on("close", () => {
    if (opened) console.log(JSON.stringify(counts));
  });
}
connect(600);
