"""The beats that tell the run's supervisor this agent is alive (docs/protocol.md, "Beats").

It exists because the supervisor judges an agent by these datagrams alone: at least one every
10 ms while the agent waits and computes, sent without ever blocking. The agent's loop and
its waits call [`Beater.beat`]; nothing beats on a thread of its own, so an agent whose law
hangs falls silent, and the supervisor names it.
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path

from .frames import PHASE_DONE, encode_beat

__all__ = ["Beater", "BEAT_NS", "RETRY_NS"]

#: Beat at least this often (ns): half the protocol's 10 ms, so that a late wake-up of the
#: process still keeps within it.
BEAT_NS = 5_000_000
#: A beat the supervisor's queue could not take is tried again this much later (ns).
RETRY_NS = 1_000_000


class Beater:
    """The beats of one process, `name` (`agent-<index>`) with `pid`, to
    `<root>/supervisor.sock` over a non-blocking Unix datagram socket."""

    def __init__(self, root: str | os.PathLike, name: str, pid: int | None = None) -> None:
        self.address = str(Path(root) / "supervisor.sock")
        self.name = name
        self.pid = os.getpid() if pid is None else pid
        #: The last tick answered (0 before the first).
        self.tick = 0
        #: Beats sent, and beats the supervisor's queue refused (tried again).
        self.sent = 0
        self.full = 0
        self._socket = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
        self._socket.setblocking(False)
        self._last = 0

    def beat(self, phase: int, *, force: bool = False) -> None:
        """Sends a beat of `phase` if one is due (or `force`): never blocks."""
        now = time.monotonic_ns()
        if force or now - self._last >= BEAT_NS:
            self._last = now if self._send(phase) else now - (BEAT_NS - RETRY_NS)

    def _send(self, phase: int) -> bool:
        """One beat; False when the supervisor's queue was full (worth trying again soon)."""
        try:
            self._socket.sendto(encode_beat(self.tick, phase, self.pid, self.name), self.address)
        except BlockingIOError:
            self.full += 1
            return False
        except OSError:
            # No supervisor (gone, or not listening yet): nothing to tell, nothing to retry.
            return True
        self.sent += 1
        return True

    def done(self) -> None:
        """The last beat, phase 2 (done, ending): tried for up to 10 ms while the queue is
        full."""
        deadline = time.monotonic_ns() + 10 * RETRY_NS
        while not self._send(PHASE_DONE) and time.monotonic_ns() < deadline:
            time.sleep(RETRY_NS / 1e9)

    def close(self) -> None:
        """Closes the socket."""
        self._socket.close()
