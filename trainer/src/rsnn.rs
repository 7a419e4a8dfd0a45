//! The RSNN baseline (METHOD.md §6.2): an LSNN — one recurrent layer of LIF and adaptive
//! (ALIF) units — with leaky readouts for the policy and the value, trained with PPO
//! (METHOD.md §5) on e-prop's gradient, in the environments of `s2act-envs`.
//!
//! **Network** ([`net`]). The normalized observation drives `n_rec` units through `W_in`,
//! repeated for `steps_per_action` network steps per environment step; units reset by
//! subtraction, stay silent `n_refractory` steps after a spike, and the last
//! `alif_fraction` of them raise their threshold by `β · b` with the adaptation `b`.
//! Both readouts are linear maps of one leaky trace of the spikes (decay `κ =
//! exp(−1/τ_readout)`, Bellec et al.'s `exp_convolve`); the action is taken from the policy
//! readout at the last network step. The critic is this value readout of the same network,
//! as in Bellec et al.'s agent (no separate critic network), so the recurrent layer learns
//! from both losses. Each environment's state carries over from one environment step to the
//! next and is zeroed at every episode start.
//!
//! **Initialization**, from the run's ChaCha8 generator: Bellec et al.'s LSNN weights
//! (`W_in ~ N(0, 1/obs_dim)`, `W_rec ~ N(0, 1/n_rec)`, no self-connections) and CleanRL's
//! readouts (orthogonal, gain 0.01 for the policy, 1 for the value, zero biases, `log σ = 0`).
//!
//! **Observations** are normalized with running statistics (gymnasium's `NormalizeObservation`
//! and the ±`obs_clip` clip) whenever [`RsnnConfig::norm_obs`] or `TrainConfig::norm_obs` is
//! set; the first is on by default, so in capture-the-flag too the units see zero-mean input
//! (the [0, 1] grid coordinates would only ever excite them).
//!
//! **Gradient.** BPTT through the network steps with the recurrent spikes stop-gradiented
//! where they enter `W_rec · z` and the reset; the dampened triangular pseudo-derivative
//! stands in for the step's derivative, and the spike's path into the unit's own adaptation
//! is kept. That truncated gradient is e-prop's (a test checks it against the
//! closed-form eligibility traces, LIF and ALIF).
//!
//! **Truncation.** The rollout stores each transition's recurrent state at its start
//! (v, b, z, refractory counter, readout trace); the update replays only that environment
//! step's `steps_per_action` network steps from the stored state, which enters detached. So
//! eligibility traces span one environment step, the PPO minibatches stay random
//! permutations of single transitions as in [`crate::ppo`], and the new policy's
//! log-probability of a transition is computed from the state the old policy reached (the
//! stored-state approximation of recurrent PPO).
//!
//! **Loss.** PPO's clipped surrogate, clipped value loss, entropy bonus, per-minibatch
//! advantage normalization, GAE ([`crate::ppo::gae`]), global gradient clipping and Adam,
//! with the run's `TrainConfig` hyperparameters, plus `rate_cost · Σ_j (rate_j − 0.02)²` on
//! each minibatch's spikes.
//!
//! **Files.** The run directory holds `config.json`, `metrics.csv` (one row per iteration;
//! `active_fraction_0` is the recurrent layer's mean spikes per unit and network step,
//! `max_activation_0` its busiest unit's rate), `calibration.json`, `checkpoint.json` and
//! `actor.json` ([`policy::ActorFile`]). `--resume` continues exactly: the checkpoint holds
//! the parameters, Adam's state, the generator, the environments, every network state and
//! the normalizers.
//!
//! Rollouts run the plain-Rust [`net::RsnnNet`]; burn only runs the update
//! ([`learner`]).

pub mod learner;
pub mod net;
pub mod policy;

pub use policy::{ActorFile, RsnnPolicy};

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, RsnnConfig, TrainConfig, Truncation};
use crate::files::write_atomic;
use crate::head::{Head, PolicyHead, head_for_space};
use crate::model::NamedParam;
use crate::normalize::{ObsNormalizer, RewardNormalizer, observe};
use crate::ppo::{NumericError, Rollout, UpdateStats, gae};
use crate::run::{
    IterationMetrics, Progress, RunFiles, RunOptions, TrainError, TrainSummary, hex, io_err, metrics_csv,
    push_calibration, unhex,
};
use learner::RsnnLearner;
use net::{NeuronConsts, RsnnNet, RsnnState, StepOutput, beta_per_unit, init_params};
use s2act_envs::vec::VecEnv;
use s2act_envs::{EnvConfig, Outcome};

/// `checkpoint.json`'s `format` for RSNN runs (the S2Act loop's checkpoints have none).
pub const CHECKPOINT_FORMAT: &str = "s2act-rsnn-checkpoint";
/// The RSNN checkpoint format's version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Episodes in the "recent" window of the progress report (as the S2Act loop).
const RECENT_EPISODES: usize = 100;

/// Everything that evolves during a run, except the learner.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct RunState {
    iteration: u64,
    global_step: u64,
    elapsed_s: f64,
    rng: ChaCha8Rng,
    envs: VecEnv,
    obs_norm: Option<ObsNormalizer>,
    rew_norm: Option<RewardNormalizer>,
    next_obs: Vec<f32>,
    next_raw: Vec<f32>,
    next_done: Vec<bool>,
    /// Each environment's network state before its next action.
    net_states: Vec<RsnnState>,
    calibration: VecDeque<Vec<f32>>,
    recent: VecDeque<Outcome>,
    metrics: Vec<IterationMetrics>,
}

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    format: String,
    format_version: u32,
    config: TrainConfig,
    state: RunState,
    params: Vec<NamedParam>,
    /// Adam's state (burnpack bytes), hex.
    optimizer: String,
}

/// The RSNN settings of a configuration, refused when absent.
fn settings(config: &TrainConfig) -> Result<&RsnnConfig, TrainError> {
    config.rsnn.as_ref().ok_or_else(|| {
        TrainError::Config(ConfigError::Invalid {
            key: "method",
            value: config.method.name().into(),
            reason: "needs its `rsnn` settings".into(),
        })
    })
}

/// Whether observations are normalized (see the module documentation).
fn normalizes(config: &TrainConfig, rsnn: &RsnnConfig) -> bool {
    config.norm_obs || rsnn.norm_obs
}

fn fresh_state(config: &TrainConfig, rsnn: &RsnnConfig) -> Result<(RunState, RsnnLearner), TrainError> {
    let mut envs = VecEnv::new(&config.env_config(), config.num_envs, config.seed)?;
    let head = head_for_space(envs.action_space());
    let d = envs.obs_dim();
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let gaussian = matches!(head, Head::Continuous { .. });
    let params = init_params(d, rsnn.n_rec, head.n_outputs(), gaussian, &mut rng);
    let learner = RsnnLearner::new(config, rsnn, head, &params, &beta_per_unit(rsnn));
    let raw = envs.reset().to_vec();
    let mut obs_norm = normalizes(config, rsnn).then(|| ObsNormalizer::new(d, config.obs_clip));
    let mut next_obs = raw.clone();
    if let Some(norm) = &mut obs_norm {
        for (row, out) in raw.chunks_exact(d).zip(next_obs.chunks_exact_mut(d)) {
            norm.update_and_normalize(row, out);
        }
    }
    let state = RunState {
        iteration: 0,
        global_step: 0,
        elapsed_s: 0.0,
        rng,
        rew_norm: config.norm_reward.then(|| RewardNormalizer::new(config.num_envs, config.gamma, config.reward_clip)),
        obs_norm,
        next_obs,
        next_raw: raw,
        next_done: vec![false; config.num_envs],
        net_states: vec![RsnnState::zeros(rsnn.n_rec); config.num_envs],
        calibration: VecDeque::new(),
        recent: VecDeque::new(),
        metrics: Vec::new(),
        envs,
    };
    Ok((state, learner))
}

fn load_checkpoint(
    config: &TrainConfig,
    rsnn: &RsnnConfig,
    path: &Path,
) -> Result<(RunState, RsnnLearner), TrainError> {
    let bad = |reason: String| TrainError::Io { path: path.to_path_buf(), reason };
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let ck: Checkpoint = serde_json::from_str(&text)
        .map_err(|e| bad(format!("not a valid RSNN checkpoint ({CHECKPOINT_FORMAT}): {e}")))?;
    if ck.format != CHECKPOINT_FORMAT || ck.format_version != CHECKPOINT_VERSION {
        return Err(TrainError::Resume(format!(
            "{}: checkpoint format {} {} is not supported (this s2act writes {CHECKPOINT_FORMAT} {CHECKPOINT_VERSION})",
            path.display(),
            ck.format,
            ck.format_version
        )));
    }
    if ck.config != *config {
        let a = serde_json::to_value(&ck.config).unwrap_or_default();
        let b = serde_json::to_value(config).unwrap_or_default();
        let differing: Vec<String> = match (a.as_object(), b.as_object()) {
            (Some(a), Some(b)) => a.keys().filter(|k| a.get(*k) != b.get(*k)).cloned().collect(),
            _ => vec![],
        };
        return Err(TrainError::Resume(format!(
            "{}: the checkpoint was written with a different configuration ({}); resume with the run's original options",
            path.display(),
            differing.join(", ")
        )));
    }
    let head = head_for_space(ck.state.envs.action_space());
    let gaussian = matches!(head, Head::Continuous { .. });
    let layout = net::param_layout(ck.state.envs.obs_dim(), rsnn.n_rec, head.n_outputs(), gaussian);
    let found: Vec<(String, Vec<usize>)> = ck.params.iter().map(|p| (p.name.clone(), p.shape.clone())).collect();
    let sizes_ok = ck.params.iter().all(|p| p.values.len() == p.shape.iter().product::<usize>());
    if found != layout || !sizes_ok || ck.state.net_states.len() != config.num_envs {
        return Err(bad("the parameters or network states do not match the configuration's network".into()));
    }
    let mut learner = RsnnLearner::new(config, rsnn, head, &ck.params, &beta_per_unit(rsnn));
    let bytes = unhex(&ck.optimizer).ok_or_else(|| bad("the optimizer state is not hex".into()))?;
    learner.optim = learner
        .optim
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| bad(format!("the optimizer state: {e:?}")))?;
    Ok((ck.state, learner))
}

/// `actor.json` in `dir`.
pub fn actor_path(dir: &Path) -> PathBuf {
    dir.join("actor.json")
}

/// Trains the RSNN of `config` (`method = "rsnn"`) in `out_dir` (see the module
/// documentation for the files), calling `progress` after every iteration; its
/// `ControlFlow::Break` stops the run with a checkpoint.
pub fn train(
    config: &TrainConfig,
    out_dir: &Path,
    options: &RunOptions,
    progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainSummary, TrainError> {
    config.validate()?;
    let rsnn = settings(config)?;
    let files = RunFiles::new(out_dir);
    let (mut st, mut learner) = match (options.resume, files.checkpoint.exists()) {
        (true, true) => load_checkpoint(config, rsnn, &files.checkpoint)?,
        (true, false) => {
            return Err(TrainError::Resume(format!(
                "nothing to resume: {} does not exist",
                files.checkpoint.display()
            )));
        }
        (false, true) => {
            return Err(TrainError::Resume(format!(
                "{} already holds a run; pass --resume to continue it, or choose another output directory",
                out_dir.display()
            )));
        }
        (false, false) => fresh_state(config, rsnn)?,
    };
    let config_json = serde_json::to_string_pretty(config).expect("configurations serialize");
    write_atomic(&files.config, format!("{config_json}\n").as_bytes()).map_err(io_err(&files.config))?;

    let env_config = config.env_config();
    let num_iterations = config.num_iterations();
    let beta = beta_per_unit(rsnn);
    let mut params = learner.module.to_params();
    let mut stopped_early = false;
    let mut last_checkpoint = st.iteration;
    while st.iteration < num_iterations {
        let t0 = Instant::now();
        let iteration = st.iteration + 1;
        let lr = if config.anneal_lr {
            (1.0 - (iteration as f64 - 1.0) / num_iterations as f64) * config.learning_rate
        } else {
            config.learning_rate
        };
        let net = RsnnNet::from_params(&params, beta.clone(), NeuronConsts::new(rsnn));
        let log_std: Vec<f32> = params.get(6).map(|p| p.values.clone()).unwrap_or_default();
        let mut rollout = Rollout::default();
        let collected = collect_rollout(config, &mut st, &net, &learner.head, &log_std, &mut rollout)?;
        let next_value: Vec<f32> = (0..config.num_envs)
            .map(|i| value_from(&net, &st.net_states[i], &st.next_obs[i * net.obs_dim..(i + 1) * net.obs_dim]))
            .collect();
        let (adv, returns) =
            gae(&rollout, config.num_envs, &next_value, &st.next_done, config.gamma, config.gae_lambda);
        let kept = |it: u64| {
            if it == 0 {
                "no checkpoint was written yet".to_string()
            } else {
                format!("the last good checkpoint (iteration {it}) is kept in {}", files.checkpoint.display())
            }
        };
        let update = learner
            .update(&rollout, &collected.states, &adv, &returns, config, lr, &mut st.rng)
            .map_err(|source| TrainError::Numeric { iteration, source, kept: kept(last_checkpoint) })?;
        params = learner.module.to_params();
        if let Some(p) = params.iter().find(|p| p.values.iter().any(|v| !v.is_finite())) {
            let bad = p.values.iter().find(|v| !v.is_finite()).copied().unwrap_or(f32::NAN);
            return Err(TrainError::Numeric {
                iteration,
                source: NumericError::NonFinite { what: "a parameter", value: f64::from(bad), epoch: 0, minibatch: 0 },
                kept: format!("parameter {}: {}", p.name, kept(last_checkpoint)),
            });
        }
        st.iteration = iteration;
        let dt = t0.elapsed().as_secs_f64();
        st.elapsed_s += dt;
        let row = metrics_row(&st, &env_config, &collected, lr, update, config.batch_size() as f64 / dt.max(1e-9));
        st.metrics.push(row);
        let flow = progress(&Progress {
            num_iterations,
            total_steps: num_iterations * config.batch_size() as u64,
            metrics: st.metrics.last().expect("just pushed"),
        });
        let stop = flow.is_break() && iteration < num_iterations;
        if iteration % config.checkpoint_every == 0 || iteration == num_iterations || stop {
            save(config, rsnn, &st, &learner, &params, &files, out_dir)?;
            last_checkpoint = iteration;
        }
        if stop {
            stopped_early = true;
            break;
        }
    }
    if !stopped_early {
        save(config, rsnn, &st, &learner, &params, &files, out_dir)?;
    }
    Ok(TrainSummary {
        out_dir: out_dir.to_path_buf(),
        iterations: st.iteration,
        env_steps: st.global_step,
        wall_time_s: st.elapsed_s,
        stopped_early,
        metrics: st.metrics,
        params,
    })
}

/// The value readout for `obs` from a copy of `state` (the state is not advanced: the
/// bootstrap values of GAE and of truncated episodes look one step ahead).
fn value_from(net: &RsnnNet, state: &RsnnState, obs: &[f32]) -> f32 {
    let mut s = state.clone();
    let mut out = StepOutput::default();
    net.step(&mut s, obs, &mut out);
    out.value
}

/// What a rollout gathered besides the [`Rollout`] itself.
struct Collected {
    /// Each transition's recurrent state at its start, `5 · n_rec` values.
    states: Vec<f32>,
    /// The episodes that ended: outcome, return, length.
    ends: Vec<(Outcome, f64, u32)>,
    /// Spikes per unit over the rollout.
    unit_spikes: Vec<u64>,
    /// Network steps run per unit.
    net_steps: u64,
}

/// Runs `num_steps` steps of every environment into `r`, as the S2Act loop does (reward and
/// observation normalization, truncation bootstraps), with each environment's network state
/// carried along and zeroed when its episode ends.
fn collect_rollout(
    config: &TrainConfig,
    st: &mut RunState,
    net: &RsnnNet,
    head: &Head,
    log_std: &[f32],
    r: &mut Rollout,
) -> Result<Collected, TrainError> {
    let (n, d, ad) = (config.num_envs, net.obs_dim, head.action_dim());
    let mut c = Collected { states: Vec::new(), ends: Vec::new(), unit_spikes: vec![0; net.n_rec], net_steps: 0 };
    let mut actions = vec![0.0f32; n * ad];
    let mut out = StepOutput::default();
    let mut final_norm = vec![0.0f32; d];
    for _ in 0..config.num_steps {
        st.global_step += n as u64;
        r.obs.extend_from_slice(&st.next_obs);
        r.dones.extend_from_slice(&st.next_done);
        for i in 0..n {
            st.net_states[i].push_to(&mut c.states);
            net.step(&mut st.net_states[i], &st.next_obs[i * d..(i + 1) * d], &mut out);
            r.values.push(out.value);
            r.logp.push(head.sample(&out.out, log_std, &mut st.rng, &mut actions[i * ad..(i + 1) * ad]));
            c.unit_spikes.iter_mut().zip(&out.spikes).for_each(|(t, &s)| *t += u64::from(s));
            c.net_steps += u64::from(net.consts.steps_per_action);
            push_calibration(&mut st.calibration, &st.next_raw[i * d..(i + 1) * d], config.calibration_size);
        }
        r.actions.extend_from_slice(&actions);
        let step = st.envs.step(&actions)?;
        st.next_raw.copy_from_slice(step.obs);
        for i in 0..n {
            let (term, trunc) = (step.terminated[i], step.truncated[i]);
            let mut reward = step.rewards[i];
            if let Some(norm) = &mut st.rew_norm {
                reward = norm.normalize(i, reward, term);
            }
            let raw = &st.next_raw[i * d..(i + 1) * d];
            let final_obs = step.final_obs_of(i);
            observe(st.obs_norm.as_mut(), raw, final_obs, &mut st.next_obs[i * d..(i + 1) * d], &mut final_norm);
            if config.truncation == Truncation::Bootstrap && trunc && !term {
                let v = value_from(net, &st.net_states[i], &final_norm);
                reward = (f64::from(reward) + config.gamma * f64::from(v)) as f32;
            }
            r.rewards.push(reward);
            st.next_done[i] = term || trunc;
            if st.next_done[i] {
                st.net_states[i].reset();
            }
            if let Some(e) = step.episodes[i] {
                c.ends.push((e.outcome, e.episode_return, e.length));
                st.recent.push_back(e.outcome);
                if st.recent.len() > RECENT_EPISODES {
                    st.recent.pop_front();
                }
            }
        }
    }
    Ok(c)
}

/// One row of `metrics.csv`; the activity columns carry the recurrent layer's mean rate
/// (spikes per unit and network step) and its busiest unit's rate.
fn metrics_row(
    st: &RunState,
    env: &EnvConfig,
    c: &Collected,
    lr: f64,
    update: UpdateStats,
    steps_per_s: f64,
) -> IterationMetrics {
    let ends = &c.ends;
    let n = ends.len() as f64;
    let mean =
        |f: &dyn Fn(&(Outcome, f64, u32)) -> f64| (!ends.is_empty()).then(|| ends.iter().map(f).sum::<f64>() / n);
    let outcomes = env
        .possible_outcomes()
        .into_iter()
        .map(|o| (o, (!ends.is_empty()).then(|| ends.iter().filter(|e| e.0 == o).count() as f64 / n)))
        .collect();
    let success = env.success_outcome();
    let recent_success = (!st.recent.is_empty())
        .then(|| st.recent.iter().filter(|&&o| o == success).count() as f64 / st.recent.len() as f64);
    let steps = c.net_steps.max(1) as f64;
    let total: u64 = c.unit_spikes.iter().sum();
    let busiest = c.unit_spikes.iter().copied().max().unwrap_or(0);
    IterationMetrics {
        iteration: st.iteration,
        env_steps: st.global_step,
        wall_time_s: st.elapsed_s,
        episodes: ends.len() as u64,
        mean_return: mean(&|e| e.1),
        mean_length: mean(&|e| f64::from(e.2)),
        outcomes,
        recent_success,
        learning_rate: lr,
        update,
        active_fraction: vec![total as f64 / (steps * c.unit_spikes.len().max(1) as f64)],
        max_activation: vec![busiest as f64 / steps],
        steps_per_s,
    }
}

fn save(
    config: &TrainConfig,
    rsnn: &RsnnConfig,
    st: &RunState,
    learner: &RsnnLearner,
    params: &[NamedParam],
    files: &RunFiles,
    out_dir: &Path,
) -> Result<(), TrainError> {
    let net = RsnnNet::from_params(params, beta_per_unit(rsnn), NeuronConsts::new(rsnn));
    let log_std = params.get(6).map(|p| p.values.as_slice());
    let actor = ActorFile::new(config.env.name(), &net, &learner.head, rsnn, st.obs_norm.as_ref(), log_std);
    let actor_file = actor_path(out_dir);
    let text = serde_json::to_string(&actor).expect("actor files serialize");
    write_atomic(&actor_file, format!("{text}\n").as_bytes()).map_err(io_err(&actor_file))?;
    write_atomic(&files.metrics, metrics_csv(&st.metrics).as_bytes()).map_err(io_err(&files.metrics))?;
    let calib = serde_json::to_string(&st.calibration).expect("observations serialize");
    write_atomic(&files.calibration, format!("{calib}\n").as_bytes()).map_err(io_err(&files.calibration))?;
    let optimizer = learner.optim.into_bytes().map_err(|e| TrainError::Io {
        path: files.checkpoint.clone(),
        reason: format!("the optimizer state: {e:?}"),
    })?;
    let ck = Checkpoint {
        format: CHECKPOINT_FORMAT.into(),
        format_version: CHECKPOINT_VERSION,
        config: config.clone(),
        state: st.clone(),
        params: params.to_vec(),
        optimizer: hex(&optimizer),
    };
    let text = serde_json::to_string(&ck).expect("checkpoints serialize");
    write_atomic(&files.checkpoint, text.as_bytes()).map_err(io_err(&files.checkpoint))
}

#[cfg(test)]
mod tests;
