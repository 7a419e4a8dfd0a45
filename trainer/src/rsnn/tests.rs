//! The RSNN's tests: e-prop's gradient against its closed form, the two forwards against each
//! other, determinism and exact resume of a run, and `actor.json`.

use std::ops::ControlFlow;
use std::path::PathBuf;

use burn::tensor::{Device, Tensor, TensorData};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::learner::{RsnnLearner, StateTensors};
use super::net::{NeuronConsts, RsnnNet, RsnnState, StepOutput, init_params};
use super::*;
use crate::config::{ConfigPatch, Method, RsnnConfig, TrainConfig};
use crate::run::RunOptions;
use s2act_envs::Scenario;
use s2act_envs::eval::Policy;

/// A fresh directory under the system's temporary directory.
fn temp_dir(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-rsnn-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// A tiny network for the gradient checks: 2 LIF and 2 ALIF units, 3 inputs, 2 outputs.
struct Tiny {
    rsnn: RsnnConfig,
    beta: Vec<f32>,
    params: Vec<NamedParam>,
    obs: Vec<f32>,
    state: RsnnState,
}

fn tiny(seed: u64) -> Tiny {
    let rsnn = RsnnConfig {
        n_rec: 4,
        tau_m: 5.0,
        tau_a: 8.0,
        tau_readout: 3.0,
        v_th: 0.8,
        n_refractory: 2,
        steps_per_action: 12,
        ..RsnnConfig::default()
    };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut params = init_params(3, 4, 2, false, &mut rng);
    // Inputs strong enough that every unit spikes, adapts and goes refractory in 12 steps.
    params[0].values.iter_mut().for_each(|w| *w = *w * 0.6 + 0.3);
    params[2].values.iter_mut().for_each(|w| *w = rng.random::<f32>() - 0.5);
    let mut u = |lo: f32, hi: f32| lo + (hi - lo) * rng.random::<f32>();
    let obs = vec![u(0.5, 1.5), u(0.5, 1.5), u(-0.5, 0.5)];
    let state = RsnnState {
        v: (0..4).map(|_| u(-0.5, 0.5)).collect(),
        b: (0..4).map(|_| u(0.0, 1.0)).collect(),
        z: vec![1.0, 0.0, 0.0, 1.0],
        r: vec![0.0, 1.0, 0.0, 0.0],
        f: (0..4).map(|_| u(0.0, 0.5)).collect(),
    };
    Tiny { rsnn, beta: vec![0.0, 0.0, 0.5, 0.5], params, obs, state }
}

fn learner_of(t: &Tiny) -> RsnnLearner {
    let config = TrainConfig::defaults(Scenario::Ctf1v1);
    RsnnLearner::new(&config, &t.rsnn, Head::Categorical { n: 2 }, &t.params, &t.beta)
}

fn state_tensors(s: &RsnnState, device: &Device) -> StateTensors {
    let n = s.v.len();
    let t = |v: &[f32]| Tensor::<2>::from_data(TensorData::new(v.to_vec(), [1, n]), device);
    StateTensors { v: t(&s.v), b: t(&s.b), z: t(&s.z), r: t(&s.r), f: t(&s.f) }
}

/// `dE/dW_in` and `dE/dW_rec` (PyTorch layout) of `E = Σ_o c_o · out_o` by the closed-form
/// e-prop traces of METHOD.md §6.2, in float64: `ε^v` (`F_α` of the presynaptic input),
/// `ε^a_{t+1} = ψ_t ε^v_t + (ρ − ψ_t β) ε^a_t`, `e_t = ψ_t (ε^v_t − β ε^a_t)`, and the
/// learning signal `L_t = ∂E/∂z_t` through the leaky readout. With `adaptation_term` false
/// the `−ψβ` term is dropped (to show the check can tell).
fn closed_form(t: &Tiny, c: &[f64], adaptation_term: bool) -> (Vec<f64>, Vec<f64>, u32) {
    let k = NeuronConsts::new(&t.rsnn);
    let (alpha, rho, kappa, v_th) = (f64::from(k.alpha), f64::from(k.rho), f64::from(k.kappa), f64::from(k.v_th));
    let (n, d, steps) = (4usize, 3usize, k.steps_per_action as usize);
    let w = |name: &str| -> Vec<f64> {
        t.params.iter().find(|p| p.name == name).unwrap().values.iter().map(|&x| f64::from(x)).collect()
    };
    let (w_in, w_rec, w_out) = (w("rsnn.w_in"), w("rsnn.w_rec"), w("rsnn.w_out"));
    let f64s = |v: &[f32]| v.iter().map(|&x| f64::from(x)).collect::<Vec<f64>>();
    let (mut v, mut b, mut z, mut r) = (f64s(&t.state.v), f64s(&t.state.b), f64s(&t.state.z), f64s(&t.state.r));
    let x = f64s(&t.obs);
    let beta = f64s(&t.beta);
    // Per step: the presynaptic recurrent input (the previous spikes), ψ, and the spikes.
    let (mut pre_rec, mut psi, mut spikes) = (Vec::new(), Vec::new(), 0u32);
    for _ in 0..steps {
        pre_rec.push(z.clone());
        let mut psi_t = vec![0.0; n];
        let mut z_new = vec![0.0; n];
        for j in 0..n {
            let i_in: f64 = (0..d).map(|i| w_in[j * d + i] * x[i]).sum();
            let rec: f64 = (0..n).map(|i| w_rec[j * n + i] * z[i]).sum();
            v[j] = alpha * v[j] + i_in + rec - v_th * z[j];
            b[j] = rho * b[j] + z[j];
            let u = (v[j] - (v_th + beta[j] * b[j])) / v_th;
            if r[j] > 0.5 {
                r[j] -= 1.0;
            } else {
                psi_t[j] = f64::from(k.dampening) * (1.0 - u.abs()).max(0.0) / v_th;
                if u > 0.0 {
                    z_new[j] = 1.0;
                    r[j] = f64::from(k.n_refractory);
                }
            }
        }
        spikes += z_new.iter().sum::<f64>() as u32;
        z = z_new;
        psi.push(psi_t);
    }
    // L_t = ∂E/∂z_t: z_t reaches the readout trace with weight (1 − κ) κ^(K−1−t).
    let learning = |j: usize, t: usize| -> f64 {
        let through_readout: f64 = (0..2).map(|o| c[o] * w_out[o * n + j]).sum();
        (1.0 - kappa) * kappa.powi((steps - 1 - t) as i32) * through_readout
    };
    let grad = |pre: &dyn Fn(usize, usize) -> f64, n_pre: usize| -> Vec<f64> {
        let mut g = vec![0.0; n * n_pre];
        for j in 0..n {
            for i in 0..n_pre {
                let (mut eps_v, mut eps_a) = (0.0, 0.0);
                for (t, psi_t) in psi.iter().enumerate() {
                    eps_v = alpha * eps_v + pre(t, i);
                    let e = psi_t[j] * (eps_v - beta[j] * eps_a);
                    g[j * n_pre + i] += learning(j, t) * e;
                    let damp = if adaptation_term { psi_t[j] * beta[j] } else { 0.0 };
                    eps_a = psi_t[j] * eps_v + (rho - damp) * eps_a;
                }
            }
        }
        g
    };
    let g_in = grad(&|_, i| x[i], d);
    let g_rec = grad(&|t, i| pre_rec[t][i], n);
    (g_in, g_rec, spikes)
}

#[test]
fn eprop_stop_gradient_equals_the_closed_form_eligibility_traces() {
    let mut adaptation_matters = 0.0f64;
    for seed in [1, 2, 3] {
        let t = tiny(seed);
        let learner = learner_of(&t);
        let c = [0.7f32, -1.3];
        let obs = Tensor::<2>::from_data(TensorData::new(t.obs.clone(), [1, 3]), &learner.device);
        let out = learner.unroll(obs, state_tensors(&t.state, &learner.device)).out;
        let weights = Tensor::<2>::from_data(TensorData::new(c.to_vec(), [1, 2]), &learner.device);
        let grads = (out * weights).sum().backward();
        let burn_grad = |p: &burn::module::Param<Tensor<2>>| -> Vec<f64> {
            // burn's [in, out] layout, transposed to PyTorch's [out, in].
            let g = p.val().grad(&grads).expect("a gradient");
            let [rows, cols] = g.dims();
            let g = g.into_data().try_into_vec::<f32>().unwrap();
            (0..cols).flat_map(|o| (0..rows).map(move |i| (o, i))).map(|(o, i)| f64::from(g[i * cols + o])).collect()
        };
        let (auto_in, auto_rec) = (burn_grad(&learner.module.w_in), burn_grad(&learner.module.w_rec));
        let c64 = [f64::from(c[0]), f64::from(c[1])];
        let (want_in, want_rec, spikes) = closed_form(&t, &c64, true);
        assert!(spikes >= 8, "seed {seed}: only {spikes} spikes; the check needs activity");
        for (name, got, want) in [("w_in", &auto_in, &want_in), ("w_rec", &auto_rec, &want_rec)] {
            for (k, (g, w)) in got.iter().zip(want).enumerate() {
                let diag = name == "w_rec" && k / 4 == k % 4;
                let w = if diag { 0.0 } else { *w };
                assert!((g - w).abs() < 1e-5 * (1.0 + w.abs()), "seed {seed} {name}[{k}]: autodiff {g}, e-prop {w}");
            }
        }
        let (without, _, _) = closed_form(&t, &c64, false);
        let change = without.iter().zip(&want_in).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        adaptation_matters = adaptation_matters.max(change);
    }
    // The ALIF units' −ψβ term is visible at this tolerance: without it the traces differ.
    assert!(adaptation_matters > 1e-3, "the adaptation term changes the gradient by only {adaptation_matters}");
}

#[test]
fn the_burn_unroll_computes_the_plain_forward() {
    for seed in [4, 5] {
        let t = tiny(seed);
        let learner = learner_of(&t);
        let net = RsnnNet::from_params(&t.params, t.beta.clone(), NeuronConsts::new(&t.rsnn));
        let mut state = t.state.clone();
        let mut out = StepOutput::default();
        net.step(&mut state, &t.obs, &mut out);
        let obs = Tensor::<2>::from_data(TensorData::new(t.obs.clone(), [1, 3]), &learner.device);
        let u = learner.unroll(obs, state_tensors(&t.state, &learner.device));
        let burn_out = u.out.into_data().try_into_vec::<f32>().unwrap();
        let burn_value = u.value.into_data().try_into_vec::<f32>().unwrap()[0];
        let burn_spikes = u.spikes.into_data().try_into_vec::<f32>().unwrap();
        assert_eq!(burn_spikes, out.spikes.iter().map(|&s| s as f32).collect::<Vec<_>>(), "seed {seed}");
        for (a, b) in burn_out.iter().chain([&burn_value]).zip(out.out.iter().chain([&out.value])) {
            assert!((a - b).abs() < 1e-5, "seed {seed}: burn {a}, plain {b}");
        }
    }
}

/// A run small enough for a test: 2 environments × 16 steps, 16 units, `iterations` of them.
fn small_config(env: Scenario, seed: u64, iterations: u64) -> TrainConfig {
    let patch = ConfigPatch {
        method: Some(Method::Rsnn),
        env: Some(env),
        seed: Some(seed),
        num_envs: Some(2),
        num_steps: Some(16),
        num_minibatches: Some(2),
        update_epochs: Some(2),
        total_timesteps: Some(32 * iterations),
        checkpoint_every: Some(1),
        calibration_size: Some(20),
        rsnn: Some(RsnnConfig { n_rec: 16, ..RsnnConfig::default() }),
        ..ConfigPatch::default()
    };
    patch.resolve().unwrap()
}

fn run(config: &TrainConfig, dir: &Path, resume: bool, stop_after: Option<u64>) -> TrainSummary {
    let mut progress = |p: &Progress| match stop_after {
        Some(n) if p.metrics.iteration >= n => ControlFlow::Break(()),
        _ => ControlFlow::Continue(()),
    };
    crate::run::train(config, dir, &RunOptions { resume }, &mut progress).unwrap()
}

/// The metrics without their timings.
fn untimed(metrics: &[IterationMetrics]) -> Vec<IterationMetrics> {
    metrics.iter().map(|m| IterationMetrics { wall_time_s: 0.0, steps_per_s: 0.0, ..m.clone() }).collect()
}

#[test]
fn runs_are_deterministic_and_resume_exactly() {
    let config = small_config(Scenario::Ctf1v1, 7, 4);
    let (a, b, c) = (temp_dir("whole"), temp_dir("resumed"), temp_dir("other-seed"));
    let whole = run(&config, &a, false, None);
    let first = run(&config, &b, false, Some(2));
    assert!(first.stopped_early && first.iterations == 2);
    let resumed = run(&config, &b, true, None);
    assert_eq!((whole.iterations, resumed.iterations), (4, 4));
    assert_eq!(whole.params, resumed.params);
    assert_eq!(untimed(&whole.metrics), untimed(&resumed.metrics));
    assert!(whole.metrics.iter().all(|m| m.update.gradient_steps == 4 && m.active_fraction.len() == 1));
    let other = run(&small_config(Scenario::Ctf1v1, 8, 4), &c, false, None);
    assert_ne!(whole.params, other.params);
    for name in ["config.json", "metrics.csv", "calibration.json", "checkpoint.json", "actor.json"] {
        assert!(a.join(name).exists(), "{name} is missing");
    }
    let csv = std::fs::read_to_string(a.join("metrics.csv")).unwrap();
    assert_eq!(csv.lines().count(), 5, "{csv}");
    let calibration: Vec<Vec<f32>> =
        serde_json::from_str(&std::fs::read_to_string(a.join("calibration.json")).unwrap()).unwrap();
    assert_eq!((calibration.len(), calibration[0].len()), (20, 6));
    let e = crate::run::train(&config, &a, &RunOptions::default(), &mut |_| ControlFlow::Continue(())).unwrap_err();
    assert!(e.to_string().contains("already holds a run"), "{e}");
    for dir in [a, b, c] {
        let _ = std::fs::remove_dir_all(dir);
    }
}

/// The policy of `actor.json` gives the outputs of the run's final network and normalizer,
/// bit for bit, carrying the state along and dropping it at an episode start.
#[test]
fn actor_json_reproduces_the_training_forward() {
    for env in [Scenario::Ctf1v1, Scenario::Parking] {
        let dir = temp_dir(&format!("actor-{}", env.name()));
        let config = small_config(env, 3, 2);
        let summary = run(&config, &dir, false, None);
        let ck: Checkpoint =
            serde_json::from_str(&std::fs::read_to_string(dir.join("checkpoint.json")).unwrap()).unwrap();
        let rsnn = config.rsnn.as_ref().unwrap();
        let net = RsnnNet::from_params(&summary.params, beta_per_unit(rsnn), NeuronConsts::new(rsnn));
        let norm = ck.state.obs_norm.clone().expect("the RSNN normalizes by default");
        let mut policy = RsnnPolicy::load(&actor_path(&dir), None).unwrap();
        let mut envs = VecEnv::new(&config.env_config(), 1, 11).unwrap();
        let mut raw = envs.reset().to_vec();
        let (mut state, mut out, mut x) = (RsnnState::zeros(16), StepOutput::default(), vec![0.0; raw.len()]);
        let head = head_for_space(envs.action_space());
        let mut action = vec![0.0; head.action_dim()];
        for step in 0..30 {
            norm.normalize(&raw, &mut x);
            net.step(&mut state, &x, &mut out);
            let (got, value) = policy.forward(0, &raw);
            assert_eq!((got, value), (out.out.as_slice(), out.value), "{} step {step}", env.name());
            head.greedy(got, &mut action);
            raw = envs.step(&action).unwrap().obs.to_vec();
        }
        // `act` uses the same state: after an episode start it equals a fresh policy's.
        policy.episode_start(0);
        let initial = envs.reset().to_vec();
        let mut fresh = RsnnPolicy::load(&actor_path(&dir), None).unwrap();
        let (mut a, mut b) = (vec![vec![0.0; head.action_dim()]], vec![vec![0.0; head.action_dim()]]);
        for _ in 0..3 {
            policy.act(std::slice::from_ref(&initial), &mut a).unwrap();
            fresh.act(std::slice::from_ref(&initial), &mut b).unwrap();
            assert_eq!(a, b);
        }
        let (spikes, events) = policy.activity();
        assert_eq!(policy.net().fan_out(), 15 + head.n_outputs() + 1);
        assert!(spikes > 0.0 && events == spikes * policy.net().fan_out() as f64, "{spikes} spikes, {events} events");
        let _ = std::fs::remove_dir_all(dir);
    }
}

#[test]
fn actor_json_errors_name_the_file_and_the_field() {
    let dir = temp_dir("bad-actor");
    run(&small_config(Scenario::Ctf1v1, 3, 1), &dir, false, None);
    let path = actor_path(&dir);
    let good: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let cases: [(&str, serde_json::Value, &str); 3] = [
        ("w_rec", serde_json::json!([0.5, 0.25]), "field `w_rec`: expected 256 values (n_rec 16 × n_rec 16), found 2"),
        ("format", serde_json::json!("s2act-popsan"), "field `format`"),
        ("neurons", serde_json::json!({"alpha": 0.5}), "missing field"),
    ];
    for (field, value, want) in cases {
        let mut bad = good.clone();
        bad[field] = value;
        std::fs::write(&path, bad.to_string()).unwrap();
        let e = RsnnPolicy::load(&path, None).err().expect("refused");
        assert!(e.starts_with(&path.display().to_string()) && e.contains(want), "{field}: {e}");
    }
    let _ = std::fs::remove_dir_all(dir);
}
