//! The recurrent network in plain Rust: the LIF/ALIF layer and its leaky readouts
//! (METHOD.md §6.2), one environment step at a time, used by the rollouts, by the truncation
//! bootstrap and by [`super::RsnnPolicy`]. The burn copy in [`super::learner`] computes the
//! same function for the update.

use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::config::RsnnConfig;
use crate::model::{NamedParam, orthogonal, standard_normal};

/// The neuron constants of a network, as the forward uses them (decays per network step).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct NeuronConsts {
    /// Membrane retention `α = exp(−1/τ_m)`.
    pub alpha: f32,
    /// Adaptation retention `ρ = exp(−1/τ_a)`.
    pub rho: f32,
    /// Readout retention `κ = exp(−1/τ_readout)`.
    pub kappa: f32,
    /// Threshold.
    pub v_th: f32,
    /// Steps a unit is silent after a spike.
    pub n_refractory: u32,
    /// Network steps per environment step.
    pub steps_per_action: u32,
    /// Pseudo-derivative dampening (training only; kept so the file describes the network).
    pub dampening: f32,
}

impl NeuronConsts {
    /// The constants of `c`.
    pub fn new(c: &RsnnConfig) -> NeuronConsts {
        NeuronConsts {
            alpha: (-1.0 / c.tau_m).exp() as f32,
            rho: (-1.0 / c.tau_a).exp() as f32,
            kappa: (-1.0 / c.tau_readout).exp() as f32,
            v_th: c.v_th as f32,
            n_refractory: c.n_refractory,
            steps_per_action: c.steps_per_action,
            dampening: c.dampening as f32,
        }
    }
}

/// The state one environment's network carries from one environment step to the next.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RsnnState {
    /// Membrane potentials.
    pub v: Vec<f32>,
    /// Threshold adaptation (`b`; it also runs in LIF units, whose `β` is 0).
    pub b: Vec<f32>,
    /// The last step's spikes (0 or 1).
    pub z: Vec<f32>,
    /// Refractory steps left.
    pub r: Vec<f32>,
    /// The readouts' leaky trace of the spikes.
    pub f: Vec<f32>,
}

impl RsnnState {
    /// The state at an episode's start: everything zero.
    pub fn zeros(n_rec: usize) -> RsnnState {
        let z = vec![0.0; n_rec];
        RsnnState { v: z.clone(), b: z.clone(), z: z.clone(), r: z.clone(), f: z }
    }

    /// Resets to [`RsnnState::zeros`] in place.
    pub fn reset(&mut self) {
        for x in [&mut self.v, &mut self.b, &mut self.z, &mut self.r, &mut self.f] {
            x.fill(0.0);
        }
    }

    /// Appends the five vectors (v, b, z, r, f) to `out` (a rollout's stored states).
    pub fn push_to(&self, out: &mut Vec<f32>) {
        for x in [&self.v, &self.b, &self.z, &self.r, &self.f] {
            out.extend_from_slice(x);
        }
    }
}

/// What one environment step of the network produced.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct StepOutput {
    /// The policy readout at the last network step (logits, or Gaussian means).
    pub out: Vec<f32>,
    /// The value readout at the last network step.
    pub value: f32,
    /// Spikes per unit over the step's network steps.
    pub spikes: Vec<u32>,
}

/// The network's weights in PyTorch layout (`[out, in]`, row-major) and its constants.
#[derive(Clone, Debug, PartialEq)]
pub struct RsnnNet {
    /// Observation length.
    pub obs_dim: usize,
    /// Recurrent units.
    pub n_rec: usize,
    /// Policy readout width.
    pub n_out: usize,
    /// `[n_rec, obs_dim]`.
    pub w_in: Vec<f32>,
    /// `[n_rec, n_rec]`, `w_rec[j · n_rec + i]` from unit `i` to unit `j`; the diagonal is 0.
    pub w_rec: Vec<f32>,
    /// `[n_out, n_rec]`.
    pub w_out: Vec<f32>,
    /// `[n_out]`.
    pub b_out: Vec<f32>,
    /// `[n_rec]` (the value readout's one row).
    pub w_value: Vec<f32>,
    /// The value readout's bias.
    pub b_value: f32,
    /// Threshold adaptation per unit (0 for LIF units).
    pub beta: Vec<f32>,
    /// The constants.
    pub consts: NeuronConsts,
    /// `w_rec` transposed: row `i` is unit `i`'s outgoing weights, so a spike adds one
    /// contiguous row (spikes are sparse; this is the forward's main saving).
    w_rec_out: Vec<f32>,
}

/// Threshold adaptation per unit: the last `round(alif_fraction · n_rec)` units are ALIF
/// (Bellec et al.'s `LSNN` puts the adaptive units after the regular ones).
pub fn beta_per_unit(c: &RsnnConfig) -> Vec<f32> {
    let n_alif = (c.alif_fraction * c.n_rec as f64).round() as usize;
    (0..c.n_rec).map(|j| if j + n_alif >= c.n_rec { c.beta as f32 } else { 0.0 }).collect()
}

/// The parameter names and shapes of a network, in checkpoint (and optimizer id) order.
pub fn param_layout(obs_dim: usize, n_rec: usize, n_out: usize, gaussian: bool) -> Vec<(String, Vec<usize>)> {
    let mut v = vec![
        ("rsnn.w_in".to_string(), vec![n_rec, obs_dim]),
        ("rsnn.w_rec".to_string(), vec![n_rec, n_rec]),
        ("rsnn.w_out".to_string(), vec![n_out, n_rec]),
        ("rsnn.b_out".to_string(), vec![n_out]),
        ("rsnn.w_value".to_string(), vec![1, n_rec]),
        ("rsnn.b_value".to_string(), vec![1]),
    ];
    if gaussian {
        v.push(("log_std".to_string(), vec![n_out]));
    }
    v
}

/// The initial parameters from `rng`, in [`param_layout`] order: Bellec et al.'s LSNN
/// initialization for the recurrent layer (`W_in ~ N(0, 1/obs_dim)`, `W_rec ~ N(0, 1/n_rec)`
/// with a zero diagonal: no self-connections), and CleanRL's for the readouts (orthogonal,
/// gain 0.01 for the policy so the first policy is near uniform, 1 for the value; zero
/// biases; `log_std` 0).
pub fn init_params(
    obs_dim: usize,
    n_rec: usize,
    n_out: usize,
    gaussian: bool,
    rng: &mut ChaCha8Rng,
) -> Vec<NamedParam> {
    let gauss = |n: usize, scale: f64, rng: &mut ChaCha8Rng| -> Vec<f32> {
        (0..n).map(|_| (standard_normal(rng) * scale) as f32).collect()
    };
    param_layout(obs_dim, n_rec, n_out, gaussian)
        .into_iter()
        .map(|(name, shape)| {
            let values = match name.as_str() {
                "rsnn.w_in" => gauss(n_rec * obs_dim, 1.0 / (obs_dim as f64).sqrt(), rng),
                "rsnn.w_rec" => {
                    let mut w = gauss(n_rec * n_rec, 1.0 / (n_rec as f64).sqrt(), rng);
                    (0..n_rec).for_each(|j| w[j * n_rec + j] = 0.0);
                    w
                }
                "rsnn.w_out" => orthogonal(n_out, n_rec, 0.01, rng).into_iter().map(|x| x as f32).collect(),
                "rsnn.w_value" => orthogonal(1, n_rec, 1.0, rng).into_iter().map(|x| x as f32).collect(),
                _ => vec![0.0; shape.iter().product()],
            };
            NamedParam { name, shape, values }
        })
        .collect()
}

impl RsnnNet {
    /// The network of `params` (in [`param_layout`] order) with per-unit `beta`.
    pub fn from_params(params: &[NamedParam], beta: Vec<f32>, consts: NeuronConsts) -> RsnnNet {
        let get = |name: &str| params.iter().find(|p| p.name == name).map(|p| p.values.clone()).unwrap_or_default();
        let w_in = get("rsnn.w_in");
        let n_rec = beta.len();
        let obs_dim = w_in.len() / n_rec.max(1);
        let b_value = get("rsnn.b_value").first().copied().unwrap_or(0.0);
        RsnnNet::new(
            obs_dim,
            w_in,
            get("rsnn.w_rec"),
            get("rsnn.w_out"),
            get("rsnn.b_out"),
            get("rsnn.w_value"),
            b_value,
            beta,
            consts,
        )
    }

    /// A network from its parts (shapes are the caller's to check: [`super::policy`] does
    /// for `actor.json`).
    #[allow(clippy::too_many_arguments)] // the file's fields, one to one
    pub fn new(
        obs_dim: usize,
        w_in: Vec<f32>,
        w_rec: Vec<f32>,
        w_out: Vec<f32>,
        b_out: Vec<f32>,
        w_value: Vec<f32>,
        b_value: f32,
        beta: Vec<f32>,
        consts: NeuronConsts,
    ) -> RsnnNet {
        let n_rec = beta.len();
        let mut w_rec_out = vec![0.0; n_rec * n_rec];
        for j in 0..n_rec {
            for i in 0..n_rec {
                w_rec_out[i * n_rec + j] = w_rec[j * n_rec + i];
            }
        }
        let n_out = b_out.len();
        RsnnNet { obs_dim, n_rec, n_out, w_in, w_rec, w_out, b_out, w_value, b_value, beta, consts, w_rec_out }
    }

    /// The parameters in [`param_layout`] order (`log_std` appended when given).
    pub fn to_params(&self, log_std: Option<&[f32]>) -> Vec<NamedParam> {
        let layout = param_layout(self.obs_dim, self.n_rec, self.n_out, log_std.is_some());
        let mut values = vec![
            self.w_in.clone(),
            self.w_rec.clone(),
            self.w_out.clone(),
            self.b_out.clone(),
            self.w_value.clone(),
            vec![self.b_value],
        ];
        values.extend(log_std.map(<[f32]>::to_vec));
        layout.into_iter().zip(values).map(|((name, shape), values)| NamedParam { name, shape, values }).collect()
    }

    /// Runs one environment step (`steps_per_action` network steps on the repeated `obs`)
    /// from `state`, which it advances; the outputs are the readouts at the last step.
    pub fn step(&self, state: &mut RsnnState, obs: &[f32], out: &mut StepOutput) {
        let (n, c) = (self.n_rec, &self.consts);
        // The input current is the same at every network step: the observation is repeated.
        let i_in: Vec<f32> = self.w_in.chunks_exact(self.obs_dim).map(|row| dot(row, obs)).collect();
        let mut rec = vec![0.0f32; n];
        out.spikes.clear();
        out.spikes.resize(n, 0);
        for _ in 0..c.steps_per_action {
            rec.fill(0.0);
            for (i, _) in state.z.iter().enumerate().filter(|(_, z)| **z > 0.0) {
                for (r, w) in rec.iter_mut().zip(&self.w_rec_out[i * n..(i + 1) * n]) {
                    *r += w;
                }
            }
            for j in 0..n {
                let z_prev = state.z[j];
                // METHOD.md §6.2: reset by subtraction, then the adaptation update with the
                // previous spike, then the threshold from the new adaptation.
                let v = c.alpha * state.v[j] + i_in[j] + rec[j] - c.v_th * z_prev;
                let b = c.rho * state.b[j] + z_prev;
                let threshold = c.v_th + self.beta[j] * b;
                let z = if state.r[j] > 0.5 {
                    state.r[j] -= 1.0;
                    0.0
                } else if (v - threshold) / c.v_th > 0.0 {
                    state.r[j] = c.n_refractory as f32;
                    1.0
                } else {
                    0.0
                };
                state.v[j] = v;
                state.b[j] = b;
                state.z[j] = z;
                state.f[j] = c.kappa * state.f[j] + (1.0 - c.kappa) * z;
                out.spikes[j] += z as u32;
            }
        }
        out.out.clear();
        out.out.extend(self.w_out.chunks_exact(n).zip(&self.b_out).map(|(row, b)| dot(row, &state.f) + b));
        out.value = dot(&self.w_value, &state.f) + self.b_value;
    }

    /// Synaptic operations per spike: the recurrent fan-out (no self-connection) and the
    /// policy and value readouts.
    pub fn fan_out(&self) -> usize {
        self.n_rec.saturating_sub(1) + self.n_out + 1
    }
}

fn dot(a: &[f32], b: &[f32]) -> f32 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
