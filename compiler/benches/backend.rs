//! Back-half benchmarks: quantize, partition and place (and emit the program) for the
//! 30-64-64-5 actor and a 1024-1024-1024-10 MLP (about 2 million synapses).
//! Targets (issue 4): under 5 ms and under 1 s.

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use s2act_compiler::emit::emit_program;
use s2act_compiler::partition::partition;
use s2act_compiler::place::{PlaceOptions, place};
use s2act_compiler::quantize::{QuantOptions, quantize};
use s2act_ir::Graph;
use s2act_ir::program::{Board, Provenance};

fn optimized_mlp(sizes: &[usize]) -> Graph {
    s2act_compiler::import(&common::mlp(sizes)).unwrap()
}

fn back_half(g: &Graph, board: &Board) {
    let (mut q, _) = quantize(g, &QuantOptions::default()).unwrap();
    partition(&mut q).unwrap();
    place(&mut q, &PlaceOptions { board: board.clone(), packing: true }).unwrap();
    let provenance = Provenance {
        model_sha256: String::new(),
        model_name: "bench".into(),
        compiler: "bench".into(),
        options: Default::default(),
    };
    std::hint::black_box(emit_program(&q, board, provenance, None).unwrap());
}

fn bench(c: &mut Criterion) {
    let board = Board::preset("kapoho-bay").unwrap();
    let actor = optimized_mlp(&[30, 64, 64, 5]);
    let big = optimized_mlp(&[1024, 1024, 1024, 10]);
    let mut g = c.benchmark_group("backend");
    g.bench_function("actor-30-64-64-5/quantize+partition+place+emit", |b| b.iter(|| back_half(&actor, &board)));
    g.sample_size(10);
    g.bench_function("mlp-1024-1024-1024-10/quantize+partition+place+emit", |b| b.iter(|| back_half(&big, &board)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
