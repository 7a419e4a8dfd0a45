//! `actor.json`, the Hybrid SNN's deployable actor, and [`HybridPolicy`], its greedy
//! evaluation policy.
//!
//! The file is self-describing: the format, version and method, the scenario and its
//! environment configuration, the feature code (ranges and bits), every weight and every
//! constant the network step uses, and how the action neurons map to environment actions.

use std::path::Path;
use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::code::FeatureCode;
use super::net::{ACTION_W_BOUNDS, HIDDEN_THRESHOLD, Network, PLACE_V_BOUNDS, PLACE_W_BOUNDS, Scratch, StepActivity};
use s2act_envs::eval::{Policy, PolicyError};

/// The `format` string of `actor.json`.
pub const ACTOR_FORMAT: &str = "s2act-hybrid-actor";
/// The version of `actor.json` this code writes and reads.
pub const ACTOR_VERSION: u32 = 1;

/// The constants of the network step, written so a reader need not know this code.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Constants {
    /// A hidden unit spikes when its summed input is at least this.
    pub hidden_threshold: i32,
    /// Hidden voltages are reset to 0 after every step.
    pub hidden_reset_every_step: bool,
    /// Place voltages are carried from step to step, clipped to this range; the winner is set
    /// to the low end.
    pub place_v_bounds: [f32; 2],
    /// Bounds of the learned hidden → place weights.
    pub place_w_bounds: [f32; 2],
    /// Bounds of the learned place → action weights.
    pub action_w_bounds: [f32; 2],
    /// How the greedy actor picks winners.
    pub winner: String,
}

impl Constants {
    fn current() -> Constants {
        Constants {
            hidden_threshold: HIDDEN_THRESHOLD,
            hidden_reset_every_step: true,
            place_v_bounds: [PLACE_V_BOUNDS.0, PLACE_V_BOUNDS.1],
            place_w_bounds: [PLACE_W_BOUNDS.0, PLACE_W_BOUNDS.1],
            action_w_bounds: [ACTION_W_BOUNDS.0, ACTION_W_BOUNDS.1],
            winner: "first-argmax, no noise".into(),
        }
    }
}

/// The contents of `actor.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ActorFile {
    /// [`ACTOR_FORMAT`].
    pub format: String,
    /// [`ACTOR_VERSION`].
    pub version: u32,
    /// `"hybrid-snn"`.
    pub method: String,
    /// The scenario's name.
    pub env: String,
    /// The environment configuration (JSON of `s2act_envs::EnvConfig`).
    pub env_config: serde_json::Value,
    /// The observation → input-bit code.
    pub features: FeatureCode,
    /// Per action group, the environment action value of each of its neurons
    /// (capture-the-flag: 0..5; parking: −1, 0, +1 of acceleration and steering).
    pub action_values: Vec<f32>,
    /// The network step's constants.
    pub constants: Constants,
    /// The weights.
    pub network: Network,
}

impl ActorFile {
    /// The file of a trained network.
    pub fn new(
        env: &str,
        env_config: serde_json::Value,
        features: FeatureCode,
        action_values: Vec<f32>,
        network: Network,
    ) -> ActorFile {
        ActorFile {
            format: ACTOR_FORMAT.into(),
            version: ACTOR_VERSION,
            method: "hybrid-snn".into(),
            env: env.into(),
            env_config,
            features,
            action_values,
            constants: Constants::current(),
            network,
        }
    }

    /// Parses and checks a file's text; the error names the field and what is wrong.
    pub fn parse(text: &str) -> Result<ActorFile, String> {
        let value: serde_json::Value = serde_json::from_str(text).map_err(|e| format!("not JSON: {e}"))?;
        let field = |name: &str| value.get(name).ok_or_else(|| format!("field `{name}` is missing"));
        let format = field("format")?;
        if format != ACTOR_FORMAT {
            return Err(format!("field `format`: {format} is not \"{ACTOR_FORMAT}\""));
        }
        let version = field("version")?;
        if version.as_u64() != Some(u64::from(ACTOR_VERSION)) {
            return Err(format!(
                "field `version`: {version} is not supported (this s2act reads version {ACTOR_VERSION})"
            ));
        }
        let file: ActorFile = serde_json::from_value(value).map_err(|e| format!("not a valid actor: {e}"))?;
        file.validate()?;
        Ok(file)
    }

    /// Checks the shapes, indices and values against each other.
    pub fn validate(&self) -> Result<(), String> {
        if self.method != "hybrid-snn" {
            return Err(format!("field `method`: `{}` is not `hybrid-snn`", self.method));
        }
        if self.constants != Constants::current() {
            return Err(format!("field `constants`: {:?} differ from this s2act's network step", self.constants));
        }
        self.features.validate()?;
        let n = &self.network;
        let want = |name: &str, found: usize, expected: usize, why: String| {
            if found == expected {
                Ok(())
            } else {
                Err(format!("field `network.{name}`: expected {expected} values ({why}), found {found}"))
            }
        };
        want("n_input", n.n_input, self.features.n_bits(), "the feature code's bits".into())?;
        want("input_on", n.input_on.len(), n.n_input, "one list per input bit".into())?;
        want("input_off", n.input_off.len(), n.n_input, "one list per input bit".into())?;
        want(
            "hidden_place",
            n.hidden_place.len(),
            n.n_hidden * n.n_place,
            format!("n_hidden {} × n_place {}", n.n_hidden, n.n_place),
        )?;
        want(
            "place_action",
            n.place_action.len(),
            n.n_place * n.n_action(),
            format!("n_place {} × {} action neurons", n.n_place, n.n_action()),
        )?;
        want(
            "per_group",
            self.action_values.len(),
            n.per_group,
            "one action value per neuron of a group (`action_values`)".into(),
        )?;
        if n.n_hidden == 0 || n.n_place == 0 || n.groups == 0 || n.per_group == 0 {
            return Err("field `network`: n_hidden, n_place, groups and per_group must be at least 1".into());
        }
        for (name, lists) in [("input_on", &n.input_on), ("input_off", &n.input_off)] {
            if let Some((i, h)) = lists
                .iter()
                .enumerate()
                .find_map(|(i, l)| l.iter().find(|&&h| h as usize >= n.n_hidden).map(|h| (i, h)))
            {
                return Err(format!(
                    "field `network.{name}[{i}]`: hidden unit {h} is out of range (n_hidden {})",
                    n.n_hidden
                ));
            }
        }
        for (name, w) in [("hidden_place", &n.hidden_place), ("place_action", &n.place_action)] {
            if let Some((k, v)) = w.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                return Err(format!("field `network.{name}[{k}]`: {v} is not finite"));
            }
        }
        Ok(())
    }
}

/// The greedy Hybrid SNN actor of an `actor.json`: no noise, winners by first argmax, the
/// place voltages carried per environment through an episode and cleared at its start.
#[derive(Clone, Debug)]
pub struct HybridPolicy {
    file: ActorFile,
    place_v: Vec<Vec<f32>>,
    scratch: Scratch,
    active: Vec<usize>,
    chosen: Vec<usize>,
    seconds: f64,
    decisions: u64,
    calls: u64,
    spikes: u64,
    synops: u64,
}

impl HybridPolicy {
    /// Loads `actor.json`; the error names the file and the field.
    pub fn load(path: &Path) -> Result<HybridPolicy, String> {
        let text = std::fs::read_to_string(path).map_err(|e| format!("{}: {e}", path.display()))?;
        let file = ActorFile::parse(&text).map_err(|e| format!("{}: {e}", path.display()))?;
        Ok(HybridPolicy::new(file))
    }

    /// The policy of a (checked) actor file.
    pub fn new(file: ActorFile) -> HybridPolicy {
        HybridPolicy {
            file,
            place_v: Vec::new(),
            scratch: Scratch::default(),
            active: Vec::new(),
            chosen: Vec::new(),
            seconds: 0.0,
            decisions: 0,
            calls: 0,
            spikes: 0,
            synops: 0,
        }
    }

    /// The actor file.
    pub fn file(&self) -> &ActorFile {
        &self.file
    }

    /// Mean spikes (input bits, hidden, place and action neurons) and mean synaptic events
    /// (input → hidden, hidden → place, place → action) per decision so far, for a CPU cost
    /// estimate; `(0, 0)` before the first.
    pub fn activity(&self) -> (f64, f64) {
        let d = self.decisions.max(1) as f64;
        (self.spikes as f64 / d, self.synops as f64 / d)
    }

    /// One greedy decision for environment `env` on `obs`, written into `action`.
    pub fn decide(&mut self, env: usize, obs: &[f32], action: &mut [f32]) -> Result<(), String> {
        let f = &self.file;
        let n = &f.network;
        if obs.len() != f.features.ranges.len() {
            return Err(format!(
                "environment {env}: expected {} observation values, got {}",
                f.features.ranges.len(),
                obs.len()
            ));
        }
        if let Some(j) = obs.iter().position(|v| !v.is_finite()) {
            return Err(format!("environment {env}: observation value {j} ({}) is not finite", f.features.names[j]));
        }
        if action.len() != n.groups {
            return Err(format!(
                "environment {env}: expected {} action values, got room for {}",
                n.groups,
                action.len()
            ));
        }
        if self.place_v.len() <= env {
            self.place_v.resize(env + 1, vec![0.0; n.n_place]);
        }
        f.features.encode(obs, &mut self.active);
        let act: StepActivity = n.greedy(&self.active, &mut self.place_v[env], &mut self.scratch, &mut self.chosen);
        for (g, (slot, &c)) in action.iter_mut().zip(&self.chosen).enumerate() {
            *slot = f.action_values[c - g * n.per_group];
        }
        self.decisions += 1;
        self.spikes += (self.active.len() + act.hidden_spikes + 1 + n.groups) as u64;
        self.synops += act.synops as u64;
        Ok(())
    }
}

impl Policy for HybridPolicy {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        let envs: Vec<usize> = (0..obs.len()).collect();
        self.act_envs(&envs, obs, actions)
    }

    fn act_envs(&mut self, envs: &[usize], obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        let t0 = Instant::now();
        for ((&env, o), a) in envs.iter().zip(obs).zip(actions.iter_mut()) {
            self.decide(env, o, a)?;
        }
        self.seconds += t0.elapsed().as_secs_f64();
        self.calls += 1;
        Ok(())
    }

    fn episode_start(&mut self, env: usize) {
        if let Some(v) = self.place_v.get_mut(env) {
            v.fill(0.0);
        }
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.decisions, self.calls)
    }

    fn describe(&self) -> String {
        let n = &self.file.network;
        format!(
            "hybrid-snn greedy ({} input bits, {} hidden, {} place, {} x {} action neurons; winner-take-all without noise)",
            n.n_input, n.n_hidden, n.n_place, n.groups, n.per_group
        )
    }
}
