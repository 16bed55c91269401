"""A small Python client of a live `hmas run`, over iceoryx2's Python bindings (PyPI `iceoryx2`).

    from hmas_client import RunClient

    with RunClient("41237-9f3a0c11") as run:     # the id `hmas run` prints on stderr
        state = run.receive_state(timeout=10)    # header fields + the N positions
        reply = run.trigger("transform1", timeout=10)
        print(reply.outcome_name, reply.tick, reply.reason)

What it mirrors (iceoryx2-link/src/frames.rs, iceoryx2-link/src/services.rs, iceoryx2-link/src/run.rs, plumbing/src/run.rs):

* the frames as `ctypes` structures with the Rust side's type names: `hmas_AgentState` and
  `hmas_StateHeader` are the agent package's (`hmas_agent.frames`, docs/protocol.md), the
  trigger's `hmas_TriggerRequest` and `hmas_TriggerReply` this module's; their sizes and field
  offsets are checked when this module is imported, against the layout tables in frames.rs;
* a run's iceoryx2 configuration: iceoryx2's defaults (no config file read, as the Rust side's
  `Config::default()`) with the prefix `hmas_<id>_` and the root path `<base>/<id>/`;
* the services `state` (pub-sub, a slice of `hmas_AgentState` with the user header
  `hmas_StateHeader`) and `trigger` (request-response `hmas_TriggerRequest` →
  `hmas_TriggerReply`).

What opening needs with iceoryx2 0.10: the services are *opened*, never created (`open()`, not
`open_or_create()`, so a client that comes too early cannot create a service with other
limits; it retries until the run's processes have created it). An opener is checked only on
the settings it names: the payload, user-header and header types must match (type name,
size, alignment, and for `state` the dynamic, slice variant), while limits the client does
not set (`max_publishers`, `max_subscribers`, `max_nodes`, buffer and history sizes) are not
compared at all. `enable_safe_overflow` likewise is compared only when the opener sets it: this
client sets it from the run's mode (the `mode=` line of `<root>/info`: realtime → on,
lockstep → off), so a client that misjudges the run fails to open instead of silently
receiving. The node has signal handling disabled, as every node of the run.

One flaw of the 0.10 bindings is worked around: for a slice payload, `Sample.payload()` gives
a `Slice` whose length is the payload's size in bytes, not its number of elements (iceoryx2
issue #1533), so `receive_state` reads the element count from the sample's iceoryx2 header
(`header.number_of_elements`) and maps the agents with ctypes itself.

The client's node lives under the run's root path: close it (`close()`, or leave the `with`
block) before the run ends, or the run's final cleanup removes its files under it.
"""

from __future__ import annotations

import ctypes
import time
from dataclasses import dataclass
from pathlib import Path

import iceoryx2 as iox2
from hmas_agent.frames import STATUS_RUNNING, AgentState, StateHeader

# The default base directory of the per-run root paths (plumbing/src/run.rs DEFAULT_BASE).
DEFAULT_BASE = Path("/tmp/hmas")
# Where POSIX shared memory lives on Linux.
SHM_DIR = Path("/dev/shm")
# The file in a run's root that says what the run is (hmas_runtime::RunDir::INFO).
INFO_FILE = "info"

# Byte capacities of the text fields (frames.rs LABEL_CAP, REASON_CAP).
LABEL_CAP = 64
REASON_CAP = 192

# TriggerReply.outcome (frames.rs outcome_code).
OUTCOMES = {0: "taken", 1: "refused", 2: "deferred"}

# How often the client looks for a sample or a response while it waits.
POLL = 0.001


class TriggerRequest(ctypes.Structure):
    """A request to raise an event: the request of `trigger` (size 68, align 4)."""

    _fields_ = [("label", ctypes.c_uint8 * LABEL_CAP), ("len", ctypes.c_uint32)]

    @staticmethod
    def type_name() -> str:
        return "hmas_TriggerRequest"


class TriggerReply(ctypes.Structure):
    """The coordinator's answer: the response of `trigger` (size 208, align 8)."""

    _fields_ = [
        ("tick", ctypes.c_uint64),
        ("len", ctypes.c_uint32),
        ("outcome", ctypes.c_uint8),
        ("_pad", ctypes.c_uint8 * 3),
        ("reason", ctypes.c_uint8 * REASON_CAP),
    ]

    @staticmethod
    def type_name() -> str:
        return "hmas_TriggerReply"


# The layout tables of iceoryx2-link/src/frames.rs: (type, size, align, {field: offset}).
LAYOUTS = [
    (AgentState, 24, 8, {"x": 0}),
    (
        StateHeader,
        88,
        8,
        {
            "tick": 0,
            "t": 8,
            "formation": 16,
            "coupling": 20,
            "status": 24,
            "missed": 28,
            "rejected": 32,
            "_pad": 36,
            "loop_ns": 40,
            "published_ns": 48,
            "scenario_hash": 56,
        },
    ),
    (TriggerRequest, 68, 4, {"label": 0, "len": 64}),
    (TriggerReply, 208, 8, {"tick": 0, "len": 8, "outcome": 12, "_pad": 13, "reason": 16}),
]


def check_layouts() -> None:
    """Raises AssertionError when a mirror's layout differs from frames.rs."""
    for ty, size, align, offsets in LAYOUTS:
        got = (ctypes.sizeof(ty), ctypes.alignment(ty))
        assert got == (size, align), f"{ty.__name__}: size, align {got}, want {(size, align)}"
        for name, off in offsets.items():
            got_off = getattr(ty, name).offset
            assert got_off == off, f"{ty.__name__}.{name} at {got_off}, want {off}"
        assert [f[0] for f in ty._fields_] == list(offsets), f"{ty.__name__}: fields differ"


check_layouts()


def put_str(buf, s: str) -> int:
    """Writes `s` as UTF-8 into the byte array `buf` (truncated at a character boundary, the
    rest zero) and returns the number of bytes written (frames.rs put_str)."""
    data = s.encode("utf-8")
    n = min(len(data), len(buf))
    # Back off to a character boundary: never end inside a multi-byte sequence.
    while n < len(data) and n > 0 and (data[n] & 0xC0) == 0x80:
        n -= 1
    for i in range(len(buf)):
        buf[i] = data[i] if i < n else 0
    return n


def get_str(buf, length: int) -> str:
    """The text of `length` bytes of `buf`: its longest valid UTF-8 prefix (frames.rs get_str)."""
    data = bytes(buf)[: min(length, len(buf))]
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        return data[: e.start].decode("utf-8")


def prefix_of(run_id: str) -> str:
    """The iceoryx2 prefix of a run, `hmas_<id>_`."""
    return f"hmas_{run_id}_"


def run_config(run_id: str, base: Path = DEFAULT_BASE):
    """The iceoryx2 configuration of run `run_id`: the defaults (no config file is read), with
    the run's prefix and root path (with a trailing slash)."""
    config = iox2.config.default()
    config.global_cfg.prefix = iox2.FileName.new(prefix_of(run_id))
    root = str(Path(base) / run_id).rstrip("/") + "/"
    config.global_cfg.root_path = iox2.Path.new(root)
    return config


def read_info(run_id: str, base: Path = DEFAULT_BASE) -> dict[str, str]:
    """The `key=value` lines of the run's `<root>/info` (scenario, agents, mode, wait, out)."""
    text = (Path(base) / run_id / INFO_FILE).read_text(encoding="utf-8")
    return dict(line.split("=", 1) for line in text.splitlines() if "=" in line)


def shm_leftovers(run_id: str) -> list[Path]:
    """The names in /dev/shm that carry the run's prefix."""
    prefix = prefix_of(run_id)
    return sorted(p for p in SHM_DIR.iterdir() if p.name.startswith(prefix))


@dataclass(frozen=True)
class State:
    """A `state` sample, copied out of shared memory."""

    tick: int
    t: float
    # The formation's index among the scenario's formations *sorted by name* (the model keeps
    # them in a BTreeMap), whatever their order in the file; likewise the coupling.
    formation: int
    coupling: int
    status: int
    missed: int
    rejected: int
    loop_ns: int
    scenario_hash: bytes
    # The N positions, agent order, each (x, y, z).
    positions: tuple[tuple[float, float, float], ...]

    @property
    def stopped(self) -> bool:
        return self.status != STATUS_RUNNING


@dataclass(frozen=True)
class Reply:
    """A `trigger` reply, copied out of shared memory."""

    tick: int
    outcome: int
    reason: str

    @property
    def outcome_name(self) -> str:
        return OUTCOMES.get(self.outcome, f"unknown ({self.outcome})")


class RunClient:
    """One client node of a live run, with a `state` subscriber and a `trigger` client.

    `timeout` bounds how long the constructor waits for the run's root and services to exist
    (the run's processes create them while starting)."""

    def __init__(
        self,
        run_id: str,
        base: Path = DEFAULT_BASE,
        name: str = "python-client",
        timeout: float = 20.0,
    ) -> None:
        self.run_id = run_id
        self.base = Path(base)
        deadline = time.monotonic() + timeout
        info_path = self.base / run_id / INFO_FILE
        while not info_path.is_file():
            if time.monotonic() > deadline:
                raise TimeoutError(f"{info_path} did not appear within {timeout} s")
            time.sleep(0.01)
        self.info = read_info(run_id, self.base)
        self.agents = int(self.info["agents"])
        mode = self.info.get("mode", "")
        if mode not in ("realtime", "lockstep"):
            raise ValueError(f"{info_path}: mode={mode!r}, want realtime or lockstep")
        self.safe_overflow = mode == "realtime"
        self._subscriber = None
        self._client = None
        self._node = (
            iox2.NodeBuilder.new()
            .name(iox2.NodeName.new(name))
            .config(run_config(run_id, self.base))
            .signal_handling_mode(iox2.SignalHandlingMode.Disabled)
            .create(iox2.ServiceType.Ipc)
        )
        try:
            self._state_service = self._open(
                lambda: self._node.service_builder(iox2.ServiceName.new("state"))
                .publish_subscribe(iox2.Slice[AgentState])
                .user_header(StateHeader)
                .enable_safe_overflow(self.safe_overflow)
                .open(),
                iox2.PublishSubscribeOpenError,
                deadline,
            )
            self._subscriber = self._state_service.subscriber_builder().create()
            self._trigger_service = self._open(
                lambda: self._node.service_builder(iox2.ServiceName.new("trigger"))
                .request_response(TriggerRequest, TriggerReply)
                .open(),
                iox2.RequestResponseOpenError,
                deadline,
            )
            self._client = self._trigger_service.client_builder().create()
        except BaseException:
            self.close()
            raise

    @staticmethod
    def _open(open_fn, error, deadline: float):
        """Opens a service, retrying while it does not exist yet."""
        while True:
            try:
                return open_fn()
            except error as e:
                if "DoesNotExist" not in str(e) or time.monotonic() > deadline:
                    raise
            time.sleep(0.01)

    def receive_state(self, timeout: float = 10.0, running: bool = True) -> State:
        """The next `state` sample (with `running`, the next one of a running run: a stopped
        frame raises RuntimeError), copied out; TimeoutError when none comes in `timeout`."""
        deadline = time.monotonic() + timeout
        while True:
            sample = self._subscriber.receive()
            if sample is not None:
                try:
                    state = self._copy_state(sample)
                finally:
                    sample.delete()
                if running and state.stopped:
                    raise RuntimeError(f"run {self.run_id} stopped at tick {state.tick}")
                return state
            if time.monotonic() > deadline:
                raise TimeoutError(f"no state sample of run {self.run_id} within {timeout} s")
            time.sleep(POLL)

    def _copy_state(self, sample) -> State:
        h = sample.user_header().contents
        # The element count as the Rust publisher wrote it. Not `sample.payload().len()`:
        # the 0.10 bindings give a slice of their byte length there, N · 24 elements
        # (iceoryx2 issue #1533), so the slice is rebuilt from the header's count.
        n = int(sample.header.number_of_elements)
        if n != self.agents:
            raise ValueError(f"state slice of {n} agents, the run has {self.agents}")
        agents = (AgentState * n).from_address(sample.payload_ptr)
        positions = tuple(tuple(float(v) for v in a.x) for a in agents)
        return State(
            tick=int(h.tick),
            t=float(h.t),
            formation=int(h.formation),
            coupling=int(h.coupling),
            status=int(h.status),
            missed=int(h.missed),
            rejected=int(h.rejected),
            loop_ns=int(h.loop_ns),
            scenario_hash=bytes(h.scenario_hash),
            positions=positions,
        )

    def trigger(self, label: str, timeout: float = 10.0) -> Reply:
        """Raises the event `label` and waits for the coordinator's reply (it answers on the
        tick after the request came in); TimeoutError when none comes in `timeout`."""
        req = TriggerRequest()
        req.len = put_str(req.label, label)
        pending = self._client.send_copy(req)
        deadline = time.monotonic() + timeout
        try:
            while True:
                response = pending.receive()
                if response is not None:
                    try:
                        raw = ctypes.string_at(response.payload_ptr, ctypes.sizeof(TriggerReply))
                    finally:
                        response.delete()
                    r = TriggerReply.from_buffer_copy(raw)
                    return Reply(int(r.tick), int(r.outcome), get_str(r.reason, r.len))
                if time.monotonic() > deadline:
                    raise TimeoutError(f"no reply to trigger {label!r} within {timeout} s")
                time.sleep(POLL)
        finally:
            pending.delete()

    def close(self) -> None:
        """Releases the ports and the node (their files and shared memory go with them)."""
        for port in (self._client, self._subscriber):
            if port is not None:
                port.delete()
        self._client = self._subscriber = None
        self._state_service = self._trigger_service = None
        # The node has no delete(): dropping the last reference ends it.
        self._node = None

    def __enter__(self) -> RunClient:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
