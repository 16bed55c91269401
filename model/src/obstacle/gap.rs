//! The distance between two obstacles, the gap of a `corridor-narrower` guard (docs/model.md,
//! "Triggers"). Both are convex, so where they are apart the least distance is from a vertex
//! of one to the other or between an edge of each; and they touch or overlap exactly when a
//! vertex of one is in the other, two polygon edges cross, or an edge meets a polyhedron.

use super::kernel::{face_normal, norm};
use super::{Obstacle, Shape};
use crate::Vec3;

/// The least distance from a point of `a` to a point of `b` at time `t`; 0 when they touch or
/// overlap.
pub(super) fn between(a: &Obstacle, b: &Obstacle, t: f64) -> f64 {
    let (sa, sb) = (a.motion.offset(t), b.motion.offset(t));
    let corners = vertex_gap(a, &sa, b, t).min(vertex_gap(b, &sb, a, t));
    if corners == 0.0 || meets(a, &sa, b, &sb) || meets(b, &sb, a, &sa) {
        return 0.0;
    }
    corners.min(edge_gap(a, &sa, b, &sb))
}

/// The least distance from a vertex of `from` (moved by `shift`) to `to` at time `t`.
fn vertex_gap(from: &Obstacle, shift: &Vec3, to: &Obstacle, t: f64) -> f64 {
    from.shape
        .outline()
        .vertices()
        .iter()
        .map(|v| to.distance(&(v + shift), t))
        .fold(f64::INFINITY, f64::min)
}

/// The least distance between an edge of `a` and an edge of `b`, each moved by its shift.
fn edge_gap(a: &Obstacle, sa: &Vec3, b: &Obstacle, sb: &Vec3) -> f64 {
    let (oa, ob) = (a.shape.outline(), b.shape.outline());
    let (va, vb) = (oa.vertices(), ob.vertices());
    oa.edges()
        .flat_map(|(i, j)| {
            let (p, q) = (va[i] + sa, va[j] + sa);
            ob.edges()
                .map(move |(k, l)| segment_distance(&p, &q, &(vb[k] + sb), &(vb[l] + sb)))
        })
        .fold(f64::INFINITY, f64::min)
}

/// Whether an edge of `from` (moved by `shift`) meets the polyhedron `into` (moved by
/// `into_shift`); never when `into` is not a polyhedron.
fn meets(from: &Obstacle, shift: &Vec3, into: &Obstacle, into_shift: &Vec3) -> bool {
    let Shape::Polyhedron { vertices, faces } = &into.shape else {
        return false;
    };
    let outline = from.shape.outline();
    let v = outline.vertices();
    let rel = shift - into_shift;
    outline
        .edges()
        .any(|(i, j)| segment_meets_solid(&(v[i] + rel), &(v[j] + rel), vertices, faces))
}

/// Whether the segment `p → q` has a point inside or on the convex polyhedron: the part of
/// it below every face plane (Cyrus–Beck clipping) is not empty.
fn segment_meets_solid(p: &Vec3, q: &Vec3, v: &[Vec3], faces: &[Vec<usize>]) -> bool {
    let d = q - p;
    let (mut lo, mut hi) = (0.0f64, 1.0f64);
    for f in faces {
        let n = face_normal(v, f);
        let (h, dh) = ((p - v[f[0]]).dot(&n), d.dot(&n));
        if dh == 0.0 {
            if h > 0.0 {
                return false;
            }
            continue;
        }
        if dh > 0.0 {
            hi = hi.min(-h / dh);
        } else {
            lo = lo.max(-h / dh);
        }
        if lo > hi {
            return false;
        }
    }
    true
}

/// The least distance between the segments `p1 → q1` and `p2 → q2` (Ericson, *Real-Time
/// Collision Detection*, 5.1.9: the closest parameters, clamped to the segments).
pub(super) fn segment_distance(p1: &Vec3, q1: &Vec3, p2: &Vec3, q2: &Vec3) -> f64 {
    let (d1, d2, r) = (q1 - p1, q2 - p2, p1 - p2);
    let (a, e, f) = (d1.dot(&d1), d2.dot(&d2), d2.dot(&r));
    let (s, t) = if a == 0.0 && e == 0.0 {
        (0.0, 0.0)
    } else if a == 0.0 {
        (0.0, (f / e).clamp(0.0, 1.0))
    } else if e == 0.0 {
        ((-d1.dot(&r) / a).clamp(0.0, 1.0), 0.0)
    } else {
        closest_parameters(a, d1.dot(&d2), d1.dot(&r), e, f)
    };
    norm(&(p1 + d1 * s - (p2 + d2 * t)))
}

/// The closest parameters `(s, t)` of two segments of positive lengths, from the dot products
/// `a = d1·d1`, `b = d1·d2`, `c = d1·r`, `e = d2·d2`, `f = d2·r` (`r = p1 − p2`).
fn closest_parameters(a: f64, b: f64, c: f64, e: f64, f: f64) -> (f64, f64) {
    let denom = a * e - b * b;
    let s = if denom > 0.0 {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let t = (b * s + f) / e;
    if t < 0.0 {
        ((-c / a).clamp(0.0, 1.0), 0.0)
    } else if t > 1.0 {
        (((b - c) / a).clamp(0.0, 1.0), 1.0)
    } else {
        (s, t)
    }
}
