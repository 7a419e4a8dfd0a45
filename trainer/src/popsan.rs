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

use std::collections::BTreeMap;

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use s2act_hdf5::nir::{Graph as NirGraph, Meta, Node};
use s2act_hdf5::{Array, Data};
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

/// What the exported graph records about the run (mirrors `export::ExportInfo`).
#[derive(Clone, Debug)]
pub struct NirInfo<'a> {
    /// Scenario name.
    pub env: &'a str,
    /// The action head (`s2act_ir::program::Head`'s text form).
    pub head: String,
    /// The training configuration, as JSON.
    pub train_config_json: String,
    /// The Gaussian head's log standard deviations.
    pub log_std: Option<&'a [f32]>,
    /// Raw-unit observation bounds the host clamps to (the normalized clip), if any.
    pub obs_clip: Option<(Vec<f64>, Vec<f64>)>,
}

fn json_floats(v: impl Iterator<Item = f64>) -> String {
    let items: Vec<String> = v.map(|x| serde_json::Number::from_f64(x).map_or("0".into(), |n| n.to_string())).collect();
    format!("[{}]", items.join(","))
}

/// The actor as a NIR graph: `input` (the encoder's spikes, `obs_dim · encoder_pop` of them)
/// `→ fc1 → lif1 → … → fc_out → lif_out → dec → output`, every neuron a `CubaLIF` whose exact
/// discretization at [`NIR_DT`] is PopSAN's update (`τ_syn = dt / ln 2` for the current's ½,
/// `τ_mem = dt / ln (4/3)` for the voltage's ¾, `w_in = 1/(1 − ½)` and `r = 1/(1 − ¾)` so
/// that a step's input adds exactly `W s + b` to the current and the current exactly to the
/// voltage). `dec` is the grouped decoder as a block-diagonal `Affine` on the output spikes;
/// the metadata marks it to run on the host (`s2act.decoder = host`, over spike rates) and
/// describes the encoder (`s2act.encoder`, JSON, in raw observation units) and the window
/// (`s2act.timesteps`). `net` must be [`PopSanNet::fold_normalization`]'s raw-unit network.
pub fn export_nir(net: &PopSanNet, info: &NirInfo) -> NirGraph {
    let c = &net.cfg;
    let mut g = NirGraph::default();
    let n_enc = net.mu.len();
    g.nodes.insert("input".into(), Node::new("Input", [("shape", Array::i64(vec![n_enc as i64]))]));
    let mut prev = "input".to_string();
    let tau_syn = NIR_DT / (1.0 / c.current_decay).ln();
    let tau_mem = NIR_DT / (1.0 / c.voltage_decay).ln();
    let n_layers = net.layers.len();
    for (k, layer) in net.layers.iter().enumerate() {
        let (rows, cols) = (layer.n_out(), layer.n_in());
        let name = if k + 1 == n_layers { "out".to_string() } else { format!("{}", k + 1) };
        let fc = format!("fc_{name}");
        g.nodes.insert(
            fc.clone(),
            Node::new(
                "Affine",
                [
                    ("weight", Array::f32_shaped(vec![rows, cols], layer.weight.clone())),
                    ("bias", Array::f32(layer.bias.clone())),
                ],
            ),
        );
        g.edges.push((prev, fc.clone()));
        let full = |x: f64| Array::f64(vec![x; rows]);
        let lif = format!("lif_{name}");
        g.nodes.insert(
            lif.clone(),
            Node::new(
                "CubaLIF",
                [
                    ("tau_syn", full(tau_syn)),
                    ("tau_mem", full(tau_mem)),
                    ("r", full(1.0 / (1.0 - c.voltage_decay))),
                    ("w_in", full(1.0 / (1.0 - c.current_decay))),
                    ("v_leak", full(0.0)),
                    ("v_threshold", full(c.vth)),
                    ("v_reset", full(0.0)),
                ],
            ),
        );
        g.edges.push((fc, lif.clone()));
        prev = lif;
    }
    let (n_act, pd) = (net.n_out(), c.decoder_pop);
    let mut dec = vec![0.0f32; n_act * n_act * pd];
    for a in 0..n_act {
        for k in 0..pd {
            dec[a * n_act * pd + a * pd + k] = net.dec_w[a * pd + k];
        }
    }
    g.nodes.insert(
        "dec".into(),
        Node::new(
            "Affine",
            [("weight", Array::f32_shaped(vec![n_act, n_act * pd], dec)), ("bias", Array::f32(net.dec_b.clone()))],
        ),
    );
    g.edges.push((prev, "dec".into()));
    g.nodes.insert("output".into(), Node::new("Output", [("shape", Array::i64(vec![n_act as i64]))]));
    g.edges.push(("dec".into(), "output".into()));

    let text = |s: &str| Meta::Text(s.to_string());
    let md: &mut BTreeMap<String, Meta> = &mut g.metadata;
    md.insert("s2act.producer".into(), text(concat!("s2act-trainer ", env!("CARGO_PKG_VERSION"))));
    md.insert("s2act.method".into(), text("popsan"));
    md.insert("s2act.env".into(), text(info.env));
    md.insert("s2act.head".into(), text(&info.head));
    md.insert("s2act.train_config".into(), text(&info.train_config_json));
    md.insert(
        "s2act.timesteps".into(),
        Meta::Array(Array { shape: vec![], data: Data::I64(vec![i64::from(c.timesteps)]) }),
    );
    md.insert("s2act.dt".into(), Meta::Array(Array { shape: vec![], data: Data::F64(vec![NIR_DT]) }));
    md.insert("s2act.decoder".into(), text("host"));
    md.insert("s2act.bias_timing".into(), text("synaptic"));
    md.insert("s2act.synapses".into(), text("sign-split"));
    md.insert(
        "s2act.encoder".into(),
        text(&format!(
            "{{\"kind\":\"population\",\"obs_dim\":{},\"pop\":{},\"vth\":{},\"mu\":{},\"sigma\":{}}}",
            net.obs_dim,
            c.encoder_pop,
            c.encoder_vth,
            json_floats(net.mu.iter().copied()),
            json_floats(net.sigma.iter().copied())
        )),
    );
    if let Some(ls) = info.log_std {
        md.insert("s2act.log_std".into(), text(&json_floats(ls.iter().map(|&v| f64::from(v)))));
    }
    if let Some((lo, hi)) = &info.obs_clip {
        md.insert("s2act.obs_clip_low".into(), text(&json_floats(lo.iter().copied())));
        md.insert("s2act.obs_clip_high".into(), text(&json_floats(hi.iter().copied())));
    }
    md.insert(
        "s2act.graph".into(),
        text(
            "PopSAN actor: the input is the host encoder's spikes (s2act.encoder), every layer a CubaLIF whose \
             exact discretization at s2act.dt is PopSAN's update; dec runs on the host over the output spike rates \
             of s2act.timesteps steps",
        ),
    );
    g
}

/// A PopSAN actor read back from its NIR file ([`PopSanModel::from_nir`]), with what the file
/// records about it.
#[derive(Clone, Debug)]
pub struct PopSanModel {
    /// The network, fed raw observations.
    pub net: PopSanNet,
    /// The scenario it was trained on (`s2act.env`).
    pub env: Option<String>,
    /// The action head (`s2act.head`, text form).
    pub head: Option<String>,
    /// Raw-unit bounds the host clamps observations to.
    pub obs_clip: Option<(Vec<f32>, Vec<f32>)>,
    /// The Gaussian head's log standard deviations.
    pub log_std: Option<Vec<f32>>,
}

fn meta_text<'a>(g: &'a NirGraph, key: &str) -> Option<&'a str> {
    match g.metadata.get(key) {
        Some(Meta::Text(t)) => Some(t),
        _ => None,
    }
}

fn meta_floats(g: &NirGraph, key: &str) -> Result<Option<Vec<f32>>, String> {
    meta_text(g, key)
        .map(|t| serde_json::from_str(t).map_err(|e| format!("metadata {key} is not a list of numbers: {e}")))
        .transpose()
}

/// The encoder description in `s2act.encoder`.
#[derive(serde::Deserialize)]
struct EncoderMeta {
    kind: String,
    obs_dim: usize,
    pop: usize,
    vth: f64,
    mu: Vec<f64>,
    sigma: Vec<f64>,
}

impl PopSanModel {
    /// Reads a graph written by [`export_nir`]: the chain `input → (Affine → CubaLIF)+ →
    /// Affine → output` with PopSAN's decays, and the encoder, window and decoder in the
    /// metadata. Anything else is refused with the node or key that differs.
    pub fn from_nir(g: &NirGraph) -> Result<PopSanModel, String> {
        if meta_text(g, "s2act.method") != Some("popsan") {
            return Err("not a PopSAN actor (its metadata has no s2act.method = popsan); compile other NIR graphs \
                        with s2act-compile and evaluate the program"
                .into());
        }
        let enc: EncoderMeta =
            serde_json::from_str(meta_text(g, "s2act.encoder").ok_or("metadata s2act.encoder is missing")?)
                .map_err(|e| format!("metadata s2act.encoder: {e}"))?;
        if enc.kind != "population" || enc.mu.len() != enc.obs_dim * enc.pop || enc.sigma.len() != enc.mu.len() {
            return Err(format!(
                "metadata s2act.encoder: a population encoder of {} values × {} neurons needs as many centers and widths",
                enc.obs_dim, enc.pop
            ));
        }
        let timesteps = match g.metadata.get("s2act.timesteps") {
            Some(Meta::Array(a)) => match a.to_f64()[..] {
                [t] if t >= 1.0 && t.fract() == 0.0 => t as u32,
                _ => return Err("metadata s2act.timesteps is not a whole number of steps".into()),
            },
            _ => return Err("metadata s2act.timesteps is missing".into()),
        };
        let dt = match g.metadata.get("s2act.dt") {
            Some(Meta::Array(a)) => a.to_f64().first().copied().unwrap_or(NIR_DT),
            _ => NIR_DT,
        };
        // Walk the chain from the input along the edges.
        let next = |from: &str| -> Result<String, String> {
            let outs: Vec<&String> = g.edges.iter().filter(|(a, _)| a == from).map(|(_, b)| b).collect();
            match outs[..] {
                [one] => Ok(one.clone()),
                _ => Err(format!("node `{from}` feeds {} nodes, a PopSAN actor is a chain", outs.len())),
            }
        };
        let node =
            |name: &str| g.nodes.get(name).ok_or_else(|| format!("an edge names node `{name}`, which is missing"));
        let f32s = |name: &str, key: &str| -> Result<Vec<f32>, String> {
            let a = node(name)?.param(key).ok_or_else(|| format!("node `{name}` has no `{key}`"))?;
            Ok(a.to_f64().iter().map(|&x| x as f32).collect())
        };
        let mut cur = next("input")?;
        let mut layers = Vec::new();
        let mut decays: Option<(f64, f64, f64)> = None;
        let dec_name = loop {
            let fc = cur.clone();
            if node(&fc)?.kind != "Affine" {
                return Err(format!("node `{fc}` is a {}, expected an Affine", node(&fc)?.kind));
            }
            let after = next(&fc)?;
            if after == "output" {
                break fc;
            }
            let lif = node(&after)?;
            if lif.kind != "CubaLIF" {
                return Err(format!("node `{after}` is a {}, expected a CubaLIF", lif.kind));
            }
            let scalar = |key: &str| -> Result<f64, String> {
                let v = lif.param(key).ok_or_else(|| format!("node `{after}` has no `{key}`"))?.to_f64();
                match v.first() {
                    Some(&x) if v.iter().all(|&y| y == x) => Ok(x),
                    _ => Err(format!("node `{after}`: `{key}` differs between neurons, PopSAN's layers share it")),
                }
            };
            // exp(−dt/τ) of the written τ returns the retention up to float rounding (½ comes
            // back as 0.49999999999999994): snapped to 12 digits, as written.
            let snap = |x: f64| (x * 1e12).round() / 1e12;
            let cd = snap((-dt / scalar("tau_syn")?).exp());
            let vd = snap((-dt / scalar("tau_mem")?).exp());
            let vth = scalar("v_threshold")?;
            let unit_gain =
                (scalar("w_in")? * (1.0 - cd) - 1.0).abs() < 1e-9 && (scalar("r")? * (1.0 - vd) - 1.0).abs() < 1e-9;
            if !unit_gain || scalar("v_leak")? != 0.0 || scalar("v_reset")? != 0.0 {
                return Err(format!("node `{after}` is not a PopSAN neuron (unit input gains, no leak, reset to 0)"));
            }
            if let Some((c0, v0, t0)) = decays
                && ((c0 - cd).abs() > 1e-9 || (v0 - vd).abs() > 1e-9 || t0 != vth)
            {
                return Err(format!("node `{after}`: its decays or threshold differ from the first layer's"));
            }
            decays = Some((cd, vd, vth));
            layers.push(DenseLayer { weight: f32s(&fc, "weight")?, bias: f32s(&fc, "bias")? });
            cur = next(&after)?;
        };
        let (current_decay, voltage_decay, vth) = decays.ok_or("the actor has no CubaLIF layer")?;
        let dec = f32s(&dec_name, "weight")?;
        let dec_b = f32s(&dec_name, "bias")?;
        let n_act = dec_b.len();
        let pops = layers.last().map_or(0, DenseLayer::n_out);
        if n_act == 0 || pops % n_act != 0 || dec.len() != n_act * pops {
            return Err(format!(
                "node `{dec_name}`: a grouped decoder of {n_act} outputs over {pops} neurons is expected"
            ));
        }
        let pd = pops / n_act;
        let mut dec_w = vec![0.0f32; n_act * pd];
        for a in 0..n_act {
            for j in 0..pops {
                let w = dec[a * pops + j];
                if j / pd == a {
                    dec_w[a * pd + j % pd] = w;
                } else if w != 0.0 {
                    return Err(format!(
                        "node `{dec_name}`: output {a} reads neuron {j} of another action's population"
                    ));
                }
            }
        }
        let cfg = PopSanConfig {
            encoder_pop: enc.pop,
            decoder_pop: pd,
            timesteps,
            encoder_vth: enc.vth,
            vth,
            current_decay,
            voltage_decay,
            ..PopSanConfig::default()
        };
        let clip = match (meta_floats(g, "s2act.obs_clip_low")?, meta_floats(g, "s2act.obs_clip_high")?) {
            (Some(lo), Some(hi)) => Some((lo, hi)),
            _ => None,
        };
        Ok(PopSanModel {
            net: PopSanNet { cfg, obs_dim: enc.obs_dim, mu: enc.mu, sigma: enc.sigma, layers, dec_w, dec_b },
            env: meta_text(g, "s2act.env").map(String::from),
            head: meta_text(g, "s2act.head").map(String::from),
            obs_clip: clip,
            log_std: meta_floats(g, "s2act.log_std")?,
        })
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

#[cfg(test)]
mod tests {
    use rand::SeedableRng;

    use super::*;

    fn net(seed: u64) -> (PopSanConfig, Vec<NamedParam>) {
        let cfg = PopSanConfig::default();
        let layout = param_layout(&cfg, 3, &[8, 6], 2);
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut params = init_params(&cfg, &layout, &mut rng);
        // Larger weights than the default init, so that every layer spikes.
        for p in &mut params {
            if p.name.ends_with(".weight") || p.name.ends_with(".bias") {
                p.values.iter_mut().for_each(|v| *v *= 4.0);
            }
        }
        (cfg, params)
    }

    #[test]
    fn the_burn_module_and_the_plain_copy_compute_the_same_outputs() {
        let (cfg, params) = net(3);
        let device = Device::flex();
        let mut ids = 0;
        let m = module(&mut params.iter(), 2, &mut ids, &device);
        let rows = [[0.3f32, -1.2, 2.0], [0.0, 0.5, -0.7], [-2.5, 2.9, 1.1]];
        let x = Tensor::<2>::from_data(TensorData::new(rows.concat(), [3, 3]), &device);
        let got = m.forward(x, &cfg).into_data().try_into_vec::<f32>().unwrap();
        let plain = PopSanNet::from_params(&params, &cfg, 3);
        let mut spiking = 0;
        for (r, row) in rows.iter().enumerate() {
            let (want, counts) = plain.run_spikes(&plain.encode(row));
            spiking += counts.iter().flatten().filter(|&&n| n > 0).count();
            for (a, w) in want.iter().enumerate() {
                assert!((got[r * 2 + a] - w).abs() < 1e-5, "row {r} output {a}: {} vs {w}", got[r * 2 + a]);
            }
        }
        assert!(spiking > 10, "the test network should spike ({spiking} spiking neurons)");
    }

    #[test]
    fn gradients_reach_every_parameter() {
        let (cfg, params) = net(5);
        let device = Device::flex().autodiff();
        let mut ids = 0;
        let m = module(&mut params.iter(), 2, &mut ids, &device);
        let x = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -1.2, 2.0, 0.1, 0.2, 0.3], [2, 3]), &device);
        let loss = m.forward(x, &cfg).sum();
        let grads = loss.backward();
        let g1 = |p: &Param<Tensor<1>>| p.val().grad(&grads).map(|g| g.into_data().to_vec::<f32>().unwrap());
        for (name, g) in [("mu", g1(&m.mu)), ("sigma", g1(&m.sigma)), ("dec_b", g1(&m.dec_b))] {
            let g = g.unwrap_or_else(|| panic!("{name} has no gradient"));
            assert!(g.iter().any(|&v| v != 0.0), "{name}'s gradient is zero");
        }
        let w =
            m.hidden[0].weight.val().grad(&grads).expect("first layer gradient").into_data().to_vec::<f32>().unwrap();
        assert!(w.iter().any(|&v| v != 0.0), "the first layer's gradient is zero");
    }

    #[test]
    fn the_nir_file_reads_back_as_the_same_network() {
        let (cfg, params) = net(11);
        let plain = PopSanNet::from_params(&params, &cfg, 3);
        let info = NirInfo {
            env: "ctf-1v1",
            head: "categorical:2".into(),
            train_config_json: "{}".into(),
            log_std: None,
            obs_clip: Some((vec![-1.0; 3], vec![1.0; 3])),
        };
        let bytes = s2act_hdf5::nir::write(&export_nir(&plain, &info)).unwrap();
        let file = s2act_hdf5::nir::read(bytes).unwrap();
        let back = PopSanModel::from_nir(&file.graph).unwrap();
        assert_eq!(back.net.layers, plain.layers);
        assert_eq!((back.net.dec_w.clone(), back.net.dec_b.clone()), (plain.dec_w.clone(), plain.dec_b.clone()));
        assert_eq!((back.net.mu.clone(), back.net.sigma.clone()), (plain.mu.clone(), plain.sigma.clone()));
        assert!((back.net.cfg.current_decay - 0.5).abs() < 1e-12 && (back.net.cfg.voltage_decay - 0.75).abs() < 1e-12);
        let x = [0.4f32, -0.9, 1.7];
        assert_eq!(back.net.forward(&x), plain.forward(&x));
        assert_eq!(back.head.as_deref(), Some("categorical:2"));
        let mut g = export_nir(&plain, &info);
        g.metadata.remove("s2act.method");
        assert!(PopSanModel::from_nir(&g).unwrap_err().contains("not a PopSAN actor"));
    }

    #[test]
    fn folding_the_normalization_gives_the_same_spikes_on_raw_observations() {
        let (cfg, params) = net(7);
        let plain = PopSanNet::from_params(&params, &cfg, 3);
        let mut norm = ObsNormalizer::new(3, 3.0);
        let mut scratch = [0.0f32; 3];
        for row in [[1.0f32, 10.0, -4.0], [3.0, 12.0, -2.0], [2.0, 7.0, -3.5]] {
            norm.update_and_normalize(&row, &mut scratch);
        }
        let folded = plain.fold_normalization(Some(&norm));
        let raw = [2.2f32, 9.0, -3.0];
        norm.normalize(&raw, &mut scratch);
        assert_eq!(plain.encode(&scratch), folded.encode(&raw));
    }
}
