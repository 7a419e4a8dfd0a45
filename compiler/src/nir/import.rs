//! A NIR graph of a feed-forward spiking network, compiled straight to the chip.
//!
//! Over 600 lines because the front end is one sequence, each step feeding the next and all
//! reporting into one problem list: flattening nested graphs, the structural checks, the
//! chain walk that composes linear maps, and the register choice per neuron kind.
//!
//! Unlike the ONNX path, nothing is rate-coded: each NIR neuron becomes a Loihi CUBA
//! compartment with the same dynamics, discretized at the step `dt` (LOIHI.md §11.2, s2act's
//! choice, written in ARCHITECTURE.md "NIR"; [`Discretization::Euler`] puts `1 − dt/τ` for
//! every `e^(−dt/τ)` below):
//!
//! * `LIF` (`τ v̇ = (v_leak − v) + R I`): `a = e^(−dt/τ)`, `decayV = round(4096 (1 − a))`,
//!   `decayU = 4095` (no synaptic memory), input gain `(1 − a) R` per unit of `I`: the exact
//!   solution for an input held for one step, which is how the NIR paper's traces treat a
//!   spike (a unit input for one step);
//! * `CubaLIF`: also `decayU = round(4096 (1 − a_syn)) − 1`, input gain
//!   `(1 − a_mem) R (1 − a_syn) w_in`;
//! * `IF` (`v̇ = R I`): `decayV = 0`, gain `R` per step, as snnTorch and Sinabs integrate it;
//! * `v_leak` and the bias of the `Affine` before a neuron become the compartment's bias (for
//!   `CubaLIF` the bias reaches `v` at once instead of through the synaptic filter: the same
//!   steady state, a shorter transient);
//! * thresholds become one threshold mantissa per layer, by giving each neuron its own integer
//!   scale (its weights and bias carry it), so per-neuron `r`, `w_in` and `v_threshold` are
//!   exact; time constants must be the same for a whole layer (one compartment profile);
//! * weights get 8-bit mantissas with one exponent per layer (`quantize::fixed`), the scale
//!   chosen as large as the registers allow: the largest weight at exponent 0 (so lava-dl
//!   netx can store the program), every input spiking in one step inside the 21-bit synaptic
//!   accumulator, `u` inside 24 bits, the bias inside ±524,160, the threshold at most 2^20;
//! * spikes from the host (the graph's input) and between layers take one step, as on the
//!   chip: a network of L neuron layers answers L steps after its input.
//!
//! A trailing `Affine`/`Linear` into `Output` (a non-spiking readout) becomes an accumulator
//! read through its voltage; otherwise the last neuron layer's spikes are the output, read as
//! spike counts (program format version 3).

use std::collections::{BTreeMap, BTreeSet};

use s2act_hdf5::nir::{Graph as NirGraph, Meta, Node};
use s2act_ir::program::{Board, Program, Provenance};
use s2act_ir::{Graph, LifInput, LifLayer, LifRole, Node as IrNode, Op, Phase, RateModel, TensorType};
use serde::Serialize;

use super::NirError;
use crate::partition::Partition;
use crate::passes::{PassManager, PassReport};
use crate::pipeline::{Source, emit_validated};
use crate::place::{Place, PlaceOptions};
use crate::quantize::fixed::{BIAS_MAX, Q_LIMIT, UV_LIMIT, VTH_MANT_MAX, WGT_MANT_MAX};
use crate::quantize::{biases, i32_tensor, split_synapses, synapses};

mod host;

/// The NIR node types the chip path compiles.
pub const SUPPORTED: [&str; 10] =
    ["Input", "Output", "Affine", "Linear", "Scale", "Flatten", "LIF", "CubaLIF", "IF", "NIRGraph"];

/// The largest threshold the scale is chosen for: 2^20, an eighth of the 24-bit registers,
/// so that voltages and currents above threshold have room before they clip or wrap.
const VTH_TARGET: f64 = 1_048_576.0;

/// How a NIR time constant becomes a retention per step.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Discretization {
    /// `a = e^(−dt/τ)`: the exact solution for inputs held over a step (LOIHI.md §11.2).
    #[default]
    Exact,
    /// `a = 1 − dt/τ`: forward Euler, how snnTorch defines the parameters it writes to NIR
    /// (its `β = 1 − dt/τ_mem` with `r = τ_mem/dt`), so an snnTorch network keeps its own
    /// dynamics; needs `dt ≤ τ`.
    Euler,
}

impl Discretization {
    /// The name the command line uses.
    pub fn name(self) -> &'static str {
        match self {
            Discretization::Exact => "exact",
            Discretization::Euler => "euler",
        }
    }

    /// The retention per step of time constant `tau` at step `dt`.
    fn retention(self, dt: f64, tau: f64) -> f64 {
        match self {
            Discretization::Exact => (-dt / tau).exp(),
            Discretization::Euler => 1.0 - dt / tau,
        }
    }
}

/// Options of a NIR import.
#[derive(Clone, Debug)]
pub struct NirImportOptions {
    /// The simulation step in seconds that the NIR time constants are discretized at.
    pub dt: f64,
    /// How time constants become retentions per step.
    pub discretization: Discretization,
    /// Steps per inference (the decoding window of [`s2act_runtime`-style] `infer`); default:
    /// the graph's own window (`s2act.timesteps`) plus one step per chip layer, else 64.
    pub timesteps: Option<u32>,
    /// Leading steps the readout ignores (default: the number of chip layers, the hops from
    /// the input to the output).
    pub warmup: Option<u32>,
    /// The target board.
    pub board: Board,
    /// Share cores between small layers.
    pub packing: bool,
    /// The action head (default: the file's `s2act.head` metadata, else `continuous:N`, the
    /// output values themselves).
    pub head: Option<String>,
    /// Sign-split layers (`s2act.synapses = sign-split`) carry up to 7 more bits of every
    /// weight on a third, excitatory 8-bit format, as many as the 21-bit synaptic input and the
    /// 24-bit current leave room for (`Synapses::fine_bits`). Off: one pair, as PopSAN's
    /// authors deployed it, and a program that lava-dl netx can store.
    pub fine_weights: bool,
    /// The source file, for the provenance record.
    pub source: Source,
}

/// What one chip layer of an imported network became.
#[derive(Clone, Debug, Serialize)]
pub struct NirLayerReport {
    /// The layer's name: the neuron node's (or the readout `Affine`'s) flattened name.
    pub name: String,
    /// The NIR node type (`LIF`, `CubaLIF`, `IF`, or `Affine` for a readout).
    pub neuron: String,
    /// Neurons.
    pub size: usize,
    /// Current decay register.
    pub decay_u: u16,
    /// Voltage decay register.
    pub decay_v: u16,
    /// Threshold mantissa (`vth = vth_mant · 64`).
    pub vth_mant: u32,
    /// The weight exponent (of the fine format, with `fine_bits`).
    pub wgt_exp: i8,
    /// Low mantissa bits on a third synapse format (`Synapses::fine_bits`): the
    /// weights have 8 + `fine_bits` bits.
    pub fine_bits: u8,
    /// Integer threshold units per unit of the node's `v_threshold` (the smallest over the
    /// layer's neurons).
    pub scale: f64,
    /// What limited the scale: `threshold`, `weight range`, `synaptic input`, `current`,
    /// `bias` or `window`.
    pub limited_by: &'static str,
    /// Largest weight rounding error relative to the neuron's threshold.
    pub max_weight_error: f64,
    /// Largest bias rounding error relative to the neuron's threshold.
    pub max_bias_error: f64,
    /// Non-zero weights whose mantissa rounded to 0.
    pub weights_zeroed: usize,
    /// What the chip's integers change about the neuron (a decay rounded far from its time
    /// constant, weights lost to rounding), one sentence each; the CLI prints them.
    pub warnings: Vec<String>,
}

/// An imported and compiled NIR graph.
pub struct NirImported {
    /// The placement program.
    pub program: Program,
    /// The placed graph.
    pub placed: Graph,
    /// Partition and placement reports.
    pub passes: Vec<PassReport>,
    /// One entry per chip layer.
    pub layers: Vec<NirLayerReport>,
}

/// A flattened node: nested names joined with `.`.
struct Flat {
    nodes: BTreeMap<String, Node>,
    edges: Vec<(String, String)>,
}

/// Pass-through kind given to the `Input`/`Output` nodes of nested graphs.
const PASS: &str = "(nested input/output)";

/// Flattens nested graphs; `prefix` is the enclosing graph's name with a trailing dot.
fn flatten(g: &NirGraph, prefix: &str, flat: &mut Flat, problems: &mut Vec<String>) {
    let nested = !prefix.is_empty();
    // Where an edge's endpoint really goes: a nested graph's one Input (as a destination) or
    // one Output (as a source).
    let port = |name: &str, kind: &str| -> Option<String> {
        let node = g.nodes.get(name)?;
        let inner = node.graph.as_ref()?;
        let ports: Vec<&String> = inner.nodes.iter().filter(|(_, n)| n.kind == kind).map(|(k, _)| k).collect();
        match ports.as_slice() {
            [p] => Some(format!("{prefix}{name}.{p}")),
            _ => None,
        }
    };
    for (name, node) in &g.nodes {
        let full = format!("{prefix}{name}");
        match &node.graph {
            Some(inner) => {
                for kind in ["Input", "Output"] {
                    let n = inner.nodes.values().filter(|n| n.kind == kind).count();
                    if n != 1 {
                        problems.push(format!("nested graph `{full}` has {n} {kind} nodes; s2act takes exactly one"));
                    }
                }
                flatten(inner, &format!("{full}."), flat, problems);
            }
            None => {
                let mut n = node.clone();
                if nested && (n.kind == "Input" || n.kind == "Output") {
                    n.kind = PASS.into();
                }
                flat.nodes.insert(full, n);
            }
        }
    }
    for (a, b) in &g.edges {
        let src = port(a, "Output").unwrap_or_else(|| format!("{prefix}{a}"));
        let dst = port(b, "Input").unwrap_or_else(|| format!("{prefix}{b}"));
        // Endpoints are checked once every graph is flattened (edges may name nested nodes).
        flat.edges.push((src, dst));
    }
}

/// The node names in edge order along the chain, after pass-through nodes are removed;
/// every structural problem is added to `problems`.
fn chain(flat: &mut Flat, problems: &mut Vec<String>) -> Vec<String> {
    // Loops are found on the edges alone, so that a file whose edges name missing nodes still
    // hears about its recurrence.
    for cycle in cycles(&flat.edges) {
        problems.push(format!(
            "recurrence: {} -> {} form a loop; the chip path compiles feed-forward networks only",
            cycle.join(" -> "),
            cycle[0]
        ));
    }
    let mut dangling = Vec::new();
    for (a, b) in &flat.edges {
        for end in [a, b] {
            if !flat.nodes.contains_key(end) {
                let (graph, _) = end.rsplit_once('.').unwrap_or(("", end));
                let siblings: Vec<&str> = flat
                    .nodes
                    .keys()
                    .filter_map(|k| match k.rsplit_once('.') {
                        Some((g, n)) if g == graph => Some(n),
                        None if graph.is_empty() => Some(k.as_str()),
                        _ => None,
                    })
                    .collect();
                dangling.push(format!(
                    "the edge {a} -> {b} names `{end}`, which is not a node (graph `{}` has: {})",
                    if graph.is_empty() { "/" } else { graph },
                    siblings.join(", ")
                ));
            }
        }
    }
    // Without every edge's ends the structure cannot be checked further.
    if !dangling.is_empty() {
        problems.append(&mut dangling);
        return Vec::new();
    }
    // Remove pass-through nodes, joining their predecessors to their successors.
    let passes: Vec<String> = flat.nodes.iter().filter(|(_, n)| n.kind == PASS).map(|(k, _)| k.clone()).collect();
    for p in passes {
        let preds: Vec<String> = flat.edges.iter().filter(|(_, b)| *b == p).map(|(a, _)| a.clone()).collect();
        let succs: Vec<String> = flat.edges.iter().filter(|(a, _)| *a == p).map(|(_, b)| b.clone()).collect();
        flat.edges.retain(|(a, b)| *a != p && *b != p);
        for a in &preds {
            for b in &succs {
                flat.edges.push((a.clone(), b.clone()));
            }
        }
        flat.nodes.remove(&p);
    }
    flat.edges.sort();
    flat.edges.dedup();
    let mut unsupported: Vec<String> = flat
        .nodes
        .iter()
        .filter(|(_, n)| !SUPPORTED.contains(&n.kind.as_str()))
        .map(|(k, n)| format!("`{k}` ({}): {}", n.kind, why_unsupported(&n.kind)))
        .collect();
    problems.append(&mut unsupported);
    let preds = |x: &str| flat.edges.iter().filter(|(_, b)| b == x).map(|(a, _)| a.clone()).collect::<Vec<_>>();
    let succs = |x: &str| flat.edges.iter().filter(|(a, _)| a == x).map(|(_, b)| b.clone()).collect::<Vec<_>>();
    let inputs: Vec<&String> = flat.nodes.iter().filter(|(_, n)| n.kind == "Input").map(|(k, _)| k).collect();
    let outputs: Vec<&String> = flat.nodes.iter().filter(|(_, n)| n.kind == "Output").map(|(k, _)| k).collect();
    if inputs.len() != 1 || outputs.len() != 1 {
        problems.push(format!(
            "the graph has {} Input and {} Output nodes; s2act compiles one of each",
            inputs.len(),
            outputs.len()
        ));
    }
    for name in flat.nodes.keys() {
        let (p, s) = (preds(name), succs(name));
        if p.len() > 1 {
            problems.push(format!(
                "`{name}` receives from {} nodes ({}); sums of branches are not supported",
                p.len(),
                p.join(", ")
            ));
        }
        if s.len() > 1 {
            problems.push(format!("`{name}` feeds {} nodes ({}); branches are not supported", s.len(), s.join(", ")));
        }
    }
    if !problems.is_empty() {
        return Vec::new();
    }
    let mut order = vec![inputs[0].clone()];
    let mut seen = BTreeSet::from([inputs[0].clone()]);
    while let [next] = succs(order.last().expect("non-empty")).as_slice() {
        if !seen.insert(next.clone()) {
            break;
        }
        order.push(next.clone());
    }
    if order.last() != Some(outputs[0]) {
        problems.push(format!("the chain from `{}` does not reach the output `{}`", inputs[0], outputs[0]));
    }
    let off: Vec<&String> = flat.nodes.keys().filter(|k| !seen.contains(*k)).collect();
    if !off.is_empty() {
        problems.push(format!(
            "nodes not on the path from input to output: {}",
            off.iter().map(|s| format!("`{s}`")).collect::<Vec<_>>().join(", ")
        ));
    }
    order
}

fn why_unsupported(kind: &str) -> &'static str {
    match kind {
        "Conv1d" | "Conv2d" => "convolutions are not mapped to the chip yet",
        "SumPool2d" | "AvgPool2d" => "pooling is not mapped to the chip yet",
        "Delay" => "axon delays are not modeled",
        "Threshold" => "a stateless threshold has no compartment equivalent",
        "LI" | "CubaLI" | "I" => "non-spiking integrators are only supported as the final readout (Affine into Output)",
        _ => "not a NIR 1.0 primitive s2act knows",
    }
}

/// One loop through every node that lies on a loop (each node reported once).
fn cycles(edges: &[(String, String)]) -> Vec<Vec<String>> {
    let mut found: Vec<Vec<String>> = Vec::new();
    let mut reported: BTreeSet<String> = BTreeSet::new();
    let names: BTreeSet<&String> = edges.iter().flat_map(|(a, b)| [a, b]).collect();
    for start in names {
        if reported.contains(start) {
            continue;
        }
        // Depth-first search for a path back to `start`.
        let mut stack = vec![(start.clone(), vec![start.clone()])];
        let mut visited = BTreeSet::new();
        while let Some((node, path)) = stack.pop() {
            for (_, b) in edges.iter().filter(|(a, _)| *a == node) {
                if b == start {
                    reported.extend(path.iter().cloned());
                    found.push(path.clone());
                    stack.clear();
                    break;
                }
                if visited.insert(b.clone()) {
                    let mut p = path.clone();
                    p.push(b.clone());
                    stack.push((b.clone(), p));
                }
            }
        }
    }
    found
}

/// A pending linear map `y = M x + b` from the last neuron layer (or the input). `M` stays a
/// diagonal (`diag`, ones for the identity) until a weight matrix is composed in, so wide
/// inputs and `Scale` nodes never build an n × n matrix.
struct Linear {
    rows: usize,
    cols: usize,
    /// The dense matrix, `[rows, cols]`; `None` while it is `diag(diag)`.
    m: Option<Vec<f64>>,
    diag: Vec<f64>,
    b: Vec<f64>,
    /// The nodes it was composed of (empty for the identity).
    from: Vec<String>,
}

/// The largest one-to-one connection (a neuron layer right after the input or another
/// neuron layer, or after only `Scale` nodes) materialized as a dense synapse matrix.
const MAX_DIAGONAL: usize = 4096;

impl Linear {
    fn identity(n: usize) -> Linear {
        Linear { rows: n, cols: n, m: None, diag: vec![1.0; n], b: vec![0.0; n], from: Vec::new() }
    }

    /// `W · self` (+ `bias`) for a weight `[out, rows]`.
    fn then(&mut self, name: &str, w: &[f64], out: usize, bias: Option<&[f64]>) {
        let mut m = vec![0.0; out * self.cols];
        let mut b = vec![0.0; out];
        for r in 0..out {
            for k in 0..self.rows {
                let wk = w[r * self.rows + k];
                if wk != 0.0 {
                    match &self.m {
                        Some(old) => {
                            for c in 0..self.cols {
                                m[r * self.cols + c] += wk * old[k * self.cols + c];
                            }
                        }
                        None => m[r * self.cols + k] += wk * self.diag[k],
                    }
                    b[r] += wk * self.b[k];
                }
            }
            if let Some(bias) = bias {
                b[r] += bias[r];
            }
        }
        self.from.push(name.into());
        *self = Linear {
            rows: out,
            cols: self.cols,
            m: Some(m),
            diag: Vec::new(),
            b,
            from: std::mem::take(&mut self.from),
        };
    }

    /// `diag(s) · self`.
    fn scale(&mut self, name: &str, s: &[f64]) {
        match &mut self.m {
            Some(m) => {
                for (r, &x) in s.iter().enumerate() {
                    m[r * self.cols..(r + 1) * self.cols].iter_mut().for_each(|v| *v *= x);
                }
            }
            None => self.diag.iter_mut().zip(s).for_each(|(d, &x)| *d *= x),
        }
        self.b.iter_mut().zip(s).for_each(|(b, &x)| *b *= x);
        self.from.push(name.into());
    }

    /// The dense matrix (a diagonal is materialized, up to [`MAX_DIAGONAL`] wide).
    fn dense(&self, node: &str) -> Result<Vec<f64>, NirError> {
        if let Some(m) = &self.m {
            return Ok(m.clone());
        }
        if self.rows > MAX_DIAGONAL {
            return Err(NirError::Node {
                node: node.into(),
                what: format!(
                    "is connected one to one to {} values without a weight matrix; s2act materializes such \
                     connections as synapse matrices up to {MAX_DIAGONAL} wide",
                    self.rows
                ),
            });
        }
        let n = self.rows;
        let mut m = vec![0.0; n * n];
        for i in 0..n {
            m[i * n + i] = self.diag[i];
        }
        Ok(m)
    }
}

/// A parameter as `n` values (a scalar or one-element array broadcasts), or `default`.
fn per_neuron(node: &Node, name: &str, key: &str, n: usize, default: Option<f64>) -> Result<Vec<f64>, NirError> {
    let err = |what: String| NirError::Node { node: name.into(), what };
    match node.param(key) {
        None => default.map(|d| vec![d; n]).ok_or_else(|| err(format!("has no `{key}` (a `{}` needs it)", node.kind))),
        Some(a) => {
            let v = a.to_f64();
            if let Some(x) = v.iter().find(|x| !x.is_finite()) {
                return Err(err(format!("`{key}` holds {x}, expected finite numbers")));
            }
            match v.len() {
                1 => Ok(vec![v[0]; n]),
                len if len == n => Ok(v),
                len => Err(err(format!("`{key}` has {len} values for {n} neurons"))),
            }
        }
    }
}

/// One value shared by the whole layer (a time constant: one compartment profile per layer).
fn uniform(name: &str, key: &str, v: &[f64]) -> Result<f64, NirError> {
    let first = v[0];
    if let Some(x) = v.iter().find(|&&x| (x - first).abs() > 1e-9 * first.abs().max(1e-30)) {
        return Err(NirError::Node {
            node: name.into(),
            what: format!(
                "`{key}` differs between neurons ({first} and {x}); the chip gives a layer one decay (split the layer by time constant)"
            ),
        });
    }
    if first <= 0.0 {
        return Err(NirError::Node { node: name.into(), what: format!("`{key}` = {first} must be positive") });
    }
    Ok(first)
}

/// The neuron's discretization: `(decay_u, decay_v, input gain per neuron, bias gain per
/// neuron, leak per neuron, threshold per neuron)`, all in the node's voltage units.
struct Dynamics {
    decay_u: u16,
    decay_v: u16,
    /// Current gain of the synaptic retention (for the `u` register bound).
    u_retention: f64,
    gain: Vec<f64>,
    bias_gain: Vec<f64>,
    leak: Vec<f64>,
    threshold: Vec<f64>,
    /// How far the rounded decays are from the time constants.
    warnings: Vec<String>,
}

/// The retention per step and its `decayV`; the input gain is `1 − retention` either way
/// (the exact solution's, or Euler's `dt/τ`).
fn decay_of(disc: Discretization, dt: f64, tau: f64) -> (f64, u16) {
    let keep = disc.retention(dt, tau);
    (keep, (4096.0 * (1.0 - keep)).round().clamp(0.0, 4095.0) as u16)
}

/// Euler's retention `1 − dt/τ` is negative beyond `dt = τ`.
fn euler_step(disc: Discretization, name: &str, key: &str, tau: f64, dt: f64) -> Result<(), NirError> {
    if disc == Discretization::Euler && dt > tau {
        return Err(NirError::Node {
            node: name.into(),
            what: format!(
                "`{key}` = {tau} s is shorter than dt = {dt} s, where Euler's step is unstable (use --nir-discretization exact)"
            ),
        });
    }
    Ok(())
}

/// A sentence when the 12-bit decay is more than 1 % from `1 − keep` (the leak per step,
/// which sets the steady state), or rounds to no leak at all.
fn decay_warning(what: &str, tau: f64, dt: f64, keep: f64, decay: f64) -> Option<String> {
    let want = 1.0 - keep;
    if decay == 0.0 {
        return Some(format!(
            "{what} = {tau} s at dt = {dt} s rounds to no leak at all on the chip (decay 0 of 4096); a larger --dt keeps it"
        ));
    }
    let off = (decay / 4096.0 - want).abs() / want;
    (off > 0.01).then(|| {
        format!("{what} = {tau} s at dt = {dt} s leaks {:.1} % off per step on the chip (12-bit decay)", 100.0 * off)
    })
}

fn dynamics(node: &Node, name: &str, n: usize, dt: f64, disc: Discretization) -> Result<Dynamics, NirError> {
    let err = |what: String| NirError::Node { node: name.into(), what };
    let threshold = per_neuron(node, name, "v_threshold", n, None)?;
    if let Some(t) = threshold.iter().find(|&&t| t <= 0.0) {
        return Err(err(format!("v_threshold = {t}: the chip needs positive thresholds")));
    }
    let reset = per_neuron(node, name, "v_reset", n, Some(0.0))?;
    if let Some(r) = reset.iter().find(|&&r| r != 0.0) {
        return Err(err(format!("v_reset = {r}: the chip resets the voltage to 0")));
    }
    let r = per_neuron(node, name, "r", n, None)?;
    match node.kind.as_str() {
        "IF" => Ok(Dynamics {
            decay_u: 4095,
            decay_v: 0,
            u_retention: 0.0,
            gain: r.clone(),
            bias_gain: r,
            leak: vec![0.0; n],
            threshold,
            warnings: Vec::new(),
        }),
        "LIF" => {
            let tau = uniform(name, "tau", &per_neuron(node, name, "tau", n, None)?)?;
            euler_step(disc, name, "tau", tau, dt)?;
            let (a, decay_v) = decay_of(disc, dt, tau);
            let v_leak = per_neuron(node, name, "v_leak", n, Some(0.0))?;
            let gain: Vec<f64> = r.iter().map(|&r| (1.0 - a) * r).collect();
            Ok(Dynamics {
                decay_u: 4095,
                decay_v,
                u_retention: 0.0,
                bias_gain: gain.clone(),
                gain,
                leak: v_leak.iter().map(|&l| (1.0 - a) * l).collect(),
                threshold,
                warnings: decay_warning("tau", tau, dt, a, f64::from(decay_v)).into_iter().collect(),
            })
        }
        "CubaLIF" => {
            let tau_mem = uniform(name, "tau_mem", &per_neuron(node, name, "tau_mem", n, None)?)?;
            let tau_syn = uniform(name, "tau_syn", &per_neuron(node, name, "tau_syn", n, None)?)?;
            euler_step(disc, name, "tau_mem", tau_mem, dt)?;
            euler_step(disc, name, "tau_syn", tau_syn, dt)?;
            let (a_m, decay_v) = decay_of(disc, dt, tau_mem);
            let a_s = disc.retention(dt, tau_syn);
            // Rounded, less the chip's offset of 1, then clamped (fixed::decay_u_for's order).
            let decay_u = ((4096.0 * (1.0 - a_s)).round() - 1.0).clamp(0.0, 4095.0) as u16;
            let w_in = per_neuron(node, name, "w_in", n, Some(1.0))?;
            let v_leak = per_neuron(node, name, "v_leak", n, Some(0.0))?;
            Ok(Dynamics {
                decay_u,
                decay_v,
                u_retention: crate::quantize::fixed::beta(decay_u),
                gain: r.iter().zip(&w_in).map(|(&r, &w)| (1.0 - a_m) * r * (1.0 - a_s) * w).collect(),
                bias_gain: r.iter().zip(&w_in).map(|(&r, &w)| (1.0 - a_m) * r * w).collect(),
                leak: v_leak.iter().map(|&l| (1.0 - a_m) * l).collect(),
                threshold,
                warnings: [
                    decay_warning("tau_mem", tau_mem, dt, a_m, f64::from(decay_v)),
                    decay_warning("tau_syn", tau_syn, dt, a_s, f64::from(decay_u) + 1.0),
                ]
                .into_iter()
                .flatten()
                .collect(),
            })
        }
        other => Err(err(format!("`{other}` is not a neuron"))),
    }
}

/// Imports a NIR graph and compiles it to a placement program.
pub fn import_nir(graph: &NirGraph, o: &NirImportOptions) -> Result<NirImported, NirError> {
    if !(o.dt.is_finite() && o.dt > 0.0) {
        return Err(NirError::Options(format!("--dt {}: the time step must be a positive number of seconds", o.dt)));
    }
    if o.timesteps == Some(0) {
        return Err(NirError::Options("--timesteps must be at least 1".into()));
    }
    let mut flat = Flat { nodes: BTreeMap::new(), edges: Vec::new() };
    let mut problems = Vec::new();
    flatten(graph, "", &mut flat, &mut problems);
    let order = if problems.is_empty() { chain(&mut flat, &mut problems) } else { Vec::new() };
    if !problems.is_empty() {
        return Err(NirError::Unsupported(problems));
    }
    let input = &flat.nodes[&order[0]];
    let n_in = shape_size(input, &order[0], "shape")?;
    if n_in == 0 {
        return Err(NirError::Node { node: order[0].clone(), what: "declares no input values".into() });
    }
    let parts = host::read(graph, n_in)?;
    let synapse_kind = match (parts.sign_split, o.fine_weights) {
        (false, _) => SynapseKind::Mixed,
        (true, false) => SynapseKind::Split,
        (true, true) => SynapseKind::SplitFine,
    };
    let is_neuron = |name: &String| matches!(flat.nodes[name].kind.as_str(), "LIF" | "CubaLIF" | "IF");
    let n_neuron_layers = order.iter().filter(|n| is_neuron(n)).count();
    let last_neuron = order.iter().rposition(is_neuron);
    let has_readout = order
        .iter()
        .skip(last_neuron.map_or(0, |i| i + 1))
        .any(|n| matches!(flat.nodes[n].kind.as_str(), "Affine" | "Linear" | "Scale"));
    let chip_readout = has_readout && !parts.host_decoder;
    let chip_layers = (n_neuron_layers + usize::from(chip_readout)) as u32;
    let timesteps = match (o.timesteps, parts.window) {
        (Some(t), _) => t,
        (None, Some(w)) => w + chip_layers,
        (None, None) => 64,
    };
    // With synaptic biases the host sends more channels: the every-step bias sources.
    let n_channels = n_in + if parts.synaptic_bias { host::RELAYS } else { 0 };
    let mut decoder = None;
    let mut neuron_index = 0;
    let mut layers: Vec<(LifLayer, String)> = Vec::new();
    let mut reports = Vec::new();
    // The host's spike channels: one per input value, no compartments.
    layers.push((
        LifLayer {
            role: LifRole::Encoder,
            size: n_channels,
            input: LifInput::HostSpikes { on_off: false },
            rate: RateModel::Identity,
            bias_mant: i32_tensor(vec![0; n_channels]),
            bias_exp: i32_tensor(vec![0; n_channels]),
            decay_u: 4095,
            decay_v: 0,
            vth_mant: 1,
            refract_delay: 1,
            neg_vm_limit: 0,
            pos_vm_limit: 7,
            w_scale: 1.0,
            b_scale: 1.0,
            gain: 1.0,
            parts: Vec::new(),
        },
        order[0].clone(),
    ));
    let mut lin = Linear::identity(n_in);
    for name in &order[1..] {
        let node = &flat.nodes[name];
        let err = |what: String| NirError::Node { node: name.clone(), what };
        match node.kind.as_str() {
            "Affine" | "Linear" => {
                let w = node.param("weight").ok_or_else(|| err("has no `weight`".into()))?;
                let [out, cols] = w.shape[..] else {
                    return Err(err(format!("`weight` has shape {:?}, expected [out, in]", w.shape)));
                };
                if cols != lin.rows {
                    return Err(err(format!("`weight` reads {cols} values but receives {}", lin.rows)));
                }
                if out == 0 {
                    return Err(err("`weight` has no rows: a layer needs at least one neuron".into()));
                }
                let bias = match (node.kind.as_str(), node.param("bias")) {
                    ("Affine", Some(b)) if b.len() == out => Some(b.to_f64()),
                    ("Affine", Some(b)) => return Err(err(format!("`bias` has {} values for {out} outputs", b.len()))),
                    ("Affine", None) => return Err(err("an Affine needs a `bias`".into())),
                    _ => None,
                };
                let weight = w.to_f64();
                for (what, values) in [("weight", Some(&weight)), ("bias", bias.as_ref())] {
                    if let Some((i, x)) = values.and_then(|v| v.iter().enumerate().find(|(_, x)| !x.is_finite())) {
                        return Err(err(format!("`{what}` element {i} is {x}, expected finite numbers")));
                    }
                }
                lin.then(name, &weight, out, bias.as_deref());
            }
            "Scale" => {
                let s = per_neuron(node, name, "scale", lin.rows, None)?;
                lin.scale(name, &s);
            }
            "Flatten" => {}
            "LIF" | "CubaLIF" | "IF" => {
                let n = lin.rows;
                let mut d = dynamics(node, name, n, o.dt, o.discretization)?;
                neuron_index += 1;
                let layer = if parts.synaptic_bias {
                    let relay = neuron_index < n_neuron_layers;
                    let with_bias = host::with_bias_synapse(&lin, name, &mut d, host::RELAYS, relay)?;
                    let layer = spiking_layer(name, &node.kind, &with_bias, &d, synapse_kind, &mut reports)?;
                    if relay && let Some(r) = reports.last_mut() {
                        r.warnings.push(format!(
                            "neurons {n} to {} are relays that spike every step: the next layer's bias sources",
                            n + host::RELAYS - 1
                        ));
                    }
                    layer
                } else {
                    spiking_layer(name, &node.kind, &lin, &d, synapse_kind, &mut reports)?
                };
                layers.push((layer, name.clone()));
                lin = Linear::identity(n);
            }
            "Output" => {
                if !lin.from.is_empty() && parts.host_decoder {
                    decoder = Some((lin.dense(name)?, lin.b.clone()));
                } else if !lin.from.is_empty() {
                    let (layer, name) = readout(&lin, timesteps, &mut reports)?;
                    layers.push((layer, name));
                }
                let n_out = decoder.as_ref().map_or(layers.last().map_or(0, |(l, _)| l.size), |(_, b)| b.len());
                if let Ok(k) = shape_size(node, name, "shape")
                    && k != n_out
                {
                    return Err(err(format!("declares {k} values but receives {n_out}")));
                }
            }
            other => return Err(err(format!("`{other}` in the chain"))),
        }
    }
    if layers.len() < 2 {
        return Err(NirError::Unsupported(vec![
            "the graph has no neuron or Affine layer between input and output".into(),
        ]));
    }
    let hops = (layers.len() - 1) as u32;
    let warmup = o.warmup.unwrap_or(hops.min(timesteps - 1));
    if warmup >= timesteps {
        return Err(NirError::Options(format!("--warmup {warmup} leaves no steps of the {timesteps}-step window")));
    }
    let n_probed = layers.last().map_or(0, |(l, _)| l.size);
    let n_out = decoder.as_ref().map_or(n_probed, |(_, b)| b.len());
    let head = match (&o.head, graph.metadata.get("s2act.head")) {
        (Some(h), _) => h.clone(),
        (None, Some(Meta::Text(h))) => h.clone(),
        _ => format!("continuous:{n_out}"),
    };
    let mut g = Graph::new(o.source.name.clone());
    g.phase = Phase::Quantized;
    g.metadata.insert("s2act.timesteps".into(), timesteps.to_string());
    g.metadata.insert("s2act.warmup".into(), warmup.to_string());
    g.metadata.insert("s2act.head".into(), head.clone());
    let ty = |n: usize| TensorType::f32([s2act_ir::Dim::Sym("N".into()), s2act_ir::Dim::Fixed(n)]);
    let mut cur = g.add_input(order[0].clone(), ty(n_channels));
    for (lif, name) in &layers {
        let size = lif.size;
        let mut node = IrNode::new(Op::Lif(Box::new(lif.clone())), ty(size));
        node.name = Some(name.clone());
        cur = g.add(node, &[cur]).into();
    }
    g.add_output(order.last().expect("an output").clone(), cur);
    let mut manager = PassManager::new(vec![
        Box::new(Partition),
        Box::new(Place::new(PlaceOptions { board: o.board.clone(), packing: o.packing })),
    ]);
    let passes = manager.run(&mut g, |_, _| {})?;
    let mut record = BTreeMap::new();
    record.insert("frontend".to_string(), "nir".to_string());
    record.insert("dt".into(), o.dt.to_string());
    record.insert("discretization".into(), o.discretization.name().into());
    record.insert("timesteps".into(), timesteps.to_string());
    record.insert("warmup".into(), warmup.to_string());
    record.insert("board".into(), o.board.name.clone());
    record.insert("packing".into(), o.packing.to_string());
    let provenance = Provenance {
        model_sha256: o.source.sha256.clone(),
        model_name: o.source.name.clone(),
        compiler: format!("s2act-compile {}", env!("CARGO_PKG_VERSION")),
        options: record,
    };
    let host_parts = parts.encoder.is_some() || decoder.is_some();
    // The chip's part first, read by its probes; the host's parts are then written around it.
    let chip_head = if decoder.is_some() { format!("continuous:{n_probed}") } else { head.clone() };
    let mut program = emit_validated(&g, &o.board, provenance, Some(&chip_head))?;
    if host_parts {
        let fine_bits = reports.iter().map(|r| r.fine_bits).max().unwrap_or(0);
        host::patch(&mut program, &parts, decoder, &head, fine_bits)?;
    }
    Ok(NirImported { program, placed: g, passes, layers: reports })
}

/// The number of values an `Input`/`Output` node's `shape` declares.
fn shape_size(node: &Node, name: &str, key: &str) -> Result<usize, NirError> {
    let a = node.param(key).ok_or_else(|| NirError::Node { node: name.into(), what: format!("has no `{key}`") })?;
    let dims = a.to_f64();
    if dims.iter().any(|&d| d < 0.0 || d.fract() != 0.0) {
        return Err(NirError::Node { node: name.into(), what: format!("`{key}` {dims:?} is not a shape") });
    }
    dims.iter().try_fold(1usize, |acc, &d| acc.checked_mul(d as usize)).filter(|&n| n <= 1 << 24).ok_or_else(|| {
        NirError::Node { node: name.into(), what: format!("`{key}` {dims:?} declares more than 2^24 values") }
    })
}

/// A spiking layer: integer registers for the neuron `d` reading `lin` of spikes.
/// With `split` the weights are quantized for the excitatory/inhibitory split (8-bit unsigned
/// mantissas of either sign, twice as fine as mixed sign).
/// How an imported layer's synapses are formatted.
#[derive(Clone, Copy, PartialEq, Eq)]
enum SynapseKind {
    /// One 8-bit mixed-sign format.
    Mixed,
    /// Excitatory and inhibitory 8-bit formats.
    Split,
    /// [`SynapseKind::Split`] with as many fine bits as the registers leave room for.
    SplitFine,
}

fn spiking_layer(
    name: &str,
    kind: &str,
    lin: &Linear,
    d: &Dynamics,
    synapse_kind: SynapseKind,
    reports: &mut Vec<NirLayerReport>,
) -> Result<LifLayer, NirError> {
    let split = synapse_kind != SynapseKind::Mixed;
    let (n, fan_in) = (lin.rows, lin.cols);
    let m = lin.dense(name)?;
    // Per neuron, weights and bias relative to the threshold: the integer threshold `vth`
    // then gives every neuron's integers at once.
    let omega: Vec<f64> = (0..n * fan_in).map(|k| d.gain[k / fan_in] * m[k] / d.threshold[k / fan_in]).collect();
    let beta: Vec<f64> = (0..n).map(|j| (d.bias_gain[j] * lin.b[j] + d.leak[j]) / d.threshold[j]).collect();
    let row_sum =
        (0..n).map(|j| omega[j * fan_in..(j + 1) * fan_in].iter().map(|w| w.abs()).sum::<f64>()).fold(0.0, f64::max);
    let b_max = beta.iter().fold(0.0f64, |m, b| m.max(b.abs()));
    let mut vth = VTH_TARGET;
    let mut limited_by = "threshold";
    let limit = |vth: &mut f64, limited_by: &mut &'static str, v: f64, why: &'static str| {
        if v < *vth {
            *vth = v;
            *limited_by = why;
        }
    };
    let w_max = omega.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    if row_sum > 0.0 {
        // Every input spiking in one step: the 21-bit accumulator, then `u`'s steady state
        // plus the bias inside 24 bits (Loihi 1 wraps u + bias), with room for each weight's
        // rounding (≤ 64 at exponent 0) and the bias's (≤ 128).
        let round = 64.0 * fan_in as f64;
        limit(&mut vth, &mut limited_by, (Q_LIMIT - 1.0 - round) / row_sum, "synaptic input");
        let keep = 1.0 - d.u_retention;
        let current = (UV_LIMIT - 1.0 - 128.0 - round / keep) / (row_sum / keep + b_max);
        limit(&mut vth, &mut limited_by, current, "current");
    }
    if b_max > 0.0 {
        limit(&mut vth, &mut limited_by, BIAS_MAX / b_max, "bias");
    }
    let mut fine_bits = 0u8;
    if w_max > 0.0 {
        // The largest weight at weight exponent 0 (mantissa 254, or 255 · 2^fine_bits): the
        // mantissas are as fine as ever; without fine bits the program stays within what
        // lava-dl netx stores (W_eff / 64 in ±254), so the network can be exported to Lava
        // exactly. Fine bits, as many as bring the weight range up to the other limits.
        let mant_max = if split { crate::quantize::fixed::SPLIT_MANT_MAX } else { WGT_MANT_MAX };
        let range = |f: u8| (f64::from(mant_max << f) - 1.0) * 64.0 / w_max;
        if synapse_kind == SynapseKind::SplitFine {
            fine_bits = (0..7).find(|&f| range(f) >= vth).unwrap_or(7);
        }
        limit(&mut vth, &mut limited_by, range(fine_bits), "weight range");
    }
    // A limit computed through `e^(−dt/τ)` can land a hair below a whole mantissa (a gain of
    // 1 − 1e−16 from ½ · 2 · ¼ · 4): a relative slack of 1e−12 keeps the whole one, and the
    // largest weight still rounds to the largest mantissa.
    let vth_mant = (vth / 64.0 * (1.0 + 1e-12)).floor().min(f64::from(VTH_MANT_MAX));
    if vth_mant < 1.0 {
        return Err(NirError::Node {
            node: name.into(),
            what: format!(
                "its weights or bias are too large for its threshold ({limited_by} limits the threshold to {vth:.1} integer units, below the chip's 64)"
            ),
        });
    }
    let vth_mant = vth_mant as u32;
    let unit = f64::from(vth_mant) * 64.0;
    // Weights and biases relative to the threshold, at `unit` integers per threshold, so the
    // rounding errors come out relative to each neuron's threshold. Biases in multiples of 64
    // (lava-dl netx stores bias / 64): 32 integer units off at most, 128 beyond 4095 · 64
    // where the exponent-7 split rounds to 128.
    let (syn, w_stats) =
        if split { split_synapses(&omega, unit, n, fan_in, fine_bits) } else { synapses(&omega, unit, n, fan_in) };
    let (w_err, zeroed) = (w_stats.max_error, w_stats.zeroed);
    let (bias_mant, bias_exp, b_err, _) = biases(&beta, unit, true);
    let wgt_exp = syn.wgt_exp;
    let scale = (0..n).map(|j| unit / d.threshold[j]).fold(f64::INFINITY, f64::min);
    reports.push(NirLayerReport {
        name: name.into(),
        neuron: kind.into(),
        size: n,
        decay_u: d.decay_u,
        decay_v: d.decay_v,
        vth_mant,
        wgt_exp,
        fine_bits,
        scale,
        limited_by,
        max_weight_error: w_err,
        max_bias_error: b_err,
        weights_zeroed: zeroed,
        warnings: d
            .warnings
            .iter()
            .cloned()
            .chain((zeroed > 0).then(|| format!("{zeroed} non-zero weights round to 0 in {} bits", 8 + fine_bits)))
            .collect(),
    });
    Ok(LifLayer {
        role: LifRole::Hidden,
        size: n,
        input: LifInput::Synapses(syn),
        rate: RateModel::Spiking,
        bias_mant,
        bias_exp,
        decay_u: d.decay_u,
        decay_v: d.decay_v,
        vth_mant,
        refract_delay: 1,
        // NIR voltages may go negative (inhibition): the full 24-bit range both ways.
        neg_vm_limit: 23,
        pos_vm_limit: 7,
        w_scale: scale,
        b_scale: scale,
        gain: 1.0,
        parts: Vec::new(),
    })
}

/// A non-spiking readout for a trailing linear map: a perfect accumulator read by voltage.
fn readout(lin: &Linear, timesteps: u32, reports: &mut Vec<NirLayerReport>) -> Result<(LifLayer, String), NirError> {
    let (n, fan_in) = (lin.rows, lin.cols);
    let name = lin.from.last().cloned().unwrap_or_else(|| "readout".into());
    let m = lin.dense(&name)?;
    let row_sum =
        (0..n).map(|j| m[j * fan_in..(j + 1) * fan_in].iter().map(|w| w.abs()).sum::<f64>()).fold(0.0, f64::max);
    let b_max = lin.b.iter().fold(0.0f64, |m, b| m.max(b.abs()));
    // Integer voltage per unit of output per step: the whole window must stay below the
    // (never reached) threshold and the 24-bit voltage.
    let per_step = row_sum + b_max;
    let mut scale = f64::INFINITY;
    let mut limited_by = "window";
    let vth_mant = VTH_MANT_MAX;
    let v_top = f64::from(vth_mant) * 64.0 - 1.0;
    if per_step > 0.0 {
        scale = v_top / (f64::from(timesteps) * per_step);
    }
    let w_max = m.iter().fold(0.0f64, |a, w| a.max(w.abs()));
    if w_max > 0.0 && (f64::from(WGT_MANT_MAX) - 1.0) * 64.0 / w_max < scale {
        scale = (f64::from(WGT_MANT_MAX) - 1.0) * 64.0 / w_max;
        limited_by = "weight range";
    }
    if row_sum > 0.0 && (Q_LIMIT - 1.0) / row_sum < scale {
        scale = (Q_LIMIT - 1.0) / row_sum;
        limited_by = "synaptic input";
    }
    if b_max > 0.0 && BIAS_MAX / b_max < scale {
        scale = BIAS_MAX / b_max;
        limited_by = "bias";
    }
    if !scale.is_finite() {
        scale = 1.0;
    }
    let (syn, w_stats) = synapses(&m, scale, n, fan_in);
    let (w_err, zeroed) = (w_stats.max_error, w_stats.zeroed);
    let (bias_mant, bias_exp, b_err, _) = biases(&lin.b, scale, true);
    reports.push(NirLayerReport {
        name: name.clone(),
        neuron: "Affine".into(),
        size: n,
        decay_u: 4095,
        decay_v: 0,
        vth_mant,
        wgt_exp: syn.wgt_exp,
        fine_bits: 0,
        scale,
        limited_by,
        max_weight_error: w_err,
        max_bias_error: b_err,
        weights_zeroed: zeroed,
        warnings: (zeroed > 0).then(|| format!("{zeroed} non-zero weights round to 0 in 8 bits")).into_iter().collect(),
    });
    let layer = LifLayer {
        role: LifRole::Readout,
        size: n,
        input: LifInput::Synapses(syn),
        rate: RateModel::Linear,
        bias_mant,
        bias_exp,
        decay_u: 4095,
        decay_v: 0,
        vth_mant,
        refract_delay: 1,
        neg_vm_limit: 23,
        pos_vm_limit: 7,
        w_scale: scale,
        b_scale: scale,
        gain: scale,
        parts: Vec::new(),
    };
    Ok((layer, name))
}
