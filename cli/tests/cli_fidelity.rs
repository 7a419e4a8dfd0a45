//! `s2act fidelity` on a small compiled network (the 6-64-64-5 ReLU actor case, T = 64)
//! with held-out observations: the report's structure, and bounds on what it measures, so a
//! conversion that gets worse fails here.
//!
//! The bounds are today's conversion with some margin. Measured on this test's observations
//! with the closed-loop calibration and the per-value input scale (the defaults): rate input,
//! mean output gain 0.981 and relative RMSE 0.075; bias input 1.004 and 0.073; argmax
//! agreement 100 %. Without the calibration (`--no-chip-calibration`) the gain is 0.565 and
//! the relative RMSE 0.195 (bias input 0.736 and 0.192), issue 13's
//! systematic loss. (The 30-input soft-ReLLIF case is a poor probe of gain: its outputs barely
//! vary with the input, so chip-on-float slopes there are mostly noise.)

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().expect("running the binary")
}

/// Runs `s2act-compile` with `args`, asserting success; returns its standard error.
fn compile(args: &[&str]) -> String {
    let o = run(env!("CARGO_BIN_EXE_s2act-compile"), args);
    let stderr = String::from_utf8_lossy(&o.stderr).into_owned();
    assert!(o.status.success(), "{stderr}");
    stderr
}

/// `s2act fidelity PROGRAM --model MODEL --observations OBS --json`, asserting success.
fn fidelity_json(program: &str, model: &str, observations: &str) -> Value {
    let o = run(
        env!("CARGO_BIN_EXE_s2act"),
        &["fidelity", program, "--model", model, "--observations", observations, "--json"],
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    serde_json::from_slice(&o.stdout).unwrap()
}

/// `n` observations of 6 values uniform in [−1, 1] from a fixed linear congruential stream.
fn observations(n: usize, seed: u64) -> String {
    let mut state = seed;
    let mut next = move || {
        state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
        (state >> 11) as f64 / (1u64 << 53) as f64 * 2.0 - 1.0
    };
    let rows: Vec<Vec<f64>> = (0..n).map(|_| (0..6).map(|_| next()).collect()).collect();
    serde_json::to_string(&rows).unwrap()
}

#[test]
fn fidelity_report_of_a_small_network_stays_within_its_bounds() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-fidelity-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cal, held, program) = (dir.join("cal.json"), dir.join("held.json"), dir.join("actor.program.json"));
    std::fs::write(&cal, observations(256, 1)).unwrap();
    std::fs::write(&held, observations(100, 2)).unwrap();
    let model = root().join("tests/cases/onnx/actor-relu-6-64-64-5.onnx");
    let (model, cal, held, program) =
        (model.to_str().unwrap(), cal.to_str().unwrap(), held.to_str().unwrap(), program.to_str().unwrap());
    let stderr = compile(&[model, "--calibration", cal, "-o", program]);
    assert!(stderr.contains("chip error on 51 held-out calibration observations: gain"), "{stderr}");
    let r = fidelity_json(program, model, held);
    assert_eq!(r["observations"], 100);
    assert_eq!(r["outputs"].as_array().unwrap().len(), 5);
    assert!(r["argmax_agreement"].as_f64().unwrap() >= 0.9, "{r}");
    let (gain, rmse) = (r["mean_gain"].as_f64().unwrap(), r["relative_rmse"].as_f64().unwrap());
    assert!((gain - 1.0).abs() < 0.06, "mean gain {gain}");
    assert!(rmse < 0.1, "relative RMSE {rmse}");
    for out in r["outputs"].as_array().unwrap() {
        assert!((out["gain"].as_f64().unwrap() - 1.0).abs() < 0.12, "{out}");
    }
    let layers = r["layers"].as_array().unwrap();
    let roles: Vec<&str> = layers.iter().map(|l| l["role"].as_str().unwrap()).collect();
    // The default input is host spikes: the encoder is on the host, not a chip layer.
    assert_eq!(roles, ["hidden", "hidden", "readout"]);
    for hidden in layers.iter().filter(|l| l["role"] == "hidden") {
        assert!(hidden["rate_fit"]["r2"].as_f64().unwrap() > 0.95, "{hidden}");
        assert!(hidden["rate_fit"]["slope"].as_f64().unwrap() > 0.0, "{hidden}");
        assert!(hidden["spikes"]["silent"].as_f64().unwrap() < 0.5, "{hidden}");
    }
    assert!(layers[2]["spikes"].is_null(), "the readout does not spike");
    let text = run(env!("CARGO_BIN_EXE_s2act"), &["fidelity", program, "--model", model, "--observations", held]);
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    assert!(text.starts_with("100 observations, T = 64: mean output gain"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// Without a calibration set the compiler calibrates on observations spread over the declared
/// input range, so the program tracks the float model there instead of being silent (before,
/// every output equaled the readout bias).
#[test]
fn without_calibration_the_program_tracks_the_float_model_over_the_input_range() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-fidelity-nocal-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (held, program) = (dir.join("held.json"), dir.join("actor.program.json"));
    std::fs::write(&held, observations(100, 3)).unwrap();
    let model = root().join("tests/cases/onnx/actor-relu-6-64-64-5.onnx");
    let (model, held, program) = (model.to_str().unwrap(), held.to_str().unwrap(), program.to_str().unwrap());
    let stderr = compile(&[model, "--input-encoding", "bias", "-o", program]);
    assert!(stderr.contains("no --calibration"), "the user is told where the scales come from: {stderr}");
    let r = fidelity_json(program, model, held);
    let (gain, rmse) = (r["mean_gain"].as_f64().unwrap(), r["relative_rmse"].as_f64().unwrap());
    assert!((gain - 1.0).abs() < 0.1, "mean gain {gain}");
    assert!(rmse < 0.15, "relative RMSE {rmse}");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A model whose input is not flat (`[N, 2, 3]`, flattened inside the model) is calibrated
/// and measured with each observation reshaped to the model's input.
#[test]
fn models_with_a_shaped_input_are_calibrated_and_measured() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-fidelity-shaped-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cal, program) = (dir.join("cal.json"), dir.join("p.program.json"));
    std::fs::write(&cal, observations(100, 4)).unwrap();
    let model = root().join("tests/cases/onnx/py-flatten-reshape-opset13.onnx");
    let (model, cal, program) = (model.to_str().unwrap(), cal.to_str().unwrap(), program.to_str().unwrap());
    let stderr = compile(&[model, "--calibration", cal, "-o", program]);
    assert!(stderr.contains("chip error on 20 held-out calibration observations"), "{stderr}");
    let r = fidelity_json(program, model, cal);
    assert_eq!(r["observations"], 100);
    let _ = std::fs::remove_dir_all(&dir);
}

/// `--input-scale per-value` records the host's factors in the program (format version 2)
/// and the chip still tracks the float model: the first layer takes the inverse factors.
#[test]
fn a_per_value_input_scale_is_applied_on_the_host() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-fidelity-scale-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let (cal, held, program) = (dir.join("cal.json"), dir.join("held.json"), dir.join("p.program.json"));
    // Value 0 spans ±1, the others a tenth of that.
    let shrink = |text: String| -> String {
        let mut rows: Vec<Vec<f64>> = serde_json::from_str(&text).unwrap();
        for r in &mut rows {
            for v in r.iter_mut().skip(1) {
                *v *= 0.1;
            }
        }
        serde_json::to_string(&rows).unwrap()
    };
    std::fs::write(&cal, shrink(observations(256, 1))).unwrap();
    std::fs::write(&held, shrink(observations(100, 2))).unwrap();
    let model = root().join("tests/cases/onnx/actor-relu-6-64-64-5.onnx");
    let (model, cal, held, program) =
        (model.to_str().unwrap(), cal.to_str().unwrap(), held.to_str().unwrap(), program.to_str().unwrap());
    compile(&[model, "--calibration", cal, "--input-scale", "per-value", "-o", program]);
    let p: Value = serde_json::from_str(&std::fs::read_to_string(program).unwrap()).unwrap();
    assert_eq!(p["format_version"], 2);
    let scale: Vec<f64> = p["inputs"][0]["scale"].as_array().unwrap().iter().map(|v| v.as_f64().unwrap()).collect();
    assert_eq!(scale.len(), 6);
    assert!(scale[0] < 1.1 && scale[1..].iter().all(|&s| s > 9.0), "{scale:?}");
    let r = fidelity_json(program, model, held);
    // Measured: 0.081 (0.095 with the global scale). Without the host's factors the first
    // layer would read values ten times too large. (The outputs vary little with these small
    // inputs, so their gain is too noisy to bound.)
    let rmse = r["relative_rmse"].as_f64().unwrap();
    assert!(rmse < 0.15, "relative RMSE {rmse}");
    let _ = std::fs::remove_dir_all(&dir);
}
