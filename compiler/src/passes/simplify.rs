//! `simplify`: removes operations that do not change their operand.

use s2act_ir::{Graph, Op, Outlet, Phase, TensorType, infer_types};

use super::{Changed, Pass, PassContext, PassError};

/// Removes `identity`; `cast`, `reshape` and `flatten` whose result type equals their
/// operand's; and `expand` whose every reader is an element-wise op that broadcasts to the
/// same result without it (exporters insert these around `where`).
pub struct Simplify;

impl Pass for Simplify {
    fn name(&self) -> &'static str {
        "simplify"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let mut removed = 0;
        for id in graph.topo_order().unwrap_or_default() {
            let Some(node) = graph.get(id) else { continue };
            let operand = match graph.operands(id).first() {
                Some(o) => *o,
                None => continue,
            };
            let same_type = graph.outlet_type(operand) == node.outputs.first();
            let removable = match &node.op {
                Op::Identity => true,
                Op::Cast { .. } | Op::Reshape { .. } | Op::Flatten { .. } => same_type,
                Op::Expand { .. } => expand_is_redundant(graph, id.into(), operand),
                _ => false,
            };
            if removable {
                graph.replace_uses(id.into(), operand);
                graph.remove(id);
                removed += 1;
            }
        }
        if removed > 0 {
            cx.notes.push(format!("removed {removed} no-op node(s)"));
        }
        Ok(removed > 0)
    }
}

/// Whether every reader of `expanded` gives the same result type when it reads `operand`.
fn expand_is_redundant(graph: &Graph, expanded: Outlet, operand: Outlet) -> bool {
    let consumers = graph.consumers(expanded);
    !consumers.is_empty()
        && consumers.iter().all(|&(c, _)| {
            let op = &graph[c].op;
            if !(op.is_binary_elementwise() || matches!(op, Op::Where)) {
                return false;
            }
            // Removing the expand rewires *every* slot that reads it, so the result type is
            // checked with all of them replaced at once (`mul(e, e)` reads it twice).
            let types: Vec<TensorType> = graph
                .operands(c)
                .iter()
                .map(|o| graph.outlet_type(if *o == expanded { operand } else { *o }).cloned().expect("exists"))
                .collect();
            let refs: Vec<&TensorType> = types.iter().collect();
            matches!(infer_types(op, &refs), Ok(Some(t)) if t == graph[c].outputs)
        })
}
