//! `partition`: splits each population into parts that fit one core.
//!
//! nengo-loihi's rule (LOIHI.md §3.5): a population is split sequentially into equal parts,
//! as few as satisfy every per-core limit for a part alone — compartments, input and output
//! axons, and synapse memory with the exact bits-per-axon cost of the dense 8-bit format
//! (§3.3). A part's output axons depend on how the next layer is split, so the split is
//! repeated until it is stable. Placement may later share cores between small parts.

use s2act_ir::program::{SynapseFormat, limits};
use s2act_ir::{Graph, LifInput, LifLayer, NodeId, Op, Part, Phase, Synapses};
use serde::Serialize;

use crate::passes::{Changed, Pass, PassContext, PassError};

/// The two formats of a sign-split layer: 8-bit excitatory and inhibitory weights, dense
/// lists (each presynaptic neuron reaches the layer through one axon of each).
pub fn split_formats(wgt_exp: i8) -> [SynapseFormat; 2] {
    let unsigned = SynapseFormat { mixed_sign: false, ..SynapseFormat::dense(wgt_exp) };
    [unsigned, SynapseFormat { inhibitory: true, ..unsigned }]
}

/// Whether a layer's synapses are sign-split (`Synapses::sign_split`).
pub fn is_sign_split(layer: &LifLayer) -> bool {
    matches!(&layer.input, LifInput::Synapses(s) if s.sign_split)
}

/// Which share of each mantissa a synapse group carries.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Share {
    /// The whole mantissa (one mixed-sign group).
    All,
    /// The positive part of the coarse share (the whole mantissa without fine bits).
    Excitatory,
    /// The negative part of the coarse share.
    Inhibitory,
    /// The fine share: the low `fine_bits` bits, never negative.
    Fine,
}

impl Share {
    /// The mantissa this group delivers for the layer's mantissa `mant`; the groups' weights
    /// add up to `mant · 2^(6 + wgt_exp)`.
    pub fn of(self, mant: i32, fine_bits: u8) -> i32 {
        let (coarse, fine) = crate::quantize::fixed::split_fine(mant, fine_bits);
        match self {
            Share::All => mant,
            Share::Excitatory => coarse.max(0),
            Share::Inhibitory => coarse.min(0),
            Share::Fine => fine,
        }
    }
}

/// A layer's synapse groups: each source reaches the layer through one axon per group (the
/// emitter leaves out a source's axon when its group carries only zeros, except the first).
/// One mixed-sign group; for a sign-split layer an excitatory and an inhibitory one, and with
/// `fine_bits` the coarse pair at `wgt_exp + fine_bits` and an excitatory format for the low
/// bits at `wgt_exp`.
pub fn synapse_groups(s: &Synapses) -> Vec<(SynapseFormat, Share)> {
    if !s.sign_split {
        return vec![(SynapseFormat::dense(s.wgt_exp), Share::All)];
    }
    let [exc, inhib] = split_formats(s.wgt_exp + s.fine_bits as i8);
    let mut groups = vec![(exc, Share::Excitatory), (inhib, Share::Inhibitory)];
    if s.fine_bits > 0 {
        let [exc, _] = split_formats(s.wgt_exp);
        groups.push((exc, Share::Fine));
    }
    groups
}

/// Why a network does not fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PartitionError {
    /// Bad input: one layer cannot be split to fit a core.
    #[error("layer `{layer}` does not fit: {limit} needs {needed}, a core has {available}; try {suggestion}")]
    LayerTooLarge {
        /// The layer.
        layer: String,
        /// The limit hit.
        limit: &'static str,
        /// What the smallest possible part needs.
        needed: u64,
        /// What a core has.
        available: u64,
        /// What to try.
        suggestion: &'static str,
    },
}

/// One layer's share of the per-core budget, for a part of `m` compartments.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct PartCost {
    /// Compartments.
    pub compartments: u64,
    /// Input axons (one per presynaptic neuron).
    pub input_axons: u64,
    /// Output axons (one per compartment and destination core).
    pub output_axons: u64,
    /// Synapse memory bits.
    pub synapse_bits: u64,
}

/// Input axons a part of `layer` needs: one per presynaptic value and synapse group (two for
/// a sign-split layer, three with fine bits, at most).
pub fn fan_in_axons(layer: &LifLayer) -> u64 {
    match &layer.input {
        LifInput::Synapses(s) => layer.fan_in() as u64 * synapse_groups(s).len() as u64,
        LifInput::Observation { .. } | LifInput::HostSpikes { .. } | LifInput::HostAffine(_) => 0,
    }
}

/// The cost of a part of `m` compartments of `layer` whose outputs go to `next_parts` cores.
pub fn part_cost(layer: &LifLayer, m: u64, next_parts: u64) -> PartCost {
    let axons = fan_in_axons(layer);
    let bits = match &layer.input {
        LifInput::Synapses(s) => axons * SynapseFormat::dense(s.wgt_exp).bits_per_axon(m as usize),
        _ => 0,
    };
    PartCost { compartments: m, input_axons: axons, output_axons: m * next_parts, synapse_bits: bits }
}

/// Whether a population lives on the host (host spike channels): it takes no core.
pub fn is_on_host(layer: &LifLayer) -> bool {
    matches!(layer.input, LifInput::HostSpikes { .. })
}

/// The populations of a quantized graph in chain order.
pub fn layer_nodes(graph: &Graph) -> Vec<NodeId> {
    graph.topo_order().unwrap_or_default().into_iter().filter(|&n| matches!(graph[n].op, Op::Lif(_))).collect()
}

fn lif(graph: &Graph, n: NodeId) -> &LifLayer {
    match &graph[n].op {
        Op::Lif(l) => l,
        _ => unreachable!("a lif node"),
    }
}

fn name(graph: &Graph, n: NodeId) -> String {
    graph[n].name.clone().unwrap_or_else(|| n.to_string())
}

/// The smallest number of equal parts of `layer` that fits each per-core limit.
fn split(graph: &Graph, n: NodeId, next_parts: u64) -> Result<u64, PartitionError> {
    let layer = lif(graph, n);
    let size = layer.size as u64;
    let too_large = |limit, needed, available, suggestion| PartitionError::LayerTooLarge {
        layer: name(graph, n),
        limit,
        needed,
        available,
        suggestion,
    };
    let axons = fan_in_axons(layer);
    if axons > limits::INPUT_AXONS as u64 {
        return Err(too_large(
            "its fan-in (input axons)",
            axons,
            limits::INPUT_AXONS as u64,
            "a smaller previous layer; for the first layer, fewer inputs, --unsigned-inputs (no on/off pairs) or --input-encoding bias",
        ));
    }
    let one = part_cost(layer, 1, next_parts);
    if one.synapse_bits > limits::SYNAPSE_BITS {
        return Err(too_large(
            "synapse memory for one neuron",
            one.synapse_bits,
            limits::SYNAPSE_BITS,
            "a smaller previous layer or fewer weight bits",
        ));
    }
    if one.output_axons > limits::OUTPUT_AXONS as u64 {
        return Err(too_large(
            "output axons for one neuron",
            one.output_axons,
            limits::OUTPUT_AXONS as u64,
            "a smaller next layer",
        ));
    }
    let mut parts = size.div_ceil(limits::COMPARTMENTS as u64).max(1);
    loop {
        let m = size.div_ceil(parts);
        let c = part_cost(layer, m, next_parts);
        if c.synapse_bits <= limits::SYNAPSE_BITS && c.output_axons <= limits::OUTPUT_AXONS as u64 {
            // Equal parts of m compartments: the last may be smaller, and fewer may suffice.
            return Ok(size.div_ceil(m));
        }
        parts += 1;
    }
}

/// Splits every population; returns the number of parts per population, in chain order.
pub fn partition(graph: &mut Graph) -> Result<Vec<u64>, PartitionError> {
    let nodes = layer_nodes(graph);
    let mut parts: Vec<u64> = nodes.iter().map(|&n| u64::from(!is_on_host(lif(graph, n)))).collect();
    // Output axons of a layer depend on the next layer's split: iterate to a fixpoint (parts
    // only grow, and are bounded by the layer size, so this terminates).
    loop {
        let mut changed = false;
        for i in (0..nodes.len()).rev() {
            if is_on_host(lif(graph, nodes[i])) {
                continue;
            }
            let next = if i + 1 < nodes.len() { parts[i + 1] } else { 0 };
            let p = split(graph, nodes[i], next)?.max(parts[i]);
            if p != parts[i] {
                parts[i] = p;
                changed = true;
            }
        }
        if !changed {
            break;
        }
    }
    for (&n, &p) in nodes.iter().zip(&parts) {
        let Op::Lif(l) = &mut graph[n].op else { unreachable!("a lif node") };
        if is_on_host(l) {
            l.parts.clear();
            continue;
        }
        let size = l.size as u64;
        let m = size.div_ceil(p);
        l.parts = (0..p)
            .map(|k| {
                let start = k * m;
                Part { start: start as u32, len: (size - start).min(m) as u32, core: None }
            })
            .filter(|part| part.len > 0)
            .collect();
    }
    Ok(parts)
}

/// The `partition` pass (`quantized` → `partitioned`).
pub struct Partition;

impl Pass for Partition {
    fn name(&self) -> &'static str {
        "partition"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Quantized, Phase::Partitioned)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let parts = partition(graph).map_err(PassError::Partition)?;
        cx.notes.push(format!("parts per layer: {parts:?}"));
        Ok(true)
    }
}
