"""The paper's law (4)–(7) with the obstacle term (33)–(36), in numpy, as hmas computes it
(docs/protocol.md, "The paper's law, as hmas computes it").

It exists so that a law of one's own can start from the paper's, or be compared with it: run
as external agent I, [`PaperLaw`] gives what hmas's own agent sends to within rounding (the
same partners, in the same order j = 0, 1, …, with the same floating-point operations; only
numpy's `exp` may differ from the C library's in the last bit), so a lockstep run with it
records what `hmas sim` records to about 1e-12.

Obstacles: point obstacles (34), convex polygons and polyhedra (36), static or moving (a
velocity, waypoints), through [`hmas_agent.obstacles`], a port of hmas's own kernels.
"""

from __future__ import annotations

import math

import numpy as np

from .agent import Control, State
from .model import LawParams, Model
from .obstacles import Body, avoidance

__all__ = ["phi", "PaperLaw", "paper_control"]


class _Phi:
    """φ (4) with the law's constants computed once, as `model/src/law.rs` computes them."""

    def __init__(self, law: LawParams) -> None:
        self.inv_la2 = 1.0 / (law.l_a * law.l_a)
        self.inv_lr2 = 1.0 / (law.l_r * law.l_r)
        self.k_a = 2.0 * law.s_a * self.inv_la2
        self.k_r = 2.0 * law.s_r * self.inv_lr2
        self.k_c = 2.0 * law.s_r * (self.inv_lr2 + self.inv_la2)

    def __call__(self, s: np.ndarray) -> np.ndarray:
        ea = np.exp(-(s * self.inv_la2))
        er = np.exp(-(s * self.inv_lr2))
        return self.k_a * ea - self.k_r * er + self.k_c * (ea * er)


def phi(s, law: LawParams):
    """φ(s) of (4) for `s = ‖e_ij‖²` (a number or an array):
    `2[(S_a/L_a²)e^{−s/L_a²} − (S_r/L_r²)e^{−s/L_r²} + S_r(1/L_r² + 1/L_a²)e^{−(1/L_r²+1/L_a²)s}]`,
    the third exponential taken as the product of the first two."""
    return _Phi(law)(np.asarray(s, dtype=np.float64))


class PaperLaw:
    """The paper's law for agent `index` (from 0) of `model`, as a callable `law(state)` →
    [`Control`] for [`Agent.run`](hmas_agent.Agent.run):

    - partners: every j ≠ i of i's group in the formation in force, within the range R if
      the coupling has one (`‖x_j − x_i‖² ≤ R²`);
    - `u = Σ_j φ(‖e_ij‖²) e_ij` (7) with `e_ij = (x_j − p_j) − (x_i − p_i)`, and
      `phi_min = min_j φ` (+inf without partners);
    - `coupling = Σ_j J_ij (x_j − x_i)` (relative-position) or `Σ_j J_ij e_ij`
      (formation-error);
    - `w = ρ Σ_l field_l(x_i, t)` over the obstacles nearer than δ (33), with avoidance on:
      (34) for a point, (36) for a polygon or a polyhedron ([`hmas_agent.obstacles`]).

    Sums run over j = 0, 1, … in order (numpy's `cumsum`, which adds in sequence)."""

    def __init__(self, model: Model, index: int) -> None:
        if not 0 <= index < model.agents:
            raise ValueError(f"agent index {index}: the model has {model.agents} agents (0 to {model.agents - 1})")
        self.model = model
        self.index = index
        self._phi = _Phi(model.law)
        self._variant = model.couplings.variant
        if self._variant not in ("relative-position", "formation-error"):
            raise ValueError(f"coupling variant {self._variant!r} is not one of relative-position, formation-error")
        r = model.couplings.range
        self._range_sq = None if r is None else r * r
        i = index
        self._partners = []
        for f in model.formations:
            g = f.group_of
            js = np.array([j for j in range(model.agents) if j != i and g[j] == g[i]], dtype=np.intp)
            self._partners.append(js)
        self._rows = [m.rows[i] for m in model.couplings.matrices]
        av = model.avoidance
        self._obstacles = [Body(o) for o in model.obstacles] if av.enabled else []
        self._rho, self._delta = av.rho, av.delta
        self._flat = model.dim == 2

    def __call__(self, state: State) -> Control:
        return self.control(state.positions, state.t, state.formation, state.coupling)

    def control(self, x: np.ndarray, t: float, formation: int, coupling: int) -> Control:
        """The control of the agent from the positions `x` (N, 3) at time `t` in the mode
        (`formation`, `coupling`)."""
        i = self.index
        q = self.model.formations[formation]
        p = q.offsets
        js = self._partners[formation]
        xi = x[i]
        if self._range_sq is not None and js.size:
            d = x[js] - xi
            js = js[~(d[:, 0] * d[:, 0] + d[:, 1] * d[:, 1] + d[:, 2] * d[:, 2] > self._range_sq)]
        if js.size:
            xj = x[js]
            e = (xj - p[js]) - (xi - p[i])
            s = e[:, 0] * e[:, 0] + e[:, 1] * e[:, 1] + e[:, 2] * e[:, 2]
            ph = self._phi(s)
            u = np.cumsum(e * ph[:, None], axis=0)[-1]
            jij = self._rows[coupling][js][:, None]
            if self._variant == "relative-position":
                terms = (xj - xi) * jij
            else:
                terms = e * jij
            terms = np.where(jij == 0.0, 0.0, terms)
            c = np.cumsum(terms, axis=0)[-1]
            phi_min = float(np.fmin.reduce(ph, initial=math.inf))
        else:
            u = np.zeros(3)
            c = np.zeros(3)
            phi_min = math.inf
        if self._flat:
            u[2] = 0.0
            c[2] = 0.0
        return Control(coupling=c, u=u, w=self._avoidance(xi, t), phi_min=phi_min)

    def _avoidance(self, xi: np.ndarray, t: float) -> tuple[float, float, float]:
        """`ρ Σ_l field_l(x_i, t)` over the obstacles nearer than δ (obstacle.rs `avoidance`)."""
        if not self._obstacles:
            return 0.0, 0.0, 0.0
        x = (float(xi[0]), float(xi[1]), float(xi[2]))
        return avoidance(self._obstacles, x, t, self._rho, self._delta)


def paper_control(model: Model, index: int, x, t: float, formation: int, coupling: int) -> Control:
    """The paper's control of agent `index` (from 0) for the positions `x` (N × 3) at time
    `t` in the mode (`formation`, `coupling`): [`PaperLaw`] once."""
    return PaperLaw(model, index).control(np.asarray(x, dtype=np.float64).reshape(-1, 3), t, formation, coupling)
