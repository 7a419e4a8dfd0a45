//! Synthetic programs, **a test and benchmark utility**: valid [`Program`]s built directly
//! from integer layer specifications, and a seeded generator of random ones.
//!
//! This is not the compiler. It places feed-forward stacks of dense layers with the simplest
//! rules that respect the per-core limits (LOIHI.md §3.5: one layer per core, a layer split
//! sequentially into equal parts when compartments, input axons, output axons or synapse
//! memory demand it); the real partitioner and quantizer live in `s2act-compiler`.
//!
//! A network is an input stage ([`Input`]), spiking dense layers ([`DenseLayer`]) and an
//! optional non-spiking accumulator readout ([`Readout`], LOIHI.md §7.4). Weights are given
//! as mantissas, source-major: `wgt_mant[i * size + j]` is the synapse from neuron `i` of the
//! previous stage to neuron `j`, which is how synapse lists store them.

use std::collections::BTreeMap;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::program::{
    Board, Compartment, CompartmentRef, Core, CxProfile, Decode, Head, InputAxon, InputEncoding, InputPort, Layer,
    LayerPart, OutputAxon, OutputProbe, Program, Provenance, RateTarget, SynapseFormat, SynapseList, limits,
};

/// Neuron parameters shared by a layer (one profile per core, LOIHI.md §3.2).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Neurons {
    /// Threshold mantissa (vth = mant << 6).
    pub vth_mant: u32,
    /// Decays and refractory delay.
    pub profile: CxProfile,
    /// vmin = −2^neg + 1 (0 when 0).
    pub neg_vm_limit: u8,
    /// vmax = 2^(9 + 2·pos) − 1.
    pub pos_vm_limit: u8,
}

impl Neurons {
    /// Integrate-and-fire without leak, no refractory period, `v ∈ [0, 2^23 − 1]`: the rate
    /// neuron of an S2Act layer (LOIHI.md §4.5).
    pub fn relu(vth_mant: u32) -> Neurons {
        Neurons {
            vth_mant,
            profile: CxProfile { decay_u: 4095, decay_v: 0, refract_delay: 1 },
            neg_vm_limit: 0,
            pos_vm_limit: 7,
        }
    }
}

/// A spiking dense layer.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    /// Layer name.
    pub name: String,
    /// Neurons.
    pub size: usize,
    /// `[n_in × size]` weight mantissas, source-major (empty for the first layer of a
    /// [`Input::HostAffine`] network, which has no synapses).
    pub wgt_mant: Vec<i16>,
    /// The weight exponent of the layer's synapse format.
    pub wgt_exp: i8,
    /// Per-neuron bias mantissas (the host overwrites them for the first layer of a
    /// [`Input::HostAffine`] network).
    pub bias_mant: Vec<i32>,
    /// The bias exponent of every neuron.
    pub bias_exp: u8,
    /// Neuron parameters.
    pub neurons: Neurons,
}

/// How observations enter.
#[derive(Clone, Debug, PartialEq)]
pub enum Input {
    /// The host computes `J = W x + b` and writes `round(scale · J)` into the first layer's
    /// biases (LOIHI.md §7.1, the compiler's default).
    HostAffine {
        /// `f32[first_layer.size × n_inputs]`, row-major.
        weight: Vec<f32>,
        /// `f32[first_layer.size]`.
        bias: Vec<f32>,
        /// Integer bias per unit of current.
        scale: f64,
    },
    /// One spiking input compartment per value (two with `on_off`: the positive and the
    /// negative part) whose bias is `round(scale · max(±x, 0))`; they feed the first layer.
    Rate {
        /// Integer bias per unit of observation.
        scale: f64,
        /// Signed inputs as on/off pairs.
        on_off: bool,
        /// The input neurons.
        neurons: Neurons,
    },
}

/// A non-spiking accumulator readout on its own core(s) (LOIHI.md §7.4).
#[derive(Clone, Debug, PartialEq)]
pub struct Readout {
    /// Layer name.
    pub name: String,
    /// Outputs.
    pub size: usize,
    /// `[n_last × size]` mantissas, source-major.
    pub wgt_mant: Vec<i16>,
    /// The weight exponent.
    pub wgt_exp: i8,
    /// Per-output bias mantissas (added every step).
    pub bias_mant: Vec<i32>,
    /// The bias exponent.
    pub bias_exp: u8,
    /// Decode scale: `y = Δv / (scale · steps)`.
    pub scale: f64,
}

/// A whole synthetic network.
#[derive(Clone, Debug, PartialEq)]
pub struct NetworkSpec {
    /// Name (recorded in the provenance).
    pub name: String,
    /// Observation length.
    pub n_inputs: usize,
    /// The input stage.
    pub input: Input,
    /// Spiking layers, in order.
    pub layers: Vec<DenseLayer>,
    /// The readout, if any.
    pub readout: Option<Readout>,
    /// The head; `None` means `Continuous` over the readout (or over nothing).
    pub head: Option<Head>,
    /// Time steps per inference.
    pub timesteps: u32,
    /// Steps that decoding ignores.
    pub warmup: u32,
    /// The board.
    pub board: Board,
}

/// Why a network could not be built.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SynthError {
    /// Bad input: a size in the specification does not match.
    #[error("{0}")]
    Shape(String),
    /// Bad input: the network does not fit the board or a per-core limit.
    #[error("{0}")]
    Placement(String),
    /// Bad input: the assembled program breaks a hardware limit (e.g. a mantissa that is not a
    /// multiple of the format's precision step).
    #[error(transparent)]
    Program(#[from] s2act_ir::ProgramError),
}

/// One population to place: sizes, incoming synapses and neuron parameters.
struct Stage<'a> {
    name: &'a str,
    role: &'static str,
    size: usize,
    n_src: usize,
    wgt_mant: &'a [i16],
    wgt_exp: i8,
    bias_mant: Vec<i32>,
    bias_exp: u8,
    neurons: Neurons,
}

/// The readout's accumulator neurons: no leak, never fire, signed voltage (LOIHI.md §7.4).
pub const ACCUMULATOR: Neurons = Neurons {
    vth_mant: 131_071,
    profile: CxProfile { decay_u: 4095, decay_v: 0, refract_delay: 1 },
    neg_vm_limit: 23,
    pos_vm_limit: 7,
};

/// Builds and validates the program of `spec`.
pub fn build(spec: &NetworkSpec) -> Result<Program, SynthError> {
    let stages = stages(spec)?;
    let splits = split(&stages)?;
    let mut next_core = 0u32;
    let mut placed: Vec<Vec<(u32, usize, usize)>> = Vec::new(); // (core, offset, len) per part
    for (stage, &k) in stages.iter().zip(&splits) {
        let per = stage.size.div_ceil(k.max(1));
        let mut parts = Vec::new();
        let mut offset = 0;
        while offset < stage.size {
            let len = per.min(stage.size - offset);
            parts.push((next_core, offset, len));
            next_core += 1;
            offset += len;
        }
        placed.push(parts);
    }
    if next_core > spec.board.n_cores() {
        return Err(SynthError::Placement(format!(
            "the network needs {next_core} cores but the board `{}` has {}",
            spec.board.name,
            spec.board.n_cores()
        )));
    }
    let mut cores = Vec::new();
    for (si, stage) in stages.iter().enumerate() {
        for &(core_id, offset, len) in &placed[si] {
            cores.push(core(spec, stage, core_id, offset, len, placed.get(si + 1)));
        }
    }
    let layers = stages
        .iter()
        .zip(&placed)
        .map(|(stage, parts)| Layer {
            name: stage.name.to_string(),
            onnx_name: None,
            role: stage.role.to_string(),
            size: stage.size as u32,
            parts: parts
                .iter()
                .map(|&(core, offset, len)| LayerPart {
                    core,
                    first_compartment: 0,
                    len: len as u16,
                    offset: offset as u32,
                })
                .collect(),
        })
        .collect();
    let program = Program {
        // Version 3 holds everything a synthetic network uses (no population encoder or host decoder).
        format_version: 3,
        provenance: Provenance {
            model_sha256: String::new(),
            model_name: spec.name.clone(),
            compiler: "s2act_runtime::synth (test utility)".into(),
            options: BTreeMap::new(),
        },
        board: spec.board.clone(),
        timesteps: spec.timesteps,
        warmup: spec.warmup,
        cores,
        layers,
        inputs: vec![input_port(spec, &placed[0])],
        outputs: output_probe(spec, placed.last().filter(|_| spec.readout.is_some())),
        head: spec.head.clone().unwrap_or(Head::Continuous { dim: spec.readout.as_ref().map_or(0, |r| r.size as u32) }),
    };
    program.validate()?;
    Ok(program)
}

/// The populations to place, in order, with their sizes checked.
fn stages(spec: &NetworkSpec) -> Result<Vec<Stage<'_>>, SynthError> {
    let mut stages = Vec::new();
    let mut n_prev = 0;
    if let Input::Rate { on_off, neurons, .. } = &spec.input {
        let size = spec.n_inputs * if *on_off { 2 } else { 1 };
        stages.push(Stage {
            name: "input",
            role: "encoder",
            size,
            n_src: 0,
            wgt_mant: &[],
            wgt_exp: 0,
            bias_mant: vec![0; size],
            bias_exp: 0,
            neurons: *neurons,
        });
        n_prev = size;
    }
    if spec.layers.is_empty() {
        return Err(SynthError::Shape("a network needs at least one spiking layer".into()));
    }
    for l in &spec.layers {
        if l.wgt_mant.len() != n_prev * l.size || l.bias_mant.len() != l.size || l.size == 0 {
            return Err(SynthError::Shape(format!(
                "layer `{}`: {} weights and {} biases for {n_prev} inputs and {} neurons",
                l.name,
                l.wgt_mant.len(),
                l.bias_mant.len(),
                l.size
            )));
        }
        stages.push(Stage {
            name: &l.name,
            role: "hidden",
            size: l.size,
            n_src: n_prev,
            wgt_mant: &l.wgt_mant,
            wgt_exp: l.wgt_exp,
            bias_mant: l.bias_mant.clone(),
            bias_exp: l.bias_exp,
            neurons: l.neurons,
        });
        n_prev = l.size;
    }
    if let Some(r) = &spec.readout {
        if r.wgt_mant.len() != n_prev * r.size || r.bias_mant.len() != r.size || r.size == 0 {
            return Err(SynthError::Shape(format!("readout `{}`: sizes do not match", r.name)));
        }
        stages.push(Stage {
            name: &r.name,
            role: "readout",
            size: r.size,
            n_src: n_prev,
            wgt_mant: &r.wgt_mant,
            wgt_exp: r.wgt_exp,
            bias_mant: r.bias_mant.clone(),
            bias_exp: r.bias_exp,
            neurons: ACCUMULATOR,
        });
    }
    if let Input::HostAffine { weight, bias, .. } = &spec.input {
        let first = &spec.layers[0];
        if weight.len() != first.size * spec.n_inputs || bias.len() != first.size {
            return Err(SynthError::Shape("host affine input: sizes do not match the first layer".into()));
        }
    }
    Ok(stages)
}

/// The number of equal parts of every stage (LOIHI.md §3.5's rules).
fn split(stages: &[Stage]) -> Result<Vec<usize>, SynthError> {
    let mut k: Vec<usize> = Vec::with_capacity(stages.len());
    for s in stages {
        if s.n_src > limits::INPUT_AXONS {
            return Err(SynthError::Placement(format!(
                "layer `{}` has {} inputs, more than the {} input axons of a core",
                s.name,
                s.n_src,
                limits::INPUT_AXONS
            )));
        }
        let fits = |parts: usize| {
            let per = s.size.div_ceil(parts);
            per <= limits::COMPARTMENTS
                && s.n_src as u64 * SynapseFormat::dense(s.wgt_exp).bits_per_axon(per) <= limits::SYNAPSE_BITS
        };
        let parts = (1..=s.size).find(|&p| fits(p)).ok_or_else(|| {
            SynthError::Placement(format!("layer `{}` does not fit synapse memory even one neuron per core", s.name))
        })?;
        k.push(parts);
    }
    // Each neuron sends one output axon to every part of the next stage.
    for i in (0..stages.len().saturating_sub(1)).rev() {
        let fan = k[i + 1];
        if fan > limits::OUTPUT_AXONS {
            return Err(SynthError::Placement(format!("layer `{}` is split too finely", stages[i + 1].name)));
        }
        while stages[i].size.div_ceil(k[i]) * fan > limits::OUTPUT_AXONS {
            k[i] += 1;
        }
    }
    Ok(k)
}

/// One core holding neurons `offset..offset + len` of `stage`.
fn core(
    spec: &NetworkSpec,
    stage: &Stage,
    id: u32,
    offset: usize,
    len: usize,
    next: Option<&Vec<(u32, usize, usize)>>,
) -> Core {
    let n = stage.neurons;
    let compartments = (0..len)
        .map(|j| Compartment {
            bias_mant: stage.bias_mant[offset + j],
            bias_exp: stage.bias_exp,
            vth_profile: 0,
            cx_profile: 0,
        })
        .collect();
    let input_axons = (0..stage.n_src)
        .map(|i| InputAxon {
            format: 0,
            synapses: SynapseList::Dense {
                base: 0,
                wgt_mant: stage.wgt_mant[i * stage.size + offset..i * stage.size + offset + len].to_vec(),
            },
        })
        .collect();
    let mut output_axons = Vec::new();
    for cx in 0..len {
        for &(dest_core, _, _) in next.into_iter().flatten() {
            output_axons.push(OutputAxon { source: cx as u16, dest_core, dest_axon: (offset + cx) as u32 });
        }
    }
    Core {
        id,
        location: spec.board.locate(id),
        neg_vm_limit: n.neg_vm_limit,
        pos_vm_limit: n.pos_vm_limit,
        vth_profiles: vec![n.vth_mant],
        cx_profiles: vec![n.profile],
        synapse_formats: if stage.n_src > 0 { vec![SynapseFormat::dense(stage.wgt_exp)] } else { vec![] },
        compartments,
        input_axons,
        output_axons,
    }
}

fn compartments(parts: &[(u32, usize, usize)]) -> Vec<CompartmentRef> {
    parts
        .iter()
        .flat_map(|&(core, _, len)| (0..len).map(move |cx| CompartmentRef { core, compartment: cx as u16 }))
        .collect()
}

fn input_port(spec: &NetworkSpec, first: &[(u32, usize, usize)]) -> InputPort {
    let targets = compartments(first);
    let encoding = match &spec.input {
        Input::HostAffine { weight, bias, scale } => {
            InputEncoding::HostAffine { scale: *scale, weight: weight.clone(), bias: bias.clone(), targets }
        }
        Input::Rate { scale, on_off, .. } => {
            let signs: &[i8] = if *on_off { &[1, -1] } else { &[1] };
            InputEncoding::Rate {
                scale: *scale,
                targets: targets
                    .into_iter()
                    .enumerate()
                    .map(|(k, target)| RateTarget {
                        index: (k / signs.len()) as u32,
                        sign: signs[k % signs.len()],
                        target,
                    })
                    .collect(),
            }
        }
    };
    InputPort { name: "observation".into(), size: spec.n_inputs as u32, encoding, clip: None, scale: None }
}

fn output_probe(spec: &NetworkSpec, readout: Option<&Vec<(u32, usize, usize)>>) -> Vec<OutputProbe> {
    match (&spec.readout, readout) {
        (Some(r), Some(parts)) => vec![OutputProbe {
            name: "output".into(),
            targets: compartments(parts),
            decode: Decode::Voltage { scale: r.scale },
            host_affine: None,
        }],
        _ => Vec::new(),
    }
}

/// Options of the random network generator.
#[derive(Clone, Debug, PartialEq)]
pub struct RandomOptions {
    /// Observation length.
    pub n_inputs: usize,
    /// Spiking layer sizes.
    pub hidden: Vec<usize>,
    /// Readout size (0: none).
    pub n_outputs: usize,
    /// Rate-encoded input layer instead of a host affine first layer.
    pub rate_input: bool,
    /// Draw parameters that drive registers into their limits (q and u wrap, v clips).
    pub stress: bool,
    /// Time steps per inference.
    pub timesteps: u32,
    /// The board.
    pub board: Board,
}

impl RandomOptions {
    /// A feed-forward network `n_inputs → hidden… → n_outputs` with a host affine input, on a
    /// Kapoho Bay, 64 steps.
    pub fn mlp(n_inputs: usize, hidden: &[usize], n_outputs: usize) -> RandomOptions {
        RandomOptions {
            n_inputs,
            hidden: hidden.to_vec(),
            n_outputs,
            rate_input: false,
            stress: false,
            timesteps: 64,
            board: Board::preset("kapoho-bay").expect("a preset"),
        }
    }
}

/// An even mantissa in −254..=254 whose magnitude is below `max`: 8-bit mixed-sign weights
/// (LOIHI.md §5), sparse-ish around zero.
fn mantissa(rng: &mut ChaCha8Rng, max: i16) -> i16 {
    let m: i16 = rng.random_range(-max / 2..=max / 2);
    m * 2
}

/// A seeded random network (ChaCha8, identical on every platform).
///
/// Weights are even mantissas (8-bit mixed sign); the exponent of each layer is chosen so
/// that a typical neuron sees a few threshold-crossings per few steps. With `stress`, layers
/// draw extreme exponents, long current decays, small `vmax` or negative `vmin`, so that the
/// counters see wraps and clips.
pub fn random_network(seed: u64, opts: &RandomOptions) -> NetworkSpec {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut layers = Vec::new();
    let mut n_prev = if opts.rate_input { opts.n_inputs * 2 } else { 0 };
    for (i, &size) in opts.hidden.iter().enumerate() {
        let neurons = random_neurons(&mut rng, opts.stress);
        let vth = i64::from(neurons.vth_mant) << 6;
        // Aim the summed input of a fully active source layer at a few thresholds.
        let wgt_exp: i8 = if opts.stress && rng.random_bool(0.3) {
            rng.random_range(4..=7)
        } else {
            let fan = n_prev.max(1) as f64;
            let target = vth as f64 * rng.random_range(0.6..3.0) / fan.sqrt();
            (target / (64.0 * 100.0)).log2().round().clamp(-1.0, 7.0) as i8
        };
        let wgt_mant = (0..n_prev * size).map(|_| mantissa(&mut rng, 254)).collect();
        let bias_exp: u8 = rng.random_range(0..=7);
        let bias_top = ((vth / 8) >> bias_exp).clamp(1, 4095) as i32;
        let bias_mant = (0..size).map(|_| rng.random_range(-bias_top / 2..=bias_top)).collect();
        layers.push(DenseLayer { name: format!("hidden{i}"), size, wgt_mant, wgt_exp, bias_mant, bias_exp, neurons });
        n_prev = size;
    }
    let input = if opts.rate_input {
        Input::Rate {
            scale: rng.random_range(200.0..4000.0),
            on_off: true,
            neurons: Neurons::relu(rng.random_range(40..400)),
        }
    } else {
        let first = opts.hidden[0];
        let vth = f64::from(layers[0].neurons.vth_mant) * 64.0;
        Input::HostAffine {
            weight: (0..first * opts.n_inputs).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
            bias: (0..first).map(|_| rng.random_range(-0.2f32..0.5)).collect(),
            scale: vth * rng.random_range(0.05..0.5),
        }
    };
    let readout = (opts.n_outputs > 0).then(|| {
        let wgt_exp = 0;
        Readout {
            name: "readout".into(),
            size: opts.n_outputs,
            wgt_mant: (0..n_prev * opts.n_outputs).map(|_| mantissa(&mut rng, 254)).collect(),
            wgt_exp,
            bias_mant: (0..opts.n_outputs).map(|_| rng.random_range(-64..=64)).collect(),
            bias_exp: 0,
            scale: 64.0 * 127.0,
        }
    });
    NetworkSpec {
        name: format!("random-{seed}"),
        n_inputs: opts.n_inputs,
        input,
        layers,
        head: (opts.n_outputs > 0).then_some(Head::Categorical { n: opts.n_outputs as u32 }),
        readout,
        timesteps: opts.timesteps,
        warmup: 0,
        board: opts.board.clone(),
    }
}

fn random_neurons(rng: &mut ChaCha8Rng, stress: bool) -> Neurons {
    let mut n = Neurons {
        vth_mant: rng.random_range(50..2000),
        profile: CxProfile {
            decay_u: *[4095u16, 4095, 2048, 1023, 256].get(rng.random_range(0..5)).expect("in range"),
            decay_v: *[0u16, 0, 16, 200, 410, 1024].get(rng.random_range(0..6)).expect("in range"),
            refract_delay: rng.random_range(1..=4),
        },
        neg_vm_limit: 0,
        pos_vm_limit: 7,
    };
    if stress {
        match rng.random_range(0..4) {
            // Long current integration: u runs into its 24-bit register.
            0 => {
                n.profile.decay_u = rng.random_range(0..4);
                n.vth_mant = 131_071;
            }
            // A small vmax below the threshold: v clips and the layer may never fire.
            1 => n.pos_vm_limit = rng.random_range(0..=5),
            // A negative vmin: inhibition clips at vmin.
            2 => n.neg_vm_limit = rng.random_range(8..=16),
            _ => n.vth_mant = rng.random_range(20_000..131_071),
        }
    }
    n
}

/// One compartment on one core driven by host-injected spikes: input axon `i` has one
/// synapse onto the compartment with `axons[i] = (wgt_mant, wgt_exp)`. The program's input
/// port is empty (the format has no port for host spike trains, so spikes go in through
/// [`Simulator::inject_spike`](crate::Simulator::inject_spike)). For golden traces and
/// register corner cases.
pub fn single_compartment(neurons: Neurons, bias_mant: i32, bias_exp: u8, axons: &[(i16, i8)]) -> Program {
    let board = Board::preset("loihi-1chip").expect("a preset");
    let mut formats: Vec<SynapseFormat> = Vec::new();
    let input_axons = axons
        .iter()
        .map(|&(mant, exp)| {
            let f = SynapseFormat::dense(exp);
            let index = formats.iter().position(|g| *g == f).unwrap_or_else(|| {
                formats.push(f);
                formats.len() - 1
            });
            InputAxon { format: index as u8, synapses: SynapseList::Dense { base: 0, wgt_mant: vec![mant] } }
        })
        .collect();
    let core = Core {
        id: 0,
        location: board.locate(0),
        neg_vm_limit: neurons.neg_vm_limit,
        pos_vm_limit: neurons.pos_vm_limit,
        vth_profiles: vec![neurons.vth_mant],
        cx_profiles: vec![neurons.profile],
        synapse_formats: formats,
        compartments: vec![Compartment { bias_mant, bias_exp, vth_profile: 0, cx_profile: 0 }],
        input_axons,
        output_axons: Vec::new(),
    };
    Program {
        // Version 3 holds everything a synthetic network uses (no population encoder or host decoder).
        format_version: 3,
        provenance: Provenance {
            model_sha256: String::new(),
            model_name: "single-compartment".into(),
            compiler: "s2act_runtime::synth (test utility)".into(),
            options: BTreeMap::new(),
        },
        board,
        timesteps: 1,
        warmup: 0,
        cores: vec![core],
        layers: vec![Layer {
            name: "cx".into(),
            onnx_name: None,
            role: "hidden".into(),
            size: 1,
            parts: vec![LayerPart { core: 0, first_compartment: 0, len: 1, offset: 0 }],
        }],
        inputs: vec![InputPort {
            name: "none".into(),
            size: 0,
            encoding: InputEncoding::HostAffine { scale: 1.0, weight: vec![], bias: vec![], targets: vec![] },
            clip: None,
            scale: None,
        }],
        outputs: Vec::new(),
        head: Head::Continuous { dim: 0 },
    }
}

/// `n` seeded random observations of `dim` values, each uniform in [0, 1) (ChaCha8): the
/// inputs of `s2act run --random` and of the benchmarks.
pub fn random_observations(seed: u64, n: usize, dim: usize) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| (0..dim).map(|_| rng.random_range(0.0f32..1.0)).collect()).collect()
}
