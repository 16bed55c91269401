"""hmas_agent against real `hmas run --external agent:2` processes.

Each test starts `hmas run SCENARIO --external agent:2` (the binary scripts/test builds, or
$HMAS_BIN), reads the run id from its first line of stdout, and starts a Python process of
its own in agent 2's place: the package's examples, `python -m hmas_agent`, or
misbehaving_agent.py (one fault each). Then it holds the run's end, its messages and, where
there is one, its recording to docs/protocol.md:

* the paper's law in numpy, in lockstep, records what `hmas sim` records: positions within
  1e-9 at every tick, the same events;
* in real time at 100 Hz the Python agent misses no deadline;
* a law of one's own (saturated.py) completes, records something else than `hmas sim`, and
  `hmas replay verify` accepts the recording;
* every fault of an external agent (a control the plant refuses, a declaration hmas refuses,
  a second claim, death, a hang) ends as the document's "Faults" table says, named.
"""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import time
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
from check_recording import REPO  # noqa: E402
from processes import Proc, topic  # noqa: E402

_TARGET = Path(os.environ.get("CARGO_TARGET_DIR", "target"))
BIN = Path(os.environ.get("HMAS_BIN") or (REPO / _TARGET / "debug" / "hmas"))
FIG3 = REPO / "scenarios" / "paper-fig3.toml"
EXAMPLES = REPO / "python" / "examples"
HELPER = HERE / "misbehaving_agent.py"
BASE = Path("/tmp/hmas")
# Generous bounds for a loaded 2-core machine: no assertion is on them.
START = 60.0
RUN_ID = re.compile(r"^\d+-[0-9a-f]+$")


def needs_external() -> None:
    if not BIN.is_file():
        pytest.fail(f"{BIN} is missing: build it first (cargo build --workspace --bins)")
    help_text = subprocess.run([str(BIN), "run", "--help"], capture_output=True, text=True, timeout=30).stdout
    if "--external" not in help_text:
        pytest.fail(f"{BIN} run has no --external: the binary predates the agent protocol")


class External:
    """`hmas run SCENARIO --external agent:2 ARGS…` and the agent processes started for it."""

    def __init__(self, scenario: Path, *args) -> None:
        needs_external()
        self.run = Proc([BIN, "run", scenario, "--external", "agent:2", *args], "hmas run")
        self.agents: list[Proc] = []
        self.id = self.run.line(self.run.stdout, RUN_ID, START)[0]

    def agent(self, *args) -> Proc:
        """A Python process in agent 2's place: `python ARGS… --run ID --agent 2`."""
        p = Proc([sys.executable, *args, "--run", self.id, "--agent", "2"], f"agent {args[0]}")
        self.agents.append(p)
        return p

    def output(self) -> str:
        return "\n".join([self.run.output(), *(a.output() for a in self.agents)])

    def __enter__(self) -> "External":
        return self

    def __exit__(self, *exc) -> None:
        for p in [*self.agents, self.run]:
            if p.proc.poll() is None and p is not self.run:
                p.proc.kill()
                p.proc.wait()
        self.run.stop()


def short(tmp: Path, duration: float, *, dt: float | None = None, name: str = "short-fig3.toml") -> Path:
    """paper-fig3 with another duration (and dt), in `tmp`."""
    text = FIG3.read_text(encoding="utf-8")
    text, n = re.subn(r"(?m)^duration\s*=.*$", f"duration = {duration}", text, count=1)
    assert n == 1
    if dt is not None:
        text, n = re.subn(r"(?m)^dt\s*=.*$", f"dt = {dt}", text, count=1)
        assert n == 1
    path = tmp / name
    path.write_text(text, encoding="utf-8")
    return path


def positions(path: Path) -> dict[int, list[list[float]]]:
    """tick -> the agents' positions, from /hmas/state."""
    return {s["tick"]: [list(a["x"]) for a in s["agents"]] for s in topic(path, "/hmas/state")}


def assert_clean(run_id: str, output: str = "") -> None:
    """Nothing of the run is left: its directory (which the agent's iceoryx2 node lives
    under) and its shared memory."""
    root = BASE / run_id
    deadline = time.monotonic() + 10
    while root.exists() and time.monotonic() < deadline:
        time.sleep(0.05)
    assert not root.exists(), f"{sorted(str(p.relative_to(root)) for p in root.rglob('*'))}\n{output}"
    shm = sorted(p.name for p in Path("/dev/shm").iterdir() if p.name.startswith(f"hmas_{run_id}_"))
    assert shm == [], shm


def sim(scenario: Path, out: Path) -> Path:
    proc = subprocess.run([str(BIN), "sim", str(scenario), "--out", str(out)], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    return out


def largest_difference(a: dict, b: dict) -> tuple[float, int]:
    assert sorted(a) == sorted(b), f"ticks differ: {len(a)} against {len(b)}"
    worst, at = 0.0, -1
    for k in a:
        for pa, pb in zip(a[k], b[k], strict=True):
            for u, v in zip(pa, pb, strict=True):
                if abs(u - v) > worst:
                    worst, at = abs(u - v), k
    return worst, at


# ---- the law, in lockstep and in real time ------------------------------------------------


def test_the_numpy_paper_law_in_lockstep_records_what_hmas_sim_records(tmp_path: Path) -> None:
    out = tmp_path / "run.mcap"
    with External(FIG3, "--out", out) as run:
        agent = run.agent(EXAMPLES / "paper_law.py")
        assert run.run.wait(240) == 0, run.output()
        assert agent.wait(30) == 0, run.output()
    assert "horizon after 30001 states" in agent.err(), agent.err()
    reference = sim(FIG3, tmp_path / "sim.mcap")
    got, want = positions(out), positions(reference)
    assert len(got) == 30001
    worst, at = largest_difference(got, want)
    assert worst <= 1e-9, f"positions differ by {worst:e} at tick {at}"
    assert topic(out, "/hmas/events") == topic(reference, "/hmas/events")
    assert_clean(run.id, run.output())


def test_in_real_time_at_100_hz_the_python_agent_misses_no_tick(tmp_path: Path) -> None:
    # paper-fig3's law is stable only below dt = 2.7 ms (hmas check), so 100 Hz is dt = 2 ms at
    # --speed 0.2: a state every 10 ms of wall-clock time, 300 of them, a deadline of 5 ms.
    scenario = short(tmp_path, 0.6, dt=0.002)
    # --wait block: at 100 Hz no process needs to spin, and on two CPUs a spinning one takes
    # the CPU the Python agent would answer on.
    with External(scenario, "--mode", "realtime", "--speed", "0.2", "--wait", "block", "--stats") as run:
        agent = run.agent("-m", "hmas_agent")
        code = run.run.wait(120)
        assert code == 0, run.output()
        assert agent.wait(30) == 0, run.output()
    stats = json.loads(run.run.stdout[1])
    assert stats["ticks"] > 0, stats
    # The Python agent's own controls, each in by its deadline. The run's other misses, if
    # any, are hmas's own agents' (this is a debug build on a shared machine: `hmas bench
    # --mode realtime --external python` measures the release build, BENCHMARKS.md).
    outside = stats["outside"]
    assert outside["agents"] == [2], stats
    assert outside["missed"] == 0, stats


# ---- a law of one's own -------------------------------------------------------------------


def test_a_saturated_law_completes_differs_from_sim_and_verifies(tmp_path: Path) -> None:
    scenario = short(tmp_path, 5.0)
    out = tmp_path / "saturated.mcap"
    with External(scenario, "--out", out) as run:
        agent = run.agent(EXAMPLES / "saturated.py")
        assert run.run.wait(120) == 0, run.output()
        assert agent.wait(30) == 0, run.output()
    assert re.search(r"horizon after 5001 states, [1-9]\d* of them saturated", agent.err()), agent.err()
    worst, at = largest_difference(positions(out), positions(sim(scenario, tmp_path / "sim.mcap")))
    assert worst > 1e-3, f"the saturated run records what hmas sim does (largest difference {worst:e})"
    verify = subprocess.run([str(BIN), "replay", "verify", str(out)], cwd=REPO, capture_output=True, text=True, timeout=120)
    assert verify.returncode == 0, verify.stdout + verify.stderr
    assert_clean(run.id, run.output())


def test_replay_rerun_execs_the_python_agent_and_names_where_it_parts_from_hmas_agent(tmp_path: Path) -> None:
    """`hmas replay rerun --role agent:2 --exec CMD` against a recording of `hmas sim`: the
    numpy law's controls, compared bit for bit with hmas-agent's, part at the last bits of a
    float (numpy sums in another order), and the rerun says where; or they never part."""
    needs_external()
    rec = sim(short(tmp_path, 2.0), tmp_path / "sim.mcap")
    command = f"{sys.executable} -m hmas_agent"
    proc = subprocess.run([str(BIN), "replay", "rerun", str(rec), "--role", "agent:2", "--exec", command], cwd=REPO, capture_output=True, text=True, timeout=300)
    said = proc.stdout + proc.stderr
    if proc.returncode == 0:
        assert "agent 2: identical over 2000 ticks" in proc.stdout, said
        return
    assert proc.returncode == 1, said
    m = re.search(r"agent 2 diverges at tick (\d+): (\w+(?:\[\d\])?) recorded (\S+), rerun (\S+)", proc.stdout)
    assert m, said
    recorded, rerun = float(m[3].rstrip(",")), float(m[4])
    assert recorded != rerun and abs(recorded - rerun) <= 1e-12 * max(abs(recorded), 1e-300), said
    assert "panicked" not in said


# ---- faults --------------------------------------------------------------------------------

AT = 50


@pytest.mark.parametrize(
    "fault,says",
    [
        ("nan", [r"agent 2\b", rf"tick {AT}\b", r"not finite"]),
        ("tick", [r"agent 2\b", rf"tick {AT + 1}\b", rf"tick {AT}\b"]),
        ("index", [r"agent 2\b", r"agent 3\b", rf"tick {AT}\b"]),
    ],
)
def test_a_control_the_plant_refuses_stops_the_run_naming_agent_and_tick(tmp_path: Path, fault: str, says: list[str]) -> None:
    out = tmp_path / "stopped.mcap"
    with External(short(tmp_path, 0.5), "--out", out) as run:
        agent = run.agent(HELPER, "--fault", fault, "--at", str(AT))
        code = run.run.wait(90)
        agent.wait(30)
    assert code == 1, f"hmas run exited {code}\n{run.output()}"
    for pattern in says:
        assert re.search(pattern, run.run.err()), f"{pattern!r} not in hmas run's stderr\n{run.output()}"
    assert_received(out, AT, run.output())


def assert_received(out: Path, at: int, output: str) -> None:
    """The recording of a run stopped at tick `at` holds every tick before it, gap-free (a
    tick is recorded with its controls, and tick `at`'s were not all taken), and the stop as a
    fault event naming agent 2; no process of the run panicked."""
    ticks = sorted(positions(out))
    assert ticks == list(range(len(ticks))) and ticks[-1] >= at - 1, f"ticks {ticks[:3]}…{ticks[-3:]}\n{output}"
    faults = [e for e in topic(out, "/hmas/events") if e["cause"] == "fault"]
    assert any("agent 2" in e["reason"] for e in faults), f"{faults}\n{output}"
    log = Path(f"{out}.log").read_text(encoding="utf-8")
    assert "panicked" not in output + log, output + log


def test_under_hold_a_refused_control_is_noted_and_the_run_goes_on(tmp_path: Path) -> None:
    # Real time, where the agent's previous control stands in for the one refused.
    out = tmp_path / "held.mcap"
    args = ("--out", out, "--mode", "realtime", "--speed", "0.5", "--on-fault", "hold")
    with External(short(tmp_path, 0.3), *args) as run:
        agent = run.agent(HELPER, "--fault", "nan", "--at", str(AT))
        code = run.run.wait(90)
        assert agent.wait(30) == 0, run.output()
    assert code == 0, f"hmas run exited {code}\n{run.output()}"
    held = [e for e in topic(out, "/hmas/events") if e["event"] == "hold"]
    assert len(held) == 1, f"{held}\n{run.output()}"
    assert re.search(rf"agent 2\b.*tick {AT}\b.*not finite", held[0]["reason"]), held
    assert sorted(positions(out)) == list(range(301)), run.output()
    assert "panicked" not in run.output()


@pytest.mark.parametrize(
    "fault,says",
    [
        ("hash", [r"agent 2\b", "0" * 64, r"[0-9a-f]{64}"]),
        ("protocol", [r"agent 2\b", r"version 2\b", r"version 1\b"]),
        ("run", [r"agent 2\b", r"1-deadbeef"]),
    ],
)
def test_a_declaration_hmas_refuses_stops_the_run_and_the_agent_is_told(tmp_path: Path, fault: str, says: list[str]) -> None:
    with External(short(tmp_path, 0.5)) as run:
        agent = run.agent(HELPER, "--fault", fault)
        code = run.run.wait(90)
        agent_code = agent.wait(30)
    assert code == 1, f"hmas run exited {code}\n{run.output()}"
    assert agent_code == 1, run.output()
    assert "refused the claim on agent 2: " in run.run.err(), run.output()
    for pattern in says:
        assert re.search(pattern, run.run.err()), f"{pattern!r} not in hmas run's stderr\n{run.output()}"
    # The agent reads why in refused/agent-1 — unless hmas run removed the run's directory, and
    # the file with it, before the agent looked (it looks every millisecond; the supervisor
    # stops the run and removes its directory right after writing the file): then it says
    # the run is gone.
    if f"run {run.id} refused agent 2: " in agent.err():
        for pattern in says:
            assert re.search(pattern, agent.err()), f"{pattern!r} not in the agent's stderr\n{run.output()}"
    else:
        assert f"run {run.id} ended before agent 2 had its first state" in agent.err(), run.output()
    assert_clean(run.id, run.output())


def test_a_second_claim_is_told_who_holds_the_agent_and_the_run_goes_on(tmp_path: Path) -> None:
    with External(short(tmp_path, 0.5)) as run:
        first = run.agent(HELPER, "--fault", "none")
        declared = BASE / run.id / "declared" / "agent-1.json"
        deadline = time.monotonic() + START
        while not declared.exists():
            assert time.monotonic() < deadline and first.proc.poll() is None, run.output()
            time.sleep(0.01)
        second = run.agent(EXAMPLES / "paper_law.py")
        assert second.wait(60) == 1, run.output()
        assert run.run.wait(90) == 0, run.output()
        assert first.wait(30) == 0, run.output()
    want = f"agent 2 of run {run.id} is claimed already by pid {first.proc.pid} (misbehaving_agent.py"
    assert want in second.err(), run.output()
    assert_clean(run.id, run.output())


@pytest.mark.parametrize("fault,status", [("die", 3), ("raise", 1)])
def test_an_agent_that_dies_stops_the_run_naming_it(tmp_path: Path, fault: str, status: int) -> None:
    """Killed without a word, or its law raised: either way it leaves before the horizon
    without saying it is done, and the run stops (it does not wait for it)."""
    out = tmp_path / "died.mcap"
    with External(short(tmp_path, 0.5), "--out", out) as run:
        agent = run.agent(HELPER, "--fault", fault, "--at", str(AT))
        assert agent.wait(60) == status, run.output()
        code = run.run.wait(60)
    assert code == 1, f"hmas run exited {code}\n{run.output()}"
    # The tick of its last beat (beats go at most every 10 ms).
    said = rf"agent-1 \(pid {agent.proc.pid}\) is gone after tick (\d+) without saying it was done \(agent 2, "
    m = re.search(said, run.run.err())
    assert m and int(m[1]) < AT, run.output()
    assert_received(out, AT, run.output())
    if fault == "raise":
        assert f"the law broke at tick {AT}" in agent.err(), run.output()
    assert_clean(run.id, run.output())


def test_an_agent_that_hangs_stops_the_run_naming_it(tmp_path: Path) -> None:
    out = tmp_path / "hung.mcap"
    with External(short(tmp_path, 0.5), "--out", out) as run:
        agent = run.agent(HELPER, "--fault", "hang", "--at", str(AT))
        code = run.run.wait(60)
        assert agent.proc.poll() is None, run.output()  # hmas never signals an external agent
    assert code == 1, f"hmas run exited {code}\n{run.output()}"
    said = rf"agent-1 \(pid {agent.proc.pid}; agent 2, yours\) stopped making progress after tick (\d+)"
    m = re.search(said, run.run.err())
    assert m and int(m[1]) < AT, run.output()
    assert_received(out, AT, run.output())
