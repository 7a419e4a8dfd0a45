//! Fidelity of compiled-then-simulated networks against the float interpreter, as a function
//! of the window length T and the input encoding: `cargo bench -p s2act-tests --bench
//! accuracy`.
//!
//! For every compilable case in `tests/cases/onnx/` (the 30-64-64-5 actors have random
//! weights), 500 calibration observations and 500 different test observations are drawn
//! uniformly from [−1, 1]. Each case is compiled twice, without and with the closed-loop
//! calibration on the simulator (`s2act_cli::calibrate`), and both programs are measured on
//! the test observations with the fidelity report: mean output gain (least-squares slope of
//! chip on float; 1 is exact), relative RMSE of the outputs, and argmax agreement. Argmax
//! alone is blind to a gain error, which is why the values come first. Arguments filter the
//! cases by name: `cargo bench -p s2act-tests --bench accuracy -- relu`.

#![allow(clippy::print_stdout)] // a bench command prints its table

use s2act_cli::calibrate::calibrate;
use s2act_cli::fidelity::measure;
use s2act_compiler::LowerOptions;
use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_tests::{random_rows, workspace_root};

const WINDOWS: [u32; 4] = [32, 64, 128, 256];

fn main() {
    let mut cases: Vec<_> = std::fs::read_dir(workspace_root().join("tests/cases/onnx"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "onnx"))
        .collect();
    cases.sort();
    // Arguments that are not flags filter the cases by name (`-- relu` runs the ReLU cases).
    let filters: Vec<String> = std::env::args().skip(1).filter(|a| !a.starts_with('-')).collect();
    cases.retain(|p| {
        let name = p.file_stem().unwrap().to_string_lossy();
        filters.is_empty() || filters.iter().any(|f| name.contains(f.as_str()))
    });
    println!(
        "{:<38} {:>5} {:>4} | {:>6} {:>7} {:>7} | {:>6} {:>7} {:>7}",
        "case", "input", "T", "gain", "RMSE", "argmax", "gain", "RMSE", "argmax"
    );
    println!("{:<49} | {:^22} | {:^22}", "", "uncorrected", "calibrated on chip");
    for path in cases {
        let bytes = std::fs::read(&path).unwrap();
        let Ok(graph) = s2act_compiler::import(&bytes) else { continue };
        let ty = &graph[graph.inputs[0]].outputs[0];
        let width: usize = ty.shape.iter().skip(1).map(|d| d.fixed().unwrap()).product();
        let (calibration, test) = (random_rows(500, width, 1), random_rows(500, width, 2));
        let name = path.file_stem().unwrap().to_string_lossy().into_owned();
        'encodings: for encoding in InputEncoding::ALL {
            for t in WINDOWS {
                let quant = QuantOptions {
                    timesteps: t,
                    input_encoding: encoding,
                    calibration: Some(calibration.clone()),
                    ..QuantOptions::default()
                };
                let options = LowerOptions { quant, ..LowerOptions::default() };
                let plain = match s2act_compiler::lower(&graph, &options) {
                    Ok(c) => c,
                    Err(e) => {
                        println!("{name:<38} {encoding:>5} skipped: {e}");
                        break 'encodings;
                    }
                };
                let calibrated = calibrate(&graph, &options, &calibration).unwrap();
                let a = measure(&plain.program, &graph, &test).unwrap();
                let b = measure(&calibrated.lowered.program, &graph, &test).unwrap();
                let agree = |r: &s2act_cli::fidelity::FidelityReport| {
                    r.argmax_agreement.map_or("–".into(), |x| format!("{:.1}%", 100.0 * x))
                };
                println!(
                    "{name:<38} {encoding:>5} {t:>4} | {:>6.3} {:>7.3} {:>7} | {:>6.3} {:>7.3} {:>7}",
                    a.mean_gain,
                    a.relative_rmse,
                    agree(&a),
                    b.mean_gain,
                    b.relative_rmse,
                    agree(&b)
                );
            }
        }
    }
}
