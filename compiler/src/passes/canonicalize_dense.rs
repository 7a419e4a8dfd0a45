//! `canonicalize-dense`: `Gemm` and `MatMul` (+ `Add`) with constant weights become `dense`.

use s2act_ir::{Dense, Gemm, Graph, Node, NodeId, Op, Outlet, Phase, Tensor, TensorData};

use super::fold_into_dense::fold_additive_constants;
use super::{Changed, Pass, PassContext, PassError};
use crate::tensor_ops::transpose;

/// Rewrites `gemm(x, W, c)` with constant `W` and `c` (any `alpha`, `beta`, `trans_b`;
/// `trans_a = 0`; `c` broadcastable to one row) and `matmul(x, W)` with constant 2-D `W` into
/// `dense` with the PyTorch `[out, in]` weight layout, then folds constant additions that
/// follow (the `MatMul + Add` pattern) into the bias. The node keeps the gemm's source name.
pub struct CanonicalizeDense;

impl Pass for CanonicalizeDense {
    fn name(&self) -> &'static str {
        "canonicalize-dense"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let mut n = 0;
        for id in graph.topo_order().unwrap_or_default() {
            let dense = match &graph[id].op {
                Op::Gemm(g) => gemm_to_dense(graph, id, *g),
                Op::MatMul => matmul_to_dense(graph, id),
                _ => None,
            };
            if let Some((dense, x)) = dense {
                let old = &graph[id];
                let node = Node { op: Op::Dense(dense), outputs: old.outputs.clone(), name: old.name.clone() };
                let new: Outlet = graph.add(node, &[x]).into();
                graph.replace_uses(id.into(), new);
                graph.remove(id);
                n += 1;
            }
        }
        let folded = fold_additive_constants(graph);
        if n + folded > 0 {
            cx.notes.push(format!("{n} gemm/matmul node(s) became dense, {folded} bias addition(s) folded"));
        }
        Ok(n + folded > 0)
    }
}

fn const_of(graph: &Graph, o: Outlet) -> Option<&Tensor> {
    match &graph[o.node].op {
        Op::Const(t) if t.dtype().is_float() => Some(t),
        _ => None,
    }
}

/// Builds a float tensor of `dtype` like `like` from `f64` values.
pub(crate) fn float_tensor(like: &Tensor, shape: Vec<usize>, values: Vec<f64>) -> Tensor {
    let data = match like.data() {
        TensorData::F64(_) => TensorData::F64(values),
        _ => TensorData::F32(values.into_iter().map(|v| v as f32).collect()),
    };
    Tensor::new(shape, data).expect("sizes agree")
}

fn gemm_to_dense(graph: &Graph, id: NodeId, g: Gemm) -> Option<(Dense, Outlet)> {
    let ops = graph.operands(id);
    let (x, w) = (ops[0], const_of(graph, ops[1])?);
    if g.trans_a || graph.outlet_type(x)?.rank() != 2 || w.shape().len() != 2 {
        return None;
    }
    let (rows, cols) = (w.shape()[0], w.shape()[1]);
    let (out, inp, wv) =
        if g.trans_b { (rows, cols, w.to_f64_vec()) } else { (cols, rows, transpose(&w.to_f64_vec(), rows, cols)) };
    let weight = float_tensor(w, vec![out, inp], wv.into_iter().map(|v| v * g.alpha).collect());
    let bias = match ops.get(2) {
        None => None,
        Some(&c) => {
            let c = const_of(graph, c)?;
            let per_row = row_vector(c, out)?;
            Some(float_tensor(w, vec![out], per_row.into_iter().map(|v| v * g.beta).collect()))
        }
    };
    Some((Dense { weight, bias }, x))
}

fn matmul_to_dense(graph: &Graph, id: NodeId) -> Option<(Dense, Outlet)> {
    let ops = graph.operands(id);
    let w = const_of(graph, ops[1])?;
    if w.shape().len() != 2 || graph.outlet_type(ops[0])?.rank() == 0 {
        return None;
    }
    let (k, n) = (w.shape()[0], w.shape()[1]);
    Some((Dense { weight: float_tensor(w, vec![n, k], transpose(&w.to_f64_vec(), k, n)), bias: None }, ops[0]))
}

/// A constant that broadcasts to one row of `n` values (`[]`, `[1]`, `[n]`, `[1, n]`, ...), as
/// that row; `None` if it varies along any other dimension.
pub(crate) fn row_vector(c: &Tensor, n: usize) -> Option<Vec<f64>> {
    let shape = c.shape();
    let last = shape.last().copied().unwrap_or(1);
    if shape.iter().rev().skip(1).any(|&d| d != 1) || !(last == 1 || last == n) {
        return None;
    }
    let v = c.to_f64_vec();
    Some(if last == 1 { vec![v[0]; n] } else { v })
}
