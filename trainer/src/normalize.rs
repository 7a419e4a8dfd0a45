//! Running observation and reward normalization, as CleanRL's continuous wrapper stack does it
//! (METHOD.md §5.2): gymnasium 0.29's `NormalizeObservation` and `NormalizeReward`, with the
//! `RunningMeanStd` of `gymnasium.wrappers.normalize` (float64, count starting at 1e-4).
//!
//! One normalizer is shared by all environments and updated row by row in environment order;
//! with one environment (CleanRL's continuous default) this is exactly the per-environment
//! wrapper, and it leaves one set of statistics to fold into the exported model.

use serde::{Deserialize, Serialize};

/// gymnasium's `RunningMeanStd`: a running mean and (population) variance per dimension.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RunningMeanStd {
    /// Mean per dimension.
    pub mean: Vec<f64>,
    /// Variance per dimension.
    pub var: Vec<f64>,
    /// Number of samples seen (starts at 1e-4).
    pub count: f64,
}

impl RunningMeanStd {
    /// Mean 0, variance 1, count 1e-4.
    pub fn new(dim: usize) -> Self {
        RunningMeanStd { mean: vec![0.0; dim], var: vec![1.0; dim], count: 1e-4 }
    }

    /// Adds one sample (`update_mean_var_count_from_moments` with a batch of one).
    pub fn update_one(&mut self, x: &[f32]) {
        self.update_with(x.iter().map(|&v| f64::from(v)));
    }

    /// Adds one float64 sample.
    pub fn update_one_f64(&mut self, x: &[f64]) {
        self.update_with(x.iter().copied());
    }

    fn update_with(&mut self, x: impl Iterator<Item = f64>) {
        let total = self.count + 1.0;
        for ((m, v), xi) in self.mean.iter_mut().zip(&mut self.var).zip(x) {
            let delta = xi - *m;
            let new_mean = *m + delta / total;
            let m2 = *v * self.count + delta * delta * self.count / total;
            *m = new_mean;
            *v = m2 / total;
        }
        self.count = total;
    }
}

/// `NormalizeObservation` followed by clipping to `[−clip, clip]`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsNormalizer {
    /// The running statistics.
    pub rms: RunningMeanStd,
    /// The clip bound (CleanRL: 10).
    pub clip: f64,
}

/// gymnasium's `epsilon` in both normalizers.
pub const NORM_EPS: f64 = 1e-8;

impl ObsNormalizer {
    /// A fresh normalizer for `dim` values.
    pub fn new(dim: usize, clip: f64) -> Self {
        ObsNormalizer { rms: RunningMeanStd::new(dim), clip }
    }

    /// Updates the statistics with `raw`, then writes the normalized, clipped row to `out`.
    pub fn update_and_normalize(&mut self, raw: &[f32], out: &mut [f32]) {
        self.rms.update_one(raw);
        self.normalize(raw, out);
    }

    /// Normalizes with the current statistics (no update).
    pub fn normalize(&self, raw: &[f32], out: &mut [f32]) {
        for (i, (o, &x)) in out.iter_mut().zip(raw).enumerate() {
            let z = (f64::from(x) - self.rms.mean[i]) / (self.rms.var[i] + NORM_EPS).sqrt();
            *o = z.clamp(-self.clip, self.clip) as f32;
        }
    }

    /// The divisor `σ = sqrt(var + ε)` per dimension, for folding into the first layer.
    pub fn std(&self) -> Vec<f64> {
        self.rms.var.iter().map(|v| (v + NORM_EPS).sqrt()).collect()
    }
}

/// One environment's step through the observation normalizer (if any), as the rollouts see
/// it: the episode's final observation, when it ended, into `final_out` first (it updates the
/// statistics, as CleanRL's wrapper does), then the next observation `raw` into `out`.
pub fn observe(
    norm: Option<&mut ObsNormalizer>,
    raw: &[f32],
    final_obs: Option<&[f32]>,
    out: &mut [f32],
    final_out: &mut [f32],
) {
    match norm {
        Some(norm) => {
            if let Some(fo) = final_obs {
                norm.update_and_normalize(fo, final_out);
            }
            norm.update_and_normalize(raw, out);
        }
        None => {
            if let Some(fo) = final_obs {
                final_out.copy_from_slice(fo);
            }
            out.copy_from_slice(raw);
        }
    }
}

/// `NormalizeReward(γ)` followed by clipping: scales rewards by the running standard deviation
/// of the discounted return (no mean subtraction).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RewardNormalizer {
    /// Running discounted return per environment.
    pub returns: Vec<f64>,
    /// Statistics of those returns (one dimension).
    pub rms: RunningMeanStd,
    /// Discount.
    pub gamma: f64,
    /// The clip bound (CleanRL: 10).
    pub clip: f64,
}

impl RewardNormalizer {
    /// A fresh normalizer for `n_envs` environments.
    pub fn new(n_envs: usize, gamma: f64, clip: f64) -> Self {
        RewardNormalizer { returns: vec![0.0; n_envs], rms: RunningMeanStd::new(1), gamma, clip }
    }

    /// Normalizes environment `env`'s reward. As in gymnasium 0.29 the running return is reset
    /// by `terminated` only (a truncation carries it into the next episode).
    pub fn normalize(&mut self, env: usize, reward: f32, terminated: bool) -> f32 {
        let g = &mut self.returns[env];
        *g = *g * self.gamma * if terminated { 0.0 } else { 1.0 } + f64::from(reward);
        let g = *g;
        self.rms.update_one_f64(&[g]);
        let scaled = f64::from(reward) / (self.rms.var[0] + NORM_EPS).sqrt();
        scaled.clamp(-self.clip, self.clip) as f32
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_the_batch_formula() {
        let xs = [1.0f32, 4.0, -2.0, 7.5];
        let mut rms = RunningMeanStd::new(1);
        for x in xs {
            rms.update_one(&[x]);
        }
        // One batch update of all four from the initial state (gymnasium's formula).
        let n = xs.len() as f64;
        let bm = xs.iter().map(|&x| f64::from(x)).sum::<f64>() / n;
        let bv = xs.iter().map(|&x| (f64::from(x) - bm).powi(2)).sum::<f64>() / n;
        let tot = 1e-4 + n;
        let mean = bm * n / tot;
        let var = (1e-4 + bv * n + bm * bm * 1e-4 * n / tot) / tot;
        assert!((rms.mean[0] - mean).abs() < 1e-12 && (rms.var[0] - var).abs() < 1e-12);
    }
}
