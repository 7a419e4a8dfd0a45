//! Quantization of real cases: the quantized graph verifies, its dequantized evaluation stays
//! close to the optimized graph, and the report's numbers are consistent.

use s2act_compiler::quantize::{InputEncoding, QuantOptions, quantize};

fn optimized(name: &str) -> s2act_ir::Graph {
    let path = format!("{}/../tests/cases/onnx/{name}.onnx", env!("CARGO_MANIFEST_DIR"));
    s2act_compiler::import(&std::fs::read(path).unwrap()).unwrap()
}

fn rows(n: usize, width: usize) -> Vec<Vec<f32>> {
    let mut s = 12345u64;
    (0..n)
        .map(|_| {
            (0..width)
                .map(|_| {
                    s = s.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
                    ((s >> 40) as f32 / (1u64 << 24) as f32) * 2.0 - 1.0
                })
                .collect()
        })
        .collect()
}

#[test]
fn actor_quantizes_with_calibration() {
    let g = optimized("actor-soft-rellif-plain-30-64-64-5");
    let options = QuantOptions { calibration: Some(rows(500, 30)), ..QuantOptions::default() };
    let (q, report) = quantize(&g, &options).unwrap();
    s2act_ir::verify(&q).unwrap();
    assert!(report.relative_output_error < 0.05, "{}", serde_json::to_string_pretty(&report).unwrap());
}

#[test]
fn bias_encoding_and_no_calibration_also_quantize() {
    let g = optimized("actor-relu-6-64-64-5");
    for encoding in [InputEncoding::Rate, InputEncoding::Bias] {
        let (q, report) = quantize(&g, &QuantOptions { input_encoding: encoding, ..QuantOptions::default() }).unwrap();
        s2act_ir::verify(&q).unwrap();
        // Without calibration the scales come from the weights alone; the error stays bounded.
        assert!(
            report.relative_output_error.is_finite() && report.relative_output_error < 0.25,
            "{encoding:?}: error {:.3e} ({:.3e} relative)",
            report.max_output_error,
            report.relative_output_error
        );
    }
}
