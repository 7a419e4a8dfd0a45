//! `recognize-activations`: finds ReLU and soft-ReLLIF in the element-wise subgraphs that
//! exporters write, with an e-graph (egg), and replaces them by `relu` and `soft_rellif` nodes
//! with exactly extracted parameters.
//!
//! [`lang`] defines the e-graph language and constant folding, [`rules`] the rule table,
//! [`cost`] the chip cost model used for extraction, [`bridge`] the conversion between the IR
//! and the e-graph, and [`fit`] the numeric check behind the rules. The runner always has
//! explicit iteration, node and time limits, and the pass report says why it stopped.
//!
//! Every activation between two dense layers gets a note: the recognition rules that fired on
//! it, or the fit that matched, with the largest error of the substituted curve against the
//! original subgraph on a probe of the activation's input range ([`fit::TOLERANCE`] is the
//! bound a fit must meet), or why it was not recognized. The input range is bounded by
//! interval arithmetic from the declared range of the observations (every value in
//! [`RecognizeActivations`]'s `input_range`, `s2act-compile --input-range`; by default
//! [`DEFAULT_INPUT_RANGE`]) through each dense layer's weights and bias, and through each
//! earlier activation's values on its own probe.

pub mod bridge;
pub mod cost;
pub mod fit;
pub mod lang;
pub mod rules;
#[cfg(test)]
mod tests;

use std::collections::HashMap;
use std::time::Duration;

use egg::{AstSize, Extractor, RecExpr, Runner, StopReason, Symbol};
use s2act_ir::{Graph, Op, Outlet, Phase, Tensor};

use crate::passes::{Changed, Pass, PassContext, PassError};
use cost::{ChipCost, has_chip_activation};
use lang::Act;

/// The range of every observation value when none is declared: observations normalized to
/// [−1, 1], as `s2act-compile --input-range` assumes by default.
pub const DEFAULT_INPUT_RANGE: (f64, f64) = (-1.0, 1.0);

/// Limits of the e-graph runner.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EgraphLimits {
    /// Iterations of rule application.
    pub iterations: usize,
    /// E-nodes.
    pub nodes: usize,
    /// Wall time.
    pub time: Duration,
}

impl Default for EgraphLimits {
    /// 40 iterations, 50,000 e-nodes, 2 seconds: a 64-unit actor saturates in well under
    /// 10 iterations and a few thousand e-nodes.
    fn default() -> EgraphLimits {
        EgraphLimits { iterations: 40, nodes: 50_000, time: Duration::from_secs(2) }
    }
}

/// The activation recognition pass.
pub struct RecognizeActivations {
    limits: EgraphLimits,
    input_range: (f64, f64),
}

impl RecognizeActivations {
    /// A pass with the given runner limits, for observations whose every value lies in
    /// `input_range` (it bounds the probes of the numeric check).
    pub fn new(limits: EgraphLimits, input_range: (f64, f64)) -> RecognizeActivations {
        RecognizeActivations { limits, input_range }
    }
}

/// What one run of recognition did.
#[derive(Clone, Debug, PartialEq)]
pub struct Recognition {
    /// Why the runner stopped.
    pub stop_reason: String,
    /// Iterations run.
    pub iterations: usize,
    /// E-nodes at the end.
    pub egraph_nodes: usize,
    /// Activations substituted, by op name.
    pub substituted: Vec<(String, usize)>,
    /// One line per activation: what recognized it (rules or fit) and the measured error, or
    /// why it was not recognized.
    pub activations: Vec<String>,
}

impl Pass for RecognizeActivations {
    fn name(&self) -> &'static str {
        "recognize-activations"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let r = recognize(graph, self.limits, self.input_range)?;
        let subs: Vec<String> = r.substituted.iter().map(|(op, n)| format!("{n} {op}")).collect();
        cx.notes.push(format!(
            "egg stopped: {} after {} iteration(s), {} e-nodes; substituted: {}",
            r.stop_reason,
            r.iterations,
            r.egraph_nodes,
            if subs.is_empty() { "nothing".into() } else { subs.join(", ") }
        ));
        cx.notes.extend(r.activations);
        Ok(!r.substituted.is_empty())
    }
}

fn describe(reason: &Option<StopReason>) -> String {
    match reason {
        Some(StopReason::Saturated) => "saturated".into(),
        Some(StopReason::IterationLimit(n)) => format!("iteration limit ({n})"),
        Some(StopReason::NodeLimit(n)) => format!("node limit ({n})"),
        Some(StopReason::TimeLimit(t)) => format!("time limit ({t:.2} s)"),
        Some(StopReason::Other(s)) => s.clone(),
        None => "not run".into(),
    }
}

/// Runs recognition on `graph` and substitutes every improved region root; a root between two
/// dense layers that the rules leave alone is fitted numerically ([`fit::fit`]) and substituted
/// when the fit is accepted.
pub fn recognize(graph: &mut Graph, limits: EgraphLimits, input_range: (f64, f64)) -> Result<Recognition, PassError> {
    let bridge::Bridge { egraph, roots, leaves, class_of } = bridge::graph_to_egraph(graph);
    if roots.is_empty() {
        return Ok(Recognition {
            stop_reason: "nothing to do".into(),
            iterations: 0,
            egraph_nodes: 0,
            substituted: vec![],
            activations: vec![],
        });
    }
    let before = Extractor::new(&egraph, ChipCost);
    let initial: Vec<f64> = roots.iter().map(|r| before.find_best_cost(class_of[r])).collect();
    // Before any rule runs, the smallest expression of a class is the subgraph as written
    // (with its constants folded): the reference the numeric check compares against.
    let written = Extractor::new(&egraph, AstSize);
    let originals: HashMap<Outlet, RecExpr<Act>> =
        roots.iter().map(|r| (*r, written.find_best(class_of[r]).1)).collect();
    let runner = Runner::default()
        .with_iter_limit(limits.iterations)
        .with_node_limit(limits.nodes)
        .with_time_limit(limits.time)
        .with_egraph(egraph)
        .run(rules::table());
    let after = Extractor::new(&runner.egraph, ChipCost);
    let mut ranges = Ranges { graph, originals: &originals, leaves: &leaves, memo: HashMap::new(), input: input_range };
    let mut plans = Vec::new();
    for (root, initial_cost) in roots.iter().zip(initial) {
        let (cost, expr) = after.find_best(runner.egraph.find(class_of[root]));
        let original = &originals[root];
        let variable = fit::single_variable(original);
        let range = variable.map(|v| ranges.of(leaves[&v]));
        let name = graph[root.node].name.clone().unwrap_or_else(|| format!("{}", root.node));
        let improved = cost < initial_cost;
        // A partial recognition (a chip activation inside host operations) is substituted as
        // before, but only a whole one counts as recognized by the rules.
        let partial = improved && has_chip_activation(&expr);
        if is_whole_activation(original) {
            // Already a chip activation (an ONNX `Relu`); constant arithmetic around it may
            // still have been simplified.
            let op = if has_op(original, "soft_rellif") { "soft_rellif" } else { "relu" };
            plans.push((*root, partial.then_some(expr), format!("`{name}`: {op} as written")));
        } else if improved && is_whole_activation(&expr) {
            let fired = rules_fired(original, limits);
            let fired = if fired.is_empty() { "of algebra only".to_string() } else { fired.join(", ") };
            let error = match range {
                Some((lo, hi)) => {
                    let (e, _) =
                        fit::max_error(|x| fit::eval(original, x), |x| fit::eval(&expr, x), &fit::probe(lo, hi));
                    format!("max error {e:.1e} on [{lo:.4}, {hi:.4}]")
                }
                None => "error not measured (more than one input)".into(),
            };
            let op = if has_op(&expr, "soft_rellif") { "soft_rellif" } else { "relu" };
            plans.push((*root, Some(expr), format!("`{name}`: {op} by rules {fired}; {error}")));
        } else if let (Some(v), Some((lo, hi))) = (variable, range)
            && between_dense_layers(graph, *root, &leaves, original)
        {
            let probe = format!("[{lo:.4}, {hi:.4}]");
            match fit::fit(|x| fit::eval(original, x), lo, hi) {
                Ok(f) => {
                    let note = format!(
                        "`{name}`: {} by fit (no rule matched); max error {:.1e} on {probe}",
                        f.family.describe(),
                        f.max_error
                    );
                    plans.push((*root, Some(f.family.to_expr(v)), note));
                }
                Err(e) => {
                    // Left as written, so that the error that stops compilation points at the
                    // exporter's nodes rather than at a half-recognized rewrite of them.
                    let note = format!("`{name}`: not recognized: {e} (probe {probe})");
                    plans.push((*root, None, note));
                }
            }
        } else if partial {
            plans.push((*root, Some(expr), String::new()));
        }
    }
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    let mut notes = Vec::new();
    for (root, expr, note) in plans {
        if !note.is_empty() {
            notes.push(note);
        }
        let Some(expr) = expr else { continue };
        let node = &graph[root.node];
        let name = node.name.clone().unwrap_or_else(|| format!("{}", root.node));
        let dtype = node.outputs[0].dtype;
        let new = bridge::rebuild(graph, &expr, &leaves, dtype, &name)
            .map_err(|reason| PassError::Node { node: graph.describe(root.node), reason })?;
        if graph.outlet_type(new) != graph.outlet_type(root) {
            // Recognition must never change a type; skip rather than break the graph.
            continue;
        }
        graph.replace_uses(root, new);
        for n in expr.as_ref() {
            let op = match n {
                Act::SoftRellif(_) => "soft_rellif",
                Act::Relu(_) => "relu",
                _ => continue,
            };
            *counts.entry(op.to_string()).or_default() += 1;
        }
    }
    // The replaced element-wise nodes are dead now; the pipeline's `dead-code` removes them.
    Ok(Recognition {
        stop_reason: describe(&runner.stop_reason),
        iterations: runner.iterations.len(),
        egraph_nodes: runner.egraph.total_size(),
        substituted: counts.into_iter().collect(),
        activations: notes,
    })
}

/// Whether `expr` is one chip activation with at most constant arithmetic around it (which
/// `fold-into-dense` moves into the layers): a whole recognition.
fn is_whole_activation(expr: &RecExpr<Act>) -> bool {
    let nodes = expr.as_ref();
    let is_num = |i: &egg::Id| matches!(nodes[usize::from(*i)], Act::Num(_));
    // Constant arithmetic down to the activation, then down to the variable below it.
    let mut seen_activation = false;
    let mut at = nodes.len() - 1;
    loop {
        match &nodes[at] {
            Act::Var(_) => return seen_activation,
            Act::Relu(x) | Act::SoftRellif([x, ..]) if !seen_activation => {
                seen_activation = true;
                at = usize::from(*x);
            }
            Act::Add([x, c]) | Act::Mul([x, c]) if is_num(c) => at = usize::from(*x),
            Act::Add([c, x]) | Act::Mul([c, x]) if is_num(c) => at = usize::from(*x),
            _ => return false,
        }
    }
}

fn has_op(expr: &RecExpr<Act>, op: &str) -> bool {
    expr.as_ref().iter().any(|n| match n {
        Act::SoftRellif(_) => op == "soft_rellif",
        Act::Relu(_) => op == "relu",
        _ => false,
    })
}

/// Whether the root reads one dense layer's value and is read by another dense layer: the
/// place of an activation in the chains s2act compiles.
fn between_dense_layers(
    graph: &Graph,
    root: Outlet,
    leaves: &HashMap<Symbol, Outlet>,
    original: &RecExpr<Act>,
) -> bool {
    let reads_dense = fit::single_variable(original)
        .and_then(|v| leaves.get(&v))
        .is_some_and(|o| matches!(graph[o.node].op, Op::Dense(_)));
    let read_by_dense = graph.consumers(root).iter().any(|(c, _)| matches!(graph[*c].op, Op::Dense(_)));
    reads_dense && read_by_dense
}

/// The recognition rules (not the algebra) that fire on `expr` alone, in table order: which
/// exporter form and which stages matched.
fn rules_fired(expr: &RecExpr<Act>, limits: EgraphLimits) -> Vec<String> {
    let runner = Runner::default()
        .with_iter_limit(limits.iterations)
        .with_node_limit(limits.nodes)
        .with_time_limit(limits.time)
        .with_expr(expr)
        .run(rules::table());
    let fired: std::collections::HashSet<Symbol> =
        runner.iterations.iter().flat_map(|i| i.applied.iter().filter(|(_, n)| **n > 0).map(|(r, _)| *r)).collect();
    rules::table()
        .iter()
        .filter(|r| fired.contains(&r.name) && !rules::ALGEBRA.contains(&r.name.as_str()))
        .map(|r| r.name.to_string())
        .collect()
}

/// Bounds on the values of outlets, computed on demand.
struct Ranges<'a> {
    graph: &'a Graph,
    originals: &'a HashMap<Outlet, RecExpr<Act>>,
    leaves: &'a HashMap<Symbol, Outlet>,
    memo: HashMap<Outlet, (f64, f64)>,
    input: (f64, f64),
}

impl Ranges<'_> {
    /// The range `o`'s values lie in; the input range where nothing better is known.
    fn of(&mut self, o: Outlet) -> (f64, f64) {
        if let Some(r) = self.memo.get(&o) {
            return *r;
        }
        let g = self.graph;
        let r = match &g[o.node].op {
            Op::Dense(d) => {
                let x = g.operands(o.node).first().map_or(self.input, |x| self.of(*x));
                dense_range(&d.weight, d.bias.as_ref(), x)
            }
            Op::Reshape { .. } | Op::Flatten { .. } | Op::Identity | Op::Cast { .. } => {
                g.operands(o.node).first().map_or(self.input, |x| self.of(*x))
            }
            _ => match self.originals.get(&o).and_then(|e| fit::single_variable(e).map(|v| (e, v))) {
                Some((expr, v)) => {
                    let (lo, hi) = self.of(self.leaves[&v]);
                    let values: Vec<f64> = fit::probe(lo, hi).iter().map(|&x| fit::eval(expr, x)).collect();
                    let (a, b) =
                        values.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), v| (a.min(*v), b.max(*v)));
                    if a.is_finite() && b.is_finite() { (a, b) } else { self.input }
                }
                None => self.input,
            },
        };
        // A constant layer or activation has a zero-width range; probe around it.
        let r = if r.1 - r.0 > 1e-9 { r } else { (r.0 - 1.0, r.1 + 1.0) };
        self.memo.insert(o, r);
        r
    }
}

/// Interval arithmetic through `x · Wᵀ + b` with every input value in `x`; the union over
/// the layer's outputs.
fn dense_range(weight: &Tensor, bias: Option<&Tensor>, (lo, hi): (f64, f64)) -> (f64, f64) {
    let (out, inp) = (weight.shape()[0], weight.shape().get(1).copied().unwrap_or(1));
    let w = weight.to_f64_vec();
    let b = bias.map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
    let (mut a, mut z) = (f64::INFINITY, f64::NEG_INFINITY);
    for j in 0..out {
        let row = &w[j * inp..(j + 1) * inp];
        let low: f64 = row.iter().map(|w| (w * lo).min(w * hi)).sum();
        let high: f64 = row.iter().map(|w| (w * lo).max(w * hi)).sum();
        a = a.min(b[j] + low);
        z = z.max(b[j] + high);
    }
    if a.is_finite() && z.is_finite() { (a, z) } else { (lo, hi) }
}
