//! Accuracy of compiled-then-simulated networks against the float interpreter, as a function
//! of the window length T: `cargo bench -p s2act-tests --bench accuracy`.
//!
//! For every compilable case in `tests/cases/onnx/` (the 30-64-64-5 actors have random
//! weights), 500 calibration observations and 500 different test observations are drawn
//! uniformly from [−1, 1]; the table gives the fraction of test observations whose argmax
//! matches the float graph's, and the mean and largest |chip − float| relative to the largest
//! |float| output.

#![allow(clippy::print_stdout)] // a bench command prints its table

use s2act_compiler::quantize::QuantOptions;
use s2act_compiler::{CompileOptions, LowerOptions, compile};
use s2act_ir::program::argmax;
use s2act_runtime::Simulator;
use s2act_tests::{random_rows, workspace_root};

const WINDOWS: [u32; 6] = [8, 16, 32, 64, 128, 256];

fn main() {
    let mut cases: Vec<_> = std::fs::read_dir(workspace_root().join("tests/cases/onnx"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "onnx"))
        .collect();
    cases.sort();
    println!("{:<38} {:>4} {:>8} {:>10} {:>10}", "case", "T", "argmax", "mean err", "max err");
    for path in cases {
        let bytes = std::fs::read(&path).unwrap();
        let Ok(graph) = s2act_compiler::import(&bytes) else { continue };
        let ty = &graph[graph.inputs[0]].outputs[0];
        let width: usize = ty.shape.iter().skip(1).map(|d| d.fixed().unwrap()).product();
        let (calibration, test) = (random_rows(500, width, 1), random_rows(500, width, 2));
        let mut shape = vec![test.len()];
        shape.extend(ty.shape.iter().skip(1).map(|d| d.fixed().unwrap()));
        let x = s2act_ir::Tensor::from_f32(shape, test.concat());
        let flat = s2act_compiler::interp::eval(&graph, &[x]).unwrap().remove(0).to_f64_vec();
        let float: Vec<Vec<f32>> =
            flat.chunks(flat.len() / test.len()).map(|r| r.iter().map(|&v| v as f32).collect()).collect();
        let scale = float.iter().flatten().fold(1e-9f64, |m, v| m.max(f64::from(v.abs())));
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        for t in WINDOWS {
            let quant =
                QuantOptions { timesteps: t, calibration: Some(calibration.clone()), ..QuantOptions::default() };
            let compiled = match compile(
                &bytes,
                &CompileOptions {
                    lower: LowerOptions { quant, ..LowerOptions::default() },
                    ..CompileOptions::default()
                },
                |_, _| {},
            ) {
                Ok(c) => c,
                Err(e) => {
                    println!("{name:<38} skipped: {e}");
                    break;
                }
            };
            let mut sim = Simulator::new(&compiled.program).unwrap();
            let (mut agree, mut sum, mut worst, mut n) = (0usize, 0.0f64, 0.0f64, 0usize);
            for (row, want) in test.iter().zip(&float) {
                let got = sim.infer(row).unwrap().outputs;
                let want: Vec<f64> = want.iter().map(|&x| f64::from(x)).collect();
                agree += usize::from(argmax(&got) == argmax(&want));
                for (a, b) in got.iter().zip(&want) {
                    sum += (a - b).abs();
                    worst = worst.max((a - b).abs());
                    n += 1;
                }
            }
            println!(
                "{:<38} {:>4} {:>7.1}% {:>10.4} {:>10.4}",
                name,
                t,
                100.0 * agree as f64 / test.len() as f64,
                sum / n as f64 / scale,
                worst / scale
            );
        }
    }
}
