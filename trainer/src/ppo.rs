//! PPO with CleanRL's semantics (METHOD.md §5): the rollout buffer, GAE, and the update —
//! per-minibatch advantage normalization, clipped surrogate and value losses, entropy bonus,
//! global gradient-norm clipping over actor and critic, one Adam step per minibatch, a fresh
//! permutation of the batch every epoch, and CleanRL's debug metrics.

use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::chip_aware::ChipQuant;
use crate::config::TrainConfig;
use crate::head::{Head, PolicyHead};
use crate::model::{ActorCritic, NetShape};

/// One rollout: `num_steps × num_envs` transitions, step-major (row `t * n + i`).
#[derive(Clone, Debug, Default)]
pub struct Rollout {
    /// Observations the actions were chosen on (normalized when normalization is on).
    pub obs: Vec<f32>,
    /// Actions (the unclipped sample for continuous heads).
    pub actions: Vec<f32>,
    /// Log-probabilities of the actions when sampled.
    pub logp: Vec<f32>,
    /// Rewards (normalized, clipped, and with truncation bootstraps added, as configured).
    pub rewards: Vec<f32>,
    /// CleanRL's `dones[t]`: whether `obs[t]` starts a new episode.
    pub dones: Vec<bool>,
    /// Critic values at `obs`.
    pub values: Vec<f32>,
    /// Dithered chip-aware training: per transition, the phases the actor's hidden rounding
    /// used (one per hidden unit, layer after layer); empty otherwise.
    pub phases: Vec<f32>,
}

impl Rollout {
    /// Empties the buffer, keeping its capacity.
    pub fn clear(&mut self) {
        self.obs.clear();
        self.actions.clear();
        self.logp.clear();
        self.rewards.clear();
        self.dones.clear();
        self.values.clear();
        self.phases.clear();
    }
}

/// GAE (METHOD.md §5.3): advantages and returns (`A + V`), step-major like the rollout.
pub fn gae(
    r: &Rollout,
    n_envs: usize,
    next_value: &[f32],
    next_done: &[bool],
    gamma: f64,
    lambda: f64,
) -> (Vec<f32>, Vec<f32>) {
    let t_max = r.rewards.len() / n_envs;
    let mut adv = vec![0.0f32; r.rewards.len()];
    for i in 0..n_envs {
        let mut last = 0.0f64;
        for t in (0..t_max).rev() {
            let k = t * n_envs + i;
            let (nonterminal, next_v) = if t == t_max - 1 {
                (if next_done[i] { 0.0 } else { 1.0 }, f64::from(next_value[i]))
            } else {
                (if r.dones[k + n_envs] { 0.0 } else { 1.0 }, f64::from(r.values[k + n_envs]))
            };
            let delta = f64::from(r.rewards[k]) + gamma * next_v * nonterminal - f64::from(r.values[k]);
            last = delta + gamma * lambda * nonterminal * last;
            adv[k] = last as f32;
        }
    }
    let returns = adv.iter().zip(&r.values).map(|(a, v)| a + v).collect();
    (adv, returns)
}

/// CleanRL's logged quantities of one update.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct UpdateStats {
    /// Policy loss of the last minibatch.
    pub policy_loss: f64,
    /// Value loss of the last minibatch.
    pub value_loss: f64,
    /// Mean entropy of the last minibatch.
    pub entropy: f64,
    /// `mean(−logratio)` of the last minibatch.
    pub old_approx_kl: f64,
    /// `mean((ratio − 1) − logratio)` of the last minibatch.
    pub approx_kl: f64,
    /// Mean over all minibatches of the fraction with `|ratio − 1| > clip_coef`.
    pub clipfrac: f64,
    /// `1 − Var(R − V) / Var(R)` over the batch (`None` where CleanRL logs NaN: `Var(R) = 0`).
    pub explained_variance: Option<f64>,
    /// Global gradient norm before clipping, mean over minibatches.
    pub grad_norm: f64,
    /// Gradient steps taken (fewer than epochs × minibatches when `target_kl` stopped early).
    pub gradient_steps: u64,
}

/// Bad numbers: training produced a NaN or infinity.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum NumericError {
    /// A loss or the gradient norm is not finite.
    #[error("{what} is {value} at epoch {epoch}, minibatch {minibatch}; the update was not applied")]
    NonFinite {
        /// Which quantity.
        what: &'static str,
        /// Its value.
        value: f64,
        /// Epoch (0-based).
        epoch: usize,
        /// Minibatch (0-based).
        minibatch: usize,
    },
}

/// The trained networks, their optimizer and the update.
#[derive(Clone)]
pub struct Learner {
    /// Shapes.
    pub shape: NetShape,
    /// The head.
    pub head: Head,
    /// Actor and critic on the autodiff device.
    pub model: ActorCritic,
    /// Adam.
    pub optim: ModuleOptimizer,
    /// The autodiff device.
    pub device: Device,
}

/// `Var` with the unbiased (N − 1) denominator, as torch's `std()`.
pub(crate) fn mean_std(x: &[f32]) -> (f64, f64) {
    let n = x.len() as f64;
    let mean = x.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
    let var = x.iter().map(|&v| (f64::from(v) - mean).powi(2)).sum::<f64>() / (n - 1.0);
    (mean, var.sqrt())
}

/// numpy's `var` (population).
pub(crate) fn var(x: impl Iterator<Item = f64> + Clone) -> f64 {
    let n = x.clone().count() as f64;
    let mean = x.clone().sum::<f64>() / n;
    x.map(|v| (v - mean).powi(2)).sum::<f64>() / n
}

struct Minibatch {
    obs: Tensor<2>,
    actions: Vec<f32>,
    logp: Tensor<1>,
    adv: Tensor<1>,
    returns: Tensor<1>,
    values: Tensor<1>,
    /// The rollout's rounding phases of these transitions (empty without dithering).
    phases: Vec<f32>,
}

impl Learner {
    /// The networks from `params` on the trainer's device, with a fresh Adam (`adam_eps`).
    pub fn new(config: &TrainConfig, shape: NetShape, head: Head, params: &[crate::model::NamedParam]) -> Learner {
        let device = crate::run::device();
        let model = ActorCritic::from_params(&shape, params, &device);
        let optim = AdamConfig::new().with_epsilon(config.adam_eps as f32).init();
        Learner { shape, head, model, optim, device }
    }

    /// Computes the global L2 norm of all gradients and scales them to at most `max_norm`
    /// (torch's `clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when below 1).
    fn clip_global(&self, grads: &mut GradientsParams, max_norm: f64) -> f64 {
        let ids = ActorCritic::param_ids(&self.shape);
        let mut sq = 0.0f64;
        for &(id, rank) in &ids {
            let data = match rank {
                1 => grads.get::<1>(id).map(|g| g.into_data()),
                _ => grads.get::<2>(id).map(|g| g.into_data()),
            };
            if let Some(d) = data {
                sq += d.as_slice::<f32>().expect("f32 gradients").iter().map(|&g| f64::from(g).powi(2)).sum::<f64>();
            }
        }
        let norm = sq.sqrt();
        let coef = max_norm / (norm + 1e-6);
        if coef < 1.0 {
            for &(id, rank) in &ids {
                match rank {
                    1 => {
                        if let Some(g) = grads.remove::<1>(id) {
                            grads.register(id, g.mul_scalar(coef));
                        }
                    }
                    _ => {
                        if let Some(g) = grads.remove::<2>(id) {
                            grads.register(id, g.mul_scalar(coef));
                        }
                    }
                }
            }
        }
        norm
    }

    fn minibatch(&self, idx: &[usize], r: &Rollout, adv: &[f32], returns: &[f32], c: &TrainConfig) -> Minibatch {
        let d = self.shape.obs_dim;
        let ad = self.head.action_dim();
        let m = idx.len();
        let mut obs = Vec::with_capacity(m * d);
        let mut actions = Vec::with_capacity(m * ad);
        let per = r.phases.len() / r.rewards.len().max(1);
        let mut phases = Vec::with_capacity(m * per);
        for &k in idx {
            obs.extend_from_slice(&r.obs[k * d..(k + 1) * d]);
            actions.extend_from_slice(&r.actions[k * ad..(k + 1) * ad]);
            phases.extend_from_slice(&r.phases[k * per..(k + 1) * per]);
        }
        let mut mb_adv: Vec<f32> = idx.iter().map(|&k| adv[k]).collect();
        if c.norm_adv && m > 1 {
            let (mean, std) = mean_std(&mb_adv);
            mb_adv.iter_mut().for_each(|a| *a = ((f64::from(*a) - mean) / (std + 1e-8)) as f32);
        }
        let dev = &self.device;
        let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [m]), dev);
        Minibatch {
            obs: Tensor::<2>::from_data(TensorData::new(obs, [m, d]), dev),
            actions,
            logp: t1(idx.iter().map(|&k| r.logp[k]).collect()),
            adv: t1(mb_adv),
            returns: t1(idx.iter().map(|&k| returns[k]).collect()),
            values: t1(idx.iter().map(|&k| r.values[k]).collect()),
            phases,
        }
    }

    /// One PPO update on a rollout with its advantages and returns; `lr` is this iteration's
    /// learning rate. The permutations come from `rng`. With `quant` the actor's hidden
    /// activations are rounded as in the rollout that chose the actions (chip-aware training).
    #[allow(clippy::too_many_arguments)] // the rollout, its targets, and the iteration's settings
    pub fn update(
        &mut self,
        r: &Rollout,
        adv: &[f32],
        returns: &[f32],
        c: &TrainConfig,
        lr: f64,
        quant: Option<&ChipQuant>,
        rng: &mut ChaCha8Rng,
    ) -> Result<UpdateStats, NumericError> {
        let act = c.activation();
        let batch = r.rewards.len();
        let mb_size = c.minibatch_size();
        let mut stats = UpdateStats::default();
        let (mut clipfracs, mut grad_norms) = (Vec::new(), Vec::new());
        let mut perm: Vec<usize> = (0..batch).collect();
        'epochs: for epoch in 0..c.update_epochs {
            // np.random.shuffle: Fisher-Yates from the end.
            for i in (1..batch).rev() {
                let j = rng.random_range(0..=i);
                perm.swap(i, j);
            }
            for (minibatch, idx) in perm.chunks(mb_size).enumerate() {
                let mb = self.minibatch(idx, r, adv, returns, c);
                let phases = (!mb.phases.is_empty()).then_some(mb.phases.as_slice());
                let out = self.model.actor.forward(mb.obs.clone(), &self.shape, &act, quant, phases);
                let log_std = self.model.log_std.as_ref().map(|p| p.val());
                let (newlogp, entropy) = self.head.log_prob_entropy(out, log_std, &mb.actions);
                let m = idx.len();
                let newvalue = self.model.critic.forward(mb.obs, &act).reshape([m]);
                let logratio = newlogp - mb.logp;
                let ratio = logratio.clone().exp();

                let lr_data = logratio.clone().detach().into_data();
                let ra_data = ratio.clone().detach().into_data();
                let lrs = lr_data.as_slice::<f32>().expect("f32");
                let ras = ra_data.as_slice::<f32>().expect("f32");
                let n = m as f64;
                stats.old_approx_kl = lrs.iter().map(|&l| -f64::from(l)).sum::<f64>() / n;
                stats.approx_kl =
                    lrs.iter().zip(ras).map(|(&l, &q)| (f64::from(q) - 1.0) - f64::from(l)).sum::<f64>() / n;
                clipfracs.push(ras.iter().filter(|&&q| (f64::from(q) - 1.0).abs() > c.clip_coef).count() as f64 / n);

                let pg1 = mb.adv.clone().neg() * ratio.clone();
                let pg2 = mb.adv.neg() * ratio.clamp(1.0 - c.clip_coef, 1.0 + c.clip_coef);
                let pg_loss = pg1.max_pair(pg2).mean();
                let v_loss = if c.clip_vloss {
                    let unclipped = (newvalue.clone() - mb.returns.clone()).powi_scalar(2);
                    let clipped = mb.values.clone() + (newvalue - mb.values).clamp(-c.clip_coef, c.clip_coef);
                    let clipped = (clipped - mb.returns).powi_scalar(2);
                    unclipped.max_pair(clipped).mean() * 0.5
                } else {
                    (newvalue - mb.returns).powi_scalar(2).mean() * 0.5
                };
                let entropy_loss = entropy.mean();
                let loss = pg_loss.clone() - entropy_loss.clone() * c.ent_coef + v_loss.clone() * c.vf_coef;

                let loss_value = f64::from(loss.clone().detach().into_scalar::<f32>());
                if !loss_value.is_finite() {
                    return Err(NumericError::NonFinite { what: "the loss", value: loss_value, epoch, minibatch });
                }
                stats.policy_loss = f64::from(pg_loss.detach().into_scalar::<f32>());
                stats.value_loss = f64::from(v_loss.detach().into_scalar::<f32>());
                stats.entropy = f64::from(entropy_loss.detach().into_scalar::<f32>());

                let mut grads = GradientsParams::from_grads(loss.backward(), &self.model);
                let norm = self.clip_global(&mut grads, c.max_grad_norm);
                if !norm.is_finite() {
                    return Err(NumericError::NonFinite { what: "the gradient norm", value: norm, epoch, minibatch });
                }
                grad_norms.push(norm);
                self.model = self.optim.step(lr, self.model.clone(), grads);
                stats.gradient_steps += 1;
            }
            if let Some(kl) = c.target_kl
                && stats.approx_kl > kl
            {
                break 'epochs;
            }
        }
        stats.clipfrac = clipfracs.iter().sum::<f64>() / clipfracs.len().max(1) as f64;
        stats.grad_norm = grad_norms.iter().sum::<f64>() / grad_norms.len().max(1) as f64;
        let var_y = var(returns.iter().map(|&v| f64::from(v)));
        let var_resid = var(returns.iter().zip(&r.values).map(|(&y, &v)| f64::from(y) - f64::from(v)));
        stats.explained_variance = (var_y != 0.0).then(|| 1.0 - var_resid / var_y);
        Ok(stats)
    }
}
