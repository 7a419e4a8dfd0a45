//! Front-half benchmarks: ONNX import plus the optimization pipeline, for the 30-64-64-5
//! actor (soft-ReLLIF, plain form) and a 1024-1024-1024-10 MLP (soft-ReLLIF, safe form).
//! Targets (issue 3): under 5 ms and under 200 ms.

use criterion::{Criterion, criterion_group, criterion_main};
mod common;

use common::mlp;
use s2act_compiler::onnx::import_onnx;
use s2act_compiler::{OptimizeOptions, import_with};

fn bench(c: &mut Criterion) {
    let actor_path =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/cases/onnx/actor-soft-rellif-plain-30-64-64-5.onnx");
    let actor = std::fs::read(actor_path).expect("the actor case file");
    let big = mlp(&[1024, 1024, 1024, 10]);
    let opts = OptimizeOptions::default();
    let mut g = c.benchmark_group("frontend");
    g.bench_function("actor-30-64-64-5/import+optimize", |b| b.iter(|| import_with(&actor, &opts, |_, _| {}).unwrap()));
    g.bench_function("actor-30-64-64-5/import", |b| b.iter(|| import_onnx(&actor).unwrap()));
    g.sample_size(10);
    g.bench_function("mlp-1024-1024-1024-10/import+optimize", |b| {
        b.iter(|| import_with(&big, &opts, |_, _| {}).unwrap())
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
