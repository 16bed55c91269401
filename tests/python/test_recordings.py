"""Recordings made by the real `hmas`, read with the official Python MCAP reader.

Each test runs the binary (target/debug/hmas under the repository root, or $HMAS_BIN) and
checks its output with check_recording.py: every channel read, every message validated
against the vendored Foxglove schemas and our hmas.* schemas, the scenario attached byte for
byte. The CLI these tests drive:

    hmas sim SCENARIO --out FILE [--record-every K]
    hmas recover BROKEN -o FIXED
    hmas replay verify FILE
    hmas replay export FILE --csv -o DIR
"""

from __future__ import annotations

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
from mcap.writer import CompressionType, Writer

sys.path.insert(0, str(Path(__file__).resolve().parent))
from check_recording import REPO, CheckError, Report, check_recording, load_schema  # noqa: E402

# The binary scripts/test builds (cargo build --workspace --bins), or $HMAS_BIN.
_TARGET = Path(os.environ.get("CARGO_TARGET_DIR", "target"))
BIN = Path(os.environ.get("HMAS_BIN") or (REPO / _TARGET / "debug" / "hmas"))
SCENARIOS = REPO / "scenarios"
FIG3 = SCENARIOS / "paper-fig3.toml"
# Topics whose bytes two runs of one scenario must reproduce (SPEC §7: all but latency).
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


def long_scenario(tmp: Path, duration: float = 3000.0) -> Path:
    """paper-fig3 with a duration long enough to be still running when the signal comes."""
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


def test_record_every_thins_state_only(tmp_path):
    scenario = SCENARIOS / "octahedron-box.toml"
    out = record(scenario, tmp_path / "every10.mcap", "--record-every", "10")
    report = check_recording(out, scenario, expect_complete=True)
    assert report.state_ticks, "no state recorded"
    assert all(t % 10 == 0 for t in report.state_ticks), report.state_ticks[:20]
    assert report.counts["/hmas/metrics"] > report.counts["/hmas/state"]


# --- (ii) SIGKILL, then `hmas recover` -----------------------------------------------------


def test_sigkill_then_recover(tmp_path):
    proc, broken, scenario, log = start_long_run(tmp_path, "k")
    proc.send_signal(signal.SIGKILL)
    proc.wait(timeout=30)
    assert proc.returncode == -signal.SIGKILL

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

    fixed = tmp_path / "fixed.mcap"
    proc = ok(hmas("recover", broken, "-o", fixed))
    said = proc.stdout + proc.stderr
    kept = [int(n) for n in re.findall(r"(\d+)\s+messages?\b", said)]
    assert kept, f"`hmas recover` should say how many messages it kept; it said:\n{said}"

    report = check_recording(fixed, scenario, expect_complete=True)
    print(report.summary_line())
    assert report.messages > 0 and report.counts["/hmas/state"] > 0
    assert report.messages in kept, f"recover said {kept}, the repaired file holds {report.messages} messages"
    assert report.attachment == scenario.read_bytes()
    assert_consecutive(report.state_ticks)
    assert report.state_ticks[0] == 0


# --- (iii) SIGINT and SIGTERM finish the file ----------------------------------------------


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_finishes_the_file(tmp_path, sig):
    """Ctrl-C or SIGTERM stops the run and the file is complete as it is, no recover needed.

    The process must exit by itself (exit code >= 0: it caught the signal), not die of it
    (a negative return code here); the code it chooses is not checked (0, or 128 + signal
    number by convention, are both fine).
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


# --- (iv) replay verify --------------------------------------------------------------------


def rewrite(src: Path, dst: Path, alter=None) -> None:
    """Copy a recording with mcap's Python writer, message for message.

    alter(topic, message bytes) returns the bytes to write instead, or None to keep them.
    Header, schemas, channels, attachments, metadata, times and sequences are copied as read.
    """
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader = make_reader(f)
        header = reader.get_header()
        summary = reader.get_summary()
        assert summary is not None
        w = Writer(g, compression=CompressionType.ZSTD)
        w.start(profile=header.profile, library=header.library)
        schema_ids = {
            sid: w.register_schema(s.name, s.encoding, s.data) for sid, s in sorted(summary.schemas.items())
        }
        channel_ids = {
            cid: w.register_channel(c.topic, c.message_encoding, schema_ids.get(c.schema_id, 0), c.metadata)
            for cid, c in sorted(summary.channels.items())
        }
        for a in reader.iter_attachments():
            w.add_attachment(a.create_time, a.log_time, a.name, a.media_type, a.data)
        for m in reader.iter_metadata():
            w.add_metadata(m.name, m.metadata)
        for _s, ch, m in reader.iter_messages(log_time_order=False):
            data = m.data
            if alter is not None:
                changed = alter(ch.topic, data)
                if changed is not None:
                    data = changed
            w.add_message(channel_ids[ch.id], m.log_time, data, m.publish_time, m.sequence)
        w.finish()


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
                [(m.name, m.metadata) for m in r.iter_metadata()],
            )

    return records(a) == records(b)


def test_replay_verify(runs, tmp_path):
    run = runs("paper-fig3")
    ok(hmas("replay", "verify", run))

    # Control: the Python rewrite alone does not upset verify.
    same = tmp_path / "same.mcap"
    rewrite(run, same)
    assert messages(same) == messages(run)
    assert same_records(same, run)
    ok(hmas("replay", "verify", same))

    # One value altered: agent 2's x[0] at tick 1234 (or the first recorded tick after it).
    ticks = [json.loads(d)["tick"] for _t, _l, _p, d in messages(run, ["/hmas/state"])]
    target = next(t for t in ticks if t >= 1234)
    changed = []

    def alter(topic: str, data: bytes) -> bytes | None:
        if topic != "/hmas/state":
            return None
        msg = json.loads(data)
        if msg["tick"] != target:
            return None
        agent = next(a for a in msg["agents"] if a["id"] == 2)
        before = agent["x"][0]
        agent["x"][0] = before + 1e-9
        assert agent["x"][0] != before
        changed.append((before, agent["x"][0]))
        return json.dumps(msg, separators=(",", ":"), ensure_ascii=False).encode("utf-8")

    altered = tmp_path / "altered.mcap"
    rewrite(run, altered, alter)
    assert len(changed) == 1, f"expected exactly one state message at tick {target}"
    diff = [(a, b) for a, b in zip(messages(run), messages(altered)) if a != b]
    assert len(diff) == 1 and diff[0][0][0] == "/hmas/state", "exactly one state message must differ"
    # Still a valid recording: only the value is wrong (the rest is copied as read).
    _schema, validator = load_schema("hmas.State")
    validator.validate(json.loads(diff[0][1][3]))
    assert same_records(run, altered)

    proc = hmas("replay", "verify", altered)
    said = proc.stdout + proc.stderr
    assert proc.returncode != 0, f"replay verify passed a recording with tick {target} altered:\n{said}"
    assert re.search(rf"\btick\D{{0,3}}{target}\b", said, re.I), f"verify should name tick {target}:\n{said}"
    assert re.search(r"\bagent\D{0,3}2\b", said, re.I), f"verify should name agent 2:\n{said}"


# --- (v) replay export --csv (provisional) -------------------------------------------------
# PROVISIONAL: written before `hmas replay export` existed. It assumes the files
# states.csv and metrics.csv in the -o directory, a header row whose first columns are
# `tick,t`, metrics.csv with a column per hmas.Metrics field and a row per metrics message,
# and states.csv with a row per state message or per (state message, agent). Adjust it to the
# CLI as shipped if that differs in a reasonable way.


@pytest.mark.provisional
def test_replay_export_csv(runs, reports, tmp_path):
    run = runs("paper-fig3")
    report = reports("paper-fig3")
    out = tmp_path / "csv"
    out.mkdir()
    ok(hmas("replay", "export", run, "--csv", "-o", out))
    states = (out / "states.csv").read_text(encoding="utf-8").splitlines()
    metrics = (out / "metrics.csv").read_text(encoding="utf-8").splitlines()

    m_head = metrics[0].split(",")
    assert m_head[:2] == ["tick", "t"], m_head
    for col in ("phi", "e", "e_abs", "min_clearance", "min_separation", "penetrations"):
        assert col in m_head, f"metrics.csv has no column {col}: {m_head}"
    assert len(metrics) - 1 == report.counts["/hmas/metrics"]

    s_head = states[0].split(",")
    assert s_head[:2] == ["tick", "t"], s_head
    n_states = report.counts["/hmas/state"]
    n_agents = len(report.last_state["agents"])
    assert len(states) - 1 in (n_states, n_states * n_agents), (len(states) - 1, n_states, n_agents)
    # The last row holds the final state's tick.
    assert states[-1].split(",")[0] == str(report.last_state["tick"])
