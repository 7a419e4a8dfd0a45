//! N environments stepped together with automatic reset, for the PPO trainer.
//!
//! Every environment has its own seeded generator derived from one seed, so a run is
//! reproducible from that seed. Observations go into one flat `f32` buffer (row `i` is
//! environment `i`), and nothing is allocated per step. When an episode ends, the
//! environment is reset at once; the true final observation of the finished episode (what
//! SB3-style truncation bootstrapping needs) is kept in a second buffer, next to the
//! episode's outcome, return and length.
//!
//! ```
//! use s2act_envs::{Scenario, vec::VecEnv};
//! let mut envs = VecEnv::new(&Scenario::Ctf1v1.config(), 8, 42).unwrap();
//! assert_eq!((envs.obs_dim(), envs.action_space().dim()), (6, 1));
//! envs.reset();
//! let actions = vec![3.0f32; envs.num_envs() * envs.action_space().dim()];
//! let step = envs.step(&actions).unwrap();
//! assert_eq!(step.obs.len(), 8 * step.obs_dim);
//! for i in 0..step.rewards.len() {
//!     if let Some(end) = step.episodes[i] {
//!         let _final_obs = step.final_obs_of(i); // the episode's last observation
//!         let _ = (end.outcome, end.episode_return, end.length);
//!     }
//! }
//! ```

use super::{ActionError, ActionSpace, Env, EnvConfig, EnvError, ObsLayout, Outcome};

/// A finished episode, reported by the step that ended it.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeEnd {
    /// How it ended.
    pub outcome: Outcome,
    /// Sum of its rewards (float64).
    pub episode_return: f64,
    /// Number of steps.
    pub length: u32,
}

/// Bad input: an action of one of the environments.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum VecError {
    /// The action buffer has the wrong length.
    #[error("expected {expected} action values ({n_envs} environments x {dim}), got {found}")]
    WrongLength {
        /// Expected values.
        expected: usize,
        /// Number of environments.
        n_envs: usize,
        /// Values per environment.
        dim: usize,
        /// Values given.
        found: usize,
    },
    /// One environment refused its action.
    #[error("environment {env}: {source}")]
    Action {
        /// Which environment.
        env: usize,
        /// Why.
        source: ActionError,
    },
}

/// The results of one vectorized step, borrowed from the [`VecEnv`]'s buffers.
#[derive(Clone, Copy, Debug)]
pub struct VecStep<'a> {
    /// Values per observation.
    pub obs_dim: usize,
    /// Observations to act on next (after auto-reset where an episode ended), `n * obs_dim`.
    pub obs: &'a [f32],
    /// Rewards of this step.
    pub rewards: &'a [f32],
    /// gymnasium `terminated` of this step.
    pub terminated: &'a [bool],
    /// gymnasium `truncated` of this step.
    pub truncated: &'a [bool],
    /// For environments whose episode ended in this step: the episode's summary.
    pub episodes: &'a [Option<EpisodeEnd>],
    /// `n * obs_dim`; row `i` is the final observation of the episode that ended in this
    /// step (meaningful only where `episodes[i]` is set).
    pub final_obs: &'a [f32],
}

impl<'a> VecStep<'a> {
    /// The final observation of environment `i`'s finished episode, if it ended this step.
    pub fn final_obs_of(&self, i: usize) -> Option<&'a [f32]> {
        let d = self.obs_dim;
        self.episodes[i].map(|_| &self.final_obs[i * d..(i + 1) * d])
    }
}

/// N environments of one configuration.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct VecEnv {
    envs: Vec<Env>,
    obs_dim: usize,
    action_space: ActionSpace,
    obs: Vec<f32>,
    final_obs: Vec<f32>,
    rewards: Vec<f32>,
    terminated: Vec<bool>,
    truncated: Vec<bool>,
    episodes: Vec<Option<EpisodeEnd>>,
    running_return: Vec<f64>,
    running_length: Vec<u32>,
}

/// The seed of environment `index` of a run seeded with `seed` (SplitMix64 of both), so
/// that the environments' streams are unrelated.
pub fn env_seed(seed: u64, index: usize) -> u64 {
    let mut z = seed ^ (index as u64).wrapping_add(1).wrapping_mul(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

impl VecEnv {
    /// `n_envs` environments of `config`, environment `i` seeded with [`env_seed`]`(seed, i)`.
    pub fn new(config: &EnvConfig, n_envs: usize, seed: u64) -> Result<Self, EnvError> {
        let envs = (0..n_envs).map(|i| config.build(env_seed(seed, i))).collect::<Result<Vec<_>, _>>()?;
        let (obs_dim, action_space) = match envs.first() {
            Some(e) => (e.obs_dim(), e.action_space()),
            None => {
                let probe = config.build(seed)?;
                (probe.obs_dim(), probe.action_space())
            }
        };
        Ok(VecEnv {
            obs: vec![0.0; n_envs * obs_dim],
            final_obs: vec![0.0; n_envs * obs_dim],
            rewards: vec![0.0; n_envs],
            terminated: vec![false; n_envs],
            truncated: vec![false; n_envs],
            episodes: vec![None; n_envs],
            running_return: vec![0.0; n_envs],
            running_length: vec![0; n_envs],
            envs,
            obs_dim,
            action_space,
        })
    }

    /// Number of environments.
    pub fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Values per observation.
    pub fn obs_dim(&self) -> usize {
        self.obs_dim
    }

    /// The action space of each environment.
    pub fn action_space(&self) -> &ActionSpace {
        &self.action_space
    }

    /// The names of the observation values (for the exported model's metadata).
    pub fn obs_layout(&self) -> Option<ObsLayout> {
        self.envs.first().map(Env::obs_layout)
    }

    /// The environments (read-only, e.g. for rendering).
    pub fn envs(&self) -> &[Env] {
        &self.envs
    }

    /// The current observations, `n * obs_dim`.
    pub fn obs(&self) -> &[f32] {
        &self.obs
    }

    /// Resets every environment and returns the first observations.
    pub fn reset(&mut self) -> &[f32] {
        for (i, env) in self.envs.iter_mut().enumerate() {
            env.reset(&mut self.obs[i * self.obs_dim..(i + 1) * self.obs_dim]);
            self.running_return[i] = 0.0;
            self.running_length[i] = 0;
        }
        &self.obs
    }

    /// Steps every environment with its slice of `actions` (`n * action_space().dim()`
    /// values, environment-major) and resets those whose episode ended.
    pub fn step(&mut self, actions: &[f32]) -> Result<VecStep<'_>, VecError> {
        let (n, dim, od) = (self.envs.len(), self.action_space.dim(), self.obs_dim);
        if actions.len() != n * dim {
            return Err(VecError::WrongLength { expected: n * dim, n_envs: n, dim, found: actions.len() });
        }
        // Check every action first, so a bad one leaves no environment half-stepped.
        for (i, env) in self.envs.iter().enumerate() {
            env.check_action(&actions[i * dim..(i + 1) * dim]).map_err(|source| VecError::Action { env: i, source })?;
        }
        for (i, env) in self.envs.iter_mut().enumerate() {
            let row = &mut self.obs[i * od..(i + 1) * od];
            let s = env
                .step(&actions[i * dim..(i + 1) * dim], row)
                .map_err(|source| VecError::Action { env: i, source })?;
            self.rewards[i] = s.reward as f32;
            self.terminated[i] = s.terminated;
            self.truncated[i] = s.truncated;
            self.running_return[i] += s.reward;
            self.running_length[i] += 1;
            self.episodes[i] = None;
            if let Some(outcome) = s.outcome {
                self.final_obs[i * od..(i + 1) * od].copy_from_slice(row);
                self.episodes[i] = Some(EpisodeEnd {
                    outcome,
                    episode_return: self.running_return[i],
                    length: self.running_length[i],
                });
                self.running_return[i] = 0.0;
                self.running_length[i] = 0;
                env.reset(row);
            }
        }
        Ok(VecStep {
            obs_dim: od,
            obs: &self.obs,
            rewards: &self.rewards,
            terminated: &self.terminated,
            truncated: &self.truncated,
            episodes: &self.episodes,
            final_obs: &self.final_obs,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::Scenario;

    #[test]
    fn same_seed_same_run_and_final_obs_precede_reset() {
        let run = |seed| {
            let mut v = VecEnv::new(&Scenario::Ctf2v2.config(), 4, seed).unwrap();
            v.reset();
            let mut ends = Vec::new();
            for t in 0..300 {
                let actions: Vec<f32> = (0..8).map(|k| ((t + k) % 5) as f32).collect();
                let s = v.step(&actions).unwrap();
                for i in 0..4 {
                    if let Some(e) = s.episodes[i] {
                        let fo = s.final_obs_of(i).unwrap().to_vec();
                        assert!(s.terminated[i] || s.truncated[i]);
                        ends.push((i, e, fo));
                    }
                }
            }
            ends
        };
        let a = run(5);
        assert!(a.len() > 4);
        assert_eq!(a, run(5));
        assert_ne!(a, run(6));
    }

    #[test]
    fn action_errors_name_the_environment() {
        let mut v = VecEnv::new(&Scenario::Ctf1v1.config(), 2, 0).unwrap();
        v.reset();
        let e = v.step(&[0.0, 7.0]).unwrap_err();
        assert_eq!(
            e.to_string(),
            "environment 1: action 0: 7 is out of range; expected an integer in 0..5 (0 stay, 1 left, 2 down, 3 right, 4 up)"
        );
        assert!(matches!(v.step(&[0.0]), Err(VecError::WrongLength { expected: 2, .. })));
    }
}
