//! A training run: the CleanRL PPO loop over the vectorized environments, with the run's files
//! in one directory — `config.json`, `metrics.csv`, `calibration.json`, `actor.onnx` and
//! `checkpoint.json`, from which [`train`] with `resume` continues exactly (the same numbers as
//! an uninterrupted run: the checkpoint holds the parameters, Adam's state, the generator, the
//! environments' full state, the normalizers and the partial metrics).
//!
//! Progress goes to a callback after every iteration; returning `ControlFlow::Break` stops the
//! run cleanly with a checkpoint (how a user interrupt or a test stops a run early).
//!
//! Over 600 lines because the loop, the checkpoint format it resumes from and the run files
//! must agree field by field for exact resume; keeping them in one file keeps that visible.

use std::collections::VecDeque;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use burn::tensor::Device;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chip_aware::{ChipQuant, ChipScales, measure_scales};
use crate::config::{ConfigError, Method, TrainConfig, Truncation};
use crate::export::{ExportInfo, export_actor};
use crate::files::write_atomic;
use crate::head::{Head, PolicyHead, head_for_space};
use crate::model::{NamedParam, NetShape, NetSnapshot};
use crate::normalize::{ObsNormalizer, RewardNormalizer, observe};
use crate::popsan::{NirInfo, PopSanNet, export_nir};
use crate::ppo::{Learner, NumericError, Rollout, UpdateStats, gae};
use s2act_envs::vec::{VecEnv, VecError};
use s2act_envs::{EnvError, Outcome};

/// The checkpoint format's version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Episodes in the "recent" window of the progress report.
const RECENT_EPISODES: usize = 100;

/// Why a run failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Bad input: the configuration.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// Bad input: the environment could not be built.
    #[error(transparent)]
    Env(#[from] EnvError),
    /// A file could not be read or written.
    #[error("{path}: {reason}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's or the parser's reason.
        reason: String,
    },
    /// Bad input: `--resume` without a checkpoint, a new run over an existing one, or a
    /// checkpoint of another configuration.
    #[error("{0}")]
    Resume(String),
    /// Training produced a NaN or infinity; the run stopped and kept its last checkpoint.
    #[error("iteration {iteration}: {source}; stopped, {kept}")]
    Numeric {
        /// The iteration that failed.
        iteration: u64,
        /// What was not finite.
        source: NumericError,
        /// Which checkpoint is kept.
        kept: String,
    },
    /// A bug: the policy produced an action the environment refused.
    #[error("internal error: the policy's action was refused: {0}")]
    Action(#[from] VecError),
}

/// What one iteration logged (a row of `metrics.csv`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct IterationMetrics {
    /// 1-based iteration.
    pub iteration: u64,
    /// Environment steps so far.
    pub env_steps: u64,
    /// Wall time of the run so far, seconds (summed over resumed sessions).
    pub wall_time_s: f64,
    /// Episodes that ended in this iteration.
    pub episodes: u64,
    /// Their mean return (raw rewards); `None` when none ended.
    pub mean_return: Option<f64>,
    /// Their mean length; `None` when none ended.
    pub mean_length: Option<f64>,
    /// Per possible outcome, the fraction of those episodes (`None` when none ended).
    pub outcomes: Vec<(Outcome, Option<f64>)>,
    /// Success fraction over the last 100 episodes of the run (`None` before the first).
    pub recent_success: Option<f64>,
    /// Learning rate used.
    pub learning_rate: f64,
    /// The update's statistics.
    pub update: UpdateStats,
    /// Per actor hidden layer: fraction of units with `z > 0` on this rollout's observations.
    pub active_fraction: Vec<f64>,
    /// Per actor hidden layer: the largest activation on this rollout's observations.
    pub max_activation: Vec<f64>,
    /// Environment steps per second of this iteration (rollout and update).
    pub steps_per_s: f64,
}

/// Reported to the progress callback after each iteration.
#[derive(Clone, Debug)]
pub struct Progress<'a> {
    /// Iterations of the whole run.
    pub num_iterations: u64,
    /// Environment steps of the whole run.
    pub total_steps: u64,
    /// The iteration just finished.
    pub metrics: &'a IterationMetrics,
}

/// The result of a run.
#[derive(Clone, Debug)]
pub struct TrainSummary {
    /// The run directory.
    pub out_dir: PathBuf,
    /// Iterations done.
    pub iterations: u64,
    /// Environment steps done.
    pub env_steps: u64,
    /// Wall time, seconds (summed over resumed sessions).
    pub wall_time_s: f64,
    /// Whether the callback stopped the run before its last iteration.
    pub stopped_early: bool,
    /// Every iteration's metrics.
    pub metrics: Vec<IterationMetrics>,
    /// The final parameters.
    pub params: Vec<NamedParam>,
}

/// Options of a run that are not hyperparameters.
#[derive(Clone, Debug, Default)]
pub struct RunOptions {
    /// Continue from `out_dir/checkpoint.json`.
    pub resume: bool,
}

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
    calibration: VecDeque<Vec<f32>>,
    recent: VecDeque<Outcome>,
    metrics: Vec<IterationMetrics>,
    /// Chip-aware training: the scales the next iteration rounds with (none before the
    /// first update; absent from checkpoints of float runs).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    chip_scales: Option<ChipScales>,
}

#[derive(Serialize, Deserialize)]
struct Checkpoint {
    format_version: u32,
    config: TrainConfig,
    state: RunState,
    params: Vec<NamedParam>,
    /// Adam's state (burnpack bytes), hex.
    optimizer: String,
}

pub(crate) fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

pub(crate) fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

pub(crate) fn unhex(s: &str) -> Option<Vec<u8>> {
    (0..s.len()).step_by(2).map(|i| s.get(i..i + 2).and_then(|h| u8::from_str_radix(h, 16).ok())).collect()
}

/// The trainer's device: burn's `flex` CPU backend with autodiff.
pub fn device() -> Device {
    Device::flex().autodiff()
}

/// The network shapes and head of a configuration.
pub fn shapes(config: &TrainConfig, envs: &VecEnv) -> (NetShape, Head) {
    let head = head_for_space(envs.action_space());
    let shape = NetShape {
        obs_dim: envs.obs_dim(),
        hidden: config.hidden.clone(),
        n_outputs: head.n_outputs(),
        gaussian: matches!(head, Head::Continuous { .. }),
        popsan: config.popsan.clone().filter(|_| config.method == Method::Popsan),
    };
    (shape, head)
}

fn fresh_state(config: &TrainConfig) -> Result<(RunState, Learner), TrainError> {
    let mut envs = VecEnv::new(&config.env_config(), config.num_envs, config.seed)?;
    let (shape, head) = shapes(config, &envs);
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let source = match &config.fine_tune_from {
        Some(dir) => Some(fine_tune_source(config, &shape, dir)?),
        None => None,
    };
    let params = match &source {
        Some(ck) => ck.params.clone(),
        None => shape.init_params(&mut rng),
    };
    let learner = Learner::new(config, shape, head, &params);
    let d = envs.obs_dim();
    let raw = envs.reset().to_vec();
    let mut obs_norm = match &source {
        Some(ck) => ck.state.obs_norm.clone(),
        None => config.norm_obs.then(|| ObsNormalizer::new(d, config.obs_clip)),
    };
    let mut next_obs = raw.clone();
    if let Some(norm) = &mut obs_norm {
        for (row, out) in raw.chunks_exact(d).zip(next_obs.chunks_exact_mut(d)) {
            norm.update_and_normalize(row, out);
        }
    }
    let mut rew_norm =
        config.norm_reward.then(|| RewardNormalizer::new(config.num_envs, config.gamma, config.reward_clip));
    let mut calibration = VecDeque::new();
    if let Some(ck) = &source {
        // The reward scale the critic was trained with; the running returns start afresh
        // (this run has its own environments).
        if let (Some(fresh), Some(old)) = (&mut rew_norm, &ck.state.rew_norm) {
            fresh.rms = old.rms.clone();
        }
        let skip = ck.state.calibration.len().saturating_sub(config.calibration_size);
        calibration = ck.state.calibration.iter().skip(skip).cloned().collect();
    }
    let mut state = RunState {
        iteration: 0,
        global_step: 0,
        elapsed_s: 0.0,
        rng,
        rew_norm,
        obs_norm,
        next_obs,
        next_raw: raw,
        next_done: vec![false; config.num_envs],
        calibration,
        recent: VecDeque::new(),
        metrics: Vec::new(),
        chip_scales: None,
        envs,
    };
    // Fine-tuning starts with the source's calibration observations, so a chip-aware
    // fine-tune rounds from its first iteration on.
    if let Some(chip) = &config.chip_aware
        && !state.calibration.is_empty()
    {
        state.chip_scales = Some(chip_scales(chip, &state, &params, config.activation()));
    }
    Ok((state, learner))
}

/// The checkpoint of the run a fine-tune starts from, checked against this run: the same
/// scenario, network shape, activation and observation normalization.
fn fine_tune_source(config: &TrainConfig, shape: &NetShape, dir: &Path) -> Result<Checkpoint, TrainError> {
    let path = RunFiles::new(dir).checkpoint;
    let ck = read_checkpoint(&path, " (--fine-tune-from needs a run directory written by `s2act train`)")?;
    let refuse =
        |what: String| Err(TrainError::Resume(format!("{}: cannot fine-tune from this run: {what}", path.display())));
    let (src, dst) = (&ck.config, config);
    if src.env != dst.env {
        return refuse(format!("it was trained on {}, this run is on {}", src.env.name(), dst.env.name()));
    }
    if src.activation() != dst.activation() {
        return refuse(format!("its activation is {:?}, this run's is {:?}", src.activation(), dst.activation()));
    }
    if src.norm_obs != dst.norm_obs {
        return refuse(format!("its norm_obs is {}, this run's is {}", src.norm_obs, dst.norm_obs));
    }
    let layout: Vec<(String, Vec<usize>)> = ck.params.iter().map(|p| (p.name.clone(), p.shape.clone())).collect();
    if layout != shape.param_layout() {
        return refuse(format!("its networks have hidden layers {:?}, this run's have {:?}", src.hidden, dst.hidden));
    }
    Ok(ck)
}

/// Reads and parses a checkpoint of this format version (`hint` is added to a read error).
fn read_checkpoint(path: &Path, hint: &str) -> Result<Checkpoint, TrainError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| TrainError::Io { path: path.to_path_buf(), reason: format!("{e}{hint}") })?;
    let ck: Checkpoint = serde_json::from_str(&text)
        .map_err(|e| TrainError::Io { path: path.to_path_buf(), reason: format!("not a valid checkpoint: {e}") })?;
    if ck.format_version != CHECKPOINT_VERSION {
        return Err(TrainError::Resume(format!(
            "{}: checkpoint format {} is not supported (this s2act writes format {CHECKPOINT_VERSION})",
            path.display(),
            ck.format_version
        )));
    }
    Ok(ck)
}

fn load_checkpoint(config: &TrainConfig, path: &Path) -> Result<(RunState, Learner), TrainError> {
    let ck = read_checkpoint(path, "")?;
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
    let (shape, head) = shapes(config, &ck.state.envs);
    let mut learner = Learner::new(config, shape, head, &ck.params);
    let bytes = unhex(&ck.optimizer)
        .ok_or_else(|| TrainError::Io { path: path.to_path_buf(), reason: "the optimizer state is not hex".into() })?;
    learner.optim = learner
        .optim
        .from_bytes(burn::tensor::Bytes::from_bytes_vec(bytes))
        .map_err(|e| TrainError::Io { path: path.to_path_buf(), reason: format!("the optimizer state: {e:?}") })?;
    Ok((ck.state, learner))
}

/// Files of a run directory.
pub struct RunFiles {
    /// `checkpoint.json`.
    pub checkpoint: PathBuf,
    /// `config.json`.
    pub config: PathBuf,
    /// `metrics.csv`.
    pub metrics: PathBuf,
    /// `calibration.json`.
    pub calibration: PathBuf,
    /// The actor: `actor.onnx`, or the method's file ([`Method::actor_file`]).
    pub actor: PathBuf,
}

impl RunFiles {
    /// The files under `dir` of an S2Act (or ANN) run.
    pub fn new(dir: &Path) -> RunFiles {
        RunFiles::for_method(dir, Method::S2act)
    }

    /// The files under `dir` of a run of `method`.
    pub fn for_method(dir: &Path, method: Method) -> RunFiles {
        RunFiles {
            checkpoint: dir.join("checkpoint.json"),
            config: dir.join("config.json"),
            metrics: dir.join("metrics.csv"),
            calibration: dir.join("calibration.json"),
            actor: dir.join(method.actor_file()),
        }
    }
}

/// Trains `config` in `out_dir` (see the module documentation for the files), calling
/// `progress` after every iteration.
pub fn train(
    config: &TrainConfig,
    out_dir: &Path,
    options: &RunOptions,
    progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainSummary, TrainError> {
    config.validate()?;
    // The recurrent and the R-STDP baselines have their own loops (METHOD.md §6.2, §6.3).
    match config.method {
        Method::Rsnn => return crate::rsnn::train(config, out_dir, options, progress),
        Method::HybridSnn => return crate::hybrid::train(config, out_dir, options, progress),
        Method::S2act | Method::Ann | Method::Popsan => {}
    }
    let files = RunFiles::for_method(out_dir, config.method);
    let exists = files.checkpoint.exists();
    let (mut st, mut learner) = match (options.resume, exists) {
        (true, true) => load_checkpoint(config, &files.checkpoint)?,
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
        (false, false) => fresh_state(config)?,
    };
    let config_json = serde_json::to_string_pretty(config).expect("configurations serialize");
    write_atomic(&files.config, format!("{config_json}\n").as_bytes()).map_err(io_err(&files.config))?;

    let env_config = config.env_config();
    let outcomes = env_config.possible_outcomes();
    let success = env_config.success_outcome();
    let num_iterations = config.num_iterations();
    let act = config.activation();
    let mut params = learner.model.to_params(&learner.shape);
    let mut stopped_early = false;
    let mut rollout = Rollout::default();
    let mut last_checkpoint = st.iteration;
    while st.iteration < num_iterations {
        let t0 = Instant::now();
        let iteration = st.iteration + 1;
        let lr = if config.anneal_lr {
            (1.0 - (iteration as f64 - 1.0) / num_iterations as f64) * config.learning_rate
        } else {
            config.learning_rate
        };
        let quant = config.chip_aware.as_ref().zip(st.chip_scales.clone()).map(|(c, s)| ChipQuant::new(c, s));
        let actor = ActorNet::new(&learner.shape, &params, act, quant.clone());
        let critic = NetSnapshot::from_params(&params, "critic", act);
        let log_std: Vec<f32> =
            params.iter().find(|p| p.name == "log_std").map(|p| p.values.clone()).unwrap_or_default();
        let nets = Nets { head: &learner.head, actor: &actor, critic: &critic, log_std: &log_std };
        let ends = collect_rollout(config, &mut st, &nets, quant.as_ref(), &mut rollout)?;
        let mut seen = Vec::new();
        net_obs(&st, quant.as_ref(), None, &mut seen);
        let next_value: Vec<f32> = seen.chunks_exact(learner.shape.obs_dim).map(|o| critic.forward(o)[0]).collect();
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
            .update(&rollout, &adv, &returns, config, lr, quant.as_ref(), &mut st.rng)
            .map_err(|source| TrainError::Numeric { iteration, source, kept: kept(last_checkpoint) })?;
        params = learner.model.to_params(&learner.shape);
        if let Some(p) = params.iter().find(|p| p.values.iter().any(|v| !v.is_finite())) {
            let bad = p.values.iter().find(|v| !v.is_finite()).copied().unwrap_or(f32::NAN);
            return Err(TrainError::Numeric {
                iteration,
                source: NumericError::NonFinite { what: "a parameter", value: f64::from(bad), epoch: 0, minibatch: 0 },
                kept: format!("parameter {}: {}", p.name, kept(last_checkpoint)),
            });
        }
        if let Some(chip) = &config.chip_aware {
            st.chip_scales = Some(chip_scales(chip, &st, &params, act));
        }
        st.iteration = iteration;
        let dt = t0.elapsed().as_secs_f64();
        st.elapsed_s += dt;
        let (active_fraction, max_activation) = activity(&actor, &rollout.obs, learner.shape.obs_dim);
        let row = metrics_row(&st, &ends, &outcomes, success, lr, update, dt, config, active_fraction, max_activation);
        st.metrics.push(row);
        let flow = progress(&Progress {
            num_iterations,
            total_steps: num_iterations * config.batch_size() as u64,
            metrics: st.metrics.last().expect("just pushed"),
        });
        let stop = flow.is_break() && iteration < num_iterations;
        if iteration % config.checkpoint_every == 0 || iteration == num_iterations || stop {
            save(config, &st, &learner, &params, &files)?;
            last_checkpoint = iteration;
        }
        if stop {
            stopped_early = true;
            break;
        }
    }
    if !stopped_early {
        save(config, &st, &learner, &params, &files)?;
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

/// The actor a rollout runs: the plain-Rust copy of an MLP (with the chip's rounding when
/// chip-aware) or of PopSAN.
enum ActorNet {
    Mlp(NetSnapshot),
    PopSan(PopSanNet),
}

impl ActorNet {
    fn new(
        shape: &NetShape,
        params: &[NamedParam],
        act: crate::activation::Activation,
        quant: Option<ChipQuant>,
    ) -> Self {
        match &shape.popsan {
            Some(cfg) => ActorNet::PopSan(PopSanNet::from_params(params, cfg, shape.obs_dim)),
            None => {
                let mut net = NetSnapshot::from_params(params, "actor", act);
                net.quant = quant;
                ActorNet::Mlp(net)
            }
        }
    }

    /// Phases one dithered forward takes (none for PopSAN).
    fn hidden_units(&self) -> usize {
        match self {
            ActorNet::Mlp(n) => n.hidden_units(),
            ActorNet::PopSan(_) => 0,
        }
    }

    fn forward_at(&self, x: &[f32], phases: Option<&[f32]>, out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
        match self {
            ActorNet::Mlp(n) => n.forward_at(x, phases, out, scratch),
            ActorNet::PopSan(n) => *out = n.forward(x),
        }
    }
}

/// The networks a rollout runs: the head, actor and critic snapshots, and `log σ`.
struct Nets<'a> {
    head: &'a Head,
    actor: &'a ActorNet,
    critic: &'a NetSnapshot,
    log_std: &'a [f32],
}

/// The observations the networks see now, one row per environment: the normalized ones, or,
/// when chip-aware training rounds the inputs, the raw ones rounded as the chip carries them
/// and then normalized with the current statistics (the statistics themselves are updated
/// with the unrounded values, as the exported model's folded normalization is).
/// With `phases` (one per value of every row) the rounding is dithered. Written into `out`,
/// which the rollout reuses from step to step.
fn net_obs(st: &RunState, quant: Option<&ChipQuant>, phases: Option<&[f32]>, out: &mut Vec<f32>) {
    out.clear();
    let Some(q) = quant.filter(|q| q.rounds_inputs()) else { return out.extend_from_slice(&st.next_obs) };
    let d = st.envs.obs_dim();
    out.extend_from_slice(&st.next_raw);
    let mut rounded = vec![0.0f32; d];
    for (i, row) in out.chunks_exact_mut(d).enumerate() {
        rounded.copy_from_slice(row);
        q.observation(&mut rounded, phases.map(|p| &p[i * d..(i + 1) * d]));
        match &st.obs_norm {
            Some(norm) => norm.normalize(&rounded, row),
            None => row.copy_from_slice(&rounded),
        }
    }
}

/// The scales for the next chip-aware iteration: measured on the calibration observations
/// with the parameters just updated (see [`crate::chip_aware`]).
fn chip_scales(
    chip: &crate::chip_aware::ChipAware,
    st: &RunState,
    params: &[NamedParam],
    act: crate::activation::Activation,
) -> ChipScales {
    let actor = NetSnapshot::from_params(params, "actor", act);
    let raw: Vec<&[f32]> = st.calibration.iter().map(Vec::as_slice).collect();
    let normalize = |row: &[f32], out: &mut [f32]| match &st.obs_norm {
        Some(norm) => norm.normalize(row, out),
        None => out.copy_from_slice(row),
    };
    measure_scales(chip, &actor, &raw, &normalize)
}

/// Runs `num_steps` steps of every environment into `r`; returns the episodes that ended.
fn collect_rollout(
    config: &TrainConfig,
    st: &mut RunState,
    nets: &Nets,
    quant: Option<&ChipQuant>,
    r: &mut Rollout,
) -> Result<Vec<(Outcome, f64, u32)>, TrainError> {
    let Nets { head, actor, critic, log_std } = *nets;
    r.clear();
    let n = config.num_envs;
    let d = st.envs.obs_dim();
    let ad = head.action_dim();
    let mut actions = vec![0.0f32; n * ad];
    let (mut out, mut scratch) = (Vec::new(), Vec::new());
    let mut ends = Vec::new();
    let mut final_norm = vec![0.0f32; d];
    let mut seen = Vec::with_capacity(n * d);
    for _ in 0..config.num_steps {
        st.global_step += n as u64;
        // Dithered rounding: fresh phases for every observation value and hidden unit.
        let dither = quant.is_some_and(|q| q.dither);
        let draw = |rng: &mut ChaCha8Rng, len: usize| -> Vec<f32> { (0..len).map(|_| rng.random::<f32>()).collect() };
        let in_phases =
            if dither && quant.is_some_and(ChipQuant::rounds_inputs) { draw(&mut st.rng, n * d) } else { Vec::new() };
        let hidden = actor.hidden_units();
        let phases = if dither { draw(&mut st.rng, n * hidden) } else { Vec::new() };
        net_obs(st, quant, (!in_phases.is_empty()).then_some(in_phases.as_slice()), &mut seen);
        r.obs.extend_from_slice(&seen);
        r.dones.extend_from_slice(&st.next_done);
        r.phases.extend_from_slice(&phases);
        for i in 0..n {
            let row = &seen[i * d..(i + 1) * d];
            critic.forward_into(row, &mut out, &mut scratch);
            r.values.push(out[0]);
            let unit_phases = dither.then(|| &phases[i * hidden..(i + 1) * hidden]);
            actor.forward_at(row, unit_phases, &mut out, &mut scratch);
            let logp = head.sample(&out, log_std, &mut st.rng, &mut actions[i * ad..(i + 1) * ad]);
            r.logp.push(logp);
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
                critic.forward_into(&final_norm, &mut out, &mut scratch);
                reward = (f64::from(reward) + config.gamma * f64::from(out[0])) as f32;
            }
            r.rewards.push(reward);
            st.next_done[i] = term || trunc;
            if let Some(e) = step.episodes[i] {
                ends.push((e.outcome, e.episode_return, e.length));
                st.recent.push_back(e.outcome);
                if st.recent.len() > RECENT_EPISODES {
                    st.recent.pop_front();
                }
            }
        }
    }
    Ok(ends)
}

pub(crate) fn push_calibration(ring: &mut VecDeque<Vec<f32>>, row: &[f32], cap: usize) {
    if cap == 0 {
        return;
    }
    if ring.len() == cap {
        ring.pop_front();
    }
    ring.push_back(row.to_vec());
}

/// Per hidden layer of the actor, the fraction of units above threshold and the largest
/// activation, on up to 256 of the rollout's observations (PopSAN: per spiking layer, the
/// fraction of neurons that spiked and the largest spike rate).
fn activity(actor: &ActorNet, obs: &[f32], d: usize) -> (Vec<f64>, Vec<f64>) {
    let actor = match actor {
        ActorNet::Mlp(n) => n,
        ActorNet::PopSan(n) => return spiking_activity(n, obs, d),
    };
    let hidden = actor.layers.len() - 1;
    let (mut active, mut max) = (vec![0u64; hidden], vec![f64::NEG_INFINITY; hidden]);
    let mut total = vec![0u64; hidden];
    let stride = (obs.len() / d / 256).max(1);
    for x in obs.chunks_exact(d).step_by(stride) {
        actor.for_each_hidden(x, |l, z, a| {
            active[l] += z.iter().filter(|&&v| v > 0.0).count() as u64;
            total[l] += z.len() as u64;
            max[l] = a.iter().fold(max[l], |m, &v| m.max(f64::from(v)));
        });
    }
    (active.iter().zip(&total).map(|(&a, &t)| a as f64 / t.max(1) as f64).collect(), max)
}

fn spiking_activity(net: &PopSanNet, obs: &[f32], d: usize) -> (Vec<f64>, Vec<f64>) {
    let n = net.layers.len();
    let (mut active, mut total, mut max) = (vec![0u64; n], vec![0u64; n], vec![0.0f64; n]);
    let stride = (obs.len() / d / 256).max(1);
    let t = f64::from(net.cfg.timesteps);
    for x in obs.chunks_exact(d).step_by(stride) {
        let (_, counts) = net.run_spikes(&net.encode(x));
        for (l, c) in counts.iter().enumerate() {
            active[l] += c.iter().filter(|&&k| k > 0).count() as u64;
            total[l] += c.len() as u64;
            max[l] = c.iter().fold(max[l], |m, &k| m.max(f64::from(k) / t));
        }
    }
    (active.iter().zip(&total).map(|(&a, &t)| a as f64 / t.max(1) as f64).collect(), max)
}

#[allow(clippy::too_many_arguments)] // one row of the table, assembled from its parts
fn metrics_row(
    st: &RunState,
    ends: &[(Outcome, f64, u32)],
    outcomes: &[Outcome],
    success: Outcome,
    lr: f64,
    update: UpdateStats,
    dt: f64,
    config: &TrainConfig,
    active_fraction: Vec<f64>,
    max_activation: Vec<f64>,
) -> IterationMetrics {
    let n = ends.len() as f64;
    let mean =
        |f: &dyn Fn(&(Outcome, f64, u32)) -> f64| (!ends.is_empty()).then(|| ends.iter().map(f).sum::<f64>() / n);
    let fractions = outcomes
        .iter()
        .map(|&o| (o, (!ends.is_empty()).then(|| ends.iter().filter(|e| e.0 == o).count() as f64 / n)))
        .collect();
    let recent_success = (!st.recent.is_empty())
        .then(|| st.recent.iter().filter(|&&o| o == success).count() as f64 / st.recent.len() as f64);
    IterationMetrics {
        iteration: st.iteration,
        env_steps: st.global_step,
        wall_time_s: st.elapsed_s,
        episodes: ends.len() as u64,
        mean_return: mean(&|e| e.1),
        mean_length: mean(&|e| f64::from(e.2)),
        outcomes: fractions,
        recent_success,
        learning_rate: lr,
        update,
        active_fraction,
        max_activation,
        steps_per_s: config.batch_size() as f64 / dt.max(1e-9),
    }
}

/// A CSV cell: the number, or `NaN` where it is undefined.
fn cell(v: Option<f64>) -> String {
    v.map_or_else(|| "NaN".to_string(), |v| v.to_string())
}

/// The CSV table of a run's metrics.
pub fn metrics_csv(metrics: &[IterationMetrics]) -> String {
    let Some(first) = metrics.first() else { return String::new() };
    let mut header: Vec<String> =
        ["iteration", "env_steps", "wall_time_s", "episodes", "mean_return", "mean_length"].map(String::from).to_vec();
    header.extend(first.outcomes.iter().map(|(o, _)| format!("frac_{}", o.name())));
    header.extend(
        [
            "recent_success",
            "explained_variance",
            "learning_rate",
            "policy_loss",
            "value_loss",
            "entropy",
            "old_approx_kl",
            "approx_kl",
            "clipfrac",
            "grad_norm",
            "gradient_steps",
        ]
        .map(String::from),
    );
    for l in 0..first.active_fraction.len() {
        header.push(format!("active_fraction_{l}"));
        header.push(format!("max_activation_{l}"));
    }
    header.push("steps_per_s".into());
    let mut s = header.join(",");
    s.push('\n');
    for m in metrics {
        let u = &m.update;
        let mut cells = vec![
            m.iteration.to_string(),
            m.env_steps.to_string(),
            format!("{:.3}", m.wall_time_s),
            m.episodes.to_string(),
            cell(m.mean_return),
            cell(m.mean_length),
        ];
        cells.extend(m.outcomes.iter().map(|(_, f)| cell(*f)));
        cells.push(cell(m.recent_success));
        cells.push(cell(u.explained_variance));
        cells.extend(
            [
                m.learning_rate,
                u.policy_loss,
                u.value_loss,
                u.entropy,
                u.old_approx_kl,
                u.approx_kl,
                u.clipfrac,
                u.grad_norm,
            ]
            .map(|v| v.to_string()),
        );
        cells.push(u.gradient_steps.to_string());
        for (a, x) in m.active_fraction.iter().zip(&m.max_activation) {
            cells.push(a.to_string());
            cells.push(x.to_string());
        }
        cells.push(format!("{:.1}", m.steps_per_s));
        s.push_str(&cells.join(","));
        s.push('\n');
    }
    s
}

fn save(
    config: &TrainConfig,
    st: &RunState,
    learner: &Learner,
    params: &[NamedParam],
    files: &RunFiles,
) -> Result<(), TrainError> {
    let log_std = params.iter().find(|p| p.name == "log_std").map(|p| p.values.as_slice());
    let train_config_json = serde_json::to_string(config).expect("configurations serialize");
    let actor_bytes = match &learner.shape.popsan {
        Some(cfg) => {
            let net =
                PopSanNet::from_params(params, cfg, learner.shape.obs_dim).fold_normalization(st.obs_norm.as_ref());
            let obs_clip = st.obs_norm.as_ref().map(|norm| {
                let std = norm.std();
                let bound = |sign: f64| -> Vec<f64> {
                    norm.rms.mean.iter().zip(&std).map(|(m, s)| m + sign * config.obs_clip * s).collect()
                };
                (bound(-1.0), bound(1.0))
            });
            let info = NirInfo {
                env: config.env.name(),
                head: learner.head.to_string(),
                train_config_json,
                log_std,
                obs_clip,
            };
            s2act_hdf5::nir::write(&export_nir(&net, &info))
                .map_err(|e| TrainError::Io { path: files.actor.clone(), reason: format!("writing NIR: {e}") })?
        }
        None => {
            let actor = NetSnapshot::from_params(params, "actor", config.activation());
            let layout = st.envs.obs_layout().expect("at least one environment");
            let info = ExportInfo {
                env: config.env.name(),
                env_config_json: serde_json::to_string(&config.env_config()).expect("configurations serialize"),
                obs_layout: &layout,
                head: &learner.head,
                train_config_json,
                log_std,
            };
            export_actor(&actor, st.obs_norm.as_ref(), &info)
        }
    };
    write_atomic(&files.actor, &actor_bytes).map_err(io_err(&files.actor))?;
    write_atomic(&files.metrics, metrics_csv(&st.metrics).as_bytes()).map_err(io_err(&files.metrics))?;
    let calib = serde_json::to_string(&st.calibration).expect("observations serialize");
    write_atomic(&files.calibration, format!("{calib}\n").as_bytes()).map_err(io_err(&files.calibration))?;
    let optimizer = learner.optim.into_bytes().map_err(|e| TrainError::Io {
        path: files.checkpoint.clone(),
        reason: format!("the optimizer state: {e:?}"),
    })?;
    let ck = Checkpoint {
        format_version: CHECKPOINT_VERSION,
        config: config.clone(),
        state: st.clone(),
        params: params.to_vec(),
        optimizer: hex(&optimizer),
    };
    let text = serde_json::to_string(&ck).expect("checkpoints serialize");
    write_atomic(&files.checkpoint, text.as_bytes()).map_err(io_err(&files.checkpoint))
}
