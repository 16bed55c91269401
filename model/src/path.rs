//! The group path `f(t, ·)` of (2) and (38): linear `A y + b(t)` with `b` given as
//! expressions in `t`, or the velocity of a virtual leader moving through waypoints.

use crate::expr::TimeExpr;
use crate::Vec3;

/// A path that a group follows.
#[derive(Clone, Debug, PartialEq)]
pub enum Path {
    /// `f(t, y) = A y + b(t)` (38).
    Linear {
        /// `A`, row-major 3 × 3 (zero outside the scenario's dimension).
        a: [[f64; 3]; 3],
        /// `b(t)`, one expression per component (absent components are zero).
        b: Vec<TimeExpr>,
    },
    /// `f(t) = L'(t)` for a leader moving through `points` at `speed`, at rest after the last.
    Leader {
        /// Waypoints of the leader.
        points: Vec<Vec3>,
        /// Speed along the polyline.
        speed: f64,
    },
}

impl Path {
    /// The time-only part of `f`: `b(t)` for a linear path, the leader's velocity otherwise.
    pub fn drift(&self, t: f64) -> Vec3 {
        match self {
            Path::Linear { b, .. } => {
                let mut v = Vec3::zeros();
                for (k, e) in b.iter().enumerate() {
                    v[k] = e.eval(t);
                }
                v
            }
            Path::Leader { points, speed } => leader_velocity(points, *speed, t),
        }
    }

    /// `f(t, y)` given the drift `b = self.drift(t)`: `A y + b` (linear) or `b` (leader).
    #[inline]
    pub fn f(&self, y: &Vec3, drift: &Vec3) -> Vec3 {
        match self {
            Path::Linear { a, .. } => Vec3::new(
                a[0][0] * y.x + a[0][1] * y.y + a[0][2] * y.z + drift.x,
                a[1][0] * y.x + a[1][1] * y.y + a[1][2] * y.z + drift.y,
                a[2][0] * y.x + a[2][1] * y.y + a[2][2] * y.z + drift.z,
            ),
            Path::Leader { .. } => *drift,
        }
    }
}

/// Velocity of a leader that starts at `points[0]` and moves along the polyline at `speed`.
fn leader_velocity(points: &[Vec3], speed: f64, t: f64) -> Vec3 {
    let mut travelled = speed * t;
    for w in points.windows(2) {
        let seg = w[1] - w[0];
        let len = seg.norm();
        if len > 0.0 && travelled < len {
            return seg * (speed / len);
        }
        travelled -= len;
    }
    Vec3::zeros()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn paper_path_38() {
        let p = Path::Linear {
            a: [[-0.1, 0.0, 0.0], [0.0, 0.1, 0.0], [0.0; 3]],
            b: vec![
                TimeExpr::parse("cos(0.4*t)").unwrap(),
                TimeExpr::parse("sin(0.25*t)").unwrap(),
            ],
        };
        let y = Vec3::new(1.0, 2.0, 0.0);
        let f = p.f(&y, &p.drift(1.0));
        assert_eq!(f, Vec3::new(-0.1 + 0.4f64.cos(), 0.2 + 0.25f64.sin(), 0.0));
    }

    #[test]
    fn leader_turns_at_waypoints_and_stops() {
        let p = Path::Leader {
            points: vec![
                Vec3::zeros(),
                Vec3::new(2.0, 0.0, 0.0),
                Vec3::new(2.0, 1.0, 0.0),
            ],
            speed: 1.0,
        };
        assert_eq!(p.drift(1.0), Vec3::new(1.0, 0.0, 0.0));
        assert_eq!(p.drift(2.5), Vec3::new(0.0, 1.0, 0.0));
        assert_eq!(p.drift(3.5), Vec3::zeros());
    }
}
