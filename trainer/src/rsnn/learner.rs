//! The update side of the RSNN: the network as a burn module, its unrolled forward over one
//! environment step's network steps with e-prop's stop-gradients and the dampened
//! pseudo-derivative, and the PPO update of METHOD.md §5 plus the rate regularizer.

use burn::module::{Module, Param, ParamId};
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer};
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;

use super::net::{NeuronConsts, param_layout};
use crate::config::{RsnnConfig, TrainConfig};
use crate::head::{Head, PolicyHead};
use crate::model::NamedParam;
use crate::ppo::{NumericError, Rollout, UpdateStats, mean_std, var};

/// The trained parameters, in burn's `[in, out]` layout, with ids 1, 2, … in
/// [`param_layout`] order (so a saved optimizer state finds them again).
#[derive(Module, Debug)]
pub struct RsnnModule {
    /// `[obs_dim, n_rec]`.
    pub w_in: Param<Tensor<2>>,
    /// `[n_rec, n_rec]`, row = presynaptic unit; its diagonal is masked out in the forward.
    pub w_rec: Param<Tensor<2>>,
    /// `[n_rec, n_out]`.
    pub w_out: Param<Tensor<2>>,
    /// `[n_out]`.
    pub b_out: Param<Tensor<1>>,
    /// `[n_rec, 1]`.
    pub w_value: Param<Tensor<2>>,
    /// `[1]`.
    pub b_value: Param<Tensor<1>>,
    /// `log σ` (Gaussian head only).
    pub log_std: Option<Param<Tensor<1>>>,
}

/// The recurrent state entering an unroll, one row per transition (data: no gradient).
pub struct StateTensors {
    /// Membrane potentials.
    pub v: Tensor<2>,
    /// Adaptation.
    pub b: Tensor<2>,
    /// Last spikes.
    pub z: Tensor<2>,
    /// Refractory steps left.
    pub r: Tensor<2>,
    /// Readout traces.
    pub f: Tensor<2>,
}

/// The outputs of an unroll.
pub struct Unrolled {
    /// Policy readout at the last network step, `[m, n_out]`.
    pub out: Tensor<2>,
    /// Value readout at the last network step, `[m]`.
    pub value: Tensor<1>,
    /// Spikes per row and unit summed over the network steps, `[m, n_rec]` (with the
    /// pseudo-gradient, for the rate regularizer).
    pub spikes: Tensor<2>,
}

/// The network, its optimizer, and what the forward needs besides the parameters.
#[derive(Clone)]
pub struct RsnnLearner {
    /// The parameters on the autodiff device.
    pub module: RsnnModule,
    /// Adam over all of them.
    pub optim: ModuleOptimizer,
    /// The head.
    pub head: Head,
    /// The device.
    pub device: Device,
    /// Observation length.
    pub obs_dim: usize,
    /// Recurrent units.
    pub n_rec: usize,
    /// The constants.
    pub consts: NeuronConsts,
    /// Per-unit threshold adaptation, `[1, n_rec]`.
    beta: Tensor<2>,
    /// 1 off the diagonal, 0 on it: no self-connections, and none can grow.
    rec_mask: Tensor<2>,
    rate_target: f64,
    rate_cost: f64,
}

fn transpose(values: &[f32], rows: usize, cols: usize) -> Vec<f32> {
    let mut t = vec![0.0; values.len()];
    for r in 0..rows {
        for c in 0..cols {
            t[c * rows + r] = values[r * cols + c];
        }
    }
    t
}

fn param<const D: usize>(id: u64, values: Vec<f32>, shape: [usize; D], device: &Device) -> Param<Tensor<D>> {
    let t = Tensor::<D>::from_data(TensorData::new(values, shape), device);
    let t = if t.is_autodiff() { t.require_grad() } else { t };
    Param::initialized(ParamId::from(id), t)
}

impl RsnnModule {
    /// The module on `device` from parameters in [`param_layout`] order (PyTorch layout).
    pub fn from_params(params: &[NamedParam], device: &Device) -> RsnnModule {
        let w2 = |id: u64, p: &NamedParam| {
            let (rows, cols) = (p.shape[0], p.shape[1]);
            param(id, transpose(&p.values, rows, cols), [cols, rows], device)
        };
        let w1 = |id: u64, p: &NamedParam| param(id, p.values.clone(), [p.values.len()], device);
        RsnnModule {
            w_in: w2(1, &params[0]),
            w_rec: w2(2, &params[1]),
            w_out: w2(3, &params[2]),
            b_out: w1(4, &params[3]),
            w_value: w2(5, &params[4]),
            b_value: w1(6, &params[5]),
            log_std: params.get(6).map(|p| w1(7, p)),
        }
    }

    /// The parameters in [`param_layout`] order, PyTorch layout.
    pub fn to_params(&self) -> Vec<NamedParam> {
        let w2 = |p: &Param<Tensor<2>>| {
            let t = p.val();
            let [rows, cols] = t.dims();
            transpose(&t.into_data().try_into_vec::<f32>().expect("f32 weights"), rows, cols)
        };
        let w1 = |p: &Param<Tensor<1>>| p.val().into_data().try_into_vec::<f32>().expect("f32 biases");
        let [obs_dim, n_rec] = self.w_in.val().dims();
        let n_out = self.b_out.val().dims()[0];
        let mut values = vec![
            w2(&self.w_in),
            w2(&self.w_rec),
            w2(&self.w_out),
            w1(&self.b_out),
            w2(&self.w_value),
            w1(&self.b_value),
        ];
        values.extend(self.log_std.as_ref().map(w1));
        param_layout(obs_dim, n_rec, n_out, self.log_std.is_some())
            .into_iter()
            .zip(values)
            .map(|((name, shape), values)| NamedParam { name, shape, values })
            .collect()
    }

    /// Every parameter's id and rank.
    fn ids(&self) -> Vec<(ParamId, usize)> {
        let mut v = vec![
            (self.w_in.id, 2),
            (self.w_rec.id, 2),
            (self.w_out.id, 2),
            (self.b_out.id, 1),
            (self.w_value.id, 2),
            (self.b_value.id, 1),
        ];
        v.extend(self.log_std.as_ref().map(|p| (p.id, 1)));
        v
    }
}

impl RsnnLearner {
    /// The learner of `params` with a fresh Adam (`config.adam_eps`).
    pub fn new(
        config: &TrainConfig,
        rsnn: &RsnnConfig,
        head: Head,
        params: &[NamedParam],
        beta: &[f32],
    ) -> RsnnLearner {
        let device = crate::run::device();
        let module = RsnnModule::from_params(params, &device);
        let n_rec = beta.len();
        let mask: Vec<f32> = (0..n_rec * n_rec).map(|k| if k / n_rec == k % n_rec { 0.0 } else { 1.0 }).collect();
        RsnnLearner {
            obs_dim: params[0].shape[1],
            n_rec,
            consts: NeuronConsts::new(rsnn),
            beta: Tensor::<2>::from_data(TensorData::new(beta.to_vec(), [1, n_rec]), &device),
            rec_mask: Tensor::<2>::from_data(TensorData::new(mask, [n_rec, n_rec]), &device),
            rate_target: rsnn.rate_target,
            rate_cost: rsnn.rate_cost,
            optim: AdamConfig::new().with_epsilon(config.adam_eps as f32).init(),
            module,
            head,
            device,
        }
    }

    /// `H(u)` in the forward with the gradient `dampening · max(0, 1 − |u|)` (METHOD.md
    /// §6.2's ψ, per unit of `u = (v − A)/v_th`): the hard step plus `s(u) − detach(s(u))`,
    /// exactly zero in value, where `s` is the pseudo-derivative's integral
    /// `dampening · (c − c·|c|/2)`, `c = clamp(u, −1, 1)`.
    fn spike(&self, u: Tensor<2>) -> Tensor<2> {
        let hard = u.clone().greater_elem(0.0).float();
        let c = u.clamp(-1.0, 1.0);
        let s = (c.clone() - c.clone() * c.abs() * 0.5) * f64::from(self.consts.dampening);
        hard + (s.clone() - s.detach())
    }

    /// Runs `steps_per_action` network steps on `obs` (`[m, obs_dim]`, repeated) from
    /// `state`. The previous step's spikes enter `W_rec · z` and the reset detached (e-prop's
    /// gradient, METHOD.md §6.2); their path into the unit's own adaptation keeps its
    /// gradient (e-prop's `ρ − ψβ` term), as do the paths through `v` (α) and `b` (ρ).
    pub fn unroll(&self, obs: Tensor<2>, state: StateTensors) -> Unrolled {
        let m = &self.module;
        let c = &self.consts;
        let (v_th, n_ref) = (f64::from(c.v_th), f64::from(c.n_refractory));
        let i_in = obs.matmul(m.w_in.val());
        let w_rec = m.w_rec.val() * self.rec_mask.clone();
        let StateTensors { mut v, mut b, mut z, mut r, mut f } = state;
        let mut spikes = z.zeros_like();
        for _ in 0..c.steps_per_action {
            let z_cut = z.clone().detach();
            v = v * f64::from(c.alpha) + i_in.clone() + z_cut.clone().matmul(w_rec.clone()) - z_cut * v_th;
            b = b * f64::from(c.rho) + z;
            let threshold = b.clone() * self.beta.clone() + v_th;
            let candidate = self.spike((v.clone() - threshold) / v_th);
            let refractory = r.clone().greater_elem(0.5).float();
            z = candidate * (refractory.neg() + 1.0);
            r = (r - 1.0).clamp_min(0.0) + z.clone().detach() * n_ref;
            f = f * f64::from(c.kappa) + z.clone() * (1.0 - f64::from(c.kappa));
            spikes = spikes + z.clone();
        }
        let rows = f.dims()[0];
        let out = f.clone().matmul(m.w_out.val()) + m.b_out.val().unsqueeze::<2>();
        let value = (f.matmul(m.w_value.val()) + m.b_value.val().unsqueeze::<2>()).reshape([rows]);
        Unrolled { out, value, spikes }
    }

    /// The stored states of transitions `idx` (five `n_rec` vectors each: v, b, z, r, f).
    pub fn state_tensors(&self, states: &[f32], idx: &[usize]) -> StateTensors {
        let n = self.n_rec;
        let mut parts: [Vec<f32>; 5] = Default::default();
        for &k in idx {
            let row = &states[k * 5 * n..(k + 1) * 5 * n];
            for (p, part) in parts.iter_mut().enumerate() {
                part.extend_from_slice(&row[p * n..(p + 1) * n]);
            }
        }
        let m = idx.len();
        let [v, b, z, r, f] = parts.map(|p| Tensor::<2>::from_data(TensorData::new(p, [m, n]), &self.device));
        StateTensors { v, b, z, r, f }
    }

    /// The rate regularizer `rate_cost · Σ_j (rate_j − target)²`, rate_j being unit j's mean
    /// spikes per network step over the rows (Bellec et al.'s Atari loss).
    pub fn rate_loss(&self, spikes: Tensor<2>) -> Tensor<1> {
        let [m, _] = spikes.dims();
        let per_step = (m as f64) * f64::from(self.consts.steps_per_action);
        let rate = spikes.sum_dim(0) / per_step;
        (rate - self.rate_target).powi_scalar(2).sum() * self.rate_cost
    }

    /// Computes the global L2 norm of all gradients and scales them to at most `max_norm`
    /// (torch's `clip_grad_norm_`, as [`crate::ppo::Learner`] does).
    fn clip_global(&self, grads: &mut GradientsParams, max_norm: f64) -> f64 {
        let ids = self.module.ids();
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
                if rank == 1 {
                    if let Some(g) = grads.remove::<1>(id) {
                        grads.register(id, g.mul_scalar(coef));
                    }
                } else if let Some(g) = grads.remove::<2>(id) {
                    grads.register(id, g.mul_scalar(coef));
                }
            }
        }
        norm
    }

    /// One PPO update (METHOD.md §5.1, as [`crate::ppo::Learner::update`]) on a rollout, its
    /// stored recurrent states (`5 · n_rec` values per transition) and its targets, plus the
    /// rate regularizer; `lr` is this iteration's learning rate, the permutations come from
    /// `rng`.
    #[allow(clippy::too_many_arguments)] // the rollout, its states and targets, the settings
    pub fn update(
        &mut self,
        r: &Rollout,
        states: &[f32],
        adv: &[f32],
        returns: &[f32],
        c: &TrainConfig,
        lr: f64,
        rng: &mut ChaCha8Rng,
    ) -> Result<UpdateStats, NumericError> {
        let batch = r.rewards.len();
        let mut stats = UpdateStats::default();
        let (mut clipfracs, mut grad_norms) = (Vec::new(), Vec::new());
        let mut perm: Vec<usize> = (0..batch).collect();
        'epochs: for epoch in 0..c.update_epochs {
            for i in (1..batch).rev() {
                let j = rng.random_range(0..=i);
                perm.swap(i, j);
            }
            for (minibatch, idx) in perm.chunks(c.minibatch_size()).enumerate() {
                let loss = self.minibatch_loss(idx, r, states, adv, returns, c, &mut stats, &mut clipfracs);
                let loss_value = f64::from(loss.clone().detach().into_scalar::<f32>());
                if !loss_value.is_finite() {
                    return Err(NumericError::NonFinite { what: "the loss", value: loss_value, epoch, minibatch });
                }
                let mut grads = GradientsParams::from_grads(loss.backward(), &self.module);
                let norm = self.clip_global(&mut grads, c.max_grad_norm);
                if !norm.is_finite() {
                    return Err(NumericError::NonFinite { what: "the gradient norm", value: norm, epoch, minibatch });
                }
                grad_norms.push(norm);
                self.module = self.optim.step(lr, self.module.clone(), grads);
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

    /// The loss of one minibatch; records CleanRL's statistics into `stats` and `clipfracs`.
    #[allow(clippy::too_many_arguments)] // the minibatch, the rollout it indexes, the outputs
    fn minibatch_loss(
        &self,
        idx: &[usize],
        r: &Rollout,
        states: &[f32],
        adv: &[f32],
        returns: &[f32],
        c: &TrainConfig,
        stats: &mut UpdateStats,
        clipfracs: &mut Vec<f64>,
    ) -> Tensor<1> {
        let (d, ad, m) = (self.obs_dim, self.head.action_dim(), idx.len());
        let dev = &self.device;
        let t1 = |v: Vec<f32>| Tensor::<1>::from_data(TensorData::new(v, [m]), dev);
        let mut obs = Vec::with_capacity(m * d);
        let mut actions = Vec::with_capacity(m * ad);
        for &k in idx {
            obs.extend_from_slice(&r.obs[k * d..(k + 1) * d]);
            actions.extend_from_slice(&r.actions[k * ad..(k + 1) * ad]);
        }
        let mut mb_adv: Vec<f32> = idx.iter().map(|&k| adv[k]).collect();
        if c.norm_adv && m > 1 {
            let (mean, std) = mean_std(&mb_adv);
            mb_adv.iter_mut().for_each(|a| *a = ((f64::from(*a) - mean) / (std + 1e-8)) as f32);
        }
        let obs = Tensor::<2>::from_data(TensorData::new(obs, [m, d]), dev);
        let net = self.unroll(obs, self.state_tensors(states, idx));
        let log_std = self.module.log_std.as_ref().map(|p| p.val());
        let (newlogp, entropy) = self.head.log_prob_entropy(net.out, log_std, &actions);
        let logratio = newlogp - t1(idx.iter().map(|&k| r.logp[k]).collect());
        let ratio = logratio.clone().exp();

        let lr_data = logratio.detach().into_data();
        let ra_data = ratio.clone().detach().into_data();
        let lrs = lr_data.as_slice::<f32>().expect("f32");
        let ras = ra_data.as_slice::<f32>().expect("f32");
        let n = m as f64;
        stats.old_approx_kl = lrs.iter().map(|&l| -f64::from(l)).sum::<f64>() / n;
        stats.approx_kl = lrs.iter().zip(ras).map(|(&l, &q)| (f64::from(q) - 1.0) - f64::from(l)).sum::<f64>() / n;
        clipfracs.push(ras.iter().filter(|&&q| (f64::from(q) - 1.0).abs() > c.clip_coef).count() as f64 / n);

        let mb_adv = t1(mb_adv);
        let pg1 = mb_adv.clone().neg() * ratio.clone();
        let pg2 = mb_adv.neg() * ratio.clamp(1.0 - c.clip_coef, 1.0 + c.clip_coef);
        let pg_loss = pg1.max_pair(pg2).mean();
        let (mb_returns, mb_values) =
            (t1(idx.iter().map(|&k| returns[k]).collect()), t1(idx.iter().map(|&k| r.values[k]).collect()));
        let v_loss = if c.clip_vloss {
            let unclipped = (net.value.clone() - mb_returns.clone()).powi_scalar(2);
            let clipped = mb_values.clone() + (net.value - mb_values).clamp(-c.clip_coef, c.clip_coef);
            unclipped.max_pair((clipped - mb_returns).powi_scalar(2)).mean() * 0.5
        } else {
            (net.value - mb_returns).powi_scalar(2).mean() * 0.5
        };
        let entropy_loss = entropy.mean();
        stats.policy_loss = f64::from(pg_loss.clone().detach().into_scalar::<f32>());
        stats.value_loss = f64::from(v_loss.clone().detach().into_scalar::<f32>());
        stats.entropy = f64::from(entropy_loss.clone().detach().into_scalar::<f32>());
        pg_loss - entropy_loss * c.ent_coef + v_loss * c.vf_coef + self.rate_loss(net.spikes)
    }
}
