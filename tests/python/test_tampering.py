"""`hmas replay verify` against tampered copies of real recordings.

A real recording (paper-fig3: obstacles, so min_clearance is present; paper-fig1: events of
every outcome) is read whole and written again with the official Python writer
(`mcap.writer.Writer`: the same schemas, channels, attachment and metadata, valid CRCs, zstd
chunks, every message's own sequence and times), with exactly one thing changed on the way.
verify must exit 1 with a single line on stderr that names the channel (or record), the
field and the tick. The untouched copy, whatever its chunk layout, must still verify.

Each copy takes about a second (write and verify); verify stops at the first difference, so
the values changed are early in the run.
"""

from __future__ import annotations

import math
import re
import subprocess
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import pytest
from mcap.records import Attachment
from mcap.writer import CompressionType

sys.path.insert(0, str(Path(__file__).resolve().parent))
import recording_io  # noqa: E402
from check_recording import REPO  # noqa: E402
from conftest import BIN  # noqa: E402
from recording_io import Contents, Stored  # noqa: E402

SCENARIOS = REPO / "scenarios"
TICK = 1500  # the state and metrics changed are of this tick (t = 1.5 s)
SCENE_TICK = 1000  # the scene changed is of this tick


def hmas(*args) -> subprocess.CompletedProcess:
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
    return subprocess.run(
        [str(BIN), *map(str, args)], cwd=REPO, stdin=subprocess.DEVNULL, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(scope="module")
def source(tmp_path_factory) -> Callable[[str], tuple[Path, Contents]]:
    """source(name): a recording of scenarios/NAME.toml made by `hmas sim`, and its contents
    as the Python reader gives them; made once for the module."""
    made: dict[str, tuple[Path, Contents]] = {}

    def get(name: str) -> tuple[Path, Contents]:
        if name not in made:
            out = tmp_path_factory.mktemp(name) / "run.mcap"
            proc = hmas("sim", SCENARIOS / f"{name}.toml", "--out", out)
            assert proc.returncode == 0, proc.stderr
            made[name] = (out, recording_io.read(out))
        return made[name]

    return get


def verify(path: Path) -> subprocess.CompletedProcess:
    return hmas("replay", "verify", path)


def assert_refused(path: Path, *patterns: str) -> str:
    """verify exits 1 with one stderr line `hmas: error: FILE: verify FAILED: ...` that
    matches every regex of `patterns`; returns what follows `verify FAILED: `."""
    proc = verify(path)
    said = f"exit {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    assert proc.returncode == 1, f"verify did not refuse {path.name}:\n{said}"
    lines = proc.stderr.splitlines()
    assert len(lines) == 1, f"verify should say one line on stderr:\n{said}"
    prefix = f"hmas: error: {path}: verify FAILED: "
    assert lines[0].startswith(prefix), f"unexpected wording:\n{said}"
    what = lines[0][len(prefix):]
    for p in patterns:
        assert re.search(p, what), f"verify's line does not match {p!r}:\n{what}"
    return what


def assert_values(what: str, recorded: float, resimulated: float) -> None:
    """`... recorded A, re-simulated B` with A and B the numbers (bit for bit) given."""
    m = re.search(r"recorded (\S+), re-simulated (\S+)$", what)
    assert m, what
    assert float(m.group(1)) == recorded and float(m.group(2)) == resimulated, (what, recorded, resimulated)


def index_of(c: Contents, topic: str, pick: Callable) -> int:
    """The index in c.messages of the first message on `topic` whose decoded value pick()s."""
    for i, m in enumerate(c.messages):
        if m.topic == topic and pick(c.decode(m)):
            return i
    raise AssertionError(f"no message on {topic} matches")


def with_message(c: Contents, i: int, value) -> Contents:
    """`c` with message i's body replaced by `value` encoded (which must differ from it)."""
    old = c.messages[i]
    data = value.SerializeToString()
    assert data != old.data, "the change changed nothing"
    messages = list(c.messages)
    messages[i] = Stored(old.topic, old.sequence, old.log_time, old.publish_time, data)
    return c.replace(messages=messages)


@dataclass
class Edit:
    """One tampered copy: the contents changed and the regexes verify's line must match."""

    contents: Contents
    patterns: tuple[str, ...]
    values: tuple[float, float] | None = None  # (recorded, re-simulated) when numeric


def change_field(c: Contents, topic: str, pick: Callable, change: Callable) -> tuple[Contents, object, object]:
    """`c` with change(value) applied to the first message on `topic` that pick()s; returns
    the contents, the value before (a copy) and after."""
    i = index_of(c, topic, pick)
    before = c.decode(c.messages[i])
    after = c.decode(c.messages[i])
    change(after)
    return with_message(c, i, after), before, after


def at_tick(k: int):
    return lambda v: v.tick == k


def nudge(x: float) -> float:
    """The next double up: the smallest change a value can take."""
    return math.nextafter(x, math.inf)


# --- one value changed ---------------------------------------------------------------------


def state_vector(key: str, agent: int, comp: int, delta: Callable[[float], float]):
    """Edit maker: agents[agent - 1].KEY[comp] of the state of TICK changed by delta."""

    def make(fig3: Contents, fig1: Contents) -> Edit:
        def change(s):
            getattr(s.agents[agent - 1], key)[comp] = delta(getattr(s.agents[agent - 1], key)[comp])

        c, before, after = change_field(fig3, "/hmas/state", at_tick(TICK), change)
        old = getattr(before.agents[agent - 1], key)[comp]
        new = getattr(after.agents[agent - 1], key)[comp]
        path = re.escape(f"field agents[{agent - 1}].{key}[{comp}] (agent {agent}): ")
        return Edit(c, (f"^/hmas/state: tick {TICK}: {path}",), (new, old))

    return make


def state_phi_min(fig3: Contents, fig1: Contents) -> Edit:
    """The least phi agent 2 met at TICK, nudged."""

    def change(s):
        s.agents[1].phi_min = nudge(s.agents[1].phi_min)

    c, before, after = change_field(fig3, "/hmas/state", at_tick(TICK), change)
    path = re.escape("field agents[1].phi_min (agent 2): ")
    return Edit(c, (f"^/hmas/state: tick {TICK}: {path}",), (after.agents[1].phi_min, before.agents[1].phi_min))


def scalar(topic: str, key: str, delta: Callable[[float], float]):
    """Edit maker: KEY of the message of TICK on `topic` changed by delta."""

    def make(fig3: Contents, fig1: Contents) -> Edit:
        c, before, after = change_field(fig3, topic, at_tick(TICK), lambda v: setattr(v, key, delta(getattr(v, key))))
        return Edit(c, (f"^{topic}: tick {TICK}: field {key}: ",), (getattr(after, key), getattr(before, key)))

    return make


def state_tick(fig3: Contents, fig1: Contents) -> Edit:
    c, _b, _a = change_field(fig3, "/hmas/state", at_tick(TICK), lambda s: setattr(s, "tick", TICK + 1))
    # The rest of the message is tick TICK's: verify names the field.
    return Edit(c, (rf"^/hmas/state: tick {TICK}: field tick: recorded {TICK + 1}, re-simulated {TICK}$",))


def state_formation(fig3: Contents, fig1: Contents) -> Edit:
    c, before, _a = change_field(fig3, "/hmas/state", at_tick(TICK), lambda s: setattr(s, "formation", "line"))
    assert before.formation == "square"
    return Edit(c, (f'^/hmas/state: tick {TICK}: field formation: recorded "line", re-simulated "square"$',))


def clearance_absent(fig3: Contents, fig1: Contents) -> Edit:
    c, before, _a = change_field(fig3, "/hmas/metrics", at_tick(TICK), lambda m: m.ClearField("min_clearance"))
    assert before.HasField("min_clearance")
    return Edit(
        c,
        (f"^/hmas/metrics: tick {TICK}: field min_clearance: recorded absent, re-simulated {re.escape(repr(before.min_clearance))}$",),
    )


def event_outcome(fig3: Contents, fig1: Contents) -> Edit:
    c, before, _a = change_field(fig1, "/hmas/events", lambda e: e.outcome == "deferred", lambda e: setattr(e, "outcome", "refused"))
    return Edit(c, (f'^/hmas/events: tick {before.tick}: field outcome: recorded "refused", re-simulated "deferred"$',))


def event_reason(fig3: Contents, fig1: Contents) -> Edit:
    c, before, after = change_field(fig1, "/hmas/events", lambda e: e.outcome == "refused", lambda e: setattr(e, "reason", e.reason + "!"))
    return Edit(
        c,
        (f"^/hmas/events: tick {before.tick}: field reason: recorded {re.escape(chr(34) + after.reason + chr(34))}, re-simulated ",),
    )


def scene_value(fig3: Contents, fig1: Contents) -> Edit:
    ns = SCENE_TICK * 1_000_000

    def change(u):
        p = u.entities[0].spheres[1].pose.position
        p.x = p.x + 1e-6

    i = next(i for i, m in enumerate(fig3.messages) if m.topic == "/foxglove/scene" and m.log_time == ns)
    before = fig3.decode(fig3.messages[i])
    after = fig3.decode(fig3.messages[i])
    change(after)
    c = with_message(fig3, i, after)
    path = re.escape("field entities[0].spheres[1].pose.position.x: ")
    return Edit(
        c,
        (f"^/foxglove/scene: tick {SCENE_TICK}: {path}",),
        (after.entities[0].spheres[1].pose.position.x, before.entities[0].spheres[1].pose.position.x),
    )


def header(change: Callable[[Stored], Stored], pattern: str):
    """Edit maker: the record header of the state of TICK changed (the body is kept)."""

    def make(fig3: Contents, fig1: Contents) -> Edit:
        i = index_of(fig3, "/hmas/state", at_tick(TICK))
        messages = list(fig3.messages)
        messages[i] = change(messages[i])
        return Edit(fig3.replace(messages=messages), (pattern,))

    return make


# --- messages dropped or repeated ----------------------------------------------------------


def drop_middle_state(fig3: Contents, fig1: Contents) -> Edit:
    i = index_of(fig3, "/hmas/state", at_tick(TICK))
    c = fig3.replace(messages=fig3.messages[:i] + fig3.messages[i + 1:])
    return Edit(c, (rf"^/hmas/state: the message of tick {TICK} is missing \(the next one recorded is of tick {TICK + 1}\)$",))


def last_state_index(c: Contents) -> tuple[int, int]:
    i = max(j for j, m in enumerate(c.messages) if m.topic == "/hmas/state")
    return i, c.decode(c.messages[i]).tick


def drop_last_state(fig3: Contents, fig1: Contents) -> Edit:
    i, last = last_state_index(fig3)
    c = fig3.replace(messages=fig3.messages[:i] + fig3.messages[i + 1:])
    # Caught, and the tick is named; but as a disagreement of `hmas.run` with the messages,
    # not as a missing message on /hmas/state (see test_dropped_last_state_names_the_channel).
    return Edit(c, (rf"\b{last}\b",))


def duplicate_state(fig3: Contents, fig1: Contents) -> Edit:
    i = index_of(fig3, "/hmas/state", at_tick(TICK))
    c = fig3.replace(messages=fig3.messages[: i + 1] + [fig3.messages[i]] + fig3.messages[i + 1:])
    return Edit(c, (rf"^/hmas/state: a message of tick {TICK} is repeated or out of order \(tick {TICK + 1} was due\)$",))


# --- the scenario and the closing record ---------------------------------------------------


def with_metadata(c: Contents, name: str, key: str, value: str) -> Contents:
    records = []
    for n, md in c.metadata:
        if n == name:
            assert md[key] != value
            md = {**md, key: value}
        records.append((n, md))
    return c.replace(metadata=records)


def metadata_sha256(fig3: Contents, fig1: Contents) -> Edit:
    c = with_metadata(fig3, "hmas", "scenario_sha256", "0" * 64)
    return Edit(c, ("^the metadata's scenario_sha256 is 0{64}, the attachment's SHA-256 is [0-9a-f]{64}$",))


def metadata_scenario(fig3: Contents, fig1: Contents) -> Edit:
    text = fig3.meta("hmas")["scenario"]
    c = with_metadata(fig3, "hmas", "scenario", text.replace("rho = 0.5", "rho = 0.6", 1))
    return Edit(c, ("^the metadata record `hmas` holds another scenario text than the attachment `scenario.toml`: the metadata's scenario text was changed",))


def attachment(fig3: Contents, fig1: Contents) -> Edit:
    (a,) = fig3.attachments
    changed = Attachment(
        log_time=a.log_time, create_time=a.create_time, name=a.name, media_type=a.media_type, data=a.data + b"# tampered\n"
    )
    c = fig3.replace(attachments=[changed])
    return Edit(c, ("the attachment `scenario.toml`: the attachment was changed",))


def run_last_tick(fig3: Contents, fig1: Contents) -> Edit:
    last = fig3.meta("hmas.run")["last_tick"]
    c = with_metadata(fig3, "hmas.run", "last_tick", str(int(last) - 1))
    return Edit(c, (f'^the closing record `hmas.run` says last_tick = "{int(last) - 1}"; the messages give "{last}"$',))


CASES = {
    "state-x": state_vector("x", 3, 0, nudge),
    "state-u": state_vector("u", 2, 1, lambda v: v + 0.5),
    "state-w": state_vector("w", 2, 0, lambda v: v + 1e-3),
    "state-coupling": state_vector("coupling", 4, 1, nudge),
    "state-phi_min": state_phi_min,
    "state-t": scalar("/hmas/state", "t", nudge),
    "state-tick": state_tick,
    "state-formation": state_formation,
    "metrics-phi": scalar("/hmas/metrics", "phi", nudge),
    "metrics-e": scalar("/hmas/metrics", "e", lambda v: 2 * v),
    "metrics-min_clearance-absent": clearance_absent,
    "event-outcome": event_outcome,
    "event-reason": event_reason,
    "scene-value": scene_value,
    "state-sequence": header(
        lambda m: Stored(m.topic, m.sequence + 1, m.log_time, m.publish_time, m.data),
        rf"^/hmas/state: tick {TICK}: the message's sequence number is {TICK + 1}, expected {TICK}$",
    ),
    "state-log_time": header(
        lambda m: Stored(m.topic, m.sequence, m.log_time + 1, m.publish_time + 1, m.data),
        rf"^/hmas/state: tick {TICK}: log time {TICK}000001 ns and publish time {TICK}000001 ns, expected {TICK}000000 ns$",
    ),
    "state-publish_time": header(
        lambda m: Stored(m.topic, m.sequence, m.log_time, m.publish_time + 1, m.data),
        rf"^/hmas/state: tick {TICK}: log time {TICK}000000 ns and publish time {TICK}000001 ns, expected {TICK}000000 ns$",
    ),
    "state-dropped-middle": drop_middle_state,
    "state-dropped-last": drop_last_state,
    "state-duplicated": duplicate_state,
    "metadata-scenario_sha256": metadata_sha256,
    "metadata-scenario": metadata_scenario,
    "attachment": attachment,
    "hmas.run-last_tick": run_last_tick,
}


@pytest.mark.parametrize("case", list(CASES))
def test_tampered_copy_is_refused(source, tmp_path, case):
    _p3, fig3 = source("paper-fig3")
    _p1, fig1 = source("paper-fig1")
    edit = CASES[case](fig3, fig1)
    out = recording_io.write(edit.contents, tmp_path / f"{case}.mcap")
    what = assert_refused(out, *edit.patterns)
    if edit.values is not None:
        assert_values(what, *edit.values)
    print(what)


def test_dropped_last_state_names_the_channel(source, tmp_path):
    _p3, fig3 = source("paper-fig3")
    i, last = last_state_index(fig3)
    out = recording_io.write(fig3.replace(messages=fig3.messages[:i] + fig3.messages[i + 1:]), tmp_path / "x.mcap")
    assert_refused(out, rf"^/hmas/state: the message of tick {last} is missing")


# --- the untouched copy --------------------------------------------------------------------

LAYOUTS = {
    "zstd-1MiB-chunks": {},
    "zstd-64KiB-chunks": {"chunk_size": 64 * 1024},
    "uncompressed-chunks": {"compression": CompressionType.NONE},
    "no-chunks": {"use_chunking": False},
}


@pytest.mark.parametrize("layout", list(LAYOUTS))
def test_untouched_copy_verifies(source, tmp_path, layout):
    """The same messages, schemas, channels, attachment and metadata, written by the Python
    writer with another chunk layout: verify does not depend on how the file is chunked."""
    path, contents = source("paper-fig1")
    out = recording_io.write(contents, tmp_path / "same.mcap", **LAYOUTS[layout])
    assert recording_io.messages_of(out) == recording_io.messages_of(path)
    proc = verify(out)
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == "" and "verified 49212 messages" in proc.stdout, proc.stdout


def test_lz4_copy_verifies(source, tmp_path):
    _path, contents = source("paper-fig1")
    out = recording_io.write(contents, tmp_path / "lz4.mcap", compression=CompressionType.LZ4)
    proc = verify(out)
    assert proc.returncode == 0, proc.stderr


# --- the records around the messages -------------------------------------------------------


def swapped_schema(c: Contents) -> Contents:
    """/hmas/metrics' schema record named hmas.State: a foreign reader decodes garbage."""
    sid = c.channel("/hmas/metrics").schema_id
    s = c.schemas[sid]
    schemas = dict(c.schemas)
    schemas[sid] = type(s)(id=s.id, name="hmas.State", encoding=s.encoding, data=s.data)
    return c.replace(schemas=schemas)


GAPS = {
    "schema-name": swapped_schema,
    "metadata-name": lambda c: with_metadata(c, "hmas", "name", "another-scenario"),
    "metadata-encoding": lambda c: with_metadata(c, "hmas", "encoding", "json"),
}


@pytest.mark.parametrize("gap", list(GAPS))
def test_tampered_records_fail_verify(source, tmp_path, gap):
    _path, contents = source("paper-fig1")
    out = recording_io.write(GAPS[gap](contents), tmp_path / f"{gap}.mcap")
    proc = verify(out)
    assert proc.returncode == 1 and len(proc.stderr.splitlines()) == 1, proc.stderr
