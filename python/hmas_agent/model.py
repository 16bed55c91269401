"""model.json as Python objects (docs/protocol.md, "model.json: what a law needs").

It exists so that a law reads the scenario as the run's own processes hold it — every
expression evaluated, every name resolved to the index a state's `formation` and `coupling`
carry — through small typed objects with numpy arrays, instead of digging in nested JSON.
`Model.raw` keeps the JSON object itself.
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

__all__ = [
    "Model",
    "LawParams",
    "Formation",
    "CouplingMatrix",
    "Couplings",
    "Avoidance",
    "Obstacle",
    "load_model",
]


def _vectors(value: Any, rows: int | None = None) -> np.ndarray:
    """A (rows, 3) float64 array of JSON vectors."""
    a = np.asarray(value, dtype=np.float64).reshape(-1, 3)
    if rows is not None and a.shape[0] != rows:
        raise ValueError(f"{a.shape[0]} vectors, want {rows}")
    return a


@dataclass(frozen=True)
class LawParams:
    """The parameters of φ (4): strengths `s_a`, `s_r` and ranges `l_a`, `l_r`."""

    s_a: float
    l_a: float
    s_r: float
    l_r: float


@dataclass(frozen=True)
class Formation:
    """A formation Δ^q: `offsets[i]` is p_i (Δ_ij = p_j − p_i), shape (N, 3);
    `group_of[i]` is agent i's group (N integers)."""

    name: str
    offsets: np.ndarray
    group_of: np.ndarray


@dataclass(frozen=True)
class CouplingMatrix:
    """A coupling matrix J: `rows[i, j]` is J_ij, shape (N, N)."""

    name: str
    rows: np.ndarray


@dataclass(frozen=True)
class Couplings:
    """The coupling: `variant` is `relative-position` or `formation-error`, `range` the
    communication range R (None: unlimited), `matrices` in the order of
    `StateHeader.coupling`."""

    variant: str
    range: float | None
    matrices: tuple[CouplingMatrix, ...]


@dataclass(frozen=True)
class Avoidance:
    """Obstacle avoidance (33): on or off, its weight ρ (`rho`) and sensing distance δ
    (`delta`)."""

    enabled: bool
    rho: float
    delta: float


@dataclass(frozen=True)
class Obstacle:
    """An obstacle as model.json writes it: `shape` and `motion` are the JSON values
    (`{"point": [x, y, z]}`, `"static"`, `{"velocity": [...]}`, `{"waypoints": {...}}`, ...);
    `kind` is the shape's one key (`point`, `polygon`, `polyhedron`)."""

    name: str
    shape: Any
    motion: Any

    @property
    def kind(self) -> str:
        """`point`, `polygon` or `polyhedron`."""
        return next(iter(self.shape)) if isinstance(self.shape, dict) else str(self.shape)


@dataclass(frozen=True)
class Model:
    """What a law needs of the scenario (model.json). Vectors have three components (the
    third 0 in dimension 2); `x0` is (N, 3), `c` is (N,)."""

    protocol: int
    name: str
    scenario_sha256: str
    dim: int
    dt: float
    ticks: int
    agents: int
    x0: np.ndarray
    c: np.ndarray
    law: LawParams
    formations: tuple[Formation, ...]
    couplings: Couplings
    avoidance: Avoidance
    obstacles: tuple[Obstacle, ...]
    #: The JSON object as read.
    raw: dict = field(repr=False)

    @classmethod
    def from_json(cls, obj: dict) -> "Model":
        """The model of a model.json object; ValueError (naming the field) when it is not
        one."""
        try:
            n = int(obj["agents"])
            law = obj["law"]
            couplings = obj["couplings"]
            avoidance = obj["avoidance"]
            return cls(
                protocol=int(obj["protocol"]),
                name=str(obj["name"]),
                scenario_sha256=str(obj["scenario_sha256"]).lower(),
                dim=int(obj["dim"]),
                dt=float(obj["dt"]),
                ticks=int(obj["ticks"]),
                agents=n,
                x0=_vectors(obj["x0"], n),
                c=np.asarray(obj["c"], dtype=np.float64).reshape(n),
                law=LawParams(
                    s_a=float(law["s_a"]),
                    l_a=float(law["l_a"]),
                    s_r=float(law["s_r"]),
                    l_r=float(law["l_r"]),
                ),
                formations=tuple(
                    Formation(
                        name=str(f["name"]),
                        offsets=_vectors(f["offsets"], n),
                        group_of=np.asarray(f["group_of"], dtype=np.int64).reshape(n),
                    )
                    for f in obj["formations"]
                ),
                couplings=Couplings(
                    variant=str(couplings["variant"]),
                    range=None if couplings.get("range") is None else float(couplings["range"]),
                    matrices=tuple(
                        CouplingMatrix(
                            name=str(m["name"]),
                            rows=np.asarray(m["rows"], dtype=np.float64).reshape(n, n),
                        )
                        for m in couplings["matrices"]
                    ),
                ),
                avoidance=Avoidance(
                    enabled=bool(avoidance["enabled"]),
                    rho=float(avoidance["rho"]),
                    delta=float(avoidance["delta"]),
                ),
                obstacles=tuple(
                    Obstacle(name=str(o["name"]), shape=o["shape"], motion=o["motion"])
                    for o in obj.get("obstacles", [])
                ),
                raw=obj,
            )
        except (KeyError, TypeError, ValueError) as e:
            raise ValueError(f"model.json: not a model of protocol 1 ({type(e).__name__}: {e})") from None

    def formation(self, name: str) -> int:
        """The index of the formation `name` (as `StateHeader.formation` carries it)."""
        return next(i for i, f in enumerate(self.formations) if f.name == name)

    def coupling(self, name: str) -> int:
        """The index of the coupling matrix `name` (as `StateHeader.coupling` carries it)."""
        return next(i for i, m in enumerate(self.couplings.matrices) if m.name == name)


def load_model(path: str | os.PathLike) -> Model:
    """The model of a model.json file (`<base>/<id>/model.json`)."""
    path = Path(path)
    with open(path, encoding="utf-8") as f:
        try:
            obj = json.load(f)
        except json.JSONDecodeError as e:
            raise ValueError(f"{path}: not JSON ({e})") from None
    try:
        return Model.from_json(obj)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
