//! Back-half benchmarks: quantise, partition and place (and emit the program) for the
//! 30-64-64-5 actor and a 1024-1024-1024-10 MLP (about 2 million synapses).
//! Targets (issue 4): under 5 ms and under 1 s.

use criterion::{Criterion, criterion_group, criterion_main};
use s2act_compiler::emit::emit_program;
use s2act_compiler::onnx::ModelBuilder;
use s2act_compiler::onnx::export::{ScalarPool, SoftRellifExport, write_linear, write_soft_rellif};
use s2act_compiler::partition::partition;
use s2act_compiler::place::{PlaceOptions, place};
use s2act_compiler::quantize::{QuantOptions, quantize};
use s2act_ir::program::{Board, Provenance};
use s2act_ir::{DType, Dim, Graph};

fn uniform(state: &mut u64, scale: f32) -> f32 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    ((*state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
}

fn optimised_mlp(sizes: &[usize]) -> Graph {
    let mut m = ModelBuilder::new("mlp", 18);
    m.input("obs", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(sizes[0])]);
    let mut pool = ScalarPool::default();
    let mut seed = 0x9e37_79b9_7f4a_7c15u64;
    let mut x = "obs".to_string();
    for l in 0..sizes.len() - 1 {
        let (inp, out) = (sizes[l], sizes[l + 1]);
        let w: Vec<f32> = (0..out * inp).map(|_| uniform(&mut seed, 1.0 / (inp as f32).sqrt())).collect();
        let b: Vec<f32> = (0..out).map(|_| uniform(&mut seed, 0.1)).collect();
        x = write_linear(&mut m, &format!("fc{}", l + 1), &x, &w, &b);
        if l + 2 < sizes.len() {
            x = write_soft_rellif(&mut m, &format!("act{}", l + 1), &x, SoftRellifExport::PAPER, &mut pool);
        }
    }
    m.named_node("/Identity", "Identity", &[&x], &["logits"], &[]);
    m.output("logits", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(*sizes.last().unwrap())]);
    s2act_compiler::import_and_optimize(&m.to_bytes(), &Default::default()).unwrap().0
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
    let actor = optimised_mlp(&[30, 64, 64, 5]);
    let big = optimised_mlp(&[1024, 1024, 1024, 10]);
    let mut g = c.benchmark_group("backend");
    g.bench_function("actor-30-64-64-5/quantize+partition+place+emit", |b| b.iter(|| back_half(&actor, &board)));
    g.sample_size(10);
    g.bench_function("mlp-1024-1024-1024-10/quantize+partition+place+emit", |b| b.iter(|| back_half(&big, &board)));
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
