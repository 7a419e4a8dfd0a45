//! Every hyperparameter of a training run, with the CleanRL defaults of METHOD.md §5.2 (one
//! table for the discrete capture-the-flag scenarios, one for continuous parking), overrides
//! from a TOML file or the command line ([`ConfigPatch`]), and validation with messages that
//! name the bad key.
//!
//! The whole [`TrainConfig`] is written to `config.json` with every run and stored in every
//! checkpoint, so a run can be reproduced from that file alone.
//!
//! Over 600 lines because every method's settings (S2Act's and each baseline's, METHOD.md §6),
//! their defaults, the patch that overrides them and their validation must agree key by key,
//! and one file keeps that visible.

use serde::{Deserialize, Serialize};

use crate::activation::{Activation, SoftRellif};
use crate::chip_aware::ChipAware;
use s2act_envs::{ActionSpace, EnvConfig, Scenario};

/// How a time-limit truncation enters the value targets (METHOD.md §5.4).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Truncation {
    /// Stable-Baselines3: add `γ · V(final observation)` to the reward of a truncated step,
    /// then cut the trace (the project default; the observations carry no time).
    Bootstrap,
    /// CleanRL exactly: a truncation ends the trace like a termination, with no bootstrap.
    Terminate,
}

/// Which hidden-layer nonlinearity.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ActivationKind {
    /// Soft-ReLLIF (S2Act), with the parameters of [`TrainConfig::soft_rellif`].
    SoftRellif,
    /// ReLU (baseline).
    Relu,
    /// tanh (baseline; CleanRL's default).
    Tanh,
}

impl ActivationKind {
    /// The kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            ActivationKind::SoftRellif => "soft-rellif",
            ActivationKind::Relu => "relu",
            ActivationKind::Tanh => "tanh",
        }
    }
}

/// Which learning method a run trains (`s2act train --method`; METHOD.md §6 for the
/// baselines).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Method {
    /// S2Act: a soft-ReLLIF actor-critic trained with PPO, exported as ONNX, converted to a
    /// rate-coded chip program.
    #[default]
    S2act,
    /// A plain ANN of the same size and PPO (ReLU by default, `activation = "tanh"` allowed):
    /// the float reference every conversion loses against.
    Ann,
    /// PopSAN (Tang et al. 2020, METHOD.md §6.1): population-coded spiking actor trained with
    /// PPO through the pseudo-gradient, exported as NIR.
    Popsan,
    /// RSNN (Bellec et al. 2020, METHOD.md §6.2): a recurrent LIF/ALIF network with leaky
    /// readouts, trained by PPO with e-prop's truncated gradient.
    Rsnn,
    /// Hybrid SNN (Chevtchenko & Ludermir 2021, METHOD.md §6.3): binary features, a fixed
    /// sparse spiking layer and reward-modulated STDP; no gradients.
    HybridSnn,
}

impl Method {
    /// Every method, in the table's order.
    pub const ALL: [Method; 5] = [Method::S2act, Method::Ann, Method::Popsan, Method::Rsnn, Method::HybridSnn];

    /// The kebab-case name (`config.json`, `--method`).
    pub fn name(self) -> &'static str {
        match self {
            Method::S2act => "s2act",
            Method::Ann => "ann",
            Method::Popsan => "popsan",
            Method::Rsnn => "rsnn",
            Method::HybridSnn => "hybrid-snn",
        }
    }

    /// The method named `name`.
    pub fn from_name(name: &str) -> Option<Method> {
        Method::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The name of the actor file a run of this method writes: `actor.onnx` for the ANN-shaped
    /// actors, `actor.nir` for PopSAN (spiking over time steps, which ONNX cannot carry), and
    /// `actor.json` for the recurrent and the R-STDP networks, which neither format carries
    /// (threshold adaptation; winner-take-all layers).
    pub fn actor_file(self) -> &'static str {
        match self {
            Method::S2act | Method::Ann => "actor.onnx",
            Method::Popsan => "actor.nir",
            Method::Rsnn | Method::HybridSnn => "actor.json",
        }
    }
}

/// PopSAN's settings (METHOD.md §6.1, the constants of `popsan.py`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PopSanConfig {
    /// Encoder neurons per observation value (`pop_dim`, 10).
    pub encoder_pop: usize,
    /// Output neurons per action value (10), decoded by a grouped linear layer.
    pub decoder_pop: usize,
    /// Spiking time steps per inference (`spike_ts`, 5).
    pub timesteps: u32,
    /// The receptive-field centers start evenly spaced over `[−mu_range, mu_range]` (3).
    pub mu_range: f64,
    /// The receptive fields' initial standard deviation (√0.15).
    pub sigma: f64,
    /// Threshold of the deterministic (regular-spiking) encoder (0.999).
    pub encoder_vth: f64,
    /// Threshold of the hidden and output neurons (0.5).
    pub vth: f64,
    /// Current retention per step (1/2).
    pub current_decay: f64,
    /// Voltage retention per step (3/4).
    pub voltage_decay: f64,
    /// Half-width of the rectangular pseudo-gradient around the threshold (0.5).
    pub grad_window: f64,
}

impl Default for PopSanConfig {
    fn default() -> Self {
        PopSanConfig {
            encoder_pop: 10,
            decoder_pop: 10,
            timesteps: 5,
            mu_range: 3.0,
            sigma: 0.15f64.sqrt(),
            encoder_vth: 0.999,
            vth: 0.5,
            current_decay: 0.5,
            voltage_decay: 0.75,
            grad_window: 0.5,
        }
    }
}

/// RSNN's settings (METHOD.md §6.2, the Atari flags of Bellec et al.'s `main.py`); a TOML
/// `[rsnn]` table may give any of them, the rest keep these defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RsnnConfig {
    /// Recurrent units (64 for the equal-size comparison).
    pub n_rec: usize,
    /// Fraction of them with an adaptive threshold (ALIF; 0.4).
    pub alif_fraction: f64,
    /// Membrane time constant in steps (15).
    pub tau_m: f64,
    /// Adaptation time constant in steps (70).
    pub tau_a: f64,
    /// Readout time constant in steps (2).
    pub tau_readout: f64,
    /// Threshold (1.0).
    pub v_th: f64,
    /// Threshold adaptation strength of the ALIF units (0.1).
    pub beta: f64,
    /// Refractory steps after a spike (5).
    pub n_refractory: u32,
    /// Network steps per environment step, the observation repeated (5).
    pub steps_per_action: u32,
    /// Pseudo-derivative dampening (0.3).
    pub dampening: f64,
    /// Target spikes per step of the rate regularizer (0.02).
    pub rate_target: f64,
    /// Weight of the rate regularizer `Σ (rate − target)²` (50).
    pub rate_cost: f64,
    /// Normalize observations with running statistics before `W_in` (METHOD.md §6.2's
    /// "normalized observation"), also where `TrainConfig::norm_obs` is off (true).
    pub norm_obs: bool,
}

impl RsnnConfig {
    /// Checks every value's range; the message names the field.
    pub fn validate(&self) -> Result<(), String> {
        if self.n_rec == 0 || self.steps_per_action == 0 {
            return Err(format!(
                "n_rec ({}) and steps_per_action ({}) must be at least 1",
                self.n_rec, self.steps_per_action
            ));
        }
        if !(0.0..=1.0).contains(&self.alif_fraction) {
            return Err(format!("alif_fraction = {}: must be in [0, 1]", self.alif_fraction));
        }
        let positive =
            [("tau_m", self.tau_m), ("tau_a", self.tau_a), ("tau_readout", self.tau_readout), ("v_th", self.v_th)];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(format!("{key} = {v}: must be a positive finite number"));
            }
        }
        let non_negative = [
            ("beta", self.beta),
            ("dampening", self.dampening),
            ("rate_target", self.rate_target),
            ("rate_cost", self.rate_cost),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(format!("{key} = {v}: must be a finite number >= 0"));
            }
        }
        Ok(())
    }
}

impl Default for RsnnConfig {
    fn default() -> Self {
        RsnnConfig {
            n_rec: 64,
            alif_fraction: 0.4,
            tau_m: 15.0,
            tau_a: 70.0,
            tau_readout: 2.0,
            v_th: 1.0,
            beta: 0.1,
            n_refractory: 5,
            steps_per_action: 5,
            dampening: 0.3,
            rate_target: 0.02,
            rate_cost: 50.0,
            norm_obs: true,
        }
    }
}

/// Hybrid SNN's settings (METHOD.md §6.3, the `hyperparams` of `main.py` and `SNN_v2.py` in
/// Chevtchenko & Ludermir's sample code). A `[hybrid]` table may give any subset; the rest
/// keep these defaults.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct HybridConfig {
    /// Binary features per observation value: a one-hot code of the value over its range,
    /// the code of the sample's `position_as_input` grid world (`units_per_dim` 10). It
    /// replaces the binary CNN.
    pub bits_per_value: usize,
    /// Hidden (fixed, sparse) spiking units (`N_hidden`, 1000).
    pub n_hidden: usize,
    /// Place (winner-take-all, learned) units (`N_place`, 100).
    pub n_place: usize,
    /// Fraction of the hidden units that each input bit excites with weight +1
    /// (`in_h_w_on_prob`, 0.05).
    pub on_fraction: f64,
    /// Fraction of the hidden units that each input bit inhibits with weight −1
    /// (`in_h_w_off_prob`, 0.1).
    pub off_fraction: f64,
    /// Half-width of the excitatory window around an input's place in the hidden layer, as a
    /// fraction of the layer (`on_amplitude`, 1.0: the whole layer).
    pub on_window: f64,
    /// Half-width of the inhibitory window, as a fraction of the layer (`off_amplitude`, 0.25).
    pub off_window: f64,
    /// Noise deviation of the place layer (`place_v_noise`, 0.4).
    pub place_noise: f64,
    /// Action-layer noise at the start and at the end of its annealing (0.4 → 0.1).
    pub action_noise: (f64, f64),
    /// Network steps over which the action noise anneals (10⁴).
    pub action_noise_steps: u64,
    /// Eligibility time constants of the action layer, start and end (1 → 10).
    pub tau_e_action: (f64, f64),
    /// Eligibility time constants of the place layer, start and end (1 → 40).
    pub tau_e_place: (f64, f64),
    /// Network steps over which the eligibility time constants grow (10⁵).
    pub tau_e_steps: u64,
    /// Weight decay time constants of the place and the action weights (2000, 1000 steps).
    pub weight_decay: (f64, f64),
}

impl Default for HybridConfig {
    fn default() -> Self {
        HybridConfig {
            bits_per_value: 10,
            n_hidden: 1000,
            n_place: 100,
            on_fraction: 0.05,
            off_fraction: 0.1,
            on_window: 1.0,
            off_window: 0.25,
            place_noise: 0.4,
            action_noise: (0.4, 0.1),
            action_noise_steps: 10_000,
            tau_e_action: (1.0, 10.0),
            tau_e_place: (1.0, 40.0),
            tau_e_steps: 100_000,
            weight_decay: (2000.0, 1000.0),
        }
    }
}

impl HybridConfig {
    /// Checks every value's range; the error names the key as `hybrid.<field>`.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad(key: &'static str, value: impl ToString, reason: &str) -> Result<(), ConfigError> {
            Err(ConfigError::Invalid { key, value: value.to_string(), reason: reason.to_string() })
        }
        for (key, v) in [
            ("hybrid.bits_per_value", self.bits_per_value),
            ("hybrid.n_hidden", self.n_hidden),
            ("hybrid.n_place", self.n_place),
        ] {
            if v == 0 {
                return bad(key, v, "must be at least 1");
            }
        }
        for (key, v) in [
            ("hybrid.on_fraction", self.on_fraction),
            ("hybrid.off_fraction", self.off_fraction),
            ("hybrid.on_window", self.on_window),
            ("hybrid.off_window", self.off_window),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, v, "must be in [0, 1]");
            }
        }
        let (a0, a1) = self.action_noise;
        for (key, v) in
            [("hybrid.place_noise", self.place_noise), ("hybrid.action_noise", a0), ("hybrid.action_noise", a1)]
        {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, v, "must be a finite number >= 0");
            }
        }
        // 1 − 1/τ must be a retention in [0, 1).
        let taus = [self.tau_e_action, self.tau_e_place, self.weight_decay];
        for (key, (t0, t1)) in
            ["hybrid.tau_e_action", "hybrid.tau_e_place", "hybrid.weight_decay"].into_iter().zip(taus)
        {
            for t in [t0, t1] {
                if !(t.is_finite() && t >= 1.0) {
                    return bad(key, t, "time constants must be finite and at least 1 step");
                }
            }
        }
        for (key, v) in
            [("hybrid.action_noise_steps", self.action_noise_steps), ("hybrid.tau_e_steps", self.tau_e_steps)]
        {
            if v == 0 {
                return bad(key, v, "must be at least 1");
            }
        }
        Ok(())
    }
}

/// A complete training configuration.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrainConfig {
    /// The learning method (absent in configurations written before the baselines: S2Act).
    #[serde(default)]
    pub method: Method,
    /// The scenario.
    pub env: Scenario,
    /// Seed of every random draw of the run (weights, actions, minibatch order, environments).
    pub seed: u64,
    /// Environment steps to train for (all environments together).
    pub total_timesteps: u64,
    /// Adam learning rate (at the start, when annealed).
    pub learning_rate: f64,
    /// Parallel environments.
    pub num_envs: usize,
    /// Steps per environment per rollout.
    pub num_steps: usize,
    /// Anneal the learning rate linearly to 0 over the run.
    pub anneal_lr: bool,
    /// Discount.
    pub gamma: f64,
    /// GAE λ.
    pub gae_lambda: f64,
    /// Minibatches per epoch.
    pub num_minibatches: usize,
    /// Epochs over each rollout.
    pub update_epochs: usize,
    /// Normalize advantages per minibatch.
    pub norm_adv: bool,
    /// Surrogate clipping ε.
    pub clip_coef: f64,
    /// Clip the value loss with the same ε.
    pub clip_vloss: bool,
    /// Entropy bonus coefficient.
    pub ent_coef: f64,
    /// Value loss coefficient.
    pub vf_coef: f64,
    /// Global gradient-norm clip over actor and critic.
    pub max_grad_norm: f64,
    /// Stop an iteration's epochs once the approximate KL exceeds this.
    pub target_kl: Option<f64>,
    /// Adam ε.
    pub adam_eps: f64,
    /// Truncation handling.
    pub truncation: Truncation,
    /// Running observation normalization (continuous default).
    pub norm_obs: bool,
    /// Clip of normalized observations.
    pub obs_clip: f64,
    /// Reward scaling by the discounted return's running deviation (continuous default).
    pub norm_reward: bool,
    /// Clip of normalized rewards.
    pub reward_clip: f64,
    /// Hidden-layer nonlinearity of actor and critic.
    pub activation: ActivationKind,
    /// Soft-ReLLIF parameters (used when `activation = "soft-rellif"`).
    pub soft_rellif: SoftRellif,
    /// Hidden layer widths of both networks.
    pub hidden: Vec<usize>,
    /// Raw observations kept for `calibration.json` (the most recent ones of the run).
    pub calibration_size: usize,
    /// Write a checkpoint every this many iterations (and at the end).
    pub checkpoint_every: u64,
    /// Train the actor with the chip's spike-count rounding in the loop (`--chip-aware`;
    /// absent: the float network, and configurations written before it read the same).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub chip_aware: Option<ChipAware>,
    /// Start from the parameters and observation and reward normalizers of the run in this
    /// directory (its `checkpoint.json`) instead of a fresh initialization, with a fresh
    /// optimizer and the environments of this run's seed: fine-tuning, e.g. chip-aware
    /// fine-tuning of a float run (`--fine-tune-from`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub fine_tune_from: Option<std::path::PathBuf>,
    /// PopSAN's settings (`method = "popsan"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub popsan: Option<PopSanConfig>,
    /// RSNN's settings (`method = "rsnn"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rsnn: Option<RsnnConfig>,
    /// Hybrid SNN's settings (`method = "hybrid-snn"` only).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub hybrid: Option<HybridConfig>,
}

/// Bad input: a configuration that cannot be trained.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ConfigError {
    /// A TOML file that does not parse or has unknown keys (toml's message names them).
    #[error("{file}: {message}")]
    Toml {
        /// The file.
        file: String,
        /// What toml reported.
        message: String,
    },
    /// No environment given.
    #[error("no environment given: pass --env (ctf-1v1, ctf-2v2 or parking) or set `env` in the config file")]
    NoEnv,
    /// A value out of its range.
    #[error("`{key}` = {value}: {reason}")]
    Invalid {
        /// The key.
        key: &'static str,
        /// The value given.
        value: String,
        /// What is allowed.
        reason: String,
    },
}

/// Optional overrides of every field, from a TOML file or the command line.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
#[allow(missing_docs)] // the fields mirror TrainConfig's one to one
pub struct ConfigPatch {
    pub method: Option<Method>,
    pub env: Option<Scenario>,
    pub seed: Option<u64>,
    pub total_timesteps: Option<u64>,
    pub learning_rate: Option<f64>,
    pub num_envs: Option<usize>,
    pub num_steps: Option<usize>,
    pub anneal_lr: Option<bool>,
    pub gamma: Option<f64>,
    pub gae_lambda: Option<f64>,
    pub num_minibatches: Option<usize>,
    pub update_epochs: Option<usize>,
    pub norm_adv: Option<bool>,
    pub clip_coef: Option<f64>,
    pub clip_vloss: Option<bool>,
    pub ent_coef: Option<f64>,
    pub vf_coef: Option<f64>,
    pub max_grad_norm: Option<f64>,
    pub target_kl: Option<f64>,
    pub adam_eps: Option<f64>,
    pub truncation: Option<Truncation>,
    pub norm_obs: Option<bool>,
    pub obs_clip: Option<f64>,
    pub norm_reward: Option<bool>,
    pub reward_clip: Option<f64>,
    pub activation: Option<ActivationKind>,
    pub soft_rellif: Option<SoftRellif>,
    pub hidden: Option<Vec<usize>>,
    pub calibration_size: Option<usize>,
    pub checkpoint_every: Option<u64>,
    pub chip_aware: Option<ChipAware>,
    pub fine_tune_from: Option<std::path::PathBuf>,
    pub popsan: Option<PopSanConfig>,
    pub rsnn: Option<RsnnConfig>,
    pub hybrid: Option<HybridConfig>,
}

impl ConfigPatch {
    /// Parses a TOML file's text; unknown keys are errors that name them.
    pub fn from_toml(text: &str, file: &str) -> Result<ConfigPatch, ConfigError> {
        toml::from_str(text).map_err(|e| ConfigError::Toml { file: file.to_string(), message: e.to_string() })
    }

    /// `self` with the fields set in `other` replaced (command line over file).
    pub fn merge(mut self, other: ConfigPatch) -> ConfigPatch {
        macro_rules! take {
            ($($f:ident),*) => { $( if other.$f.is_some() { self.$f = other.$f; } )* };
        }
        take!(
            method,
            env,
            seed,
            total_timesteps,
            learning_rate,
            num_envs,
            num_steps,
            anneal_lr,
            gamma,
            gae_lambda,
            num_minibatches,
            update_epochs,
            norm_adv,
            clip_coef,
            clip_vloss,
            ent_coef,
            vf_coef,
            max_grad_norm,
            target_kl,
            adam_eps,
            truncation,
            norm_obs,
            obs_clip,
            norm_reward,
            reward_clip,
            activation,
            soft_rellif,
            hidden,
            calibration_size,
            checkpoint_every,
            chip_aware,
            fine_tune_from,
            popsan,
            rsnn,
            hybrid
        );
        self
    }

    /// The defaults for the patch's scenario with the patch applied, validated.
    pub fn resolve(self) -> Result<TrainConfig, ConfigError> {
        let env = self.env.ok_or(ConfigError::NoEnv)?;
        let mut c = TrainConfig::defaults(env);
        let method = self.method.unwrap_or_default();
        c.method = method;
        // Each baseline's own settings, at their defaults unless given; the ANN and PopSAN's
        // critic are ReLU networks (METHOD.md §6.1) unless an activation is given.
        match method {
            Method::S2act => {}
            Method::Ann => c.activation = ActivationKind::Relu,
            Method::Popsan => {
                // Normalized observations clipped to ±3 before encoding (METHOD.md §6.1): the
                // receptive fields cover ±3.
                c.activation = ActivationKind::Relu;
                c.norm_obs = true;
                c.obs_clip = 3.0;
                c.popsan = Some(self.popsan.clone().unwrap_or_default());
            }
            Method::Rsnn => c.rsnn = Some(self.rsnn.clone().unwrap_or_default()),
            Method::HybridSnn => c.hybrid = Some(self.hybrid.clone().unwrap_or_default()),
        }
        for (key, given, wanted) in [
            ("popsan", self.popsan.is_some(), Method::Popsan),
            ("rsnn", self.rsnn.is_some(), Method::Rsnn),
            ("hybrid", self.hybrid.is_some(), Method::HybridSnn),
        ] {
            if given && method != wanted {
                return Err(ConfigError::Invalid {
                    key,
                    value: "a table".into(),
                    reason: format!(
                        "applies to method = \"{}\" only; this run's method is {}",
                        wanted.name(),
                        method.name()
                    ),
                });
            }
        }
        macro_rules! set {
            ($($f:ident),*) => { $( if let Some(v) = self.$f { c.$f = v; } )* };
        }
        set!(
            seed,
            total_timesteps,
            learning_rate,
            num_envs,
            num_steps,
            anneal_lr,
            gamma,
            gae_lambda,
            num_minibatches,
            update_epochs,
            norm_adv,
            clip_coef,
            clip_vloss,
            ent_coef,
            vf_coef,
            max_grad_norm,
            adam_eps,
            truncation,
            norm_obs,
            obs_clip,
            norm_reward,
            reward_clip,
            activation,
            soft_rellif,
            hidden,
            calibration_size,
            checkpoint_every
        );
        if self.target_kl.is_some() {
            c.target_kl = self.target_kl;
        }
        if self.chip_aware.is_some() {
            c.chip_aware = self.chip_aware;
        }
        if self.fine_tune_from.is_some() {
            c.fine_tune_from = self.fine_tune_from;
        }
        c.validate()?;
        Ok(c)
    }
}

impl TrainConfig {
    /// METHOD.md §5.2: CleanRL `ppo.py` for the discrete scenarios, `ppo_continuous_action.py`
    /// for parking; soft-ReLLIF 64-64 networks, SB3-style truncation bootstrapping, seed 1.
    pub fn defaults(env: Scenario) -> TrainConfig {
        let continuous = matches!(env, Scenario::Parking);
        TrainConfig {
            method: Method::S2act,
            env,
            seed: 1,
            total_timesteps: if continuous { 1_000_000 } else { 500_000 },
            learning_rate: if continuous { 3e-4 } else { 2.5e-4 },
            num_envs: if continuous { 1 } else { 4 },
            num_steps: if continuous { 2048 } else { 128 },
            anneal_lr: true,
            gamma: 0.99,
            gae_lambda: 0.95,
            num_minibatches: if continuous { 32 } else { 4 },
            update_epochs: if continuous { 10 } else { 4 },
            norm_adv: true,
            clip_coef: 0.2,
            clip_vloss: true,
            ent_coef: if continuous { 0.0 } else { 0.01 },
            vf_coef: 0.5,
            max_grad_norm: 0.5,
            target_kl: None,
            adam_eps: 1e-5,
            truncation: Truncation::Bootstrap,
            norm_obs: continuous,
            obs_clip: 10.0,
            norm_reward: continuous,
            reward_clip: 10.0,
            activation: ActivationKind::SoftRellif,
            soft_rellif: SoftRellif::PAPER,
            hidden: vec![64, 64],
            calibration_size: 4096,
            checkpoint_every: 20,
            chip_aware: None,
            fine_tune_from: None,
            popsan: None,
            rsnn: None,
            hybrid: None,
        }
    }

    /// The tuned configuration of the reported results (`trainer/configs/<scenario>.toml`,
    /// compiled in, over [`TrainConfig::defaults`]), as a patch to merge options into.
    pub fn reported(env: Scenario) -> ConfigPatch {
        let (text, file) = match env {
            Scenario::Ctf1v1 => (include_str!("../configs/ctf-1v1.toml"), "trainer/configs/ctf-1v1.toml"),
            Scenario::Ctf2v2 => (include_str!("../configs/ctf-2v2.toml"), "trainer/configs/ctf-2v2.toml"),
            Scenario::Parking => (include_str!("../configs/parking.toml"), "trainer/configs/parking.toml"),
        };
        ConfigPatch::from_toml(text, file).expect("the compiled-in configurations parse (tested)")
    }

    /// The environment configuration of the scenario.
    pub fn env_config(&self) -> EnvConfig {
        self.env.config()
    }

    /// Whether the scenario has continuous actions.
    pub fn is_continuous(&self) -> bool {
        matches!(self.env_action_space(), ActionSpace::Continuous(_))
    }

    fn env_action_space(&self) -> ActionSpace {
        match self.env {
            Scenario::Ctf1v1 => ActionSpace::Discrete(vec![5]),
            Scenario::Ctf2v2 => ActionSpace::Discrete(vec![5, 5]),
            Scenario::Parking => ActionSpace::Continuous(2),
        }
    }

    /// The hidden-layer activation.
    pub fn activation(&self) -> Activation {
        match self.activation {
            ActivationKind::SoftRellif => Activation::SoftRellif(self.soft_rellif),
            ActivationKind::Relu => Activation::Relu,
            ActivationKind::Tanh => Activation::Tanh,
        }
    }

    /// `num_envs · num_steps`.
    pub fn batch_size(&self) -> usize {
        self.num_envs * self.num_steps
    }

    /// `batch_size / num_minibatches` (CleanRL's integer division; a remainder forms a last,
    /// smaller minibatch).
    pub fn minibatch_size(&self) -> usize {
        self.batch_size() / self.num_minibatches
    }

    /// `total_timesteps / batch_size`.
    pub fn num_iterations(&self) -> u64 {
        self.total_timesteps / self.batch_size() as u64
    }

    /// Checks every value's range.
    pub fn validate(&self) -> Result<(), ConfigError> {
        fn bad(key: &'static str, value: impl ToString, reason: &str) -> Result<(), ConfigError> {
            Err(ConfigError::Invalid { key, value: value.to_string(), reason: reason.to_string() })
        }
        let positive = [
            ("learning_rate", self.learning_rate),
            ("clip_coef", self.clip_coef),
            ("max_grad_norm", self.max_grad_norm),
            ("adam_eps", self.adam_eps),
            ("obs_clip", self.obs_clip),
            ("reward_clip", self.reward_clip),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(key, v, "must be a positive finite number");
            }
        }
        for (key, v) in [("ent_coef", self.ent_coef), ("vf_coef", self.vf_coef)] {
            if !(v.is_finite() && v >= 0.0) {
                return bad(key, v, "must be a finite number >= 0");
            }
        }
        for (key, v) in [("gamma", self.gamma), ("gae_lambda", self.gae_lambda)] {
            if !(0.0..=1.0).contains(&v) {
                return bad(key, v, "must be in [0, 1]");
            }
        }
        if let Some(kl) = self.target_kl
            && !(kl.is_finite() && kl > 0.0)
        {
            return bad("target_kl", kl, "must be a positive finite number");
        }
        for (key, v) in [
            ("num_envs", self.num_envs),
            ("num_steps", self.num_steps),
            ("num_minibatches", self.num_minibatches),
            ("update_epochs", self.update_epochs),
        ] {
            if v == 0 {
                return bad(key, v, "must be at least 1");
            }
        }
        if self.num_minibatches > self.batch_size() {
            return bad(
                "num_minibatches",
                self.num_minibatches,
                &format!("must not exceed the batch size num_envs * num_steps = {}", self.batch_size()),
            );
        }
        if self.num_iterations() == 0 {
            return bad(
                "total_timesteps",
                self.total_timesteps,
                &format!("must be at least one batch, num_envs * num_steps = {}", self.batch_size()),
            );
        }
        if self.hidden.is_empty() || self.hidden.contains(&0) {
            return bad("hidden", format!("{:?}", self.hidden), "needs at least one layer, each at least 1 wide");
        }
        if self.checkpoint_every == 0 {
            return bad("checkpoint_every", 0, "must be at least 1");
        }
        if let Some(chip) = &self.chip_aware
            && let Err(reason) = chip.validate()
        {
            return bad("chip_aware", format!("{chip:?}"), &reason);
        }
        if let Err(reason) = self.soft_rellif.validate() {
            return bad("soft_rellif", format!("{:?}", self.soft_rellif), &reason);
        }
        if !matches!(self.method, Method::S2act | Method::Ann) {
            let m = self.method.name();
            if self.chip_aware.is_some() {
                return bad("chip_aware", "set", &format!("is S2Act's rate rounding; method {m} has no rate layers"));
            }
            if self.fine_tune_from.is_some() {
                return bad("fine_tune_from", "set", &format!("is not supported for method {m}"));
            }
        }
        let (needs, has) = match self.method {
            Method::Popsan => ("popsan", self.popsan.is_some()),
            Method::Rsnn => ("rsnn", self.rsnn.is_some()),
            Method::HybridSnn => ("hybrid", self.hybrid.is_some()),
            Method::S2act | Method::Ann => ("", true),
        };
        if !has {
            return bad("method", self.method.name(), &format!("needs its `{needs}` settings"));
        }
        if let Some(r) = &self.rsnn
            && let Err(reason) = r.validate()
        {
            return bad("rsnn", format!("{r:?}"), &reason);
        }
        if let Some(p) = &self.popsan {
            if p.encoder_pop == 0 || p.decoder_pop == 0 || p.timesteps == 0 {
                return bad("popsan", format!("{p:?}"), "encoder_pop, decoder_pop and timesteps must be at least 1");
            }
            for (key, v) in [("current_decay", p.current_decay), ("voltage_decay", p.voltage_decay)] {
                if !(0.0..1.0).contains(&v) {
                    return bad("popsan", format!("{key} = {v}"), "must be in [0, 1)");
                }
            }
            for (key, v) in
                [("sigma", p.sigma), ("encoder_vth", p.encoder_vth), ("vth", p.vth), ("grad_window", p.grad_window)]
            {
                if !(v.is_finite() && v > 0.0) {
                    return bad("popsan", format!("{key} = {v}"), "must be a positive finite number");
                }
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_overrides_and_unknown_keys_are_named() {
        let p =
            ConfigPatch::from_toml("env = \"parking\"\nlearning_rate = 1e-3\n[soft_rellif]\nv_th = 2.0\n", "a.toml")
                .unwrap();
        let c = p.resolve().unwrap();
        assert_eq!((c.learning_rate, c.num_steps, c.soft_rellif.v_th, c.soft_rellif.gamma), (1e-3, 2048, 2.0, 0.003));
        let e = ConfigPatch::from_toml("learning_rte = 1e-3\n", "a.toml").unwrap_err().to_string();
        assert!(e.starts_with("a.toml: ") && e.contains("unknown field `learning_rte`"), "{e}");
        let e = ConfigPatch::from_toml("[soft_rellif]\nvth = 1\n", "b.toml").unwrap_err().to_string();
        assert!(e.contains("unknown field `vth`"), "{e}");
    }

    #[test]
    fn validation_names_the_key() {
        let p = ConfigPatch { env: Some(Scenario::Ctf1v1), gamma: Some(1.5), ..Default::default() };
        assert_eq!(p.resolve().unwrap_err().to_string(), "`gamma` = 1.5: must be in [0, 1]");
        let p = ConfigPatch { env: Some(Scenario::Ctf1v1), total_timesteps: Some(100), ..Default::default() };
        assert!(p.resolve().unwrap_err().to_string().contains("total_timesteps"));
        assert_eq!(ConfigPatch::default().resolve().unwrap_err(), ConfigError::NoEnv);
    }

    #[test]
    fn defaults_follow_the_method_tables() {
        let d = TrainConfig::defaults(Scenario::Ctf1v1);
        assert_eq!((d.batch_size(), d.minibatch_size(), d.num_iterations()), (512, 128, 976));
        let c = TrainConfig::defaults(Scenario::Parking);
        assert_eq!((c.batch_size(), c.minibatch_size(), c.update_epochs, c.ent_coef), (2048, 64, 10, 0.0));
        assert!(c.norm_obs && c.norm_reward && !d.norm_obs);
    }

    #[test]
    fn the_reported_configurations_parse_and_name_their_scenario() {
        for env in Scenario::ALL {
            let c = TrainConfig::reported(env).resolve().unwrap();
            assert_eq!(c.env, env);
        }
        let c = TrainConfig::reported(Scenario::Ctf1v1).resolve().unwrap();
        assert_eq!(c.total_timesteps, 1_000_000);
        let c = TrainConfig::reported(Scenario::Parking).resolve().unwrap();
        assert_eq!((c.gamma, c.num_envs, c.num_steps), (0.95, 8, 256));
    }
}
