//! Tiny training runs (a few PPO iterations): the run files, exact resume, reproducibility from
//! the seed, the NaN stop that keeps the last good checkpoint, and refusals of bad resumes.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use s2act_envs::Scenario;
use s2act_trainer::config::{ConfigPatch, TrainConfig, Truncation};
use s2act_trainer::run::{IterationMetrics, RunOptions, TrainError, TrainSummary, train};

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// 4 iterations of 2 environments x 64 steps, 2 epochs of 2 minibatches.
fn tiny(env: Scenario, seed: u64) -> TrainConfig {
    ConfigPatch {
        env: Some(env),
        seed: Some(seed),
        total_timesteps: Some(4 * 128),
        num_envs: Some(2),
        num_steps: Some(64),
        num_minibatches: Some(2),
        update_epochs: Some(2),
        checkpoint_every: Some(1),
        calibration_size: Some(300),
        ..Default::default()
    }
    .resolve()
    .unwrap()
}

fn run(config: &TrainConfig, dir: &Path, resume: bool, stop_after: Option<u64>) -> Result<TrainSummary, TrainError> {
    let mut cb = |p: &s2act_trainer::run::Progress| match stop_after {
        Some(n) if p.metrics.iteration >= n => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    };
    train(config, dir, &RunOptions { resume }, &mut cb)
}

/// The metrics without the timing columns.
fn numbers(m: &[IterationMetrics]) -> Vec<IterationMetrics> {
    m.iter().map(|r| IterationMetrics { wall_time_s: 0.0, steps_per_s: 0.0, ..r.clone() }).collect()
}

#[test]
fn a_run_writes_its_files() {
    let dir = tmp("files");
    let c = tiny(Scenario::Ctf1v1, 3);
    let s = run(&c, &dir, false, None).unwrap();
    assert_eq!((s.iterations, s.env_steps, s.stopped_early), (4, 512, false));
    for f in ["actor.onnx", "metrics.csv", "config.json", "calibration.json", "checkpoint.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    let csv = std::fs::read_to_string(dir.join("metrics.csv")).unwrap();
    let header = csv.lines().next().unwrap();
    for col in ["env_steps", "wall_time_s", "mean_return", "frac_flag_capture", "frac_time_up", "policy_loss"] {
        assert!(header.split(',').any(|c| c == col), "metrics.csv lacks {col}: {header}");
    }
    for col in ["value_loss", "entropy", "approx_kl", "clipfrac", "explained_variance", "steps_per_s"] {
        assert!(header.split(',').any(|c| c == col), "metrics.csv lacks {col}: {header}");
    }
    assert_eq!(csv.lines().count(), 5);
    let config: TrainConfig = serde_json::from_str(&std::fs::read_to_string(dir.join("config.json")).unwrap()).unwrap();
    assert_eq!(config, c);
    let calib: Vec<Vec<f32>> =
        serde_json::from_str(&std::fs::read_to_string(dir.join("calibration.json")).unwrap()).unwrap();
    assert_eq!((calib.len(), calib[0].len()), (300, 6));
    let u = s.metrics[3].update;
    assert_eq!(u.gradient_steps, 4);
    assert!(u.policy_loss.is_finite() && u.value_loss > 0.0 && u.entropy > 0.0 && u.approx_kl >= 0.0);
    assert!((0.0..=1.0).contains(&u.clipfrac));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn resume_continues_exactly() {
    for (env, truncation) in [(Scenario::Ctf2v2, Truncation::Bootstrap), (Scenario::Parking, Truncation::Terminate)] {
        let mut c = tiny(env, 11);
        c.truncation = truncation;
        let (a, b) = (tmp(&format!("whole-{env}")), tmp(&format!("split-{env}")));
        let whole = run(&c, &a, false, None).unwrap();
        let first = run(&c, &b, false, Some(2)).unwrap();
        assert!(first.stopped_early && first.iterations == 2);
        let rest = run(&c, &b, true, None).unwrap();
        assert_eq!(rest.iterations, 4);
        assert_eq!(numbers(&rest.metrics), numbers(&whole.metrics), "{env}: metrics differ after resume");
        assert_eq!(rest.params, whole.params, "{env}: parameters differ after resume");
        let onnx = |d: &PathBuf| std::fs::read(d.join("actor.onnx")).unwrap();
        assert_eq!(onnx(&a), onnx(&b), "{env}: the exported actors differ");
        let calib = |d: &PathBuf| std::fs::read(d.join("calibration.json")).unwrap();
        assert_eq!(calib(&a), calib(&b));
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }
}

#[test]
fn the_seed_decides_everything() {
    let c = tiny(Scenario::Ctf1v1, 5);
    let (a, b, d) = (tmp("seed-a"), tmp("seed-b"), tmp("seed-d"));
    let x = run(&c, &a, false, None).unwrap();
    let y = run(&c, &b, false, None).unwrap();
    let z = run(&tiny(Scenario::Ctf1v1, 6), &d, false, None).unwrap();
    assert_eq!(x.params, y.params);
    assert_eq!(numbers(&x.metrics), numbers(&y.metrics));
    assert_ne!(x.params, z.params);
    for dir in [a, b, d] {
        std::fs::remove_dir_all(dir).unwrap();
    }
}

#[test]
fn a_non_finite_update_stops_the_run_and_keeps_the_checkpoint() {
    let dir = tmp("nan");
    let c = tiny(Scenario::Ctf1v1, 2);
    run(&c, &dir, false, Some(1)).unwrap();
    let path = dir.join("checkpoint.json");
    let good = std::fs::read_to_string(&path).unwrap();
    // Make one actor weight huge (finite): the next forward pass overflows.
    let mut ck: serde_json::Value = serde_json::from_str(&good).unwrap();
    ck["params"][0]["values"][0] = serde_json::json!(3.0e38);
    ck["params"][0]["values"][1] = serde_json::json!(3.0e38);
    let broken = serde_json::to_string(&ck).unwrap();
    std::fs::write(&path, &broken).unwrap();
    let err = run(&c, &dir, true, None).unwrap_err();
    let msg = err.to_string();
    assert!(matches!(err, TrainError::Numeric { iteration: 2, .. }), "{msg}");
    assert!(msg.contains("not applied") || msg.contains("parameter"), "{msg}");
    assert!(msg.contains("last good checkpoint (iteration 1)"), "{msg}");
    assert_eq!(std::fs::read_to_string(&path).unwrap(), broken, "the checkpoint was overwritten");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn bad_resumes_are_refused_with_a_reason() {
    let dir = tmp("refuse");
    let c = tiny(Scenario::Ctf1v1, 4);
    let e = run(&c, &dir, true, None).unwrap_err().to_string();
    assert!(e.starts_with("nothing to resume"), "{e}");
    run(&c, &dir, false, Some(1)).unwrap();
    let e = run(&c, &dir, false, None).unwrap_err().to_string();
    assert!(e.contains("already holds a run; pass --resume"), "{e}");
    let mut other = c.clone();
    other.learning_rate = 1e-3;
    let e = run(&other, &dir, true, None).unwrap_err().to_string();
    assert!(e.contains("different configuration (learning_rate)"), "{e}");
    std::fs::write(dir.join("checkpoint.json"), "{ not json").unwrap();
    let e = run(&c, &dir, true, None).unwrap_err().to_string();
    assert!(e.contains("not a valid checkpoint"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
