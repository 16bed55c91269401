//! The geometry behind (34) and (36): distances, inside tests and closed-form fields of points,
//! segments and planar faces, arranged so that no finite point yields a NaN or an infinity.

use super::FIELD_CAP;
use crate::Vec3;

/// Beyond this distance (in any coordinate) from its first vertex a polygon acts as its total
/// charge placed there. With validated coordinates (|c| ≤ 1e80) that is exact to 1e-20
/// relative, and nearer points keep every cube of a distance finite.
const FAR: f64 = 1e100;

/// Beyond this many times its reach a polyhedron acts as its total charge at its centre of
/// charge (relative error ~ REMOTE⁻²): the in-plane terms of its faces cancel down from
/// `L/d` to `L²/d²`, so the closed form keeps only ~1e-16 · d/L of relative accuracy.
const REMOTE: f64 = 1e5;

/// ‖v‖, free of overflow and underflow in the squares.
#[inline]
pub(super) fn norm(v: &Vec3) -> f64 {
    let n2 = v.norm_squared();
    if n2 > 1e-200 && n2 < 1e200 {
        n2.sqrt()
    } else {
        scaled_norm(v)
    }
}

/// ‖v‖ computed as `m ‖v/m‖` with `m` the largest magnitude of a component.
#[cold]
fn scaled_norm(v: &Vec3) -> f64 {
    let m = v.amax();
    if m > 0.0 && m.is_finite() {
        m * (v / m).norm()
    } else {
        m
    }
}

/// A coefficient clamped into ±[`FIELD_CAP`]; NaN (∞/∞ exactly at a vertex) counts as 0.
fn sat(c: f64) -> f64 {
    if c.is_nan() {
        0.0
    } else {
        c.clamp(-FIELD_CAP, FIELD_CAP)
    }
}

/// The z-component of `e × d`: positive when `d` lies to the left of `e`.
fn cross_z(e: &Vec3, d: &Vec3) -> f64 {
    e.x * d.y - e.y * d.x
}

/// Consecutive pairs `(s_i, s_{i+1})` around the closed loop `s`.
pub(super) fn loop_pairs<T>(s: &[T]) -> impl Iterator<Item = (&T, &T)> {
    s.iter().zip(s.iter().cycle().skip(1))
}

/// The field of a unit point charge, `d/‖d‖³` with `d = x − s` (34); zero for d = 0.
#[inline]
pub(super) fn point_field(d: &Vec3) -> Vec3 {
    let n2 = d.norm_squared();
    if n2 > 1e-100 && n2 < 1e100 {
        d * (1.0 / (n2 * n2.sqrt()))
    } else {
        scaled_point_field(d)
    }
}

/// [`point_field`] for tiny, huge or non-finite `d`: scaled first, saturated at the end.
#[cold]
fn scaled_point_field(d: &Vec3) -> Vec3 {
    let m = d.amax();
    if !(m > 0.0 && m.is_finite()) {
        return Vec3::zeros();
    }
    let u = d / m;
    let k = u.norm();
    let n = m * k;
    (u / k) * sat(1.0 / n / n)
}

/// `v/‖v‖` for `v ≠ 0` of norm `n`, accurate even when `v` is subnormal.
#[inline]
fn direction(v: &Vec3, n: f64) -> Vec3 {
    if n > 1e-100 {
        v * (1.0 / n)
    } else {
        let u = v / v.amax();
        u / u.norm()
    }
}

/// Whether `x` is so far from the shape starting at `p` that it acts as a point charge.
fn far(p: &Vec3, x: &Vec3) -> bool {
    let d = (x - p).amax();
    d >= FAR || d.is_nan()
}

/// A vertex `p` seen from the field point `x`: `d = x − p` and `r = ‖d‖`.
#[derive(Clone, Copy)]
struct Seen {
    p: Vec3,
    d: Vec3,
    r: f64,
}

impl Seen {
    #[inline]
    fn new(x: &Vec3, p: &Vec3) -> Seen {
        let d = x - p;
        Seen {
            p: *p,
            d,
            r: norm(&d),
        }
    }
}

/// The segment `p0 → p1` seen from `x`, in the notation of docs/model.md, "Obstacle avoidance".
struct Edge {
    /// Unit direction `û`.
    u: Vec3,
    /// Length `L`.
    len: f64,
    /// `a = (x − p0)·û`.
    a: f64,
    /// `b = (x − p1)·û = a − L`.
    b: f64,
    /// `r0 = ‖x − p0‖`.
    r0: f64,
    /// `r1 = ‖x − p1‖`.
    r1: f64,
    /// `h⊥ = x − p0 − a û`.
    hp: Vec3,
    /// `h = ‖h⊥‖`.
    h: f64,
}

impl Edge {
    #[inline]
    fn new(start: &Seen, end: &Seen) -> Edge {
        let e = end.p - start.p;
        let len = norm(&e);
        let u = e * (1.0 / len);
        let (a, b) = (start.d.dot(&u), end.d.dot(&u));
        // from the nearer end, so that rounding stays relative to the distance to it
        let hp = if start.r <= end.r {
            start.d - u * a
        } else {
            end.d - u * b
        };
        let h = norm(&hp);
        let (r0, r1) = (start.r, end.r);
        Edge {
            u,
            len,
            a,
            b,
            r0,
            r1,
            hp,
            h,
        }
    }

    /// Euclidean distance from `x` to the segment.
    #[inline]
    fn distance(&self) -> f64 {
        if self.a <= 0.0 {
            self.r0
        } else if self.b >= 0.0 {
            self.r1
        } else {
            self.h
        }
    }

    /// `∫ (x − β)/‖x − β‖³ ds` over the segment, or `None` when `x` lies on it.
    ///
    /// docs/model.md's `h⊥ (a/r0 − b/r1)/h² + û (1/r1 − 1/r0)`, rewritten without cancellation:
    /// `1/r1 − 1/r0 = L(a+b)/(r0 r1 (r0+r1))`, and beyond an end (a, b of one sign)
    /// `(a/r0 − b/r1)/h² = L(a+b)/(r0 r1 (a r1 + b r0))`, bounded as h → 0, so that on the
    /// edge's line outside the segment the `h⊥` term vanishes in the limit.
    #[inline]
    fn field(&self) -> Option<Vec3> {
        let (a, b, h, r0, r1) = (self.a, self.b, self.h, self.r0, self.r1);
        let common = self.len * (a + b) / (r0 * r1);
        let side = if b >= 0.0 || a <= 0.0 {
            h * common / (a * r1 + b * r0)
        } else if h > 0.0 {
            (a / r0 - b / r1) / h
        } else {
            return None;
        };
        let along = self.u * sat(common / (r0 + r1));
        Some(if h > 0.0 {
            along + direction(&self.hp, h) * sat(side)
        } else {
            along
        })
    }

    /// `∫ ds/‖x − β‖ = asinh(a/h) − asinh(b/h)` over the segment, or `None` when `x` lies on it.
    ///
    /// Beyond an end it is `ln_1p` of `L(1 ± σ)/(r1 + b)` resp. `/(r0 − a)` with
    /// `σ = (a+b)/(r0+r1) = (r0 − r1)/L`, so that far points keep full relative accuracy.
    #[inline]
    fn log_potential(&self) -> Option<f64> {
        let (a, b, h, r0, r1) = (self.a, self.b, self.h, self.r0, self.r1);
        let sigma = (a + b) / (r0 + r1);
        let log = if b >= 0.0 {
            ln_1p_ratio(self.len * (1.0 + sigma), r1 + b)
        } else if a <= 0.0 {
            ln_1p_ratio(self.len * (1.0 - sigma), r0 - a)
        } else if h > 0.0 {
            abreast_log(a, b, h, r0, r1)
        } else {
            return None;
        };
        Some(sat(log))
    }
}

/// `ln(1 + num/den)`, also when the ratio overflows (x within ~1e-308 of a vertex).
#[inline]
fn ln_1p_ratio(num: f64, den: f64) -> f64 {
    let q = num / den;
    if q.is_finite() {
        ln_1p(q)
    } else {
        num.ln() - den.ln()
    }
}

/// `ln(1 + q)` for finite `q ≥ 0`, to a few ulps, by Kahan's `ln(u) q/(u − 1)` with
/// `u = 1 + q` (the library `ln_1p` is several times slower than `ln` here).
#[inline]
fn ln_1p(q: f64) -> f64 {
    let u = 1.0 + q;
    if u == 1.0 {
        q
    } else {
        u.ln() * (q / (u - 1.0))
    }
}

/// `ln((a + r0)(r1 − b)/h²)` for `b < 0 < a` (x abreast of the segment), as `ln_1p` of the
/// excess over 1 expanded into positive terms; falls back to a sum of logarithms for tiny h.
fn abreast_log(a: f64, b: f64, h: f64, r0: f64, r1: f64) -> f64 {
    let h2 = h * h;
    let den = r0 * r1 + h2;
    // r0 r1 − h² = (a²b² + h²(a² + b²)) / (r0 r1 + h²)
    let gap = a * b * (a * b / den) + h2 * ((a * a + b * b) / den);
    let excess = (a * r1 - b * r0 - a * b + gap) / h2;
    if excess.is_finite() {
        ln_1p(excess)
    } else {
        (a + r0).ln() + (r1 - b).ln() - 2.0 * h.ln()
    }
}

/// Consecutive vertices `(vertex(i − 1), vertex(i))` of a closed loop of `n`, seen from `x`,
/// starting with `(vertex(n − 1), vertex(0))`; each vertex is seen once.
#[inline]
fn seen_pairs(
    x: Vec3,
    n: usize,
    vertex: impl Fn(usize) -> Vec3,
) -> impl Iterator<Item = (Seen, Seen)> {
    let last = Seen::new(&x, &vertex(n - 1));
    (0..n).scan(last, move |prev, i| {
        let next = Seen::new(&x, &vertex(i));
        Some((std::mem::replace(prev, next), next))
    })
}

/// The edges of a closed loop of `n` vertices seen from `x` (see [`seen_pairs`]).
#[inline]
fn edges(x: Vec3, n: usize, vertex: impl Fn(usize) -> Vec3) -> impl Iterator<Item = Edge> {
    seen_pairs(x, n, vertex).map(|(p, q)| Edge::new(&p, &q))
}

/// Whether `x` projects into (or onto the boundary of) the counter-clockwise polygon `v`.
pub(super) fn polygon_contains(v: &[Vec3], x: &Vec3) -> bool {
    loop_pairs(v).all(|(p, q)| cross_z(&(q - p), &(x - p)) >= 0.0)
}

/// Distance from `x` to the polygon `v` taken as a flat plate (for z = 0: the planar distance).
pub(super) fn polygon_distance(v: &[Vec3], x: &Vec3) -> f64 {
    if polygon_contains(v, x) {
        return x.z.abs();
    }
    edges(*x, v.len(), |i| v[i])
        .map(|e| e.distance())
        .fold(f64::INFINITY, f64::min)
}

/// `∮ (x − β)/‖x − β‖³ ds` over the polygon's edges (36); zero when penetrated.
pub(super) fn polygon_field(v: &[Vec3], x: &Vec3) -> Vec3 {
    if far(&v[0], x) {
        let perimeter: f64 = loop_pairs(v).map(|(p, q)| norm(&(q - p))).sum();
        return point_field(&(x - v[0])) * perimeter;
    }
    if x.z == 0.0 && polygon_contains(v, x) {
        return Vec3::zeros();
    }
    edges(*x, v.len(), |i| v[i])
        .map(|e| e.field())
        .sum::<Option<Vec3>>()
        .unwrap_or_else(Vec3::zeros)
}

/// Twice the area times the unit normal of a planar loop: the sum of its fan's cross products.
pub(super) fn fan_normal(v: &[Vec3], face: &[usize]) -> Vec3 {
    let p = v[face[0]];
    face[1..]
        .windows(2)
        .map(|w| (v[w[0]] - p).cross(&(v[w[1]] - p)))
        .sum()
}

/// The unit normal of a face (outward for a validated polyhedron).
pub(super) fn face_normal(v: &[Vec3], face: &[usize]) -> Vec3 {
    let n = fan_normal(v, face);
    n / norm(&n)
}

/// Each face with its outward unit normal and the height of `x` over its plane (> 0: outside).
fn face_heights<'a>(
    v: &'a [Vec3],
    faces: &'a [Vec<usize>],
    x: &'a Vec3,
) -> impl Iterator<Item = (&'a [usize], Vec3, f64)> + 'a {
    faces.iter().map(move |f| {
        let n = face_normal(v, f);
        (f.as_slice(), n, (x - v[f[0]]).dot(&n))
    })
}

/// Whether `x` is inside or on the convex polyhedron.
pub(super) fn polyhedron_contains(v: &[Vec3], faces: &[Vec<usize>], x: &Vec3) -> bool {
    face_heights(v, faces, x).all(|(_, _, z)| z <= 0.0)
}

/// Exact distance from `x` to the convex solid: the nearest point lies on a face whose plane
/// has `x` on its outer side.
pub(super) fn polyhedron_distance(v: &[Vec3], faces: &[Vec<usize>], x: &Vec3) -> f64 {
    face_heights(v, faces, x)
        .filter(|&(_, _, z)| z > 0.0)
        .map(|(f, n, z)| face_distance(v, f, &n, z, x))
        .reduce(f64::min)
        .unwrap_or(0.0)
}

/// Distance from `x` (at height `z` over the plane of normal `n`) to the convex face.
fn face_distance(v: &[Vec3], face: &[usize], n: &Vec3, z: f64, x: &Vec3) -> f64 {
    let over = loop_pairs(face).all(|(&i, &j)| (v[j] - v[i]).cross(n).dot(&(x - v[i])) <= 0.0);
    if over {
        return z;
    }
    edges(*x, face.len(), |i| v[face[i]])
        .map(|e| e.distance())
        .fold(f64::INFINITY, f64::min)
}

/// `∫ (x − β)/‖x − β‖³ dA` over the polyhedron's faces (36); zero when penetrated.
pub(super) fn polyhedron_field(v: &[Vec3], faces: &[Vec<usize>], x: &Vec3) -> Vec3 {
    if remote(v, x) {
        let (charge, centre) = surface_charge(v, faces);
        return point_field(&(x - centre)) * charge;
    }
    let mut outside = false;
    let total = face_heights(v, faces, x)
        .map(|(f, n, z)| {
            outside |= z > 0.0;
            face_field(v, f, &n, x)
        })
        .sum::<Option<Vec3>>();
    match total {
        Some(field) if outside => field,
        _ => Vec3::zeros(),
    }
}

/// Whether `x` is beyond [`REMOTE`] times the polyhedron's reach from its first vertex (or
/// beyond [`FAR`]).
fn remote(v: &[Vec3], x: &Vec3) -> bool {
    let reach = v.iter().map(|p| (p - v[0]).amax()).fold(0.0, f64::max);
    far(&v[0], x) || (x - v[0]).amax() > REMOTE * reach
}

/// The total area of the faces and its centroid (each fan triangle weighted by its area).
fn surface_charge(v: &[Vec3], faces: &[Vec<usize>]) -> (f64, Vec3) {
    let triangles = faces
        .iter()
        .flat_map(|f| f[1..].windows(2).map(move |w| [f[0], w[0], w[1]]));
    let (area, moment) = triangles.fold((0.0, Vec3::zeros()), |(a, m), [i, j, k]| {
        let t = norm(&(v[j] - v[i]).cross(&(v[k] - v[i]))) / 2.0;
        (a + t, m + (v[i] + v[j] + v[k]) * (t / 3.0))
    });
    (area, moment / area)
}

/// The field of a uniformly charged convex face: `n̂ Ω + Σ_edges m̂ ∫ ds/‖x − β‖`, with Ω the
/// signed solid angle and `m̂ = û × n̂` the outward in-plane normal of each edge.
///
/// Splitting `x − β = z n̂ + (in-plane part)`: the normal part integrates to the solid angle;
/// the in-plane part is the in-plane gradient of `1/‖x − β‖`, which Gauss's theorem turns
/// into the boundary integral of `m̂/‖x − β‖`.
fn face_field(v: &[Vec3], face: &[usize], n: &Vec3, x: &Vec3) -> Option<Vec3> {
    let apex = Seen::new(x, &v[face[0]]);
    let mut omega = 0.0;
    let mut flat = Vec3::zeros();
    for (k, (p, q)) in seen_pairs(*x, face.len(), |i| v[face[i]]).enumerate() {
        let e = Edge::new(&p, &q);
        flat += e.u.cross(n) * e.log_potential()?;
        if k >= 2 {
            omega += solid_angle(&apex, &p, &q);
        }
    }
    Some(n * omega + flat)
}

/// Signed solid angle of the triangle `(p1, p2, p3)` seen from `x` (Van Oosterom–Strackee),
/// positive on the side its counter-clockwise normal points to.
#[inline]
fn solid_angle(p1: &Seen, p2: &Seen, p3: &Seen) -> f64 {
    let (d1, d2, d3) = (&p1.d, &p2.d, &p3.d);
    let num = d1.dot(&(p2.p - p1.p).cross(&(p3.p - p1.p)));
    let den = p1.r * p2.r * p3.r + d1.dot(d2) * p3.r + d1.dot(d3) * p2.r + d2.dot(d3) * p1.r;
    2.0 * num.atan2(den)
}
