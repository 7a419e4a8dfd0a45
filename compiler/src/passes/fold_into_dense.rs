//! `fold-into-dense`: scalar and per-feature constants around a `dense` go into its weights.

use s2act_ir::{Dense, Graph, NodeId, Op, Outlet, Phase, Tensor};

use super::canonicalize_dense::{float_tensor, row_vector};
use super::{Changed, Pass, PassContext, PassError};

/// Folds, to a fixpoint, constant arithmetic adjacent to a `dense` layer into its weights:
/// after it, `· s`, `/ s`, `−`, `+ c`, `− c`, `c −` (scalar `s`, `c` a scalar or one row);
/// before it (on its operand), `· v`, `/ v`, `+ v`, `− v`, `−` with `v` a scalar or one value
/// per input feature (this is how observation normalization folds into the first layer).
/// Only a node with a single reader is folded into, so no other user sees a changed value.
pub struct FoldIntoDense;

impl Pass for FoldIntoDense {
    fn name(&self) -> &'static str {
        "fold-into-dense"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Imported, Phase::Imported)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let mut total = 0;
        loop {
            let n = fold_additive_constants(graph) + fold_scaling(graph) + fold_before(graph);
            if n == 0 {
                break;
            }
            total += n;
        }
        if total > 0 {
            cx.notes.push(format!("folded {total} constant operation(s) into dense layers"));
        }
        Ok(total > 0)
    }
}

fn scalar_or_row(graph: &Graph, o: Outlet, n: usize) -> Option<Vec<f64>> {
    match &graph[o.node].op {
        Op::Const(t) if t.dtype().is_float() => row_vector(t, n),
        _ => None,
    }
}

/// The single reader of a dense node's result, if it has exactly one.
fn sole_reader(graph: &Graph, d: NodeId) -> Option<NodeId> {
    match graph.consumers(d.into()).as_slice() {
        [(c, _)] => Some(*c),
        _ => None,
    }
}

fn dense_nodes(graph: &Graph) -> Vec<NodeId> {
    graph.node_ids().into_iter().filter(|&n| matches!(graph[n].op, Op::Dense(_))).collect()
}

/// Applies `f(w, b)` to the layer's weight rows and bias and reroutes `reader`'s users to it.
fn rewrite_dense(graph: &mut Graph, d: NodeId, reader: NodeId, f: impl Fn(&mut [f64], &mut [f64])) {
    let Op::Dense(dense) = &graph[d].op else { unreachable!("a dense node") };
    let (out, inp) = (dense.out_features(), dense.in_features());
    let mut w = dense.weight.to_f64_vec();
    let mut b = dense.bias.as_ref().map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
    f(&mut w, &mut b);
    let like = dense.weight.clone();
    let has_bias = dense.bias.is_some() || b.iter().any(|&x| x != 0.0);
    graph[d].op = Op::Dense(Dense {
        weight: float_tensor(&like, vec![out, inp], w),
        bias: has_bias.then(|| float_tensor(&like, vec![out], b)),
    });
    graph.replace_uses(reader.into(), d.into());
    graph.remove(reader);
}

/// `dense + c`, `c + dense`, `dense − c`, `c − dense` with `c` a scalar or one row.
pub(crate) fn fold_additive_constants(graph: &mut Graph) -> usize {
    let mut n = 0;
    for d in dense_nodes(graph) {
        let Some(r) = sole_reader(graph, d) else { continue };
        if graph[r].outputs != graph[d].outputs {
            continue; // The addition broadcasts the layer's result to a larger shape.
        }
        let Op::Dense(dense) = &graph[d].op else { continue };
        let out = dense.out_features();
        let ops = graph.operands(r);
        let (add, c, negate_layer) = match (&graph[r].op, ops.as_slice()) {
            (Op::Add, [a, b]) if a.node == d => (1.0, scalar_or_row(graph, *b, out), false),
            (Op::Add, [a, b]) if b.node == d => (1.0, scalar_or_row(graph, *a, out), false),
            (Op::Sub, [a, b]) if a.node == d => (-1.0, scalar_or_row(graph, *b, out), false),
            (Op::Sub, [a, b]) if b.node == d => (1.0, scalar_or_row(graph, *a, out), true),
            _ => continue,
        };
        let Some(c) = c else { continue };
        rewrite_dense(graph, d, r, |w, b| {
            if negate_layer {
                w.iter_mut().for_each(|x| *x = -*x);
                b.iter_mut().for_each(|x| *x = -*x);
            }
            b.iter_mut().zip(&c).for_each(|(x, c)| *x += add * c);
        });
        n += 1;
    }
    n
}

/// `dense · s`, `s · dense`, `dense / s`, `−dense` with scalar `s`.
fn fold_scaling(graph: &mut Graph) -> usize {
    let mut n = 0;
    for d in dense_nodes(graph) {
        let Some(r) = sole_reader(graph, d) else { continue };
        if graph[r].outputs != graph[d].outputs {
            continue;
        }
        let ops = graph.operands(r);
        let scalar = |o: &Outlet| scalar_or_row(graph, *o, 1).map(|v| v[0]);
        let factor = match (&graph[r].op, ops.as_slice()) {
            (Op::Mul, [a, b]) if a.node == d => scalar(b),
            (Op::Mul, [a, b]) if b.node == d => scalar(a),
            (Op::Div, [a, b]) if a.node == d => scalar(b).filter(|&s| s != 0.0).map(|s| 1.0 / s),
            (Op::Neg, [_]) => Some(-1.0),
            _ => None,
        };
        let Some(f) = factor else { continue };
        rewrite_dense(graph, d, r, |w, b| {
            w.iter_mut().for_each(|x| *x *= f);
            b.iter_mut().for_each(|x| *x *= f);
        });
        n += 1;
    }
    n
}

/// Constant arithmetic on a dense layer's operand: `dense(x · v)`, `dense(x / v)`,
/// `dense(x + v)`, `dense(x − v)`, `dense(−x)`.
fn fold_before(graph: &mut Graph) -> usize {
    let mut n = 0;
    for d in dense_nodes(graph) {
        let Some(&x) = graph.operands(d).first() else { continue };
        let pre = x.node;
        // Only fold a producer read by this layer alone.
        if graph.consumers(x).len() != 1 {
            continue;
        }
        let Op::Dense(dense) = &graph[d].op else { continue };
        let (out, inp) = (dense.out_features(), dense.in_features());
        let ops = graph.operands(pre);
        let feature = |o: &Outlet| scalar_or_row(graph, *o, inp);
        // (value read by the layer, per-feature scale, per-feature offset)
        let step: Option<(Outlet, Vec<f64>, Vec<f64>)> = match (&graph[pre].op, ops.as_slice()) {
            (Op::Mul, [a, b]) => match (feature(b), feature(a)) {
                (Some(v), _) => Some((*a, v, vec![0.0; inp])),
                (None, Some(v)) => Some((*b, v, vec![0.0; inp])),
                _ => None,
            },
            (Op::Div, [a, b]) => feature(b)
                .filter(|v| v.iter().all(|&s| s != 0.0))
                .map(|v| (*a, v.iter().map(|s| 1.0 / s).collect(), vec![0.0; inp])),
            (Op::Add, [a, b]) => match (feature(b), feature(a)) {
                (Some(v), _) => Some((*a, vec![1.0; inp], v)),
                (None, Some(v)) => Some((*b, vec![1.0; inp], v)),
                _ => None,
            },
            (Op::Sub, [a, b]) => feature(b).map(|v| (*a, vec![1.0; inp], v.iter().map(|c| -c).collect())),
            (Op::Neg, [a]) => Some((*a, vec![-1.0; inp], vec![0.0; inp])),
            _ => None,
        };
        let Some((source, scale, offset)) = step else { continue };
        if graph.outlet_type(source) != graph.outlet_type(x) {
            continue; // The operation broadcast its operand; the layer needs the full shape.
        }
        // y = W (s ⊙ x + o) + b = (W diag s) x + (W o + b)
        let Op::Dense(dense) = &graph[d].op else { continue };
        let mut w = dense.weight.to_f64_vec();
        let mut b = dense.bias.as_ref().map_or_else(|| vec![0.0; out], Tensor::to_f64_vec);
        for j in 0..out {
            let row = &mut w[j * inp..(j + 1) * inp];
            b[j] += row.iter().zip(&offset).map(|(w, o)| w * o).sum::<f64>();
            row.iter_mut().zip(&scale).for_each(|(w, s)| *w *= s);
        }
        let like = dense.weight.clone();
        let has_bias = dense.bias.is_some() || b.iter().any(|&v| v != 0.0);
        graph[d].op = Op::Dense(Dense {
            weight: float_tensor(&like, vec![out, inp], w),
            bias: has_bias.then(|| float_tensor(&like, vec![out], b)),
        });
        graph.set_operands(d, &[source]);
        graph.remove(pre);
        n += 1;
    }
    n
}
