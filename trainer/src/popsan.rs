//! PopSAN, the population-coded spiking actor of Tang, Kumar, Yoo and Michmizos (CoRL 2020),
//! as its authors built it (METHOD.md §6.1, `popsan.py` of combra-lab/pop-spiking-deep-rl):
//!
//! * **encoder**: `encoder_pop` neurons per observation value with learnable Gaussian
//!   receptive fields (centers evenly spaced over ±`mu_range`, width `sigma`), each a
//!   regular-spiking integrate-and-fire neuron (`s2act_ir::population`), straight-through
//!   gradient through its spike;
//! * **hidden and output layers**: two-compartment current-based LIF,
//!   `c = ½ c + W s + b`, `v = ¾ v (1 − s_prev) + c`, `s = H(v − ½)`, with the rectangular
//!   pseudo-gradient `1{|v − ½| < ½}`; state starts at zero every inference and training is
//!   BPTT through the `timesteps` steps;
//! * **decoder**: `decoder_pop` output neurons per action value, their spike rate (count / T)
//!   mapped by a grouped linear layer (`decoder_pop` weights and a bias per action: the
//!   authors' `Conv1d(groups = act_dim)`) to a logit or a Gaussian mean.
//!
//! s2act's adaptation (METHOD.md §6.1, "Adaptation for s2act"): observations are normalized
//! (running mean and variance) and clipped to ±3 before encoding; the decoder's outputs are
//! the categorical logits for capture-the-flag (one logit per action of each agent, so a
//! discrete head reads the rate of its populations directly) and the Gaussian means for
//! parking without the authors' `tanh` (the environment clips actions to ±1, as for S2Act,
//! and a linear decoder can run on the chip's host as a matrix product); PyTorch's default
//! initialization of `nn.Linear` and `Conv1d` (uniform in ±1/√fan_in), `log_std` starting at
//! −0.5 as in the authors' PPO; the critic is a plain ReLU network (`model::Mlp`).
//!
//! [`PopSanNet`] is the plain-Rust copy used for rollouts, evaluation and the NIR export
//! ([`export_nir`]): the actor as a NIR graph of `Affine → CubaLIF` layers whose input is the
//! encoder's spikes, the encoder and the decoder described in the graph's metadata for the
//! host to run, as the authors ran them on Loihi's embedded cores.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use s2act_ir::population;

use crate::config::PopSanConfig;
use crate::model::{DenseLayer, NamedParam};
use crate::normalize::ObsNormalizer;

/// The NIR step the exported time constants are written for (the NIR paper's 0.1 ms, which
/// is `s2act-compile`'s default `--dt`).
pub const NIR_DT: f64 = 1e-4;

/// The burn module of the actor.
#[derive(Module, Debug)]
pub struct PopSan {
    /// Receptive-field centers, `[obs_dim · encoder_pop]` (value `d`'s neurons at
    /// `d · encoder_pop ..`).
    pub mu: Param<Tensor<1>>,
    /// Receptive-field widths, same layout.
    pub sigma: Param<Tensor<1>>,
    /// Hidden LIF layers' synapses, input first.
    pub hidden: Vec<Linear>,
    /// The output populations' synapses (`n_outputs · decoder_pop` neurons).
    pub out: Linear,
    /// Decoder weights `[n_outputs, decoder_pop]`.
    pub dec_w: Param<Tensor<2>>,
    /// Decoder biases `[n_outputs]`.
    pub dec_b: Param<Tensor<1>>,
}

/// `H(v − vth)` as a value, with the gradient `mask · ∂v` (`mask` 1 or 0 per element):
/// `H + (v − detach(v)) · mask`, whose value is exactly `H` because `v − detach(v)` is exactly
/// zero.
fn spike(v: Tensor<2>, vth: f64, window: Option<f64>) -> Tensor<2> {
    let h = v.clone().detach().greater_elem(vth).float();
    if !v.is_autodiff() {
        return h;
    }
    let through = v.clone() - v.clone().detach();
    match window {
        // The rectangular pseudo-gradient of the LIF layers.
        Some(w) => {
            let mask = (v.detach() - vth).abs().lower_elem(w).float();
            h + through * mask
        }
        // The encoder's straight-through gradient.
        None => h + through,
    }
}

impl PopSan {
    /// `[batch, obs_dim]` normalized observations → `[batch, n_outputs]` decoder outputs.
    pub fn forward(&self, x: Tensor<2>, cfg: &PopSanConfig) -> Tensor<2> {
        let [batch, d] = x.dims();
        let pe = cfg.encoder_pop;
        let n_enc = d * pe;
        let x = x.reshape([batch, d, 1]).repeat_dim(2, pe).reshape([batch, n_enc]);
        let mu = self.mu.val().reshape([1, n_enc]);
        let sigma = self.sigma.val().reshape([1, n_enc]);
        let a = ((x - mu) / sigma).powi_scalar(2).mul_scalar(-0.5).exp();
        let device = a.device();
        let layers: Vec<&Linear> = self.hidden.iter().chain(std::iter::once(&self.out)).collect();
        let widths: Vec<usize> = layers.iter().map(|l| l.weight.val().dims()[1]).collect();
        let zeros = |n: usize| Tensor::<2>::zeros([batch, n], &device);
        let mut v_enc = zeros(n_enc);
        let mut c: Vec<Tensor<2>> = widths.iter().map(|&n| zeros(n)).collect();
        let mut v: Vec<Tensor<2>> = widths.iter().map(|&n| zeros(n)).collect();
        let mut s: Vec<Tensor<2>> = widths.iter().map(|&n| zeros(n)).collect();
        let n_out = *widths.last().expect("an output layer");
        let mut count = zeros(n_out);
        for _ in 0..cfg.timesteps {
            v_enc = v_enc + a.clone();
            let s_enc = spike(v_enc.clone(), cfg.encoder_vth, None);
            v_enc = v_enc - s_enc.clone().mul_scalar(cfg.encoder_vth);
            let mut input = s_enc;
            for (l, layer) in layers.iter().enumerate() {
                c[l] = c[l].clone().mul_scalar(cfg.current_decay) + layer.forward(input);
                let keep = s[l].clone().neg().add_scalar(1.0);
                v[l] = v[l].clone().mul_scalar(cfg.voltage_decay) * keep + c[l].clone();
                s[l] = spike(v[l].clone(), cfg.vth, Some(cfg.grad_window));
                input = s[l].clone();
            }
            count = count + input;
        }
        let n_act = self.dec_b.val().dims()[0];
        let rate = count.div_scalar(f64::from(cfg.timesteps)).reshape([batch, n_act, cfg.decoder_pop]);
        let w = self.dec_w.val().reshape([1, n_act, cfg.decoder_pop]);
        (rate * w).sum_dim(2).reshape([batch, n_act]) + self.dec_b.val().reshape([1, n_act])
    }
}

/// The actor's parameter names and shapes in construction order (the critic and `log_std`
/// follow, as for S2Act).
pub fn param_layout(
    cfg: &PopSanConfig,
    obs_dim: usize,
    hidden: &[usize],
    n_outputs: usize,
) -> Vec<(String, Vec<usize>)> {
    let n_enc = obs_dim * cfg.encoder_pop;
    let mut v = vec![("actor.enc.mu".to_string(), vec![n_enc]), ("actor.enc.sigma".to_string(), vec![n_enc])];
    let mut inp = n_enc;
    for (i, &h) in hidden.iter().enumerate() {
        v.push((format!("actor.{i}.weight"), vec![h, inp]));
        v.push((format!("actor.{i}.bias"), vec![h]));
        inp = h;
    }
    let pops = n_outputs * cfg.decoder_pop;
    v.push(("actor.out.weight".into(), vec![pops, inp]));
    v.push(("actor.out.bias".into(), vec![pops]));
    v.push(("actor.dec.weight".into(), vec![n_outputs, cfg.decoder_pop]));
    v.push(("actor.dec.bias".into(), vec![n_outputs]));
    v
}

/// The actor's initial parameters in [`param_layout`] order, drawn from `rng`: evenly spaced
/// centers per observation value, constant widths, and PyTorch's default for `nn.Linear` and
/// `Conv1d` (weight and bias uniform in ±1/√fan_in, the fan-in being the weight's input width;
/// the decoder's is its population).
pub fn init_params(cfg: &PopSanConfig, layout: &[(String, Vec<usize>)], rng: &mut ChaCha8Rng) -> Vec<NamedParam> {
    let mut fan_in = 1;
    layout
        .iter()
        .map(|(name, shape)| {
            let n: usize = shape.iter().product();
            let values = match name.as_str() {
                "actor.enc.mu" => {
                    let pe = cfg.encoder_pop;
                    let step = if pe > 1 { 2.0 * cfg.mu_range / (pe - 1) as f64 } else { 0.0 };
                    (0..n).map(|j| (-cfg.mu_range + step * (j % pe) as f64) as f32).collect()
                }
                "actor.enc.sigma" => vec![cfg.sigma as f32; n],
                _ => {
                    if name.ends_with(".weight") {
                        fan_in = shape[1];
                    }
                    let bound = 1.0 / (fan_in as f64).sqrt();
                    (0..n).map(|_| rng.random_range(-bound..bound) as f32).collect()
                }
            };
            NamedParam { name: name.clone(), shape: shape.clone(), values }
        })
        .collect()
}

/// A plain-Rust copy of the actor: rollouts, evaluation and the export. The encoder runs in
/// `f64` through `s2act_ir::population` (as on the chip's host); the layers in `f32`, as the
/// burn module.
#[derive(Clone, Debug, PartialEq)]
pub struct PopSanNet {
    /// The settings (populations, steps, neuron constants).
    pub cfg: PopSanConfig,
    /// Observation length.
    pub obs_dim: usize,
    /// Receptive-field centers per encoder neuron (in the units the network is fed).
    pub mu: Vec<f64>,
    /// Receptive-field widths per encoder neuron.
    pub sigma: Vec<f64>,
    /// Hidden layers, then the output populations' layer.
    pub layers: Vec<DenseLayer>,
    /// Decoder weights `[n_outputs, decoder_pop]`, row-major.
    pub dec_w: Vec<f32>,
    /// Decoder biases.
    pub dec_b: Vec<f32>,
}

/// Spike counts of one inference, per layer (hidden layers, then the output populations).
pub type LayerCounts = Vec<Vec<u32>>;

impl PopSanNet {
    /// The actor from parameters in layout order (other networks' entries are skipped).
    pub fn from_params(params: &[NamedParam], cfg: &PopSanConfig, obs_dim: usize) -> PopSanNet {
        let get = |n: &str| params.iter().find(|p| p.name == n).map(|p| p.values.clone()).unwrap_or_default();
        let mut layers = Vec::new();
        for i in 0.. {
            let w = get(&format!("actor.{i}.weight"));
            if w.is_empty() {
                break;
            }
            layers.push(DenseLayer { weight: w, bias: get(&format!("actor.{i}.bias")) });
        }
        layers.push(DenseLayer { weight: get("actor.out.weight"), bias: get("actor.out.bias") });
        PopSanNet {
            cfg: cfg.clone(),
            obs_dim,
            mu: get("actor.enc.mu").iter().map(|&x| f64::from(x)).collect(),
            sigma: get("actor.enc.sigma").iter().map(|&x| f64::from(x)).collect(),
            layers,
            dec_w: get("actor.dec.weight"),
            dec_b: get("actor.dec.bias"),
        }
    }

    /// Decoder outputs (logits or means).
    pub fn n_out(&self) -> usize {
        self.dec_b.len()
    }

    /// The encoder's spike trains for one observation: `timesteps` rows of `obs_dim ·
    /// encoder_pop` spikes.
    pub fn encode(&self, x: &[f32]) -> Vec<Vec<bool>> {
        let pe = self.cfg.encoder_pop;
        let a: Vec<f64> =
            (0..self.mu.len()).map(|j| population::drive(f64::from(x[j / pe]), self.mu[j], self.sigma[j])).collect();
        let mut v = vec![0.0; a.len()];
        (0..self.cfg.timesteps)
            .map(|_| v.iter_mut().zip(&a).map(|(v, &a)| population::step(v, a, self.cfg.encoder_vth)).collect())
            .collect()
    }

    /// Runs the layers on encoder spike trains; returns the decoder outputs and every layer's
    /// spike counts.
    pub fn run_spikes(&self, trains: &[Vec<bool>]) -> (Vec<f32>, LayerCounts) {
        let c = &self.cfg;
        let mut cur: Vec<Vec<f32>> = self.layers.iter().map(|l| vec![0.0; l.n_out()]).collect();
        let mut volt = cur.clone();
        let mut spk: Vec<Vec<bool>> = self.layers.iter().map(|l| vec![false; l.n_out()]).collect();
        let mut counts: LayerCounts = self.layers.iter().map(|l| vec![0; l.n_out()]).collect();
        let (cd, vd, vth) = (c.current_decay as f32, c.voltage_decay as f32, c.vth as f32);
        for train in trains {
            let mut input: Vec<f32> = train.iter().map(|&s| f32::from(u8::from(s))).collect();
            let mut z = Vec::new();
            for (l, layer) in self.layers.iter().enumerate() {
                layer.forward(&input, &mut z);
                for i in 0..z.len() {
                    cur[l][i] = cur[l][i] * cd + z[i];
                    let keep = if spk[l][i] { 0.0 } else { 1.0 };
                    volt[l][i] = volt[l][i] * vd * keep + cur[l][i];
                    spk[l][i] = volt[l][i] > vth;
                    counts[l][i] += u32::from(spk[l][i]);
                }
                input.clear();
                input.extend(spk[l].iter().map(|&s| f32::from(u8::from(s))));
            }
        }
        let out = self.decode(counts.last().expect("an output layer"));
        (out, counts)
    }

    /// The decoder: per action, `Σ_k w_k · count_k / T + b`.
    pub fn decode(&self, counts: &[u32]) -> Vec<f32> {
        let (pd, t) = (self.cfg.decoder_pop, self.cfg.timesteps as f32);
        self.dec_b
            .iter()
            .enumerate()
            .map(|(a, &b)| {
                let w = &self.dec_w[a * pd..(a + 1) * pd];
                w.iter().zip(&counts[a * pd..(a + 1) * pd]).map(|(&w, &n)| w * (n as f32 / t)).sum::<f32>() + b
            })
            .collect()
    }

    /// The decoder outputs for one (normalized) observation.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        self.run_spikes(&self.encode(x)).0
    }

    /// The same network fed raw observations: the normalization folded into the receptive
    /// fields (`μ' = m + s μ`, `σ' = s σ` for the value's mean `m` and deviation `s`).
    pub fn fold_normalization(&self, norm: Option<&ObsNormalizer>) -> PopSanNet {
        let mut net = self.clone();
        if let Some(norm) = norm {
            let std = norm.std();
            let pe = self.cfg.encoder_pop;
            for j in 0..net.mu.len() {
                let d = j / pe;
                net.mu[j] = norm.rms.mean[d] + std[d] * self.mu[j];
                net.sigma[j] = std[d] * self.sigma[j];
            }
        }
        net
    }
}

/// Builds the burn module from parameters in layout order, giving ids from `ids + 1` on.
pub(crate) fn module(
    params: &mut std::slice::Iter<NamedParam>,
    n_hidden: usize,
    ids: &mut u64,
    device: &Device,
) -> PopSan {
    let next = |ids: &mut u64| {
        *ids += 1;
        ParamId::from(*ids)
    };
    let p = |it: &mut std::slice::Iter<NamedParam>| it.next().expect("a PopSAN parameter").clone();
    let t1 = |v: Vec<f32>| {
        let n = v.len();
        crate::model::trainable(Tensor::<1>::from_data(TensorData::new(v, [n]), device))
    };
    let mu = Param::initialized(next(ids), t1(p(params).values));
    let sigma = Param::initialized(next(ids), t1(p(params).values));
    let mut hidden = Vec::new();
    for _ in 0..n_hidden {
        let (w, b) = (p(params), p(params));
        hidden.push(crate::model::linear(ids, &w.values, &b.values, device));
    }
    let (w, b) = (p(params), p(params));
    let out = crate::model::linear(ids, &w.values, &b.values, device);
    let dw = p(params);
    let dec_w = Param::initialized(
        next(ids),
        crate::model::trainable(Tensor::<2>::from_data(TensorData::new(dw.values, [dw.shape[0], dw.shape[1]]), device)),
    );
    let dec_b = Param::initialized(next(ids), t1(p(params).values));
    PopSan { mu, sigma, hidden, out, dec_w, dec_b }
}

/// The module's parameter values in layout order (PyTorch layout for the weights).
pub(crate) fn values(m: &PopSan) -> Vec<Vec<f32>> {
    let v1 = |p: &Param<Tensor<1>>| p.val().into_data().try_into_vec::<f32>().expect("f32 parameters");
    let mut out = vec![v1(&m.mu), v1(&m.sigma)];
    for layer in m.hidden.iter().chain(std::iter::once(&m.out)) {
        out.extend(crate::model::linear_values(layer));
    }
    out.push(m.dec_w.val().into_data().try_into_vec::<f32>().expect("f32 parameters"));
    out.push(v1(&m.dec_b));
    out
}

mod nir;
#[cfg(test)]
mod tests;

pub use nir::{NirInfo, PopSanModel, export_nir};
