"""A small recording in the shape of SPEC §7, written with mcap's Python writer.

It lets the checker be tested without `hmas`: the agents just sit at their initial
positions. `write_recording()` takes hooks to damage the result in one place, so a test can
show that check_recording notices. It also shows, message by message, what a conforming
writer puts in each channel (every field the Foxglove schemas require is filled).
"""

from __future__ import annotations

import hashlib
import json
import tomllib
from pathlib import Path
from typing import Any, Callable

from mcap.writer import CompressionType, Writer

from check_recording import REPO, SCHEMA_DIR

Hook = Callable[[str, dict[str, Any]], dict[str, Any] | None]


def schema_bytes(name: str) -> bytes:
    if name.startswith("foxglove."):
        return (SCHEMA_DIR / "foxglove" / f"{name.split('.', 1)[1]}.json").read_bytes()
    return (SCHEMA_DIR / "hmas" / f"{name}.json").read_bytes()


def stamp(ns: int) -> dict[str, int]:
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


IDENTITY = {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}


def pose(p: list[float]) -> dict[str, Any]:
    x = list(p) + [0.0] * (3 - len(p))
    return {"position": {"x": x[0], "y": x[1], "z": x[2]}, "orientation": dict(IDENTITY)}


def entity(ns: int, ident: str, **prims: list) -> dict[str, Any]:
    e = {
        "timestamp": stamp(ns),
        "frame_id": "world",
        "id": ident,
        "lifetime": {"sec": 0, "nsec": 0},
        "frame_locked": False,
        "metadata": [],
        "arrows": [],
        "cubes": [],
        "spheres": [],
        "cylinders": [],
        "lines": [],
        "triangles": [],
        "texts": [],
        "models": [],
    }
    e.update(prims)
    return e


def scene(ns: int, positions: list[list[float]], obstacles: list[dict]) -> dict[str, Any]:
    color = {"r": 0.2, "g": 0.5, "b": 1.0, "a": 1.0}
    entities = []
    for i, p in enumerate(positions, 1):
        entities.append(
            entity(
                ns,
                f"agent/{i}",
                spheres=[{"pose": pose(p), "size": {"x": 0.2, "y": 0.2, "z": 0.2}, "color": color}],
                texts=[
                    {
                        "pose": pose(p),
                        "billboard": True,
                        "font_size": 12.0,
                        "scale_invariant": True,
                        "color": color,
                        "text": str(i),
                    }
                ],
            )
        )
    pts = [pose(p)["position"] for p in positions]
    entities.append(
        entity(
            ns,
            "edges",
            lines=[
                {
                    "type": 2,
                    "pose": pose([0.0, 0.0, 0.0]),
                    "thickness": 0.02,
                    "scale_invariant": False,
                    "points": pts,
                    "color": color,
                    "colors": [],
                    "indices": [],
                }
            ],
        )
    )
    for k, ob in enumerate(obstacles, 1):
        where = ob.get("position") or ob.get("min") or [0.0, 0.0]
        entities.append(
            entity(
                ns,
                f"obstacle/{k}",
                triangles=[
                    {
                        "pose": pose(where),
                        "points": [{"x": 0.0, "y": 0.0, "z": 0.0}, {"x": 0.1, "y": 0.0, "z": 0.0}, {"x": 0.0, "y": 0.1, "z": 0.0}],
                        "color": {"r": 1.0, "g": 0.0, "b": 0.0, "a": 0.5},
                        "colors": [],
                        "indices": [],
                    }
                ],
            )
        )
    return {"deletions": [], "entities": entities}


def write_recording(
    out: Path,
    scenario: Path,
    ticks: int = 50,
    *,
    hook: Hook | None = None,
    attachment: bytes | None = None,
    metadata: dict[str, str] | None = None,
    schema_override: dict[str, bytes] | None = None,
    log_time_offset: int = 0,
    finish: bool = True,
    chunk_size: int = 4096,
) -> Path:
    """Write a conforming recording of `ticks` ticks; the keyword arguments damage it.

    hook(topic, message) may return a changed message (or None to drop it); attachment and
    metadata replace the stored scenario and `hmas` record; schema_override replaces embedded
    schema bytes by name; log_time_offset shifts /hmas/state log times; finish=False leaves the
    file as a killed writer would (no summary, no footer).
    """
    raw = scenario.read_bytes()
    doc = tomllib.loads(raw.decode())
    dt = doc["dt"]
    dim = doc["dim"]
    positions = [list(map(float, a["position"])) for a in doc["agents"]]
    obstacles = doc.get("obstacles", [])
    formation = doc.get("automaton", {}).get("initial") or next(iter(doc.get("formations", {"square": 0})))
    coupling = doc["coupling"].get("switching", {}).get("initial") or doc["coupling"]["switching"]["sequence"][0]

    f = open(out, "wb")
    w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
    w.start(profile="", library="hmas synthetic test recording")
    w.add_attachment(0, 0, "scenario.toml", "application/toml", raw if attachment is None else attachment)
    w.add_metadata(
        "hmas",
        metadata if metadata is not None else {"version": "0.0.0-test", "scenario_sha256": hashlib.sha256(raw).hexdigest()},
    )
    override = schema_override or {}
    ids = {}
    for topic, name in [
        ("/hmas/state", "hmas.State"),
        ("/hmas/metrics", "hmas.Metrics"),
        ("/hmas/events", "hmas.Event"),
        ("/foxglove/scene", "foxglove.SceneUpdate"),
    ]:
        sid = w.register_schema(name, "jsonschema", override.get(name, schema_bytes(name)))
        ids[topic] = w.register_channel(topic, "json", sid)

    def put(topic: str, msg: dict[str, Any], ns: int) -> None:
        if hook is not None:
            msg = hook(topic, msg)
            if msg is None:
                return
        data = json.dumps(msg, separators=(",", ":")).encode()
        w.add_message(ids[topic], ns, data, ns)

    zero = [0.0] * dim
    for tick in range(ticks + 1):
        t = tick * dt
        ns = round(t * 1e9)
        state = {
            "tick": tick,
            "t": t,
            "formation": formation,
            "coupling": coupling,
            "agents": [{"id": i, "x": p, "u": zero, "w": zero} for i, p in enumerate(positions, 1)],
        }
        put("/hmas/state", state, ns + log_time_offset)
        put(
            "/hmas/metrics",
            {
                "tick": tick,
                "t": t,
                "phi": 0.5,
                "e": -0.01,
                "e_abs": 0.01,
                "min_clearance": 1.0 if obstacles else None,
                "min_separation": 0.5 if len(positions) > 1 else None,
                "penetrations": 0,
            },
            ns,
        )
        if tick == ticks // 2:
            put(
                "/hmas/events",
                {
                    "tick": tick,
                    "t": t,
                    "event": "transform1",
                    "from": formation,
                    "to": "",
                    "cause": "time",
                    "outcome": "refused",
                    "reason": f"no edge from `{formation}` on `transform1`",
                },
                ns,
            )
        if tick % 10 == 0:
            put("/foxglove/scene", scene(ns, positions, obstacles), ns)
    if finish:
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
