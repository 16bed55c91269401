// Loopback helpers the live-view tests share: a free port, and whether something listens.

import net from "node:net";

/** A free TCP port on loopback. */
export async function freePort() {
  return await new Promise((resolve, reject) => {
    const s = net.createServer();
    s.on("error", reject);
    s.listen(0, "127.0.0.1", () => {
      const { port } = s.address();
      s.close(() => resolve(port));
    });
  });
}

/** Whether something accepts a TCP connection on loopback `port` now. */
export async function accepts(port) {
  return await new Promise((resolve) => {
    const c = net.connect(port, "127.0.0.1");
    c.on("connect", () => (c.destroy(), resolve(true)));
    c.on("error", () => resolve(false));
  });
}
