#!/usr/bin/env python3
"""Check an hmas recording (MCAP, SPEC §7) with the official Python MCAP reader.

    check_recording.py FILE.mcap --scenario SCENARIO.toml [--expect-complete]

What is checked:

* The file reads from its header to its footer and closing magic, with every chunk CRC and
  the data-section CRC right (a linear pass of `mcap.stream_reader.StreamReader`), and
  `mcap.reader.make_reader(...).iter_messages()` reads every message of every channel.
* Every channel has message encoding `json` and a `jsonschema` schema; a `foxglove.NAME`
  schema must equal the vendored `recorder/schemas/foxglove/NAME.json` and an `hmas.NAME`
  schema our `recorder/schemas/hmas/hmas.NAME.json` (compared as parsed JSON), and every
  message validates against that file (Python `jsonschema`), never against the copy embedded
  in the recording.
* The channels /hmas/state, /hmas/metrics, /hmas/events and /foxglove/scene exist (events may
  have no message); /hmas/state, /hmas/metrics and /foxglove/scene have messages.
* The attachment `scenario.toml` holds the scenario's bytes exactly; the metadata record
  `hmas` has `version` and `scenario_sha256` (hex SHA-256 of those bytes).
* On every channel, log times are non-decreasing in file order. On /hmas/state, metrics and
  events, log_time == publish_time == round(t * 1e9) of the message's `t`; state ticks
  strictly increase, `t` is `tick * dt`, the agents are 1..N of the scenario with vectors of
  its `dim`, and formation/coupling names are the scenario's.
* With --expect-complete, the file is also whole: it has a summary section
  (`get_summary()` is not None) whose statistics (message, channel, schema, chunk,
  attachment and metadata counts, first and last log time) match what was read, and an
  attachment and metadata index.

Prints `checked N messages on K channels` and exits 0, or prints every problem found (up to
a limit) to stderr and exits 1. The test suite imports `check_recording()` from here.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import hashlib
import io
import json
import multiprocessing
import os
import sys
import tomllib
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema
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

REPO = Path(__file__).resolve().parents[2]
SCHEMA_DIR = REPO / "recorder" / "schemas"

# Topic -> schema name, for the channels every recording must have (SPEC §7).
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

ATTACHMENT_NAME = "scenario.toml"
METADATA_NAME = "hmas"
MAX_PROBLEMS = 25
BATCH = 2000  # messages per validation task


class CheckError(Exception):
    """The recording breaks SPEC §7; `problems` lists what was found."""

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
    """What a successful check saw; the tests look into it."""

    path: Path
    messages: int = 0
    channels: int = 0
    counts: dict[str, int] = field(default_factory=dict)  # topic -> messages
    schemas: dict[str, str] = field(default_factory=dict)  # topic -> schema name
    header: Header | None = None
    metadata: dict[str, str] = field(default_factory=dict)  # the `hmas` record
    attachment: bytes = b""
    state_ticks: list[int] = field(default_factory=list)
    first_state: dict[str, Any] | None = None
    last_state: dict[str, Any] | None = None
    events: list[dict[str, Any]] = field(default_factory=list)
    has_summary: bool = False
    log_range: tuple[int, int] | None = None  # first and last log_time of all messages
    chunks: int = 0

    def summary_line(self) -> str:
        return f"checked {self.messages} messages on {self.channels} channels"


# --- schemas -------------------------------------------------------------------------------


def schema_file(name: str) -> Path | None:
    """The vendored or own schema file for a schema name, or None for an unknown name."""
    if name.startswith("foxglove.") and name.count(".") == 1:
        return SCHEMA_DIR / "foxglove" / f"{name.split('.', 1)[1]}.json"
    if name.startswith("hmas.") and name.count(".") == 1:
        return SCHEMA_DIR / "hmas" / f"{name}.json"
    return None


_VALIDATORS: dict[str, tuple[Any, Any]] = {}


def load_schema(name: str) -> tuple[Any, Any]:
    """(parsed schema, validator) for a schema name, from recorder/schemas/; KeyError if none."""
    if name not in _VALIDATORS:
        path = schema_file(name)
        if path is None or not path.is_file():
            raise KeyError(name)
        schema = json.loads(path.read_text(encoding="utf-8"))
        cls = jsonschema.validators.validator_for(schema, default=jsonschema.Draft202012Validator)
        cls.check_schema(schema)
        _VALIDATORS[name] = (schema, cls(schema))
    return _VALIDATORS[name]


def validate_batch(batch: list[tuple[str, str, bytes]]) -> list[str]:
    """Validate (where, schema name, JSON bytes) triples; one line per invalid message."""
    out = []
    for where, name, data in batch:
        _schema, validator = load_schema(name)
        value = parse_json(data)
        error = jsonschema.exceptions.best_match(validator.iter_errors(value))
        if error is not None:
            at = "/".join(str(p) for p in error.absolute_path) or "(root)"
            tick = f" tick {value['tick']}" if isinstance(value, dict) and "tick" in value else ""
            out.append(f"{where}{tick}: does not validate against {name} at {at}: {error.message}")
            if len(out) >= MAX_PROBLEMS:
                break
    return out


class _Validation:
    """Runs validate_batch on worker processes (fork), or here when jobs == 1."""

    def __init__(self, jobs: int | None):
        if jobs is None:
            jobs = min(os.cpu_count() or 1, 4)
        self.pool = None
        if jobs > 1:
            self.pool = concurrent.futures.ProcessPoolExecutor(
                max_workers=jobs, mp_context=multiprocessing.get_context("fork")
            )
        self.pending: list[Any] = []

    def submit(self, batch: list[tuple[str, str, bytes]]) -> None:
        if self.pool is None:
            self.pending.append(validate_batch(batch))
        else:
            self.pending.append(self.pool.submit(validate_batch, batch))

    def results(self) -> list[str]:
        out: list[str] = []
        try:
            for item in self.pending:
                out += item if isinstance(item, list) else item.result()
        finally:
            if self.pool is not None:
                self.pool.shutdown(cancel_futures=True)
        return out


def _reject_constant(token: str) -> Any:
    raise ValueError(f"{token} is not JSON (SPEC: never a NaN or an infinity)")


def parse_json(data: bytes) -> Any:
    return json.loads(data.decode("utf-8"), parse_constant=_reject_constant)


# --- scenario ------------------------------------------------------------------------------


@dataclass
class Scenario:
    raw: bytes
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


def check_recording(
    path: str | Path, scenario_path: str | Path, expect_complete: bool = False, jobs: int | None = None
) -> Report:
    """Check one recording against SPEC §7; return a Report or raise CheckError.

    jobs: worker processes for schema validation (default: one per CPU, at most 4; 1 = none).
    """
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

    # The official reader, as a user would open the file.
    try:
        reader = make_reader(io.BytesIO(data), validate_crcs=True)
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

    # Channels and their schemas.
    validators: dict[int, Any] = {}  # channel id -> validator, for channels with a known schema
    by_topic: dict[str, Channel] = {}
    for cid, ch in sorted(channels.items()):
        if ch.topic in by_topic:
            problems.add(f"two channels on topic {ch.topic}")
        by_topic[ch.topic] = ch
        if ch.message_encoding != "json":
            problems.add(f"{ch.topic}: message encoding {ch.message_encoding!r}, expected 'json'")
        sc = schemas.get(ch.schema_id)
        if sc is None:
            problems.add(f"{ch.topic}: no schema (schema id {ch.schema_id})")
            continue
        report.schemas[ch.topic] = sc.name
        if sc.encoding != "jsonschema":
            problems.add(f"{ch.topic}: schema encoding {sc.encoding!r}, expected 'jsonschema'")
        expected = REQUIRED_CHANNELS.get(ch.topic) or OPTIONAL_CHANNELS.get(ch.topic)
        if expected is not None and sc.name != expected:
            problems.add(f"{ch.topic}: schema {sc.name!r}, expected {expected!r}")
        try:
            ours, validator = load_schema(sc.name)
        except KeyError:
            problems.add(
                f"{ch.topic}: schema {sc.name!r} is neither a vendored foxglove.* schema nor one of "
                f"our hmas.* schemas in {SCHEMA_DIR.relative_to(REPO)}"
            )
            continue
        try:
            embedded = parse_json(sc.data)
        except ValueError as exc:
            problems.add(f"{ch.topic}: the embedded schema {sc.name} is not JSON: {exc}")
            embedded = None
        if embedded is not None and embedded != ours:
            problems.add(
                f"{ch.topic}: the schema {sc.name} embedded in the file differs from "
                f"{schema_file(sc.name).relative_to(REPO)}"
            )
        validators[cid] = validator
    for topic, name in REQUIRED_CHANNELS.items():
        if topic not in by_topic:
            problems.add(f"no channel {topic} (schema {name})")
    report.channels = len(channels)

    # Every message, through the official reader, in file order. Schema validation (the slow
    # part) runs in batches on worker processes; the checks that need order run here.
    counts: Counter[str] = Counter()
    last_log: dict[str, int] = {}
    last_tick: int | None = None
    log_range = [2**64, -1]
    names = {cid: schemas[ch.schema_id].name for cid, ch in channels.items() if cid in validators}
    validation = _Validation(jobs)
    batch: list[tuple[str, str, bytes]] = []
    try:
        for _schema, ch, msg in reader.iter_messages(log_time_order=False):
            topic = ch.topic
            counts[topic] += 1
            log_range[0] = min(log_range[0], msg.log_time)
            log_range[1] = max(log_range[1], msg.log_time)
            if problems.full():
                continue  # keep counting, stop checking
            where = f"{topic} message {counts[topic]} (log_time {msg.log_time})"
            if topic in last_log and msg.log_time < last_log[topic]:
                problems.add(f"{where}: log_time goes back from {last_log[topic]}")
            last_log[topic] = msg.log_time
            try:
                value = parse_json(msg.data)
            except ValueError as exc:
                problems.add(f"{where}: not JSON: {exc}")
                continue
            if ch.id not in names:
                continue  # its channel's problem is reported already
            batch.append((where, names[ch.id], msg.data))
            if len(batch) >= BATCH:
                validation.submit(batch)
                batch = []
            try:
                if topic in TIMED:
                    _check_times(where, value, msg, problems)
                if topic == "/hmas/state":
                    if last_tick is not None and value["tick"] <= last_tick:
                        problems.add(f"{where}: tick {value['tick']} does not follow tick {last_tick}")
                    last_tick = value["tick"]
                    _check_state(where, value, scenario, problems)
                    report.state_ticks.append(value["tick"])
                    if report.first_state is None:
                        report.first_state = value
                    report.last_state = value
                elif topic == "/hmas/metrics":
                    _check_metrics(where, value, scenario, problems)
                elif topic == "/hmas/events":
                    _check_event(where, value, scenario, problems)
                    report.events.append(value)
            except (KeyError, TypeError, IndexError, AttributeError):
                pass  # not the schema's shape: validation reports it
    except Exception as exc:
        problems.add(
            f"mcap.reader iter_messages() stopped after {sum(counts.values())} messages: "
            f"{type(exc).__name__}: {exc}"
        )
    if batch:
        validation.submit(batch)
    for problem in validation.results():
        problems.add(problem)
    report.counts = {ch.topic: counts[ch.topic] for ch in channels.values()}
    report.messages = sum(counts.values())
    report.log_range = (log_range[0], log_range[1]) if report.messages else None
    for topic in NON_EMPTY:
        if topic in by_topic and counts[topic] == 0:
            problems.add(f"{topic} has no message")
    linear_counts = {channels[cid].topic: n for cid, n in seen["messages"].items() if cid in channels}
    for topic in set(linear_counts) | set(counts):
        if linear_counts.get(topic, 0) != counts.get(topic, 0):
            problems.add(
                f"{topic}: iter_messages() gave {counts.get(topic, 0)} messages, the file holds "
                f"{linear_counts.get(topic, 0)}"
            )

    # The scenario, as attachment and metadata.
    _check_attachment_and_metadata(reader, seen, scenario, report, problems)

    if expect_complete:
        _check_complete(seen, summary, report, problems)

    if problems.items:
        raise CheckError(path, problems.final())
    return report


def _check_times(where: str, value: dict, msg: Message, problems: _Problems) -> None:
    expected = round(value["t"] * 1e9)
    if msg.log_time != expected:
        problems.add(f"{where} tick {value['tick']}: log_time {msg.log_time} != round(t * 1e9) = {expected}")
    if msg.publish_time != msg.log_time:
        problems.add(f"{where} tick {value['tick']}: publish_time {msg.publish_time} != log_time")


def _check_tick_time(where: str, value: dict, scenario: Scenario, problems: _Problems) -> None:
    if scenario.dt is not None:
        want = value["tick"] * scenario.dt
        if abs(value["t"] - want) > 1e-9 * max(1.0, abs(want)):
            problems.add(f"{where}: t = {value['t']} but tick {value['tick']} × dt {scenario.dt} = {want}")


def _check_state(where: str, value: dict, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value['tick']}"
    _check_tick_time(where, value, scenario, problems)
    agents = value["agents"]
    ids = [a["id"] for a in agents]
    if scenario.agents is not None and ids != list(range(1, scenario.agents + 1)):
        problems.add(f"{where}: agent ids {ids}, expected 1..{scenario.agents} in order")
    if scenario.dim is not None:
        for a in agents:
            for key in ("x", "u", "w"):
                if len(a[key]) != scenario.dim:
                    problems.add(f"{where}: agent {a['id']} {key} has {len(a[key])} components, dim is {scenario.dim}")
    if scenario.formations is not None and value["formation"] not in scenario.formations:
        problems.add(f"{where}: formation {value['formation']!r} is not one of the scenario's {sorted(scenario.formations)}")
    if scenario.couplings is not None and value["coupling"] not in scenario.couplings:
        problems.add(f"{where}: coupling {value['coupling']!r} is not one of the scenario's {sorted(scenario.couplings)}")


def _check_metrics(where: str, value: dict, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value['tick']}"
    _check_tick_time(where, value, scenario, problems)
    if scenario.obstacles == 0 and value["min_clearance"] is not None:
        problems.add(f"{where}: min_clearance {value['min_clearance']} but the scenario has no obstacle (expected null)")
    if scenario.obstacles > 0 and value["min_clearance"] is None:
        problems.add(f"{where}: min_clearance is null but the scenario has {scenario.obstacles} obstacle(s)")
    if scenario.agents is not None:
        if scenario.agents >= 2 and value["min_separation"] is None:
            problems.add(f"{where}: min_separation is null with {scenario.agents} agents")
        if scenario.agents < 2 and value["min_separation"] is not None:
            problems.add(f"{where}: min_separation {value['min_separation']} with one agent (expected null)")


def _check_event(where: str, value: dict, scenario: Scenario, problems: _Problems) -> None:
    where = f"{where} tick {value['tick']}"
    _check_tick_time(where, value, scenario, problems)
    if scenario.formations is not None:
        for key in ("from", "to"):
            name = value[key]
            if name and name not in scenario.formations:
                problems.add(f"{where}: {key} {name!r} is not one of the scenario's formations")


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
    records = [m for m in metadata if m.name == METADATA_NAME]
    if len(records) != 1:
        problems.add(f"{len(records)} metadata records named {METADATA_NAME!r} (expected exactly 1)")
        return
    meta = records[0].metadata
    report.metadata = dict(meta)
    for key in ("version", "scenario_sha256"):
        if not meta.get(key):
            problems.add(f"metadata {METADATA_NAME!r} has no {key!r} (keys: {sorted(meta)})")
    digest = hashlib.sha256(scenario.raw).hexdigest()
    if meta.get("scenario_sha256") and meta["scenario_sha256"] != digest:
        problems.add(f"metadata scenario_sha256 {meta['scenario_sha256']} != sha256 of the scenario {digest}")
    if "scenario" in meta and meta["scenario"].encode("utf-8") != scenario.raw:
        problems.add("metadata key 'scenario' differs from the scenario file")


def _check_complete(seen, summary, report: Report, problems: _Problems) -> None:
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
    if report.log_range is not None and (stats.message_start_time, stats.message_end_time) != report.log_range:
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
        help="also require a summary section whose statistics and indexes match the data",
    )
    parser.add_argument("--jobs", type=int, default=None, help="validation processes (default: CPUs, at most 4)")
    args = parser.parse_args(argv)
    try:
        report = check_recording(args.file, args.scenario, args.expect_complete, args.jobs)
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
