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

#[test]
fn chip_aware_runs_round_with_measured_scales_and_resume_exactly() {
    use s2act_trainer::chip_aware::ChipAware;
    for (env, inputs, dither) in
        [(Scenario::Parking, true, false), (Scenario::Ctf1v1, false, false), (Scenario::Parking, true, true)]
    {
        let float = tiny(env, 13);
        let mut c = float.clone();
        c.chip_aware = Some(ChipAware { inputs, dither, ..ChipAware::default() });
        let tag = format!("{env}-{dither}");
        let (a, b, f) =
            (tmp(&format!("chip-whole-{tag}")), tmp(&format!("chip-split-{tag}")), tmp(&format!("chip-float-{tag}")));
        let whole = run(&c, &a, false, None).unwrap();
        run(&c, &b, false, Some(2)).unwrap();
        let rest = run(&c, &b, true, None).unwrap();
        assert_eq!(numbers(&rest.metrics), numbers(&whole.metrics), "{env}: metrics differ after resume");
        assert_eq!(rest.params, whole.params, "{env}: parameters differ after resume");
        // The rounding changes what is learned: the first iteration is the float one (no
        // scales yet), the later ones are not.
        let plain = run(&float, &f, false, None).unwrap();
        assert_eq!(numbers(&plain.metrics[..1]), numbers(&whole.metrics[..1]), "{env}");
        assert_ne!(plain.params, whole.params, "{env}: chip-aware training changed nothing");
        // The checkpoint holds the scales the next iteration would use: per hidden layer a
        // positive scale point, and per observation value its range when inputs are rounded.
        let ck: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(a.join("checkpoint.json")).unwrap()).unwrap();
        let scales = &ck["state"]["chip_scales"];
        let hidden: Vec<f64> = serde_json::from_value(scales["hidden"].clone()).unwrap();
        assert!(hidden.len() == 2 && hidden.iter().all(|&s| s > 0.0), "{env}: {hidden:?}");
        let input_scales: Vec<f64> = serde_json::from_value(scales["inputs"].clone()).unwrap();
        assert_eq!(input_scales.len(), if inputs { whole.params[0].shape[1] } else { 0 }, "{env}");
        // A float run's checkpoint and configuration do not mention it.
        let plain_ck = std::fs::read_to_string(f.join("checkpoint.json")).unwrap();
        assert!(!plain_ck.contains("chip_scales") && !plain_ck.contains("chip_aware"));
        for d in [a, b, f] {
            std::fs::remove_dir_all(d).unwrap();
        }
    }
}

#[test]
fn the_rollout_and_the_update_round_the_same_way() {
    use burn::tensor::{Device, Tensor, TensorData};
    use rand::SeedableRng;
    use s2act_trainer::chip_aware::{ChipAware, ChipQuant, ChipScales};
    use s2act_trainer::model::{ActorCritic, NetShape, NetSnapshot};
    let shape = NetShape { obs_dim: 6, hidden: vec![64, 64], n_outputs: 5, gaussian: false, popsan: None };
    let params = shape.init_params(&mut rand_chacha::ChaCha8Rng::seed_from_u64(9));
    let act = tiny(Scenario::Ctf1v1, 1).activation();
    let quant = ChipQuant::new(&ChipAware::default(), ChipScales { inputs: vec![], hidden: vec![0.9, 0.5] });
    let mut snapshot = NetSnapshot::from_params(&params, "actor", act);
    snapshot.quant = Some(quant.clone());
    let rows: Vec<Vec<f32>> =
        (0..40).map(|i| (0..6).map(|j| ((i * 7 + j * 3) % 11) as f32 / 2.0 - 2.0).collect()).collect();
    let device = Device::flex().autodiff();
    let model = ActorCritic::from_params(&shape, &params, &device);
    let x = Tensor::<2>::from_data(TensorData::new(rows.concat(), [rows.len(), 6]), &device);
    let out =
        model.actor.forward(x.clone(), &shape, &act, Some(&quant), None).into_data().try_into_vec::<f32>().unwrap();
    // Dithered: one phase per hidden unit and row, the same in both.
    let phases: Vec<f32> = (0..rows.len() * 128).map(|k| ((k * 37) % 101) as f32 / 101.0).collect();
    let dithered = model
        .actor
        .forward(x.clone(), &shape, &act, Some(&quant), Some(&phases))
        .into_data()
        .try_into_vec::<f32>()
        .unwrap();
    assert_eq!(snapshot.hidden_units(), 128);
    let mut dither_changed = false;
    for (i, r) in rows.iter().enumerate() {
        let (mut o, mut scratch) = (Vec::new(), Vec::new());
        snapshot.forward_at(r, Some(&phases[i * 128..(i + 1) * 128]), &mut o, &mut scratch);
        for (k, w) in o.iter().enumerate() {
            assert!((dithered[i * 5 + k] - w).abs() < 1e-6, "dithered row {i}, output {k}");
            dither_changed |= (out[i * 5 + k] - w).abs() > 0.0;
        }
    }
    assert!(dither_changed, "the phases changed no output");
    let float = model.actor.forward(x, &shape, &act, None, None).into_data().try_into_vec::<f32>().unwrap();
    let mut largest_change = 0.0f32;
    for (i, r) in rows.iter().enumerate() {
        let want = snapshot.forward(r);
        for (k, w) in want.iter().enumerate() {
            assert!((out[i * 5 + k] - w).abs() < 1e-6, "row {i}, output {k}: {} vs {w}", out[i * 5 + k]);
            largest_change = largest_change.max((float[i * 5 + k] - w).abs());
        }
    }
    assert!(largest_change > 0.0, "the rounding changed no output");
}

#[test]
fn fine_tuning_starts_from_the_source_run_and_refuses_another_shape() {
    use s2act_trainer::chip_aware::ChipAware;
    let src = tmp("ft-src");
    let source = run(&tiny(Scenario::Parking, 3), &src, false, None).unwrap();
    // With a vanishing learning rate the fine-tuned parameters are the source's.
    let mut still = tiny(Scenario::Parking, 4);
    still.fine_tune_from = Some(src.clone());
    still.learning_rate = 1e-12;
    let (s, a, b, f) = (tmp("ft-still"), tmp("ft-whole"), tmp("ft-split"), tmp("ft-fresh"));
    let kept = run(&still, &s, false, None).unwrap();
    for (p, q) in kept.params.iter().zip(&source.params) {
        let diff = p.values.iter().zip(&q.values).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()));
        assert!(diff < 1e-6, "{}: moved by {diff}", p.name);
    }
    // A chip-aware fine-tune resumes exactly and is not a fresh run of the same seed.
    let mut ft = tiny(Scenario::Parking, 4);
    ft.fine_tune_from = Some(src.clone());
    ft.chip_aware = Some(ChipAware::default());
    let whole = run(&ft, &a, false, None).unwrap();
    run(&ft, &b, false, Some(1)).unwrap();
    let rest = run(&ft, &b, true, None).unwrap();
    assert_eq!(rest.params, whole.params);
    assert_eq!(numbers(&rest.metrics), numbers(&whole.metrics));
    let fresh = run(&tiny(Scenario::Parking, 4), &f, false, None).unwrap();
    assert_ne!(fresh.params, whole.params);
    // It rounds from its first iteration on: the scales come from the source's calibration.
    assert_ne!(numbers(&kept.metrics[..1])[0].update, numbers(&whole.metrics[..1])[0].update);
    // Refusals name the difference.
    let refused = |c: TrainConfig, name: &str| {
        let d = tmp(name);
        let e = run(&c, &d, false, None).unwrap_err().to_string();
        let _ = std::fs::remove_dir_all(&d);
        e
    };
    let mut other_env = tiny(Scenario::Ctf1v1, 4);
    other_env.fine_tune_from = Some(src.clone());
    let e = refused(other_env, "ft-env");
    assert!(e.contains("cannot fine-tune from this run: it was trained on parking, this run is on ctf-1v1"), "{e}");
    let mut other_shape = tiny(Scenario::Parking, 4);
    other_shape.fine_tune_from = Some(src.clone());
    other_shape.hidden = vec![32, 32];
    let e = refused(other_shape, "ft-shape");
    assert!(e.contains("hidden layers [64, 64], this run's have [32, 32]"), "{e}");
    let mut missing = tiny(Scenario::Parking, 4);
    missing.fine_tune_from = Some(src.join("nowhere"));
    let e = refused(missing, "ft-missing");
    assert!(e.contains("--fine-tune-from needs a run directory"), "{e}");
    for d in [src, s, a, b, f] {
        std::fs::remove_dir_all(d).unwrap();
    }
}
