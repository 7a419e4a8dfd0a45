//! The actor-critic: two separate MLPs (no shared trunk, METHOD.md §4) as burn modules, their
//! CleanRL initialization (orthogonal, gain √2 for hidden layers, 0.01 for the actor head, 1 for
//! the critic head, zero biases), drawn from the run's seeded generator, and a plain-Rust copy
//! of the networks ([`NetSnapshot`]) for fast rollouts and for the ONNX export.
//!
//! Parameters get fixed ids in construction order (1, 2, …), so an optimizer state saved in a
//! checkpoint finds its parameters again in a fresh process.

use burn::module::{Module, Param, ParamId};
use burn::nn::Linear;
use burn::tensor::{Device, Tensor, TensorData};
use rand::RngExt;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::activation::Activation;
use crate::chip_aware::ChipQuant;
use crate::config::PopSanConfig;
use crate::popsan::PopSan;

/// An MLP: hidden dense layers (each followed by the activation) and a linear head.
#[derive(Module, Debug)]
pub struct Mlp {
    /// Hidden layers, input first.
    pub hidden: Vec<Linear>,
    /// Output layer (no activation).
    pub head: Linear,
}

impl Mlp {
    /// `[batch, in] → [batch, out]`.
    pub fn forward(&self, x: Tensor<2>, act: &Activation) -> Tensor<2> {
        self.forward_chip(x, act, None, None)
    }

    /// [`Mlp::forward`] with each hidden activation rounded as the chip's spike counts carry
    /// it when `quant` is given (chip-aware training): to the nearest level, or at `phases`
    /// (per row, one phase per hidden unit of every layer, layer after layer). The value is
    /// exactly the rounded one (`q + (h − detach(h))`, with `h − detach(h)` exactly zero) and
    /// the gradient passes straight through the rounding.
    pub fn forward_chip(
        &self,
        x: Tensor<2>,
        act: &Activation,
        quant: Option<&ChipQuant>,
        phases: Option<&[f32]>,
    ) -> Tensor<2> {
        let mut h = x;
        let row_len: usize = self.hidden.iter().map(|l| l.weight.val().dims()[1]).sum();
        let mut offset = 0;
        for (l, layer) in self.hidden.iter().enumerate() {
            h = act.forward(layer.forward(h));
            if let Some(q) = quant {
                let (dims, device) = (h.dims(), h.device());
                let mut values =
                    h.clone().inner().into_data().try_into_vec::<f32>().expect("hidden activations are f32");
                match phases {
                    Some(p) => {
                        for (row, v) in values.chunks_exact_mut(dims[1]).enumerate() {
                            let start = row * row_len + offset;
                            q.hidden(l, v, Some(&p[start..start + dims[1]]));
                        }
                    }
                    None => q.hidden(l, &mut values, None),
                }
                offset += dims[1];
                let rounded = Tensor::<2>::from_data(TensorData::new(values, dims), &device);
                h = rounded + (h.clone() - h.detach());
            }
        }
        self.head.forward(h)
    }
}

/// The policy network: an MLP (S2Act and the ANN baseline) or PopSAN's spiking actor.
// One actor per learner: its size does not matter, and a boxed variant would need its own
// burn Module plumbing.
#[allow(clippy::large_enum_variant)]
#[derive(Module, Debug)]
pub enum Actor {
    /// Dense layers with a rate activation.
    Mlp(Mlp),
    /// The population-coded spiking actor ([`crate::popsan`]).
    PopSan(PopSan),
}

impl Actor {
    /// `[batch, obs_dim] → [batch, n_outputs]`; `quant` and `phases` as
    /// [`Mlp::forward_chip`] (an MLP only; PopSAN's settings come from `shape`).
    pub fn forward(
        &self,
        x: Tensor<2>,
        shape: &NetShape,
        act: &Activation,
        quant: Option<&ChipQuant>,
        phases: Option<&[f32]>,
    ) -> Tensor<2> {
        match (self, &shape.popsan) {
            (Actor::Mlp(m), _) => m.forward_chip(x, act, quant, phases),
            (Actor::PopSan(p), Some(cfg)) => p.forward(x, cfg),
            (Actor::PopSan(_), None) => unreachable!("a PopSAN actor is built from a shape with PopSAN settings"),
        }
    }
}

/// The actor (logits or Gaussian means), the critic (one value) and, for continuous actions,
/// the state-independent log standard deviation.
#[derive(Module, Debug)]
pub struct ActorCritic {
    /// The policy network.
    pub actor: Actor,
    /// The value network.
    pub critic: Mlp,
    /// `log σ` per action dimension (continuous actions only), initialized to 0.
    pub log_std: Option<Param<Tensor<1>>>,
}

/// The shapes of an actor-critic.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NetShape {
    /// Observation length.
    pub obs_dim: usize,
    /// Hidden layer widths (the paper: 64, 64).
    pub hidden: Vec<usize>,
    /// Actor outputs (logits, or means).
    pub n_outputs: usize,
    /// Whether there is a `log_std` parameter (Gaussian head).
    pub gaussian: bool,
    /// PopSAN's settings when the actor is PopSAN (`hidden` are then its LIF layers and the
    /// critic is a ReLU MLP of the same widths).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub popsan: Option<PopSanConfig>,
}

/// One named parameter tensor in PyTorch layout (`[out, in]` for weights).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct NamedParam {
    /// `actor.0.weight`, `critic.head.bias`, `log_std`, ...
    pub name: String,
    /// Shape.
    pub shape: Vec<usize>,
    /// Values, row-major.
    pub values: Vec<f32>,
}

/// Standard normal draws (Box-Muller on the seeded generator).
pub fn standard_normal(rng: &mut ChaCha8Rng) -> f64 {
    loop {
        let u1: f64 = rng.random();
        if u1 > 0.0 {
            let u2: f64 = rng.random();
            return (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos();
        }
    }
}

/// `torch.nn.init.orthogonal_` on an `[rows, cols]` matrix: the Q factor (with R's diagonal
/// made positive) of a Gaussian matrix, transposed when it is wide, times `gain`.
pub fn orthogonal(rows: usize, cols: usize, gain: f64, rng: &mut ChaCha8Rng) -> Vec<f64> {
    let (m, n) = if rows < cols { (cols, rows) } else { (rows, cols) };
    // Columns of an m x n Gaussian matrix (m >= n), orthonormalized by modified Gram-Schmidt
    // run twice, which is as accurate as Householder QR at these sizes; the result equals Q
    // with sign(diag R) folded in, i.e. what torch returns.
    let mut a: Vec<Vec<f64>> = vec![vec![0.0; m]; n];
    for i in 0..m {
        for col in a.iter_mut() {
            col[i] = standard_normal(rng);
        }
    }
    for j in 0..n {
        for _ in 0..2 {
            for k in 0..j {
                let (done, rest) = a.split_at_mut(j);
                let dot: f64 = done[k].iter().zip(&rest[0]).map(|(x, y)| x * y).sum();
                for (x, y) in rest[0].iter_mut().zip(&done[k]) {
                    *x -= dot * y;
                }
            }
        }
        let norm = a[j].iter().map(|x| x * x).sum::<f64>().sqrt();
        a[j].iter_mut().for_each(|x| *x /= norm);
    }
    let mut out = vec![0.0; rows * cols];
    for r in 0..rows {
        for c in 0..cols {
            // Tall: element (r, c) is column c's entry r; wide: the transpose.
            out[r * cols + c] = gain * if rows >= cols { a[c][r] } else { a[r][c] };
        }
    }
    out
}

/// Parameters require gradients only on an autodiff device (burn refuses it elsewhere).
pub(crate) fn trainable<const D: usize>(t: Tensor<D>) -> Tensor<D> {
    if t.is_autodiff() { t.require_grad() } else { t }
}

fn param_1d(id: u64, values: Vec<f32>, device: &Device) -> Param<Tensor<1>> {
    let n = values.len();
    Param::initialized(ParamId::from(id), trainable(Tensor::<1>::from_data(TensorData::new(values, [n]), device)))
}

/// A burn `Linear` from a PyTorch-layout `[out, in]` weight (burn stores `[in, out]`).
pub(crate) fn linear(ids: &mut u64, weight: &[f32], bias: &[f32], device: &Device) -> Linear {
    let out = bias.len();
    let inp = weight.len() / out;
    let mut w = vec![0.0f32; weight.len()];
    for o in 0..out {
        for i in 0..inp {
            w[i * out + o] = weight[o * inp + i];
        }
    }
    *ids += 2;
    let weight = Param::initialized(
        ParamId::from(*ids - 1),
        trainable(Tensor::<2>::from_data(TensorData::new(w, [inp, out]), device)),
    );
    Linear { weight, bias: Some(param_1d(*ids, bias.to_vec(), device)) }
}

/// A burn `Linear`'s weight in PyTorch layout `[out, in]` and its bias.
pub(crate) fn linear_values(layer: &Linear) -> [Vec<f32>; 2] {
    let w = layer.weight.val();
    let [inp, out] = w.dims();
    let w = w.into_data().try_into_vec::<f32>().expect("f32 weights");
    let mut t = vec![0.0f32; w.len()];
    for i in 0..inp {
        for o in 0..out {
            t[o * inp + i] = w[i * out + o];
        }
    }
    let b = layer.bias.as_ref().expect("layers have biases").val();
    [t, b.into_data().try_into_vec::<f32>().expect("f32 biases")]
}

impl NetShape {
    /// The parameter names and shapes in construction (and id) order.
    pub fn param_layout(&self) -> Vec<(String, Vec<usize>)> {
        let mut v = Vec::new();
        let nets: &[(&str, usize)] = match &self.popsan {
            Some(cfg) => {
                v.extend(crate::popsan::param_layout(cfg, self.obs_dim, &self.hidden, self.n_outputs));
                &[("critic", 1)]
            }
            None => &[("actor", self.n_outputs), ("critic", 1)],
        };
        for &(net, out) in nets {
            let mut inp = self.obs_dim;
            for (i, &h) in self.hidden.iter().enumerate() {
                v.push((format!("{net}.{i}.weight"), vec![h, inp]));
                v.push((format!("{net}.{i}.bias"), vec![h]));
                inp = h;
            }
            v.push((format!("{net}.head.weight"), vec![out, inp]));
            v.push((format!("{net}.head.bias"), vec![out]));
        }
        if self.gaussian {
            v.push(("log_std".into(), vec![self.n_outputs]));
        }
        v
    }

    /// CleanRL's initialization from `rng`: orthogonal weights (gain √2 hidden, 0.01 actor
    /// head, 1 critic head), zero biases, zero `log_std`; in [`NetShape::param_layout`] order.
    /// A PopSAN actor gets its authors' initialization ([`crate::popsan::init_params`]) and
    /// `log_std` −0.5, as in their PPO.
    pub fn init_params(&self, rng: &mut ChaCha8Rng) -> Vec<NamedParam> {
        let layout = self.param_layout();
        let mut init = Vec::new();
        let mut rest = layout.as_slice();
        if let Some(cfg) = &self.popsan {
            let n = layout.iter().take_while(|(name, _)| name.starts_with("actor.")).count();
            init = crate::popsan::init_params(cfg, &layout[..n], rng);
            rest = &layout[n..];
        }
        let log_std = if self.popsan.is_some() { -0.5 } else { 0.0 };
        init.extend(rest.iter().cloned().map(|(name, shape)| {
            let values = if name.ends_with(".weight") {
                let gain = if !name.contains(".head.") {
                    std::f64::consts::SQRT_2
                } else if name.starts_with("actor") {
                    0.01
                } else {
                    1.0
                };
                orthogonal(shape[0], shape[1], gain, rng).into_iter().map(|x| x as f32).collect()
            } else if name == "log_std" {
                vec![log_std; shape.iter().product()]
            } else {
                vec![0.0; shape.iter().product()]
            };
            NamedParam { name, shape, values }
        }));
        init
    }
}

impl ActorCritic {
    /// Builds the module on `device` from parameters in [`NetShape::param_layout`] order.
    pub fn from_params(shape: &NetShape, params: &[NamedParam], device: &Device) -> ActorCritic {
        let mut ids = 0u64;
        let mut it = params.iter();
        let mlp = |it: &mut std::slice::Iter<NamedParam>, ids: &mut u64| {
            let mut hidden = Vec::new();
            for _ in &shape.hidden {
                let (w, b) = (it.next().expect("weight"), it.next().expect("bias"));
                hidden.push(linear(ids, &w.values, &b.values, device));
            }
            let (w, b) = (it.next().expect("weight"), it.next().expect("bias"));
            Mlp { hidden, head: linear(ids, &w.values, &b.values, device) }
        };
        let actor = match &shape.popsan {
            Some(_) => Actor::PopSan(crate::popsan::module(&mut it, shape.hidden.len(), &mut ids, device)),
            None => Actor::Mlp(mlp(&mut it, &mut ids)),
        };
        let critic = mlp(&mut it, &mut ids);
        let log_std = shape.gaussian.then(|| param_1d(ids + 1, it.next().expect("log_std").values.clone(), device));
        ActorCritic { actor, critic, log_std }
    }

    /// The ids and ranks of every parameter, in construction order.
    pub fn param_ids(shape: &NetShape) -> Vec<(ParamId, usize)> {
        shape.param_layout().iter().enumerate().map(|(i, (_, s))| (ParamId::from(i as u64 + 1), s.len())).collect()
    }

    /// The parameters in [`NetShape::param_layout`] order, PyTorch layout.
    pub fn to_params(&self, shape: &NetShape) -> Vec<NamedParam> {
        let mut values: Vec<Vec<f32>> = Vec::new();
        let mlp_values = |net: &Mlp, values: &mut Vec<Vec<f32>>| {
            for layer in net.hidden.iter().chain(std::iter::once(&net.head)) {
                values.extend(linear_values(layer));
            }
        };
        match &self.actor {
            Actor::Mlp(m) => mlp_values(m, &mut values),
            Actor::PopSan(p) => values.extend(crate::popsan::values(p)),
        }
        mlp_values(&self.critic, &mut values);
        if let Some(ls) = &self.log_std {
            values.push(ls.val().into_data().try_into_vec::<f32>().expect("f32 log_std"));
        }
        shape
            .param_layout()
            .into_iter()
            .zip(values)
            .map(|((name, shape), values)| NamedParam { name, shape, values })
            .collect()
    }
}

/// The trainer's own forward of the actor: the burn module on the `flex` CPU device, one
/// output row per observation row (used to check exported models against).
pub fn actor_forward(shape: &NetShape, params: &[NamedParam], act: Activation, rows: &[Vec<f32>]) -> Vec<Vec<f32>> {
    let device = Device::flex();
    let model = ActorCritic::from_params(shape, params, &device);
    let x = Tensor::<2>::from_data(TensorData::new(rows.concat(), [rows.len(), shape.obs_dim]), &device);
    let out = model.actor.forward(x, shape, &act, None, None).into_data().try_into_vec::<f32>().expect("f32 outputs");
    out.chunks(shape.n_outputs.max(1)).map(<[f32]>::to_vec).collect()
}

/// One dense layer in PyTorch layout.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    /// `[out, in]`, row-major.
    pub weight: Vec<f32>,
    /// `[out]`.
    pub bias: Vec<f32>,
}

impl DenseLayer {
    /// Output width.
    pub fn n_out(&self) -> usize {
        self.bias.len()
    }

    /// Input width.
    pub fn n_in(&self) -> usize {
        self.weight.len() / self.bias.len().max(1)
    }

    /// `out = W x + b`.
    pub(crate) fn forward(&self, x: &[f32], out: &mut Vec<f32>) {
        let n_in = self.n_in();
        out.clear();
        out.extend(self.bias.iter().zip(self.weight.chunks_exact(n_in)).map(|(b, row)| {
            let dot: f32 = row.iter().zip(x).map(|(w, v)| w * v).sum();
            dot + b
        }));
    }
}

/// A plain-Rust copy of one MLP, for rollouts (no autodiff bookkeeping per environment step)
/// and for the export. It computes the same function as the burn module up to float rounding.
#[derive(Clone, Debug, PartialEq)]
pub struct NetSnapshot {
    /// Hidden layers then the head.
    pub layers: Vec<DenseLayer>,
    /// Hidden-layer activation.
    pub activation: Activation,
    /// The chip's rounding of hidden activations (chip-aware rollouts); `None` for the float
    /// network.
    pub quant: Option<ChipQuant>,
}

impl NetSnapshot {
    /// The actor (`net = "actor"`) or critic from parameters in layout order.
    pub fn from_params(params: &[NamedParam], net: &str, activation: Activation) -> NetSnapshot {
        let mine: Vec<&NamedParam> = params.iter().filter(|p| p.name.starts_with(&format!("{net}."))).collect();
        let layers = mine
            .chunks_exact(2)
            .map(|wb| DenseLayer { weight: wb[0].values.clone(), bias: wb[1].values.clone() })
            .collect();
        NetSnapshot { layers, activation, quant: None }
    }

    /// Output width.
    pub fn n_out(&self) -> usize {
        self.layers.last().map_or(0, DenseLayer::n_out)
    }

    /// Evaluates one observation into `out` (`scratch` avoids allocations).
    pub fn forward_into(&self, x: &[f32], out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
        self.forward_at(x, None, out, scratch);
    }

    /// Runs the float hidden layers on `x` (no chip rounding) and calls `f(layer, z, a)` with
    /// each hidden layer's affine output `z` and its activation `a`, input first.
    pub fn for_each_hidden(&self, x: &[f32], mut f: impl FnMut(usize, &[f32], &[f32])) {
        let (mut h, mut z) = (x.to_vec(), Vec::new());
        for (l, layer) in self.layers[..self.layers.len().saturating_sub(1)].iter().enumerate() {
            layer.forward(&h, &mut z);
            h.clear();
            h.extend(z.iter().map(|&v| self.activation.eval(v)));
            f(l, &z, &h);
        }
    }

    /// The number of hidden units, all layers together (the phases one dithered forward
    /// takes).
    pub fn hidden_units(&self) -> usize {
        self.layers[..self.layers.len().saturating_sub(1)].iter().map(DenseLayer::n_out).sum()
    }

    /// [`NetSnapshot::forward_into`], with the chip rounding (if any) at `phases`: one per
    /// hidden unit, layer after layer ([`NetSnapshot::hidden_units`] of them).
    pub fn forward_at(&self, x: &[f32], phases: Option<&[f32]>, out: &mut Vec<f32>, scratch: &mut Vec<f32>) {
        scratch.clear();
        scratch.extend_from_slice(x);
        let last = self.layers.len() - 1;
        let mut offset = 0;
        for (i, layer) in self.layers.iter().enumerate() {
            layer.forward(scratch, out);
            if i < last {
                out.iter_mut().for_each(|v| *v = self.activation.eval(*v));
                if let Some(q) = &self.quant {
                    let width = out.len();
                    q.hidden(i, out, phases.map(|p| &p[offset..offset + width]));
                }
                offset += out.len();
                std::mem::swap(scratch, out);
            }
        }
    }

    /// Evaluates one observation.
    pub fn forward(&self, x: &[f32]) -> Vec<f32> {
        let (mut out, mut scratch) = (Vec::new(), Vec::new());
        self.forward_into(x, &mut out, &mut scratch);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn orthogonal_rows_or_columns_are_orthonormal() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        for (rows, cols) in [(64, 6), (5, 64), (64, 64)] {
            let w = orthogonal(rows, cols, 1.0, &mut rng);
            // The smaller dimension's vectors are orthonormal.
            let (n, len) = (rows.min(cols), rows.max(cols));
            let get = |v: usize, k: usize| if rows >= cols { w[k * cols + v] } else { w[v * cols + k] };
            for a in 0..n {
                for b in 0..n {
                    let dot: f64 = (0..len).map(|k| get(a, k) * get(b, k)).sum();
                    let want = if a == b { 1.0 } else { 0.0 };
                    assert!((dot - want).abs() < 1e-12, "{rows}x{cols}: <{a},{b}> = {dot}");
                }
            }
        }
    }
}
