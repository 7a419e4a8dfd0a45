//! What both compiler benches build: a soft-ReLLIF MLP written as ONNX in the exporter's
//! form, with seeded random weights.

use s2act_ir::{DType, Dim};
use s2act_onnx::ModelBuilder;
use s2act_onnx::export::{ScalarPool, SoftRellifExport, write_linear, write_soft_rellif};

/// A seeded xorshift, so the bench needs no random-number crate.
fn uniform(state: &mut u64, scale: f32) -> f32 {
    *state ^= *state << 13;
    *state ^= *state >> 7;
    *state ^= *state << 17;
    ((*state >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * scale
}

/// An ONNX MLP with layer widths `sizes` (soft-ReLLIF between the dense layers).
pub fn mlp(sizes: &[usize]) -> Vec<u8> {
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
    m.to_bytes()
}
