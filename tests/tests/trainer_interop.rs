//! Interop check of the trainer's ONNX export against a runtime we did not write: actors
//! trained for a few iterations (soft-ReLLIF with folded observation normalization on parking,
//! ReLU and tanh on capture-the-flag) pass `onnx.checker`, and onnxruntime gives the trainer's
//! own (burn) forward outputs within 1e-5 of the output scale.

use std::ops::ControlFlow;
use std::path::PathBuf;

use s2act_envs::Scenario;
use s2act_tests::interop::run_script;
use s2act_tests::workspace_root;
use s2act_trainer::config::{ActivationKind, ConfigPatch};
use s2act_trainer::model::{NetShape, actor_forward};
use s2act_trainer::run::{RunOptions, train};

fn trained(
    env: Scenario,
    activation: ActivationKind,
) -> (PathBuf, NetShape, Vec<s2act_trainer::model::NamedParam>, Vec<Vec<f32>>) {
    let dir = workspace_root().join(format!("target/interop/trainer-{}-{}", env.name(), activation.name()));
    let _ = std::fs::remove_dir_all(&dir);
    let config = ConfigPatch {
        env: Some(env),
        seed: Some(21),
        total_timesteps: Some(3 * 256),
        num_envs: Some(2),
        num_steps: Some(128),
        num_minibatches: Some(4),
        update_epochs: Some(2),
        activation: Some(activation),
        calibration_size: Some(64),
        ..Default::default()
    }
    .resolve()
    .unwrap();
    let summary = train(&config, &dir, &RunOptions::default(), &mut |_| ControlFlow::Continue(())).unwrap();
    let calib: Vec<Vec<f32>> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("calibration.json")).unwrap()).unwrap();
    let obs_dim = calib[0].len();
    let n_outputs = summary.params.iter().find(|p| p.name == "actor.head.bias").unwrap().values.len();
    let shape = NetShape { obs_dim, hidden: vec![64, 64], n_outputs, gaussian: env == Scenario::Parking, popsan: None };
    (dir, shape, summary.params, calib)
}

#[test]
fn onnxruntime_reproduces_the_trainers_forward() {
    let cases = [
        (Scenario::Parking, ActivationKind::SoftRellif),
        (Scenario::Ctf1v1, ActivationKind::SoftRellif),
        (Scenario::Ctf2v2, ActivationKind::Relu),
        (Scenario::Ctf1v1, ActivationKind::Tanh),
    ];
    let mut requests = String::new();
    let mut expected = Vec::new();
    for (env, activation) in cases {
        let (dir, shape, params, calib) = trained(env, activation);
        let model = dir.join("actor.onnx");
        let checkpoint: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap()).unwrap();
        let act = match activation {
            ActivationKind::SoftRellif => s2act_trainer::activation::Activation::SoftRellif(Default::default()),
            ActivationKind::Relu => s2act_trainer::activation::Activation::Relu,
            ActivationKind::Tanh => s2act_trainer::activation::Activation::Tanh,
        };
        // The trainer acts on normalized observations; the exported model takes raw ones (the
        // host applies the ±10 clip, so rows the clip would change are left out here).
        let norm: Option<s2act_trainer::normalize::ObsNormalizer> =
            serde_json::from_value(checkpoint["state"]["obs_norm"].clone()).unwrap();
        let (calib, normalized): (Vec<Vec<f32>>, Vec<Vec<f32>>) = match norm {
            Some(norm) => calib
                .into_iter()
                .map(|r| {
                    let mut o = vec![0.0; r.len()];
                    norm.normalize(&r, &mut o);
                    (r, o)
                })
                .filter(|(_, o)| o.iter().all(|v| v.abs() < 10.0))
                .unzip(),
            None => (calib.clone(), calib),
        };
        assert!(calib.len() > 32, "{env}: too few calibration rows");
        requests.push_str(&format!("{}\n", serde_json::json!({ "check": model })));
        requests.push_str(&format!("{}\n", serde_json::json!({ "model": model, "obs": calib })));
        expected.push((format!("{env} {}", activation.name()), actor_forward(&shape, &params, act, &normalized)));
    }
    let replies = run_script("onnx", "onnx/run_ort.py", &[], &requests);
    let lines: Vec<&str> = replies.lines().collect();
    assert_eq!(lines.len(), 2 * expected.len(), "{replies}");
    for (k, (name, want)) in expected.iter().enumerate() {
        let check: serde_json::Value = serde_json::from_str(lines[2 * k]).unwrap();
        assert_eq!(check["ok"], true, "{name}: onnx.checker rejects the export: {}", check["error"]);
        let reply: serde_json::Value = serde_json::from_str(lines[2 * k + 1]).unwrap();
        let outputs = reply["outputs"].as_object().unwrap();
        assert_eq!(outputs.len(), 1, "{name}: {outputs:?}");
        let (out_name, got) = outputs.iter().next().unwrap();
        let want_name = if name.starts_with("parking") { "action_mean" } else { "logits" };
        assert_eq!(out_name, want_name, "{name}");
        let got: Vec<Vec<f64>> = serde_json::from_value(got.clone()).unwrap();
        let scale = want.iter().flatten().fold(1.0f64, |m, &v| m.max(f64::from(v).abs()));
        let err = got
            .iter()
            .flatten()
            .zip(want.iter().flatten())
            .map(|(&a, &b)| (a - f64::from(b)).abs())
            .fold(0.0, f64::max);
        assert!(err <= 1e-5 * scale, "{name}: onnxruntime differs from the trainer by {err} (scale {scale})");
    }
}
