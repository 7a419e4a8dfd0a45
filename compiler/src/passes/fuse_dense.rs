//! `fuse-dense`: two `dense` layers with nothing between them become one.

use s2act_ir::{Dense, Graph, Op, Phase, Tensor};

use super::canonicalize_dense::float_tensor;
use super::{Changed, Pass, PassContext, PassError};

/// Replaces `dense₂(dense₁(x))`, where `dense₁` has no other reader, by one layer with
/// `W = W₂ W₁` and `b = W₂ b₁ + b₂` (computed in `f64`), named after `dense₂`.
pub struct FuseDense;

impl Pass for FuseDense {
    fn name(&self) -> &'static str {
        "fuse-dense"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let mut n = 0;
        for second in graph.topo_order().unwrap_or_default() {
            let Some(Op::Dense(d2)) = graph.get(second).map(|n| &n.op) else { continue };
            let inner = graph.operands(second)[0];
            let Op::Dense(d1) = &graph[inner.node].op else { continue };
            if graph.consumers(inner).len() != 1 {
                continue;
            }
            let fused = fuse(d1, d2);
            let source = graph.operands(inner.node)[0];
            graph[second].op = Op::Dense(fused);
            graph.set_operands(second, &[source]);
            graph.remove(inner.node);
            n += 1;
        }
        if n > 0 {
            cx.notes.push(format!("fused {n} pair(s) of dense layers"));
        }
        Ok(n > 0)
    }
}

fn fuse(d1: &Dense, d2: &Dense) -> Dense {
    let (k, m, n) = (d1.in_features(), d1.out_features(), d2.out_features());
    let (w1, w2) = (d1.weight.to_f64_vec(), d2.weight.to_f64_vec());
    let b1 = d1.bias.as_ref().map_or_else(|| vec![0.0; m], Tensor::to_f64_vec);
    let b2 = d2.bias.as_ref().map_or_else(|| vec![0.0; n], Tensor::to_f64_vec);
    let mut w = vec![0.0; n * k];
    let mut b = b2;
    for i in 0..n {
        for j in 0..m {
            let a = w2[i * m + j];
            b[i] += a * b1[j];
            for c in 0..k {
                w[i * k + c] += a * w1[j * k + c];
            }
        }
    }
    let has_bias = d1.bias.is_some() || d2.bias.is_some();
    Dense {
        weight: float_tensor(&d2.weight, vec![n, k], w),
        bias: has_bias.then(|| float_tensor(&d2.weight, vec![n], b)),
    }
}
