//! Back-half benchmarks: quantize, partition and place (and emit the program) for the
//! 30-64-64-5 actor and a 1024-1024-1024-10 MLP (about 2 million synapses), with the default
//! host spike input and with on-chip rate input (whose encoder is one more chip layer).
//! Targets (issue 4): under 5 ms and under 1 s.

mod common;

use criterion::{Criterion, criterion_group, criterion_main};
use s2act_compiler::emit::emit_program;
use s2act_compiler::partition::partition;
use s2act_compiler::place::{PlaceOptions, place};
use s2act_compiler::quantize::{InputEncoding, QuantOptions, quantize};
use s2act_ir::Graph;
use s2act_ir::program::{Board, Provenance};

fn optimized_mlp(sizes: &[usize]) -> Graph {
    s2act_compiler::import(&common::mlp(sizes)).unwrap()
}

fn back_half(g: &Graph, board: &Board, input_encoding: InputEncoding) {
    let (mut q, _) = quantize(g, &QuantOptions { input_encoding, ..QuantOptions::default() }).unwrap();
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
    for enc in [InputEncoding::Spike, InputEncoding::Rate] {
        let name = format!("actor-30-64-64-5/{enc}-input/quantize+partition+place+emit");
        g.bench_function(name, |b| b.iter(|| back_half(&actor, &board, enc)));
    }
    g.sample_size(10);
    for enc in [InputEncoding::Spike, InputEncoding::Rate] {
        let name = format!("mlp-1024-1024-1024-10/{enc}-input/quantize+partition+place+emit");
        g.bench_function(name, |b| b.iter(|| back_half(&big, &board, enc)));
    }
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
