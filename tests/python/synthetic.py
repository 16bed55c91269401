"""A small recording in the shape of docs/recording.md, written with mcap's Python writer.

It lets the checker be tested on recordings that `hmas` would never write: the agents just
sit at their initial positions. The protobuf messages are built from the FileDescriptorSets
of a real recording (`schemas_from`: the hmas.* schemas and Foxglove's foxglove.SceneUpdate,
as the binary embeds them), so no protoc and no generated code are needed. `write_recording()`
takes hooks to damage the result in one place, so a test can show that check_recording
notices. It also shows, message by message, what a conforming writer puts in each channel.
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Callable

from google.protobuf.message import Message as ProtoMessage
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from check_recording import REPO, to_dict
from recording_io import message_class

# topic -> message name, in the order hmas opens the channels.
CHANNELS = [
    ("/hmas/state", "hmas.State"),
    ("/hmas/metrics", "hmas.Metrics"),
    ("/hmas/events", "hmas.Event"),
    ("/foxglove/scene", "foxglove.SceneUpdate"),
]

# hook(topic, message) returns the message to write (changed in place or a new one), None to
# drop it, or bytes to write as the message's body instead.
Hook = Callable[[str, ProtoMessage], "ProtoMessage | bytes | None"]


def schemas_from(path: str | Path) -> dict[str, bytes]:
    """Message name -> serialized FileDescriptorSet, from the schema records of a recording.
    hmas.Latency, which a `hmas sim` file has no channel for, is in the hmas.* set too."""
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    out = {s.name: s.data for s in summary.schemas.values()}
    hmas = next(data for name, data in out.items() if name.startswith("hmas."))
    out.setdefault("hmas.Latency", hmas)
    return out


def rust_float(x: float) -> str:
    """`x` as Rust's `f64::to_string` prints it (what the `hmas.run` record holds)."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text


def run_metadata(last_state: ProtoMessage | None, last_metrics: ProtoMessage | None, taken: list[str]) -> dict[str, str]:
    """The closing record `hmas.run` a writer makes from its messages."""
    final = ""
    if last_metrics is not None:
        final = json.dumps(to_dict(last_metrics), separators=(",", ":"))
    return {
        "last_tick": str(last_state.tick if last_state is not None else 0),
        "t_end": rust_float(last_state.t if last_state is not None else 0.0),
        "final_metrics": final,
        "events_taken": "; ".join(taken),
    }


class Types:
    """The message classes of the schemas."""

    def __init__(self, schemas: dict[str, bytes]):
        self.schemas = schemas
        self.state = message_class(("hmas.State", schemas["hmas.State"]))
        self.metrics = message_class(("hmas.Metrics", schemas["hmas.Metrics"]))
        self.event = message_class(("hmas.Event", schemas["hmas.Event"]))
        self.scene = message_class(("foxglove.SceneUpdate", schemas["foxglove.SceneUpdate"]))


def _xyz(target, p: list[float]) -> None:
    x = list(p) + [0.0] * (3 - len(p))
    target.x, target.y, target.z = x[0], x[1], x[2]


def _pose(target, p: list[float]) -> None:
    _xyz(target.position, p)
    target.orientation.w = 1.0


def _color(target, r: float, g: float, b: float, a: float) -> None:
    target.r, target.g, target.b, target.a = r, g, b, a


def scene(types: Types, ns: int, positions: list[list[float]], obstacles: list[dict]) -> ProtoMessage:
    """A foxglove.SceneUpdate of the agents (spheres and labels), their edges and the obstacles."""
    u = types.scene()

    def entity(ident: str):
        e = u.entities.add()
        e.timestamp.seconds, e.timestamp.nanos = divmod(ns, 1_000_000_000)
        e.frame_id = "world"
        e.id = ident
        e.lifetime.SetInParent()
        return e

    for i, p in enumerate(positions, 1):
        e = entity(f"agent/{i}")
        s = e.spheres.add()
        _pose(s.pose, p)
        _xyz(s.size, [0.2, 0.2, 0.2])
        _color(s.color, 0.2, 0.5, 1.0, 1.0)
        t = e.texts.add()
        _pose(t.pose, p)
        t.billboard, t.font_size, t.scale_invariant, t.text = True, 12.0, True, str(i)
        _color(t.color, 1.0, 1.0, 1.0, 1.0)
    e = entity("edges")
    line = e.lines.add()
    line.type = 2  # LINE_LIST
    _pose(line.pose, [0.0, 0.0, 0.0])
    line.thickness = 0.02
    for p in positions:
        _xyz(line.points.add(), p)
    _color(line.color, 0.6, 0.6, 0.6, 0.8)
    for k, ob in enumerate(obstacles, 1):
        e = entity(f"obstacle/{k}")
        tri = e.triangles.add()
        _pose(tri.pose, ob.get("position") or ob.get("min") or [0.0, 0.0])
        for p in ([0.0, 0.0], [0.1, 0.0], [0.0, 0.1]):
            _xyz(tri.points.add(), p)
        _color(tri.color, 1.0, 0.0, 0.0, 0.5)
    return u


def write_recording(
    out: Path,
    scenario: Path,
    schemas: dict[str, bytes],
    ticks: int = 50,
    *,
    hook: Hook | None = None,
    attachment: bytes | None = None,
    metadata: dict[str, str] | None = None,
    closing: dict[str, str] | None | bool = True,
    schema_override: dict[str, bytes] | None = None,
    channel_override: dict[str, dict[str, str]] | None = None,
    log_time_offset: int = 0,
    finish: bool = True,
    chunk_size: int = 4096,
) -> Path:
    """Write a conforming recording of `ticks` ticks; the keyword arguments damage it.

    schemas: message name -> FileDescriptorSet (`schemas_from` a real recording).
    hook(topic, message) may change a message, replace it by raw bytes, or drop it (None);
    attachment and metadata replace the stored scenario and the `hmas` record; closing: True
    writes the `hmas.run` record the messages call for, a dict writes that instead, False none;
    schema_override replaces the schema data of a message name; channel_override[topic] may
    set `message_encoding`, `schema_name` and `schema_encoding`; log_time_offset shifts
    /hmas/state log times; finish=False leaves the file as a killed writer would (no
    closing record, no summary, no footer).
    """
    raw = scenario.read_bytes()
    doc = tomllib.loads(raw.decode())
    dt = doc["dt"]
    dim = doc["dim"]
    positions = [list(map(float, a["position"])) for a in doc["agents"]]
    obstacles = doc.get("obstacles", [])
    formation = doc.get("automaton", {}).get("initial") or next(iter(doc.get("formations", {"square": 0})))
    coupling = doc["coupling"].get("switching", {}).get("initial") or doc["coupling"]["switching"]["sequence"][0]
    types = Types(schemas)

    f = open(out, "wb")
    w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="hmas", library="hmas synthetic test recording")
    w.add_attachment(0, 0, "scenario.toml", "application/toml", raw if attachment is None else attachment)
    if metadata is None:
        metadata = {
            "version": "0.0.0-test",
            "encoding": "protobuf",
            "name": doc["name"],
            "scenario_sha256": hashlib.sha256(raw).hexdigest(),
            "scenario": raw.decode(),
            "record_every": "1",
            "scene_hz": "50",
        }
    w.add_metadata("hmas", metadata)
    override = schema_override or {}
    channels = channel_override or {}
    ids = {}
    for topic, name in CHANNELS:
        ch = channels.get(topic, {})
        sid = w.register_schema(
            ch.get("schema_name", name), ch.get("schema_encoding", "protobuf"), override.get(name, schemas[name])
        )
        ids[topic] = w.register_channel(topic, ch.get("message_encoding", "protobuf"), sid)
    sequences = {topic: 0 for topic in ids}
    last: dict[str, ProtoMessage] = {}
    taken: list[str] = []

    def put(topic: str, msg: ProtoMessage, ns: int) -> None:
        if hook is not None:
            msg = hook(topic, msg)
            if msg is None:
                return
        if isinstance(msg, bytes):
            data = msg
        else:
            data = msg.SerializeToString()
            last[topic] = msg
            if topic == "/hmas/events" and msg.outcome == "taken":
                taken.append(f"{msg.event} at tick {msg.tick} ({getattr(msg, 'from')} -> {msg.to})")
        w.add_message(ids[topic], ns, data, ns, sequences[topic])
        sequences[topic] += 1

    for tick in range(ticks + 1):
        t = tick * dt
        ns = round(t * 1e9)
        state = types.state(tick=tick, t=t, formation=formation, coupling=coupling)
        for i, p in enumerate(positions, 1):
            state.agents.add(id=i, x=p, u=[0.0] * dim, w=[0.0] * dim, coupling=[0.0] * dim)
        put("/hmas/state", state, ns + log_time_offset)
        metrics = types.metrics(tick=tick, t=t, phi=0.5, e=-0.01, e_abs=0.01, penetrations=0)
        if obstacles:
            metrics.min_clearance = 1.0
        if len(positions) > 1:
            metrics.min_separation = 0.5
        put("/hmas/metrics", metrics, ns)
        if tick == ticks // 2:
            event = types.event(
                tick=tick,
                t=t,
                event="transform1",
                to="",
                cause="time",
                outcome="refused",
                reason=f"no edge from `{formation}` on `transform1`",
            )
            setattr(event, "from", formation)
            put("/hmas/events", event, ns)
        if tick % 10 == 0:
            put("/foxglove/scene", scene(types, ns, positions, obstacles), ns)
    if finish:
        if closing is True:
            closing = run_metadata(last.get("/hmas/state"), last.get("/hmas/metrics"), taken)
        if closing:
            w.add_metadata("hmas.run", closing)
        w.finish()
    else:
        # What SIGKILL leaves: the chunks written so far, no summary, no footer; the last one
        # cut in the middle.
        f.flush()
        size = f.tell()
        f.truncate(max(size - 37, 8))
    f.close()
    return out


DEFAULT_SCENARIO = REPO / "scenarios" / "paper-fig3.toml"
