"""Recordings made by the real `hmas`, read with the official Python MCAP reader.

Each test runs the binary (target/debug/hmas under the repository root, or $HMAS_BIN) and
checks its output with check_recording.py: every channel read, every protobuf message decoded
from the FileDescriptorSet the file carries (mcap_protobuf's DecoderFactory), the schemas held
to format/proto/hmas.proto and Foxglove's SceneUpdate, the scenario attached byte for byte.
The CLI these tests drive:

    hmas sim SCENARIO --out FILE [--record-every K] [--json]
    hmas recover BROKEN -o FIXED
    hmas replay verify FILE
    hmas replay cat FILE [--topics T,...] [--from S] [--to S]
    hmas replay info FILE --json
    hmas replay export FILE --csv -o DIR

The tampering tests of `replay verify` are in test_tampering.py.
"""

from __future__ import annotations

import csv
import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

sys.path.insert(0, str(Path(__file__).resolve().parent))
import recording_io  # noqa: E402
from check_recording import REPO, CheckError, Report, check_recording  # noqa: E402

# The binary scripts/test builds (cargo build --workspace --bins), or $HMAS_BIN.
_TARGET = Path(os.environ.get("CARGO_TARGET_DIR", "target"))
BIN = Path(os.environ.get("HMAS_BIN") or (REPO / _TARGET / "debug" / "hmas"))
SCENARIOS = REPO / "scenarios"
FIG3 = SCENARIOS / "paper-fig3.toml"
# Topics whose bytes two runs of one scenario must reproduce (docs/recording.md: all but latency).
DETERMINISTIC = ("/hmas/state", "/hmas/metrics", "/hmas/events", "/foxglove/scene")
# How long the long runs get before a signal, once their file has appeared.
RUN_FOR = 0.5


def hmas(*args: str | Path, timeout: float = 600) -> subprocess.CompletedProcess:
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
    return subprocess.run(
        [str(BIN), *map(str, args)],
        cwd=REPO,
        stdin=subprocess.DEVNULL,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def ok(proc: subprocess.CompletedProcess) -> subprocess.CompletedProcess:
    assert proc.returncode == 0, (
        f"{' '.join(proc.args)} exited {proc.returncode}\nstdout:\n{proc.stdout}\nstderr:\n{proc.stderr}"
    )
    return proc


def record(scenario: Path, out: Path, *extra: str) -> Path:
    ok(hmas("sim", scenario, "--out", out, *extra))
    assert out.is_file() and out.stat().st_size > 0, f"hmas sim --out wrote no {out}"
    return out


def messages(path: Path, topics=None) -> list[tuple[str, int, int, bytes]]:
    """(topic, log_time, publish_time, data) of every message, in file order."""
    with open(path, "rb") as f:
        return [
            (ch.topic, m.log_time, m.publish_time, m.data)
            for _s, ch, m in make_reader(f).iter_messages(topics=topics, log_time_order=False)
        ]


def long_scenario(tmp: Path, duration: float = 600.0) -> Path:
    """paper-fig3 with a duration long enough to be still running when the signal comes (600 s
    of simulated time, some seconds of wall-clock time), and short enough for `replay verify`
    of the stopped run, which re-simulates the rest of the horizon, to take seconds."""
    text = FIG3.read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^duration\s*=.*$", f"duration = {duration}", text, count=1)
    assert n == 1, "paper-fig3.toml has no top-level `duration = …` line"
    out = tmp / "long-fig3.toml"
    out.write_text(text, encoding="utf-8")
    return out


def start_long_run(tmp: Path, name: str) -> tuple[subprocess.Popen, Path, Path, Path]:
    """Start the long run recording every tick; return once it has written for RUN_FOR s."""
    scenario = long_scenario(tmp)
    out = tmp / f"{name}.mcap"
    log = tmp / f"{name}.log"
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
    with open(log, "wb") as logf:
        proc = subprocess.Popen(
            [str(BIN), "sim", str(scenario), "--out", str(out), "--record-every", "1"],
            cwd=REPO,
            stdin=subprocess.DEVNULL,
            stdout=logf,
            stderr=subprocess.STDOUT,
        )
    deadline = time.monotonic() + 60
    while not (out.exists() and out.stat().st_size > 0):
        if proc.poll() is not None:
            pytest.fail(f"hmas sim exited {proc.returncode} before writing {out}:\n{log.read_text()}")
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            pytest.fail(f"hmas sim wrote nothing to {out} within 60 s")
        time.sleep(0.01)
    first_size = out.stat().st_size
    time.sleep(RUN_FOR)
    # Some messages must be on disk, beyond what the writer put there on opening the file.
    while out.stat().st_size <= first_size and proc.poll() is None:
        if time.monotonic() > deadline:
            proc.kill()
            proc.wait()
            pytest.fail(f"{out} stayed at {first_size} bytes: the writer flushes nothing while running")
        time.sleep(0.05)
    if proc.poll() is not None:
        pytest.fail(
            f"hmas sim finished ({proc.returncode}) within {RUN_FOR} s of a {scenario.name} run; "
            f"make the run longer:\n{log.read_text()}"
        )
    return proc, out, scenario, log


def assert_consecutive(ticks: list[int]) -> None:
    assert ticks, "no state recorded"
    gaps = [(a, b) for a, b in zip(ticks, ticks[1:]) if b != a + 1]
    assert not gaps, f"state ticks are not consecutive with --record-every 1: first gap {gaps[0]}"


# --- (i) every channel of a fresh recording ------------------------------------------------


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """runs(name): one recording per scenario, made once for the module (default flags)."""
    made: dict[str, Path] = {}

    def get(name: str) -> Path:
        if name not in made:
            tmp = tmp_path_factory.mktemp(name)
            made[name] = record(SCENARIOS / f"{name}.toml", tmp / "run.mcap")
        return made[name]

    return get


@pytest.fixture(scope="module")
def reports(runs):
    """reports(name): check_recording's report on runs(name), made once (the check is slow)."""
    done: dict[str, Report] = {}

    def get(name: str) -> Report:
        if name not in done:
            done[name] = check_recording(runs(name), SCENARIOS / f"{name}.toml", expect_complete=True)
        return done[name]

    return get


@pytest.mark.parametrize("name", ["paper-fig3", "octahedron-box", "paper-fig1"])
def test_recording_reads_and_validates(reports, name):
    scenario = SCENARIOS / f"{name}.toml"
    report = reports(name)
    print(report.summary_line())
    assert report.attachment == scenario.read_bytes()
    # The recording ends where the run ends, at the positions `hmas sim --json` prints.
    summary = json.loads(ok(hmas("sim", scenario, "--json")).stdout)
    assert report.last_state is not None
    assert report.last_state["tick"] == summary["ticks"], "the last recorded state is not the last tick"
    assert [a["x"] for a in report.last_state["agents"]] == summary["final_positions"]
    # The version recorded is this binary's.
    version = ok(hmas("--version")).stdout
    assert report.metadata["version"] in version, (report.metadata["version"], version)
    if name == "paper-fig1":
        # Every event the run handled is on /hmas/events, in order, with the same fields.
        assert summary["events"], "paper-fig1 should raise events"
        assert report.events == summary["events"]
        outcomes = {e["outcome"] for e in report.events}
        assert outcomes == {"taken", "refused", "deferred"}, outcomes


def test_two_runs_write_identical_messages(runs, tmp_path):
    first = runs("paper-fig3")
    second = record(FIG3, tmp_path / "again.mcap")
    assert messages(first, DETERMINISTIC) == messages(second, DETERMINISTIC)


@pytest.mark.parametrize("how", ["lz4", "none"])
def test_every_compression_holds_the_same_messages(runs, tmp_path, how):
    """`--compression lz4|none`: the official reader (lz4 chunks through the `lz4` package,
    as mcap's reader does) reads every check of docs/recording.md, and the messages are the
    zstd file's, byte for byte."""
    other = record(FIG3, tmp_path / f"{how}.mcap", "--compression", how)
    check_recording(other, FIG3, expect_complete=True)
    with open(other, "rb") as f:
        chunks = {c.compression for c in make_reader(f).get_summary().chunk_indexes}
    assert chunks == {"" if how == "none" else how}, chunks
    assert messages(runs("paper-fig3")) == messages(other)


def test_record_every_thins_state_only(tmp_path):
    scenario = SCENARIOS / "octahedron-box.toml"
    out = record(scenario, tmp_path / "every10.mcap", "--record-every", "10")
    report = check_recording(out, scenario, expect_complete=True)
    assert report.state_ticks, "no state recorded"
    assert all(t % 10 == 0 for t in report.state_ticks), report.state_ticks[:20]
    assert report.counts["/hmas/metrics"] > report.counts["/hmas/state"]


# --- (ii) SIGKILL, then `hmas recover` -----------------------------------------------------


@pytest.fixture(scope="module")
def killed(tmp_path_factory):
    """A long run killed (SIGKILL) while writing, and `hmas recover`'s output for it:
    (broken file, recovered file, scenario, what recover said)."""
    tmp = tmp_path_factory.mktemp("killed")
    proc, broken, scenario, log = start_long_run(tmp, "k")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    fixed = tmp / "fixed.mcap"
    said = ok(hmas("recover", broken, "-o", fixed))
    return broken, fixed, scenario, said.stdout + said.stderr


def test_sigkill_then_recover(killed):
    broken, fixed, scenario, said = killed

    # As the writer left it, the file does not read completely.
    with pytest.raises(CheckError) as cut:
        check_recording(broken, scenario)
    print(cut.value)
    with open(broken, "rb") as f:
        try:
            summary = make_reader(f).get_summary()
        except Exception:
            summary = None
    assert summary is None, "a writer killed mid-run cannot have written the summary section"

    kept = [int(n) for n in re.findall(r"(\d+)\s+messages?\b", said)]
    assert kept, f"`hmas recover` should say how many messages it kept; it said:\n{said}"

    report = check_recording(fixed, scenario, expect_complete=True)
    print(report.summary_line())
    assert report.messages > 0 and report.counts["/hmas/state"] > 0
    assert report.messages in kept, f"recover said {kept}, the repaired file holds {report.messages} messages"
    assert report.attachment == scenario.read_bytes()
    assert_consecutive(report.state_ticks)
    assert report.state_ticks[0] == 0
    # The closing record is rebuilt from the messages (check_recording holds it to them).
    assert report.run_metadata is not None and report.run_metadata.get("recovered") == "true"
    assert report.run_metadata["last_tick"] == str(report.state_ticks[-1])


def test_recovered_file_verifies(killed):
    """Chunks hold whole ticks, so a file cut after any chunk ends on a tick: what a killed
    run left verifies as the first part of the run."""
    _broken, fixed, _scenario, _said = killed
    proc = hmas("replay", "verify", fixed)
    assert proc.returncode == 0, proc.stderr
    assert "the recording stops at tick" in proc.stdout, proc.stdout


def test_recovered_chunks_stay_bounded(killed):
    """The writer closes chunks at 1 MiB of messages; a recovered file keeps that bound (one
    chunk of every message would pass `replay verify`'s 64 MiB limit on a long run)."""
    broken, fixed, _scenario, _said = killed
    with open(fixed, "rb") as f:
        summary = make_reader(f).get_summary()
    largest = max(c.uncompressed_size for c in summary.chunk_indexes)
    assert len(summary.chunk_indexes) > 1 and largest <= 4 << 20, (
        f"{len(summary.chunk_indexes)} chunk(s), the largest {largest} bytes uncompressed"
    )


# --- (iii) SIGINT and SIGTERM finish the file ----------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finishes_the_file(tmp_path, sig):
    """Ctrl-C or SIGTERM stops the run and the file is complete as it is, no recover needed.

    The process must exit by itself (exit code >= 0: it caught the signal), not die of it
    (a negative return code here); the code it chooses is not checked (0, or 128 + signal
    number by convention, are both fine). What it holds verifies against a re-simulation.
    """
    proc, out, scenario, log = start_long_run(tmp_path, sig.name.lower())
    proc.send_signal(sig)
    try:
        proc.wait(timeout=60)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
        pytest.fail(f"hmas sim did not stop within 60 s of {sig.name}")
    assert proc.returncode >= 0, f"hmas sim died of {sig.name} ({proc.returncode}) instead of finishing the file"
    with open(out, "rb") as f:
        assert make_reader(f).get_summary() is not None, "no summary section: the file was not finished"
    report = check_recording(out, scenario, expect_complete=True)
    print(f"{sig.name}: exit {proc.returncode}; {report.summary_line()}")
    assert_consecutive(report.state_ticks)
    assert report.state_ticks[0] == 0
    assert report.run_metadata["last_tick"] == str(report.state_ticks[-1])
    said = ok(hmas("replay", "verify", out)).stdout
    assert f"ticks 0 to {report.state_ticks[-1]}" in said, said


# --- (iv) replay verify --------------------------------------------------------------------


def same_records(a: Path, b: Path) -> bool:
    """Same header, schemas, channels, attachments and metadata (ids aside)."""

    def records(path: Path):
        with open(path, "rb") as f:
            r = make_reader(f)
            s = r.get_summary()
            return (
                r.get_header(),
                sorted((x.name, x.encoding, x.data) for x in s.schemas.values()),
                sorted((c.topic, c.message_encoding, tuple(sorted(c.metadata.items()))) for c in s.channels.values()),
                [(x.name, x.media_type, x.create_time, x.log_time, x.data) for x in r.iter_attachments()],
                sorted((m.name, tuple(sorted(m.metadata.items()))) for m in r.iter_metadata()),
            )

    return records(a) == records(b)


def test_replay_verify(runs, tmp_path):
    run = runs("paper-fig3")
    ok(hmas("replay", "verify", run))

    # Control: the Python rewrite alone does not upset verify.
    contents = recording_io.read(run)
    original = recording_io.messages_of(run)
    same = recording_io.write(contents, tmp_path / "same.mcap")
    assert recording_io.messages_of(same) == original
    assert same_records(same, run)
    ok(hmas("replay", "verify", same))

    # One value altered: agent 2's x[0] at tick 1234 (or the first recorded tick after it).
    states = [m for m in contents.messages if m.topic == "/hmas/state"]
    target = next(i for i, m in enumerate(states) if contents.decode(m).tick >= 1234)
    msg = contents.decode(states[target])
    tick = msg.tick
    agent = next(a for a in msg.agents if a.id == 2)
    before = agent.x[0]
    agent.x[0] = before + 1e-9
    assert agent.x[0] != before
    altered_msg = states[target]
    messages = [
        recording_io.Stored(m.topic, m.sequence, m.log_time, m.publish_time, msg.SerializeToString())
        if m is altered_msg
        else m
        for m in contents.messages
    ]
    altered = recording_io.write(contents.replace(messages=messages), tmp_path / "altered.mcap")
    diff = [(a, b) for a, b in zip(original, recording_io.messages_of(altered)) if a != b]
    assert len(diff) == 1 and diff[0][0][0] == "/hmas/state", "exactly one state message must differ"
    # Still a valid recording: only the value is wrong (the rest is copied as read).
    assert same_records(run, altered)
    check_recording(altered, FIG3, expect_complete=True)

    proc = hmas("replay", "verify", altered)
    said = proc.stdout + proc.stderr
    assert proc.returncode != 0, f"replay verify passed a recording with tick {tick} altered:\n{said}"
    assert re.search(rf"\btick\D{{0,3}}{tick}\b", said, re.I), f"verify should name tick {tick}:\n{said}"
    assert re.search(r"\bagent\D{0,3}2\b", said, re.I), f"verify should name agent 2:\n{said}"


# --- (v) replay cat, info and export -------------------------------------------------------


def test_replay_cat_and_info(runs, reports):
    """`replay cat` decodes with the file's schemas as the Python reader does; `replay info`
    reads the same counts and closing record from the summary."""
    run = runs("paper-fig1")
    report = reports("paper-fig1")
    lines = ok(hmas("replay", "cat", run, "--topics", "/hmas/events,/hmas/metrics", "--from", "5", "--to", "5.002"))
    rows = [json.loads(line) for line in lines.stdout.splitlines()]
    assert {r["topic"] for r in rows} == {"/hmas/events", "/hmas/metrics"}
    assert all(r["log_time"] == r["publish_time"] and 5_000_000_000 <= r["log_time"] <= 5_002_000_000 for r in rows)
    assert [r["data"]["tick"] for r in rows if r["topic"] == "/hmas/metrics"] == [5000, 5001, 5002]
    assert [r["data"]["tick"] for r in rows if r["topic"] == "/hmas/events"] == [
        e["tick"] for e in report.events if 5000 <= e["tick"] <= 5002
    ]
    # The events, all of them: the same values as the Python decoder's.
    events = [json.loads(line) for line in ok(hmas("replay", "cat", run, "--topics", "/hmas/events")).stdout.splitlines()]
    assert [e["data"] for e in events] == report.events
    assert [e["sequence"] for e in events] == list(range(len(report.events)))
    # The last state, absent optional fields left out of the metrics (fig1 has no obstacle).
    last = report.last_state["t"]
    tail = [json.loads(line) for line in ok(hmas("replay", "cat", run, "--from", str(last))).stdout.splitlines()]
    state = next(r for r in tail if r["topic"] == "/hmas/state")
    # The last state has no control: no agent's phi_min is there (absent, left out of the JSON).
    assert all(a["phi_min"] is None for a in report.last_state["agents"])
    present = [{k: v for k, v in a.items() if v is not None} for a in report.last_state["agents"]]
    assert state["data"] == {**report.last_state, "agents": present}
    metrics = next(r for r in tail if r["topic"] == "/hmas/metrics")["data"]
    assert "min_clearance" not in metrics and report.last_metrics["min_clearance"] is None
    assert metrics == {k: v for k, v in report.last_metrics.items() if v is not None}

    info = json.loads(ok(hmas("replay", "info", run, "--json")).stdout)
    assert {t: c["messages"] for t, c in info["channels"].items()} == report.counts
    assert {t: c["schema"] for t, c in info["channels"].items()} == report.schemas
    assert info["hmas"] == {k: v for k, v in report.metadata.items() if k != "scenario"}
    assert info["run"]["last_tick"] == report.run_metadata["last_tick"]
    assert info["run"]["final_metrics"] == report.last_metrics
    assert info["time_range_ns"] == list(report.log_range)


def test_replay_export_csv(runs, reports, tmp_path):
    run = runs("paper-fig1")
    report = reports("paper-fig1")
    out = tmp_path / "csv"
    out.mkdir()
    ok(hmas("replay", "export", run, "--csv", "-o", out))

    def table(name: str) -> tuple[list[str], list[dict[str, str]]]:
        with open(out / name, newline="", encoding="utf-8") as f:
            rows = list(csv.reader(f))
        return rows[0], [dict(zip(rows[0], r)) for r in rows[1:]]

    # One row per metrics message, a column per hmas.Metrics field; absent is empty.
    head, metrics = table("metrics.csv")
    assert head == ["tick", "t", "phi", "e", "e_abs", "min_clearance", "min_separation", "penetrations"]
    assert len(metrics) == report.counts["/hmas/metrics"]
    last = metrics[-1]
    assert last["min_clearance"] == "" and report.last_metrics["min_clearance"] is None
    for key in ("tick", "penetrations"):
        assert int(last[key]) == report.last_metrics[key]
    for key in ("t", "phi", "e", "e_abs", "min_separation"):
        assert float(last[key]) == report.last_metrics[key], key

    # One row per (state message, agent), the agent's vectors one column per component.
    head, states = table("states.csv")
    assert head == ["tick", "t", "formation", "coupling", "agent", "x_x", "x_y", "u_x", "u_y", "w_x", "w_y", "coupling_x", "coupling_y", "phi_min"], head
    n_agents = len(report.last_state["agents"])
    assert len(states) == report.counts["/hmas/state"] * n_agents
    for row, agent in zip(states[-n_agents:], report.last_state["agents"]):
        assert int(row["tick"]) == report.last_state["tick"] and int(row["agent"]) == agent["id"]
        assert row["formation"] == report.last_state["formation"]
        assert [float(row["x_x"]), float(row["x_y"])] == agent["x"]

    # One row per event, every field as decoded.
    head, events = table("events.csv")
    assert head == ["tick", "t", "event", "from", "to", "cause", "outcome", "reason"]
    assert [{**r, "tick": int(r["tick"]), "t": float(r["t"])} for r in events] == report.events
