//! `require-canonical`: the gate from `imported` to `optimized`.

use s2act_ir::{Diagnostic, Graph, Op, Phase};

use super::{Changed, Pass, PassContext, PassError};

/// Moves the graph to the `optimized` phase if nothing blocks compilation, and otherwise lists
/// every blocking node at once: unsupported ONNX operators, `gemm`/`matmul` that could not
/// become `dense` (non-constant weights, transposed inputs, per-row biases), with what to do,
/// and dead nodes.
pub struct RequireCanonical;

impl Pass for RequireCanonical {
    fn name(&self) -> &'static str {
        "require-canonical"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Optimized)
    }

    fn run(&mut self, graph: &mut Graph, _cx: &mut PassContext) -> Result<Changed, PassError> {
        let mut problems = Vec::new();
        let live: std::collections::HashSet<_> = graph.live_nodes().into_iter().collect();
        for n in graph.canonical_order() {
            // The optimized phase has no dead nodes; a pass list without `dead-code` before the
            // gate is bad input, not a broken pass.
            if !live.contains(&n) && !matches!(graph[n].op, Op::Input { .. }) {
                let message = "dead node: no output depends on it (run `dead-code` before this gate)".into();
                problems.push(Diagnostic { node: Some(n), onnx_name: graph[n].name.clone(), message });
                continue;
            }
            let message = match &graph[n].op {
                Op::Unsupported(u) => {
                    let domain = if u.domain.is_empty() { String::new() } else { format!(" in domain `{}`", u.domain) };
                    format!("ONNX operator `{}`{domain} is not supported by s2act", u.op_type)
                }
                Op::Gemm(_) => "Gemm could not become a dense layer: s2act needs a constant weight, transA = 0 and a bias that is one row".into(),
                Op::MatMul => "MatMul could not become a dense layer: s2act needs a constant 2-D right operand".into(),
                Op::Cast { .. } | Op::Expand { .. } | Op::Identity => format!("`{}` is left after simplification", graph[n].op.name()),
                _ => continue,
            };
            problems.push(Diagnostic { node: Some(n), onnx_name: graph[n].name.clone(), message });
        }
        if problems.is_empty() { Ok(true) } else { Err(PassError::Unsupported(problems)) }
    }
}
