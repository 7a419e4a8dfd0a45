//! Conversion between the IR and the activation e-graph: element-wise nodes go in, extracted
//! expressions come back out as IR nodes.

use std::collections::HashMap;

use egg::{Id, Language, RecExpr, Symbol};
use s2act_ir::{DType, Graph, Node, NodeId, Op, Outlet, SoftRellif, Tensor, TensorType, infer_types};

use super::lang::{Act, ActGraph, Scalar};

/// The element-wise part of a graph inside an e-graph.
pub struct Bridge {
    /// The e-graph holding every element-wise node.
    pub egraph: ActGraph,
    /// The e-class of each IR value that went in.
    pub class_of: HashMap<Outlet, Id>,
    /// IR values that leave the element-wise region (read by a non-element-wise node or a
    /// graph output): the places where a recognized activation can be substituted.
    pub roots: Vec<Outlet>,
    /// The IR value each opaque leaf stands for.
    pub leaves: HashMap<Symbol, Outlet>,
}

/// Whether a node belongs to the element-wise region: the element-wise ops, and a cast of a
/// comparison to a float (torch's `x * (x > 0)`), which the e-graph reads as `where(c, 1, 0)`.
pub fn is_elementwise(graph: &Graph, n: NodeId) -> bool {
    let op = &graph[n].op;
    op.is_unary_elementwise() && !matches!(op, Op::Identity)
        || op.is_binary_elementwise()
        || matches!(op, Op::Where)
        || is_mask_cast(graph, n)
}

fn is_mask_cast(graph: &Graph, n: NodeId) -> bool {
    let Op::Cast { to } = graph[n].op else { return false };
    let operand = graph.operands(n).first().and_then(|o| graph.outlet_type(*o).map(|t| t.dtype));
    to.is_float() && operand == Some(DType::Bool)
}

/// Puts every element-wise node of `graph` into a fresh e-graph.
pub fn graph_to_egraph(graph: &Graph) -> Bridge {
    let mut b =
        Bridge { egraph: ActGraph::default(), class_of: HashMap::new(), roots: Vec::new(), leaves: HashMap::new() };
    let order = graph.topo_order().unwrap_or_default();
    for &n in &order {
        if !is_elementwise(graph, n) {
            continue;
        }
        let mut children: Vec<Id> = graph.operands(n).into_iter().map(|o| b.class(graph, o)).collect();
        if matches!(graph[n].op, Op::Cast { .. }) {
            children.push(b.egraph.add(Act::Num(Scalar::new(1.0))));
            children.push(b.egraph.add(Act::Num(Scalar::new(0.0))));
        }
        let node = to_act(&graph[n].op, &children);
        let id = b.egraph.add(node);
        b.class_of.insert(n.into(), id);
    }
    for &n in &order {
        if !is_elementwise(graph, n) {
            continue;
        }
        let outlet = Outlet::from(n);
        let leaves_region = graph.consumers(outlet).iter().any(|(c, _)| !is_elementwise(graph, *c));
        if leaves_region {
            b.roots.push(outlet);
        }
    }
    b
}

impl Bridge {
    fn class(&mut self, graph: &Graph, o: Outlet) -> Id {
        if let Some(&id) = self.class_of.get(&o) {
            return id;
        }
        let id = match scalar_const(graph, o.node) {
            Some(v) => self.egraph.add(Act::Num(Scalar::new(v))),
            None => {
                let sym = Symbol::from(format!("%{}.{}", o.node.0, o.port));
                self.leaves.insert(sym, o);
                self.egraph.add(Act::Var(sym))
            }
        };
        self.class_of.insert(o, id);
        id
    }
}

/// The value of a one-element floating constant node.
fn scalar_const(graph: &Graph, n: NodeId) -> Option<f64> {
    match &graph[n].op {
        Op::Const(t) if t.len() == 1 && t.dtype().is_float() => t.scalar_value(),
        _ => None,
    }
}

fn to_act(op: &Op, c: &[Id]) -> Act {
    match op {
        Op::Add => Act::Add([c[0], c[1]]),
        Op::Sub => Act::Sub([c[0], c[1]]),
        Op::Mul => Act::Mul([c[0], c[1]]),
        Op::Div => Act::Div([c[0], c[1]]),
        Op::Neg => Act::Neg(c[0]),
        Op::Reciprocal => Act::Recip(c[0]),
        Op::Exp => Act::Exp(c[0]),
        Op::Log => Act::Log(c[0]),
        Op::Softplus => Act::Softplus(c[0]),
        Op::Sigmoid => Act::Sigmoid(c[0]),
        Op::Tanh => Act::Tanh(c[0]),
        Op::Relu => Act::Relu(c[0]),
        Op::Greater => Act::Gt([c[0], c[1]]),
        Op::Less => Act::Lt([c[0], c[1]]),
        // A mask cast: its operand, then the 1 and 0 that `graph_to_egraph` appended.
        Op::Where | Op::Cast { .. } => Act::Where([c[0], c[1], c[2]]),
        other => unreachable!("`{}` is not element-wise", other.name()),
    }
}

/// Builds IR nodes for `expr` (an extraction rooted at its last node) and returns the value of
/// its root. New nodes are named after `name`; scalar constants become `dtype` scalars.
pub fn rebuild(
    graph: &mut Graph,
    expr: &RecExpr<Act>,
    leaves: &HashMap<Symbol, Outlet>,
    dtype: DType,
    name: &str,
) -> Result<Outlet, String> {
    let nodes = expr.as_ref();
    let mut made: Vec<Outlet> = Vec::with_capacity(nodes.len());
    let mut consts: HashMap<u64, Outlet> = HashMap::new();
    let num = |i: Id| match &nodes[usize::from(i)] {
        Act::Num(n) => Some(n.get()),
        _ => None,
    };
    for (idx, node) in nodes.iter().enumerate() {
        let is_root = idx + 1 == nodes.len();
        let node_name = if is_root { name.to_string() } else { format!("{name}/{idx}") };
        let mut scalar = |graph: &mut Graph, v: f64| -> Outlet {
            *consts.entry(v.to_bits()).or_insert_with(|| {
                let t = match dtype {
                    DType::F64 => Tensor::new(vec![], s2act_ir::TensorData::F64(vec![v])).expect("scalar"),
                    _ => Tensor::scalar_f32(v as f32),
                };
                let ty = t.tensor_type();
                graph.add(Node::new(Op::Const(t), ty).named(format!("{name}/const")), &[]).into()
            })
        };
        let out = match node {
            Act::Var(s) => *leaves.get(s).ok_or_else(|| format!("unknown leaf {s}"))?,
            Act::Num(n) => scalar(graph, n.get()),
            Act::SoftRellif([x, g, v, tm, tr, a]) => {
                let snap = |v: f64| if dtype == DType::F32 { super::rules::snap_to_f32(v) } else { v };
                let p =
                    |i: &Id| num(*i).map(snap).ok_or_else(|| "soft-rellif parameters must be constants".to_string());
                let op = Op::SoftRellif(SoftRellif {
                    gamma: p(g)?,
                    v_th: p(v)?,
                    tau_m: p(tm)?,
                    tau_ref: p(tr)?,
                    amplitude: p(a)?,
                });
                emit(graph, op, &[made[usize::from(*x)]], &node_name)?
            }
            Act::Log1p(u) => {
                // The IR has no log1p: write it back as exporters do, log(u + 1).
                let one = scalar(graph, 1.0);
                let sum = emit(graph, Op::Add, &[made[usize::from(*u)], one], &format!("{node_name}/add"))?;
                emit(graph, Op::Log, &[sum], &node_name)?
            }
            other => {
                let op = from_act(other).ok_or_else(|| format!("cannot lower `{other}` back to the IR"))?;
                let operands: Vec<Outlet> = other.children().iter().map(|c| made[usize::from(*c)]).collect();
                emit(graph, op, &operands, &node_name)?
            }
        };
        made.push(out);
    }
    made.last().copied().ok_or_else(|| "empty expression".into())
}

fn emit(graph: &mut Graph, op: Op, operands: &[Outlet], name: &str) -> Result<Outlet, String> {
    let types: Vec<&TensorType> = operands.iter().map(|o| graph.outlet_type(*o).expect("operand exists")).collect();
    let outputs = infer_types(&op, &types)?.ok_or("untyped op")?;
    Ok(graph.add(Node { op, outputs, name: Some(name.to_string()) }, operands).into())
}

fn from_act(a: &Act) -> Option<Op> {
    Some(match a {
        Act::Add(_) => Op::Add,
        Act::Sub(_) => Op::Sub,
        Act::Mul(_) => Op::Mul,
        Act::Div(_) => Op::Div,
        Act::Neg(_) => Op::Neg,
        Act::Recip(_) => Op::Reciprocal,
        Act::Exp(_) => Op::Exp,
        Act::Softplus(_) => Op::Softplus,
        Act::Sigmoid(_) => Op::Sigmoid,
        Act::Tanh(_) => Op::Tanh,
        Act::Relu(_) => Op::Relu,
        Act::Gt(_) => Op::Greater,
        Act::Lt(_) => Op::Less,
        Act::Where(_) => Op::Where,
        Act::Log(_) => Op::Log,
        _ => return None,
    })
}
