#!/usr/bin/env python3
"""Check an hmas recording (MCAP with protobuf messages, docs/recording.md) with the official
Python readers.

    check_recording.py FILE.mcap --scenario SCENARIO.toml [--expect-complete]

What is checked:

* The file reads from its header to its footer and closing magic, with every chunk CRC and
  the data-section CRC right (a linear pass of `mcap.stream_reader.StreamReader`).
* Every message of every channel decodes with `mcap_protobuf.decoder.DecoderFactory` through
  `mcap.reader.make_reader(...).iter_decoded_messages()`, i.e. from nothing but the
  FileDescriptorSet the file carries, as a foreign reader decodes it. A decoded message has
  no field its schema does not know, re-encodes to the bytes stored, and (hmas.State,
  hmas.Metrics) holds only finite numbers.
* Every channel has message encoding `protobuf` and a `protobuf` schema named as its topic
  requires; every schema's FileDescriptorSet is self-contained (every import is in it) and
  defines the schema's message. An `hmas.*` schema defines that message, and every hmas
  message it refers to, with the fields of format/proto/hmas.proto (names, numbers, types,
  repeated / proto3 `optional`); the scene's schema is `foxglove.SceneUpdate`, defined by the
  file `foxglove/SceneUpdate.proto` of the set (Foxglove's own published schema).
* The channels /hmas/state, /hmas/metrics, /hmas/events and /foxglove/scene exist (events may
  have no message); /hmas/state, /hmas/metrics and /foxglove/scene have messages; the only
  other channel allowed is /hmas/latency (hmas.Latency).
* The attachment `scenario.toml` holds the scenario's bytes exactly; the metadata record
  `hmas` has `version`, `encoding` = protobuf, the scenario's `name`, `scenario_sha256` (hex
  SHA-256 of those bytes), `scenario` (the same text), `record_every` and `scene_hz`. A
  closing record `hmas.run`, where there is one, agrees with the messages: `last_tick` and
  `t_end` with the last state, `final_metrics` with the last metrics message, `events_taken`
  with the taken events.
* On every channel, log times are non-decreasing in file order and the messages' sequence
  numbers count 0, 1, 2, ... On /hmas/state, metrics and
  events, log_time == publish_time == round(t * 1e9) of the message's `t`; state ticks
  strictly increase, `t` is `tick * dt`, the agents are 1..N of the scenario with vectors of
  its `dim`, and formation/coupling names are the scenario's. Metrics: `min_clearance` is
  absent (proto3 `optional`, HasField false) exactly when the scenario has no obstacle,
  `min_separation` exactly with one agent. Events: cause in {time, guard, external, fault},
  outcome in {taken, refused, deferred, noted}, noted exactly for cause fault (whose label is
  stop, hold, resume or restart and whose `to` is empty), `from`/`to` formations of the
  scenario, `to` empty when refused. Scene: every entity's timestamp is the message's log time. Latency: ticks
  strictly increase.
* With --expect-complete, the file is also whole: it has a summary section
  (`get_summary()` is not None) whose statistics (message, channel, schema, chunk,
  attachment and metadata counts, first and last log time) match what was read, an
  attachment and metadata index, and the closing record `hmas.run`.

Prints `checked N messages on K channels` and exits 0, or prints every problem found (up to
a limit) to stderr and exits 1. The test suite imports `check_recording()` from here.
"""

from __future__ import annotations

import argparse
import hashlib
import io
import json
import math
import re
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from google.protobuf import unknown_fields
from google.protobuf.descriptor import FieldDescriptor
from google.protobuf.descriptor_pb2 import FieldDescriptorProto, FileDescriptorSet
from google.protobuf.message import Message as ProtoMessage
from mcap.reader import make_reader
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
)
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap_protobuf.decoder import DecoderFactory

REPO = Path(__file__).resolve().parents[2]
PROTO_FILE = REPO / "format" / "proto" / "hmas.proto"

ENCODING = "protobuf"
# Topic -> schema name, for the channels every recording must have (docs/recording.md).
REQUIRED_CHANNELS = {
    "/hmas/state": "hmas.State",
    "/hmas/metrics": "hmas.Metrics",
    "/hmas/events": "hmas.Event",
    "/foxglove/scene": "foxglove.SceneUpdate",
}
# Topics that must carry at least one message (events may be empty: a run without events).
NON_EMPTY = ("/hmas/state", "/hmas/metrics", "/foxglove/scene")
# Channels whose messages carry simulated time `t` (log_time == round(t * 1e9)).
TIMED = ("/hmas/state", "/hmas/metrics", "/hmas/events")
# Channels that may exist, with the schema they must have.
OPTIONAL_CHANNELS = {"/hmas/latency": "hmas.Latency"}
# Channels whose numbers are all finite.
FINITE = ("/hmas/state", "/hmas/metrics")
# The file of Foxglove's FileDescriptorSet that defines the scene's message.
SCENE_FILE = "foxglove/SceneUpdate.proto"

EVENT_CAUSES = {"time", "guard", "external", "fault"}
EVENT_OUTCOMES = {"taken", "refused", "deferred", "noted"}
# What the supervisor of `hmas run` does about a fault (cause fault, outcome noted).
FAULT_ACTIONS = {"stop", "hold", "resume", "restart"}

ATTACHMENT_NAME = "scenario.toml"
METADATA_NAME = "hmas"
METADATA_KEYS = ("version", "encoding", "name", "scenario_sha256", "scenario", "record_every", "scene_hz")
RUN_METADATA_NAME = "hmas.run"
RUN_METADATA_KEYS = ("last_tick", "t_end", "final_metrics", "events_taken")
MAX_PROBLEMS = 25


class CheckError(Exception):
    """The recording breaks docs/recording.md; `problems` lists what was found."""

    def __init__(self, path: Path, problems: list[str]):
        self.path = path
        self.problems = problems
        super().__init__(f"{path}: " + "; ".join(problems))

    def __str__(self) -> str:
        lines = [f"{self.path}: {len(self.problems)} problem(s)"]
        lines += [f"  - {p}" for p in self.problems]
        return "\n".join(lines)


@dataclass
class Report:
    """What a successful check saw; the tests look into it. Messages are plain dicts
    (`to_dict`): an absent optional field is None."""

    path: Path
    messages: int = 0
    channels: int = 0
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    header: Header | None = None
    metadata: dict[str, str] = field(default_factory=dict)  # the `hmas` record
    run_metadata: dict[str, str] | None = None  # the `hmas.run` record, if any
    attachment: bytes = b""
    state_ticks: list[int] = field(default_factory=list)
    first_state: dict[str, Any] | None = None
    last_state: dict[str, Any] | None = None
    last_metrics: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    has_summary: bool = False
    log_range: tuple[int, int] | None = None  # first and last log_time of all messages
    chunks: int = 0

    def summary_line(self) -> str:
        return f"checked {self.messages} messages on {self.channels} channels"


# --- messages as plain values ----------------------------------------------------------------


def to_dict(msg: ProtoMessage) -> dict[str, Any]:
    """A decoded message as a dict with the .proto's field names, every field present: lists
    for repeated fields, dicts for messages, None for an absent proto3 `optional` field."""
    out: dict[str, Any] = {}
    for f in msg.DESCRIPTOR.fields:
        value = getattr(msg, f.name)
        if f.is_repeated:
            if f.type == FieldDescriptor.TYPE_MESSAGE:
                out[f.name] = [to_dict(v) for v in value]
            else:
                out[f.name] = list(value)
        elif f.type == FieldDescriptor.TYPE_MESSAGE:
            out[f.name] = to_dict(value) if msg.HasField(f.name) else None
        elif f.has_presence and not msg.HasField(f.name):
            out[f.name] = None
        else:
            out[f.name] = value
    return out


def _unknown_fields(msg: ProtoMessage, where: str = "") -> list[str]:
    """Paths of the fields of `msg` (nested messages included) its schema does not define."""
    found = [f"{where or '(top level)'}: field number {u.field_number}" for u in unknown_fields.UnknownFieldSet(msg)]
    for f, value in msg.ListFields():
        if f.type != FieldDescriptor.TYPE_MESSAGE:
            continue
        if f.is_repeated:
            for i, v in enumerate(value):
                found += _unknown_fields(v, f"{where}{'.' if where else ''}{f.name}[{i}]")
        else:
            found += _unknown_fields(value, f"{where}{'.' if where else ''}{f.name}")
    return found


def _known_size(msg: ProtoMessage) -> int:
    """The encoded size of `msg` without its unknown fields (nested ones included); `msg` is
    left as it was."""
    if not unknown_fields.UnknownFieldSet(msg) and msg.DESCRIPTOR.full_name in _FLAT:
        return msg.ByteSize()
    copy = type(msg)()
    copy.CopyFrom(msg)
    copy.DiscardUnknownFields()
    return copy.ByteSize()


# Messages with no message-typed field: their unknown fields are all at the top level.
_FLAT = {"hmas.Metrics", "hmas.Event", "hmas.Latency"}


def _finite(msg: ProtoMessage) -> bool:
    """Whether every number of a State or Metrics message is finite (fast path of _not_finite)."""
    if msg.DESCRIPTOR.full_name == "hmas.State":
        isfinite = math.isfinite
        return isfinite(msg.t) and all(
            all(map(isfinite, a.x)) and all(map(isfinite, a.u)) and all(map(isfinite, a.w)) and all(map(isfinite, a.coupling))
            and (not a.HasField("phi_min") or isfinite(a.phi_min))
            for a in msg.agents
        )
    return not _not_finite(msg)


def _not_finite(msg: ProtoMessage, where: str = "") -> list[str]:
    """`path = value` of every double or float of `msg` (nested included) that is not finite."""
    found = []
    for f, value in msg.ListFields():
        path = f"{where}{'.' if where else ''}{f.name}"
        if f.type == FieldDescriptor.TYPE_MESSAGE:
            items = value if f.is_repeated else [value]
            for i, v in enumerate(items):
                found += _not_finite(v, f"{path}[{i}]" if f.is_repeated else path)
        elif f.type in (FieldDescriptor.TYPE_DOUBLE, FieldDescriptor.TYPE_FLOAT):
            items = value if f.is_repeated else [value]
            for i, v in enumerate(items):
                if not math.isfinite(v):
                    found.append(f"{path}[{i}] = {v}" if f.is_repeated else f"{path} = {v}")
    return found


# --- hmas.proto ------------------------------------------------------------------------------

_SCALARS = {
    "double": FieldDescriptorProto.TYPE_DOUBLE,
    "float": FieldDescriptorProto.TYPE_FLOAT,
    "int64": FieldDescriptorProto.TYPE_INT64,
    "uint64": FieldDescriptorProto.TYPE_UINT64,
    "int32": FieldDescriptorProto.TYPE_INT32,
    "fixed64": FieldDescriptorProto.TYPE_FIXED64,
    "fixed32": FieldDescriptorProto.TYPE_FIXED32,
    "bool": FieldDescriptorProto.TYPE_BOOL,
    "string": FieldDescriptorProto.TYPE_STRING,
    "bytes": FieldDescriptorProto.TYPE_BYTES,
    "uint32": FieldDescriptorProto.TYPE_UINT32,
    "sfixed32": FieldDescriptorProto.TYPE_SFIXED32,
    "sfixed64": FieldDescriptorProto.TYPE_SFIXED64,
    "sint32": FieldDescriptorProto.TYPE_SINT32,
    "sint64": FieldDescriptorProto.TYPE_SINT64,
}
_TYPE_NAMES = {v: k for k, v in _SCALARS.items()} | {FieldDescriptorProto.TYPE_MESSAGE: "message"}


@dataclass(frozen=True)
class FieldSpec:
    """One field as hmas.proto declares it."""

    name: str
    number: int
    type: int  # FieldDescriptorProto.TYPE_*
    type_name: str  # ".hmas.Agent" for a message field, "" for a scalar
    repeated: bool
    optional: bool  # proto3 `optional` (explicit presence)

    def show(self) -> str:
        kind = self.type_name.lstrip(".") or _TYPE_NAMES.get(self.type, str(self.type))
        label = "repeated " if self.repeated else "optional " if self.optional else ""
        return f"{label}{kind} {self.name} = {self.number}"


def parse_proto(text: str) -> tuple[str, dict[str, list[FieldSpec]]]:
    """(package, message name -> fields) of a .proto file as simple as hmas.proto: proto3,
    top-level messages of scalar, message-typed, repeated and `optional` fields."""
    text = re.sub(r"//[^\n]*", "", text)
    text = re.sub(r"/\*.*?\*/", "", text, flags=re.S)
    package = re.search(r"^\s*package\s+([\w.]+)\s*;", text, re.M)
    pkg = package.group(1) if package else ""
    messages: dict[str, list[FieldSpec]] = {}
    for m in re.finditer(r"\bmessage\s+(\w+)\s*\{([^{}]*)\}", text):
        fields = []
        for f in re.finditer(r"(?:(optional|repeated)\s+)?([\w.]+)\s+(\w+)\s*=\s*(\d+)\s*;", m.group(2)):
            label, kind, name, number = f.groups()
            if kind in _SCALARS:
                ftype, type_name = _SCALARS[kind], ""
            else:
                ftype = FieldDescriptorProto.TYPE_MESSAGE
                type_name = kind if kind.startswith(".") else f".{pkg}.{kind}" if "." not in kind else f".{kind}"
            fields.append(FieldSpec(name, int(number), ftype, type_name, label == "repeated", label == "optional"))
        messages[m.group(1)] = fields
    return pkg, messages


_PROTO: tuple[str, dict[str, list[FieldSpec]]] | None = None


def hmas_proto() -> tuple[str, dict[str, list[FieldSpec]]]:
    """format/proto/hmas.proto, parsed once."""
    global _PROTO
    if _PROTO is None:
        _PROTO = parse_proto(PROTO_FILE.read_text(encoding="utf-8"))
    return _PROTO


def _fields_of(descriptor) -> list[FieldSpec]:
    """The fields of a DescriptorProto as FieldSpecs."""
    out = []
    for f in descriptor.field:
        out.append(
            FieldSpec(
                f.name,
                f.number,
                f.type,
                f.type_name if f.type == FieldDescriptorProto.TYPE_MESSAGE else "",
                f.label == FieldDescriptorProto.LABEL_REPEATED,
                f.proto3_optional,
            )
        )
    return out


def check_schema(topic: str, schema: Schema) -> list[str]:
    """What is wrong with the schema record of the channel on `topic`: its encoding, its name,
    and its FileDescriptorSet (see the module's doc)."""
    problems = []
    want = REQUIRED_CHANNELS.get(topic) or OPTIONAL_CHANNELS.get(topic)
    if schema.encoding != ENCODING:
        problems.append(f"{topic}: schema encoding {schema.encoding!r}, expected {ENCODING!r}")
    if want is not None and schema.name != want:
        problems.append(f"{topic}: schema {schema.name!r}, expected {want!r}")
    if schema.encoding != ENCODING:
        return problems
    try:
        fds = FileDescriptorSet.FromString(schema.data)
    except Exception as exc:
        return problems + [f"{topic}: the schema data of {schema.name} is not a FileDescriptorSet: {type(exc).__name__}: {exc}"]
    files = {fd.name: fd for fd in fds.file}
    if len(files) != len(fds.file):
        dup = [n for n, k in Counter(fd.name for fd in fds.file).items() if k > 1]
        problems.append(f"{topic}: the FileDescriptorSet of {schema.name} holds {dup} more than once")
    for fd in fds.file:
        missing = [d for d in fd.dependency if d not in files]
        if missing:
            problems.append(f"{topic}: the FileDescriptorSet of {schema.name} is not self-contained: {fd.name} imports {missing}, which it does not hold")
    # Message full name -> (file, DescriptorProto), top-level messages.
    defined = {}
    for fd in fds.file:
        for m in fd.message_type:
            defined[f"{fd.package}.{m.name}" if fd.package else m.name] = (fd, m)
    if schema.name not in defined:
        problems.append(f"{topic}: the FileDescriptorSet of {schema.name} does not define the message {schema.name}")
        return problems
    if schema.name.startswith("hmas."):
        problems += _check_hmas_messages(topic, schema.name, defined)
    elif schema.name == "foxglove.SceneUpdate":
        fd, _m = defined[schema.name]
        if fd.name != SCENE_FILE:
            problems.append(f"{topic}: foxglove.SceneUpdate is defined in {fd.name!r}, not in Foxglove's {SCENE_FILE!r}")
    return problems


def _check_hmas_messages(topic: str, name: str, defined: dict) -> list[str]:
    """The message `name` and every hmas message it refers to, against hmas.proto."""
    pkg, proto = hmas_proto()
    problems = []
    todo, done = [name], set()
    while todo:
        full = todo.pop()
        if full in done:
            continue
        done.add(full)
        short = full.removeprefix(f"{pkg}.")
        want = proto.get(short)
        if want is None:
            problems.append(f"{topic}: {full} is not a message of {PROTO_FILE.relative_to(REPO)}")
            continue
        if full not in defined:
            problems.append(f"{topic}: the FileDescriptorSet does not define {full}, which {name} refers to")
            continue
        fd, desc = defined[full]
        if fd.syntax != "proto3":
            problems.append(f"{topic}: {full} is in a {fd.syntax or 'proto2'} file, hmas.proto is proto3")
        got = _fields_of(desc)
        if got != want:
            have = {f.name: f for f in got}
            need = {f.name: f for f in want}
            diffs = [f"{need[n].show()} is missing" for n in need if n not in have]
            diffs += [f"{have[n].show()} is not in hmas.proto" for n in have if n not in need]
            diffs += [f"{have[n].show()} (hmas.proto: {need[n].show()})" for n in need if n in have and have[n] != need[n]]
            if not diffs:
                diffs = ["the fields are in another order"]
            problems.append(f"{topic}: the schema's {full} differs from {PROTO_FILE.relative_to(REPO)}: " + "; ".join(diffs))
        for f in want:
            if f.type_name:
                todo.append(f.type_name.lstrip("."))
    return problems


# --- scenario ------------------------------------------------------------------------------


@dataclass
class Scenario:
    raw: bytes
    name: str | None
    dim: int | None
    dt: float | None
    agents: int | None
    obstacles: int
    formations: set[str] | None
    couplings: set[str] | None

    @staticmethod
    def load(path: Path) -> "Scenario":
        raw = path.read_bytes()
        doc = tomllib.loads(raw.decode("utf-8"))
        agents = doc.get("agents")
        formations = doc.get("formations")
        matrices = doc.get("coupling", {}).get("matrices")
        return Scenario(
            raw=raw,
            name=doc.get("name"),
            dim=doc.get("dim"),
            dt=doc.get("dt"),
            agents=len(agents) if isinstance(agents, list) else None,
            obstacles=len(doc.get("obstacles", [])),
            formations=set(formations) if isinstance(formations, dict) else None,
            couplings=set(matrices) if isinstance(matrices, dict) else None,
        )


# --- the check -----------------------------------------------------------------------------


class _Problems:
    def __init__(self) -> None:
        self.items: list[str] = []
        self.dropped = 0

    def add(self, text: str) -> None:
        if len(self.items) < MAX_PROBLEMS:
            self.items.append(text)
        else:
            self.dropped += 1

    def full(self) -> bool:
        return len(self.items) >= MAX_PROBLEMS

    def final(self) -> list[str]:
        if self.full():
            return self.items + [f"(stopped checking messages after the first {MAX_PROBLEMS} problems)"]
        return self.items


def _linear_pass(data: bytes, problems: _Problems) -> dict[str, Any]:
    """Read every record from the magic to the footer, validating CRCs; never raises."""
    seen: dict[str, Any] = {
        "header": None,
        "schemas": {},
        "channels": {},
        "messages": Counter(),  # channel id -> count
        "attachments": [],
        "metadata": [],
        "chunks": 0,
        "data_end": False,
        "footer": None,
        "statistics": None,
        "chunk_indexes": 0,
        "attachment_indexes": [],
        "metadata_indexes": [],
        "summary_schemas": {},
        "summary_channels": {},
        "complete": False,
    }
    records = 0
    in_summary = False
    try:
        reader = StreamReader(io.BytesIO(data), emit_chunks=True, validate_crcs=True)
        for record in reader.records:
            records += 1
            inner = breakup_chunk(record, validate_crc=True) if isinstance(record, Chunk) else [record]
            if isinstance(record, Chunk):
                seen["chunks"] += 1
            for r in inner:
                if isinstance(r, Header):
                    seen["header"] = r
                elif isinstance(r, Schema):
                    seen["summary_schemas" if in_summary else "schemas"][r.id] = r
                elif isinstance(r, Channel):
                    seen["summary_channels" if in_summary else "channels"][r.id] = r
                elif isinstance(r, Message):
                    if r.channel_id not in seen["channels"]:
                        problems.add(f"a message on channel id {r.channel_id} comes before that channel's record")
                    seen["messages"][r.channel_id] += 1
                elif isinstance(r, Attachment):
                    seen["attachments"].append(r)
                elif isinstance(r, Metadata):
                    seen["metadata"].append(r)
                elif isinstance(r, DataEnd):
                    seen["data_end"] = True
                    in_summary = True
                elif isinstance(r, Statistics):
                    seen["statistics"] = r
                elif isinstance(r, ChunkIndex):
                    seen["chunk_indexes"] += 1
                elif isinstance(r, AttachmentIndex):
                    seen["attachment_indexes"].append(r)
                elif isinstance(r, MetadataIndex):
                    seen["metadata_indexes"].append(r)
                elif isinstance(r, Footer):
                    seen["footer"] = r
        seen["complete"] = True
    except Exception as exc:  # the reader raises several kinds on a cut file
        problems.add(
            f"the file does not read to its end (truncated or corrupt): after {records} records, "
            f"{sum(seen['messages'].values())} messages and {seen['chunks']} chunks the reader "
            f"stopped with {type(exc).__name__}: {exc}"
        )
    return seen


class _Messages:
    """The order-dependent checks of the messages, fed one decoded message at a time."""

    def __init__(self, scenario: Scenario, report: Report, problems: _Problems, typed: set[str]):
        self.scenario = scenario
        self.typed = typed
        self.report = report
        self.problems = problems
        self.counts: Counter[str] = Counter()
        self.last_log: dict[str, int] = {}
        self.last_tick: int | None = None
        self.last_latency: int | None = None
        self.last_metrics: ProtoMessage | None = None
        self.first_state: ProtoMessage | None = None
        self.last_state: ProtoMessage | None = None
        self.log_range = [2**64, -1]

    def add(self, topic: str, msg: Message, value: ProtoMessage) -> None:
        self.counts[topic] += 1
        self.log_range[0] = min(self.log_range[0], msg.log_time)
        self.log_range[1] = max(self.log_range[1], msg.log_time)
        problems = self.problems
        if problems.full():
            return  # keep counting, stop checking
        where = f"{topic} message {self.counts[topic]} (log_time {msg.log_time})"
        if topic in self.last_log and msg.log_time < self.last_log[topic]:
            problems.add(f"{where}: log_time goes back from {self.last_log[topic]}")
        self.last_log[topic] = msg.log_time
        if msg.sequence != self.counts[topic] - 1:
            problems.add(f"{where}: sequence {msg.sequence}, expected {self.counts[topic] - 1} (each channel numbers its messages from 0)")
        encoded = value.SerializeToString()
        if encoded != msg.data:
            problems.add(f"{where}: the {value.DESCRIPTOR.full_name} decoded from it does not re-encode to the bytes stored")
        if len(encoded) > _known_size(value):
            # Unknown fields survive a decode and re-encode; name them (the slow way, rarely).
            unknown = _unknown_fields(type(value).FromString(msg.data))
            problems.add(f"{where}: fields its schema {value.DESCRIPTOR.full_name} does not define: {', '.join(unknown)}")
        if topic not in self.typed:
            return  # its schema is not the topic's: reported with the channels
        if topic in FINITE and not _finite(value):
            problems.add(f"{where} tick {value.tick}: not finite: {', '.join(_not_finite(value))}")
        if topic in TIMED:
            _check_times(where, value, msg, problems)
        if topic == "/hmas/state":
            if self.last_tick is not None and value.tick <= self.last_tick:
                problems.add(f"{where}: tick {value.tick} does not follow tick {self.last_tick}")
            self.last_tick = value.tick
            _check_state(where, value, self.scenario, problems)
            self.report.state_ticks.append(value.tick)
            if self.first_state is None:
                self.first_state = value
            self.last_state = value
        elif topic == "/hmas/metrics":
            _check_metrics(where, value, self.scenario, problems)
            self.last_metrics = value
        elif topic == "/hmas/events":
            _check_event(where, value, self.scenario, problems)
            self.report.events.append(to_dict(value))
        elif topic == "/foxglove/scene":
            _check_scene(where, value, msg, problems)
        elif topic == "/hmas/latency":
            if self.last_latency is not None and value.tick <= self.last_latency:
                problems.add(f"{where}: tick {value.tick} does not follow tick {self.last_latency}")
            self.last_latency = value.tick


def check_recording(path: str | Path, scenario_path: str | Path, expect_complete: bool = False) -> Report:
    """Check one recording against docs/recording.md; return a Report or raise CheckError."""
    path = Path(path)
    scenario = Scenario.load(Path(scenario_path))
    problems = _Problems()
    report = Report(path=path)
    data = path.read_bytes()

    seen = _linear_pass(data, problems)
    if not seen["complete"]:
        raise CheckError(path, problems.final())
    if not seen["data_end"]:
        problems.add("no DataEnd record")
    report.header = seen["header"]
    report.chunks = seen["chunks"]

    # The official reader, as a user would open the file, with the official protobuf decoder.
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True, decoder_factories=[DecoderFactory()])
        summary = reader.get_summary()
    except Exception as exc:
        problems.add(f"mcap.reader.make_reader cannot open the file: {type(exc).__name__}: {exc}")
        raise CheckError(path, problems.final())
    report.has_summary = summary is not None
    channels: dict[int, Channel] = dict(seen["channels"])
    schemas: dict[int, Schema] = dict(seen["schemas"])
    if summary is not None:
        for cid, ch in summary.channels.items():
            if cid in channels and channels[cid] != ch:
                problems.add(f"channel {cid} differs between the data and the summary section")
            channels.setdefault(cid, ch)
        for sid, sc in summary.schemas.items():
            if sid in schemas and schemas[sid] != sc:
                problems.add(f"schema {sid} differs between the data and the summary section")
            schemas.setdefault(sid, sc)

    # Channels and their schemas. A channel whose schema a decoder cannot be built from is
    # left out of the message pass (its problem is reported here).
    by_topic: dict[str, Channel] = {}
    readable: list[str] = []  # topics whose messages can be decoded
    typed: set[str] = set()  # ... and whose schema is the topic's (the content checks apply)
    probe = DecoderFactory()
    for cid, ch in sorted(channels.items()):
        if ch.topic in by_topic:
            problems.add(f"two channels on topic {ch.topic}")
        by_topic[ch.topic] = ch
        if ch.topic not in REQUIRED_CHANNELS and ch.topic not in OPTIONAL_CHANNELS:
            problems.add(f"{ch.topic}: not a channel hmas writes")
        if ch.message_encoding != ENCODING:
            problems.add(f"{ch.topic}: message encoding {ch.message_encoding!r}, expected {ENCODING!r}")
        sc = schemas.get(ch.schema_id)
        if sc is None:
            problems.add(f"{ch.topic}: no schema (schema id {ch.schema_id})")
            continue
        report.schemas[ch.topic] = sc.name
        for p in check_schema(ch.topic, sc):
            problems.add(p)
        try:
            decoder = probe.decoder_for(ch.message_encoding, sc)
        except Exception as exc:
            problems.add(f"{ch.topic}: mcap_protobuf cannot build a decoder from the schema {sc.name}: {type(exc).__name__}: {exc}")
            continue
        if decoder is None:
            problems.add(f"{ch.topic}: mcap_protobuf has no decoder for message encoding {ch.message_encoding!r} with a {sc.encoding!r} schema")
            continue
        readable.append(ch.topic)
        want = REQUIRED_CHANNELS.get(ch.topic) or OPTIONAL_CHANNELS.get(ch.topic)
        if sc.name == want:
            typed.add(ch.topic)
    for topic, name in REQUIRED_CHANNELS.items():
        if topic not in by_topic:
            problems.add(f"no channel {topic} (schema {name})")
    report.channels = len(channels)

    # Every message, decoded through the official reader, in file order.
    checks = _Messages(scenario, report, problems, typed)
    whole = True  # every message of the readable channels was decoded
    try:
        for _schema, ch, msg, value in reader.iter_decoded_messages(topics=readable, log_time_order=False):
            checks.add(ch.topic, msg, value)
    except Exception as exc:
        whole = False
        done = sum(checks.counts.values())
        problems.add(
            f"mcap.reader iter_decoded_messages() stopped after {done} messages: {type(exc).__name__}: {exc} "
            "(the checks that need every message are skipped)"
        )
    counts = checks.counts
    report.counts = {ch.topic: counts[ch.topic] for ch in channels.values()}
    report.messages = sum(counts.values())
    report.log_range = (checks.log_range[0], checks.log_range[1]) if report.messages else None
    report.last_metrics = to_dict(checks.last_metrics) if checks.last_metrics is not None else None
    report.first_state = to_dict(checks.first_state) if checks.first_state is not None else None
    report.last_state = to_dict(checks.last_state) if checks.last_state is not None else None
    linear_counts = {channels[cid].topic: n for cid, n in seen["messages"].items() if cid in channels}
    for topic in NON_EMPTY:
        if topic in by_topic and linear_counts.get(topic, 0) == 0:
            problems.add(f"{topic} has no message")
    for topic in set(linear_counts) | set(counts):
        if whole and topic in readable and linear_counts.get(topic, 0) != counts.get(topic, 0):
            problems.add(
                f"{topic}: iter_decoded_messages() gave {counts.get(topic, 0)} messages, the file holds "
                f"{linear_counts.get(topic, 0)}"
            )

    # The scenario, as attachment and metadata; the closing record.
    _check_attachment_and_metadata(reader, seen, scenario, report, problems)
    complete = whole and len(readable) == len(channels)  # every message was seen
    if complete:
        _check_run_metadata(reader, checks, report, problems, expect_complete)

    if expect_complete:
        _check_complete(seen, summary, report if complete else None, problems)

    if problems.items:
        raise CheckError(path, problems.final())
    return report


def _check_times(where: str, value, msg: Message, problems: _Problems) -> None:
    expected = round(value.t * 1e9)
    if msg.log_time != expected:
        problems.add(f"{where} tick {value.tick}: log_time {msg.log_time} != round(t * 1e9) = {expected}")
    if msg.publish_time != msg.log_time:
        problems.add(f"{where} tick {value.tick}: publish_time {msg.publish_time} != log_time")


def _check_tick_time(where: str, value, scenario: Scenario, problems: _Problems) -> None:
    if scenario.dt is not None:
        want = value.tick * scenario.dt
        if abs(value.t - want) > 1e-9 * max(1.0, abs(want)):
            problems.add(f"{where}: t = {value.t} but tick {value.tick} × dt {scenario.dt} = {want}")


def _check_state(where: str, value, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value.tick}"
    _check_tick_time(where, value, scenario, problems)
    ids = [a.id for a in value.agents]
    if scenario.agents is not None and ids != list(range(1, scenario.agents + 1)):
        problems.add(f"{where}: agent ids {ids}, expected 1..{scenario.agents} in order")
    if scenario.dim is not None:
        for a in value.agents:
            for key in ("x", "u", "w", "coupling"):
                n = len(getattr(a, key))
                if n != scenario.dim:
                    problems.add(f"{where}: agent {a.id} {key} has {n} components, dim is {scenario.dim}")
    if scenario.formations is not None and value.formation not in scenario.formations:
        problems.add(f"{where}: formation {value.formation!r} is not one of the scenario's {sorted(scenario.formations)}")
    if scenario.couplings is not None and value.coupling not in scenario.couplings:
        problems.add(f"{where}: coupling {value.coupling!r} is not one of the scenario's {sorted(scenario.couplings)}")


def _check_metrics(where: str, value, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value.tick}"
    _check_tick_time(where, value, scenario, problems)
    has_clearance = value.HasField("min_clearance")
    if scenario.obstacles == 0 and has_clearance:
        problems.add(f"{where}: min_clearance {value.min_clearance} but the scenario has no obstacle (expected absent)")
    if scenario.obstacles > 0 and not has_clearance:
        problems.add(f"{where}: min_clearance is absent but the scenario has {scenario.obstacles} obstacle(s)")
    if scenario.agents is not None:
        has_separation = value.HasField("min_separation")
        if scenario.agents >= 2 and not has_separation:
            problems.add(f"{where}: min_separation is absent with {scenario.agents} agents")
        if scenario.agents < 2 and has_separation:
            problems.add(f"{where}: min_separation {value.min_separation} with one agent (expected absent)")


def _check_event(where: str, value, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value.tick}"
    _check_tick_time(where, value, scenario, problems)
    if value.cause not in EVENT_CAUSES:
        problems.add(f"{where}: cause {value.cause!r} is not one of {sorted(EVENT_CAUSES)}")
    if value.outcome not in EVENT_OUTCOMES:
        problems.add(f"{where}: outcome {value.outcome!r} is not one of {sorted(EVENT_OUTCOMES)}")
    if value.outcome == "refused" and value.to:
        problems.add(f"{where}: a refused event has `to` {value.to!r} (expected empty)")
    if (value.cause == "fault") != (value.outcome == "noted"):
        problems.add(f"{where}: cause {value.cause!r} with outcome {value.outcome!r} (noted is the outcome of a fault, and only of one)")
    if value.cause == "fault" and (value.event not in FAULT_ACTIONS or value.to):
        problems.add(f"{where}: a fault event {value.event!r} to {value.to!r} (expected one of {sorted(FAULT_ACTIONS)}, to empty)")
    if not value.event:
        problems.add(f"{where}: the event has no label")
    if scenario.formations is not None:
        for key in ("from", "to"):
            name = getattr(value, key)
            if name and name not in scenario.formations:
                problems.add(f"{where}: {key} {name!r} is not one of the scenario's formations")


def _check_scene(where: str, value, msg: Message, problems: _Problems) -> None:
    for i, e in enumerate(value.entities):
        ts = e.timestamp
        if not 0 <= ts.nanos < 1_000_000_000 or ts.seconds < 0:
            problems.add(f"{where}: entities[{i}] ({e.id!r}) timestamp {ts.seconds} s {ts.nanos} ns is not a valid Timestamp")
        elif ts.seconds * 1_000_000_000 + ts.nanos != msg.log_time:
            problems.add(
                f"{where}: entities[{i}] ({e.id!r}) timestamp {ts.seconds * 1_000_000_000 + ts.nanos} ns != log_time"
            )


def _check_attachment_and_metadata(reader, seen, scenario: Scenario, report: Report, problems: _Problems) -> None:
    try:
        attachments = list(reader.iter_attachments())
        metadata = list(reader.iter_metadata())
    except Exception as exc:
        problems.add(f"cannot read attachments or metadata: {type(exc).__name__}: {exc}")
        return
    named = [a for a in attachments if a.name == ATTACHMENT_NAME]
    if len(named) != 1:
        problems.add(f"{len(named)} attachments named {ATTACHMENT_NAME!r} (expected exactly 1; found {[a.name for a in attachments]})")
    else:
        report.attachment = named[0].data
        if named[0].data != scenario.raw:
            problems.add(
                f"attachment {ATTACHMENT_NAME!r} ({len(named[0].data)} bytes) differs from the scenario file "
                f"({len(scenario.raw)} bytes)"
            )
    if len(seen["attachments"]) != len(attachments):
        problems.add(f"the file holds {len(seen['attachments'])} attachments, the reader lists {len(attachments)}")
    if len(seen["metadata"]) != len(metadata):
        problems.add(f"the file holds {len(seen['metadata'])} metadata records, the reader lists {len(metadata)}")
    records = [m for m in metadata if m.name == METADATA_NAME]
    if len(records) != 1:
        problems.add(f"{len(records)} metadata records named {METADATA_NAME!r} (expected exactly 1)")
        return
    meta = records[0].metadata
    report.metadata = dict(meta)
    for key in METADATA_KEYS:
        if not meta.get(key):
            problems.add(f"metadata {METADATA_NAME!r} has no {key!r} (keys: {sorted(meta)})")
    digest = hashlib.sha256(scenario.raw).hexdigest()
    if meta.get("scenario_sha256") and meta["scenario_sha256"] != digest:
        problems.add(f"metadata scenario_sha256 {meta['scenario_sha256']} != sha256 of the scenario {digest}")
    if "scenario" in meta and meta["scenario"].encode("utf-8") != scenario.raw:
        problems.add("metadata key 'scenario' differs from the scenario file")
    if meta.get("encoding") and meta["encoding"] != ENCODING:
        problems.add(f"metadata encoding {meta['encoding']!r}, expected {ENCODING!r}")
    if meta.get("name") and scenario.name is not None and meta["name"] != scenario.name:
        problems.add(f"metadata name {meta['name']!r} is not the scenario's name {scenario.name!r}")
    if meta.get("record_every") and not re.fullmatch(r"[1-9][0-9]*", meta["record_every"]):
        problems.add(f"metadata record_every {meta['record_every']!r} is not a whole number from 1")
    if meta.get("scene_hz"):
        try:
            ok = math.isfinite(float(meta["scene_hz"])) and float(meta["scene_hz"]) > 0
        except ValueError:
            ok = False
        if not ok:
            problems.add(f"metadata scene_hz {meta['scene_hz']!r} is not a positive number")


def _taken(events: list[dict[str, Any]]) -> str:
    """`events_taken` as the writer states it."""
    return "; ".join(f"{e['event']} at tick {e['tick']} ({e['from']} -> {e['to']})" for e in events if e["outcome"] == "taken")


def _check_run_metadata(reader, checks: _Messages, report: Report, problems: _Problems, expect_complete: bool) -> None:
    try:
        records = [m for m in reader.iter_metadata() if m.name == RUN_METADATA_NAME]
    except Exception:
        return  # reported with the `hmas` record
    if not records:
        if expect_complete:
            problems.add(f"no closing metadata record {RUN_METADATA_NAME!r}")
        return
    if len(records) > 1:
        problems.add(f"{len(records)} metadata records named {RUN_METADATA_NAME!r} (expected at most 1)")
    run = dict(records[0].metadata)
    report.run_metadata = run
    for key in RUN_METADATA_KEYS:
        if key not in run:
            problems.add(f"metadata {RUN_METADATA_NAME!r} has no {key!r} (keys: {sorted(run)})")
    where = f"metadata {RUN_METADATA_NAME!r}"
    last = report.last_state
    if last is not None and "last_tick" in run and run["last_tick"] != str(last["tick"]):
        problems.add(f"{where}: last_tick {run['last_tick']!r}, the last state is of tick {last['tick']}")
    if last is not None and "t_end" in run:
        try:
            t_end = float(run["t_end"])
        except ValueError:
            t_end = None
        if t_end != last["t"]:
            problems.add(f"{where}: t_end {run['t_end']!r}, the last state is at t = {last['t']}")
    if report.last_metrics is not None and "final_metrics" in run:
        try:
            final = json.loads(run["final_metrics"])
        except ValueError as exc:
            final = f"(not JSON: {exc})"
        if final != report.last_metrics:
            problems.add(f"{where}: final_metrics {run['final_metrics']} is not the last metrics message {report.last_metrics}")
    if "events_taken" in run and run["events_taken"] != _taken(report.events):
        problems.add(f"{where}: events_taken {run['events_taken']!r}, the events give {_taken(report.events)!r}")
    if "recovered" in run and run["recovered"] != "true":
        problems.add(f"{where}: recovered {run['recovered']!r} (the writer of a recovered file says 'true')")


def _check_complete(seen, summary, report: Report | None, problems: _Problems) -> None:
    if summary is None:
        problems.add("no summary section (the writer did not finish the file)")
        return
    stats = seen["statistics"]
    if stats is None:
        problems.add("the summary section has no Statistics record")
        return
    total = sum(seen["messages"].values())
    want = {
        "message_count": total,
        "channel_count": len(seen["channels"]),
        "schema_count": len(seen["schemas"]),
        "chunk_count": seen["chunks"],
        "attachment_count": len(seen["attachments"]),
        "metadata_count": len(seen["metadata"]),
    }
    for key, value in want.items():
        if getattr(stats, key) != value:
            problems.add(f"statistics {key} = {getattr(stats, key)}, the file holds {value}")
    if report is not None and report.log_range is not None and (stats.message_start_time, stats.message_end_time) != report.log_range:
        problems.add(
            f"statistics message time range {stats.message_start_time}..{stats.message_end_time} != "
            f"{report.log_range[0]}..{report.log_range[1]} of the messages"
        )
    counts = {cid: n for cid, n in stats.channel_message_counts.items() if n}
    if counts != {cid: n for cid, n in seen["messages"].items() if n}:
        problems.add(f"statistics channel_message_counts {counts} != messages in the file {dict(seen['messages'])}")
    if seen["chunks"] and seen["chunk_indexes"] != seen["chunks"]:
        problems.add(f"{seen['chunk_indexes']} chunk indexes for {seen['chunks']} chunks")
    if len(seen["attachment_indexes"]) != len(seen["attachments"]):
        problems.add(f"{len(seen['attachment_indexes'])} attachment indexes for {len(seen['attachments'])} attachments")
    if len(seen["metadata_indexes"]) != len(seen["metadata"]):
        problems.add(f"{len(seen['metadata_indexes'])} metadata indexes for {len(seen['metadata'])} metadata records")
    if seen["footer"] is None or seen["footer"].summary_start == 0:
        problems.add("the footer points at no summary section")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", type=Path, help="the recording (.mcap)")
    parser.add_argument("--scenario", type=Path, required=True, help="the scenario file it was made from")
    parser.add_argument(
        "--expect-complete",
        action="store_true",
        help="also require a summary section whose statistics and indexes match the data, and the closing record hmas.run",
    )
    args = parser.parse_args(argv)
    try:
        report = check_recording(args.file, args.scenario, args.expect_complete)
    except CheckError as err:
        print(f"check_recording: {err}", file=sys.stderr)
        return 1
    except OSError as err:
        print(f"check_recording: {err}", file=sys.stderr)
        return 1
    print(report.summary_line())
    return 0


if __name__ == "__main__":
    sys.exit(main())
