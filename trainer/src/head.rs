//! Action distributions on the actor's outputs (METHOD.md §4): independent categoricals (one for
//! ctf-1v1, two for ctf-2v2, log-probabilities and entropies summed) and a diagonal Gaussian
//! with a state-independent log standard deviation (parking).
//!
//! Sampling and greedy choices run in plain Rust on the rollout's outputs, drawing from the
//! run's seeded generator; log-probabilities and entropies for the loss run on burn tensors.

use burn::tensor::activation::log_softmax;
use burn::tensor::{Int, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use crate::model::standard_normal;
use s2act_envs::ActionSpace;

/// `ln √(2π)`.
const LN_SQRT_2PI: f64 = 0.918_938_533_204_672_8;

/// The policy head: the one definition, `s2act_ir::program::Head` (independent categoricals
/// over consecutive groups of logits, or a Gaussian over the action means). This module adds
/// what training needs on top of it ([`PolicyHead`]).
pub use s2act_ir::program::Head;

/// The head for an environment's action space.
pub fn head_for_space(space: &ActionSpace) -> Head {
    match space {
        ActionSpace::Discrete(v) => Head::categorical(&v.iter().map(|&n| n as u32).collect::<Vec<_>>()),
        ActionSpace::Continuous(n) => Head::Continuous { dim: *n as u32 },
    }
}

/// Sampling and log-probabilities of a head's distribution.
pub trait PolicyHead {
    /// Draws an action into `action` and returns its log-probability. Continuous actions are
    /// the unclipped Gaussian sample (the environment clips, CleanRL's `ClipAction`).
    fn sample(&self, out: &[f32], log_std: &[f32], rng: &mut ChaCha8Rng, action: &mut [f32]) -> f32;
    /// Log-probabilities `[batch]` of `actions` (`batch × action_dim`, row-major) and entropies
    /// `[batch]` under the actor's outputs `out` (`[batch, n_outputs]`).
    fn log_prob_entropy(&self, out: Tensor<2>, log_std: Option<Tensor<1>>, actions: &[f32]) -> (Tensor<1>, Tensor<1>);
}

impl PolicyHead for Head {
    fn sample(&self, out: &[f32], log_std: &[f32], rng: &mut ChaCha8Rng, action: &mut [f32]) -> f32 {
        match self.categorical_sizes() {
            Some(sizes) => {
                let mut logp = 0.0;
                let mut start = 0;
                for (slot, &n) in action.iter_mut().zip(&sizes) {
                    let logits = &out[start..start + n];
                    let lse = log_sum_exp(logits);
                    let u: f64 = rng.random();
                    let mut acc = 0.0;
                    let mut choice = n - 1;
                    for (i, &l) in logits.iter().enumerate() {
                        acc += (f64::from(l) - lse).exp();
                        if u < acc {
                            choice = i;
                            break;
                        }
                    }
                    *slot = choice as f32;
                    logp += f64::from(logits[choice]) - lse;
                    start += n;
                }
                logp as f32
            }
            None => {
                let mut logp = 0.0;
                for ((slot, &mean), &ls) in action.iter_mut().zip(out).zip(log_std) {
                    let std = f64::from(ls).exp();
                    let a = (f64::from(mean) + std * standard_normal(rng)) as f32;
                    *slot = a;
                    let d = (f64::from(a) - f64::from(mean)) / std;
                    logp += -0.5 * d * d - f64::from(ls) - LN_SQRT_2PI;
                }
                logp as f32
            }
        }
    }

    fn log_prob_entropy(&self, out: Tensor<2>, log_std: Option<Tensor<1>>, actions: &[f32]) -> (Tensor<1>, Tensor<1>) {
        let [batch, _] = out.dims();
        let device = out.device();
        let n_out = self.n_outputs();
        match self.categorical_sizes() {
            Some(sizes) => {
                let k = sizes.len();
                let mut logp: Option<Tensor<2>> = None;
                let mut entropy: Option<Tensor<2>> = None;
                let mut start = 0;
                for (h, &n) in sizes.iter().enumerate() {
                    let lsm = log_softmax(out.clone().narrow(1, start, n), 1);
                    let idx: Vec<i64> = (0..batch).map(|b| actions[b * k + h] as i64).collect();
                    let idx = Tensor::<2, Int>::from_data(TensorData::new(idx, [batch, 1]), &device);
                    let lp = lsm.clone().gather(1, idx);
                    let ent = (lsm.clone().exp() * lsm).sum_dim(1).neg();
                    logp = Some(match logp {
                        Some(a) => a + lp,
                        None => lp,
                    });
                    entropy = Some(match entropy {
                        Some(a) => a + ent,
                        None => ent,
                    });
                    start += n;
                }
                let logp = logp.expect("at least one categorical");
                let entropy = entropy.expect("at least one categorical");
                (logp.reshape([batch]), entropy.reshape([batch]))
            }
            None => {
                let n = n_out;
                let log_std = log_std.expect("a Gaussian head has log_std");
                let a = Tensor::<2>::from_data(TensorData::new(actions.to_vec(), [batch, n]), &device);
                let ls = log_std.clone().unsqueeze::<2>().expand([batch, n]);
                let var = (ls.clone() * 2.0).exp();
                let d = a - out;
                let logp = (d.clone() * d).div(var * 2.0).neg() - ls.clone() - LN_SQRT_2PI;
                let entropy = ls + (0.5 + LN_SQRT_2PI);
                (logp.sum_dim(1).reshape([batch]), entropy.sum_dim(1).reshape([batch]))
            }
        }
    }
}

fn log_sum_exp(x: &[f32]) -> f64 {
    let m = x.iter().fold(f64::NEG_INFINITY, |m, &v| m.max(f64::from(v)));
    m + x.iter().map(|&v| (f64::from(v) - m).exp()).sum::<f64>().ln()
}

/// Log-probability of `action` in plain Rust (used by tests and evaluation tooling).
pub fn log_prob(head: &Head, out: &[f32], log_std: &[f32], action: &[f32]) -> f64 {
    match head.categorical_sizes() {
        Some(sizes) => {
            let mut start = 0;
            let mut lp = 0.0;
            for (&a, &n) in action.iter().zip(&sizes) {
                let logits = &out[start..start + n];
                lp += f64::from(logits[a as usize]) - log_sum_exp(logits);
                start += n;
            }
            lp
        }
        None => action
            .iter()
            .zip(out)
            .zip(log_std)
            .map(|((&a, &m), &ls)| {
                let d = (f64::from(a) - f64::from(m)) / f64::from(ls).exp();
                -0.5 * d * d - f64::from(ls) - LN_SQRT_2PI
            })
            .sum(),
    }
}
