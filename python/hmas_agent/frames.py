"""The wire of protocol version 1 (docs/protocol.md, "Frames" and "Beats").

This module exists so that every byte an external agent reads or writes is described in one
place: the three frames as ctypes structures with the iceoryx2 type names hmas opens its
services with, the status codes of a state, and the beat datagram. Nothing here talks to a
run; the tests hold these layouts against the tables of docs/protocol.md.
"""

from __future__ import annotations

import ctypes
import struct

__all__ = [
    "PROTOCOL",
    "STATUS_RUNNING",
    "STATUS_OVER",
    "STATUS_CUT_OFF",
    "STATUS_NAMES",
    "PHASE_COMPUTING",
    "PHASE_WAITING",
    "PHASE_DONE",
    "AgentState",
    "StateHeader",
    "ControlFrame",
    "BEAT_HEAD",
    "encode_beat",
    "decode_beat",
]

#: The protocol version this package speaks (the `protocol` of `info`, model.json and the
#: declaration).
PROTOCOL = 1

#: `StateHeader.status`: the run goes on; answer this state.
STATUS_RUNNING = 0
#: `StateHeader.status`: the run is over (the horizon was reached, or the state would have
#: left the finite numbers).
STATUS_OVER = 1
#: `StateHeader.status`: the run was cut off.
STATUS_CUT_OFF = 2
#: A word for each status, for messages.
STATUS_NAMES = {STATUS_RUNNING: "running", STATUS_OVER: "over", STATUS_CUT_OFF: "cut off"}

#: Beat phase: computing a control.
PHASE_COMPUTING = 0
#: Beat phase: waiting for a state.
PHASE_WAITING = 1
#: Beat phase: done, ending (the last beat a process sends).
PHASE_DONE = 2


class AgentState(ctypes.Structure):
    """One agent's position, an element of the `state` slice (size 24, align 8).

    `x` is `f64[3]`; its third component is 0 in a scenario of dimension 2."""

    _fields_ = [("x", ctypes.c_double * 3)]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the payload: `hmas_AgentState`."""
        return "hmas_AgentState"


class StateHeader(ctypes.Structure):
    """The user header of every `state` sample (size 88, align 8).

    `tick` is k, `t` = k·dt; `formation` and `coupling` index model.json's `formations` and
    `couplings.matrices`; `status` is one of the `STATUS_*` codes; `missed` and `rejected`
    count the controls the plant replaced and refused so far; `loop_ns` is the loop time of
    tick k − 1 and `published_ns` when the plant published the state (CLOCK_MONOTONIC, ns);
    `scenario_hash` the SHA-256 of the scenario text."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("t", ctypes.c_double),
        ("formation", ctypes.c_uint32),
        ("coupling", ctypes.c_uint32),
        ("status", ctypes.c_uint32),
        ("missed", ctypes.c_uint32),
        ("rejected", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("loop_ns", ctypes.c_uint64),
        ("published_ns", ctypes.c_uint64),
        ("scenario_hash", ctypes.c_uint8 * 32),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the user header: `hmas_StateHeader`."""
        return "hmas_StateHeader"


class ControlFrame(ctypes.Structure):
    """One agent's control for one tick, an element of a `control` sample (size 112, align 8).

    The plant holds `coupling + u + c_i·w` over the tick; `phi_min` is the least φ_ij (+inf
    without partners, never NaN); `woke_ns` and `sent_ns` are CLOCK_MONOTONIC nanoseconds
    (0: not measured). Its iceoryx2 type name is `hmas_Control` (the Python name differs so
    that `hmas_agent.Control`, the law's answer, can keep the plain one)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("agent", ctypes.c_uint32),
        ("_pad", ctypes.c_uint32),
        ("coupling", ctypes.c_double * 3),
        ("u", ctypes.c_double * 3),
        ("w", ctypes.c_double * 3),
        ("phi_min", ctypes.c_double),
        ("woke_ns", ctypes.c_uint64),
        ("sent_ns", ctypes.c_uint64),
    ]

    @staticmethod
    def type_name() -> str:
        """The iceoryx2 type name of the payload: `hmas_Control`."""
        return "hmas_Control"


#: The fixed head of a beat: tick (u64), phase (u8), misses (u32), pid (u32), little-endian,
#: no padding (17 bytes); the process name follows, UTF-8, to the end of the datagram.
BEAT_HEAD = struct.Struct("<QBII")


def encode_beat(tick: int, phase: int, pid: int, name: str, misses: int = 0) -> bytes:
    """The beat datagram: `tick` the last tick answered (0 before the first), `phase` one of
    the `PHASE_*` codes, `misses` 0 for an agent, `pid` as declared, `name` the process name
    (`agent-<index>`)."""
    return BEAT_HEAD.pack(tick, phase, misses, pid) + name.encode("utf-8")


def decode_beat(datagram: bytes) -> tuple[int, int, int, int, str]:
    """`(tick, phase, misses, pid, name)` of a beat datagram (what the supervisor reads)."""
    tick, phase, misses, pid = BEAT_HEAD.unpack_from(datagram)
    return tick, phase, misses, pid, datagram[BEAT_HEAD.size :].decode("utf-8")
