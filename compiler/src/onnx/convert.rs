//! Conversion of an ONNX graph's nodes into IR nodes.
//!
//! Values are tracked by ONNX name as one of three kinds: an IR value, a constant known at
//! compile time (materialized as a `const` node only when something reads it as a tensor, and
//! then once, so a shared scalar initializer stays one node), or a symbolic shape (a 1-D
//! integer vector whose entries may be the symbolic batch). Shape arithmetic is evaluated
//! here; everything else becomes a node whose type comes from IR type inference.
//!
//! Over 600 lines because it is one exhaustive conversion per ONNX operator (STYLE.md §1: the
//! match-per-op exception), with the shared value tracking it needs; each arm is short.

use std::collections::{HashMap, VecDeque};

use s2act_ir::{
    AttrValue, Dim, Gemm, Graph, Node, Op, Outlet, ReshapeDim, Tensor, TensorData, TensorType, Unsupported, infer_types,
};
use s2act_onnx::proto::attribute_proto::AttributeType;
use s2act_onnx::proto::tensor_shape_proto::dimension;
use s2act_onnx::proto::type_proto;
use s2act_onnx::proto::{AttributeProto, GraphProto, NodeProto, ValueInfoProto};

use super::ImportError;
use crate::tensor_ops::cast_tensor;
use s2act_onnx::{decode_tensor as decode, dtype_for};

/// A value known to the converter.
#[derive(Clone, Debug)]
enum Value {
    /// An IR value.
    Ir(Outlet),
    /// A compile-time constant, with the IR node it was materialized as (once read).
    Const { tensor: Tensor, name: String, node: Option<Outlet> },
    /// A shape vector (or one entry of it, when `scalar`) with possibly symbolic entries.
    Dims { dims: Vec<Dim>, scalar: bool },
}

struct Converter<'a> {
    graph: Graph,
    values: HashMap<String, Value>,
    declared: HashMap<&'a str, &'a ValueInfoProto>,
}

/// The node being converted, for error messages.
struct Cx<'n> {
    node: &'n NodeProto,
    name: String,
}

impl Cx<'_> {
    fn err(&self, reason: impl Into<String>) -> ImportError {
        ImportError::Node { node: self.name.clone(), op_type: self.node.op_type.clone(), reason: reason.into() }
    }

    fn bad_attr(&self, attr: &str, reason: impl Into<String>) -> ImportError {
        ImportError::BadAttribute {
            node: self.name.clone(),
            op_type: self.node.op_type.clone(),
            attr: attr.to_string(),
            reason: reason.into(),
        }
    }

    fn attr(&self, name: &str) -> Option<&AttributeProto> {
        self.node.attribute.iter().find(|a| a.name == name)
    }

    fn attr_kind(&self, a: &AttributeProto) -> Option<AttributeType> {
        a.type_.enum_value().ok().filter(|t| *t != AttributeType::UNDEFINED)
    }

    fn int(&self, name: &str, default: i64) -> Result<i64, ImportError> {
        match self.attr(name) {
            None => Ok(default),
            Some(a) if matches!(self.attr_kind(a), Some(AttributeType::INT) | None) => Ok(a.i),
            Some(_) => Err(self.bad_attr(name, "expected an integer")),
        }
    }

    fn float(&self, name: &str, default: f32) -> Result<f32, ImportError> {
        match self.attr(name) {
            None => Ok(default),
            Some(a) if matches!(self.attr_kind(a), Some(AttributeType::FLOAT) | None) => Ok(a.f),
            Some(_) => Err(self.bad_attr(name, "expected a float")),
        }
    }

    fn flag(&self, name: &str) -> Result<bool, ImportError> {
        match self.int(name, 0)? {
            0 => Ok(false),
            1 => Ok(true),
            v => Err(self.bad_attr(name, format!("expected 0 or 1, found {v}"))),
        }
    }
}

fn node_name(n: &NodeProto) -> String {
    if !n.name.is_empty() {
        n.name.clone()
    } else {
        n.output.first().filter(|o| !o.is_empty()).cloned().unwrap_or_else(|| n.op_type.clone())
    }
}

/// The operators whose constant operands are a layer's weights or biases.
const LAYER_OPS: [&str; 3] = ["Gemm", "MatMul", "Add"];

/// Refuses an initializer that a layer reads (as weight or bias) if it holds a NaN or an
/// infinity, naming the tensor, the first node that reads it and the first bad element.
fn check_layer_parameter(name: &str, tensor: &Tensor, nodes: &[NodeProto]) -> Result<(), ImportError> {
    let Some(reader) =
        nodes.iter().find(|n| LAYER_OPS.contains(&n.op_type.as_str()) && n.input.iter().any(|i| i == name))
    else {
        return Ok(());
    };
    let first_bad = match tensor.data() {
        TensorData::F32(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, f64::from(v[i]))),
        TensorData::F64(v) => v.iter().position(|x| !x.is_finite()).map(|i| (i, v[i])),
        _ => None,
    };
    let Some((flat, value)) = first_bad else { return Ok(()) };
    let mut coords = Vec::with_capacity(tensor.shape().len());
    let mut rest = flat;
    for &d in tensor.shape().iter().rev() {
        coords.push(rest % d.max(1));
        rest /= d.max(1);
    }
    coords.reverse();
    let coords: Vec<String> = coords.iter().map(usize::to_string).collect();
    Err(ImportError::NonFinite {
        tensor: name.to_string(),
        node: if reader.name.is_empty() { reader.op_type.clone() } else { reader.name.clone() },
        op_type: reader.op_type.clone(),
        index: format!("{flat} [{}]", coords.join(", ")),
        value: if value.is_nan() { "NaN".into() } else { value.to_string() },
    })
}

/// Converts the graph `g` whose (function-inlined) nodes are `nodes`.
pub(crate) fn convert_graph(g: &GraphProto, nodes: &[NodeProto]) -> Result<Graph, ImportError> {
    let declared = g.value_info.iter().chain(&g.output).chain(&g.input).map(|v| (v.name.as_str(), v)).collect();
    let mut cv = Converter {
        graph: Graph::new(if g.name.is_empty() { "model" } else { g.name.as_str() }),
        values: HashMap::new(),
        declared,
    };
    for init in &g.initializer {
        let tensor = decode(init).map_err(|reason| ImportError::BadValue {
            what: "initializer",
            name: init.name.clone(),
            reason,
        })?;
        check_layer_parameter(&init.name, &tensor, nodes)?;
        cv.values.insert(init.name.clone(), Value::Const { tensor, name: init.name.clone(), node: None });
    }
    for input in &g.input {
        if cv.values.contains_key(&input.name) {
            continue; // Older exporters list initializers among the inputs too.
        }
        let ty = value_type(input).map_err(|reason| ImportError::BadValue {
            what: "graph input",
            name: input.name.clone(),
            reason,
        })?;
        let outlet = cv.graph.add_input(input.name.clone(), ty);
        cv.values.insert(input.name.clone(), Value::Ir(outlet));
    }
    for i in topological_order(nodes, &cv.values)? {
        cv.convert_node(&nodes[i])?;
    }
    for out in &g.output {
        cv.add_graph_output(out)?;
    }
    Ok(cv.graph)
}

/// The node indices in an order where every value is defined before use.
fn topological_order(nodes: &[NodeProto], known: &HashMap<String, Value>) -> Result<Vec<usize>, ImportError> {
    let mut producer: HashMap<&str, usize> = HashMap::new();
    for (i, n) in nodes.iter().enumerate() {
        for o in n.output.iter().filter(|o| !o.is_empty()) {
            if known.contains_key(o) || producer.insert(o, i).is_some() {
                return Err(ImportError::DuplicateValue {
                    node: node_name(n),
                    op_type: n.op_type.clone(),
                    output: o.clone(),
                });
            }
        }
    }
    let mut pending = vec![0usize; nodes.len()];
    let mut users: Vec<Vec<usize>> = vec![Vec::new(); nodes.len()];
    for (i, n) in nodes.iter().enumerate() {
        for input in n.input.iter().filter(|s| !s.is_empty()) {
            match producer.get(input.as_str()) {
                Some(&p) => {
                    pending[i] += 1;
                    users[p].push(i);
                }
                None if known.contains_key(input) => {}
                None => {
                    return Err(ImportError::MissingValue {
                        node: node_name(n),
                        op_type: n.op_type.clone(),
                        input: input.clone(),
                    });
                }
            }
        }
    }
    let mut ready: VecDeque<usize> = (0..nodes.len()).filter(|&i| pending[i] == 0).collect();
    let mut order = Vec::with_capacity(nodes.len());
    while let Some(i) = ready.pop_front() {
        order.push(i);
        for &u in &users[i] {
            pending[u] -= 1;
            if pending[u] == 0 {
                ready.push_back(u);
            }
        }
    }
    if let Some(stuck) = (0..nodes.len()).find(|&i| pending[i] > 0) {
        return Err(ImportError::Cycle { node: node_name(&nodes[stuck]), op_type: nodes[stuck].op_type.clone() });
    }
    Ok(order)
}

/// A symbolic dimension name that the text format reads back as a name.
fn dim_name(raw: &str, index: usize) -> String {
    let mut s: String = raw.chars().map(|c| if c.is_alphanumeric() || c == '_' { c } else { '_' }).collect();
    if s.is_empty() {
        s = format!("d{index}");
    }
    if s.starts_with(|c: char| c.is_ascii_digit()) || matches!(s.as_str(), "true" | "false" | "inf" | "nan" | "tensor")
    {
        s = format!("d_{s}");
    }
    s
}

fn value_type(v: &ValueInfoProto) -> Result<TensorType, String> {
    let Some(type_proto::Value::TensorType(t)) = v.type_.as_ref().and_then(|t| t.value.as_ref()) else {
        return Err("not a tensor (sequences, maps and optionals are not supported)".into());
    };
    let dtype = dtype_for(t.elem_type)?;
    let shape = match t.shape.as_ref() {
        None => return Err("no shape is declared; s2act needs the rank of every graph input".into()),
        Some(s) => s
            .dim
            .iter()
            .enumerate()
            .map(|(i, d)| match &d.value {
                Some(dimension::Value::DimValue(n)) if *n > 0 => Ok(Dim::Fixed(*n as usize)),
                Some(dimension::Value::DimValue(n)) => Err(format!("dimension {i} is {n}; sizes must be positive")),
                Some(dimension::Value::DimParam(p)) => Ok(Dim::Sym(dim_name(p, i))),
                _ => Ok(Dim::Sym(dim_name("", i))),
            })
            .collect::<Result<_, _>>()?,
    };
    Ok(TensorType { dtype, shape })
}

impl Converter<'_> {
    fn get(&self, cx: &Cx, name: &str) -> Result<Value, ImportError> {
        self.values.get(name).cloned().ok_or_else(|| ImportError::MissingValue {
            node: cx.name.clone(),
            op_type: cx.node.op_type.clone(),
            input: name.to_string(),
        })
    }

    /// The operand in position `i` as an IR value, materializing constants.
    fn operand(&mut self, cx: &Cx, i: usize) -> Result<Outlet, ImportError> {
        let name =
            cx.node.input.get(i).filter(|s| !s.is_empty()).ok_or_else(|| cx.err(format!("input {i} is missing")))?;
        self.materialize(name).ok_or_else(|| cx.err(format!("input `{name}` is not defined")))
    }

    fn materialize(&mut self, name: &str) -> Option<Outlet> {
        let value = self.values.get_mut(name)?;
        Some(match value {
            Value::Ir(o) => *o,
            Value::Const { node: Some(o), .. } => *o,
            Value::Const { tensor, name: cname, node } => {
                let ty = tensor.tensor_type();
                let o = self.graph.add(Node::new(Op::Const(tensor.clone()), ty).named(cname.clone()), &[]).into();
                *node = Some(o);
                o
            }
            Value::Dims { dims, scalar } => {
                // A symbolic shape read as a tensor: its unknown entries become -1 (documented).
                let vals: Vec<i64> = dims.iter().map(|d| d.fixed().map_or(-1, |n| n as i64)).collect();
                let shape = if *scalar { vec![] } else { vec![vals.len()] };
                let t = Tensor::from_i64(shape, vals);
                let ty = t.tensor_type();
                let o = self.graph.add(Node::new(Op::Const(t.clone()), ty).named(name.to_string()), &[]).into();
                *value = Value::Const { tensor: t, name: name.to_string(), node: Some(o) };
                o
            }
        })
    }

    fn set_output(&mut self, cx: &Cx, i: usize, v: Value) {
        if let Some(name) = cx.node.output.get(i).filter(|s| !s.is_empty()) {
            self.values.insert(name.clone(), v);
        }
    }

    /// Adds an IR node reading `operands`, typed by inference, as output 0 of the ONNX node.
    fn emit(&mut self, cx: &Cx, op: Op, operands: &[Outlet]) -> Result<Outlet, ImportError> {
        let types: Vec<&TensorType> =
            operands.iter().map(|o| self.graph.outlet_type(*o).expect("operands exist")).collect();
        let outputs = match infer_types(&op, &types) {
            Ok(Some(t)) => t,
            Ok(None) => unreachable!("only inputs and unsupported ops have declared types"),
            Err(reason) => return Err(cx.err(reason)),
        };
        let id = self.graph.add(Node { op, outputs, name: Some(cx.name.clone()) }, operands);
        let o = Outlet::from(id);
        self.set_output(cx, 0, Value::Ir(o));
        Ok(o)
    }

    fn const_input(&self, cx: &Cx, i: usize) -> Result<Option<Tensor>, ImportError> {
        let Some(name) = cx.node.input.get(i).filter(|s| !s.is_empty()) else { return Ok(None) };
        Ok(match self.get(cx, name)? {
            Value::Const { tensor, .. } => Some(tensor),
            _ => None,
        })
    }

    /// An input that must be a compile-time shape: a constant integer vector or a symbolic
    /// shape.
    fn shape_input(&self, cx: &Cx, i: usize) -> Result<Vec<Dim>, ImportError> {
        let name = cx
            .node
            .input
            .get(i)
            .filter(|s| !s.is_empty())
            .ok_or_else(|| cx.err(format!("input {i} (the shape) is missing")))?;
        match self.get(cx, name)? {
            Value::Dims { dims, .. } => Ok(dims),
            Value::Const { tensor, .. } if tensor.dtype().is_int() && tensor.shape().len() <= 1 => {
                tensor.to_f64_vec().into_iter().map(|x| Ok(dim_from_i64(x as i64))).collect()
            }
            Value::Const { tensor, .. } => {
                Err(cx.err(format!("the shape input must be a 1-D integer tensor, found {}", tensor.tensor_type())))
            }
            Value::Ir(_) => Err(cx.err(format!("the shape input `{name}` is not constant at compile time"))),
        }
    }

    fn convert_node(&mut self, n: &NodeProto) -> Result<(), ImportError> {
        let cx = Cx { node: n, name: node_name(n) };
        let default_domain = n.domain.is_empty() || n.domain == "ai.onnx";
        if !default_domain {
            return self.unsupported(&cx);
        }
        let unary = |op: Op| Some(op);
        let simple = match n.op_type.as_str() {
            "Add" => unary(Op::Add),
            "Sub" => unary(Op::Sub),
            "Mul" => unary(Op::Mul),
            "Div" => unary(Op::Div),
            "Neg" => unary(Op::Neg),
            "Exp" => unary(Op::Exp),
            "Log" => unary(Op::Log),
            "Softplus" => unary(Op::Softplus),
            "Reciprocal" => unary(Op::Reciprocal),
            "Sigmoid" => unary(Op::Sigmoid),
            "Tanh" => unary(Op::Tanh),
            "Relu" => unary(Op::Relu),
            "Greater" => unary(Op::Greater),
            "Less" => unary(Op::Less),
            "Where" => unary(Op::Where),
            "MatMul" => unary(Op::MatMul),
            _ => None,
        };
        if let Some(op) = simple {
            let (arity, _) = op.arity();
            let operands = (0..arity).map(|i| self.operand(&cx, i)).collect::<Result<Vec<_>, _>>()?;
            self.emit(&cx, op, &operands)?;
            return Ok(());
        }
        match n.op_type.as_str() {
            "Gemm" => self.gemm(&cx),
            "Identity" => self.identity(&cx),
            "Flatten" => self.flatten(&cx),
            "Reshape" => self.reshape(&cx),
            "Cast" => self.cast(&cx),
            "Constant" => self.constant(&cx),
            "Shape" => self.shape(&cx),
            "Expand" => self.expand(&cx),
            "ConstantOfShape" => self.constant_of_shape(&cx),
            "Gather" => self.gather(&cx),
            "Unsqueeze" | "Squeeze" => self.squeeze_unsqueeze(&cx),
            "Concat" => self.concat(&cx),
            "Clip" => self.clip(&cx),
            "Max" | "Min" => self.max_min(&cx),
            _ => self.unsupported(&cx),
        }
    }

    fn gemm(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let g = Gemm {
            alpha: f64::from(cx.float("alpha", 1.0)?),
            beta: f64::from(cx.float("beta", 1.0)?),
            trans_a: cx.flag("transA")?,
            trans_b: cx.flag("transB")?,
        };
        let mut operands = vec![self.operand(cx, 0)?, self.operand(cx, 1)?];
        if cx.node.input.get(2).is_some_and(|s| !s.is_empty()) {
            operands.push(self.operand(cx, 2)?);
        }
        self.emit(cx, Op::Gemm(g), &operands)?;
        Ok(())
    }

    /// Adds `where(compare(x, bound), bound, x)` as output 0: the IR has no clamp, and this is
    /// the form the ReLU rules read. The comparison is named after the ONNX node with
    /// `suffix`, the `where` too unless it is `last`, which keeps the ONNX node's name.
    fn clamp_side(
        &mut self,
        cx: &Cx,
        (compare, suffix): (Op, &str),
        x: Outlet,
        bound: Outlet,
        last: bool,
    ) -> Result<Outlet, ImportError> {
        let c = self.emit(&Cx { node: cx.node, name: format!("{}/{suffix}", cx.name) }, compare, &[x, bound])?;
        let name = if last { cx.name.clone() } else { format!("{}/{suffix}/Where", cx.name) };
        self.emit(&Cx { node: cx.node, name }, Op::Where, &[c, bound, x])
    }

    /// `Clip(x, min, max)` (opset 11 and later: the bounds are optional inputs) as
    /// `where(x < min, min, x)` then `where(· > max, max, ·)`; the last node keeps the name.
    fn clip(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let x = self.operand(cx, 0)?;
        let present = |i: usize| cx.node.input.get(i).is_some_and(|s| !s.is_empty());
        let mut out = x;
        if present(1) {
            let lo = self.operand(cx, 1)?;
            out = self.clamp_side(cx, (Op::Less, "min"), out, lo, !present(2))?;
        }
        if present(2) {
            let hi = self.operand(cx, 2)?;
            out = self.clamp_side(cx, (Op::Greater, "max"), out, hi, true)?;
        }
        if out == x {
            self.emit(cx, Op::Identity, &[x])?;
        }
        Ok(())
    }

    /// Two-operand `Max(a, b)` as `where(a < b, b, a)` and `Min(a, b)` as `where(a > b, b, a)`
    /// (torch writes `clamp_min` and `maximum` this way); more operands are not supported.
    fn max_min(&mut self, cx: &Cx) -> Result<(), ImportError> {
        if cx.node.input.len() != 2 {
            return Err(cx.err(format!(
                "{} with {} operands is not supported (s2act reads two)",
                cx.node.op_type,
                cx.node.input.len()
            )));
        }
        let (a, b) = (self.operand(cx, 0)?, self.operand(cx, 1)?);
        let compare = if cx.node.op_type == "Max" { Op::Less } else { Op::Greater };
        let c = self.emit(&Cx { node: cx.node, name: format!("{}/compare", cx.name) }, compare, &[a, b])?;
        self.emit(cx, Op::Where, &[c, b, a])?;
        Ok(())
    }

    fn identity(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let name = cx.node.input.first().ok_or_else(|| cx.err("input 0 is missing"))?;
        match self.get(cx, name)? {
            Value::Ir(o) => {
                self.emit(cx, Op::Identity, &[o])?;
            }
            other => self.set_output(cx, 0, other),
        }
        Ok(())
    }

    fn flatten(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let x = self.operand(cx, 0)?;
        let rank = self.graph.outlet_type(x).expect("exists").rank() as i64;
        let axis = cx.int("axis", 1)?;
        let axis = if axis < 0 { axis + rank } else { axis };
        if !(0..=rank).contains(&axis) {
            return Err(cx.bad_attr("axis", format!("{axis} is outside 0..={rank} for a rank-{rank} input")));
        }
        self.emit(cx, Op::Flatten { axis: axis as usize }, &[x])?;
        Ok(())
    }

    fn reshape(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let allow_zero = cx.int("allowzero", 0)? != 0;
        let dims = self.shape_input(cx, 1)?;
        if let Some(t) = self.const_input(cx, 0)? {
            let shape = resolve_reshape(cx, t.shape(), &dims)?;
            let out = t.reshaped(shape).map_err(|e| cx.err(e))?;
            self.set_output(cx, 0, Value::Const { tensor: out, name: cx.name.clone(), node: None });
            return Ok(());
        }
        let target = dims
            .iter()
            .map(|d| match d {
                Dim::Fixed(0) if allow_zero => Err(cx.bad_attr("allowzero", "a zero-sized dimension is not supported")),
                Dim::Fixed(0) => Ok(ReshapeDim::Keep),
                Dim::Fixed(n) if *n == usize::MAX => Ok(ReshapeDim::Infer),
                Dim::Fixed(n) => Ok(ReshapeDim::Fixed(*n)),
                Dim::Sym(s) => Ok(ReshapeDim::Sym(s.clone())),
            })
            .collect::<Result<_, _>>()?;
        let x = self.operand(cx, 0)?;
        self.emit(cx, Op::Reshape { shape: target }, &[x])?;
        Ok(())
    }

    fn cast(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let to = dtype_for(cx.int("to", 0)? as i32).map_err(|e| cx.bad_attr("to", e))?;
        let name = cx.node.input.first().ok_or_else(|| cx.err("input 0 is missing"))?.clone();
        match self.get(cx, &name)? {
            Value::Const { tensor, .. } => {
                let out = cast_tensor(&tensor, to);
                self.set_output(cx, 0, Value::Const { tensor: out, name: cx.name.clone(), node: None });
            }
            Value::Dims { dims, scalar } if to.is_int() => self.set_output(cx, 0, Value::Dims { dims, scalar }),
            Value::Dims { .. } => return Err(cx.err(format!("casting a symbolic shape to {to} is not supported"))),
            Value::Ir(o) => {
                self.emit(cx, Op::Cast { to }, &[o])?;
            }
        }
        Ok(())
    }

    fn constant(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let a =
            cx.node.attribute.first().ok_or_else(|| cx.bad_attr("value", "a Constant needs one value attribute"))?;
        let tensor = match a.name.as_str() {
            "value" => decode(a.t.as_ref().ok_or_else(|| cx.bad_attr("value", "expected a tensor"))?)
                .map_err(|e| cx.bad_attr("value", e))?,
            "value_float" => Tensor::scalar_f32(a.f),
            "value_floats" => Tensor::from_f32(vec![a.floats.len()], a.floats.clone()),
            "value_int" => Tensor::from_i64(vec![], vec![a.i]),
            "value_ints" => Tensor::from_i64(vec![a.ints.len()], a.ints.clone()),
            other => return Err(cx.bad_attr(other, "this kind of Constant (sparse or string) is not supported")),
        };
        self.set_output(cx, 0, Value::Const { tensor, name: cx.name.clone(), node: None });
        Ok(())
    }

    fn shape(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let name = cx.node.input.first().ok_or_else(|| cx.err("input 0 is missing"))?;
        let dims: Vec<Dim> = match self.get(cx, name)? {
            Value::Ir(o) => self.graph.outlet_type(o).expect("exists").shape.clone(),
            Value::Const { tensor, .. } => tensor.shape().iter().map(|&n| Dim::Fixed(n)).collect(),
            Value::Dims { dims, scalar } => vec![Dim::Fixed(if scalar { 0 } else { dims.len() })],
        };
        let rank = dims.len() as i64;
        let clamp = |v: i64| (if v < 0 { v + rank } else { v }).clamp(0, rank) as usize;
        let (start, end) = (clamp(cx.int("start", 0)?), clamp(cx.int("end", rank)?));
        let dims = dims[start..end.max(start)].to_vec();
        self.set_output(cx, 0, dims_value(dims, false));
        Ok(())
    }

    fn expand(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let shape = self.shape_input(cx, 1)?;
        let x = self.operand(cx, 0)?;
        self.emit(cx, Op::Expand { shape }, &[x])?;
        Ok(())
    }

    fn constant_of_shape(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let dims = self.shape_input(cx, 0)?;
        let fill = match cx.attr("value") {
            None => Tensor::scalar_f32(0.0),
            Some(a) => decode(a.t.as_ref().ok_or_else(|| cx.bad_attr("value", "expected a one-element tensor"))?)
                .map_err(|e| cx.bad_attr("value", e))?,
        };
        if fill.len() != 1 {
            return Err(cx.bad_attr("value", format!("expected one element, found {}", fill.len())));
        }
        let scalar = fill.reshaped(vec![]).expect("one element");
        match dims.iter().map(Dim::fixed).collect::<Option<Vec<usize>>>() {
            Some(shape) => {
                let n: usize = shape.iter().product();
                let t = repeat_scalar(&scalar, shape, n);
                self.set_output(cx, 0, Value::Const { tensor: t, name: cx.name.clone(), node: None });
            }
            None => {
                // A symbolic size: broadcast the fill value at run time.
                let c: Outlet = self
                    .graph
                    .add(
                        Node::new(Op::Const(scalar.clone()), scalar.tensor_type()).named(format!("{}/value", cx.name)),
                        &[],
                    )
                    .into();
                self.emit(cx, Op::Expand { shape: dims }, &[c])?;
            }
        }
        Ok(())
    }

    fn gather(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let axis = cx.int("axis", 0)?;
        let data_name = cx.node.input.first().ok_or_else(|| cx.err("input 0 is missing"))?;
        let Some(indices) = self.const_input(cx, 1)? else { return self.unsupported(cx) };
        let idx: Vec<i64> = indices.to_f64_vec().into_iter().map(|x| x as i64).collect();
        match self.get(cx, data_name)? {
            Value::Dims { dims, scalar: false } if axis == 0 => {
                let picked = idx
                    .iter()
                    .map(|&i| {
                        let j = if i < 0 { i + dims.len() as i64 } else { i };
                        dims.get(j as usize).cloned().ok_or_else(|| {
                            cx.err(format!("index {i} is out of range for a shape of rank {}", dims.len()))
                        })
                    })
                    .collect::<Result<Vec<_>, _>>()?;
                self.set_output(cx, 0, dims_value(picked, indices.shape().is_empty()));
                Ok(())
            }
            Value::Const { tensor, .. } => {
                let out = gather_const(&tensor, axis, &idx, indices.shape()).map_err(|e| cx.err(e))?;
                self.set_output(cx, 0, Value::Const { tensor: out, name: cx.name.clone(), node: None });
                Ok(())
            }
            _ => self.unsupported(cx),
        }
    }

    fn squeeze_unsqueeze(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let squeeze = cx.node.op_type == "Squeeze";
        let axes: Option<Vec<i64>> = match self.const_input(cx, 1)? {
            Some(t) => Some(t.to_f64_vec().into_iter().map(|x| x as i64).collect()),
            None if cx.node.input.get(1).is_some_and(|s| !s.is_empty()) => {
                return Err(cx.err("the axes input must be constant"));
            }
            None => None,
        };
        let name = cx.node.input.first().ok_or_else(|| cx.err("input 0 is missing"))?.clone();
        match self.get(cx, &name)? {
            Value::Dims { dims, scalar } => {
                // Unsqueezing a scalar shape entry gives a 1-element shape; squeezing the reverse.
                let out = if squeeze {
                    dims_value(dims, true)
                } else if scalar {
                    dims_value(dims, false)
                } else {
                    return Err(cx.err("unsqueezing a shape vector is not supported"));
                };
                self.set_output(cx, 0, out);
                Ok(())
            }
            Value::Const { tensor, .. } => {
                let shape = squeeze_shape(
                    cx,
                    tensor.shape().iter().map(|&n| Dim::Fixed(n)).collect(),
                    axes.as_deref(),
                    squeeze,
                )?;
                let fixed: Vec<usize> = shape.iter().filter_map(Dim::fixed).collect();
                let out = tensor.reshaped(fixed).map_err(|e| cx.err(e))?;
                self.set_output(cx, 0, Value::Const { tensor: out, name: cx.name.clone(), node: None });
                Ok(())
            }
            Value::Ir(o) => {
                let shape = squeeze_shape(
                    cx,
                    self.graph.outlet_type(o).expect("exists").shape.clone(),
                    axes.as_deref(),
                    squeeze,
                )?;
                let target = shape.into_iter().map(|d| match d {
                    Dim::Fixed(n) => ReshapeDim::Fixed(n),
                    Dim::Sym(s) => ReshapeDim::Sym(s),
                });
                self.emit(cx, Op::Reshape { shape: target.collect() }, &[o])?;
                Ok(())
            }
        }
    }

    fn concat(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let axis = cx.int("axis", 0)?;
        let mut parts = Vec::new();
        for name in cx.node.input.iter().filter(|s| !s.is_empty()) {
            parts.push(self.get(cx, name)?);
        }
        let all_shapes = parts.iter().all(|p| match p {
            Value::Dims { scalar: false, .. } => true,
            Value::Const { tensor, .. } => tensor.dtype().is_int() && tensor.shape().len() == 1,
            _ => false,
        });
        if all_shapes && parts.iter().any(|p| matches!(p, Value::Dims { .. })) {
            let mut dims = Vec::new();
            for p in parts {
                match p {
                    Value::Dims { dims: d, .. } => dims.extend(d),
                    Value::Const { tensor, .. } => {
                        dims.extend(tensor.to_f64_vec().into_iter().map(|x| dim_from_i64(x as i64)))
                    }
                    Value::Ir(_) => unreachable!("checked above"),
                }
            }
            self.set_output(cx, 0, Value::Dims { dims, scalar: false });
            return Ok(());
        }
        let consts: Option<Vec<Tensor>> = parts
            .iter()
            .map(|p| if let Value::Const { tensor, .. } = p { Some(tensor.clone()) } else { None })
            .collect();
        match consts {
            Some(ts) => {
                let out = concat_const(&ts, axis).map_err(|e| cx.err(e))?;
                self.set_output(cx, 0, Value::Const { tensor: out, name: cx.name.clone(), node: None });
                Ok(())
            }
            None => self.unsupported(cx),
        }
    }

    fn unsupported(&mut self, cx: &Cx) -> Result<(), ImportError> {
        let mut operands = Vec::new();
        for name in &cx.node.input {
            if name.is_empty() {
                continue;
            }
            operands.push(self.materialize(name).ok_or_else(|| cx.err(format!("input `{name}` is not defined")))?);
        }
        let guess = operands
            .first()
            .and_then(|o| self.graph.outlet_type(*o))
            .cloned()
            .unwrap_or(TensorType::f32(Vec::<usize>::new()));
        let outputs: Vec<TensorType> = cx
            .node
            .output
            .iter()
            .map(|o| self.declared.get(o.as_str()).and_then(|v| value_type(v).ok()).unwrap_or_else(|| guess.clone()))
            .collect();
        let attrs = cx.node.attribute.iter().map(|a| (a.name.clone(), attr_value(a))).collect();
        let op =
            Op::Unsupported(Unsupported { op_type: cx.node.op_type.clone(), domain: cx.node.domain.clone(), attrs });
        let id = self.graph.add(Node { op, outputs, name: Some(cx.name.clone()) }, &operands);
        for (i, _) in cx.node.output.iter().enumerate() {
            self.set_output(cx, i, Value::Ir(Outlet::new(id, i as u16)));
        }
        Ok(())
    }

    fn add_graph_output(&mut self, out: &ValueInfoProto) -> Result<(), ImportError> {
        let err = |reason: String| ImportError::BadValue { what: "graph output", name: out.name.clone(), reason };
        let o =
            self.materialize(&out.name).ok_or_else(|| err("not produced by any node, input or initializer".into()))?;
        let ty = self.graph.outlet_type(o).expect("exists").clone();
        if let Ok(declared) = value_type(out)
            && !compatible(&declared, &ty)
        {
            return Err(err(format!("declared as {declared}, but the graph computes {ty}")));
        }
        self.graph.add_output(out.name.clone(), o);
        Ok(())
    }
}

fn dims_value(dims: Vec<Dim>, scalar: bool) -> Value {
    Value::Dims { dims, scalar }
}

/// ONNX writes -1 for "infer" in shape vectors; keep it as a marker size the callers map.
fn dim_from_i64(v: i64) -> Dim {
    if v < 0 { Dim::Fixed(usize::MAX) } else { Dim::Fixed(v as usize) }
}

/// Whether a declared output type agrees with the computed one (symbolic entries match
/// anything).
fn compatible(declared: &TensorType, computed: &TensorType) -> bool {
    declared.dtype == computed.dtype
        && declared.rank() == computed.rank()
        && declared
            .shape
            .iter()
            .zip(&computed.shape)
            .all(|(d, c)| matches!((d, c), (Dim::Sym(_), _) | (_, Dim::Sym(_))) || d == c)
}

fn resolve_reshape(cx: &Cx, input: &[usize], dims: &[Dim]) -> Result<Vec<usize>, ImportError> {
    let total: usize = input.iter().product();
    let mut out = Vec::with_capacity(dims.len());
    let mut infer = None;
    for (i, d) in dims.iter().enumerate() {
        match d {
            Dim::Fixed(usize::MAX) => {
                infer = Some(i);
                out.push(1);
            }
            Dim::Fixed(0) => {
                out.push(*input.get(i).ok_or_else(|| cx.err("reshape entry 0 has no input dimension to copy"))?)
            }
            Dim::Fixed(n) => out.push(*n),
            Dim::Sym(s) => return Err(cx.err(format!("cannot reshape a constant to the symbolic size {s}"))),
        }
    }
    if let Some(i) = infer {
        let known: usize = out.iter().product();
        if known == 0 || !total.is_multiple_of(known) {
            return Err(cx.err(format!("cannot reshape {input:?} with target {out:?}")));
        }
        out[i] = total / known;
    }
    Ok(out)
}

fn squeeze_shape(cx: &Cx, mut shape: Vec<Dim>, axes: Option<&[i64]>, squeeze: bool) -> Result<Vec<Dim>, ImportError> {
    if squeeze {
        let rank = shape.len() as i64;
        let mut drop: Vec<usize> = match axes {
            None => (0..shape.len()).filter(|&i| shape[i] == Dim::Fixed(1)).collect(),
            Some(a) => a.iter().map(|&x| (if x < 0 { x + rank } else { x }) as usize).collect(),
        };
        drop.sort_unstable();
        drop.dedup();
        for &i in drop.iter().rev() {
            if shape.get(i) != Some(&Dim::Fixed(1)) {
                return Err(cx.err(format!("cannot squeeze axis {i}: its size is not 1")));
            }
            shape.remove(i);
        }
    } else {
        let axes = axes.ok_or_else(|| cx.err("Unsqueeze needs axes"))?;
        let rank = (shape.len() + axes.len()) as i64;
        let mut norm: Vec<usize> = axes.iter().map(|&x| (if x < 0 { x + rank } else { x }) as usize).collect();
        norm.sort_unstable();
        for i in norm {
            if i > shape.len() {
                return Err(cx.err(format!("unsqueeze axis {i} is out of range")));
            }
            shape.insert(i, Dim::Fixed(1));
        }
    }
    Ok(shape)
}

fn repeat_scalar(scalar: &Tensor, shape: Vec<usize>, n: usize) -> Tensor {
    let data = match scalar.data() {
        TensorData::F32(v) => TensorData::F32(vec![v[0]; n]),
        TensorData::F64(v) => TensorData::F64(vec![v[0]; n]),
        TensorData::I8(v) => TensorData::I8(vec![v[0]; n]),
        TensorData::I16(v) => TensorData::I16(vec![v[0]; n]),
        TensorData::I32(v) => TensorData::I32(vec![v[0]; n]),
        TensorData::I64(v) => TensorData::I64(vec![v[0]; n]),
        TensorData::U8(v) => TensorData::U8(vec![v[0]; n]),
        TensorData::Bool(v) => TensorData::Bool(vec![v[0]; n]),
    };
    Tensor::new(shape, data).expect("n matches the shape")
}

fn gather_const(t: &Tensor, axis: i64, idx: &[i64], idx_shape: &[usize]) -> Result<Tensor, String> {
    let rank = t.shape().len() as i64;
    let axis = if axis < 0 { axis + rank } else { axis };
    if !(0..rank).contains(&axis) {
        return Err(format!("gather axis {axis} is out of range for rank {rank}"));
    }
    let axis = axis as usize;
    let dim = t.shape()[axis];
    let outer: usize = t.shape()[..axis].iter().product();
    let inner: usize = t.shape()[axis + 1..].iter().product();
    let mut positions = Vec::with_capacity(outer * idx.len() * inner);
    for o in 0..outer {
        for &i in idx {
            let j = if i < 0 { i + dim as i64 } else { i };
            if !(0..dim as i64).contains(&j) {
                return Err(format!("gather index {i} is out of range for size {dim}"));
            }
            for k in 0..inner {
                positions.push((o * dim + j as usize) * inner + k);
            }
        }
    }
    let mut shape = t.shape()[..axis].to_vec();
    shape.extend_from_slice(idx_shape);
    shape.extend_from_slice(&t.shape()[axis + 1..]);
    Tensor::new(shape, crate::tensor_ops::select(t.data(), &positions))
}

fn concat_const(ts: &[Tensor], axis: i64) -> Result<Tensor, String> {
    let first = ts.first().ok_or("concat has no inputs")?;
    let rank = first.shape().len() as i64;
    let axis = if axis < 0 { axis + rank } else { axis };
    if !(0..rank).contains(&axis) {
        return Err(format!("concat axis {axis} is out of range for rank {rank}"));
    }
    let axis = axis as usize;
    for t in ts {
        if t.dtype() != first.dtype() || t.shape().len() != first.shape().len() {
            return Err("concat inputs differ in type or rank".into());
        }
        if t.shape().iter().enumerate().any(|(i, &d)| i != axis && d != first.shape()[i]) {
            return Err("concat inputs differ outside the concatenation axis".into());
        }
    }
    let outer: usize = first.shape()[..axis].iter().product();
    let mut sources = Vec::new();
    for o in 0..outer {
        for (ti, t) in ts.iter().enumerate() {
            let chunk: usize = t.shape()[axis..].iter().product();
            sources.extend((0..chunk).map(|k| (ti, o * chunk + k)));
        }
    }
    let mut shape = first.shape().to_vec();
    shape[axis] = ts.iter().map(|t| t.shape()[axis]).sum();
    let data = match first.data() {
        TensorData::F32(_) => {
            TensorData::F32(sources.iter().map(|&(t, i)| ts[t].as_f32().expect("same dtype")[i]).collect())
        }
        TensorData::I64(_) => {
            TensorData::I64(sources.iter().map(|&(t, i)| ts[t].as_i64().expect("same dtype")[i]).collect())
        }
        _ => {
            let widened: Vec<f64> = sources.iter().map(|&(t, i)| ts[t].data().get_f64(i)).collect();
            return Ok(cast_tensor(&Tensor::new(shape, TensorData::F64(widened))?, first.dtype()));
        }
    };
    Tensor::new(shape, data)
}

/// An ONNX attribute as an IR attribute value (for unsupported operators).
fn attr_value(a: &AttributeProto) -> AttrValue {
    let kind = a.type_.enum_value().unwrap_or(AttributeType::UNDEFINED);
    let text = |b: &[u8]| String::from_utf8_lossy(b).into_owned();
    match kind {
        AttributeType::FLOAT => AttrValue::Float(f64::from(a.f)),
        AttributeType::INT => AttrValue::Int(a.i),
        AttributeType::STRING => AttrValue::Str(text(&a.s)),
        AttributeType::TENSOR => match a.t.as_ref().map(decode) {
            Some(Ok(t)) => AttrValue::Tensor(t),
            _ => AttrValue::Str("<undecodable tensor>".into()),
        },
        AttributeType::FLOATS => AttrValue::List(a.floats.iter().map(|&f| AttrValue::Float(f64::from(f))).collect()),
        AttributeType::INTS => AttrValue::List(a.ints.iter().map(|&i| AttrValue::Int(i)).collect()),
        AttributeType::STRINGS => AttrValue::List(a.strings.iter().map(|s| AttrValue::Str(text(s))).collect()),
        AttributeType::GRAPH | AttributeType::GRAPHS => AttrValue::Str("<subgraph>".into()),
        _ => AttrValue::Str(format!("<{kind:?} attribute>")),
    }
}
