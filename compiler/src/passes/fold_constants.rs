//! `fold-constants`: evaluates nodes whose operands are all constants.

use std::collections::HashMap;

use s2act_ir::{Graph, Node, Op, Outlet, Phase};

use super::{Changed, Pass, PassContext, PassError};

/// Replaces every node whose operands are all constants by a constant holding its value
/// (computed by the reference interpreter), keeping the node's source name. Works in any
/// phase before quantization; leaves graph inputs, outputs and unsupported nodes alone.
pub struct FoldConstants;

impl Pass for FoldConstants {
    fn name(&self) -> &'static str {
        "fold-constants"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let n = fold_constants(graph);
        if n > 0 {
            cx.notes.push(format!("folded {n} node(s)"));
        }
        Ok(n > 0)
    }
}

/// Folds constant nodes in place and returns how many were folded.
pub fn fold_constants(graph: &mut Graph) -> usize {
    let mut folded = 0;
    for id in graph.topo_order().unwrap_or_default() {
        let op = &graph[id].op;
        if matches!(op, Op::Input { .. } | Op::Output { .. } | Op::Const(_) | Op::Unsupported(_) | Op::Lif(_)) {
            continue;
        }
        let operands = graph.operands(id);
        let consts: Option<Vec<&s2act_ir::Tensor>> = operands
            .iter()
            .map(|o| match &graph[o.node].op {
                Op::Const(t) if o.port == 0 => Some(t),
                _ => None,
            })
            .collect();
        let Some(consts) = consts else { continue };
        let Ok(value) = crate::interp::eval_op(op, &consts, &HashMap::new()) else { continue };
        if value.tensor_type() != graph[id].outputs[0] {
            continue; // A symbolic result type: leave it to run time.
        }
        let name = graph[id].name.clone();
        let ty = value.tensor_type();
        let new: Outlet = graph.add(Node { op: Op::Const(value), outputs: vec![ty], name }, &[]).into();
        graph.replace_uses(id.into(), new);
        graph.remove(id);
        folded += 1;
    }
    folded
}
