//! The placement program: what the compiler emits and the chip simulator runs.
//!
//! A [`Program`] is a complete, self-contained description of one network on a Loihi 1
//! board: every core's compartments, profiles, synapse lists and axon routing, how
//! observations enter ([`InputPort`]) and how outputs are read ([`OutputProbe`]), the window of
//! time steps per inference, and where it came from ([`Provenance`]). Integer chip parameters
//! are stored as the chip stores them (mantissas and exponents, LOIHI.md §4–§5).
//!
//! **API boundary:** the JSON layout is versioned by [`Program::format_version`]; any change
//! to it bumps [`FORMAT_VERSION`], and [`Program::from_json`] refuses versions it does not
//! know. [`Program::validate`] checks every index and every hardware limit, reporting every
//! problem, so that the runtime may index without checking.

use std::collections::BTreeMap;
use std::fmt;

use serde::{Deserialize, Serialize};

/// The newest program format this build writes and reads. Version 2 adds host spike input
/// ([`InputEncoding::HostSpikes`]) and per-value input scales ([`InputPort::scale`]); version 3
/// adds outputs decoded from spike counts ([`Decode::Spikes`], spiking networks imported from
/// NIR); version 4 adds PopSAN's host population encoder ([`InputEncoding::Population`]) and
/// host decoders on outputs ([`OutputProbe::host_affine`]). A program is written as the
/// oldest version that holds it, so builds that read only older versions keep running what
/// they can.
pub const FORMAT_VERSION: u32 = 4;

/// The oldest program format this build reads.
pub const OLDEST_FORMAT_VERSION: u32 = 1;

/// Hardware limits per core (LOIHI.md §3.1, §3.2, with s2act's conservative choices).
pub mod limits {
    /// Compartments per core.
    pub const COMPARTMENTS: usize = 1024;
    /// Input axons per core.
    pub const INPUT_AXONS: usize = 4096;
    /// Output axons per core.
    pub const OUTPUT_AXONS: usize = 4096;
    /// Synapse memory bits per core (16,384 words of 64 bits).
    pub const SYNAPSE_BITS: u64 = 16_384 * 64;
    /// Distinct thresholds per core (nengo-loihi enforces `< 8`).
    pub const VTH_PROFILES: usize = 7;
    /// Distinct compartment profiles per core (`< 32`).
    pub const CX_PROFILES: usize = 31;
    /// Synapse formats per core (s2act enforces the declared 8).
    pub const SYNAPSE_FORMATS: usize = 8;
    /// Synapses per synapse-list block (nengo's `numSynapses = 63`, plus one).
    pub const SYNAPSE_BLOCK: usize = 64;
}

/// A complete program for one board.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Program {
    /// Layout version; see [`FORMAT_VERSION`].
    pub format_version: u32,
    /// Where the program came from.
    pub provenance: Provenance,
    /// The target board.
    pub board: Board,
    /// Time steps per inference.
    pub timesteps: u32,
    /// Leading steps of each inference that decoding ignores (transient), `< timesteps`.
    pub warmup: u32,
    /// The cores in use, in increasing `id` order.
    pub cores: Vec<Core>,
    /// The network's layers and where their neurons live (for reports, probes and traces).
    pub layers: Vec<Layer>,
    /// How observations enter the chip.
    pub inputs: Vec<InputPort>,
    /// How outputs are read from the chip.
    pub outputs: Vec<OutputProbe>,
    /// How outputs become an action.
    pub head: Head,
}

/// Where a program came from: enough to rebuild it.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Provenance {
    /// SHA-256 (hex) of the source model file.
    pub model_sha256: String,
    /// The source model's file name.
    pub model_name: String,
    /// `s2act-compile` and its version.
    pub compiler: String,
    /// Compiler options that shaped the program, as strings.
    pub options: BTreeMap<String, String>,
}

/// A board: chips, each a grid of tiles of cores (LOIHI.md §2).
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Board {
    /// Preset name (`kapoho-bay`, `loihi-1chip`, `nahuku-32`) or `custom`.
    pub name: String,
    /// Chips along x.
    pub chips_x: u32,
    /// Chips along y.
    pub chips_y: u32,
    /// Tiles per chip along x (SANA-FE's 8 × 4 grid).
    pub tiles_x: u32,
    /// Tiles per chip along y.
    pub tiles_y: u32,
    /// Cores per tile.
    pub cores_per_tile: u32,
}

/// Board presets.
pub const BOARD_NAMES: &[&str] = &["kapoho-bay", "loihi-1chip", "nahuku-32"];

impl Board {
    /// A named preset: `loihi-1chip` (1 chip), `kapoho-bay` (2 chips, the default target) or
    /// `nahuku-32` (32 chips as 8 × 4). Each chip is 8 × 4 tiles of 4 cores (128 cores).
    pub fn preset(name: &str) -> Option<Board> {
        let (chips_x, chips_y) = match name {
            "loihi-1chip" => (1, 1),
            "kapoho-bay" => (2, 1),
            "nahuku-32" => (8, 4),
            _ => return None,
        };
        Some(Board { name: name.into(), chips_x, chips_y, tiles_x: 8, tiles_y: 4, cores_per_tile: 4 })
    }

    /// Number of chips.
    pub fn n_chips(&self) -> u32 {
        // Saturating: a board read from a file may claim absurd sizes, which validation
        // then refuses instead of overflowing (fuzz find).
        self.chips_x.saturating_mul(self.chips_y)
    }

    /// Cores per chip.
    pub fn cores_per_chip(&self) -> u32 {
        self.tiles_x.saturating_mul(self.tiles_y).saturating_mul(self.cores_per_tile)
    }

    /// Total cores on the board.
    pub fn n_cores(&self) -> u32 {
        self.n_chips().saturating_mul(self.cores_per_chip())
    }

    /// Where global core `id` sits.
    pub fn locate(&self, id: u32) -> CoreLocation {
        let per_chip = self.cores_per_chip();
        let (chip, local) = (id / per_chip, id % per_chip);
        let tile = local / self.cores_per_tile;
        CoreLocation {
            chip,
            tile_x: (chip % self.chips_x) * self.tiles_x + tile % self.tiles_x,
            tile_y: (chip / self.chips_x) * self.tiles_y + tile / self.tiles_x,
            core_in_tile: local % self.cores_per_tile,
        }
    }

    /// The dimension-order route between two cores: east-west hops, north-south hops, and how
    /// many chip boundaries it crosses. Cores of one tile talk without a hop.
    pub fn route(&self, from: u32, to: u32) -> Route {
        let (a, b) = (self.locate(from), self.locate(to));
        let chip_of = |tx: u32, ty: u32| (tx / self.tiles_x, ty / self.tiles_y);
        let (ca, cb) = (chip_of(a.tile_x, a.tile_y), chip_of(b.tile_x, b.tile_y));
        Route {
            hops_ew: a.tile_x.abs_diff(b.tile_x),
            hops_ns: a.tile_y.abs_diff(b.tile_y),
            chip_crossings: ca.0.abs_diff(cb.0) + ca.1.abs_diff(cb.1),
            same_tile: a.tile_x == b.tile_x && a.tile_y == b.tile_y,
        }
    }
}

/// A core's position: chip and global tile coordinates on the board's mesh.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct CoreLocation {
    /// Chip index.
    pub chip: u32,
    /// Tile column on the whole board's mesh.
    pub tile_x: u32,
    /// Tile row on the whole board's mesh.
    pub tile_y: u32,
    /// Core within its tile.
    pub core_in_tile: u32,
}

/// A dimension-order route between two cores.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Route {
    /// East-west tile hops.
    pub hops_ew: u32,
    /// North-south tile hops.
    pub hops_ns: u32,
    /// Chip boundaries crossed.
    pub chip_crossings: u32,
    /// Whether both cores are on one tile.
    pub same_tile: bool,
}

/// One neuromorphic core.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Core {
    /// Global core index: `chip · cores_per_chip + local index`.
    pub id: u32,
    /// Where it sits (must equal `board.locate(id)`).
    pub location: CoreLocation,
    /// vmin = −2^neg_vm_limit + 1 (0 when 0), shared by the core's compartments (LOIHI.md §4.1).
    pub neg_vm_limit: u8,
    /// vmax = 2^(9 + 2·pos_vm_limit) − 1.
    pub pos_vm_limit: u8,
    /// Threshold mantissas (`vthProfileCfg`); vth = mant << 6.
    pub vth_profiles: Vec<u32>,
    /// Compartment profiles (`cxProfileCfg`).
    pub cx_profiles: Vec<CxProfile>,
    /// Synapse formats (`synapseFmt`).
    pub synapse_formats: Vec<SynapseFormat>,
    /// Compartments, indexed from 0.
    pub compartments: Vec<Compartment>,
    /// Input axons with their synapse lists, indexed from 0.
    pub input_axons: Vec<InputAxon>,
    /// Output axons: where each compartment's spikes go.
    pub output_axons: Vec<OutputAxon>,
}

/// Decays and refractory delay shared by compartments through a profile.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct CxProfile {
    /// Current decay, 0..=4095 (the chip adds 1).
    pub decay_u: u16,
    /// Voltage decay, 0..=4095.
    pub decay_v: u16,
    /// Refractory delay, 1..=63.
    pub refract_delay: u8,
}

/// How a synapse list is encoded (LOIHI.md §3.3).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Compression {
    /// No target index: consecutive compartments from the axon's base.
    Dense,
    /// Each synapse stores its target index.
    Sparse,
}

/// A synapse format.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
pub struct SynapseFormat {
    /// Weight exponent, −7..=7: the delivered weight is `mant · 2^(6 + wgt_exp)`.
    pub wgt_exp: i8,
    /// Real weight bits (1–6 or 8).
    pub weight_bits: u8,
    /// Mixed sign (costs one bit of precision).
    pub mixed_sign: bool,
    /// Of a format that is not mixed-sign: its weights are inhibitory (`−255..=0`) instead of
    /// excitatory (`0..=255`) (format version 4): the excitatory/inhibitory split of 8-bit
    /// synapses that PopSAN's authors deployed on Loihi, one bit finer than mixed sign.
    #[serde(default, skip_serializing_if = "std::ops::Not::not")]
    pub inhibitory: bool,
    /// Dense or sparse lists.
    pub compression: Compression,
    /// Real index bits of sparse lists (6..=12); ignored for dense.
    pub idx_bits: u8,
}

impl SynapseFormat {
    /// The format of s2act's own layers (and nengo-loihi's): 8-bit mixed-sign weights at
    /// exponent `wgt_exp`, dense lists.
    pub fn dense(wgt_exp: i8) -> SynapseFormat {
        SynapseFormat {
            wgt_exp,
            weight_bits: 8,
            mixed_sign: true,
            inhibitory: false,
            compression: Compression::Dense,
            idx_bits: 0,
        }
    }

    /// Bits per synapse (no delay or tag bits, as s2act configures them).
    pub fn bits_per_synapse(&self) -> u64 {
        u64::from(self.weight_bits) + if self.compression == Compression::Sparse { u64::from(self.idx_bits) } else { 0 }
    }

    /// Synapse memory used by one input axon with `n` synapses (nengo-loihi's
    /// `bits_per_axon`, LOIHI.md §3.3): chunks of 64 synapses, each with 10 header bits,
    /// rounded up to whole 64-bit words.
    pub fn bits_per_axon(&self, n: usize) -> u64 {
        let mut total = 0u64;
        let mut left = n;
        while left > 0 {
            let m = left.min(limits::SYNAPSE_BLOCK) as u64;
            let chunk = m * self.bits_per_synapse() + 4 + 6;
            total += chunk.div_ceil(64) * 64;
            left -= m as usize;
        }
        total
    }

    /// The precision step mantissas must be multiples of: `2^max(8 − bits + mixed, −wgt_exp)`
    /// (LOIHI.md §5, s2act's choice that makes every reference's rounding the identity).
    pub fn mantissa_step(&self) -> i32 {
        let shift = (8 - i32::from(self.weight_bits) + i32::from(self.mixed_sign)).max(-i32::from(self.wgt_exp)).max(0);
        // A format read from a file may have any exponent; validation refuses it, but this is
        // asked first, so the shift stays in range (fuzz find).
        1 << shift.min(30)
    }
}

/// One compartment's configuration.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Compartment {
    /// Bias mantissa, −4096..=4095; bias = mant << bias_exp (not shifted by 6).
    pub bias_mant: i32,
    /// Bias exponent, 0..=7.
    pub bias_exp: u8,
    /// Index into the core's `vth_profiles`.
    pub vth_profile: u8,
    /// Index into the core's `cx_profiles`.
    pub cx_profile: u8,
}

/// An input axon and the synapses it drives on its core.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputAxon {
    /// Index into the core's `synapse_formats`.
    pub format: u8,
    /// The synapses.
    pub synapses: SynapseList,
}

/// A list of synapses from one axon to compartments of its core.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum SynapseList {
    /// Targets `base, base + 1, …`: one mantissa per target.
    Dense {
        /// First target compartment.
        base: u16,
        /// Weight mantissas.
        wgt_mant: Vec<i16>,
    },
    /// Explicit targets.
    Sparse {
        /// Target compartments.
        targets: Vec<u16>,
        /// Weight mantissas, one per target.
        wgt_mant: Vec<i16>,
    },
}

impl SynapseList {
    /// Number of synapses.
    pub fn len(&self) -> usize {
        match self {
            SynapseList::Dense { wgt_mant, .. } | SynapseList::Sparse { wgt_mant, .. } => wgt_mant.len(),
        }
    }

    /// Whether the list is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// The weight mantissas.
    pub fn mantissas(&self) -> &[i16] {
        match self {
            SynapseList::Dense { wgt_mant, .. } | SynapseList::Sparse { wgt_mant, .. } => wgt_mant,
        }
    }

    /// The target compartment of synapse `i`.
    pub fn target(&self, i: usize) -> u16 {
        match self {
            SynapseList::Dense { base, .. } => base + i as u16,
            SynapseList::Sparse { targets, .. } => targets[i],
        }
    }
}

/// A connection from a compartment to an input axon of a (possibly the same) core.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct OutputAxon {
    /// The spiking compartment on this core.
    pub source: u16,
    /// Destination core id.
    pub dest_core: u32,
    /// Destination input axon on that core.
    pub dest_axon: u32,
}

/// A layer of the network and where its neurons are.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Layer {
    /// Layer name (unique; used by `--probe`).
    pub name: String,
    /// The source ONNX node name, if any.
    pub onnx_name: Option<String>,
    /// `encoder`, `hidden` or `readout`.
    pub role: String,
    /// Neurons in the layer.
    pub size: u32,
    /// Contiguous slices of the layer, one per core, in neuron order.
    pub parts: Vec<LayerPart>,
}

/// A slice of a layer on one core.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct LayerPart {
    /// The core.
    pub core: u32,
    /// First compartment on that core.
    pub first_compartment: u16,
    /// Number of neurons.
    pub len: u16,
    /// Index of the first neuron within the layer.
    pub offset: u32,
}

/// A compartment reference.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub struct CompartmentRef {
    /// Core id.
    pub core: u32,
    /// Compartment index on that core.
    pub compartment: u16,
}

/// How one observation vector enters the chip.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct InputPort {
    /// Port name (the ONNX input name).
    pub name: String,
    /// Observation length.
    pub size: u32,
    /// The encoding.
    pub encoding: InputEncoding,
    /// Bounds the host clamps each value to before encoding (the trained policy's observation
    /// clip, METHOD.md §3.5), if any.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub clip: Option<ObsClip>,
    /// Per-value factors the host multiplies each (clipped) value by before encoding, so
    /// that every value spans the encoder's range (format version 2), if any; 0 drops a value
    /// that never moved in the calibration set.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub scale: Option<Vec<f32>>,
}

/// Per-value observation bounds, applied on the host.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ObsClip {
    /// Lower bounds, one per value.
    pub low: Vec<f32>,
    /// Upper bounds, one per value.
    pub high: Vec<f32>,
}

/// Input encodings (LOIHI.md §7.1).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum InputEncoding {
    /// Rate encoding by bias current: for each target, the host writes
    /// `bias = round(scale · sign · x[index])` (clamped at 0, then split into mantissa and
    /// exponent) into an input compartment before the window; signed values use one target
    /// with `sign = +1` and one with `sign = −1` (on/off pair).
    Rate {
        /// Integer bias per unit of observation.
        scale: f64,
        /// One entry per input compartment.
        targets: Vec<RateTarget>,
    },
    /// Host spike encoding (format version 2; nengo-loihi's default path for host input):
    /// the host turns each value's positive part (and, with a `−1` channel, its negative part)
    /// into a deterministic spike train by error diffusion. Each step it adds
    /// `min(1, gain · max(0, sign · x[index]))` to the channel's accumulator (which starts
    /// each inference at ½) and, when the accumulator reaches 1, subtracts 1 and sends one
    /// spike to every axon of the channel, to arrive one step later. Over any `n` steps the
    /// count is within one spike of `n · gain · x`: no staircase, no reset loss.
    HostSpikes {
        /// Spikes per step per unit of observation.
        gain: f64,
        /// One entry per channel.
        targets: Vec<SpikeChannel>,
    },
    /// PopSAN's population encoder on the host (format version 4; METHOD.md §6.1,
    /// `s2act_ir::population`): each channel is an encoder neuron with a Gaussian receptive
    /// field on one observation value, `a = exp(−½ ((x − μ)/σ)²)`, integrating `v += a` from
    /// 0 at the start of each inference and sending a spike to its axons when `v > vth`
    /// (then `v −= vth`), to arrive one step later. The `always` axons get a spike every
    /// step: the source of biases that reach a layer through its synapses, as PopSAN's bias
    /// neurons do on Loihi.
    Population {
        /// The encoder neurons' threshold.
        vth: f64,
        /// The encoder (and the `always` axons) spike during the first `steps` steps of an
        /// inference only, the network's own window; the steps after it drain the chip's
        /// pipeline. Absent: every step.
        #[serde(default, skip_serializing_if = "Option::is_none")]
        steps: Option<u32>,
        /// One entry per encoder neuron.
        channels: Vec<PopulationChannel>,
        /// Axons that receive a spike every step.
        #[serde(default, skip_serializing_if = "Vec::is_empty")]
        always: Vec<AxonRef>,
    },
    /// Bias encoding: the host computes `J = W x + b` and writes `bias = round(scale · J_i)`
    /// into target `i` (the first layer's compartments) before the window.
    HostAffine {
        /// Integer bias per unit of current.
        scale: f64,
        /// `f32[targets, size]`, row-major.
        weight: Vec<f32>,
        /// `f32[targets]`.
        bias: Vec<f32>,
        /// The compartments that receive `J`, in row order.
        targets: Vec<CompartmentRef>,
    },
}

/// One encoder neuron of a [`InputEncoding::Population`] port.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PopulationChannel {
    /// Which observation value it reads.
    pub index: u32,
    /// Receptive-field center, in the (clipped) observation's units.
    pub mu: f64,
    /// Receptive-field width (positive).
    pub sigma: f64,
    /// The input axons each of its spikes is sent to.
    pub axons: Vec<AxonRef>,
}

/// One host spike channel: an observation value's positive or negative part.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct SpikeChannel {
    /// Which observation value.
    pub index: u32,
    /// +1 for the value (or its positive part), −1 for the negative part of an on/off pair.
    pub sign: i8,
    /// The input axons each of the channel's spikes is sent to (one per core of the first
    /// layer's parts).
    pub axons: Vec<AxonRef>,
}

/// An input axon of a core.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct AxonRef {
    /// Core id.
    pub core: u32,
    /// Input axon index on that core.
    pub axon: u32,
}

/// One rate-encoded input compartment.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct RateTarget {
    /// Which observation value.
    pub index: u32,
    /// +1 for the value (or its positive part), −1 for the negative part of an on/off pair.
    pub sign: i8,
    /// The compartment.
    pub target: CompartmentRef,
}

/// How outputs are read.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct OutputProbe {
    /// Output name (the ONNX output name, e.g. `logits` or `action_mean`).
    pub name: String,
    /// One compartment per output value.
    pub targets: Vec<CompartmentRef>,
    /// How the probed state becomes values.
    pub decode: Decode,
    /// A linear map the host applies to the decoded values (format version 4): the output
    /// is `weight · y + bias`, one value per bias (PopSAN's population decoder, which its
    /// authors ran on Loihi's embedded cores).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub host_affine: Option<HostLinear>,
}

/// A host-side linear map `y ↦ W y + b`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HostLinear {
    /// `f32[outputs, inputs]`, row-major.
    pub weight: Vec<f32>,
    /// `f32[outputs]`.
    pub bias: Vec<f32>,
}

impl HostLinear {
    /// `W y + b`.
    pub fn apply(&self, y: &[f64]) -> Vec<f64> {
        let n_in = y.len();
        self.bias
            .iter()
            .zip(self.weight.chunks_exact(n_in.max(1)))
            .map(|(&b, row)| f64::from(b) + row.iter().zip(y).map(|(&w, &v)| f64::from(w) * v).sum::<f64>())
            .collect()
    }
}

/// Output decodings.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Decode {
    /// Non-spiking accumulators read by voltage probes (LOIHI.md §7.4):
    /// `y = (v_T − v_warmup) / (scale · (T − warmup))`.
    Voltage {
        /// Voltage per step per unit of output.
        scale: f64,
    },
    /// Spiking compartments read by spike counts (format version 3; spiking networks imported
    /// from NIR, whose last layer spikes): `y = (n_T − n_warmup) / (scale · (T − warmup))`,
    /// the spike rate per step over the window when `scale = 1`.
    Spikes {
        /// Spikes per step per unit of output.
        scale: f64,
    },
}

impl Decode {
    /// The decode scale, whichever the kind.
    pub fn scale(&self) -> f64 {
        match self {
            Decode::Voltage { scale } | Decode::Spikes { scale } => *scale,
        }
    }
}

/// How the output values become an action.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Head {
    /// One categorical choice: the argmax of the logits.
    Categorical {
        /// Number of actions.
        n: u32,
    },
    /// Independent categorical choices over consecutive groups of logits.
    MultiCategorical {
        /// Group sizes.
        sizes: Vec<u32>,
    },
    /// A continuous action: the outputs are the Gaussian mean.
    Continuous {
        /// Action dimension.
        dim: u32,
    },
}

impl Head {
    /// The head of independent categoricals with these numbers of choices (one group is
    /// [`Head::Categorical`]).
    pub fn categorical(sizes: &[u32]) -> Head {
        match sizes {
            [n] => Head::Categorical { n: *n },
            _ => Head::MultiCategorical { sizes: sizes.to_vec() },
        }
    }

    /// The group sizes of a categorical head (one entry for [`Head::Categorical`]); `None`
    /// for a continuous head.
    pub fn categorical_sizes(&self) -> Option<Vec<usize>> {
        match self {
            Head::Categorical { n } => Some(vec![*n as usize]),
            Head::MultiCategorical { sizes } => Some(sizes.iter().map(|&n| n as usize).collect()),
            Head::Continuous { .. } => None,
        }
    }

    /// Output values the head reads (logits, or the Gaussian means).
    pub fn n_outputs(&self) -> usize {
        match self {
            Head::Continuous { dim } => *dim as usize,
            _ => self.categorical_sizes().map_or(0, |s| s.iter().sum()),
        }
    }

    /// Values per action: one per categorical group, or the continuous dimension.
    pub fn action_dim(&self) -> usize {
        match self {
            Head::Continuous { dim } => *dim as usize,
            _ => self.categorical_sizes().map_or(0, |s| s.len()),
        }
    }

    /// The greedy action for `outputs` as the environments take it: each group's argmax as
    /// an index value, or the Gaussian mean, written into `action`.
    pub fn greedy<T: PartialOrd + Copy + Into<f64>>(&self, outputs: &[T], action: &mut [f32]) {
        match self.categorical_sizes() {
            Some(sizes) => {
                let mut start = 0;
                for (slot, n) in action.iter_mut().zip(sizes) {
                    *slot = argmax(&outputs[start..start + n]) as f32;
                    start += n;
                }
            }
            None => action.iter_mut().zip(outputs).for_each(|(a, &o)| *a = o.into() as f32),
        }
    }
}

/// The metadata form the trainer records in `s2act.head`: `categorical[5]`,
/// `categorical[5,5]`, `gaussian[2]`.
impl std::fmt::Display for Head {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Head::Continuous { dim } => write!(f, "gaussian[{dim}]"),
            _ => {
                let sizes = self.categorical_sizes().unwrap_or_default();
                let list: Vec<String> = sizes.iter().map(|n| n.to_string()).collect();
                write!(f, "categorical[{}]", list.join(","))
            }
        }
    }
}

/// Parses `categorical:5`, `multi_categorical:5,5`, `continuous:2` (the command line's form)
/// or the metadata form of [`Display`](std::fmt::Display) (`categorical[5]`, `gaussian[2]`).
impl std::str::FromStr for Head {
    type Err = String;

    fn from_str(s: &str) -> Result<Head, String> {
        let bad = || format!("head `{s}`: expected categorical:N, multi_categorical:N,M,... or continuous:D");
        let (kind, sizes) = match s.split_once(':') {
            Some(kv) => kv,
            None => s.strip_suffix(']').and_then(|t| t.split_once('[')).ok_or_else(bad)?,
        };
        let sizes: Vec<u32> = sizes
            .split(',')
            .map(|x| x.trim().parse::<u32>().map_err(|_| format!("head `{s}`: `{x}` is not a size")))
            .collect::<Result<_, _>>()?;
        match (kind, sizes.as_slice()) {
            ("categorical", [n]) => Ok(Head::Categorical { n: *n }),
            ("categorical" | "multi_categorical", v) if !v.is_empty() => {
                Ok(Head::MultiCategorical { sizes: v.to_vec() })
            }
            ("continuous" | "gaussian", [d]) => Ok(Head::Continuous { dim: *d }),
            _ => Err(bad()),
        }
    }
}

/// The greedy choice among `values`: the index of the largest, the lowest index on ties (0
/// for an empty slice; a NaN never wins). The one definition used by the runtime's heads, the
/// trainer's greedy actions and every report of argmax agreement.
pub fn argmax<T: PartialOrd>(values: &[T]) -> usize {
    let mut best = 0;
    for (i, v) in values.iter().enumerate() {
        if *v > values[best] {
            best = i;
        }
    }
    best
}

/// Why a program cannot be used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum ProgramError {
    /// Bad input: the file is not a program JSON file.
    #[error("not a valid program file: {0}")]
    Json(String),
    /// Bad input: the file was written by a format this build does not read.
    #[error(
        "program format version {found} is not supported (this build reads versions {OLDEST_FORMAT_VERSION} to {supported})"
    )]
    Version {
        /// The file's version.
        found: u32,
        /// The newest version this build reads.
        supported: u32,
    },
    /// Bad input: the program breaks indices or hardware limits; every problem is listed.
    #[error("the program is invalid ({} problem(s)):\n{}", .0.len(), .0.iter().map(|p| format!("  {p}")).collect::<Vec<_>>().join("\n"))]
    Invalid(Vec<String>),
}

impl Program {
    /// Parses a program from JSON and validates it.
    pub fn from_json(text: &str) -> Result<Program, ProgramError> {
        #[derive(Deserialize)]
        struct VersionOnly {
            format_version: u32,
        }
        let version: VersionOnly = serde_json::from_str(text).map_err(|e| ProgramError::Json(e.to_string()))?;
        if !(OLDEST_FORMAT_VERSION..=FORMAT_VERSION).contains(&version.format_version) {
            return Err(ProgramError::Version { found: version.format_version, supported: FORMAT_VERSION });
        }
        let program: Program = serde_json::from_str(text).map_err(|e| ProgramError::Json(e.to_string()))?;
        program.validate()?;
        Ok(program)
    }

    /// The program as pretty JSON.
    pub fn to_json(&self) -> String {
        serde_json::to_string_pretty(self).expect("a program always serializes")
    }

    /// Checks every index and hardware limit; lists every problem found.
    pub fn validate(&self) -> Result<(), ProgramError> {
        let mut v = Validator { p: self, problems: Vec::new() };
        v.run();
        if v.problems.is_empty() { Ok(()) } else { Err(ProgramError::Invalid(v.problems)) }
    }

    /// The core with global id `id`, if the program uses it.
    pub fn core(&self, id: u32) -> Option<&Core> {
        self.cores.binary_search_by_key(&id, |c| c.id).ok().map(|i| &self.cores[i])
    }

    /// Synapse memory used on a core, in bits.
    pub fn synapse_bits(core: &Core) -> u64 {
        core.input_axons
            .iter()
            .map(|a| core.synapse_formats.get(usize::from(a.format)).map_or(0, |f| f.bits_per_axon(a.synapses.len())))
            .sum()
    }

    /// Per observation value, the bounds the host clamps it to before encoding (±∞ where the
    /// port has no clip), in port order.
    pub fn observation_clip(&self) -> Vec<(f32, f32)> {
        let mut clip = Vec::new();
        for port in &self.inputs {
            match &port.clip {
                Some(c) => clip.extend(c.low.iter().copied().zip(c.high.iter().copied())),
                None => clip.extend(std::iter::repeat_n((f32::NEG_INFINITY, f32::INFINITY), port.size as usize)),
            }
        }
        clip
    }

    /// Number of output values.
    pub fn n_outputs(&self) -> usize {
        self.outputs.iter().map(|o| o.host_affine.as_ref().map_or(o.targets.len(), |a| a.bias.len())).sum()
    }

    /// Number of observation values the inputs expect.
    pub fn n_inputs(&self) -> usize {
        self.inputs.iter().map(|i| i.size as usize).sum()
    }
}

struct Validator<'p> {
    p: &'p Program,
    problems: Vec<String>,
}

impl Validator<'_> {
    fn bad(&mut self, msg: String) {
        self.problems.push(msg);
    }

    fn run(&mut self) {
        let p = self.p;
        if p.timesteps == 0 {
            self.bad("timesteps must be at least 1".into());
        }
        if p.warmup >= p.timesteps.max(1) {
            self.bad(format!("warmup ({}) must be less than timesteps ({})", p.warmup, p.timesteps));
        }
        let b = &p.board;
        if b.chips_x == 0 || b.chips_y == 0 || b.tiles_x == 0 || b.tiles_y == 0 || b.cores_per_tile == 0 {
            self.bad(format!("board `{}` has a zero dimension", b.name));
            return;
        }
        let cores = [b.chips_y, b.tiles_x, b.tiles_y, b.cores_per_tile]
            .iter()
            .try_fold(b.chips_x, |n, &d| n.checked_mul(d))
            .filter(|&n| n < u32::MAX);
        if cores.is_none() {
            // Core ids are u32: a board with more cores than that cannot be addressed.
            self.bad(format!("board `{}` has more than 2^32 cores", b.name));
            return;
        }
        for w in p.cores.windows(2) {
            if w[0].id >= w[1].id {
                self.bad(format!(
                    "cores must be listed in increasing id order without repeats (core {} after {})",
                    w[1].id, w[0].id
                ));
            }
        }
        for core in &p.cores {
            self.core(core);
        }
        self.layers();
        self.io();
    }

    fn core(&mut self, c: &Core) {
        let p = self.p;
        let at = format!("core {}", c.id);
        if c.id >= p.board.n_cores() {
            self.bad(format!("{at}: the board `{}` has only {} cores", p.board.name, p.board.n_cores()));
        } else if c.location != p.board.locate(c.id) {
            self.bad(format!("{at}: location {:?} does not match the board's {:?}", c.location, p.board.locate(c.id)));
        }
        let count = |what: &str, n: usize, max: usize, v: &mut Self| {
            if n > max {
                v.bad(format!("{at}: {n} {what} exceed the per-core limit of {max} (LOIHI.md §3)"));
            }
        };
        count("compartments", c.compartments.len(), limits::COMPARTMENTS, self);
        count("input axons", c.input_axons.len(), limits::INPUT_AXONS, self);
        count("output axons", c.output_axons.len(), limits::OUTPUT_AXONS, self);
        count("threshold profiles", c.vth_profiles.len(), limits::VTH_PROFILES, self);
        count("compartment profiles", c.cx_profiles.len(), limits::CX_PROFILES, self);
        count("synapse formats", c.synapse_formats.len(), limits::SYNAPSE_FORMATS, self);
        let bits = Program::synapse_bits(c);
        if bits > limits::SYNAPSE_BITS {
            self.bad(format!(
                "{at}: synapse lists need {bits} bits, more than the {} bits of synapse memory",
                limits::SYNAPSE_BITS
            ));
        }
        // v is a 24-bit register: vmin = −(2^neg − 1) must fit it, so neg ≤ 23 (LOIHI.md §4.1).
        if c.neg_vm_limit > 23 || c.pos_vm_limit > 7 {
            self.bad(format!(
                "{at}: voltage limits neg {} / pos {} are outside 0..=23 / 0..=7",
                c.neg_vm_limit, c.pos_vm_limit
            ));
        }
        for (i, &vth) in c.vth_profiles.iter().enumerate() {
            if !(1..=131_071).contains(&vth) {
                self.bad(format!("{at}: threshold profile {i} has vth_mant {vth}, outside 1..=131071"));
            }
        }
        for (i, cx) in c.cx_profiles.iter().enumerate() {
            if cx.decay_u > 4095 || cx.decay_v > 4095 || !(1..=63).contains(&cx.refract_delay) {
                self.bad(format!(
                    "{at}: compartment profile {i} {cx:?} is outside decay 0..=4095, refract_delay 1..=63"
                ));
            }
        }
        for (i, f) in c.synapse_formats.iter().enumerate() {
            if !(-7..=7).contains(&f.wgt_exp) || ![1, 2, 3, 4, 5, 6, 8].contains(&f.weight_bits) {
                self.bad(format!("{at}: synapse format {i} has wgt_exp {} / weight_bits {}", f.wgt_exp, f.weight_bits));
            }
            if f.compression == Compression::Sparse && !(6..=12).contains(&f.idx_bits) {
                self.bad(format!("{at}: synapse format {i} has idx_bits {}, outside 6..=12", f.idx_bits));
            }
        }
        for (i, cx) in c.compartments.iter().enumerate() {
            if !(-4096..=4095).contains(&cx.bias_mant) || cx.bias_exp > 7 {
                self.bad(format!(
                    "{at}: compartment {i} bias {} << {} is outside the 13-bit mantissa / 0..=7 exponent",
                    cx.bias_mant, cx.bias_exp
                ));
            }
            if usize::from(cx.vth_profile) >= c.vth_profiles.len() || usize::from(cx.cx_profile) >= c.cx_profiles.len()
            {
                self.bad(format!(
                    "{at}: compartment {i} refers to profile vth {} / cx {} that does not exist",
                    cx.vth_profile, cx.cx_profile
                ));
            }
        }
        self.axons(c, &at);
    }

    fn axons(&mut self, c: &Core, at: &str) {
        let n_cx = c.compartments.len();
        for (i, a) in c.input_axons.iter().enumerate() {
            let Some(fmt) = c.synapse_formats.get(usize::from(a.format)) else {
                self.bad(format!("{at}: input axon {i} uses synapse format {} that does not exist", a.format));
                continue;
            };
            let (step, mant) = (fmt.mantissa_step(), a.synapses.mantissas());
            if fmt.inhibitory && (fmt.mixed_sign || self.p.format_version < 4) {
                self.bad(format!(
                    "{at}: synapse format {} is inhibitory, which needs an unsigned format and program format version 4",
                    a.format
                ));
            }
            let (lo, hi) = match (fmt.mixed_sign, fmt.inhibitory) {
                (true, _) => (-256, 255),
                (false, false) => (0, 255),
                (false, true) => (-255, 0),
            };
            if let Some(m) = mant.iter().find(|&&m| i32::from(m) < lo || i32::from(m) > hi || i32::from(m) % step != 0)
            {
                self.bad(format!("{at}: input axon {i} has mantissa {m}, not a multiple of {step} within {lo}..={hi}"));
            }
            match &a.synapses {
                SynapseList::Dense { base, wgt_mant } => {
                    if usize::from(*base) + wgt_mant.len() > n_cx {
                        self.bad(format!(
                            "{at}: input axon {i} targets compartments {base}..{} but the core has {n_cx}",
                            usize::from(*base) + wgt_mant.len()
                        ));
                    }
                }
                SynapseList::Sparse { targets, wgt_mant } => {
                    if targets.len() != wgt_mant.len() {
                        self.bad(format!(
                            "{at}: input axon {i} has {} targets but {} mantissas",
                            targets.len(),
                            wgt_mant.len()
                        ));
                    }
                    if let Some(t) = targets.iter().find(|&&t| usize::from(t) >= n_cx) {
                        self.bad(format!("{at}: input axon {i} targets compartment {t} but the core has {n_cx}"));
                    }
                }
            }
        }
        for (i, o) in c.output_axons.iter().enumerate() {
            if usize::from(o.source) >= n_cx {
                self.bad(format!("{at}: output axon {i} starts at compartment {} but the core has {n_cx}", o.source));
            }
            match self.p.core(o.dest_core) {
                None => self
                    .bad(format!("{at}: output axon {i} goes to core {}, which the program does not use", o.dest_core)),
                Some(d) if o.dest_axon as usize >= d.input_axons.len() => self.bad(format!(
                    "{at}: output axon {i} goes to input axon {} of core {}, which has {}",
                    o.dest_axon,
                    o.dest_core,
                    d.input_axons.len()
                )),
                Some(_) => {}
            }
        }
    }

    /// A port's `what` (its scale or gain) must be finite and positive.
    fn check_positive(&mut self, port: &InputPort, what: &str, v: f64) {
        if !(v.is_finite() && v > 0.0) {
            self.bad(format!("input `{}`: {what} {v} must be finite and positive", port.name));
        }
    }

    /// A port's `what` (a rate target or a spike channel) must read an existing value with
    /// sign ±1.
    fn check_value(&mut self, port: &InputPort, what: &str, index: u32, sign: i8) {
        if index >= port.size || !(sign == 1 || sign == -1) {
            self.bad(format!("input `{}`: {what} for value {index} (sign {sign}) is out of range", port.name));
        }
    }

    /// Every axon of `axons` exists.
    fn check_axons(&mut self, port: &InputPort, axons: &[AxonRef]) {
        for a in axons {
            match self.p.core(a.core) {
                None => self.bad(format!(
                    "input `{}` sends spikes to core {}, which the program does not use",
                    port.name, a.core
                )),
                Some(c) if a.axon as usize >= c.input_axons.len() => self.bad(format!(
                    "input `{}` sends spikes to input axon {} of core {}, which has {}",
                    port.name,
                    a.axon,
                    a.core,
                    c.input_axons.len()
                )),
                Some(_) => {}
            }
        }
    }

    /// `feature` of a port needs format `version` or later.
    fn needs_version(&mut self, port: &InputPort, version: u32, feature: &str) {
        if self.p.format_version < version {
            self.bad(format!(
                "input `{}`: {feature} needs program format version {version}, the file says {}",
                port.name, self.p.format_version
            ));
        }
    }

    /// `feature` of a port is a format version 2 layout.
    fn needs_version_2(&mut self, port: &InputPort, feature: &str) {
        if self.p.format_version < 2 {
            self.bad(format!(
                "input `{}`: {feature} needs program format version 2, the file says {}",
                port.name, self.p.format_version
            ));
        }
    }

    fn check_ref(&mut self, what: &str, r: CompartmentRef) {
        match self.p.core(r.core) {
            None => self.bad(format!("{what} refers to core {}, which the program does not use", r.core)),
            Some(c) if usize::from(r.compartment) >= c.compartments.len() => self.bad(format!(
                "{what} refers to compartment {} of core {}, which has {}",
                r.compartment,
                r.core,
                c.compartments.len()
            )),
            Some(_) => {}
        }
    }

    fn layers(&mut self) {
        let mut names = std::collections::BTreeSet::new();
        let mut owner: std::collections::HashMap<CompartmentRef, &str> = std::collections::HashMap::new();
        for l in &self.p.layers {
            for part in &l.parts {
                for k in 0..part.len {
                    let r = CompartmentRef { core: part.core, compartment: part.first_compartment.saturating_add(k) };
                    if let Some(first) = owner.insert(r, &l.name) {
                        self.bad(format!(
                            "layer `{}` and layer `{first}` both claim compartment {} of core {}",
                            l.name, r.compartment, r.core
                        ));
                        break;
                    }
                }
            }
        }
        for l in &self.p.layers {
            if !names.insert(l.name.as_str()) {
                self.bad(format!("layer name `{}` is used twice", l.name));
            }
            let mut next = 0u32;
            for part in &l.parts {
                if part.offset != next {
                    self.bad(format!(
                        "layer `{}`: parts must cover the layer in order (a part starts at {} instead of {next})",
                        l.name, part.offset
                    ));
                }
                next = part.offset.saturating_add(u32::from(part.len));
                if part.len > 0 {
                    let last = part.first_compartment.saturating_add(part.len - 1);
                    for compartment in [part.first_compartment, last] {
                        self.check_ref(&format!("layer `{}`", l.name), CompartmentRef { core: part.core, compartment });
                    }
                }
            }
            if next != l.size {
                self.bad(format!("layer `{}`: parts cover {next} of {} neurons", l.name, l.size));
            }
        }
    }

    fn io(&mut self) {
        let p = self.p;
        if p.inputs.is_empty() {
            self.bad("the program has no input port".into());
        }
        for port in &p.inputs {
            if let Some(c) = &port.clip {
                let n = port.size as usize;
                let ordered = c.low.iter().zip(&c.high).all(|(l, h)| l.is_finite() && h.is_finite() && l <= h);
                if c.low.len() != n || c.high.len() != n || !ordered {
                    self.bad(format!("input `{}`: the clip needs {n} finite bounds with low ≤ high", port.name));
                }
            }
            if let Some(scale) = &port.scale {
                self.needs_version_2(port, "a per-value input scale");
                if scale.len() != port.size as usize || scale.iter().any(|s| !(s.is_finite() && *s >= 0.0)) {
                    self.bad(format!(
                        "input `{}`: the scale needs {} finite factors, none negative",
                        port.name, port.size
                    ));
                }
            }
            match &port.encoding {
                InputEncoding::Rate { scale, targets } => {
                    self.check_positive(port, "scale", *scale);
                    for t in targets {
                        self.check_value(port, "target", t.index, t.sign);
                        self.check_ref(&format!("input `{}`", port.name), t.target);
                    }
                }
                InputEncoding::HostSpikes { gain, targets } => {
                    self.needs_version_2(port, "host spike input");
                    self.check_positive(port, "gain", *gain);
                    for t in targets {
                        self.check_value(port, "channel", t.index, t.sign);
                        self.check_axons(port, &t.axons);
                    }
                }
                InputEncoding::Population { vth, channels, always, .. } => {
                    self.needs_version(port, 4, "the population encoder");
                    self.check_positive(port, "vth", *vth);
                    for c in channels {
                        self.check_value(port, "channel", c.index, 1);
                        if !(c.mu.is_finite() && c.sigma.is_finite() && c.sigma > 0.0) {
                            self.bad(format!(
                                "input `{}`: encoder neuron for value {} needs a finite center and a positive width, has μ = {}, σ = {}",
                                port.name, c.index, c.mu, c.sigma
                            ));
                        }
                        self.check_axons(port, &c.axons);
                    }
                    self.check_axons(port, always);
                }
                InputEncoding::HostAffine { scale, weight, bias, targets } => {
                    self.check_positive(port, "scale", *scale);
                    if weight.len() != targets.len() * port.size as usize || bias.len() != targets.len() {
                        self.bad(format!(
                            "input `{}`: weight/bias sizes do not match {} targets × {} values",
                            port.name,
                            targets.len(),
                            port.size
                        ));
                    }
                    if let Some(i) = weight.iter().chain(bias.iter()).position(|x| !x.is_finite()) {
                        self.bad(format!(
                            "input `{}`: host weight or bias value {i} is not a finite number",
                            port.name
                        ));
                    }
                    for &t in targets {
                        self.check_ref(&format!("input `{}`", port.name), t);
                    }
                }
            }
        }
        for probe in &p.outputs {
            let scale = probe.decode.scale();
            if matches!(probe.decode, Decode::Spikes { .. }) && self.p.format_version < 3 {
                self.bad(format!(
                    "output `{}`: spike-count decoding needs program format version 3, the file says {}",
                    probe.name, self.p.format_version
                ));
            }
            if !(scale.is_finite() && scale != 0.0) {
                self.bad(format!("output `{}`: decode scale {scale} must be finite and non-zero", probe.name));
            }
            for &t in &probe.targets {
                self.check_ref(&format!("output `{}`", probe.name), t);
            }
            if let Some(a) = &probe.host_affine {
                if self.p.format_version < 4 {
                    self.bad(format!(
                        "output `{}`: a host decoder needs program format version 4, the file says {}",
                        probe.name, self.p.format_version
                    ));
                }
                if a.weight.len() != a.bias.len() * probe.targets.len() {
                    self.bad(format!(
                        "output `{}`: the host decoder's weight has {} values, expected {} outputs × {} probes",
                        probe.name,
                        a.weight.len(),
                        a.bias.len(),
                        probe.targets.len()
                    ));
                }
                if let Some(i) = a.weight.iter().chain(&a.bias).position(|x| !x.is_finite()) {
                    self.bad(format!("output `{}`: host decoder value {i} is not a finite number", probe.name));
                }
            }
        }
        let n_out = p.n_outputs() as u64;
        // In u64, so sizes read from a file cannot overflow the sum (fuzz find).
        let head_size: u64 = match &p.head {
            Head::Categorical { n } => u64::from(*n),
            Head::MultiCategorical { sizes } => sizes.iter().map(|&s| u64::from(s)).sum(),
            Head::Continuous { dim } => u64::from(*dim),
        };
        if head_size != n_out {
            self.bad(format!("the head expects {head_size} output values but the probes give {n_out}"));
        }
    }
}

impl fmt::Display for Route {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{} E-W + {} N-S hops, {} chip crossing(s)", self.hops_ew, self.hops_ns, self.chip_crossings)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bits_per_axon_matches_loihi_md_examples() {
        let f = SynapseFormat::dense(0);
        assert_eq!(f.bits_per_axon(64), 576);
        assert_eq!(64 * f.bits_per_axon(64), 36_864);
        assert_eq!(f.bits_per_axon(1024), 9_216);
        assert_eq!(limits::SYNAPSE_BITS / f.bits_per_axon(1024), 113);
        assert_eq!(f.mantissa_step(), 2);
    }

    #[test]
    fn board_geometry_follows_the_8_by_4_tile_grid() {
        let b = Board::preset("kapoho-bay").unwrap();
        assert_eq!((b.n_chips(), b.cores_per_chip(), b.n_cores()), (2, 128, 256));
        assert_eq!(b.locate(0), CoreLocation { chip: 0, tile_x: 0, tile_y: 0, core_in_tile: 0 });
        assert_eq!(b.locate(5), CoreLocation { chip: 0, tile_x: 1, tile_y: 0, core_in_tile: 1 });
        assert_eq!(b.locate(127), CoreLocation { chip: 0, tile_x: 7, tile_y: 3, core_in_tile: 3 });
        assert_eq!(b.locate(128), CoreLocation { chip: 1, tile_x: 8, tile_y: 0, core_in_tile: 0 });
        let r = b.route(0, 128 + 4 * 9);
        assert_eq!((r.hops_ew, r.hops_ns, r.chip_crossings), (9, 1, 1));
        assert!(b.route(0, 3).same_tile);
    }
}
