//! `s2act fidelity` on a small compiled network (the 6-64-64-5 ReLU actor case, rate input,
//! T = 64) with held-out observations: the report's structure, and bounds on what it
//! measures, so a conversion that gets worse fails here.
//!
//! The bounds are today's conversion with some margin. Measured on this test's observations:
//! mean output gain 0.578, relative RMSE 0.197, argmax agreement 100 %, hidden-layer R² 0.958
//! and 0.972. That is issue 13's systematic loss (gain well below 1), and far from
//! its targets (gain 1 ± 0.03, relative RMSE ≤ 0.08): raise the bounds as the conversion
//! improves. (The 30-input soft-ReLLIF case is a poor probe of gain: its outputs barely vary
//! with the input, so chip-on-float slopes there are mostly noise.)

use std::path::PathBuf;
use std::process::{Command, Output};

use serde_json::Value;

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().expect("running the binary")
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
    let o = run(env!("CARGO_BIN_EXE_s2act-compile"), &[model, "--calibration", cal, "-o", program]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let o =
        run(env!("CARGO_BIN_EXE_s2act"), &["fidelity", program, "--model", model, "--observations", held, "--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let r: Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(r["observations"], 100);
    assert_eq!(r["outputs"].as_array().unwrap().len(), 5);
    assert!(r["argmax_agreement"].as_f64().unwrap() >= 0.9, "{r}");
    let (gain, rmse) = (r["mean_gain"].as_f64().unwrap(), r["relative_rmse"].as_f64().unwrap());
    assert!(gain > 0.45 && gain < 1.2, "mean gain {gain}");
    assert!(rmse < 0.3, "relative RMSE {rmse}");
    for out in r["outputs"].as_array().unwrap() {
        assert!(out["gain"].as_f64().unwrap() > 0.3, "{out}");
    }
    let layers = r["layers"].as_array().unwrap();
    let roles: Vec<&str> = layers.iter().map(|l| l["role"].as_str().unwrap()).collect();
    assert_eq!(roles, ["encoder", "hidden", "hidden", "readout"]);
    for hidden in layers.iter().filter(|l| l["role"] == "hidden") {
        assert!(hidden["rate_fit"]["r2"].as_f64().unwrap() > 0.9, "{hidden}");
        assert!(hidden["rate_fit"]["slope"].as_f64().unwrap() > 0.0, "{hidden}");
        assert!(hidden["spikes"]["silent"].as_f64().unwrap() < 0.5, "{hidden}");
    }
    assert!(layers[3]["spikes"].is_null(), "the readout does not spike");
    let text = run(env!("CARGO_BIN_EXE_s2act"), &["fidelity", program, "--model", model, "--observations", held]);
    let text = String::from_utf8_lossy(&text.stdout).into_owned();
    assert!(text.starts_with("100 observations, T = 64: mean output gain"), "{text}");
    let _ = std::fs::remove_dir_all(&dir);
}
