//! The Foxglove 3D scene (`foxglove.SceneUpdate`, Foxglove's published schema): agents as
//! labelled spheres, obstacles (points as spheres, polygons as line loops, polyhedra as
//! triangle lists), formation edges as a line list and trails of bounded length, all in the
//! frame `world`.
//!
//! Written by hand in protobuf's wire format, each nested message in place and its length
//! put in front of it when it ends: prost computes the length of every nested message once
//! per level above it, and the scene — five levels deep, up to 50 updates per simulated
//! second — cost as much as the state channel (BENCHMARKS.md). The tests hold the bytes to
//! prost's encoding of Foxglove's own types, built the plain way (`reference.rs`).

use hmas_model::obstacle::Outline;
use hmas_model::{Model, Vec3};
use std::collections::VecDeque;

#[cfg(test)]
mod reference;

/// Points kept per agent trail, up to [`TRAIL_POINTS`] in all.
pub const TRAIL_LEN: usize = 100;

/// Trail points kept over all agents: with many agents each trail is shorter, so that a
/// scene update stays bounded (≈ 27 bytes a point: 173 kB of trails at most, where 256 agents
/// with 100 points each would be 690 kB an update). Up to 64 agents keep [`TRAIL_LEN`].
pub const TRAIL_POINTS: usize = 6_400;

/// Trails are sampled, and sent, on every this-many-th update (Foxglove keeps the last
/// `trails` entity until the next replaces it).
pub const TRAIL_EVERY: u64 = 10;

/// A colour: red, green, blue, alpha in [0, 1].
type Rgba = [f64; 4];

const RED: Rgba = [0.8, 0.1, 0.1, 0.9];
const RED_FACES: Rgba = [0.8, 0.1, 0.1, 0.5];
const WHITE: Rgba = [1.0, 1.0, 1.0, 1.0];
const GREY: Rgba = [0.6, 0.6, 0.6, 0.8];

/// `LinePrimitive.Type`.
const LINE_STRIP: u64 = 0;
const LINE_LOOP: u64 = 1;
const LINE_LIST: u64 = 2;

/// A distinct colour per agent.
fn agent_color(i: usize) -> Rgba {
    let palette = [
        (0.12, 0.47, 0.71),
        (1.0, 0.5, 0.05),
        (0.17, 0.63, 0.17),
        (0.84, 0.15, 0.16),
        (0.58, 0.4, 0.74),
        (0.55, 0.34, 0.29),
    ];
    let (r, g, b) = palette[i % palette.len()];
    [r, g, b, 1.0]
}

/// Protobuf fields, appended to a message's bytes; as prost writes them, a scalar equal to its
/// default is left out and a present sub-message is always written.
struct Pb<'a>(&'a mut Vec<u8>);

impl Pb<'_> {
    fn key(&mut self, field: u32, wire: u32) {
        self.varint(u64::from(field << 3 | wire));
    }

    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push(v as u8 | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn uint(&mut self, field: u32, v: u64) {
        if v != 0 {
            self.key(field, 0);
            self.varint(v);
        }
    }

    fn boolean(&mut self, field: u32, v: bool) {
        self.uint(field, v.into());
    }

    fn double(&mut self, field: u32, v: f64) {
        if v != 0.0 {
            self.key(field, 1);
            self.0.extend_from_slice(&v.to_le_bytes());
        }
    }

    fn text(&mut self, field: u32, s: &str) {
        if !s.is_empty() {
            self.key(field, 2);
            self.varint(s.len() as u64);
            self.0.extend_from_slice(s.as_bytes());
        }
    }

    /// A sub-message in field `field`, whose fields `body` writes. Its length goes into a
    /// byte kept for it in front, which suffices below 128 bytes; a longer body is moved up
    /// to make room for the longer varint.
    fn message(&mut self, field: u32, body: impl FnOnce(&mut Pb)) {
        self.key(field, 2);
        let at = self.0.len();
        self.0.push(0);
        body(&mut Pb(self.0));
        let len = self.0.len() - at - 1;
        if len < 0x80 {
            self.0[at] = len as u8;
            return;
        }
        let mut prefix = Vec::with_capacity(4);
        Pb(&mut prefix).varint(len as u64);
        self.0.splice(at..=at, prefix);
    }

    /// A `Vector3` or `Point3` (x, y, z in fields 1 to 3).
    fn xyz(&mut self, field: u32, p: Vec3) {
        self.message(field, |m| {
            m.double(1, p.x);
            m.double(2, p.y);
            m.double(3, p.z);
        });
    }

    fn color(&mut self, field: u32, c: Rgba) {
        self.message(field, |m| {
            for (f, v) in (1..).zip(c) {
                m.double(f, v);
            }
        });
    }

    /// A `Pose` at `p` with the identity orientation.
    fn pose(&mut self, field: u32, p: Vec3) {
        self.message(field, |m| {
            m.xyz(1, p);
            m.message(2, |q| q.double(4, 1.0));
        });
    }

    /// A `SceneEntity` (field 2 of `SceneUpdate`) named `id` at `t_ns` in the frame `world`,
    /// kept until replaced; `body` writes its primitives.
    fn entity(&mut self, id: &str, t_ns: u64, body: impl FnOnce(&mut Pb)) {
        self.message(2, |e| {
            e.message(1, |ts| {
                ts.uint(1, t_ns / 1_000_000_000);
                ts.uint(2, t_ns % 1_000_000_000);
            });
            e.text(2, "world");
            e.text(3, id);
            e.message(4, |_| {});
            body(e);
        });
    }

    /// A `SpherePrimitive` (field 9 of `SceneEntity`) of diameter `d`.
    fn sphere(&mut self, p: Vec3, d: f64, color: Rgba) {
        self.message(9, |s| {
            s.pose(1, p);
            s.xyz(2, Vec3::new(d, d, d));
            s.color(3, color);
        });
    }

    /// A `LinePrimitive` (field 11 of `SceneEntity`).
    fn line(&mut self, kind: u64, points: impl Iterator<Item = Vec3>, thickness: f64, color: Rgba) {
        self.message(11, |l| {
            l.uint(1, kind);
            l.pose(2, Vec3::zeros());
            l.double(3, thickness);
            for p in points {
                l.xyz(5, p);
            }
            l.color(6, color);
        });
    }
}

/// Points kept per trail with `agents` agents: [`TRAIL_LEN`], or fewer so that all trails
/// hold at most [`TRAIL_POINTS`] (two at least, to draw a line).
fn trail_len(agents: usize) -> usize {
    TRAIL_LEN.min(TRAIL_POINTS / agents.max(1)).max(2)
}

/// Builds scene updates; remembers the trails.
pub struct Scene {
    trails: Vec<VecDeque<Vec3>>,
    updates: u64,
}

impl Scene {
    /// A scene for `agents` agents with empty trails.
    pub fn new(agents: usize) -> Self {
        Scene {
            trails: vec![VecDeque::with_capacity(trail_len(agents)); agents],
            updates: 0,
        }
    }

    /// Appends the update for state `x` at time `t` (`t_ns` in ns) in formation `formation`
    /// with coupling matrix `coupling` to `buf`; every [`TRAIL_EVERY`]-th one extends and
    /// carries the trails.
    #[allow(clippy::too_many_arguments)]
    pub fn update(
        &mut self,
        model: &Model,
        x: &[Vec3],
        t: f64,
        t_ns: u64,
        formation: usize,
        coupling: usize,
        buf: &mut Vec<u8>,
    ) {
        let with_trails = self.updates.is_multiple_of(TRAIL_EVERY);
        self.updates += 1;
        let mut pb = Pb(buf);
        pb.entity("agents", t_ns, |e| {
            for (i, p) in x.iter().enumerate() {
                e.sphere(*p, 0.15, agent_color(i));
            }
            for (i, p) in x.iter().enumerate() {
                e.message(13, |text| {
                    text.pose(1, p + Vec3::new(0.0, 0.0, 0.2));
                    text.boolean(2, true);
                    text.double(3, 14.0);
                    text.boolean(4, true);
                    text.color(5, WHITE);
                    text.text(6, itoa::Buffer::new().format(i + 1));
                });
            }
        });
        pb.entity("formation", t_ns, |e| {
            e.line(LINE_LIST, edges(model, x, formation, coupling), 0.01, GREY)
        });
        pb.entity("obstacles", t_ns, |e| obstacles(e, model, t));
        if with_trails {
            let len = trail_len(self.trails.len());
            for (trail, p) in self.trails.iter_mut().zip(x) {
                if trail.len() == len {
                    trail.pop_front();
                }
                trail.push_back(*p);
            }
            pb.entity("trails", t_ns, |e| {
                for (i, trail) in self.trails.iter().enumerate() {
                    e.line(LINE_STRIP, trail.iter().copied(), 0.02, agent_color(i));
                }
            });
        }
    }
}

/// The ends of the formation's edges, two points per edge: pairs in one group that the
/// coupling matrix links.
fn edges<'a>(
    model: &'a Model,
    x: &'a [Vec3],
    formation: usize,
    coupling: usize,
) -> impl Iterator<Item = Vec3> + 'a {
    let q = &model.formations[formation];
    let j = &model.coupling.matrices[coupling];
    (0..x.len())
        .flat_map(move |a| (a + 1..x.len()).map(move |b| (a, b)))
        .filter(move |&(a, b)| q.linked(a, b) && j.get(a, b) != 0.0)
        .flat_map(move |(a, b)| [x[a], x[b]])
}

/// Every obstacle at time `t`: spheres first, then lines, then triangles, as the fields of
/// `SceneEntity` are numbered.
fn obstacles(e: &mut Pb, model: &Model, t: f64) {
    for o in &model.obstacles {
        if let Outline::Point(p) = o.shape.outline() {
            e.sphere(p + o.motion.offset(t), 0.1, RED);
        }
    }
    for o in &model.obstacles {
        if let Outline::Polygon(v) = o.shape.outline() {
            let shift = o.motion.offset(t);
            e.line(LINE_LOOP, v.iter().map(|p| p + shift), 0.03, RED);
        }
    }
    for o in &model.obstacles {
        let outline = o.shape.outline();
        if let Outline::Polyhedron { vertices, .. } = outline {
            let shift = o.motion.offset(t);
            e.message(12, |tri| {
                tri.pose(1, Vec3::zeros());
                for i in outline.triangles().flatten() {
                    tri.xyz(2, vertices[i] + shift);
                }
                tri.color(3, RED_FACES);
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use prost::Message;

    /// Every shipped scenario (2D and 3D; points, polygons, polyhedra, moving obstacles;
    /// formation switches): the hand-written updates, trails included, equal prost's
    /// encoding of Foxglove's types built the plain way, over a stretch of each run.
    #[test]
    fn the_scene_is_what_prost_writes_for_foxglove_types() {
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../scenarios");
        for entry in std::fs::read_dir(dir).unwrap() {
            let path = entry.unwrap().path();
            let text = std::fs::read_to_string(&path).unwrap();
            let Ok(model) = Model::load(&text, &path.display().to_string()) else {
                continue; // a sweep file
            };
            let (mut ours, mut theirs) = (
                Scene::new(model.agents()),
                reference::Scene::new(model.agents()),
            );
            let mut sim = hmas_model::Simulation::new(&model);
            let mut checked = 0;
            while !sim.done() && sim.tick() < 4000 {
                sim.advance(&mut |v| {
                    if v.k % 20 != 0 {
                        return;
                    }
                    let t_ns = crate::nanos(v.t);
                    let (f, c) = (v.mode.formation, v.mode.coupling);
                    let mut buf = Vec::new();
                    ours.update(&model, v.x, v.t, t_ns, f, c, &mut buf);
                    let want = theirs.update(&model, v.x, v.t, t_ns, f, c).encode_to_vec();
                    assert_eq!(buf, want, "{}: tick {}", path.display(), v.k);
                    checked += 1;
                });
            }
            assert!(checked >= 20, "{}", path.display());
        }
    }

    /// With 256 agents the trails are shorter, so an update that carries them stays within
    /// what [`TRAIL_POINTS`] allows however long the run (100 points for each of 256 agents
    /// would be 690 kB); up to 64 agents keep 100 points each.
    #[test]
    fn trails_of_many_agents_keep_an_update_bounded() {
        assert_eq!(
            (trail_len(4), trail_len(64), trail_len(256)),
            (100, 100, 25)
        );
        let (_, model) = hmas_bench::scenario::generate(256, 10).unwrap();
        let mut scene = Scene::new(256);
        let mut largest = 0;
        for k in 0..TRAIL_EVERY * 200 {
            let x: Vec<Vec3> = (0..256)
                .map(|i| Vec3::new(i as f64, k as f64 * 1e-3, 0.0))
                .collect();
            let mut buf = Vec::new();
            scene.update(&model, &x, 0.0, k, 0, 0, &mut buf);
            largest = largest.max(buf.len());
        }
        // The agents' spheres and labels, the ring's edges and 6 400 trail points.
        assert!((200_000..300_000).contains(&largest), "{largest} bytes");
    }
}
