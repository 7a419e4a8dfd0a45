//! `dead-code`: removes nodes no graph output depends on.

use s2act_ir::{Graph, Op, Phase};

use super::{Changed, Pass, PassContext, PassError};

/// Removes every node from which no graph output can be reached; graph inputs stay, even
/// unused, because they are the model's interface.
pub struct DeadCode;

impl Pass for DeadCode {
    fn name(&self) -> &'static str {
        "dead-code"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let n = remove_dead(graph);
        if n > 0 {
            cx.notes.push(format!("removed {n} dead node(s)"));
        }
        Ok(n > 0)
    }
}

/// Removes dead nodes and returns how many were removed.
pub fn remove_dead(graph: &mut Graph) -> usize {
    let live: std::collections::HashSet<_> = graph.live_nodes().into_iter().collect();
    let dead: Vec<_> = graph
        .node_ids()
        .into_iter()
        .filter(|n| !live.contains(n) && !matches!(graph[*n].op, Op::Input { .. }))
        .collect();
    for &n in &dead {
        graph.remove(n);
    }
    dead.len()
}
