//! Simulator throughput (BENCHMARKS.md, "Simulator"): simulated ticks per second,
//! single-threaded, for paper-fig3 (N = 4) and for generated scenarios with N = 16, 64, 256
//! agents (random starts from a fixed seed, one formation on a grid, the path (38), two point
//! obstacles with avoidance on), under a ring and under a complete coupling graph.
//!
//! Groups:
//! - `ticks`: whole ticks through [`Simulation::advance`] (metrics, controls, coordinator,
//!   plant); throughput in ticks. ns per agent pair = 1e9 / (ticks/s · N(N−1)/2).
//! - `controls`: the all-pairs control [`controls`] alone, at the start of a run (spread out)
//!   and near the formation, complete and ring coupling; throughput in agent pairs.
//! - `phi`: the law's φ over a chunk of 128 squared distances, one call of the library's `exp`
//!   at a time (`library`, [`Law::phi`]) against the pair loop's (`inline`, [`Law::phi_each`]),
//!   which gives the same bits; throughput in φ values.
//!
//! Run with `cargo bench -p hmas-model --bench sim`.

use criterion::{
    criterion_group, criterion_main, BatchSize, BenchmarkId, Criterion, SamplingMode, Throughput,
};
use hmas_model::law::Law;
use hmas_model::sim::{controls, AgentControl};
use hmas_model::{Model, Simulation, Vec3};
use rand::rngs::StdRng;
use rand::{Rng, SeedableRng};
use std::fmt::Write as _;
use std::hint::black_box;
use std::time::Duration;

const FIG3: &str = include_str!("../../scenarios/paper-fig3.toml");

/// The coupling graph of a generated scenario.
#[derive(Clone, Copy)]
enum Graph {
    /// `J_{i,i±1} = 0.3` (indices mod N).
    Ring,
    /// `J_ij = 0.3` for every i ≠ j.
    Complete,
}

impl Graph {
    fn name(self) -> &'static str {
        match self {
            Graph::Ring => "ring",
            Graph::Complete => "complete",
        }
    }

    fn linked(self, n: usize, i: usize, j: usize) -> bool {
        match self {
            Graph::Ring => i != j && ((i + 1) % n == j || (j + 1) % n == i),
            Graph::Complete => i != j,
        }
    }
}

/// Ticks per measured iteration, so that one iteration takes a few milliseconds.
fn ticks_per_iter(n: usize) -> u64 {
    match n {
        0..=16 => 1000,
        17..=64 => 100,
        _ => 10,
    }
}

/// A planar scenario with `n` agents: a square grid formation of spacing 0.5, random starts
/// (seed 2013) uniform in a square 1.5 times the grid's side around its centre, the path
/// (38), two point obstacles, avoidance on, one group of all agents, and `graph` as the only
/// coupling matrix. dt sits below half the stability bound of the complete formation term
/// (2 / (N φ(0))); it does not change the cost of a tick.
fn scenario(n: usize, graph: Graph) -> String {
    let side = (n as f64).sqrt().ceil() as usize;
    let spacing = 0.5;
    let (centre, half) = (
        0.5 * spacing * (side - 1) as f64,
        0.75 * spacing * side as f64,
    );
    let mut rng = StdRng::seed_from_u64(2013);
    let dt = 1.0 / (n as f64 * 200.0);
    let ticks = ticks_per_iter(n) * 4;
    let mut s = String::new();
    writeln!(s, "name = \"bench-n{n}-{}\"", graph.name()).unwrap();
    writeln!(
        s,
        "dim = 2\ndt = {dt:e}\nduration = {:e}",
        dt * ticks as f64
    )
    .unwrap();
    for _ in 0..n {
        let (x, y): (f64, f64) = (rng.random_range(-half..half), rng.random_range(-half..half));
        let (x, y) = (centre + x, centre + y);
        writeln!(s, "[[agents]]\nposition = [{x}, {y}]").unwrap();
    }
    s.push_str(
        "[paths.main]\na = [[-0.1, 0.0], [0.0, 0.1]]\nb = [\"cos(0.4*t)\", \"sin(0.25*t)\"]\n",
    );
    s.push_str("[coupling]\nvariant = \"relative-position\"\n");
    s.push_str("switching = { period = 1.0, sequence = [\"J\"] }\n[coupling.matrices]\nJ = [\n");
    for i in 0..n {
        let degree = (0..n).filter(|&j| graph.linked(n, i, j)).count();
        let row: Vec<String> = (0..n)
            .map(|j| match () {
                _ if i == j => format!("{}", -0.3 * degree as f64),
                _ if graph.linked(n, i, j) => "0.3".to_string(),
                _ => "0.0".to_string(),
            })
            .collect();
        writeln!(s, "  [{}],", row.join(", ")).unwrap();
    }
    s.push_str("]\n[avoidance]\nenabled = true\nrho = 0.5\ndelta = 3.0\n");
    s.push_str("[[obstacles]]\nkind = \"point\"\nposition = [2.5, 5.0]\n");
    s.push_str("[[obstacles]]\nkind = \"point\"\nposition = [-0.82, 15.9]\n");
    s.push_str("[formations.grid]\noffsets = [\n");
    for k in 0..n {
        let (gx, gy) = ((k % side) as f64 * spacing, (k / side) as f64 * spacing);
        writeln!(s, "  [{gx}, {gy}],").unwrap();
    }
    s.push_str("]\n[automaton]\ninitial = \"grid\"\n");
    s
}

fn load(n: usize, graph: Graph) -> Model {
    let name = format!("bench-n{n}-{}", graph.name());
    Model::load(&scenario(n, graph), &name).unwrap_or_else(|e| panic!("{e}"))
}

fn pairs(n: usize) -> u64 {
    (n * (n - 1) / 2) as u64
}

/// paper-fig3: the whole 30 s run (30 000 ticks and the final state), as `hmas sim` does it.
fn fig3(c: &mut Criterion) {
    let m = Model::load(FIG3, "paper-fig3.toml").unwrap();
    let mut g = c.benchmark_group("ticks");
    g.sampling_mode(SamplingMode::Flat)
        .sample_size(20)
        .measurement_time(Duration::from_secs(6));
    g.throughput(Throughput::Elements(m.ticks));
    g.bench_function("paper-fig3/full-run", |b| {
        b.iter(|| black_box(Simulation::new(black_box(&m)).run(|_| {})))
    });
    g.finish();
}

/// Generated scenarios: a fixed number of whole ticks from the initial state.
fn generated(c: &mut Criterion) {
    let mut g = c.benchmark_group("ticks");
    g.sample_size(20).measurement_time(Duration::from_secs(4));
    for n in [16, 64, 256] {
        for graph in [Graph::Ring, Graph::Complete] {
            let m = load(n, graph);
            let ticks = ticks_per_iter(n);
            g.throughput(Throughput::Elements(ticks));
            let id = BenchmarkId::new(
                format!("n{n}-{}", graph.name()),
                format!("{} pairs", pairs(n)),
            );
            g.bench_with_input(id, &m, |b, m| {
                b.iter_batched_ref(
                    || Simulation::new(m),
                    |sim| {
                        for _ in 0..ticks {
                            sim.advance(&mut |_| {});
                        }
                    },
                    BatchSize::SmallInput,
                )
            });
        }
    }
    g.finish();
}

/// The all-pairs control alone, on the initial (random) state of the generated scenarios,
/// and, for N = 256, on a state near the formation (every agent within 0.1 of its grid
/// point, as after convergence), where every pair needs both exponentials of φ.
fn all_controls(c: &mut Criterion) {
    let mut g = c.benchmark_group("controls");
    g.sample_size(20).measurement_time(Duration::from_secs(2));
    let mut rng = StdRng::seed_from_u64(37);
    let cases = [
        (16, false, Graph::Complete),
        (64, false, Graph::Complete),
        (256, false, Graph::Complete),
        (256, true, Graph::Complete),
        (256, true, Graph::Ring),
    ];
    for (n, near, graph) in cases {
        let m = load(n, graph);
        let x: Vec<Vec3> = if near {
            let jitter = |rng: &mut StdRng| rng.random_range(-0.1..0.1);
            m.formations[0]
                .offsets
                .iter()
                .map(|p| p + Vec3::new(jitter(&mut rng), jitter(&mut rng), 0.0))
                .collect()
        } else {
            m.x0.clone()
        };
        let mut out = vec![AgentControl::default(); n];
        g.throughput(Throughput::Elements(pairs(n)));
        let name = format!("n{n}-{}{}", graph.name(), if near { "-near" } else { "" });
        g.bench_function(BenchmarkId::new(name, format!("{} pairs", pairs(n))), |b| {
            b.iter(|| {
                controls(&m, black_box(&x), 0.0, 0, 0, &mut out);
                black_box(&out);
            })
        });
    }
    g.finish();
}

/// φ of the paper's law over 128 squared distances: near the formation (s up to 1, both
/// exponentials count) and spread out (s up to 100, most repulsions skipped).
fn phi(c: &mut Criterion) {
    let mut g = c.benchmark_group("phi");
    g.sample_size(20).measurement_time(Duration::from_secs(2));
    g.throughput(Throughput::Elements(128));
    let law = Law::paper();
    let mut rng = StdRng::seed_from_u64(5);
    for (name, top) in [("near", 1.0), ("spread", 100.0)] {
        let s: Vec<f64> = (0..128).map(|_| rng.random_range(0.0..top)).collect();
        let mut out = s.clone();
        g.bench_function(BenchmarkId::new("library", name), |b| {
            b.iter(|| {
                for (o, &v) in out.iter_mut().zip(black_box(&s)) {
                    *o = law.phi(v);
                }
                black_box(&out);
            })
        });
        g.bench_function(BenchmarkId::new("inline", name), |b| {
            b.iter(|| {
                out.copy_from_slice(black_box(&s));
                law.phi_each(&mut out);
                black_box(&out);
            })
        });
    }
    g.finish();
}

criterion_group!(benches, fig3, generated, all_controls, phi);
criterion_main!(benches);
