//! Recording cost: the paper-fig3 run (30 000 ticks, every tick recorded) without a recorder,
//! with its messages encoded but not written, with the recorder inline, and with the recorder
//! on its writer thread (what `hmas sim --out` does); plus the writer's throughput in messages
//! and bytes per second.

use criterion::{criterion_group, criterion_main, Criterion, Throughput};
use hmas_format::{Background, Encoded, Encoder, RecordOptions, Recorder};
use hmas_model::{Model, Simulation};
use std::io::Cursor;

const FIG3: &str = include_str!("../../scenarios/paper-fig3.toml");

fn model() -> Model {
    Model::load(FIG3, "paper-fig3.toml").expect("the shipped scenario loads")
}

/// One recorded run into memory; returns (messages, bytes).
fn record_inline(m: &Model) -> (u64, u64) {
    let mut rec = Recorder::new(
        Cursor::new(Vec::with_capacity(16 << 20)),
        "mem".into(),
        m,
        FIG3,
        RecordOptions::default(),
    )
    .unwrap();
    Simulation::new(m).run(|t| rec.tick(t).unwrap());
    let w = rec.finish().unwrap();
    (w.messages, w.bytes)
}

fn record_background(m: &Model, path: &std::path::Path) -> (u64, u64) {
    let mut rec = Background::spawn(
        Recorder::create(path, m, FIG3, RecordOptions::default()).unwrap(),
        4096,
    );
    Simulation::new(m).run(|t| rec.tick(t).unwrap());
    let w = rec.finish().unwrap();
    (w.messages, w.bytes)
}

fn bench(c: &mut Criterion) {
    let m = model();
    let (messages, bytes) = record_inline(&m);
    eprintln!("paper-fig3 recording: {messages} messages, {bytes} bytes per run");
    let path = std::env::temp_dir().join(format!("hmas-bench-{}.mcap", std::process::id()));
    let mut g = c.benchmark_group("fig3_30000_ticks");
    g.sample_size(20);
    g.throughput(Throughput::Elements(m.ticks));
    g.bench_function("sim_only", |b| b.iter(|| Simulation::new(&m).run(|_| {})));
    g.bench_function("sim_plus_encode", |b| {
        b.iter(|| {
            let mut enc = Encoder::new(&m, &RecordOptions::default());
            let mut out = Encoded::default();
            Simulation::new(&m).run(|t| {
                out.clear();
                enc.tick(t, &mut out)
            });
        })
    });
    g.bench_function("sim_plus_writer_thread_to_memory", |b| {
        b.iter(|| {
            let rec = Recorder::new(
                Cursor::new(Vec::with_capacity(16 << 20)),
                "mem".into(),
                &m,
                FIG3,
                RecordOptions::default(),
            )
            .unwrap();
            let mut rec = Background::spawn(rec, 4096);
            Simulation::new(&m).run(|t| rec.tick(t).unwrap());
            rec.finish().unwrap()
        })
    });
    g.bench_function("sim_plus_writer_thread_to_file", |b| {
        b.iter(|| record_background(&m, &path))
    });
    g.finish();
    let mut g = c.benchmark_group("writer");
    g.sample_size(20);
    g.throughput(Throughput::Elements(messages));
    g.bench_function("messages_inline_to_memory", |b| {
        b.iter(|| record_inline(&m))
    });
    g.throughput(Throughput::Bytes(bytes));
    g.bench_function("bytes_inline_to_memory", |b| b.iter(|| record_inline(&m)));
    g.finish();
    let _ = std::fs::remove_file(path);
}

criterion_group!(benches, bench);
criterion_main!(benches);
