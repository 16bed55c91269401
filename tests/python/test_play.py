"""A played recording, attached from Python as a live run.

`hmas replay play` publishes a recording under a run of its own; hmas_client.py opens that
run's `state` and `trigger` services exactly as it opens a `hmas run` (the run's info file
says lockstep, so the client subscribes without safe overflow). The states it reads must be
the recording's, bit for bit, and an event request must come back refused with the reason
(the events of a replay come from its recording). Then Ctrl-C ends the play: exit 130,
nothing left of the run.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from hmas_client import DEFAULT_BASE, RunClient, shm_leftovers  # noqa: E402
from test_live_run import BIN, IO_TIMEOUT, SCENARIO, START_TIMEOUT, Launched, topic  # noqa: E402

SAMPLES = 5


def test_python_client_sees_a_played_recording_as_a_run(tmp_path: Path) -> None:
    original = tmp_path / "original.mcap"
    subprocess.run([str(BIN), "sim", str(SCENARIO), "--out", str(original)], check=True, capture_output=True)
    # 800 ticks of 0.01 s at real time: 8 s, far longer than the client needs.
    play = Launched("replay", "play", original, "--rate", "1")
    try:
        run_id = play.run_id(START_TIMEOUT)
        root = DEFAULT_BASE / run_id
        with RunClient(run_id, timeout=START_TIMEOUT) as client:
            assert client.agents == 4 and not client.safe_overflow
            states = [client.receive_state(timeout=IO_TIMEOUT) for _ in range(SAMPLES)]
            reply = client.trigger("transform1", timeout=IO_TIMEOUT)
        assert reply.outcome_name == "refused", reply
        assert reply.reason == f"this run replays {original}: its events come from the recording", reply
        play.proc.send_signal(2)
        code = play.wait(IO_TIMEOUT)
        assert code == 130, f"hmas replay play exited {code}\n{play.output()}"
    finally:
        play.stop()

    recorded = {s["tick"]: s for s in topic(original, "/hmas/state")}
    ticks = [s.tick for s in states]
    assert ticks == sorted(set(ticks)), ticks
    for s in states:
        rec = recorded[s.tick]
        assert rec["t"] == s.t
        want = [tuple(a["x"]) for a in rec["agents"]]
        assert [p[: len(w)] for p, w in zip(s.positions, want)] == want, s.tick
    assert shm_leftovers(run_id) == [], shm_leftovers(run_id)
    assert not root.exists(), sorted(p.name for p in root.rglob("*"))
