//! Chip-level populations of Loihi CUBA LIF compartments, as quantization produces them.
//!
//! A [`LifLayer`] is one layer of the network on the chip: its compartments, the synapses that
//! feed them, and the integer parameters in the units the chip stores (mantissas and exponents,
//! LOIHI.md §4 and §5). It also keeps the float scales that relate those integers to the
//! trained network, so the reference interpreter can run a quantized graph with dequantized
//! weights. Partitioning fills in [`LifLayer::parts`]; placement fills in each part's core.

use crate::attr::{Attr, AttrReader, AttrValue};
use crate::op::SoftRellif;
use crate::tensor::Tensor;

/// What a population is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum LifRole {
    /// Input compartments whose bias is set from the observation (rate encoding).
    Encoder,
    /// Spiking compartments that approximate a rate activation.
    Hidden,
    /// Non-spiking accumulators read through voltage probes (the output layer).
    Readout,
}

impl LifRole {
    /// The text-format name.
    pub fn name(self) -> &'static str {
        match self {
            LifRole::Encoder => "encoder",
            LifRole::Hidden => "hidden",
            LifRole::Readout => "readout",
        }
    }

    fn from_name(s: &str) -> Option<LifRole> {
        [LifRole::Encoder, LifRole::Hidden, LifRole::Readout].into_iter().find(|r| r.name() == s)
    }
}

/// The float function a population approximates, in the trained network's units.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum RateModel {
    /// The encoder passes the observation through.
    Identity,
    /// `max(I, 0)`.
    Relu,
    /// The soft-ReLLIF curve.
    SoftRellif(SoftRellif),
    /// `I` itself (readout).
    Linear,
    /// A spiking neuron given by its own parameters (a network imported from NIR): it
    /// approximates no float rate function, so the reference interpreter cannot run it.
    Spiking,
}

impl RateModel {
    /// Evaluates the model at current `i`.
    pub fn eval(&self, i: f64) -> f64 {
        match self {
            RateModel::Identity | RateModel::Linear => i,
            RateModel::Relu => i.max(0.0),
            RateModel::SoftRellif(s) => s.rate_at_current(i),
            RateModel::Spiking => f64::NAN,
        }
    }

    fn attr(&self) -> AttrValue {
        match self {
            RateModel::Identity => AttrValue::Ident("identity".into()),
            RateModel::Relu => AttrValue::Ident("relu".into()),
            RateModel::Linear => AttrValue::Ident("linear".into()),
            RateModel::Spiking => AttrValue::Ident("spiking".into()),
            RateModel::SoftRellif(s) => AttrValue::Struct("soft_rellif".into(), s.attrs()),
        }
    }

    fn from_record(name: &str, fields: Vec<Attr>) -> Result<RateModel, String> {
        let mut r = AttrReader::new(name, fields);
        let model = match name {
            "identity" => RateModel::Identity,
            "relu" => RateModel::Relu,
            "linear" => RateModel::Linear,
            "spiking" => RateModel::Spiking,
            "soft_rellif" => RateModel::SoftRellif(SoftRellif::from_reader(&mut r)?),
            other => {
                return Err(format!(
                    "unknown rate model `{other}` (expected identity, relu, soft_rellif, linear or spiking)"
                ));
            }
        };
        r.finish()?;
        Ok(model)
    }
}

/// On-chip synapses from the previous population, one synapse group per layer.
#[derive(Clone, Debug, PartialEq)]
pub struct Synapses {
    /// `i32[size, fan_in]` weight mantissas; the delivered weight is `mant · 2^(6 + wgt_exp)`.
    pub weight_mant: Tensor,
    /// The group's weight exponent, −7..=7.
    pub wgt_exp: i8,
    /// Real weight bits of the synapse format (8 for S2Act), mixed sign unless `sign_split`.
    pub weight_bits: u8,
    /// Each source reaches the layer through an excitatory and an inhibitory format (8-bit
    /// unsigned each, PopSAN's authors' split) instead of one mixed-sign format: mantissas are
    /// every integer in ±255. Printed only when set.
    pub sign_split: bool,
    /// With `sign_split`, how many low bits of each mantissa reach the layer through a third,
    /// excitatory format at `wgt_exp` (the low bits of a two's-complement mantissa are never
    /// negative); the rest go through the pair at `wgt_exp` plus `fine_bits`. Mantissas are
    /// then every integer in ±255 · 2^fine_bits, from 8-bit synapses (each source has up to
    /// three axons into the layer). The default, 0, is the pair alone and is not printed.
    pub fine_bits: u8,
}

impl Synapses {
    /// The largest mantissa magnitude of sign-split synapses: 255 · 2^fine_bits.
    pub fn split_mant_max(&self) -> i32 {
        255 << self.fine_bits
    }
}

/// Bias input: the host computes `W x + b` and writes it into the compartments' bias.
#[derive(Clone, Debug, PartialEq)]
pub struct HostAffine {
    /// `f32[size, n_obs]`.
    pub weight: Tensor,
    /// `f32[size]`.
    pub bias: Tensor,
}

/// Where a population's input comes from.
#[derive(Clone, Debug, PartialEq)]
pub enum LifInput {
    /// The observation, written into the bias of encoder compartments; with `on_off`, each
    /// value has a pair of compartments for its positive and negative parts.
    Observation {
        /// Whether signed values use on/off pairs.
        on_off: bool,
    },
    /// The observation, turned into on/off spike trains by the host and injected into the
    /// next population's input axons (`--input-encoding spike`): a population with no
    /// compartments on chip, one channel per value (two with `on_off`).
    HostSpikes {
        /// Whether signed values use on/off pairs.
        on_off: bool,
    },
    /// Spikes of the previous population through synapses.
    Synapses(Synapses),
    /// Bias written by the host (`--input-encoding bias`).
    HostAffine(HostAffine),
}

/// A contiguous slice of a population's compartments that lives on one core.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Part {
    /// First compartment of the slice.
    pub start: u32,
    /// Number of compartments.
    pub len: u32,
    /// The global core index (chip · cores_per_chip + core), once placed.
    pub core: Option<u32>,
}

/// A population of CUBA LIF compartments with its incoming synapses.
///
/// Integers are stored as the chip stores them (LOIHI.md §4.1): `decay_u`, `decay_v` in
/// 0..=4095, `vth_mant` in 1..=131071 (`vth = vth_mant << 6`), per-compartment
/// `bias = bias_mant << bias_exp`, `refract_delay` in 1..=63, and the core's voltage limits as
/// `neg_vm_limit` (vmin = −2^neg + 1, or 0 when neg = 0) and `pos_vm_limit`
/// (vmax = 2^(9 + 2·pos) − 1).
#[derive(Clone, Debug, PartialEq)]
pub struct LifLayer {
    /// What the population is for.
    pub role: LifRole,
    /// Number of compartments.
    pub size: usize,
    /// Where the input comes from.
    pub input: LifInput,
    /// The float function the population approximates.
    pub rate: RateModel,
    /// `i32[size]` bias mantissas (ignored for encoders and host-affine input, whose bias the
    /// host writes per inference).
    pub bias_mant: Tensor,
    /// `i32[size]` bias exponents, 0..=7.
    pub bias_exp: Tensor,
    /// Current decay; the chip adds 1 (LOIHI.md §4.3).
    pub decay_u: u16,
    /// Voltage decay.
    pub decay_v: u16,
    /// Threshold mantissa.
    pub vth_mant: u32,
    /// Refractory delay in steps (1 = none).
    pub refract_delay: u8,
    /// Negative voltage limit exponent of the core.
    pub neg_vm_limit: u8,
    /// Positive voltage limit exponent of the core.
    pub pos_vm_limit: u8,
    /// Integer weight per unit of float weight: `W_eff = w_scale · W`.
    pub w_scale: f64,
    /// Integer bias per unit of float current: `bias = b_scale · b`.
    pub b_scale: f64,
    /// Spikes per step per unit of activation (encoder, hidden), or voltage per step per
    /// unit of output (readout).
    pub gain: f64,
    /// The population's slices, one per core (empty before partitioning).
    pub parts: Vec<Part>,
}

impl LifLayer {
    /// Fan-in: the width of the input this population reads.
    pub fn fan_in(&self) -> usize {
        match &self.input {
            LifInput::Observation { on_off } | LifInput::HostSpikes { on_off } => {
                if *on_off {
                    self.size / 2
                } else {
                    self.size
                }
            }
            LifInput::Synapses(s) => s.weight_mant.shape().get(1).copied().unwrap_or(0),
            LifInput::HostAffine(h) => h.weight.shape().get(1).copied().unwrap_or(0),
        }
    }

    /// The attributes, in the order the text format prints them.
    pub fn attrs(&self) -> Vec<Attr> {
        let int = |k: &str, v: i64| (k.to_string(), AttrValue::Int(v));
        let mut a = vec![
            ("role".into(), AttrValue::Ident(self.role.name().into())),
            int("size", self.size as i64),
            ("input".into(), input_attr(&self.input)),
            ("rate".into(), self.rate.attr()),
            ("bias_mant".into(), AttrValue::Tensor(self.bias_mant.clone())),
            ("bias_exp".into(), AttrValue::Tensor(self.bias_exp.clone())),
            int("decay_u", i64::from(self.decay_u)),
            int("decay_v", i64::from(self.decay_v)),
            int("vth_mant", i64::from(self.vth_mant)),
            int("refract_delay", i64::from(self.refract_delay)),
            int("neg_vm_limit", i64::from(self.neg_vm_limit)),
            int("pos_vm_limit", i64::from(self.pos_vm_limit)),
            ("w_scale".into(), AttrValue::Float(self.w_scale)),
            ("b_scale".into(), AttrValue::Float(self.b_scale)),
            ("gain".into(), AttrValue::Float(self.gain)),
        ];
        if !self.parts.is_empty() {
            a.push(("parts".into(), AttrValue::List(self.parts.iter().map(part_attr).collect())));
        }
        a
    }

    /// Reads the attributes written by [`LifLayer::attrs`]. Ranges of the chip integers are
    /// checked by the verifier, not here, so that an out-of-range file still loads and every
    /// problem is reported at once.
    pub fn from_reader(r: &mut AttrReader) -> Result<LifLayer, String> {
        let role_name = r.ident("role")?;
        let role = LifRole::from_name(&role_name)
            .ok_or_else(|| format!("`lif`: unknown role `{role_name}` (expected encoder, hidden or readout)"))?;
        let size = r.int("size", 0, 1 << 31)? as usize;
        let (input_name, input_fields) = r.record("input")?;
        let input = input_from_record(&input_name, input_fields)?;
        let (rate_name, rate_fields) = r.record("rate")?;
        let rate = RateModel::from_record(&rate_name, rate_fields)?;
        let parts = match r.take_opt("parts") {
            None => Vec::new(),
            Some(AttrValue::List(items)) => items.iter().map(part_from_attr).collect::<Result<_, _>>()?,
            Some(v) => {
                return Err(format!("`lif` attribute `parts`: expected a list, found {}", v.kind()));
            }
        };
        Ok(LifLayer {
            role,
            size,
            input,
            rate,
            bias_mant: r.tensor("bias_mant")?,
            bias_exp: r.tensor("bias_exp")?,
            decay_u: r.int("decay_u", 0, i64::from(u16::MAX))? as u16,
            decay_v: r.int("decay_v", 0, i64::from(u16::MAX))? as u16,
            vth_mant: r.int("vth_mant", 0, i64::from(u32::MAX))? as u32,
            refract_delay: r.int("refract_delay", 0, 255)? as u8,
            neg_vm_limit: r.int("neg_vm_limit", 0, 255)? as u8,
            pos_vm_limit: r.int("pos_vm_limit", 0, 255)? as u8,
            w_scale: r.f64("w_scale")?,
            b_scale: r.f64("b_scale")?,
            gain: r.f64("gain")?,
            parts,
        })
    }
}

fn input_attr(input: &LifInput) -> AttrValue {
    match input {
        LifInput::Observation { on_off } => {
            AttrValue::Struct("observation".into(), vec![("on_off".into(), AttrValue::Bool(*on_off))])
        }
        LifInput::HostSpikes { on_off } => {
            AttrValue::Struct("host_spikes".into(), vec![("on_off".into(), AttrValue::Bool(*on_off))])
        }
        LifInput::Synapses(s) => {
            let mut fields = vec![
                ("weight_mant".into(), AttrValue::Tensor(s.weight_mant.clone())),
                ("wgt_exp".into(), AttrValue::Int(i64::from(s.wgt_exp))),
                ("weight_bits".into(), AttrValue::Int(i64::from(s.weight_bits))),
            ];
            if s.sign_split {
                fields.push(("sign_split".into(), AttrValue::Bool(true)));
            }
            if s.fine_bits > 0 {
                fields.push(("fine_bits".into(), AttrValue::Int(i64::from(s.fine_bits))));
            }
            AttrValue::Struct("synapses".into(), fields)
        }
        LifInput::HostAffine(h) => AttrValue::Struct(
            "host_affine".into(),
            vec![
                ("weight".into(), AttrValue::Tensor(h.weight.clone())),
                ("bias".into(), AttrValue::Tensor(h.bias.clone())),
            ],
        ),
    }
}

fn input_from_record(name: &str, fields: Vec<Attr>) -> Result<LifInput, String> {
    let mut r = AttrReader::new(name, fields);
    let input = match name {
        "observation" => LifInput::Observation { on_off: r.bool_or("on_off", false)? },
        "host_spikes" => LifInput::HostSpikes { on_off: r.bool_or("on_off", false)? },
        "synapses" => LifInput::Synapses(Synapses {
            weight_mant: r.tensor("weight_mant")?,
            wgt_exp: r.int("wgt_exp", -128, 127)? as i8,
            weight_bits: r.int("weight_bits", 0, 255)? as u8,
            sign_split: r.bool_or("sign_split", false)?,
            fine_bits: r.int_opt("fine_bits", 0, 7)?.unwrap_or(0) as u8,
        }),
        "host_affine" => LifInput::HostAffine(HostAffine { weight: r.tensor("weight")?, bias: r.tensor("bias")? }),
        other => {
            return Err(format!(
                "unknown LIF input `{other}` (expected observation, host_spikes, synapses or host_affine)"
            ));
        }
    };
    r.finish()?;
    Ok(input)
}

fn part_attr(p: &Part) -> AttrValue {
    let mut fields =
        vec![("start".into(), AttrValue::Int(i64::from(p.start))), ("len".into(), AttrValue::Int(i64::from(p.len)))];
    if let Some(core) = p.core {
        fields.push(("core".into(), AttrValue::Int(i64::from(core))));
    }
    AttrValue::Struct("part".into(), fields)
}

fn part_from_attr(v: &AttrValue) -> Result<Part, String> {
    let AttrValue::Struct(name, fields) = v else {
        return Err(format!("`lif` parts: expected `part{{...}}` records, found {}", v.kind()));
    };
    if name != "part" {
        return Err(format!("`lif` parts: expected `part{{...}}`, found `{name}{{...}}`"));
    }
    let mut r = AttrReader::new("part", fields.clone());
    let max = i64::from(u32::MAX);
    let start = r.int("start", 0, max)? as u32;
    let len = r.int("len", 0, max)? as u32;
    let core = r.int_opt("core", 0, max)?.map(|c| c as u32);
    r.finish()?;
    Ok(Part { start, len, core })
}
