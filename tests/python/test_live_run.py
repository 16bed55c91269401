"""A live `hmas run`, attached from Python through iceoryx2's own Python bindings.

Real processes, real shared memory: `hmas run --mode realtime` (real time, so that a slow
observer never holds the plant back; in lockstep a subscriber's full buffer makes the plant
wait), then hmas_client.py opens the run's `state` and `trigger` services with the run's
iceoryx2 configuration, reads states and raises one event. After the run, its recording must
hold exactly what the client saw, and the run must have left nothing behind.

The scenario (data/live-trigger.toml) runs 800 ticks of 0.01 s and has no event of its own;
at `--speed 1` it lives 8 s of wall-clock time after its start barrier, ample for the client
(which needs well under a second) on a loaded machine, so the run ends by itself and
`hmas run` exits 0.
"""

from __future__ import annotations

import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from check_recording import REPO, check_recording  # noqa: E402
from processes import Proc, topic  # noqa: E402
from hmas_client import DEFAULT_BASE, RunClient, shm_leftovers  # noqa: E402

# The binary scripts/test builds (cargo build --workspace --bins), or $HMAS_BIN, as in
# test_recordings.py; `hmas run` finds the process binaries beside it.
_TARGET = Path(os.environ.get("CARGO_TARGET_DIR", "target"))
BIN = Path(os.environ.get("HMAS_BIN") or (REPO / _TARGET / "debug" / "hmas"))
SCENARIO = HERE / "data" / "live-trigger.toml"
SPEED = 1.0
# Simulated seconds of the scenario (its `duration`).
DURATION = 8.0
# The initial formation and the event that leaves it (the scenario's automaton).
INITIAL = "square"
EVENT, TARGET = "transform1", "line"
# States the client reads and compares with the recording.
SAMPLES = 5
# Generous bounds for a loaded 2-core machine; no assertion is on timing.
START_TIMEOUT = 60.0
IO_TIMEOUT = 20.0
RUN_ID = re.compile(r"hmas: run (\d+-[0-9a-f]+) ")


class Launched(Proc):
    """`hmas run ARGS…` in the background, its output collected line by line."""

    def __init__(self, *args: str | Path) -> None:
        if not BIN.is_file():
            pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
        super().__init__([BIN, *args], "hmas run")

    def run_id(self, timeout: float) -> str:
        """The run id from the `hmas: run <ID> — …` line."""
        return self.line(self.stderr, RUN_ID, timeout).group(1)

    def stop(self) -> None:
        """Ends the run if it is still going (after a failure): SIGINT, then SIGKILL."""
        super().stop(grace=15)


def test_python_client_reads_state_and_triggers_an_event(tmp_path: Path) -> None:
    out = tmp_path / "live.mcap"
    run = Launched(
        "run", SCENARIO, "--mode", "realtime", "--speed", str(SPEED), "--out", out
    )
    try:
        run_id = run.run_id(START_TIMEOUT)
        root = DEFAULT_BASE / run_id

        # 2. and 3.: attach, read states, raise the event, then detach while the run goes on
        # (the client's node lives under the run's root, which the run removes at its end).
        with RunClient(run_id, timeout=START_TIMEOUT) as client:
            assert client.agents == 4 and client.safe_overflow
            states = [client.receive_state(timeout=IO_TIMEOUT) for _ in range(SAMPLES)]
            reply = client.trigger(EVENT, timeout=IO_TIMEOUT)
        assert reply.outcome_name == "taken", reply
        assert reply.reason == f"in force from tick {reply.tick + 1}", reply

        # 4. the run ends by itself.
        code = run.wait(DURATION / SPEED + START_TIMEOUT)
        assert code == 0, f"hmas run exited {code}\n{run.output()}"
    finally:
        run.stop()

    # The recording of `hmas run` (with its /hmas/latency channel) passes the checks too.
    report = check_recording(out, SCENARIO, expect_complete=True)
    assert report.schemas.get("/hmas/latency") == "hmas.Latency", report.schemas

    # The states the client saw are the recorded ones, bit for bit (protobuf doubles;
    # a real-time recorder may drop a tick, so compare the sampled ticks it has, at least
    # one). The scenario is 2D: the wire's z is 0.
    recorded = {s["tick"]: s for s in topic(out, "/hmas/state")}
    ticks = [s.tick for s in states]
    assert ticks == sorted(set(ticks)), f"ticks not increasing: {ticks}"
    compared = 0
    for s in states:
        assert s.status == 0 and not s.stopped
        rec = recorded.get(s.tick)
        if rec is None:
            continue
        compared += 1
        assert rec["t"] == s.t
        # No event came before the client's: the run is in its initial formation.
        assert rec["formation"] == INITIAL, rec
        want = [tuple(a["x"]) for a in rec["agents"]]
        got = [p[: len(w)] for p, w in zip(s.positions, want)]
        assert got == want, f"tick {s.tick}: state {s.positions}, recorded {want}"
        assert all(p[2] == 0.0 for p in s.positions), s.positions
        assert len(s.positions) == len(want) == 4
    assert compared >= 1, f"none of the ticks {ticks} is in the recording"

    # The event, as the coordinator answered it.
    events = topic(out, "/hmas/events")
    ours = [e for e in events if e["event"] == EVENT and e["cause"] == "external"]
    assert len(ours) == 1, events
    e = ours[0]
    assert (e["tick"], e["outcome"], e["from"], e["to"]) == (reply.tick, "taken", INITIAL, TARGET), e
    assert e["reason"] == reply.reason
    assert reply.tick >= ticks[-1], (reply.tick, ticks)
    # Taken on tick k: in force from k + 1.
    after = recorded.get(reply.tick + 1)
    if after is not None:
        assert after["formation"] == TARGET, after

    # 5. nothing of the run is left.
    assert shm_leftovers(run_id) == [], shm_leftovers(run_id)
    assert not root.exists(), sorted(p.name for p in root.rglob("*"))


def _pid_of_agent(run_id: str, index: int) -> int | None:
    """The pid of agent `index` of run `run_id`, from the processes' command lines."""
    for p in Path("/proc").iterdir():
        try:
            cmd = (p / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        words = [w.decode(errors="replace") for w in cmd]
        if run_id in words and any(w.endswith("hmas-agent") for w in words) and words[words.index("--index") + 1 :][:1] == [str(index)]:
            return int(p.name)
    return None


def test_a_restarted_agent_is_an_event_the_official_reader_decodes(tmp_path: Path) -> None:
    """SIGKILL of an agent in real time under --on-fault restart: the run goes on with a new
    agent process, and the recording holds the restart as an event (cause fault, outcome noted)
    that the official reader and its protobuf decoder read like any other."""
    out = tmp_path / "restart.mcap"
    run = Launched("run", SCENARIO, "--mode", "realtime", "--speed", "4", "--out", out, "--on-fault", "restart")
    try:
        run_id = run.run_id(START_TIMEOUT)
        deadline = time.monotonic() + START_TIMEOUT
        while not (out.exists() and out.stat().st_size > 100_000):
            assert time.monotonic() < deadline, run.output()
            time.sleep(0.02)
        victim = _pid_of_agent(run_id, 1)
        assert victim is not None, run.output()
        os.kill(victim, signal.SIGKILL)
        assert run.wait(START_TIMEOUT) == 0, run.output()
    finally:
        run.stop()
    assert "started it again as pid" in run.output(), run.output()
    check_recording(out, SCENARIO, expect_complete=True)
    faults = [e for e in topic(out, "/hmas/events") if e["cause"] == "fault"]
    assert [(e["event"], e["outcome"], e["to"]) for e in faults] == [("restart", "noted", "")], faults
    assert faults[0]["reason"].startswith(f"agent-1 (pid {victim}) was killed by SIGKILL"), faults
