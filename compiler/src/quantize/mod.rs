//! `quantize`: rate-to-spike conversion and quantization to Loihi fixed point.
//!
//! Over 600 lines because the three layer kinds (inputs, hidden, readout) share the scale and
//! register-bound computations defined here; `chain`, `scale` and `fixed` already hold what
//! stands alone.
//!
//! Each layer of the optimized chain becomes a [`LifLayer`]:
//!
//! * **Inputs** enter through rate-encoded input compartments (non-leaky integrate-and-fire,
//!   bias proportional to the value, on/off pairs for signed values); with
//!   `InputEncoding::Spike`, as spike trains the host computes by error diffusion and sends
//!   to the first hidden layer's axons; or, with `InputEncoding::Bias`, through the first
//!   hidden layer's bias written by the host.
//! * **Hidden layers** become CUBA LIF compartments: soft-ReLLIF layers leak with a time
//!   constant `τ'` chosen so that a unit at the layer's scale point `a_max` fires `max_rate`
//!   spikes per step (`p = a · τ_m / (A τ')`, METHOD.md §3.1–§3.2); ReLU layers are
//!   non-leaky (`p = a · max_rate / a_max`). A synaptic filter of `tau_syn` steps smooths the
//!   input spikes into a current.
//! * **The readout** (the last, linear layer) is a population of non-spiking accumulators
//!   read by voltage probes: `y = Δv / (s · window)` (LOIHI.md §7.4).
//!
//! Scales come from calibration observations (a high percentile of each layer's activations)
//! or, without them, from bounds propagated through the weights. Thresholds are chosen so the
//! largest weight uses the full 8-bit mantissa, unless a register bound forbids it: the
//! per-step synaptic input never wraps (21 bits) and biases fit their 13-bit mantissa.
//!
//! Error terms of the conversion (documented per layer in the report): weight and bias
//! rounding (quantization, measured here by running the quantized graph with dequantized
//! integers); and, measured only by the simulator, rate quantization over the window
//! (resolution `1/(p T)`), the one-spike-per-step ceiling and the integer inter-spike interval
//! with reset to zero (rates slightly low, by up to about `p` relative, METHOD.md §3.3), the
//! leak's integer rounding, and the soft curve's sub-threshold tail that real neurons do not
//! have (METHOD.md §2.5).

pub mod chain;
pub mod fixed;
mod scale;

use s2act_ir::{
    Graph, HostAffine, LifInput, LifLayer, LifRole, Node, Op, Phase, RateModel, Synapses, Tensor, TensorType,
};
use serde::Serialize;

use crate::interp;
use crate::passes::{Changed, Pass, PassContext, PassDetail, PassError};
use chain::{Chain, FloatLayer, read_chain};
use fixed::*;
pub use scale::{box_rows, percentile};

/// How observations enter the chip: the one definition of the choice, used by the quantizer,
/// the command line (`--input-encoding`) and every report. (The program records the result
/// with its data, as `s2act_ir::program::InputEncoding`.)
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum InputEncoding {
    /// Rate-encoded input compartments driven by bias current; all products on chip. Each
    /// compartment resets to zero at every spike, so it fires every `floor(vth / b) + 1`
    /// steps: a staircase of rates (at the default 16 spikes per window a value at 90 % of
    /// its range gets 12 spikes, not 14.4) that no later layer can undo.
    Rate,
    /// The host computes the first layer's `W x + b` and writes it into its bias.
    Bias,
    /// The host turns each value into on/off spike trains (error diffusion) and sends them
    /// to the first layer's input axons; the first layer's products stay on chip. The
    /// default, as in nengo-loihi: error diffusion keeps the residual that an on-chip
    /// encoder's reset loses, so any window's count is within one spike of the value's.
    Spike,
}

impl InputEncoding {
    /// Every encoding, in report order (bias input is the headline row).
    pub const ALL: [InputEncoding; 3] = [InputEncoding::Bias, InputEncoding::Rate, InputEncoding::Spike];

    /// The name on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            InputEncoding::Rate => "rate",
            InputEncoding::Bias => "bias",
            InputEncoding::Spike => "spike",
        }
    }
}

impl std::fmt::Display for InputEncoding {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for InputEncoding {
    type Err = String;

    fn from_str(s: &str) -> Result<InputEncoding, String> {
        InputEncoding::ALL
            .into_iter()
            .find(|e| e.name() == s)
            .ok_or_else(|| format!("unknown input encoding `{s}`; the encodings are: rate, bias, spike"))
    }
}

/// Quantization options.
#[derive(Clone, Debug)]
pub struct QuantOptions {
    /// Time steps per inference.
    pub timesteps: u32,
    /// Leading steps the readout ignores; `None` chooses the number of hops to the readout.
    pub warmup: Option<u32>,
    /// Spikes per step of a unit at its layer's scale point (≤ 1); `None` chooses
    /// `2/√T` within 0.05..=0.5, which balances the rate staircase (error ≈ p) against count
    /// resolution over the window (≈ 1/(pT)), METHOD.md §3.4.
    pub max_rate: Option<f64>,
    /// Percentile of calibration activations that sets each layer's scale point.
    pub percentile: f64,
    /// Synaptic filter time constant of hidden layers, in steps (`None`: no filter).
    pub tau_syn: Option<f64>,
    /// How observations enter.
    pub input_encoding: InputEncoding,
    /// Calibration observations, if any.
    pub calibration: Option<Vec<Vec<f32>>>,
    /// Force unsigned (one compartment per value) or signed (on/off pairs) inputs; `None`
    /// decides from the calibration set (signed when there is none).
    pub signed_inputs: Option<bool>,
    /// Largest |observation| assumed when there is no calibration set.
    pub input_bound: f64,
    /// Spikes per step of an input compartment at the largest observation (rate encoding);
    /// `None` uses the layers' rate.
    pub input_rate: Option<f64>,
    /// Synaptic filter of the first hidden layer under rate encoding, in steps (smooths the
    /// input compartments' periodic spike trains); `None` uses `tau_syn`.
    pub input_tau_syn: Option<f64>,
    /// Per-neuron corrections measured on the simulator, one per layer of the chain (hidden
    /// layers and the readout, first to last), or empty for none. Scale points still come
    /// from the uncorrected network, so a correction changes what a neuron is driven with,
    /// not the layer's scale.
    pub corrections: Vec<LayerCorrection>,
    /// Scale each observation value on the host by its own calibration maximum before it is
    /// encoded (rate and spike input), so every value uses the encoder's full range; the
    /// first layer's weights take the inverse (on by default). Off: one scale for all values
    /// (the largest |value| of any of them), under which a value with a small range spikes
    /// rarely and, where a folded normalization made its weights large, sets the first
    /// layer's weight scale.
    pub per_value_input_scale: bool,
    /// Keep the program within what lava-dl netx and Lava's bit-accurate LIF compute the same
    /// way as Loihi 1 (`--emit lava-netx`): hidden voltages clip at ±(2^23 − 1) instead of at
    /// 0, biases are multiples of 64, readout weights stay at exponent 0, and every layer's
    /// worst-case current stays inside 24 bits (where Loihi 1 wraps and Lava does not).
    pub lava_compatible: bool,
}

/// A correction of one layer's pre-activation: neuron `j` computes
/// `gain[j] · (W x + b)[j] + offset[j]` instead of `(W x + b)[j]`, in the trained network's
/// units. The closed-loop calibration fits these from the chip's measured rates, so that
/// each layer's spike rates track its float activations despite the losses of the
/// conversion (reset to zero, the start-up transient, rounding).
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct LayerCorrection {
    /// Per neuron (output) factor on the whole row and its bias.
    pub gain: Vec<f64>,
    /// Per neuron term added after the factor.
    pub offset: Vec<f64>,
}

impl LayerCorrection {
    /// The identity correction of a layer of `n` neurons.
    pub fn identity(n: usize) -> LayerCorrection {
        LayerCorrection { gain: vec![1.0; n], offset: vec![0.0; n] }
    }

    /// Applies the correction to a dense layer.
    fn apply(&self, dense: &s2act_ir::Dense) -> s2act_ir::Dense {
        let (out, inp) = (dense.out_features(), dense.in_features());
        let w = dense.weight.to_f64_vec();
        let b = dense.bias.as_ref().map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
        let weight: Vec<f32> = (0..out * inp).map(|k| (w[k] * self.gain[k / inp]) as f32).collect();
        let bias: Vec<f32> = (0..out).map(|j| (b[j] * self.gain[j] + self.offset[j]) as f32).collect();
        s2act_ir::Dense {
            weight: Tensor::from_f32(vec![out, inp], weight),
            bias: Some(Tensor::from_f32(vec![out], bias)),
        }
    }
}

impl Default for QuantOptions {
    fn default() -> QuantOptions {
        QuantOptions {
            timesteps: 64,
            warmup: None,
            max_rate: None,
            percentile: s2act_ir::rate_code::DEFAULT_SCALE_PERCENTILE,
            tau_syn: Some(5.0),
            input_encoding: InputEncoding::Spike,
            calibration: None,
            signed_inputs: None,
            input_bound: 1.0,
            input_rate: None,
            input_tau_syn: None,
            corrections: Vec::new(),
            per_value_input_scale: true,
            lava_compatible: false,
        }
    }
}

/// Why quantization failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QuantizeError {
    /// Bad input: the graph is not a chain of supported layers.
    #[error("cannot convert the network: {0}")]
    Structure(String),
    /// Bad input: one layer cannot be converted.
    #[error("layer {layer}: {reason}")]
    Layer {
        /// The layer's node.
        layer: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: the options are inconsistent.
    #[error("{0}")]
    Options(String),
}

/// Worst-case register bounds of one layer and whether they can overflow (LOIHI.md §4.1).
#[derive(Clone, Debug, Serialize)]
pub struct RegisterBounds {
    /// Largest per-step synaptic input |q| (every input spiking at once).
    pub q_max: f64,
    /// Largest |u|.
    pub u_max: f64,
    /// Largest |v| before threshold or clip.
    pub v_max: f64,
    /// `q` can wrap (21 bits + sign).
    pub q_overflow_possible: bool,
    /// `u` can wrap (24 bits).
    pub u_overflow_possible: bool,
    /// `v` can reach the core's clip (readouts: the accumulated window).
    pub v_overflow_possible: bool,
}

/// What quantization chose for one layer, and what it cost.
#[derive(Clone, Debug, Serialize)]
pub struct LayerReport {
    /// Layer name (the dense node's source name, or `encoder`).
    pub name: String,
    /// `encoder`, `hidden` or `readout`.
    pub role: &'static str,
    /// Compartments.
    pub size: usize,
    /// Inputs read.
    pub fan_in: usize,
    /// The activation (or observation, or output) magnitude mapped to `max_rate`.
    pub scale_point: f64,
    /// Spikes per step per unit of activation (encoder, hidden); voltage per step per unit of
    /// output (readout).
    pub gain: f64,
    /// Membrane time constant in steps implied by `decay_v` (∞: integrator).
    pub tau_steps: f64,
    /// `decayU`, `decayV`, `vthMant`, `refractDelay`.
    pub decay_u: u16,
    /// Voltage decay.
    pub decay_v: u16,
    /// Threshold mantissa.
    pub vth_mant: u32,
    /// Refractory delay.
    pub refract_delay: u8,
    /// Weight exponent of the layer's synapse group (none for encoders and host input).
    pub wgt_exp: Option<i8>,
    /// Largest |weight − dequantized weight|, in the trained network's units.
    pub max_weight_error: f64,
    /// Largest |bias − dequantized bias|, in the trained network's units.
    pub max_bias_error: f64,
    /// Weights.
    pub n_weights: usize,
    /// Non-zero weights that became zero.
    pub weights_zeroed: usize,
    /// Weights whose sign changed.
    pub weights_sign_changed: usize,
    /// The largest |weight| over the 99th percentile of the non-zero |weights| (1 for none):
    /// well above 1, a few outliers set the layer's weight scale and flatten the rest.
    pub weight_outlier_ratio: f64,
    /// Biases that saturated the 13-bit mantissa with exponent 7.
    pub biases_saturated: usize,
    /// Fraction of calibration inputs with some unit above the scale point.
    pub above_scale: f64,
    /// Fraction of calibration inputs with some unit beyond one spike per step (lost).
    pub saturated: f64,
    /// Register bounds.
    pub bounds: RegisterBounds,
    /// What bound limited the threshold (`mantissa`, `threshold`, `synaptic input`, `bias`,
    /// `readout window`).
    pub limited_by: &'static str,
}

/// The quantization report.
#[derive(Clone, Debug, Serialize)]
pub struct QuantReport {
    /// `calibration` or `weights`.
    pub scale_source: &'static str,
    /// Calibration observations used.
    pub calibration_inputs: usize,
    /// Input encoding.
    pub input_encoding: InputEncoding,
    /// Whether inputs use on/off pairs.
    pub signed_inputs: bool,
    /// Time steps per inference.
    pub timesteps: u32,
    /// Spikes per step at each layer's scale point.
    pub max_rate: f64,
    /// Warm-up steps.
    pub warmup: u32,
    /// Per layer.
    pub layers: Vec<LayerReport>,
    /// Largest |quantized − optimized| output over the check inputs.
    pub max_output_error: f64,
    /// That, relative to the output scale (max(1, max |output|)).
    pub relative_output_error: f64,
    /// Check inputs used for the error (calibration or random).
    pub check_inputs: usize,
    /// What a user should look at: layers whose weight scale a few outliers set.
    pub warnings: Vec<String>,
}

/// The `quantize` pass (`optimized` → `quantized`); its [`QuantReport`] is the pass's
/// [`PassDetail::Quantize`](crate::passes::PassDetail::Quantize).
pub struct Quantize {
    options: QuantOptions,
}

impl Quantize {
    /// A pass with `options`.
    pub fn new(options: QuantOptions) -> Quantize {
        Quantize { options }
    }
}

impl Pass for Quantize {
    fn name(&self) -> &'static str {
        "quantize"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Optimized, Phase::Quantized)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let (q, report) = quantize(graph, &self.options).map_err(PassError::Quantize)?;
        cx.notes.push(format!(
            "{} layers; scales from {}; output error {:.2e} ({:.2e} relative) over {} inputs",
            report.layers.len(),
            report.scale_source,
            report.max_output_error,
            report.relative_output_error,
            report.check_inputs
        ));
        *graph = q;
        cx.detail = Some(PassDetail::Quantize(report));
        Ok(true)
    }
}

/// Per-layer calibration statistics.
struct Activity {
    /// Per sample, the layer's output values (activations, or outputs for the readout).
    samples: Vec<Vec<f64>>,
}

impl QuantOptions {
    /// The rate at the scale point: the option, or `2/√T` within 0.05..=0.5.
    pub fn rate(&self) -> f64 {
        self.max_rate.unwrap_or_else(|| s2act_ir::rate_code::default_max_rate(self.timesteps))
    }
}

/// Quantizes an optimized graph. The result is a new graph in the `quantized` phase.
pub fn quantize(graph: &Graph, o: &QuantOptions) -> Result<(Graph, QuantReport), QuantizeError> {
    check_options(o)?;
    let chain = read_chain(graph)?;
    let calibration = match &o.calibration {
        Some(rows) => Some(scale::check_rows(rows, chain.obs_dim)?),
        None => None,
    };
    let activity = match &calibration {
        Some(rows) => Some(activations(graph, &chain, rows)?),
        None => None,
    };
    let signed = o.signed_inputs.unwrap_or_else(|| match &calibration {
        Some(rows) => rows.iter().flatten().any(|&x| x < 0.0),
        None => true,
    });
    let mut x_max = match &calibration {
        Some(rows) => rows.iter().flatten().fold(0.0f64, |m, &x| m.max(f64::from(x).abs())).max(1e-6),
        None => o.input_bound,
    };
    // Per-value input scale: the host multiplies value i by 1 / max_i before encoding and the
    // first layer reads W[:, i] · max_i, so W x is unchanged and every value spans ±1.
    // A value that is 0 in every calibration observation gets max 0, so factor 0: the host
    // drops it and its weights, which say nothing the calibration set exercised (a folded
    // normalization of a constant input makes them huge, and they would set the layer's
    // weight scale).
    let value_max: Option<Vec<f64>> = match (&calibration, o.per_value_input_scale, o.input_encoding) {
        (Some(rows), true, InputEncoding::Rate | InputEncoding::Spike) => {
            x_max = 1.0;
            Some(s2act_ir::rate_code::value_ranges(rows.iter().map(Vec::as_slice), chain.obs_dim))
        }
        _ => None,
    };
    let chain = match &value_max {
        Some(top) => scale_first_layer(&chain, top),
        None => chain,
    };
    // All factors 1 (every value already spans ±1) is no scale: the program stays version 1.
    let obs_scale: Option<Vec<f64>> = value_max
        .map(|top| top.into_iter().map(|t| if t > 0.0 { 1.0 / t } else { 0.0 }).collect::<Vec<f64>>())
        .filter(|s| s.iter().any(|&f| f != 1.0));
    // Scale points: from calibration percentiles, or bounds propagated through the weights.
    let points: Vec<f64> = match &activity {
        Some(a) => {
            a.iter().map(|act| scale::percentile(act.samples.iter().flatten().map(|v| v.abs()), o.percentile)).collect()
        }
        None => scale::bound_points(&chain, x_max),
    };
    let points: Vec<f64> = points.into_iter().map(|p: f64| if p > 1e-9 { p } else { 1.0 }).collect();
    let scales = Scales { rows: calibration.as_deref(), x_max, signed, points: &points, activity: activity.as_deref() };
    let (q, layer_reports, warmup) = if o.corrections.is_empty() {
        build(graph, o, &chain, &scales)?
    } else {
        if o.corrections.len() != chain.layers.len() {
            return Err(QuantizeError::Options(format!(
                "{} layer corrections for a network of {} layers",
                o.corrections.len(),
                chain.layers.len()
            )));
        }
        let mut corrected = chain.clone();
        for (l, (layer, c)) in corrected.layers.iter_mut().zip(&o.corrections).enumerate() {
            let n = layer.dense.out_features();
            if c.gain.len() != n || c.offset.len() != n || c.gain.iter().chain(&c.offset).any(|v| !v.is_finite()) {
                return Err(QuantizeError::Options(format!(
                    "the correction of layer {l} (`{}`) must have {n} finite gains and offsets",
                    layer.name
                )));
            }
            layer.dense = c.apply(&layer.dense);
        }
        build(graph, o, &corrected, &scales)?
    };
    // The error check evaluates both graphs; its sample count shrinks with the network so that
    // compiling stays fast (about 250 k multiply-adds per graph: 30 samples for a 64-64
    // actor, 8 for a million-weight network).
    let n_weights: usize = chain.layers.iter().map(|l| l.dense.weight.len()).sum();
    let n_check = (250_000 / n_weights.max(1)).clamp(8, 256);
    let check_rows: Vec<Vec<f32>> = match &calibration {
        Some(rows) => rows.iter().step_by(rows.len().div_ceil(n_check).max(1)).cloned().collect(),
        None => scale::box_rows(chain.obs_dim, x_max, signed, n_check),
    };
    // The error of rounding alone: with corrections, the quantized graph differs from the
    // float one on purpose, so the check runs on the uncorrected conversion.
    let mut plain = if o.corrections.is_empty() { None } else { Some(build(graph, o, &chain, &scales)?.0) };
    let mut q = q;
    if let Some(scale) = &obs_scale {
        let v: Vec<f32> = scale.iter().map(|&s| s as f32).collect();
        let text = serde_json::to_string(&v).expect("numbers serialize");
        for g in std::iter::once(&mut q).chain(plain.as_mut()) {
            g.metadata.insert(OBS_SCALE_KEY.into(), text.clone());
        }
    }
    let (max_err, rel_err) = output_error(graph, plain.as_ref().unwrap_or(&q), &check_rows)?;
    let report = QuantReport {
        scale_source: if o.calibration.is_some() { "calibration" } else { "weights" },
        calibration_inputs: o.calibration.as_ref().map_or(0, Vec::len),
        input_encoding: o.input_encoding,
        signed_inputs: signed,
        timesteps: o.timesteps,
        max_rate: o.rate(),
        warmup,
        warnings: outlier_warnings(&layer_reports),
        layers: layer_reports,
        max_output_error: max_err,
        relative_output_error: rel_err,
        check_inputs: check_rows.len(),
    };
    Ok((q, report))
}

/// What every build of one network shares: the calibration rows and the scale points.
struct Scales<'a> {
    rows: Option<&'a [Vec<f32>]>,
    x_max: f64,
    signed: bool,
    points: &'a [f64],
    activity: Option<&'a [Activity]>,
}

/// Converts `chain` (possibly corrected) layer by layer into the quantized graph, its layer
/// reports and the warm-up.
fn build(
    graph: &Graph,
    o: &QuantOptions,
    chain: &Chain,
    sc: &Scales<'_>,
) -> Result<(Graph, Vec<LayerReport>, u32), QuantizeError> {
    let mut b = Builder { o, chain, rows: sc.rows, x_max: sc.x_max, reports: Vec::new(), layers: Vec::new() };
    let mut gain_prev = match o.input_encoding {
        InputEncoding::Rate => b.encoder(sc.x_max, sc.signed),
        InputEncoding::Spike => b.host_spike_encoder(sc.x_max, sc.signed),
        InputEncoding::Bias => f64::NAN,
    };
    let n = chain.layers.len();
    for (l, layer) in chain.layers.iter().enumerate() {
        let samples = sc.activity.map(|a| &a[l].samples);
        gain_prev = if l + 1 == n {
            let y_max = match samples {
                Some(s) => s.iter().flatten().fold(0.0f64, |m, v| m.max(v.abs())),
                None => sc.points[l],
            };
            b.readout(layer, gain_prev, sc.signed && l == 0, y_max.max(1e-6))?
        } else {
            b.hidden(layer, l, gain_prev, sc.signed && l == 0, sc.points[l], samples)?
        };
    }
    let warmup = o.warmup.unwrap_or((b.layers.len() as u32).saturating_sub(1)).min(o.timesteps - 1);
    let q = b.build_graph(graph, warmup)?;
    Ok((q, b.reports, warmup))
}

/// The quantized graph's metadata key for the host's per-value input scale (a JSON array):
/// the host multiplies observation value `i` by entry `i` (after the clip) before encoding.
pub const OBS_SCALE_KEY: &str = "s2act.obs_scale";

/// The per-value input scale `graph` records under [`OBS_SCALE_KEY`], if any; the error says
/// what is wrong with it.
pub fn obs_scale(graph: &Graph) -> Result<Option<Vec<f32>>, String> {
    let Some(text) = graph.metadata.get(OBS_SCALE_KEY) else { return Ok(None) };
    let v: Vec<f32> = serde_json::from_str(text)
        .map_err(|e| format!("metadata {OBS_SCALE_KEY}: not a JSON array of numbers: {e}"))?;
    if v.is_empty() || v.iter().any(|x| !x.is_finite()) {
        return Err(format!("metadata {OBS_SCALE_KEY}: needs one finite number per observation value"));
    }
    Ok(Some(v))
}

/// The chain with its first layer reading `x / top` (0 where `top` is 0): column `i`
/// multiplied by `top[i]`, the value's calibration maximum.
fn scale_first_layer(chain: &Chain, top: &[f64]) -> Chain {
    let mut c = chain.clone();
    let d = &mut c.layers[0].dense;
    let (out, inp) = (d.out_features(), d.in_features());
    let w = d.weight.to_f64_vec();
    let scaled: Vec<f32> = (0..out * inp).map(|k| (w[k] * top[k % inp]) as f32).collect();
    d.weight = Tensor::from_f32(vec![out, inp], scaled);
    c
}

fn check_options(o: &QuantOptions) -> Result<(), QuantizeError> {
    let bad = |m: String| Err(QuantizeError::Options(m));
    if o.timesteps < 2 || o.timesteps > 1_000_000 {
        return bad(format!("--timesteps {} must be between 2 and 1,000,000", o.timesteps));
    }
    if o.warmup.is_some_and(|w| w >= o.timesteps) {
        return bad(format!("--warmup {} must be less than --timesteps {}", o.warmup.unwrap_or(0), o.timesteps));
    }
    if let Some(r) = o.max_rate
        && !(r > 0.0 && r <= 1.0)
    {
        return bad(format!("--max-rate {r} must be in (0, 1] spikes per step"));
    }
    if !(o.percentile > 0.0 && o.percentile <= 100.0) {
        return bad(format!("--percentile {} must be in (0, 100]", o.percentile));
    }
    if o.tau_syn.is_some_and(|t| !(t > 0.0 && t.is_finite())) {
        return bad("--tau-syn must be a positive number of steps".into());
    }
    if !(o.input_bound > 0.0 && o.input_bound.is_finite()) {
        return bad("the input bound must be positive".into());
    }
    Ok(())
}

/// Every layer's output on the calibration rows, in float, by the reference interpreter.
fn activations(graph: &Graph, chain: &Chain, rows: &[Vec<f32>]) -> Result<Vec<Activity>, QuantizeError> {
    let input_ty = &graph[chain.input].outputs[0];
    let mut shape = vec![rows.len()];
    shape.extend(input_ty.shape.iter().skip(1).map(|d| d.fixed().expect("checked fixed")));
    let x = Tensor::from_f32(shape, rows.concat());
    let values = interp::eval_values(graph, &[x])
        .map_err(|e| QuantizeError::Structure(format!("evaluating the calibration set: {e}")))?;
    Ok(chain
        .layers
        .iter()
        .map(|l| {
            let node = l.act_node.unwrap_or(l.dense_node);
            let v = values[&node.into()].to_f64_vec();
            let w = l.dense.out_features();
            Activity { samples: v.chunks(w).map(<[f64]>::to_vec).collect() }
        })
        .collect())
}

/// An encoder's register choices.
struct EncoderRegs {
    vth_mant: u32,
    b_scale: f64,
    gain: f64,
    v_max: f64,
}

struct Builder<'a> {
    o: &'a QuantOptions,
    chain: &'a Chain,
    rows: Option<&'a [Vec<f32>]>,
    x_max: f64,
    reports: Vec<LayerReport>,
    layers: Vec<(LifLayer, Option<String>)>,
}

/// A 1-D `i32` tensor.
pub(crate) fn i32_tensor(v: Vec<i32>) -> Tensor {
    Tensor::from_i32(vec![v.len()], v)
}

impl Builder<'_> {
    /// The rate encoder; returns its gain (spikes per step per unit of observation).
    fn encoder(&mut self, x_max: f64, signed: bool) -> f64 {
        // The largest value gets the largest exact bias mantissa, and fires `max_rate`.
        let b_scale = 4095.0 / x_max;
        let rate = self.o.input_rate.unwrap_or_else(|| self.o.rate());
        // The compartment integrates its bias b without leak, spikes when v > vth and resets
        // to zero, so it fires every floor(vth / b) + 1 steps. The largest value must fire
        // exactly every P = 1 / rate steps: vth just below P · 4095 (a threshold rounded up
        // from 4095 / rate made it fire a step late, −20 % at T = 64). The gain is exact at
        // the largest value; below it the rate steps down to 1 / (floor(vth / b) + 1), which
        // the closed-loop calibration measures.
        let period = (1.0 / rate).round().max(1.0);
        let vth_mant = ((period * 4095.0 - 1.0) / 64.0).floor().clamp(1.0, f64::from(VTH_MANT_MAX)) as u32;
        let vth = f64::from(vth_mant) * 64.0;
        let gain = 1.0 / (period * x_max);
        let input = LifInput::Observation { on_off: signed };
        self.push_encoder(input, x_max, EncoderRegs { vth_mant, b_scale, gain, v_max: vth + 4095.0 }, "mantissa")
    }

    /// The host spike encoder: channels on the host, none on chip; returns its gain (spikes
    /// per step per unit of observation), exact because the host's error diffusion keeps
    /// the residual that a chip compartment's reset to zero loses.
    fn host_spike_encoder(&mut self, x_max: f64, signed: bool) -> f64 {
        let rate = self.o.input_rate.unwrap_or_else(|| self.o.rate());
        let gain = rate / x_max;
        // Register settings are unused: the channels have no compartments.
        let regs = EncoderRegs { vth_mant: 1, b_scale: 1.0, gain, v_max: 0.0 };
        self.push_encoder(LifInput::HostSpikes { on_off: signed }, x_max, regs, "host")
    }

    /// Adds an encoder layer reading the observation through `input`, and its report.
    fn push_encoder(&mut self, input: LifInput, x_max: f64, r: EncoderRegs, limited_by: &'static str) -> f64 {
        let on_off = matches!(input, LifInput::Observation { on_off: true } | LifInput::HostSpikes { on_off: true });
        let n = self.chain.obs_dim * if on_off { 2 } else { 1 };
        let on_chip = matches!(input, LifInput::Observation { .. });
        let layer = LifLayer {
            role: LifRole::Encoder,
            size: n,
            input,
            rate: RateModel::Identity,
            bias_mant: i32_tensor(vec![0; n]),
            bias_exp: i32_tensor(vec![0; n]),
            decay_u: 4095,
            decay_v: 0,
            vth_mant: r.vth_mant,
            refract_delay: 1,
            neg_vm_limit: 0,
            pos_vm_limit: 7,
            w_scale: 1.0,
            b_scale: r.b_scale,
            gain: r.gain,
            parts: vec![],
        };
        self.reports.push(LayerReport {
            name: "encoder".into(),
            role: "encoder",
            size: n,
            fan_in: self.chain.obs_dim,
            scale_point: x_max,
            gain: r.gain,
            tau_steps: f64::INFINITY,
            decay_u: 4095,
            decay_v: 0,
            vth_mant: if on_chip { r.vth_mant } else { 0 },
            refract_delay: 1,
            wgt_exp: None,
            max_weight_error: 0.0,
            max_bias_error: if on_chip { 0.5 / r.b_scale } else { 0.0 },
            n_weights: 0,
            weights_zeroed: 0,
            weights_sign_changed: 0,
            weight_outlier_ratio: 1.0,
            biases_saturated: 0,
            above_scale: 0.0,
            saturated: 0.0,
            bounds: RegisterBounds {
                q_max: 0.0,
                u_max: 0.0,
                v_max: r.v_max,
                q_overflow_possible: false,
                u_overflow_possible: false,
                v_overflow_possible: false,
            },
            limited_by,
        });
        self.layers.push((layer, Some("encoder".into())));
        r.gain
    }

    /// Expands a first layer's weights for on/off input pairs: column `2i` reads `x⁺`, column
    /// `2i + 1` reads `x⁻`, so its weight is `−W`.
    fn input_weights(layer: &FloatLayer, on_off: bool) -> (Vec<f64>, usize) {
        let (out, inp) = (layer.dense.out_features(), layer.dense.in_features());
        let w = layer.dense.weight.to_f64_vec();
        if !on_off {
            return (w, inp);
        }
        let mut e = Vec::with_capacity(out * inp * 2);
        for j in 0..out {
            for i in 0..inp {
                let x = w[j * inp + i];
                e.extend([x, -x]);
            }
        }
        (e, inp * 2)
    }

    /// A hidden layer; returns its gain.
    fn hidden(
        &mut self,
        layer: &FloatLayer,
        l: usize,
        gain_prev: f64,
        on_off: bool,
        a_max: f64,
        samples: Option<&Vec<Vec<f64>>>,
    ) -> Result<f64, QuantizeError> {
        let o = self.o;
        let rate = layer.act.expect("hidden layers have activations");
        let host = gain_prev.is_nan();
        let (w, fan_in) = if host {
            (layer.dense.weight.to_f64_vec(), layer.dense.in_features())
        } else {
            Self::input_weights(layer, on_off)
        };
        let out = layer.dense.out_features();
        let bias = layer.dense.bias.as_ref().map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
        // Leak and gain: LIF for soft-ReLLIF (the curve's own time constant), IF for ReLU.
        let (decay_v, tau, gain, v_th, refract) = match rate {
            RateModel::SoftRellif(s) => {
                let tau_target = s.tau_m * a_max / (s.amplitude * o.rate());
                let dv = decay_v_for(tau_target);
                let tau = tau_of(alpha(dv));
                let refract = (1.0 + (s.tau_ref * tau / s.tau_m).round()).clamp(1.0, 63.0) as u8;
                (dv, tau, s.tau_m / (s.amplitude * tau), s.v_th, refract)
            }
            _ => (0, f64::INFINITY, o.rate() / a_max, 1.0, 1),
        };
        let tau_syn =
            if l == 0 && o.input_encoding != InputEncoding::Bias { o.input_tau_syn.or(o.tau_syn) } else { o.tau_syn };
        let decay_u = if host { 4095 } else { decay_u_for(tau_syn) };
        let one_minus_beta = 1.0 - beta(decay_u);
        // Current per step per unit of the trained current I: k = (1 − α) vth / V_th for a
        // LIF, gain · vth for an IF (whose rate is c / vth).
        let k_per_vth = if decay_v == 0 { gain } else { (1.0 - alpha(decay_v)) / v_th };
        let w_per_vth = if host { 0.0 } else { one_minus_beta * k_per_vth / gain_prev };
        let w_max = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let row_sum_max =
            (0..out).map(|j| w[j * fan_in..(j + 1) * fan_in].iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max);
        let b_max = bias.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        // The threshold: as large as the mantissa range, the 17-bit register, the 21-bit
        // synaptic input and the bias range allow.
        let mut limits = vec![("threshold", f64::from(VTH_MANT_MAX) * 64.0)];
        if !host && w_max > 0.0 {
            limits.push(("mantissa", f64::from(WGT_MANT_MAX) * 64.0 / (w_per_vth * w_max)));
            limits.push(("synaptic input", (Q_LIMIT - 1.0) / (w_per_vth * row_sum_max)));
            if o.lava_compatible {
                // u's worst case (every input spiking every step) plus the bias inside 24 bits.
                let per_vth = w_per_vth * row_sum_max / one_minus_beta + k_per_vth * b_max;
                limits.push(("current (Lava)", 0.99 * (UV_LIMIT - 1.0) / per_vth));
            }
        }
        if host {
            // Host input: the bias carries all of J = W x + b.
            let j_max = scale::host_current_bound(layer, self.rows, self.chain.obs_dim, self.x_max);
            limits.push(("bias", BIAS_MAX / (k_per_vth * j_max.max(1e-9))));
        } else if b_max > 0.0 {
            limits.push(("bias", BIAS_MAX / (k_per_vth * b_max)));
        }
        let (limited_by, vth_target) =
            limits.iter().copied().fold(("threshold", f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        let vth_mant = (vth_target / 64.0).floor().clamp(1.0, f64::from(VTH_MANT_MAX)) as u32;
        let vth = f64::from(vth_mant) * 64.0;
        let k = k_per_vth * vth;
        let w_scale = if host { 1.0 } else { one_minus_beta * k / gain_prev };
        let (input, stats) = if host {
            let h = HostAffine {
                weight: layer.dense.weight.clone(),
                bias: layer.dense.bias.clone().unwrap_or_else(|| Tensor::from_f32(vec![out], vec![0.0; out])),
            };
            (LifInput::HostAffine(h), WeightStats { outlier_ratio: 1.0, ..WeightStats::default() })
        } else {
            let (syn, stats) = synapses(&w, w_scale, out, fan_in);
            (LifInput::Synapses(syn), stats)
        };
        let (bias_mant, bias_exp, bias_err, saturated_biases) =
            biases(&bias, if host { 0.0 } else { k }, o.lava_compatible);
        let name = layer_name(&self.chain.layers[l]);
        let (above, saturated) = match samples {
            Some(s) => scale::saturation(s, a_max, gain),
            None => (0.0, 0.0),
        };
        let q_max = if host { 0.0 } else { row_sum_max * w_scale };
        let u_max = if host { 0.0 } else { q_max / one_minus_beta };
        let bias_int_max = if host { BIAS_MAX } else { b_max * k };
        let v_max = vth + u_max + bias_int_max;
        let lif = LifLayer {
            role: LifRole::Hidden,
            size: out,
            input,
            rate,
            bias_mant,
            bias_exp,
            decay_u,
            decay_v,
            vth_mant,
            refract_delay: refract,
            // nengo-loihi's LIF floor at 0; Lava always clips at ±(2^23 − 1) instead.
            neg_vm_limit: if o.lava_compatible { 23 } else { 0 },
            pos_vm_limit: 7,
            w_scale,
            b_scale: k,
            gain,
            parts: vec![],
        };
        self.reports.push(LayerReport {
            name: name.clone(),
            role: "hidden",
            size: out,
            fan_in,
            scale_point: a_max,
            gain,
            tau_steps: tau,
            decay_u,
            decay_v,
            vth_mant,
            refract_delay: refract,
            wgt_exp: stats.exp,
            max_weight_error: stats.max_error,
            max_bias_error: bias_err,
            n_weights: w.len(),
            weights_zeroed: stats.zeroed,
            weight_outlier_ratio: stats.outlier_ratio,
            weights_sign_changed: stats.sign_changed,
            biases_saturated: saturated_biases,
            above_scale: above,
            saturated,
            bounds: RegisterBounds {
                q_max,
                u_max,
                v_max,
                q_overflow_possible: q_max >= Q_LIMIT,
                u_overflow_possible: u_max + bias_int_max >= UV_LIMIT,
                v_overflow_possible: v_max >= UV_LIMIT,
            },
            limited_by,
        });
        self.layers.push((lif, Some(name)));
        Ok(gain)
    }

    /// The readout: accumulators whose voltage after the window encodes the outputs.
    fn readout(&mut self, layer: &FloatLayer, gain_prev: f64, on_off: bool, y_max: f64) -> Result<f64, QuantizeError> {
        let o = self.o;
        if gain_prev.is_nan() {
            return Err(QuantizeError::Structure(
                "bias input encoding needs at least one hidden layer (a network that is a single dense layer has no spiking layer to write into)".into(),
            ));
        }
        let (w, fan_in) = Self::input_weights(layer, on_off);
        let out = layer.dense.out_features();
        let bias = layer.dense.bias.as_ref().map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
        let w_max = w.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let row_sum_max =
            (0..out).map(|j| w[j * fan_in..(j + 1) * fan_in].iter().map(|x| x.abs()).sum::<f64>()).fold(0.0, f64::max);
        let b_max = bias.iter().fold(0.0f64, |m, x| m.max(x.abs()));
        let window = f64::from(o.timesteps);
        // The accumulated voltage of the largest output, with a 25 % margin, stays below the
        // threshold it must never reach (vth = 131071 << 6).
        let vth = f64::from(VTH_MANT_MAX) * 64.0;
        let mut limits = vec![("readout window", vth / (1.25 * y_max * window))];
        if w_max > 0.0 {
            // Lava: weight exponent 0 at most (netx stores W_eff / 64 within ±254).
            let top = if o.lava_compatible {
                (f64::from(WGT_MANT_MAX) - 1.0) * 64.0
            } else {
                f64::from(WGT_MANT_MAX) * 2f64.powi(13)
            };
            limits.push(("mantissa", top * gain_prev / w_max));
            limits.push(("synaptic input", (Q_LIMIT - 1.0) * gain_prev / row_sum_max));
        }
        if b_max > 0.0 {
            limits.push(("bias", BIAS_MAX / b_max));
        }
        let (limited_by, s) =
            limits.iter().copied().fold(("readout window", f64::INFINITY), |a, b| if b.1 < a.1 { b } else { a });
        let w_scale = s / gain_prev;
        let (syn, stats) = synapses(&w, w_scale, out, fan_in);
        let (bias_mant, bias_exp, bias_err, saturated_biases) = biases(&bias, s, o.lava_compatible);
        let name = layer_name(layer);
        let q_max = row_sum_max * w_scale;
        let v_max = window * (q_max + b_max * s);
        let lif = LifLayer {
            role: LifRole::Readout,
            size: out,
            input: LifInput::Synapses(syn),
            rate: RateModel::Linear,
            bias_mant,
            bias_exp,
            decay_u: 4095,
            decay_v: 0,
            vth_mant: VTH_MANT_MAX,
            refract_delay: 1,
            neg_vm_limit: 23,
            pos_vm_limit: 7,
            w_scale,
            b_scale: s,
            gain: s,
            parts: vec![],
        };
        self.reports.push(LayerReport {
            name: name.clone(),
            role: "readout",
            size: out,
            fan_in,
            scale_point: y_max,
            gain: s,
            tau_steps: f64::INFINITY,
            decay_u: 4095,
            decay_v: 0,
            vth_mant: VTH_MANT_MAX,
            refract_delay: 1,
            wgt_exp: stats.exp,
            max_weight_error: stats.max_error,
            max_bias_error: bias_err,
            n_weights: w.len(),
            weights_zeroed: stats.zeroed,
            weight_outlier_ratio: stats.outlier_ratio,
            weights_sign_changed: stats.sign_changed,
            biases_saturated: saturated_biases,
            above_scale: 0.0,
            saturated: 0.0,
            bounds: RegisterBounds {
                q_max,
                u_max: q_max,
                v_max,
                q_overflow_possible: q_max >= Q_LIMIT,
                u_overflow_possible: q_max + b_max * s >= UV_LIMIT,
                v_overflow_possible: v_max >= vth,
            },
            limited_by,
        });
        self.layers.push((lif, Some(name)));
        Ok(s)
    }

    fn build_graph(&self, source: &Graph, warmup: u32) -> Result<Graph, QuantizeError> {
        let mut g = Graph::new(source.name.clone());
        g.phase = Phase::Quantized;
        g.metadata = source.metadata.clone();
        g.metadata.insert("s2act.timesteps".into(), self.o.timesteps.to_string());
        g.metadata.insert("s2act.warmup".into(), warmup.to_string());
        let obs = TensorType {
            dtype: s2act_ir::DType::F32,
            shape: vec![s2act_ir::Dim::Sym("N".into()), s2act_ir::Dim::Fixed(self.chain.obs_dim)],
        };
        let mut cur = g.add_input(self.chain.input_name.clone(), obs);
        for (lif, name) in &self.layers {
            let ty = TensorType::f32([s2act_ir::Dim::Sym("N".into()), s2act_ir::Dim::Fixed(lif.size)]);
            let mut node = Node::new(Op::Lif(Box::new(lif.clone())), ty);
            node.name = name.clone();
            cur = g.add(node, &[cur]).into();
        }
        g.add_output(self.chain.output_name.clone(), cur);
        s2act_ir::verify(&g).map_err(|d| {
            QuantizeError::Structure(format!(
                "internal error: the quantized graph does not verify:\n{}",
                s2act_ir::render_diagnostics(&d)
            ))
        })?;
        Ok(g)
    }
}

/// The name of a layer: the dense node's source name.
fn layer_name(layer: &FloatLayer) -> String {
    layer.name.clone()
}

/// How a layer's weights fared in 8 bits.
#[derive(Default)]
pub(crate) struct WeightStats {
    exp: Option<i8>,
    /// Largest rounding error, in the units of the weights given.
    pub(crate) max_error: f64,
    /// Non-zero weights whose mantissa is 0.
    pub(crate) zeroed: usize,
    sign_changed: usize,
    outlier_ratio: f64,
}

/// The 8-bit synapses of weights `w` (`[out, fan_in]`) at `w_scale` integer units per unit,
/// and what rounding did to them.
pub(crate) fn synapses(w: &[f64], w_scale: f64, out: usize, fan_in: usize) -> (Synapses, WeightStats) {
    let eff: Vec<f64> = w.iter().map(|x| x * w_scale).collect();
    quantized_synapses(w, w_scale, out, fan_in, weight_mantissas(&eff), false)
}

/// [`synapses`] with the excitatory/inhibitory split's mantissas
/// ([`fixed::split_weight_mantissas`]): every integer in ±255 · 2^fine_bits, twice as fine as
/// mixed sign with no fine bits.
pub(crate) fn split_synapses(
    w: &[f64],
    w_scale: f64,
    out: usize,
    fan_in: usize,
    fine_bits: u8,
) -> (Synapses, WeightStats) {
    let eff: Vec<f64> = w.iter().map(|x| x * w_scale).collect();
    let (mut syn, stats) =
        quantized_synapses(w, w_scale, out, fan_in, fixed::split_weight_mantissas(&eff, fine_bits), true);
    syn.fine_bits = fine_bits;
    (syn, stats)
}

fn quantized_synapses(
    w: &[f64],
    w_scale: f64,
    out: usize,
    fan_in: usize,
    (mant, exp): (Vec<i32>, i8),
    sign_split: bool,
) -> (Synapses, WeightStats) {
    let mut stats = WeightStats { exp: Some(exp), outlier_ratio: outlier_ratio(w), ..WeightStats::default() };
    for (&x, &m) in w.iter().zip(&mant) {
        let back = weight_value(m, exp) / w_scale;
        stats.max_error = stats.max_error.max((x - back).abs());
        if x != 0.0 && m == 0 {
            stats.zeroed += 1;
        }
        if m != 0 && (m > 0) != (x > 0.0) {
            stats.sign_changed += 1;
        }
    }
    let syn = Synapses {
        weight_mant: Tensor::from_i32(vec![out, fan_in], mant),
        wgt_exp: exp,
        weight_bits: 8,
        sign_split,
        fine_bits: 0,
    };
    (syn, stats)
}

/// The largest |w| over the 99th percentile of the non-zero |w| (1 when there are none).
fn outlier_ratio(w: &[f64]) -> f64 {
    let mut mags: Vec<f64> = w.iter().map(|x| x.abs()).filter(|&a| a > 0.0).collect();
    if mags.is_empty() {
        return 1.0;
    }
    // A selection, not a sort: a million-weight layer took a third of the back half sorted.
    let largest = mags.iter().copied().fold(0.0f64, f64::max);
    let rank = ((mags.len() - 1) as f64 * 0.99).floor() as usize;
    let (_, p99, _) = mags.select_nth_unstable_by(rank, f64::total_cmp);
    largest / *p99
}

/// Layers whose weight scale a few outliers set: above this ratio of the largest |weight| to
/// the 99th percentile, most weights use less than 1/16 of the 8-bit mantissa (under 4 bits).
pub const OUTLIER_RATIO_WARNING: f64 = 16.0;

/// One warning per layer whose weight scale is set by outliers, naming the layer.
fn outlier_warnings(layers: &[LayerReport]) -> Vec<String> {
    layers
        .iter()
        .filter(|l| l.weight_outlier_ratio > OUTLIER_RATIO_WARNING)
        .map(|l| {
            format!(
                "layer `{}`: its largest |weight| is {:.3e} times the 99th percentile, so a few outliers set the layer's weight scale and {} of its {} weights round to zero (clip or retrain the outliers)",
                l.name, l.weight_outlier_ratio, l.weights_zeroed, l.n_weights
            )
        })
        .collect()
}

/// Bias mantissas and exponents for `bias · scale` (in multiples of 64 with `lava`, which
/// netx stores as `bias / 64`), the largest error in float units, and how many saturated.
pub(crate) fn biases(bias: &[f64], scale: f64, lava: bool) -> (Tensor, Tensor, f64, usize) {
    let mut mants = Vec::with_capacity(bias.len());
    let mut exps = Vec::with_capacity(bias.len());
    let (mut err, mut sat) = (0.0f64, 0);
    for &b in bias {
        let int = if lava { (b * scale / 64.0).round() * 64.0 } else { b * scale };
        let (m, e, s) = bias_manexp(int);
        if scale > 0.0 {
            err = err.max((b - bias_value(m, e) / scale).abs());
        }
        sat += usize::from(s);
        mants.push(m);
        exps.push(i32::from(e));
    }
    (i32_tensor(mants), i32_tensor(exps), err, sat)
}

/// The largest output difference between the quantized and the optimized graph.
fn output_error(optimized: &Graph, quantized: &Graph, rows: &[Vec<f32>]) -> Result<(f64, f64), QuantizeError> {
    let run = |g: &Graph| -> Result<Vec<f64>, QuantizeError> {
        let input_ty = &g[g.inputs[0]].outputs[0];
        let mut shape = vec![rows.len()];
        shape.extend(input_ty.shape.iter().skip(1).map(|d| d.fixed().expect("fixed")));
        let x = Tensor::from_f32(shape, rows.concat());
        Ok(interp::eval(g, &[x])
            .map_err(|e| QuantizeError::Structure(format!("internal error: {e}")))?
            .remove(0)
            .to_f64_vec())
    };
    let (a, b) = (run(optimized)?, run(quantized)?);
    let scale = a.iter().fold(1.0f64, |m, x| m.max(x.abs()));
    let max = a.iter().zip(&b).map(|(x, y)| (x - y).abs()).fold(0.0, f64::max);
    Ok((max, max / scale))
}
