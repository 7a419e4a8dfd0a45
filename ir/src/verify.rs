//! The verifier: one function that checks every structural invariant of a graph and the
//! invariants of its phase, and reports every problem it finds, each at a node.

use std::collections::{BTreeMap, BTreeSet};
use std::fmt;

use crate::graph::Graph;
use crate::id::NodeId;
use crate::infer::infer_types;
use crate::lif::{LifInput, LifLayer, LifRole, RateModel, Synapses};
use crate::op::Op;
use crate::phase::Phase;
use crate::tensor::Tensor;
use crate::types::DType;

/// A problem found in a graph, located at a node when it concerns one.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Diagnostic {
    /// The node, or `None` for graph-level problems.
    pub node: Option<NodeId>,
    /// The node's original ONNX name, when it has one.
    pub onnx_name: Option<String>,
    /// What is wrong, in words (lowercase, no trailing period).
    pub message: String,
}

impl fmt::Display for Diagnostic {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match (&self.node, &self.onnx_name) {
            (Some(n), Some(name)) => write!(f, "{n} `{name}`: {}", self.message),
            (Some(n), None) => write!(f, "{n}: {}", self.message),
            (None, _) => write!(f, "graph: {}", self.message),
        }
    }
}

/// Checks `graph` and returns every problem found, in node order.
///
/// Structure (all phases): operand slots are `0..n` without gaps or duplicates and within the
/// op's arity; every operand's port exists; the graph is acyclic; `inputs` and `outputs` list
/// exactly the `input` and `output` nodes, with unique names; outputs have no users; recorded
/// result types equal the inferred ones.
///
/// Phases add: `optimized`: no `unsupported`, `gemm`, `matmul`, `identity`, `cast` or `expand`
/// nodes and no dead nodes. `quantized` and later: only `input`, `lif` and `output` nodes,
/// every chip integer within its register range (LOIHI.md §4.1, §5). `partitioned` and later:
/// every population is covered by parts of at most 1024 compartments. `placed`: every part has
/// a core and no core holds two parts.
pub fn verify(graph: &Graph) -> Result<(), Vec<Diagnostic>> {
    let mut cx = Checker { graph, found: Vec::new() };
    cx.check_io_lists();
    for node in graph.node_ids() {
        cx.check_node(node);
    }
    // Every cycle once, at its lowest node, naming the rest, so one broken edge does not
    // hide another cycle elsewhere.
    for cycle in graph.cycles() {
        let message = match cycle.as_slice() {
            [_] => "node reads itself: the graph must be acyclic".to_string(),
            [_, rest @ ..] => {
                let others: Vec<String> = rest.iter().map(ToString::to_string).collect();
                format!("node is on a cycle with {}: the graph must be acyclic", others.join(", "))
            }
            [] => continue,
        };
        cx.at(cycle[0], message);
    }
    cx.check_phase();
    if cx.found.is_empty() { Ok(()) } else { Err(cx.found) }
}

/// Renders diagnostics one per line.
pub fn render_diagnostics(diags: &[Diagnostic]) -> String {
    diags.iter().map(|d| format!("error: {d}\n")).collect()
}

struct Checker<'g> {
    graph: &'g Graph,
    found: Vec<Diagnostic>,
}

impl Checker<'_> {
    fn at(&mut self, node: NodeId, message: String) {
        let onnx_name = self.graph.get(node).and_then(|n| n.name.clone());
        self.found.push(Diagnostic { node: Some(node), onnx_name, message });
    }

    fn global(&mut self, message: String) {
        self.found.push(Diagnostic { node: None, onnx_name: None, message });
    }

    fn check_io_lists(&mut self) {
        let g = self.graph;
        let mut names = BTreeMap::new();
        for (list, is_input) in [(&g.inputs, true), (&g.outputs, false)] {
            let what = if is_input { "input" } else { "output" };
            let mut seen = BTreeSet::new();
            for &n in list {
                if !seen.insert(n) {
                    self.global(format!("{n} is listed twice as a graph {what}"));
                }
                match g.get(n).map(|node| &node.op) {
                    None => self.global(format!("graph {what} {n} does not exist")),
                    Some(Op::Input { name }) if is_input => check_unique(&mut names, name, n, &mut self.found),
                    Some(Op::Output { name }) if !is_input => check_unique(&mut names, name, n, &mut self.found),
                    Some(op) => self.at(n, format!("listed as a graph {what} but is a `{}` node", op.name())),
                }
            }
        }
        for n in g.node_ids() {
            match g[n].op {
                Op::Input { .. } if !g.inputs.contains(&n) => self.at(n, "input node is not a graph input".into()),
                Op::Output { .. } if !g.outputs.contains(&n) => self.at(n, "output node is not a graph output".into()),
                _ => {}
            }
        }
    }

    fn check_node(&mut self, id: NodeId) {
        let g = self.graph;
        let node = &g[id];
        let (min, max) = node.op.arity();
        let slots = g.operand_slots(id);
        let mut expected_slot = 0u16;
        let mut operand_types = Vec::with_capacity(slots.len());
        let mut operands_ok = true;
        for (slot, o) in &slots {
            if *slot != expected_slot {
                self.at(id, format!("operand slot {expected_slot} is missing or connected twice (found slot {slot})"));
                operands_ok = false;
            }
            expected_slot = slot + 1;
            match g.outlet_type(*o) {
                Some(t) => operand_types.push(t),
                None => {
                    self.at(id, format!("operand {slot} reads {o}, which does not exist"));
                    operands_ok = false;
                }
            }
        }
        if slots.len() < min || slots.len() > max {
            let want = if min == max { format!("{min}") } else { format!("{min} to {max}") };
            self.at(id, format!("`{}` takes {want} operands, found {}", node.op.name(), slots.len()));
            operands_ok = false;
        }
        let expected_outputs = !matches!(node.op, Op::Unsupported(_));
        if expected_outputs && node.outputs.len() != 1 {
            self.at(id, format!("`{}` has one result, found {} result types", node.op.name(), node.outputs.len()));
            operands_ok = false;
        }
        if matches!(node.op, Op::Output { .. }) && !g.users(id).is_empty() {
            self.at(id, "output node is read by other nodes".into());
        }
        self.check_tensors(id);
        if operands_ok {
            match infer_types(&node.op, &operand_types) {
                Ok(Some(inferred)) if inferred != node.outputs => {
                    let show =
                        |v: &[crate::TensorType]| v.iter().map(ToString::to_string).collect::<Vec<_>>().join(", ");
                    self.at(
                        id,
                        format!("result type is {} but the operands give {}", show(&node.outputs), show(&inferred)),
                    );
                }
                Ok(_) => {}
                Err(msg) => self.at(id, format!("shape mismatch: {msg}")),
            }
        }
    }

    fn check_tensors(&mut self, id: NodeId) {
        if let Op::Dense(d) = &self.graph[id].op {
            if !d.weight.dtype().is_float() {
                self.at(id, format!("dense weight must be float, found {}", d.weight.dtype()));
            }
            if let Some(b) = &d.bias
                && b.dtype() != d.weight.dtype()
            {
                self.at(id, format!("dense bias is {} but the weight is {}", b.dtype(), d.weight.dtype()));
            }
        }
    }

    fn check_phase(&mut self) {
        let g = self.graph;
        if g.phase >= Phase::Optimized && g.phase < Phase::Quantized {
            let live: BTreeSet<NodeId> = g.live_nodes().into_iter().collect();
            for n in g.node_ids() {
                let op = &g[n].op;
                if matches!(
                    op,
                    Op::Unsupported(_) | Op::Gemm(_) | Op::MatMul | Op::Identity | Op::Cast { .. } | Op::Expand { .. }
                ) {
                    self.at(n, format!("`{}` is not allowed in the {} phase", op.name(), g.phase));
                }
                if !live.contains(&n) {
                    self.at(n, format!("dead node in the {} phase (no output depends on it)", g.phase));
                }
            }
        }
        if g.phase >= Phase::Quantized {
            // Parts sharing a core: their voltage limits must agree and their compartments fit.
            let mut cores: BTreeMap<u32, (NodeId, (u8, u8), u64)> = BTreeMap::new();
            for n in g.node_ids() {
                match &g[n].op {
                    Op::Input { .. } | Op::Output { .. } => {}
                    Op::Lif(l) => {
                        for msg in lif_problems(l, g.phase) {
                            self.at(n, msg);
                        }
                        if g.phase >= Phase::Placed {
                            self.check_core_sharing(n, l, &mut cores);
                        }
                    }
                    op => self.at(
                        n,
                        format!("`{}` is not allowed in the {} phase (only input, lif, output)", op.name(), g.phase),
                    ),
                }
            }
        }
    }

    fn check_core_sharing(&mut self, n: NodeId, l: &LifLayer, cores: &mut BTreeMap<u32, (NodeId, (u8, u8), u64)>) {
        let vm = (l.neg_vm_limit, l.pos_vm_limit);
        for p in &l.parts {
            let Some(c) = p.core else { continue };
            let entry = cores.entry(c).or_insert((n, vm, 0));
            if entry.1 != vm {
                let first = entry.0;
                self.at(
                    n,
                    format!("core {c} also holds a part of {first}, whose voltage limits differ (LOIHI.md §3.2)"),
                );
            }
            entry.2 += u64::from(p.len);
            if entry.2 > 1024 {
                self.at(n, format!("core {c} holds {} compartments, more than 1024", entry.2));
            }
        }
    }
}

fn check_unique(names: &mut BTreeMap<String, NodeId>, name: &str, n: NodeId, found: &mut Vec<Diagnostic>) {
    if let Some(first) = names.insert(name.to_string(), n) {
        found.push(Diagnostic {
            node: Some(n),
            onnx_name: None,
            message: format!("graph port name `{name}` is also used by {first}"),
        });
    }
}

/// Every problem with the chip integers and structure of one population.
pub fn lif_problems(l: &LifLayer, phase: Phase) -> Vec<String> {
    let mut p = Vec::new();
    let mut range = |what: &str, v: i64, lo: i64, hi: i64| {
        if v < lo || v > hi {
            p.push(format!("{what} = {v} is outside {lo}..={hi} (LOIHI.md §4.1)"));
        }
    };
    range("decay_u", i64::from(l.decay_u), 0, 4095);
    range("decay_v", i64::from(l.decay_v), 0, 4095);
    range("vth_mant", i64::from(l.vth_mant), 1, 131_071);
    range("refract_delay", i64::from(l.refract_delay), 1, 63);
    range("neg_vm_limit", i64::from(l.neg_vm_limit), 0, 23);
    range("pos_vm_limit", i64::from(l.pos_vm_limit), 0, 7);
    check_int_vector(&mut p, "bias_mant", &l.bias_mant, l.size, -4096, 4095);
    check_int_vector(&mut p, "bias_exp", &l.bias_exp, l.size, 0, 7);
    for (what, v) in [("w_scale", l.w_scale), ("b_scale", l.b_scale), ("gain", l.gain)] {
        if !(v.is_finite() && v > 0.0) {
            p.push(format!("{what} = {v} must be finite and positive"));
        }
    }
    match (&l.role, &l.input, &l.rate) {
        (LifRole::Encoder, LifInput::Observation { on_off } | LifInput::HostSpikes { on_off }, RateModel::Identity) => {
            if *on_off && !l.size.is_multiple_of(2) {
                p.push(format!("an on/off encoder needs an even size, found {}", l.size));
            }
        }
        (
            LifRole::Hidden,
            LifInput::Synapses(_) | LifInput::HostAffine(_),
            RateModel::Relu | RateModel::SoftRellif(_),
        ) => {}
        (LifRole::Hidden, LifInput::Synapses(_), RateModel::Spiking) => {}
        (LifRole::Readout, LifInput::Synapses(_), RateModel::Linear) => {}
        (role, input, rate) => p.push(format!(
            "role `{}` does not go with input `{}` and rate `{}`",
            role.name(),
            input_name(input),
            rate_name(rate)
        )),
    }
    match &l.input {
        LifInput::Synapses(s) => check_synapses(&mut p, s),
        LifInput::HostAffine(h) => {
            if h.weight.dtype() != DType::F32 || h.weight.shape().len() != 2 || h.weight.shape()[0] != l.size {
                p.push(format!("host-affine weight must be f32[{}, n_obs], found {}", l.size, h.weight.tensor_type()));
            }
            if h.bias.dtype() != DType::F32 || h.bias.shape() != [l.size] {
                p.push(format!("host-affine bias must be f32[{}], found {}", l.size, h.bias.tensor_type()));
            }
        }
        LifInput::Observation { .. } | LifInput::HostSpikes { .. } => {}
    }
    if phase >= Phase::Partitioned {
        check_parts(&mut p, l, phase);
    }
    p
}

fn check_synapses(p: &mut Vec<String>, s: &Synapses) {
    let (wgt_exp, weight_bits, sign_split, mant) = (s.wgt_exp, s.weight_bits, s.sign_split, &s.weight_mant);
    if !(-7..=7).contains(&wgt_exp) {
        p.push(format!("wgt_exp = {wgt_exp} is outside -7..=7 (LOIHI.md §5)"));
    }
    if s.fine_bits > 0 {
        if !sign_split || weight_bits != 8 {
            p.push(format!("fine_bits = {} needs sign-split 8-bit synapses", s.fine_bits));
        }
        // The coarse pair's exponent is wgt_exp + fine_bits.
        if i32::from(wgt_exp) + i32::from(s.fine_bits) > 7 {
            p.push(format!("wgt_exp + fine_bits = {} is above 7 (LOIHI.md §5)", wgt_exp + s.fine_bits as i8));
        }
    }
    if ![1, 2, 3, 4, 5, 6, 8].contains(&weight_bits) {
        p.push(format!("weight_bits = {weight_bits} is not a real weight width (1-6 or 8, LOIHI.md §3.3)"));
        return;
    }
    // Mixed sign costs one LSB (LOIHI.md §5), the sign split does not; s2act also keeps
    // `mant · 2^wgt_exp` integral.
    let shift = (8 - i32::from(weight_bits) + i32::from(!sign_split)).max(-i32::from(wgt_exp)).max(0);
    let step = 1i32 << shift;
    let Some(values) = mant.as_i32() else {
        p.push(format!("weight mantissas must be i32, found {}", mant.dtype()));
        return;
    };
    let (lo, hi) = if s.fine_bits > 0 { (-s.split_mant_max(), s.split_mant_max()) } else { (-256, 255) };
    let bad_range = values.iter().filter(|&&m| !(lo..=hi).contains(&m)).count();
    let bad_step = values.iter().filter(|&&m| m % step != 0).count();
    if bad_range > 0 {
        p.push(format!("weight mantissas: {bad_range} of {} are outside {lo}..={hi}", values.len()));
    }
    if bad_step > 0 {
        p.push(format!(
            "weight mantissas: {bad_step} of {} are not multiples of the precision step {step}",
            values.len()
        ));
    }
}

fn check_int_vector(p: &mut Vec<String>, what: &str, t: &Tensor, size: usize, lo: i32, hi: i32) {
    match t.as_i32() {
        Some(v) if t.shape() == [size] => {
            let bad = v.iter().filter(|&&x| x < lo || x > hi).count();
            if bad > 0 {
                p.push(format!("{what}: {bad} of {size} entries are outside {lo}..={hi}"));
            }
        }
        _ => p.push(format!("{what} must be i32[{size}], found {}", t.tensor_type())),
    }
}

fn check_parts(p: &mut Vec<String>, l: &LifLayer, phase: Phase) {
    // Host spike channels live on the host: they take no compartments, so no parts.
    if matches!(l.input, LifInput::HostSpikes { .. }) {
        if !l.parts.is_empty() {
            p.push("a host spike encoder lives on the host and has no parts on chip".into());
        }
        return;
    }
    let mut next = 0u64;
    for part in &l.parts {
        if u64::from(part.start) != next {
            p.push(format!("parts must tile the population: a part starts at {} instead of {next}", part.start));
        }
        if part.len == 0 || part.len > 1024 {
            p.push(format!("a part has {} compartments (1..=1024 per core, LOIHI.md §3.1)", part.len));
        }
        next = u64::from(part.start) + u64::from(part.len);
        if phase >= Phase::Placed && part.core.is_none() {
            p.push(format!("part at {} has no core in the placed phase", part.start));
        }
    }
    if next != l.size as u64 {
        p.push(format!("parts cover {next} of {} compartments", l.size));
    }
}

fn input_name(i: &LifInput) -> &'static str {
    match i {
        LifInput::Observation { .. } => "observation",
        LifInput::HostSpikes { .. } => "host_spikes",
        LifInput::Synapses(_) => "synapses",
        LifInput::HostAffine(_) => "host_affine",
    }
}

fn rate_name(r: &RateModel) -> &'static str {
    match r {
        RateModel::Identity => "identity",
        RateModel::Relu => "relu",
        RateModel::SoftRellif(_) => "soft_rellif",
        RateModel::Linear => "linear",
        RateModel::Spiking => "spiking",
    }
}
