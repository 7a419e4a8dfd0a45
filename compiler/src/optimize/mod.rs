//! `recognize-activations`: finds ReLU and soft-ReLLIF in the element-wise subgraphs that
//! exporters write, with an e-graph (egg), and replaces them by `relu` and `soft_rellif` nodes
//! with exactly extracted parameters.
//!
//! [`lang`] defines the e-graph language and constant folding, [`rules`] the rule table,
//! [`cost`] the chip cost model used for extraction, and [`bridge`] the conversion between the
//! IR and the e-graph. The runner always has explicit iteration, node and time limits, and
//! the pass report says why it stopped.

pub mod bridge;
pub mod cost;
pub mod lang;
pub mod rules;
#[cfg(test)]
mod tests;

use std::time::Duration;

use egg::{Extractor, Runner, StopReason};
use s2act_ir::{Graph, Phase};

use crate::passes::{Changed, Pass, PassContext, PassError};
use cost::{ChipCost, has_chip_activation};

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
}

impl RecognizeActivations {
    /// A pass with the given runner limits.
    pub fn new(limits: EgraphLimits) -> RecognizeActivations {
        RecognizeActivations { limits }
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
}

impl Pass for RecognizeActivations {
    fn name(&self) -> &'static str {
        "recognize-activations"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let r = recognize(graph, self.limits)?;
        let subs: Vec<String> = r.substituted.iter().map(|(op, n)| format!("{n} {op}")).collect();
        cx.notes.push(format!(
            "egg stopped: {} after {} iteration(s), {} e-nodes; substituted: {}",
            r.stop_reason,
            r.iterations,
            r.egraph_nodes,
            if subs.is_empty() { "nothing".into() } else { subs.join(", ") }
        ));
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

/// Runs recognition on `graph` and substitutes every improved region root.
pub fn recognize(graph: &mut Graph, limits: EgraphLimits) -> Result<Recognition, PassError> {
    let bridge::Bridge { egraph, roots, leaves, class_of } = bridge::graph_to_egraph(graph);
    if roots.is_empty() {
        return Ok(Recognition {
            stop_reason: "nothing to do".into(),
            iterations: 0,
            egraph_nodes: 0,
            substituted: vec![],
        });
    }
    let before = Extractor::new(&egraph, ChipCost);
    let initial: Vec<f64> = roots.iter().map(|r| before.find_best_cost(class_of[r])).collect();
    let runner = Runner::default()
        .with_iter_limit(limits.iterations)
        .with_node_limit(limits.nodes)
        .with_time_limit(limits.time)
        .with_egraph(egraph)
        .run(rules::table());
    let after = Extractor::new(&runner.egraph, ChipCost);
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for (root, initial_cost) in roots.iter().zip(initial) {
        let class = runner.egraph.find(class_of[root]);
        let (cost, expr) = after.find_best(class);
        let improved = cost < initial_cost;
        if !improved || !has_chip_activation(&expr) {
            continue;
        }
        let node = &graph[root.node];
        let name = node.name.clone().unwrap_or_else(|| format!("{}", root.node));
        let dtype = node.outputs[0].dtype;
        let new = bridge::rebuild(graph, &expr, &leaves, dtype, &name)
            .map_err(|reason| PassError::Node { node: graph.describe(root.node), reason })?;
        if graph.outlet_type(new) != graph.outlet_type(*root) {
            // Recognition must never change a type; skip rather than break the graph.
            continue;
        }
        graph.replace_uses(*root, new);
        for n in expr.as_ref() {
            let op = match n {
                lang::Act::SoftRellif(_) => "soft_rellif",
                lang::Act::Relu(_) => "relu",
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
    })
}
