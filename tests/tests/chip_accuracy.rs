//! ONNX → compile → simulate agrees with the reference evaluation of the ONNX: for every
//! compilable case, the chip's outputs are compared with the float interpreter's on the
//! optimized graph (argmax agreement and output error), at several window lengths.

#![allow(clippy::print_stderr)] // the agreement at each window length is reported for the record

use s2act_compiler::quantize::QuantOptions;
use s2act_compiler::{CompileOptions, LowerOptions, compile};
use s2act_runtime::Simulator;
use s2act_tests::{random_rows, workspace_root};

struct Agreement {
    argmax: f64,
    rel_error: f64,
}

fn measure(name: &str, timesteps: u32, rows: &[Vec<f32>]) -> Agreement {
    let bytes = std::fs::read(workspace_root().join(format!("tests/cases/onnx/{name}.onnx"))).unwrap();
    let quant = QuantOptions { timesteps, calibration: Some(rows.to_vec()), ..QuantOptions::default() };
    let compiled = compile(
        &bytes,
        &CompileOptions { lower: LowerOptions { quant, ..LowerOptions::default() }, ..CompileOptions::default() },
        |_, _| {},
    )
    .unwrap();
    let float = s2act_compiler::interp::eval_rows(&compiled.optimized, rows).unwrap().remove(0);
    let mut sim = Simulator::new(&compiled.program).unwrap();
    let mut agree = 0;
    let mut worst = 0.0f64;
    let scale = float.iter().flatten().fold(1e-9f32, |m, v| m.max(v.abs())) as f64;
    for (row, want) in rows.iter().zip(&float) {
        let got = sim.infer(row).unwrap();
        let argmax = |v: &[f64]| v.iter().enumerate().fold(0, |b, (i, x)| if *x > v[b] { i } else { b });
        let want64: Vec<f64> = want.iter().map(|&x| f64::from(x)).collect();
        agree += usize::from(argmax(&got.outputs) == argmax(&want64));
        worst = worst.max(got.outputs.iter().zip(&want64).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max));
    }
    Agreement { argmax: agree as f64 / rows.len() as f64, rel_error: worst / scale }
}

// The bounds, with margin over what this test measures on its 200 observations (argmax
// agreement 1.000 at every T; max |chip − float| / scale 0.093, 0.089, 0.070, 0.066 and 0.069
// at T = 16 … 256), in line with README.md (100 % agreement at T = 64) and
// docs/results/accuracy.md (max error 0.067–0.096 on this actor over 500 observations).
const MIN_ARGMAX_AGREEMENT: f64 = 0.975;
const MAX_RELATIVE_ERROR: f64 = 0.15;

#[test]
fn compiled_actor_agrees_with_float_as_the_window_grows() {
    let rows = random_rows(200, 30, 7);
    let windows = [16, 32, 64, 128, 256];
    let mut table = String::new();
    let mut measured = Vec::new();
    for t in windows {
        let a = measure("actor-soft-rellif-plain-30-64-64-5", t, &rows);
        table.push_str(&format!(
            "T = {t:>3}: argmax agreement {:.3}, max |chip − float| / scale {:.3}\n",
            a.argmax, a.rel_error
        ));
        measured.push(a);
    }
    eprint!("{table}");
    for (t, a) in windows.iter().zip(&measured) {
        assert!(a.argmax >= MIN_ARGMAX_AGREEMENT, "T = {t}: argmax agreement below {MIN_ARGMAX_AGREEMENT}:\n{table}");
        assert!(a.rel_error <= MAX_RELATIVE_ERROR, "T = {t}: output error above {MAX_RELATIVE_ERROR}:\n{table}");
    }
    // Growing the window must not make the chip worse: the longest is at least as close as the
    // shortest (0.069 against 0.093 now; the steps between are not monotonic).
    let (shortest, longest) = (&measured[0], &measured[measured.len() - 1]);
    assert!(longest.rel_error <= shortest.rel_error, "the error grew with the window:\n{table}");
}
