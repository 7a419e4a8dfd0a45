//! `actor.json`, the RSNN's self-describing actor file, and [`RsnnPolicy`], which loads it and
//! acts in `s2act_envs::eval` with one network state per environment.
//!
//! Neither ONNX nor NIR carries a recurrent layer with threshold adaptation and refractory
//! counters (see [`crate::config::Method::actor_file`]), so the file holds the weights in
//! PyTorch layout (`[out, in]`, row-major), the neuron constants exactly as the forward uses
//! them (decays per network step, as `f32`), and the observation normalizer; a loaded policy
//! computes the same numbers as the training rollouts, bit for bit.

use std::path::{Path, PathBuf};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::net::{NeuronConsts, RsnnNet, RsnnState, StepOutput};
use crate::config::RsnnConfig;
use crate::head::{Head, PolicyHead};
use crate::normalize::{NORM_EPS, ObsNormalizer, RunningMeanStd};
use s2act_envs::eval::{Policy, PolicyError};

/// `actor.json`'s `format`.
pub const ACTOR_FORMAT: &str = "s2act-rsnn-actor";
/// `actor.json`'s `version`.
pub const ACTOR_VERSION: u32 = 1;

/// The observation normalizer of `actor.json`: `clamp((o − mean) / sqrt(var + epsilon), ±clip)`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObsNormFile {
    /// Mean per observation value.
    pub mean: Vec<f64>,
    /// Variance per observation value.
    pub var: Vec<f64>,
    /// The clip bound.
    pub clip: f64,
    /// The epsilon under the square root.
    pub epsilon: f64,
}

/// The contents of `actor.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorFile {
    /// [`ACTOR_FORMAT`].
    pub format: String,
    /// [`ACTOR_VERSION`].
    pub version: u32,
    /// `"rsnn"`.
    pub method: String,
    /// The scenario it was trained on (`ctf-1v1`, …).
    pub env: String,
    /// Observation length.
    pub obs_dim: usize,
    /// Recurrent units.
    pub n_rec: usize,
    /// The observation normalizer, when the run normalized.
    pub obs_norm: Option<ObsNormFile>,
    /// How the policy readout becomes an action.
    pub head: Head,
    /// The run's RSNN settings (time constants and all; informative, the forward uses
    /// `neurons`).
    pub settings: RsnnConfig,
    /// The constants the forward uses.
    pub neurons: NeuronConsts,
    /// Threshold adaptation per unit (0 for LIF units).
    pub beta: Vec<f32>,
    /// `[n_rec, obs_dim]`.
    pub w_in: Vec<f32>,
    /// `[n_rec, n_rec]`, from column to row.
    pub w_rec: Vec<f32>,
    /// `[n_outputs, n_rec]`.
    pub w_out: Vec<f32>,
    /// `[n_outputs]`.
    pub b_out: Vec<f32>,
    /// `[n_rec]`.
    pub w_value: Vec<f32>,
    /// The value readout's bias.
    pub b_value: f32,
    /// `log σ` of a Gaussian head (sampled actions); absent for categorical heads.
    pub log_std: Option<Vec<f32>>,
}

impl ActorFile {
    /// The file of a network.
    pub fn new(
        env: &str,
        net: &RsnnNet,
        head: &Head,
        settings: &RsnnConfig,
        norm: Option<&ObsNormalizer>,
        log_std: Option<&[f32]>,
    ) -> ActorFile {
        ActorFile {
            format: ACTOR_FORMAT.into(),
            version: ACTOR_VERSION,
            method: "rsnn".into(),
            env: env.into(),
            obs_dim: net.obs_dim,
            n_rec: net.n_rec,
            obs_norm: norm.map(|n| ObsNormFile {
                mean: n.rms.mean.clone(),
                var: n.rms.var.clone(),
                clip: n.clip,
                epsilon: NORM_EPS,
            }),
            head: head.clone(),
            settings: settings.clone(),
            neurons: net.consts.clone(),
            beta: net.beta.clone(),
            w_in: net.w_in.clone(),
            w_rec: net.w_rec.clone(),
            w_out: net.w_out.clone(),
            b_out: net.b_out.clone(),
            w_value: net.w_value.clone(),
            b_value: net.b_value,
            log_std: log_std.map(<[f32]>::to_vec),
        }
    }

    /// Checks every field against the others; the error names the field.
    pub fn check(&self) -> Result<(), String> {
        if self.format != ACTOR_FORMAT {
            return Err(format!("field `format`: \"{}\" is not \"{ACTOR_FORMAT}\"", self.format));
        }
        if self.version != ACTOR_VERSION {
            return Err(format!(
                "field `version`: {} is not supported (this s2act reads {ACTOR_VERSION})",
                self.version
            ));
        }
        if self.method != "rsnn" {
            return Err(format!("field `method`: \"{}\" is not \"rsnn\"", self.method));
        }
        let (d, n, o) = (self.obs_dim, self.n_rec, self.head.n_outputs());
        if d == 0 || n == 0 || o == 0 {
            return Err(format!("fields `obs_dim`, `n_rec`, `head`: need at least 1 each, got {d}, {n}, {o} outputs"));
        }
        let lengths = [
            ("beta", self.beta.len(), n, format!("n_rec {n}")),
            ("w_in", self.w_in.len(), n * d, format!("n_rec {n} × obs_dim {d}")),
            ("w_rec", self.w_rec.len(), n * n, format!("n_rec {n} × n_rec {n}")),
            ("w_out", self.w_out.len(), o * n, format!("{o} outputs × n_rec {n}")),
            ("b_out", self.b_out.len(), o, format!("{o} outputs")),
            ("w_value", self.w_value.len(), n, format!("n_rec {n}")),
        ];
        for (field, found, expected, what) in lengths {
            if found != expected {
                return Err(format!("field `{field}`: expected {expected} values ({what}), found {found}"));
            }
        }
        let gaussian = matches!(self.head, Head::Continuous { .. });
        match (&self.log_std, gaussian) {
            (Some(ls), true) if ls.len() != o => {
                return Err(format!("field `log_std`: expected {o} values, found {}", ls.len()));
            }
            (None, true) => return Err("field `log_std`: a Gaussian head needs it".into()),
            (Some(_), false) => return Err("field `log_std`: a categorical head has none".into()),
            _ => {}
        }
        let weights = [
            ("beta", &self.beta),
            ("w_in", &self.w_in),
            ("w_rec", &self.w_rec),
            ("w_out", &self.w_out),
            ("b_out", &self.b_out),
            ("w_value", &self.w_value),
        ];
        for (field, values) in weights {
            if let Some(k) = values.iter().position(|v| !v.is_finite()) {
                return Err(format!("field `{field}`: value {k} is {}", values[k]));
            }
        }
        if !self.b_value.is_finite() {
            return Err(format!("field `b_value`: {} is not finite", self.b_value));
        }
        self.check_neurons()?;
        self.check_norm()
    }

    fn check_neurons(&self) -> Result<(), String> {
        let c = &self.neurons;
        for (key, v) in [("alpha", c.alpha), ("rho", c.rho), ("kappa", c.kappa)] {
            if !(0.0..1.0).contains(&v) {
                return Err(format!("field `neurons.{key}`: {v} is not a decay in [0, 1)"));
            }
        }
        if !(c.v_th.is_finite() && c.v_th > 0.0) {
            return Err(format!("field `neurons.v_th`: {} is not a positive threshold", c.v_th));
        }
        if c.steps_per_action == 0 {
            return Err("field `neurons.steps_per_action`: must be at least 1".into());
        }
        Ok(())
    }

    fn check_norm(&self) -> Result<(), String> {
        let Some(norm) = &self.obs_norm else { return Ok(()) };
        for (field, values) in [("mean", &norm.mean), ("var", &norm.var)] {
            if values.len() != self.obs_dim {
                return Err(format!(
                    "field `obs_norm.{field}`: expected {} values (obs_dim), found {}",
                    self.obs_dim,
                    values.len()
                ));
            }
        }
        if let Some(k) = norm.var.iter().position(|v| !(v.is_finite() && *v >= 0.0)) {
            return Err(format!("field `obs_norm.var`: value {k} is {}", norm.var[k]));
        }
        if norm.epsilon != NORM_EPS {
            return Err(format!("field `obs_norm.epsilon`: {} (this s2act normalizes with {NORM_EPS})", norm.epsilon));
        }
        if !(norm.clip.is_finite() && norm.clip > 0.0) {
            return Err(format!("field `obs_norm.clip`: {} is not a positive bound", norm.clip));
        }
        Ok(())
    }

    /// The network of a checked file.
    pub fn net(&self) -> RsnnNet {
        RsnnNet::new(
            self.obs_dim,
            self.w_in.clone(),
            self.w_rec.clone(),
            self.w_out.clone(),
            self.b_out.clone(),
            self.w_value.clone(),
            self.b_value,
            self.beta.clone(),
            self.neurons.clone(),
        )
    }

    /// The normalizer of a checked file.
    pub fn normalizer(&self) -> Option<ObsNormalizer> {
        self.obs_norm.as_ref().map(|n| ObsNormalizer {
            rms: RunningMeanStd { mean: n.mean.clone(), var: n.var.clone(), count: 0.0 },
            clip: n.clip,
        })
    }
}

/// A trained RSNN acting in evaluations: greedy (argmax per categorical, Gaussian mean) or
/// sampled from a seeded generator, with each environment's network state kept by its index
/// and reset by [`Policy::episode_start`].
pub struct RsnnPolicy {
    path: PathBuf,
    net: RsnnNet,
    head: Head,
    obs_norm: Option<ObsNormalizer>,
    log_std: Vec<f32>,
    sampling: Option<ChaCha8Rng>,
    states: Vec<RsnnState>,
    step: StepOutput,
    normalized: Vec<f32>,
    seconds: f64,
    decisions: u64,
    calls: u64,
    spikes: u64,
}

impl RsnnPolicy {
    /// Loads `actor.json`; `sample_seed` samples actions from a generator with that seed,
    /// `None` acts greedily. The error names the file and the field.
    pub fn load(path: &Path, sample_seed: Option<u64>) -> Result<RsnnPolicy, String> {
        let p = path.display();
        let text = std::fs::read_to_string(path).map_err(|e| format!("{p}: {e}"))?;
        let file: ActorFile =
            serde_json::from_str(&text).map_err(|e| format!("{p}: not an RSNN actor file ({ACTOR_FORMAT}): {e}"))?;
        file.check().map_err(|e| format!("{p}: {e}"))?;
        Ok(RsnnPolicy::from_file(path, &file, sample_seed))
    }

    /// The policy of a checked file (`path` names it in messages).
    pub fn from_file(path: &Path, file: &ActorFile, sample_seed: Option<u64>) -> RsnnPolicy {
        RsnnPolicy {
            path: path.to_path_buf(),
            net: file.net(),
            head: file.head.clone(),
            obs_norm: file.normalizer(),
            log_std: file.log_std.clone().unwrap_or_default(),
            sampling: sample_seed.map(ChaCha8Rng::seed_from_u64),
            states: Vec::new(),
            step: StepOutput::default(),
            normalized: vec![0.0; file.obs_dim],
            seconds: 0.0,
            decisions: 0,
            calls: 0,
            spikes: 0,
        }
    }

    /// The network.
    pub fn net(&self) -> &RsnnNet {
        &self.net
    }

    /// The policy readout and value for `obs` in environment `env`, advancing its state
    /// (normalizing first, as in training).
    pub fn forward(&mut self, env: usize, obs: &[f32]) -> (&[f32], f32) {
        if self.states.len() <= env {
            self.states.resize(env + 1, RsnnState::zeros(self.net.n_rec));
        }
        match &self.obs_norm {
            Some(norm) => norm.normalize(obs, &mut self.normalized),
            None => self.normalized.copy_from_slice(obs),
        }
        self.net.step(&mut self.states[env], &self.normalized, &mut self.step);
        self.spikes += self.step.spikes.iter().map(|&s| u64::from(s)).sum::<u64>();
        self.decisions += 1;
        (&self.step.out, self.step.value)
    }

    /// Mean spikes per decision (all units, all network steps of a decision) and mean
    /// synaptic events per decision (each spike reaches `n_rec − 1` recurrent synapses and
    /// the `n_outputs + 1` readout synapses). The input layer is dense on a CPU,
    /// `obs_dim · n_rec` multiply-adds per decision, and not counted here.
    pub fn activity(&self) -> (f64, f64) {
        let spikes = self.spikes as f64 / self.decisions.max(1) as f64;
        (spikes, spikes * self.net.fan_out() as f64)
    }
}

impl Policy for RsnnPolicy {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        let envs: Vec<usize> = (0..obs.len()).collect();
        self.act_envs(&envs, obs, actions)
    }

    fn act_envs(&mut self, envs: &[usize], obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        let start = Instant::now();
        for ((&env, o), action) in envs.iter().zip(obs).zip(actions.iter_mut()) {
            if o.len() != self.net.obs_dim {
                return Err(format!(
                    "{}: the actor takes {} observation values, the environment gives {}",
                    self.path.display(),
                    self.net.obs_dim,
                    o.len()
                )
                .into());
            }
            self.forward(env, o);
            match &mut self.sampling {
                None => self.head.greedy(&self.step.out, action),
                Some(rng) => {
                    self.head.sample(&self.step.out, &self.log_std, rng, action);
                }
            }
        }
        self.seconds += start.elapsed().as_secs_f64();
        self.calls += 1;
        Ok(())
    }

    fn episode_start(&mut self, env: usize) {
        if let Some(state) = self.states.get_mut(env) {
            state.reset();
        }
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.decisions, self.calls)
    }

    fn describe(&self) -> String {
        let how = if self.sampling.is_some() { "sampled actions" } else { "greedy actions" };
        format!("RSNN {} ({} LIF/ALIF units), {how}", self.path.display(), self.net.n_rec)
    }
}
