//! The plane geometry of the trajectory panels: convex hulls of projected obstacles, their
//! clipping to a panel's frame, point-in-hull tests, and the boxes that frame the data.

use super::P3;
use std::ops::Range;

/// The mean of the points `v` (the origin for none).
pub(super) fn centroid(v: &[P3]) -> P3 {
    let n = v.len().max(1) as f64;
    let s = v
        .iter()
        .fold([0.0; 3], |a, p| [a[0] + p[0], a[1] + p[1], a[2] + p[2]]);
    [s[0] / n, s[1] / n, s[2] / n]
}

/// `r` widened (or kept) to `len`, about its centre.
pub(super) fn centred(r: &Range<f64>, len: f64) -> Range<f64> {
    let c = 0.5 * (r.start + r.end);
    (c - 0.5 * len)..(c + 0.5 * len)
}

/// The convex hull of `pts`, counter-clockwise (Andrew's monotone chain); fewer than three
/// points when they are collinear.
pub(super) fn convex_hull(mut pts: Vec<(f64, f64)>) -> Vec<(f64, f64)> {
    pts.sort_by(|a, b| a.0.total_cmp(&b.0).then(a.1.total_cmp(&b.1)));
    pts.dedup_by(|a, b| (a.0 - b.0).abs() < 1e-12 && (a.1 - b.1).abs() < 1e-12);
    if pts.len() < 3 {
        return pts;
    }
    let cross = |o: (f64, f64), a: (f64, f64), b: (f64, f64)| {
        (a.0 - o.0) * (b.1 - o.1) - (a.1 - o.1) * (b.0 - o.0)
    };
    let mut hull: Vec<(f64, f64)> = Vec::with_capacity(2 * pts.len());
    for pass in 0..2 {
        let start = hull.len();
        let iter: Box<dyn Iterator<Item = &(f64, f64)>> = if pass == 0 {
            Box::new(pts.iter())
        } else {
            Box::new(pts.iter().rev())
        };
        for &p in iter {
            while hull.len() >= start + 2
                && cross(hull[hull.len() - 2], hull[hull.len() - 1], p) <= 1e-12
            {
                hull.pop();
            }
            hull.push(p);
        }
        hull.pop();
    }
    if hull.len() < 3 {
        // Collinear: the two ends.
        return vec![pts[0], pts[pts.len() - 1]];
    }
    hull
}

/// The convex polygon `poly` cut to the rectangle `x` × `y` (Sutherland–Hodgman).
pub(super) fn clip(poly: &[(f64, f64)], x: &Range<f64>, y: &Range<f64>) -> Vec<(f64, f64)> {
    // Each edge of the frame: is a point inside, and where does a segment cross it.
    type Inside = fn(&(f64, f64), f64) -> bool;
    let edges: [(Inside, f64, bool); 4] = [
        (|p, v| p.0 >= v, x.start, true),
        (|p, v| p.0 <= v, x.end, true),
        (|p, v| p.1 >= v, y.start, false),
        (|p, v| p.1 <= v, y.end, false),
    ];
    let mut out = poly.to_vec();
    for (keep, v, vertical) in edges {
        let input = std::mem::take(&mut out);
        for (k, &b) in input.iter().enumerate() {
            let a = input[(k + input.len() - 1) % input.len()];
            let cross = |a: (f64, f64), b: (f64, f64)| {
                if vertical {
                    let f = (v - a.0) / (b.0 - a.0);
                    (v, a.1 + (b.1 - a.1) * f)
                } else {
                    let f = (v - a.1) / (b.1 - a.1);
                    (a.0 + (b.0 - a.0) * f, v)
                }
            };
            match (keep(&a, v), keep(&b, v)) {
                (true, true) => out.push(b),
                (true, false) => out.push(cross(a, b)),
                (false, true) => {
                    out.push(cross(a, b));
                    out.push(b);
                }
                (false, false) => {}
            }
        }
    }
    out
}

/// Whether `q` is inside the counter-clockwise convex polygon `hull`.
pub(super) fn inside(hull: &[(f64, f64)], q: (f64, f64)) -> bool {
    hull.len() >= 3
        && (0..hull.len()).all(|k| {
            let (a, b) = (hull[k], hull[(k + 1) % hull.len()]);
            (b.0 - a.0) * (q.1 - a.1) - (b.1 - a.1) * (q.0 - a.0) >= 0.0
        })
}

/// An axis-aligned box in a panel's coordinates.
pub(super) struct Box2 {
    /// Across.
    pub(super) x: Range<f64>,
    /// Up.
    pub(super) y: Range<f64>,
}

impl Box2 {
    /// The box of no point.
    pub(super) fn empty() -> Self {
        Box2 {
            x: f64::INFINITY..f64::NEG_INFINITY,
            y: f64::INFINITY..f64::NEG_INFINITY,
        }
    }
    /// Grown to hold (x, y), if that is finite.
    pub(super) fn add(&mut self, (x, y): (f64, f64)) {
        if x.is_finite() && y.is_finite() {
            self.x = self.x.start.min(x)..self.x.end.max(x);
            self.y = self.y.start.min(y)..self.y.end.max(y);
        }
    }
    /// Width.
    pub(super) fn w(&self) -> f64 {
        self.x.end - self.x.start
    }
    /// Height.
    pub(super) fn h(&self) -> f64 {
        self.y.end - self.y.start
    }
    /// Padded on each side by 6 % of its own extent and at least 2 % of the larger one; an
    /// empty or single-point box gets room too.
    pub(super) fn padded(&self) -> Box2 {
        if !(self.x.start.is_finite() && self.y.start.is_finite()) {
            return Box2 {
                x: -1.0..1.0,
                y: -1.0..1.0,
            };
        }
        let larger = self.w().max(self.h());
        let floor = if larger > 0.0 { 0.02 * larger } else { 1.0 };
        let (px, py) = ((0.06 * self.w()).max(floor), (0.06 * self.h()).max(floor));
        Box2 {
            x: (self.x.start - px)..(self.x.end + px),
            y: (self.y.start - py)..(self.y.end + py),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The hull of a square leaves out its inner point, of collinear points keeps their ends;
    /// clipping cuts the hull to a rectangle.
    #[test]
    fn hull_of_a_square_with_an_inner_point() {
        let h = convex_hull(vec![
            (0.0, 0.0),
            (1.0, 0.0),
            (1.0, 1.0),
            (0.0, 1.0),
            (0.5, 0.5),
        ]);
        assert_eq!(h.len(), 4);
        assert!(inside(&h, (0.5, 0.5)));
        assert!(!inside(&h, (1.5, 0.5)));
        let flat = convex_hull(vec![(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)]);
        assert_eq!(flat, vec![(0.0, 0.0), (2.0, 0.0)]);
        let cut = clip(&h, &(0.5..2.0), &(-1.0..0.5));
        assert_eq!(cut.len(), 4);
        assert!(cut.iter().all(|p| p.0 >= 0.5 && p.1 <= 0.5));
    }
}
