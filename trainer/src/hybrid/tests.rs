//! Tiny Hybrid SNN runs: the run files, reproducibility from the seed, exact resume, and the
//! `actor.json` round trip.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::actor::HybridPolicy;
use super::*;
use crate::config::ConfigPatch;
use s2act_envs::Scenario;
use s2act_envs::eval::Policy;

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-hybrid-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// 4 rows of 2 environments × 40 steps, a small network.
fn tiny(env: Scenario, seed: u64) -> TrainConfig {
    let hybrid =
        HybridConfig { n_hidden: 64, n_place: 8, action_noise_steps: 100, tau_e_steps: 200, ..Default::default() };
    ConfigPatch {
        method: Some(Method::HybridSnn),
        env: Some(env),
        seed: Some(seed),
        total_timesteps: Some(4 * 80),
        num_envs: Some(2),
        num_steps: Some(40),
        num_minibatches: Some(1),
        checkpoint_every: Some(1),
        calibration_size: Some(50),
        hybrid: Some(hybrid),
        ..Default::default()
    }
    .resolve()
    .unwrap()
}

fn run(config: &TrainConfig, dir: &Path, resume: bool, stop_after: Option<u64>) -> Result<TrainSummary, TrainError> {
    let mut cb = |p: &Progress| match stop_after {
        Some(n) if p.metrics.iteration >= n => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    };
    train(config, dir, &RunOptions { resume }, &mut cb)
}

fn numbers(m: &[IterationMetrics]) -> Vec<IterationMetrics> {
    m.iter().map(|r| IterationMetrics { wall_time_s: 0.0, steps_per_s: 0.0, ..r.clone() }).collect()
}

fn read(dir: &Path, file: &str) -> Vec<u8> {
    std::fs::read(dir.join(file)).unwrap()
}

#[test]
fn a_run_writes_its_files() {
    let dir = tmp("files");
    let c = tiny(Scenario::Ctf1v1, 3);
    let s = run(&c, &dir, false, None).unwrap();
    assert_eq!((s.iterations, s.env_steps, s.stopped_early), (4, 320, false));
    for f in ["actor.json", "metrics.csv", "config.json", "calibration.json", "checkpoint.json"] {
        assert!(dir.join(f).is_file(), "{f} missing");
    }
    assert!(!dir.join("actor.onnx").exists());
    let csv = String::from_utf8(read(&dir, "metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5);
    let header = csv.lines().next().unwrap();
    for col in ["frac_flag_capture", "recent_success", "active_fraction_0", "max_activation_1"] {
        assert!(header.split(',').any(|h| h == col), "metrics.csv lacks {col}: {header}");
    }
    // 2 environments × 40 steps of 100-step episodes: time-ups or earlier endings, counted.
    let episodes: u64 = s.metrics.iter().map(|m| m.episodes).sum();
    assert!(episodes >= 2, "{episodes} episodes");
    let m = &s.metrics[3];
    assert!(m.active_fraction[0] > 0.0 && m.active_fraction[0] < 1.0, "{:?}", m.active_fraction);
    assert!(m.active_fraction[1] > 0.0 && m.max_activation[0] >= 1.0);
    assert_eq!(m.update, UpdateStats::default());
    let calib: Vec<Vec<f32>> = serde_json::from_slice(&read(&dir, "calibration.json")).unwrap();
    assert_eq!((calib.len(), calib[0].len()), (50, 6));
    let names: Vec<&str> = s.params.iter().map(|p| p.name.as_str()).collect();
    assert_eq!(names, ["hybrid.input_hidden", "hybrid.hidden_place", "hybrid.place_action"]);
    assert_eq!((s.params[0].shape.clone(), s.params[2].shape.clone()), (vec![60, 64], vec![8, 5]));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn the_seed_decides_everything() {
    let (a, b, other) = (tmp("seed-a"), tmp("seed-b"), tmp("seed-c"));
    let x = run(&tiny(Scenario::Ctf2v2, 5), &a, false, None).unwrap();
    let y = run(&tiny(Scenario::Ctf2v2, 5), &b, false, None).unwrap();
    let z = run(&tiny(Scenario::Ctf2v2, 6), &other, false, None).unwrap();
    assert_eq!(numbers(&x.metrics), numbers(&y.metrics));
    assert_eq!(read(&a, "actor.json"), read(&b, "actor.json"));
    // Another seed draws other input windows.
    assert_ne!(x.params[0], z.params[0]);
    for d in [a, b, other] {
        std::fs::remove_dir_all(&d).unwrap();
    }
}

#[test]
fn resume_continues_exactly() {
    for env in [Scenario::Ctf2v2, Scenario::Parking] {
        let c = tiny(env, 11);
        let (a, b) = (tmp(&format!("whole-{env}")), tmp(&format!("split-{env}")));
        let whole = run(&c, &a, false, None).unwrap();
        let first = run(&c, &b, false, Some(2)).unwrap();
        assert!(first.stopped_early && first.iterations == 2);
        let rest = run(&c, &b, true, None).unwrap();
        assert_eq!(rest.iterations, 4);
        assert_eq!(numbers(&rest.metrics), numbers(&whole.metrics), "{env}: metrics differ after resume");
        assert_eq!(rest.params, whole.params, "{env}: weights differ after resume");
        let state = |d: &Path| {
            let ck: Checkpoint = serde_json::from_slice(&read(d, "checkpoint.json")).unwrap();
            (ck.state.learner, ck.state.traces, ck.state.rng, ck.state.next_raw)
        };
        assert_eq!(state(&a), state(&b), "{env}: the learner's state differs after resume");
        assert_eq!(read(&a, "actor.json"), read(&b, "actor.json"));
        assert_eq!(read(&a, "calibration.json"), read(&b, "calibration.json"));
        std::fs::remove_dir_all(&a).unwrap();
        std::fs::remove_dir_all(&b).unwrap();
    }
}

#[test]
fn bad_resumes_and_methods_are_refused_with_a_reason() {
    let dir = tmp("refuse");
    let c = tiny(Scenario::Ctf1v1, 1);
    let e = run(&c, &dir, true, None).unwrap_err().to_string();
    assert!(e.starts_with("nothing to resume"), "{e}");
    run(&c, &dir, false, Some(1)).unwrap();
    let e = run(&c, &dir, false, None).unwrap_err().to_string();
    assert!(e.contains("already holds a run; pass --resume"), "{e}");
    let mut other = c.clone();
    other.seed = 2;
    let e = run(&other, &dir, true, None).unwrap_err().to_string();
    assert!(e.contains("different configuration (seed)"), "{e}");
    let mut ppo = c.clone();
    ppo.method = Method::S2act;
    ppo.hybrid = None;
    assert!(run(&ppo, &tmp("refuse-ppo"), false, None).unwrap_err().to_string().contains("hybrid-snn only"));
    let mut bad = c.clone();
    bad.hybrid.as_mut().unwrap().tau_e_place = (0.5, 40.0);
    let e = run(&bad, &tmp("refuse-tau"), false, None).unwrap_err().to_string();
    assert!(e.starts_with("`hybrid.tau_e_place` = 0.5"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

/// A learner with random learned weights, so greedy actions depend on the observation.
fn random_learner(config: &TrainConfig, seed: u64) -> Learner {
    let envs = VecEnv::new(&config.env_config(), 1, seed).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut l = Learner::new(config.hybrid.as_ref().unwrap(), &config.env_config(), &envs, &mut rng);
    l.network.hidden_place.iter_mut().for_each(|w| *w = rng.random_range(-1.0f32..1.0));
    l.network.place_action.iter_mut().for_each(|w| *w = rng.random_range(0.0f32..1.0));
    l
}

#[test]
fn actor_json_round_trip_takes_the_learners_greedy_actions() {
    for env in [Scenario::Ctf2v2, Scenario::Parking] {
        let config = tiny(env, 4);
        let learner = random_learner(&config, 4);
        let dir = tmp(&format!("actor-{env}"));
        let path = dir.join("actor.json");
        let text = serde_json::to_string(&actor_file(&config, &learner)).unwrap();
        write_atomic(&path, text.as_bytes()).unwrap();
        let mut policy = HybridPolicy::load(&path).unwrap();
        // Observations of a few episodes with random actions, each episode from fresh voltages.
        let mut envs = VecEnv::new(&config.env_config(), 1, 9).unwrap();
        let mut obs = envs.reset().to_vec();
        let dim = envs.action_space().dim();
        let mut place_v = vec![0.0; learner.network.n_place];
        let (mut buf, mut mine, mut theirs) = (Buffers::default(), vec![0.0; dim], vec![vec![0.0; dim]]);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut distinct = std::collections::BTreeSet::new();
        policy.episode_start(0);
        for _ in 0..300 {
            learner.greedy(&obs, &mut place_v, &mut buf, &mut mine);
            policy.act(std::slice::from_ref(&obs), &mut theirs).unwrap();
            assert_eq!(mine, theirs[0], "{env}");
            distinct.insert(format!("{mine:?}"));
            let random: Vec<f32> = match env {
                Scenario::Parking => (0..dim).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
                _ => (0..dim).map(|_| rng.random_range(0..5) as f32).collect(),
            };
            let step = envs.step(&random).unwrap();
            obs.copy_from_slice(step.obs);
            if step.episodes[0].is_some() {
                place_v.fill(0.0);
                policy.episode_start(0);
            }
        }
        assert!(distinct.len() > 2, "{env}: the greedy actions hardly vary: {distinct:?}");
        let (spikes, synops) = policy.activity();
        assert!(spikes > 1.0 && synops > spikes, "{spikes} {synops}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}

#[test]
fn a_bad_actor_file_names_the_file_and_the_field() {
    let config = tiny(Scenario::Ctf1v1, 2);
    let good = serde_json::to_value(actor_file(&config, &random_learner(&config, 2))).unwrap();
    let dir = tmp("bad-actor");
    let path = dir.join("actor.json");
    let check = |edit: &dyn Fn(&mut serde_json::Value), expect: &str| {
        let mut v = good.clone();
        edit(&mut v);
        write_atomic(&path, v.to_string().as_bytes()).unwrap();
        let e = HybridPolicy::load(&path).unwrap_err();
        assert!(e.starts_with(&format!("{}: ", path.display())) && e.contains(expect), "{e}");
    };
    check(&|v| v["format"] = "s2act-actor".into(), "field `format`");
    check(&|v| v["version"] = 7.into(), "field `version`: 7 is not supported");
    check(
        &|v| v["network"]["hidden_place"].as_array_mut().unwrap().truncate(3),
        "field `network.hidden_place`: expected 512 values",
    );
    check(
        &|v| v["network"]["input_off"][4][0] = 64.into(),
        "field `network.input_off[4]`: hidden unit 64 is out of range",
    );
    check(&|v| v["features"]["ranges"][1] = serde_json::json!([2.0, 1.0]), "field `features.ranges[1]`");
    check(&|v| v["action_values"] = serde_json::json!([0.0, 1.0]), "field `network.per_group`");
    let e = HybridPolicy::load(&dir.join("missing.json")).unwrap_err();
    assert!(e.contains("missing.json"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}
