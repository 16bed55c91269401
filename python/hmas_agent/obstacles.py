"""The obstacles of model.json and their fields (34)/(36), as hmas computes them.

It exists so that [`hmas_agent.laws.PaperLaw`]'s obstacle term is hmas's own: this is a line
by line port of `model/src/obstacle.rs` and `model/src/obstacle/kernel.rs` — point obstacles
(34), convex polygons in the plane z = 0 and convex polyhedra (36) in closed form, static or
moving — in plain Python floats, with the same operations in the same order (the same C
library's `sqrt`, `log` and `atan2`), so that it gives the same numbers. Vectors are tuples of
three floats.
"""

from __future__ import annotations

import math
from typing import Callable, Iterator, Sequence

from .model import Obstacle

__all__ = ["Body", "FIELD_CAP", "avoidance"]

Vec = tuple[float, float, float]

#: The largest magnitude any field coefficient takes (obstacle.rs `FIELD_CAP`).
FIELD_CAP = 1e300
#: Beyond this distance (any coordinate) from its first vertex a polygon acts as a point
#: charge (kernel.rs `FAR`).
_FAR = 1e100
#: Beyond this many times its reach a polyhedron acts as a point charge (kernel.rs `REMOTE`).
_REMOTE = 1e5
_ZERO: Vec = (0.0, 0.0, 0.0)


# ---- vectors, as nalgebra's Vector3<f64> computes them ------------------------------------


def _sub(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _mul(a: Sequence[float], s: float) -> Vec:
    return (a[0] * s, a[1] * s, a[2] * s)


def _div(a: Sequence[float], s: float) -> Vec:
    return (a[0] / s, a[1] / s, a[2] / s)


def _dot(a: Sequence[float], b: Sequence[float]) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _fmax(a: float, b: float) -> float:
    """`f64::max`: the other one when one is NaN."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return a if a >= b else b


def _fmin(a: float, b: float) -> float:
    """`f64::min`: the other one when one is NaN."""
    if math.isnan(a):
        return b
    if math.isnan(b):
        return a
    return a if a <= b else b


def _amax(a: Sequence[float]) -> float:
    """The largest magnitude of a component."""
    return _fmax(_fmax(abs(a[0]), abs(a[1])), abs(a[2]))


def _vnorm(a: Sequence[float]) -> float:
    """`Vector3::norm`: the square root of the sum of squares."""
    return math.sqrt(_dot(a, a))


def norm(v: Sequence[float]) -> float:
    """‖v‖, free of overflow and underflow in the squares (kernel.rs `norm`)."""
    n2 = _dot(v, v)
    if 1e-200 < n2 < 1e200:
        return math.sqrt(n2)
    m = _amax(v)
    if m > 0.0 and math.isfinite(m):
        return m * _vnorm(_div(v, m))
    return m


def _q(a: float, b: float) -> float:
    """`a / b` with IEEE semantics where Python raises: ±inf, or NaN for 0/0 and NaN/0."""
    try:
        return a / b
    except ZeroDivisionError:
        if math.isnan(a) or a == 0.0:
            return math.nan
        return math.copysign(math.inf, a) * math.copysign(1.0, b)


def _sat(c: float) -> float:
    """A coefficient clamped into ±FIELD_CAP; NaN counts as 0."""
    if math.isnan(c):
        return 0.0
    return min(max(c, -FIELD_CAP), FIELD_CAP)


def _cross_z(e: Sequence[float], d: Sequence[float]) -> float:
    return e[0] * d[1] - e[1] * d[0]


def _loop_pairs(s: Sequence) -> Iterator[tuple]:
    """`(s_i, s_{i+1})` around the closed loop `s`."""
    n = len(s)
    return ((s[i], s[(i + 1) % n]) for i in range(n))


def _vsum(vs) -> Vec:
    """`Iterator::sum::<Vec3>`: from zero, in order."""
    acc = _ZERO
    for v in vs:
        acc = _add(acc, v)
    return acc


def point_field(d: Sequence[float]) -> Vec:
    """The field of a unit point charge, `d/‖d‖³` (34); zero for d = 0."""
    n2 = _dot(d, d)
    if 1e-100 < n2 < 1e100:
        return _mul(d, 1.0 / (n2 * math.sqrt(n2)))
    m = _amax(d)
    if not (m > 0.0 and math.isfinite(m)):
        return _ZERO
    u = _div(d, m)
    k = _vnorm(u)
    n = m * k
    return _mul(_div(u, k), _sat(1.0 / n / n))


def _direction(v: Sequence[float], n: float) -> Vec:
    if n > 1e-100:
        return _mul(v, 1.0 / n)
    u = _div(v, _amax(v))
    return _div(u, _vnorm(u))


def _far(p: Sequence[float], x: Sequence[float]) -> bool:
    d = _amax(_sub(x, p))
    return d >= _FAR or math.isnan(d)


class _Seen:
    """A vertex `p` seen from `x`: `d = x − p`, `r = ‖d‖`."""

    __slots__ = ("p", "d", "r")

    def __init__(self, x: Sequence[float], p: Sequence[float]) -> None:
        self.p = p
        self.d = _sub(x, p)
        self.r = norm(self.d)


class _Edge:
    """The segment `p0 → p1` seen from `x` (kernel.rs `Edge`)."""

    __slots__ = ("u", "len", "a", "b", "r0", "r1", "hp", "h")

    def __init__(self, start: _Seen, end: _Seen) -> None:
        e = _sub(end.p, start.p)
        self.len = norm(e)
        self.u = _mul(e, 1.0 / self.len)
        self.a, self.b = _dot(start.d, self.u), _dot(end.d, self.u)
        if start.r <= end.r:
            self.hp = _sub(start.d, _mul(self.u, self.a))
        else:
            self.hp = _sub(end.d, _mul(self.u, self.b))
        self.h = norm(self.hp)
        self.r0, self.r1 = start.r, end.r

    def distance(self) -> float:
        if self.a <= 0.0:
            return self.r0
        if self.b >= 0.0:
            return self.r1
        return self.h

    def field(self) -> Vec | None:
        a, b, h, r0, r1 = self.a, self.b, self.h, self.r0, self.r1
        common = _q(self.len * (a + b), r0 * r1)
        if b >= 0.0 or a <= 0.0:
            side = _q(h * common, a * r1 + b * r0)
        elif h > 0.0:
            side = (_q(a, r0) - _q(b, r1)) / h
        else:
            return None
        along = _mul(self.u, _sat(_q(common, r0 + r1)))
        if h > 0.0:
            return _add(along, _mul(_direction(self.hp, h), _sat(side)))
        return along

    def log_potential(self) -> float | None:
        a, b, h, r0, r1 = self.a, self.b, self.h, self.r0, self.r1
        sigma = _q(a + b, r0 + r1)
        if b >= 0.0:
            log = _ln_1p_ratio(self.len * (1.0 + sigma), r1 + b)
        elif a <= 0.0:
            log = _ln_1p_ratio(self.len * (1.0 - sigma), r0 - a)
        elif h > 0.0:
            log = _abreast_log(a, b, h, r0, r1)
        else:
            return None
        return _sat(log)


def _ln(x: float) -> float:
    """`f64::ln`: −inf at 0, NaN below."""
    if x > 0.0:
        return math.log(x) if math.isfinite(x) else x
    return -math.inf if x == 0.0 else math.nan


def _ln_1p_ratio(num: float, den: float) -> float:
    q = _q(num, den)
    if math.isfinite(q):
        return _ln_1p(q)
    return _ln(num) - _ln(den)


def _ln_1p(q: float) -> float:
    u = 1.0 + q
    if u == 1.0:
        return q
    return _ln(u) * (q / (u - 1.0))


def _abreast_log(a: float, b: float, h: float, r0: float, r1: float) -> float:
    h2 = h * h
    den = r0 * r1 + h2
    gap = a * b * _q(a * b, den) + h2 * _q(a * a + b * b, den)
    excess = _q(a * r1 - b * r0 - a * b + gap, h2)
    if math.isfinite(excess):
        return _ln_1p(excess)
    return _ln(a + r0) + _ln(r1 - b) - 2.0 * _ln(h)


def _seen_pairs(x: Sequence[float], n: int, vertex: Callable[[int], Sequence[float]]) -> Iterator[tuple[_Seen, _Seen]]:
    """`(vertex(i − 1), vertex(i))` around a loop of `n`, from `(vertex(n − 1), vertex(0))`."""
    prev = _Seen(x, vertex(n - 1))
    for i in range(n):
        nxt = _Seen(x, vertex(i))
        yield prev, nxt
        prev = nxt


def _edges(x: Sequence[float], n: int, vertex) -> Iterator[_Edge]:
    return (_Edge(p, q) for p, q in _seen_pairs(x, n, vertex))


def _min_distance(edges: Iterator[_Edge]) -> float:
    d = math.inf
    for e in edges:
        d = _fmin(d, e.distance())
    return d


def _sum_fields(fields) -> Vec | None:
    """`sum::<Option<Vec3>>()`: None at the first None."""
    acc = _ZERO
    for f in fields:
        if f is None:
            return None
        acc = _add(acc, f)
    return acc


def polygon_contains(v: Sequence[Vec], x: Sequence[float]) -> bool:
    """Whether `x` projects into (or onto the boundary of) the counter-clockwise polygon."""
    return all(_cross_z(_sub(q, p), _sub(x, p)) >= 0.0 for p, q in _loop_pairs(v))


def polygon_distance(v: Sequence[Vec], x: Sequence[float]) -> float:
    if polygon_contains(v, x):
        return abs(x[2])
    return _min_distance(_edges(x, len(v), lambda i: v[i]))


def polygon_field(v: Sequence[Vec], x: Sequence[float]) -> Vec:
    """`∮ (x − β)/‖x − β‖³ ds` over the polygon's edges (36); zero when penetrated."""
    if _far(v[0], x):
        perimeter = 0.0
        for p, q in _loop_pairs(v):
            perimeter += norm(_sub(q, p))
        return _mul(point_field(_sub(x, v[0])), perimeter)
    if x[2] == 0.0 and polygon_contains(v, x):
        return _ZERO
    total = _sum_fields(e.field() for e in _edges(x, len(v), lambda i: v[i]))
    return _ZERO if total is None else total


def _fan_normal(v: Sequence[Vec], face: Sequence[int]) -> Vec:
    p = v[face[0]]
    return _vsum(_cross(_sub(v[face[k]], p), _sub(v[face[k + 1]], p)) for k in range(1, len(face) - 1))


def _face_normal(v: Sequence[Vec], face: Sequence[int]) -> Vec:
    n = _fan_normal(v, face)
    return _div(n, norm(n))


def _face_heights(v, faces, x):
    for f in faces:
        n = _face_normal(v, f)
        yield f, n, _dot(_sub(x, v[f[0]]), n)


def polyhedron_contains(v, faces, x) -> bool:
    return all(z <= 0.0 for _f, _n, z in _face_heights(v, faces, x))


def polyhedron_distance(v, faces, x) -> float:
    best = None
    for f, n, z in _face_heights(v, faces, x):
        if z > 0.0:
            d = _face_distance(v, f, n, z, x)
            best = d if best is None else _fmin(best, d)
    return 0.0 if best is None else best


def _face_distance(v, face, n, z, x) -> float:
    over = all(_dot(_cross(_sub(v[j], v[i]), n), _sub(x, v[i])) <= 0.0 for i, j in _loop_pairs(face))
    if over:
        return z
    return _min_distance(_edges(x, len(face), lambda i: v[face[i]]))


def polyhedron_field(v, faces, x) -> Vec:
    """`∫ (x − β)/‖x − β‖³ dA` over the polyhedron's faces (36); zero when penetrated."""
    if _remote(v, x):
        charge, centre = _surface_charge(v, faces)
        return _mul(point_field(_sub(x, centre)), charge)
    outside = False
    acc = _ZERO
    for f, n, z in _face_heights(v, faces, x):
        outside |= z > 0.0
        ff = _face_field(v, f, n, x)
        if ff is None:
            return _ZERO
        acc = _add(acc, ff)
    return acc if outside else _ZERO


def _remote(v, x) -> bool:
    reach = 0.0
    for p in v:
        reach = _fmax(reach, _amax(_sub(p, v[0])))
    return _far(v[0], x) or _amax(_sub(x, v[0])) > _REMOTE * reach


def _surface_charge(v, faces) -> tuple[float, Vec]:
    area, moment = 0.0, _ZERO
    for f in faces:
        for k in range(1, len(f) - 1):
            i, j, l = f[0], f[k], f[k + 1]
            t = norm(_cross(_sub(v[j], v[i]), _sub(v[l], v[i]))) / 2.0
            area = area + t
            moment = _add(moment, _mul(_add(_add(v[i], v[j]), v[l]), t / 3.0))
    return area, _div(moment, area)


def _face_field(v, face, n, x) -> Vec | None:
    apex = _Seen(x, v[face[0]])
    omega = 0.0
    flat = _ZERO
    for k, (p, q) in enumerate(_seen_pairs(x, len(face), lambda i: v[face[i]])):
        e = _Edge(p, q)
        lp = e.log_potential()
        if lp is None:
            return None
        flat = _add(flat, _mul(_cross(e.u, n), lp))
        if k >= 2:
            omega += _solid_angle(apex, p, q)
    return _add(_mul(n, omega), flat)


def _solid_angle(p1: _Seen, p2: _Seen, p3: _Seen) -> float:
    d1, d2, d3 = p1.d, p2.d, p3.d
    num = _dot(d1, _cross(_sub(p2.p, p1.p), _sub(p3.p, p1.p)))
    den = p1.r * p2.r * p3.r + _dot(d1, d2) * p3.r + _dot(d1, d3) * p2.r + _dot(d2, d3) * p1.r
    return 2.0 * math.atan2(num, den)


def _along(points: Sequence[Vec], s: float) -> Vec:
    """The point at arc length `s` along the polyline, clamped to its ends."""
    left = _fmax(s, 0.0)
    for a, b in zip(points, points[1:]):
        step = _sub(b, a)
        length = _vnorm(step)
        if left < length:
            return _add(a, _mul(step, left / length))
        left -= length
    return points[-1] if points else _ZERO


def _vec(p) -> Vec:
    return (float(p[0]), float(p[1]), float(p[2]))


class Body:
    """An obstacle of model.json: its shape at t = 0 and its motion; `distance(x, t)` and
    `field(x, t)` as obstacle.rs `Obstacle::distance` and `Obstacle::field`."""

    def __init__(self, o: Obstacle) -> None:
        self.name = o.name
        self.kind = o.kind
        shape = o.shape
        if self.kind == "point":
            self._point = _vec(shape["point"])
            self._distance = lambda x: norm(_sub(x, self._point))
            self._field = lambda x: point_field(_sub(x, self._point))
        elif self.kind == "polygon":
            vs = [_vec(p) for p in shape["polygon"]]
            self._distance = lambda x: polygon_distance(vs, x)
            self._field = lambda x: polygon_field(vs, x)
        elif self.kind == "polyhedron":
            vs = [_vec(p) for p in shape["polyhedron"]["vertices"]]
            faces = [[int(i) for i in f] for f in shape["polyhedron"]["faces"]]
            self._distance = lambda x: polyhedron_distance(vs, faces, x)
            self._field = lambda x: polyhedron_field(vs, faces, x)
        else:
            raise NotImplementedError(f"obstacle {o.name!r}: unknown shape {shape!r}")
        m = o.motion
        if m == "static":
            self._offset = None
        elif isinstance(m, dict) and "velocity" in m:
            vel = _vec(m["velocity"])
            self._offset = lambda t: _mul(vel, t)
        elif isinstance(m, dict) and "waypoints" in m:
            points = [_vec(p) for p in m["waypoints"]["points"]]
            speed = float(m["waypoints"]["speed"])
            self._offset = lambda t: _along(points, speed * t)
        else:
            raise ValueError(f"obstacle {o.name!r}: unknown motion {m!r}")

    def offset(self, t: float) -> Vec:
        """The obstacle's translation at time t (obstacle.rs `Motion::offset`)."""
        return _ZERO if self._offset is None else self._offset(t)

    def _local(self, x: Sequence[float], t: float) -> Vec:
        return _sub(x, self.offset(t))

    def distance(self, x: Sequence[float], t: float) -> float:
        """The distance from `x` to the obstacle at time `t`; 0 on it or inside."""
        return self._distance(self._local(x, t))

    def field(self, x: Sequence[float], t: float) -> Vec:
        """The unweighted field at `x`, time `t`: (34) for a point, (36) for a body; zero
        (never NaN) when penetrated."""
        return self._field(self._local(x, t))


def avoidance(bodies: Sequence[Body], x: Sequence[float], t: float, rho: float, delta: float) -> Vec:
    """`Σ_l ρ field_l(x)` over the obstacles nearer than δ (33), as obstacle.rs `avoidance`:
    the fields summed from zero, then weighted."""
    acc = _ZERO
    for b in bodies:
        if b.distance(x, t) < delta:
            acc = _add(acc, b.field(x, t))
    return _mul(acc, rho)
