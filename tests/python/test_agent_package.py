"""hmas_agent without a run: finding a run and its errors, the claim, the beats, what a law
may answer, and the numpy law against the document's formulas.

Each check builds what it needs in a temporary base directory (an `info`, a model.json, a
datagram socket standing in for the supervisor), so these run in well under a second; the
package against real `hmas run` processes is test_external_agent.py.
"""

from __future__ import annotations

import json
import math
import os
import socket
import subprocess
import threading
import time
import sys
from pathlib import Path

import numpy as np
import pytest

import hmas_agent
from hmas_agent import Agent, Control, frames
from hmas_agent.agent import Outcome
from hmas_agent.beats import Beater
from hmas_agent.claim import claim, declaration
from hmas_agent.errors import (
    AlreadyClaimed,
    BadControl,
    NotExternal,
    ProtocolMismatch,
    RunNotFound,
    RunTimeout,
    UnsupportedLink,
)
from hmas_agent.laws import PaperLaw, phi
from hmas_agent.obstacles import Body
from hmas_agent.model import Model, Obstacle
from hmas_agent.run import ABSENT, find_run

SHA = "ab" * 32
S2 = math.sqrt(2) / 2


def model_json(**changes) -> dict:
    """A model.json of four agents in 2D: the square of paper-fig3, two couplings, two point
    obstacles (one moving along waypoints)."""
    m = {
        "protocol": 1,
        "name": "unit",
        "scenario_sha256": SHA,
        "dim": 2,
        "dt": 0.001,
        "ticks": 100,
        "agents": 4,
        "x0": [[-1.2, -1.1, 0], [-2.0, 3.8, 0], [5.3, 2.0, 0], [4.2, 2.0, 0]],
        "c": [1.0, 0.5, 1.0, 2.0],
        "law": {"s_a": 8.1, "l_a": 0.31, "s_r": 0.69, "l_r": 0.3},
        "formations": [
            {"name": "line", "offsets": [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]], "group_of": [0, 0, 1, 1]},
            {"name": "square", "offsets": [[0, 0, 0], [S2, S2, 0], [2 * S2, 0, 0], [S2, -S2, 0]], "group_of": [0, 0, 0, 0]},
        ],
        "couplings": {
            "variant": "relative-position",
            "range": None,
            "matrices": [
                {"name": "J1", "rows": [[-0.6, 0.3, 0, 0.3], [0.3, -0.6, 0.3, 0], [0, 0.3, -0.6, 0.3], [0.3, 0, 0.3, -0.6]]},
                {"name": "J2", "rows": [[-0.9, 0.3, 0.3, 0.3], [0.3, -0.9, 0.3, 0.3], [0.3, 0.3, -0.9, 0.3], [0.3, 0.3, 0.3, -0.9]]},
            ],
        },
        "avoidance": {"enabled": True, "rho": 0.5, "delta": 3.0},
        "obstacles": [
            {"name": "o1", "shape": {"point": [2.5, 5.0, 0]}, "motion": "static"},
            {"name": "o2", "shape": {"point": [-0.82, 3.9, 0]}, "motion": {"waypoints": {"points": [[0, 0, 0], [1, 0, 0], [1, 1, 0]], "speed": 0.5}}},
        ],
    }
    m.update(changes)
    return m


def make_run(base: Path, run: str = "123-00c0ffee", *, info: dict | None = None, model: dict | None = None) -> Path:
    root = base / run
    root.mkdir(parents=True)
    (root / "model.json").write_text(json.dumps(model or model_json()))
    keys = {"protocol": "1", "agents": "4", "mode": "lockstep", "link": "iceoryx2", "external": "1", "scenario-sha256": SHA, "ticks": "100", "other": "x"}
    keys.update(info or {})
    (root / "info").write_text("".join(f"{k}={v}\n" for k, v in keys.items() if v is not None))
    return root


# ---- finding a run --------------------------------------------------------------------------


def test_no_such_run_names_the_directory_and_the_runs_there(tmp_path: Path) -> None:
    make_run(tmp_path, "1-0000000a")
    make_run(tmp_path, "2-0000000b")
    with pytest.raises(RunNotFound) as e:
        Agent("3-0000000c", 2, base=tmp_path, timeout=0.05)
    text = str(e.value)
    assert str(tmp_path / "3-0000000c") in text and "1-0000000a, 2-0000000b" in text, text
    with pytest.raises(RunNotFound) as e:
        Agent("3-0000000c", 2, base=tmp_path / "empty", timeout=0)
    assert "there is no run under" in str(e.value), e.value


def test_a_run_that_appears_soon_is_found(tmp_path: Path) -> None:
    # hmas run makes the directory just before it prints the id: a little later is found.
    maker = threading.Timer(0.3, make_run, args=(tmp_path, "late-1"))
    maker.start()
    try:
        info = find_run("late-1", tmp_path, timeout=20)
    finally:
        maker.join()
    assert info.agents == 4 and info.external == (1,) and info.ticks == 100 and info.keys["other"] == "x"


def test_a_run_that_is_not_there_is_said_soon_whatever_the_timeout(tmp_path: Path) -> None:
    start = time.monotonic()
    with pytest.raises(RunNotFound) as e:
        find_run("4-0000000d", tmp_path, timeout=30)
    assert time.monotonic() - start < ABSENT + 1, e.value
    assert f"waited {ABSENT:g} s" in str(e.value), e.value


def test_a_run_without_its_files_is_a_timeout(tmp_path: Path) -> None:
    (tmp_path / "9-00000009").mkdir()
    with pytest.raises(RunTimeout) as e:
        find_run("9-00000009", tmp_path, timeout=0.05)
    assert "info and model.json missing" in str(e.value), e.value


def test_another_protocol_version_names_both(tmp_path: Path) -> None:
    make_run(tmp_path, info={"protocol": "2"})
    with pytest.raises(ProtocolMismatch) as e:
        Agent("123-00c0ffee", 2, base=tmp_path, timeout=0)
    assert "protocol version 2" in str(e.value) and "protocol version 1" in str(e.value), e.value
    make_run(tmp_path, "old-1", info={"protocol": None})
    with pytest.raises(ProtocolMismatch, match="speaks no protocol version"):
        Agent("old-1", 2, base=tmp_path, timeout=0)


def test_a_run_over_another_link_or_without_this_agent_is_refused(tmp_path: Path) -> None:
    make_run(tmp_path, "uds-1", info={"link": "uds"})
    with pytest.raises(UnsupportedLink, match="'uds'"):
        Agent("uds-1", 2, base=tmp_path, timeout=0)
    make_run(tmp_path)
    with pytest.raises(NotExternal) as e:
        Agent("123-00c0ffee", 3, base=tmp_path, timeout=0)
    assert "agent 3 of run 123-00c0ffee is not external" in str(e.value) and "waits for agent 2" in str(e.value)
    assert "--external agent:3" in str(e.value)
    with pytest.raises(NotExternal, match="has 4 agents"):
        Agent("123-00c0ffee", 5, base=tmp_path, timeout=0)
    with pytest.raises(ValueError, match="from 1"):
        Agent("123-00c0ffee", 0, base=tmp_path, timeout=0)


def test_the_model_is_typed_with_numpy_arrays(tmp_path: Path) -> None:
    make_run(tmp_path)
    a = Agent("123-00c0ffee", 2, base=tmp_path, timeout=0)
    m = a.model
    assert (a.agent, a.index, a.process_name) == (2, 1, "agent-1")
    assert m.x0.shape == (4, 3) and m.x0.dtype == np.float64
    assert m.formations[1].name == "square" and m.formations[1].offsets[1, 0] == S2
    assert m.formations[0].group_of.tolist() == [0, 0, 1, 1]
    assert m.couplings.matrices[1].rows.shape == (4, 4) and m.coupling("J2") == 1 and m.formation("square") == 1
    assert m.obstacles[1].kind == "point" and m.avoidance.delta == 3.0 and m.couplings.range is None
    assert a.language == f"python {sys.version.split()[0]}" and a.version == hmas_agent.__version__
    a.close()


# ---- the claim ------------------------------------------------------------------------------


def test_the_second_claim_names_the_claimant(tmp_path: Path) -> None:
    root = make_run(tmp_path)
    first = declaration("123-00c0ffee", 1, name="first.py", version="2.0", language="python 3.11.7", scenario_sha256=SHA, pid=4242)
    path = claim(root, "123-00c0ffee", 1, first)
    assert json.loads(path.read_text()) == first
    assert oct(os.stat(root / "declared").st_mode & 0o777) == "0o700"
    assert oct(os.stat(path).st_mode & 0o777) == "0o600"
    second = declaration("123-00c0ffee", 1, name="second.py", version="1", language="python", scenario_sha256=SHA)
    with pytest.raises(AlreadyClaimed) as e:
        claim(root, "123-00c0ffee", 1, second)
    assert str(e.value) == "agent 2 of run 123-00c0ffee is claimed already by pid 4242 (first.py 2.0, python 3.11.7)"
    assert sorted(p.name for p in (root / "declared").iterdir()) == ["agent-1.json"]


def test_declaration_texts_are_checked() -> None:
    for bad in ("", "a\x1b[2J", "x" * 65):
        with pytest.raises(ValueError, match="printable"):
            declaration("r", 0, name=bad, version="1", language="python", scenario_sha256=SHA)


# ---- beats ----------------------------------------------------------------------------------


def test_beats_reach_the_socket_as_the_document_lays_them_out(tmp_path: Path) -> None:
    sup = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sup.bind(str(tmp_path / "supervisor.sock"))
    sup.settimeout(2)
    b = Beater(tmp_path, "agent-1")
    b.tick = 7
    b.beat(frames.PHASE_WAITING, force=True)
    b.beat(frames.PHASE_WAITING)  # not due yet
    b.done()
    got = [frames.decode_beat(sup.recv(256)) for _ in range(2)]
    assert got == [(7, 1, 0, os.getpid(), "agent-1"), (7, 2, 0, os.getpid(), "agent-1")]
    # A full queue is no error and is tried again soon; no supervisor is no error either.
    for _ in range(200):
        b.beat(frames.PHASE_COMPUTING, force=True)
    assert b.full > 0
    sup.close()
    os.unlink(tmp_path / "supervisor.sock")
    b.beat(frames.PHASE_COMPUTING, force=True)
    b.close()


# ---- what a law answers ---------------------------------------------------------------------


def test_a_law_may_answer_u_a_control_or_a_tuple(tmp_path: Path) -> None:
    make_run(tmp_path)
    a = Agent("123-00c0ffee", 2, base=tmp_path, timeout=0)
    assert a._control_of([1.0, 2.0]) == Control((0.0, 0.0, 0.0), (1.0, 2.0, 0.0), (0.0, 0.0, 0.0), math.inf)
    assert a._control_of(np.array([1.0, 2.0, 0.0])).u == (1.0, 2.0, 0.0)
    c = a._control_of(Control(coupling=[1, 0], u=np.zeros(3), w=(0, 3), phi_min=2.5))
    assert c == Control((1.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 3.0, 0.0), 2.5)
    assert a._control_of(([1, 0], [0, 1], [0, 0], 1.0)).coupling == (1.0, 0.0, 0.0)
    with pytest.raises(BadControl, match="4 components"):
        a._control_of([1.0, 2.0, 3.0, 4.0])
    with pytest.raises(BadControl, match="third component"):
        a._control_of([1.0, 2.0, 3.0])
    with pytest.raises(BadControl, match="tick 5 has a u that is not finite"):
        a._check(a._control_of([math.nan, 0.0]), 5)
    with pytest.raises(BadControl, match="phi_min NaN"):
        a._check(Control(phi_min=math.nan), 5)
    assert Outcome("horizon", 100, 101).completed and not Outcome("cut-off", 3, 4).completed
    a.close()


# ---- the law --------------------------------------------------------------------------------


def reference(m: Model, i: int, x: np.ndarray, t: float, f: int, k: int) -> Control:
    """The document's formulas, pair by pair in plain floats."""
    law = m.law
    q, J = m.formations[f], m.couplings.matrices[k].rows
    la2, lr2 = law.l_a**2, law.l_r**2
    u, c, phis = np.zeros(3), np.zeros(3), []
    for j in range(m.agents):
        if j == i or q.group_of[j] != q.group_of[i]:
            continue
        if m.couplings.range is not None and np.sum((x[j] - x[i]) ** 2) > m.couplings.range**2:
            continue
        e = (x[j] - q.offsets[j]) - (x[i] - q.offsets[i])
        s = float(e @ e)
        ph = 2 * (law.s_a / la2 * math.exp(-s / la2) - law.s_r / lr2 * math.exp(-s / lr2) + law.s_r * (1 / lr2 + 1 / la2) * math.exp(-(1 / lr2 + 1 / la2) * s))
        phis.append(ph)
        u += ph * e
        c += J[i, j] * ((x[j] - x[i]) if m.couplings.variant == "relative-position" else e)
    w = np.zeros(3)
    if m.avoidance.enabled:
        for o in m.obstacles:
            s_l = np.asarray(o.shape["point"]) + np.asarray(Body(o).offset(t))
            d = x[i] - s_l
            r = math.sqrt(d @ d)
            if r < m.avoidance.delta:
                w += d / r**3
        w *= m.avoidance.rho
    return Control(c, u, w, min(phis, default=math.inf))


@pytest.mark.parametrize("variant,rng", [("relative-position", None), ("formation-error", None), ("relative-position", 4.0)])
def test_the_numpy_law_is_the_documents(variant: str, rng) -> None:
    m = Model.from_json(model_json(couplings={**model_json()["couplings"], "variant": variant, "range": rng}))
    rs = np.random.default_rng(7)
    for trial in range(200):
        x = m.x0 + rs.normal(scale=2.0 if trial % 2 else 0.2, size=(4, 3))
        x[:, 2] = 0.0
        t, f, k = float(rs.uniform(0, 8)), trial % 2, (trial // 2) % 2
        for i in range(4):
            got = PaperLaw(m, i).control(x, t, f, k)
            want = reference(m, i, x, t, f, k)
            for name in ("coupling", "u", "w"):
                g, w_ = np.asarray(getattr(got, name)), np.asarray(getattr(want, name))
                assert np.allclose(g, w_, rtol=1e-12, atol=1e-13), (trial, i, name, g, w_)
            assert got.phi_min == pytest.approx(want.phi_min, rel=1e-12, abs=1e-300) or got.phi_min == want.phi_min
            assert np.asarray(got.u)[2] == 0.0


def test_phi_at_zero_is_the_hand_value() -> None:
    m = Model.from_json(model_json())
    assert float(phi(0.0, m.law)) == pytest.approx(2 * (8.1 + 0.69) / 0.31**2, rel=1e-14)


def test_waypoints_are_followed_at_constant_speed_and_clamped() -> None:
    o = Body(Obstacle("o", {"point": [0, 0, 0]}, {"waypoints": {"points": [[0, 0, 0], [1, 0, 0], [1, 1, 0]], "speed": 0.5}}))
    assert o.offset(-1.0) == (0.0, 0.0, 0.0)
    assert o.offset(1.0) == (0.5, 0.0, 0.0)
    assert o.offset(3.0) == (1.0, 0.5, 0.0)
    assert o.offset(99.0) == (1.0, 1.0, 0.0)
    v = Body(Obstacle("v", {"point": [1, 2, 0]}, {"velocity": [0.5, -1.0, 0.0]}))
    assert v.offset(2.0) == (1.0, -2.0, 0.0)
    assert v.field((1.0, 2.0, 0.0), 0.0) == (0.0, 0.0, 0.0)  # on the point: 0, never NaN


def test_an_unknown_shape_is_refused_by_name() -> None:
    m = Model.from_json(model_json(obstacles=[{"name": "blob", "shape": {"sphere": [0, 0, 0]}, "motion": "static"}]))
    with pytest.raises(NotImplementedError, match="obstacle 'blob': unknown shape"):
        PaperLaw(m, 0)
    # Avoidance off: the obstacles do not matter.
    m = Model.from_json(model_json(avoidance={"enabled": False, "rho": 0.5, "delta": 3.0}, obstacles=m.raw["obstacles"]))
    assert PaperLaw(m, 0).control(m.x0, 0.0, 0, 0).w == (0.0, 0.0, 0.0)


def test_the_command_line_explains_itself() -> None:
    out = subprocess.run([sys.executable, "-m", "hmas_agent", "--help"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 0 and "--external agent:I" in out.stdout and "--law" in out.stdout, out
    examples = Path(__file__).resolve().parents[2] / "python" / "examples"
    for name in ("paper_law.py", "saturated.py"):
        out = subprocess.run([sys.executable, str(examples / name), "--help"], capture_output=True, text=True, timeout=30)
        assert out.returncode == 0 and "--run" in out.stdout and "--agent" in out.stdout, out
    out = subprocess.run([sys.executable, "-m", "hmas_agent", "--run", "0-00000000", "--agent", "2", "--base", "/nonexistent-hmas", "--timeout", "0"], capture_output=True, text=True, timeout=30)
    assert out.returncode == 1 and "no such run: /nonexistent-hmas/0-00000000 does not exist" in out.stderr, out


# ---- the law against what hmas sim records ----------------------------------------------------
#
# A state of /hmas/state holds each agent's position and the three terms of its control for
# that tick, so the numpy law can be held to hmas's own on every recorded state of a run
# (`hmas sim`, no run processes needed). The models are written out by hand from the scenario
# files: explicit offsets, and the bodies as the loader validates them (the polygons are
# counter-clockwise as given, a box's corners and faces as `Shape::cuboid` makes them).

S2F = 0.7071067811865476
J4 = [[-0.9, 0.3, 0.3, 0.3], [0.3, -0.9, 0.3, 0.3], [0.3, 0.3, -0.9, 0.3], [0.3, 0.3, 0.3, -0.9]]
RECTANGLE = [[-1.0, 9.8, 0.0], [0.0, 9.8, 0.0], [0.0, 10.4, 0.0], [-1.0, 10.4, 0.0]]
BOX_FACES = [[0, 2, 3, 1], [4, 5, 7, 6], [0, 1, 5, 4], [2, 6, 7, 3], [0, 4, 6, 2], [1, 3, 7, 5]]


def recorded_states(scenario: Path, tmp: Path, every: int) -> list[dict]:
    from check_recording import to_dict
    from conftest import BIN
    from mcap.reader import make_reader
    from mcap_protobuf.decoder import DecoderFactory

    out = tmp / (scenario.stem + ".mcap")
    proc = subprocess.run([str(BIN), "sim", str(scenario), "--out", str(out), "--record-every", str(every)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    with open(out, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        return [to_dict(v) for *_, v in reader.iter_decoded_messages(topics=["/hmas/state"])]


def edited(src: Path, tmp: Path, replacements: list[tuple[str, str]]) -> Path:
    text = src.read_text(encoding="utf-8")
    for a, b in replacements:
        assert a in text, a
        text = text.replace(a, b)
    path = tmp / src.name
    path.write_text(text, encoding="utf-8")
    return path


def test_the_law_is_hmas_own_on_every_recorded_state_of_paper_fig8(tmp_path: Path) -> None:
    """Two formations (an event switches them twice), the complete coupling, two polygons."""
    scenarios = Path(__file__).resolve().parents[2] / "scenarios"
    walls = [[[-3.0, 6.0, 0], [-0.4, 6.0, 0], [-0.4, 10.0, 0], [-3.0, 10.0, 0]], [[0.4, 6.0, 0], [3.0, 6.0, 0], [3.0, 10.0, 0], [0.4, 10.0, 0]]]
    m = Model.from_json(
        model_json(
            name="paper-fig8",
            law={"s_a": 8.1, "l_a": 1.0, "s_r": 0.69, "l_r": 0.3},
            formations=[
                {"name": "line", "offsets": [[0.0, -0.3, 0], [0.0, 0.9, 0], [0.0, 0.3, 0], [0.0, -0.9, 0]], "group_of": [0] * 4},
                {"name": "square", "offsets": [[-S2F, 0.0, 0], [0.0, S2F, 0], [S2F, 0.0, 0], [0.0, -S2F, 0]], "group_of": [0] * 4},
            ],
            couplings={"variant": "relative-position", "range": None, "matrices": [{"name": "J2", "rows": J4}]},
            avoidance={"enabled": True, "rho": 0.2, "delta": 0.5},
            obstacles=[{"name": n, "shape": {"polygon": w}, "motion": "static"} for n, w in zip(("left-wall", "right-wall"), walls)],
        )
    )
    laws = [PaperLaw(m, i) for i in range(4)]
    seen, worst = set(), 0.0
    for s in recorded_states(scenarios / "paper-fig8.toml", tmp_path, 20):
        x = np.array([list(a["x"]) + [0.0] for a in s["agents"]])
        f = m.formation(s["formation"])
        seen.add(f)
        for i, a in enumerate(s["agents"]):
            c = laws[i].control(x, s["t"], f, m.coupling(s["coupling"]))
            # The coupling and obstacle terms are the same bits; u and phi_min differ at most
            # by what numpy's exp differs from the C library's.
            assert list(c.coupling[:2]) == list(a["coupling"]) and list(c.w[:2]) == list(a["w"]), (s["tick"], i)
            for g, w in zip(list(c.u[:2]) + [c.phi_min], list(a["u"]) + [a["phi_min"]]):
                worst = max(worst, abs(g - w) / max(1.0, abs(w)))
    assert seen == {0, 1} and worst < 1e-14, (seen, worst)


def test_the_obstacle_kernels_are_hmas_own_for_moving_polygons_points_and_boxes(tmp_path: Path) -> None:
    """w of every recorded state, bit for bit: paper-fig6's rectangle on waypoints with a
    drifting point beside it, and octahedron-box's box moving (3D)."""
    from hmas_agent.obstacles import avoidance

    scenarios = Path(__file__).resolve().parents[2] / "scenarios"
    fig6 = edited(
        scenarios / "paper-fig6.toml",
        tmp_path,
        [("vertices = [[-1.0, 9.8], [0.0, 9.8], [0.0, 10.4], [-1.0, 10.4]]", "vertices = [[-1.0, 9.8], [0.0, 9.8], [0.0, 10.4], [-1.0, 10.4]]\nwaypoints = [[0.0, 0.0], [0.5, 0.0], [0.5, 0.5]]\nspeed = 0.1\n\n[[obstacles]]\nname = \"drifter\"\nkind = \"point\"\nposition = [1.5, 6.0]\nvelocity = [-0.05, 0.1]")],
    )
    box = edited(scenarios / "octahedron-box.toml", tmp_path, [("max = [6.0, 1.0, -0.35]", "max = [6.0, 1.0, -0.35]\nvelocity = [-0.05, 0.0, 0.02]")])
    lo, hi = [4.0, -1.0, -3.0], [6.0, 1.0, -0.35]
    corners = [[hi[k] if (i >> k) & 1 else lo[k] for k in range(3)] for i in range(8)]
    cases = [
        (fig6, [Obstacle("rectangle", {"polygon": RECTANGLE}, {"waypoints": {"points": [[0, 0, 0], [0.5, 0, 0], [0.5, 0.5, 0]], "speed": 0.1}}), Obstacle("drifter", {"point": [1.5, 6.0, 0]}, {"velocity": [-0.05, 0.1, 0]})], 0.5, 3.0, 10),
        (box, [Obstacle("box", {"polyhedron": {"vertices": corners, "faces": BOX_FACES}}, {"velocity": [-0.05, 0.0, 0.02]})], 0.5, 1.0, 5),
    ]
    for scenario, obstacles, rho, delta, every in cases:
        bodies = [Body(o) for o in obstacles]
        near = 0
        for s in recorded_states(scenario, tmp_path, every):
            for a in s["agents"]:
                x = (list(a["x"]) + [0.0])[:3]
                want = (list(a["w"]) + [0.0])[:3]
                assert list(avoidance(bodies, x, s["t"], rho, delta)) == want, (scenario.name, s["tick"], a["id"])
                near += any(want)
        assert near > 300, (scenario.name, near)  # the fields were on, often
