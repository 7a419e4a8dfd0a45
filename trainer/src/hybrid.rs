//! The Hybrid SNN baseline (Chevtchenko & Ludermir 2021, METHOD.md §6.3): binary features, a
//! fixed sparse spiking layer, and place and action layers learned online by reward-modulated
//! STDP — no gradients, no PPO. [`train`] writes the same run directory as [`crate::run`]
//! (`config.json`, `metrics.csv`, `calibration.json`, `checkpoint.json`, with exact resume)
//! and `actor.json` ([`actor`]) instead of `actor.onnx`.
//!
//! # The network (`networks/SNN_V2/SNN_v2.py` of the authors' sample code)
//!
//! One network step per environment step:
//!
//! 1. **Input.** The binary CNN of the paper is replaced by a one-hot code of the observation
//!    vector ([`code`]): each value is cut into `bits_per_value` (10) equal bins over its
//!    range from ENVS.md and sets the bit of its bin. This is the code the sample itself uses
//!    for a non-image observation (`position_as_input`, `get_discrete_state`), and the paper's
//!    image features only served to make positions recognizable. ctf-1v1 has 6 values (60
//!    bits), ctf-2v2 12 (120), parking 18 (180).
//! 2. **Hidden** (1000 integrate-and-fire units, fixed weights ±1): input bit `i` excites 5 %
//!    of the hidden units drawn from a window of half-width 1.0 · N around `(i / N_in) · N`
//!    (the whole layer) and inhibits 10 % drawn from a window of half-width 0.25 · N, the
//!    inhibition overwriting (`generate_in_h_w`, windows shifted to lie inside the layer). A
//!    unit spikes when its summed input is ≥ 1; all voltages restart from 0 every step. The
//!    hidden trace is +1 for spiking and −1 for silent units.
//! 3. **Place** (100 units, learned): voltages carried from step to step, plus the spiking
//!    hidden units' weights, plus noise N(0, 0.4); winner-take-all (only the first largest
//!    spikes), the winner set to −1, all voltages clipped to [−1, 1]. Eligibility
//!    `z ← z · (1 − 1/τ_place)`, then the hidden trace is added to the winner's column and
//!    clipped to [−1, 1]. Weights `w ← clip(w + z · reward, −10, 1)`, then `w ← w · (1 − 1/2000)`.
//! 4. **Action** (learned): the winner's row of weights plus noise N(0, σ_a), σ_a annealed
//!    linearly 0.4 → 0.1 over 10⁴ network steps, voltages from 0 every step; winner-take-all
//!    within each action dimension. Eligibility `z ← z · (1 − 1/τ_action)`, then +1 at (winner,
//!    chosen action), capped at 1; `w ← clip(w + z · reward, 0, 1)`, then `w ← w · (1 − 1/1000)`.
//! 5. **Time constants.** τ_action grows linearly 1 → 10 and τ_place 1 → 40 over 10⁵ network
//!    steps. The learned weights start at zero.
//!
//! Within a step the weights are updated with the reward (through the traces left by the
//! previous step) and decayed before the layer is propagated, exactly in `step_net`'s order,
//! so a reward received at step `t` acts on the eligibility of step `t`'s spikes at step `t + 1`.
//!
//! # Adaptation for s2act (the project's choices)
//!
//! * **Actions.** Capture-the-flag: one group of 5 action neurons per blue agent (stay, left,
//!   down, right, up), the winner is the agent's action (ctf-2v2: two groups, one policy for
//!   both agents). Parking: each of the 2 action dimensions (acceleration, steering) is a
//!   group of 3 neurons for −1, 0, +1, as in the sample's `action_per_dim = 3`; the values are
//!   the environment's normalized actions, so acceleration is −5, 0 or +5 m/s² and steering
//!   −π/4, 0 or +π/4.
//! * **Reward.** As the paper: +1 only at the goal, nothing else (no penalties, no shaping,
//!   the environment's own reward is ignored). The goal is the scenario's success outcome
//!   (ENVS.md §1.17, §2.14): a flag capture in capture-the-flag, `success` (parked within the
//!   goal tolerance) in parking. Every other ending (defeat, lost flag, crash, wall, time-up)
//!   gives 0. The goal always ends the episode, so, as in `learn()`, every finished episode gets
//!   one extra network step on its final observation that carries the reward (1 at the goal,
//!   else 0) and whose action is discarded; the next episode's first step carries 0.
//!   Voltages and traces are not reset between episodes (the sample never resets them).
//! * **Parallel environments.** The `num_envs` environments are interleaved into one stream
//!   of network steps of one network: each environment keeps its own place voltages and
//!   eligibility traces (a reward credits that environment's own recent spikes), the weights
//!   are shared, and every network step decays the weights and advances the schedules. With
//!   one environment this is the sample's loop exactly; with `n` the learning-to-forgetting
//!   ratio per experienced step is the same. Environments are stepped in index order.
//! * **Randomness.** The input windows' shuffles and every noise draw (place units in order,
//!   then action neurons in order, per network step) come from the run's ChaCha8 generator
//!   seeded with `config.seed`; the environments have their own seeded streams (`VecEnv`).
//! * **Numbers.** Voltages, weights and traces are f32, as the sample's arrays; the decays
//!   set results below f32's smallest normal number to zero (flush-to-zero, for speed).
//! * **Greedy actor** ([`actor::HybridPolicy`]): the same network without noise, winners by
//!   first argmax (ties, e.g. an untrained all-zero action row, go to the first neuron: stay,
//!   or −1 in parking), place voltages carried within an episode and cleared at its start.
//!
//! # Run files
//!
//! `metrics.csv` has one row per `num_envs × num_steps` steps, with the episodes, returns (the
//! environment's own rewards) and outcomes of the S2Act loop. PPO's columns keep their
//! defaults (zero losses, no explained variance, zero learning rate and gradient steps): this
//! learner has none. `active_fraction_0` / `max_activation_0` are the hidden layer's mean
//! fraction of spiking units and largest voltage; `active_fraction_1` / `max_activation_1` the
//! fraction of place units that won at least once in the row and the largest winning voltage.

pub mod actor;
pub mod code;
pub mod net;

use std::collections::{BTreeSet, VecDeque};
use std::ops::ControlFlow;
use std::path::Path;
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::{ConfigError, HybridConfig, Method, TrainConfig};
use crate::files::write_atomic;
use crate::model::NamedParam;
use crate::ppo::UpdateStats;
use crate::run::{IterationMetrics, Progress, RunFiles, RunOptions, TrainError, TrainSummary, metrics_csv};
use actor::ActorFile;
use code::FeatureCode;
use net::{Network, Schedule, Scratch, StepActivity, Traces};
use s2act_envs::vec::VecEnv;
use s2act_envs::{ActionSpace, EnvConfig, Outcome};

/// The `format` string of a Hybrid SNN `checkpoint.json`.
pub const CHECKPOINT_FORMAT: &str = "s2act-hybrid-checkpoint";
/// Its version.
pub const CHECKPOINT_VERSION: u32 = 1;

/// Episodes in the "recent" window of the progress report (as the S2Act loop).
const RECENT_EPISODES: usize = 100;

/// The online learner: the network, the count of network steps the schedules run on, and the
/// feature code and action values it was built for.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Learner {
    /// The weights.
    pub network: Network,
    /// Network steps taken (each one advances the schedules).
    pub net_steps: u64,
    /// The observation code.
    pub features: FeatureCode,
    /// The environment action value of each neuron of a group.
    pub action_values: Vec<f32>,
}

impl Learner {
    /// A fresh learner for `envs` (fixed input weights drawn from `rng`, learned weights zero).
    pub fn new(c: &HybridConfig, env_config: &EnvConfig, envs: &VecEnv, rng: &mut ChaCha8Rng) -> Learner {
        let probe = envs.envs().first().cloned().or_else(|| env_config.build(0).ok());
        let features = match &probe {
            Some(env) => FeatureCode::for_env(env_config, env, c.bits_per_value),
            None => {
                FeatureCode { kind: "one-hot".into(), bits_per_value: c.bits_per_value, names: vec![], ranges: vec![] }
            }
        };
        let (groups, action_values) = match envs.action_space() {
            ActionSpace::Discrete(sizes) => {
                (sizes.len(), (0..sizes.first().copied().unwrap_or(5)).map(|a| a as f32).collect())
            }
            ActionSpace::Continuous(n) => (*n, vec![-1.0, 0.0, 1.0]),
        };
        let network = Network::new(c, features.n_bits(), groups, action_values.len(), rng);
        Learner { network, net_steps: 0, features, action_values }
    }

    /// One learning step on `obs` for the environment whose state is `traces`; the chosen
    /// action values go into `action`.
    #[allow(clippy::too_many_arguments)] // the step's inputs and its reusable buffers
    pub fn step(
        &mut self,
        c: &HybridConfig,
        traces: &mut Traces,
        obs: &[f32],
        reward: f32,
        rng: &mut ChaCha8Rng,
        buf: &mut Buffers,
        action: &mut [f32],
    ) -> StepActivity {
        self.net_steps += 1;
        let schedule = Schedule::at(c, self.net_steps);
        self.features.encode(obs, &mut buf.active);
        let act =
            self.network.learn_step(&schedule, traces, &buf.active, reward, rng, &mut buf.scratch, &mut buf.chosen);
        self.write_action(&buf.chosen, action);
        act
    }

    /// A greedy decision (as [`actor::HybridPolicy`] takes it) with the place voltages `place_v`.
    pub fn greedy(&self, obs: &[f32], place_v: &mut [f32], buf: &mut Buffers, action: &mut [f32]) {
        self.features.encode(obs, &mut buf.active);
        self.network.greedy(&buf.active, place_v, &mut buf.scratch, &mut buf.chosen);
        self.write_action(&buf.chosen, action);
    }

    fn write_action(&self, chosen: &[usize], action: &mut [f32]) {
        let per = self.network.per_group;
        for (g, (slot, &c)) in action.iter_mut().zip(chosen).enumerate() {
            *slot = self.action_values[c - g * per];
        }
    }

    /// The learned and fixed weights as named parameters (`hybrid.input_hidden`
    /// `[n_input, n_hidden]` with ±1 entries, `hybrid.hidden_place`, `hybrid.place_action`).
    pub fn params(&self) -> Vec<NamedParam> {
        let n = &self.network;
        let mut input = vec![0.0f32; n.n_input * n.n_hidden];
        for i in 0..n.n_input {
            n.input_on[i].iter().for_each(|&h| input[i * n.n_hidden + h as usize] = 1.0);
            n.input_off[i].iter().for_each(|&h| input[i * n.n_hidden + h as usize] = -1.0);
        }
        vec![
            NamedParam { name: "hybrid.input_hidden".into(), shape: vec![n.n_input, n.n_hidden], values: input },
            NamedParam {
                name: "hybrid.hidden_place".into(),
                shape: vec![n.n_hidden, n.n_place],
                values: n.hidden_place.clone(),
            },
            NamedParam {
                name: "hybrid.place_action".into(),
                shape: vec![n.n_place, n.n_action()],
                values: n.place_action.clone(),
            },
        ]
    }
}

/// Reusable buffers of a network step.
#[derive(Clone, Debug, Default)]
pub struct Buffers {
    active: Vec<usize>,
    chosen: Vec<usize>,
    scratch: Scratch,
}

/// Everything that evolves during a run.
#[derive(Clone, Debug, Serialize, Deserialize)]
struct RunState {
    iteration: u64,
    global_step: u64,
    elapsed_s: f64,
    rng: ChaCha8Rng,
    envs: VecEnv,
    next_raw: Vec<f32>,
    learner: Learner,
    traces: Vec<Traces>,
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
}

/// The layers' activity over one metrics row.
#[derive(Default)]
struct RowActivity {
    steps: u64,
    hidden_spikes: u64,
    max_hidden_v: i32,
    winners: BTreeSet<usize>,
    max_winner_v: f32,
}

impl RowActivity {
    fn add(&mut self, a: &StepActivity) {
        if self.steps == 0 || a.winner_v > self.max_winner_v {
            self.max_winner_v = a.winner_v;
        }
        self.steps += 1;
        self.hidden_spikes += a.hidden_spikes as u64;
        self.max_hidden_v = self.max_hidden_v.max(a.max_hidden_v);
        self.winners.insert(a.winner);
    }
}

fn io_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::Io { path: path.to_path_buf(), reason: e.to_string() }
}

/// The settings of a Hybrid SNN configuration (validated).
fn settings(config: &TrainConfig) -> Result<&HybridConfig, TrainError> {
    if config.method != Method::HybridSnn {
        return Err(TrainError::Config(ConfigError::Invalid {
            key: "method",
            value: config.method.name().into(),
            reason: "hybrid::train runs method hybrid-snn only".into(),
        }));
    }
    let c = config.hybrid.as_ref().ok_or_else(|| {
        TrainError::Config(ConfigError::Invalid {
            key: "method",
            value: "hybrid-snn".into(),
            reason: "needs its `hybrid` settings".into(),
        })
    })?;
    c.validate()?;
    Ok(c)
}

fn fresh_state(config: &TrainConfig, c: &HybridConfig) -> Result<RunState, TrainError> {
    let env_config = config.env_config();
    let mut envs = VecEnv::new(&env_config, config.num_envs, config.seed)?;
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let learner = Learner::new(c, &env_config, &envs, &mut rng);
    let traces = (0..config.num_envs).map(|_| learner.network.traces()).collect();
    let next_raw = envs.reset().to_vec();
    Ok(RunState {
        iteration: 0,
        global_step: 0,
        elapsed_s: 0.0,
        rng,
        envs,
        next_raw,
        learner,
        traces,
        calibration: VecDeque::new(),
        recent: VecDeque::new(),
        metrics: Vec::new(),
    })
}

fn load_checkpoint(config: &TrainConfig, path: &Path) -> Result<RunState, TrainError> {
    let text = std::fs::read_to_string(path).map_err(io_err(path))?;
    let bad = |reason: String| TrainError::Io { path: path.to_path_buf(), reason };
    let value: serde_json::Value = serde_json::from_str(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
    if value.get("format").and_then(|f| f.as_str()) != Some(CHECKPOINT_FORMAT) {
        return Err(TrainError::Resume(format!(
            "{}: not a hybrid-snn checkpoint (field `format` is not \"{CHECKPOINT_FORMAT}\"); resume it with its own method",
            path.display()
        )));
    }
    let ck: Checkpoint =
        serde_json::from_value(value).map_err(|e| bad(format!("not a valid hybrid-snn checkpoint: {e}")))?;
    if ck.format_version != CHECKPOINT_VERSION {
        return Err(TrainError::Resume(format!(
            "{}: checkpoint format {} is not supported (this s2act writes format {CHECKPOINT_VERSION})",
            path.display(),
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
    let st = ck.state;
    let n = &st.learner.network;
    let consistent = st.traces.len() == config.num_envs
        && st.envs.num_envs() == config.num_envs
        && st.next_raw.len() == config.num_envs * st.envs.obs_dim()
        && st.traces.iter().all(|t| {
            t.hidden_place.len() == n.n_hidden * n.n_place
                && t.place_v.len() == n.n_place
                && t.place_action.len() == n.n_place * n.n_action()
        });
    if !consistent {
        return Err(bad("the environments, traces and network shapes do not agree".into()));
    }
    Ok(st)
}

/// Trains the Hybrid SNN of `config` (method `hybrid-snn`) in `out_dir`, calling `progress`
/// after every metrics row; `ControlFlow::Break` stops with a checkpoint, and
/// `options.resume` continues from `checkpoint.json` exactly.
pub fn train(
    config: &TrainConfig,
    out_dir: &Path,
    options: &RunOptions,
    progress: &mut dyn FnMut(&Progress) -> ControlFlow<()>,
) -> Result<TrainSummary, TrainError> {
    config.validate()?;
    let c = settings(config)?;
    let files = RunFiles::new(out_dir);
    let actor_path = out_dir.join(Method::HybridSnn.actor_file());
    let mut st = match (options.resume, files.checkpoint.exists()) {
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
        (false, false) => fresh_state(config, c)?,
    };
    let config_json = serde_json::to_string_pretty(config).expect("configurations serialize");
    write_atomic(&files.config, format!("{config_json}\n").as_bytes()).map_err(io_err(&files.config))?;
    let env_config = config.env_config();
    let outcomes = env_config.possible_outcomes();
    let success = env_config.success_outcome();
    let num_iterations = config.num_iterations();
    let mut stopped_early = false;
    let mut buf = Buffers::default();
    while st.iteration < num_iterations {
        let t0 = Instant::now();
        let mut activity = RowActivity::default();
        let ends = collect(config, c, &mut st, success, &mut buf, &mut activity)?;
        st.iteration += 1;
        let dt = t0.elapsed().as_secs_f64();
        st.elapsed_s += dt;
        let row = metrics_row(&st, &ends, &outcomes, success, dt, config, &activity);
        st.metrics.push(row);
        let flow = progress(&Progress {
            num_iterations,
            total_steps: num_iterations * config.batch_size() as u64,
            metrics: st.metrics.last().expect("just pushed"),
        });
        let stop = flow.is_break() && st.iteration < num_iterations;
        if st.iteration % config.checkpoint_every == 0 || st.iteration == num_iterations || stop {
            save(config, &st, &files, &actor_path)?;
        }
        if stop {
            stopped_early = true;
            break;
        }
    }
    if !stopped_early {
        save(config, &st, &files, &actor_path)?;
    }
    Ok(TrainSummary {
        out_dir: out_dir.to_path_buf(),
        iterations: st.iteration,
        env_steps: st.global_step,
        wall_time_s: st.elapsed_s,
        stopped_early,
        params: st.learner.params(),
        metrics: st.metrics,
    })
}

/// `num_steps` steps of every environment with learning; returns the episodes that ended.
fn collect(
    config: &TrainConfig,
    c: &HybridConfig,
    st: &mut RunState,
    success: Outcome,
    buf: &mut Buffers,
    activity: &mut RowActivity,
) -> Result<Vec<(Outcome, f64, u32)>, TrainError> {
    let n = config.num_envs;
    let d = st.envs.obs_dim();
    let ad = st.envs.action_space().dim();
    let mut actions = vec![0.0f32; n * ad];
    let mut discarded = vec![0.0f32; ad];
    let mut ends = Vec::new();
    for _ in 0..config.num_steps {
        st.global_step += n as u64;
        for i in 0..n {
            let obs = &st.next_raw[i * d..(i + 1) * d];
            push_calibration(&mut st.calibration, obs, config.calibration_size);
            // The goal reward always ends an episode, so a step's own reward is always 0 here;
            // it is delivered by the extra step below.
            let a =
                st.learner.step(c, &mut st.traces[i], obs, 0.0, &mut st.rng, buf, &mut actions[i * ad..(i + 1) * ad]);
            activity.add(&a);
        }
        let step = st.envs.step(&actions)?;
        st.next_raw.copy_from_slice(step.obs);
        for i in 0..n {
            let Some(end) = step.episodes[i] else { continue };
            let final_obs = step.final_obs_of(i).expect("an ended episode has a final observation");
            let reward = if end.outcome == success { 1.0 } else { 0.0 };
            let a = st.learner.step(c, &mut st.traces[i], final_obs, reward, &mut st.rng, buf, &mut discarded);
            activity.add(&a);
            ends.push((end.outcome, end.episode_return, end.length));
            st.recent.push_back(end.outcome);
            if st.recent.len() > RECENT_EPISODES {
                st.recent.pop_front();
            }
        }
    }
    Ok(ends)
}

fn push_calibration(ring: &mut VecDeque<Vec<f32>>, row: &[f32], cap: usize) {
    if cap == 0 {
        return;
    }
    if ring.len() == cap {
        ring.pop_front();
    }
    ring.push_back(row.to_vec());
}

fn metrics_row(
    st: &RunState,
    ends: &[(Outcome, f64, u32)],
    outcomes: &[Outcome],
    success: Outcome,
    dt: f64,
    config: &TrainConfig,
    activity: &RowActivity,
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
    let net = &st.learner.network;
    let steps = activity.steps.max(1) as f64;
    IterationMetrics {
        iteration: st.iteration,
        env_steps: st.global_step,
        wall_time_s: st.elapsed_s,
        episodes: ends.len() as u64,
        mean_return: mean(&|e| e.1),
        mean_length: mean(&|e| f64::from(e.2)),
        outcomes: fractions,
        recent_success,
        learning_rate: 0.0,
        update: UpdateStats::default(),
        active_fraction: vec![
            activity.hidden_spikes as f64 / steps / net.n_hidden as f64,
            activity.winners.len() as f64 / net.n_place as f64,
        ],
        max_activation: vec![f64::from(activity.max_hidden_v), f64::from(activity.max_winner_v)],
        steps_per_s: config.batch_size() as f64 / dt.max(1e-9),
    }
}

/// The actor file of the run's current network.
fn actor_file(config: &TrainConfig, learner: &Learner) -> ActorFile {
    let env_config = serde_json::to_value(config.env_config()).expect("configurations serialize");
    ActorFile::new(
        config.env.name(),
        env_config,
        learner.features.clone(),
        learner.action_values.clone(),
        learner.network.clone(),
    )
}

fn save(config: &TrainConfig, st: &RunState, files: &RunFiles, actor_path: &Path) -> Result<(), TrainError> {
    let actor = serde_json::to_string(&actor_file(config, &st.learner)).expect("actors serialize");
    write_atomic(actor_path, format!("{actor}\n").as_bytes()).map_err(io_err(actor_path))?;
    write_atomic(&files.metrics, metrics_csv(&st.metrics).as_bytes()).map_err(io_err(&files.metrics))?;
    let calib = serde_json::to_string(&st.calibration).expect("observations serialize");
    write_atomic(&files.calibration, format!("{calib}\n").as_bytes()).map_err(io_err(&files.calibration))?;
    let ck = Checkpoint {
        format: CHECKPOINT_FORMAT.into(),
        format_version: CHECKPOINT_VERSION,
        config: config.clone(),
        state: st.clone(),
    };
    let text = serde_json::to_string(&ck).expect("checkpoints serialize");
    write_atomic(&files.checkpoint, text.as_bytes()).map_err(io_err(&files.checkpoint))
}

#[cfg(test)]
mod tests;
