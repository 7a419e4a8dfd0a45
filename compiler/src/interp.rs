//! The reference float interpreter: evaluates a graph of any phase on concrete inputs.
//!
//! It is the yardstick for every conversion error s2act reports, so it favors accuracy over
//! speed: element-wise arithmetic on `f32` tensors is computed in `f64` and rounded once
//! (which is exactly IEEE `f32` arithmetic for `+ − × ÷` and more accurate than `f32` libm for
//! the transcendental functions), and dense layers accumulate in `f64`. Quantized `lif`
//! populations are evaluated with their dequantized integers through the rate model they
//! approximate (see [`LifLayer`]), which isolates quantization error from spiking error.

use std::collections::HashMap;

use crate::tensor_ops::{cast_tensor, transpose};
use s2act_ir::{
    DType, Dense, Dim, Gemm, Graph, LifInput, LifLayer, LifRole, NodeId, Op, Outlet, ReshapeDim, Tensor, TensorData,
};

/// Why a graph could not be evaluated.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    /// Bad input: the inputs do not match the graph's inputs.
    #[error("input `{name}`: {reason}")]
    Input {
        /// Input name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: a node cannot be evaluated (an unsupported operator, or operands whose
    /// run-time shapes do not fit).
    #[error("{node}: {reason}")]
    Node {
        /// The node, as `%id (op `name`)`.
        node: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: the graph has a cycle (it does not verify).
    #[error("the graph has a cycle through {0}")]
    Cycle(String),
}

/// Evaluates `graph` on `inputs` (one tensor per graph input, in order) and returns one tensor
/// per graph output, in order.
pub fn eval(graph: &Graph, inputs: &[Tensor]) -> Result<Vec<Tensor>, EvalError> {
    let values = eval_values(graph, inputs)?;
    Ok(graph.outputs.iter().map(|o| values[&Outlet::from(*o)].clone()).collect())
}

/// Evaluates `graph` on `inputs` and returns the value of every live node (for calibration,
/// which needs each layer's activations).
pub fn eval_values(graph: &Graph, inputs: &[Tensor]) -> Result<HashMap<Outlet, Tensor>, EvalError> {
    let order = graph.topo_order().map_err(|n| EvalError::Cycle(graph.describe(n)))?;
    let mut syms: HashMap<String, usize> = HashMap::new();
    if inputs.len() != graph.inputs.len() {
        return Err(EvalError::Input {
            name: "(all)".into(),
            reason: format!("the graph has {} inputs, {} were given", graph.inputs.len(), inputs.len()),
        });
    }
    let mut values: HashMap<Outlet, Tensor> = HashMap::new();
    let scale = crate::quantize::obs_scale(graph)
        .map_err(|reason| EvalError::Input { name: crate::quantize::OBS_SCALE_KEY.into(), reason })?;
    for (&id, t) in graph.inputs.iter().zip(inputs) {
        bind_input(graph, id, t, &mut syms)?;
        let t = match &scale {
            // The host's per-value input scale is part of a quantized graph's meaning.
            Some(s) => {
                let x = t.to_f64_vec();
                let v: Vec<f32> = x.iter().enumerate().map(|(k, &x)| (x * f64::from(s[k % s.len()])) as f32).collect();
                Tensor::from_f32(t.shape().to_vec(), v)
            }
            None => t.clone(),
        };
        values.insert(id.into(), t);
    }
    let live: std::collections::HashSet<NodeId> = graph.live_nodes().into_iter().collect();
    for id in order {
        let node = &graph[id];
        if matches!(node.op, Op::Input { .. }) || !live.contains(&id) {
            continue;
        }
        let operands: Vec<&Tensor> = graph.operands(id).iter().map(|o| &values[o]).collect();
        let out = eval_op(&node.op, &operands, &syms)
            .map_err(|reason| EvalError::Node { node: graph.describe(id), reason })?;
        values.insert(id.into(), out);
    }
    Ok(values)
}

/// Evaluates a single-input graph on a batch of observation vectors and returns, per output,
/// one row per observation.
pub fn eval_rows(graph: &Graph, rows: &[Vec<f32>]) -> Result<Vec<Vec<Vec<f32>>>, EvalError> {
    let width = rows.first().map_or(0, Vec::len);
    if let Some(bad) = rows.iter().position(|r| r.len() != width) {
        return Err(EvalError::Input {
            name: "observations".into(),
            reason: format!("row {bad} has {} values, row 0 has {width}", rows[bad].len()),
        });
    }
    let flat: Vec<f32> = rows.iter().flatten().copied().collect();
    let x = Tensor::from_f32(vec![rows.len(), width], flat);
    let outs = eval(graph, &[x])?;
    Ok(outs
        .iter()
        .map(|t| {
            let v = t.to_f64_vec();
            let per = if rows.is_empty() { 0 } else { v.len() / rows.len() };
            v.chunks(per.max(1)).map(|c| c.iter().map(|&x| x as f32).collect()).collect()
        })
        .collect())
}

fn bind_input(graph: &Graph, id: NodeId, t: &Tensor, syms: &mut HashMap<String, usize>) -> Result<(), EvalError> {
    let node = &graph[id];
    let Op::Input { name } = &node.op else { unreachable!("graph inputs are input nodes") };
    let ty = &node.outputs[0];
    let err = |reason: String| EvalError::Input { name: name.clone(), reason };
    if t.dtype() != ty.dtype {
        return Err(err(format!("expected {} elements, found {}", ty.dtype, t.dtype())));
    }
    if t.shape().len() != ty.rank() {
        return Err(err(format!("expected shape {ty}, found {:?}", t.shape())));
    }
    for (d, &n) in ty.shape.iter().zip(t.shape()) {
        match d {
            Dim::Fixed(f) if *f != n => return Err(err(format!("expected shape {ty}, found {:?}", t.shape()))),
            Dim::Sym(s) => {
                if let Some(&prev) = syms.get(s)
                    && prev != n
                {
                    return Err(err(format!("dimension {s} is {prev} elsewhere but {n} here")));
                }
                syms.insert(s.clone(), n);
            }
            Dim::Fixed(_) => {}
        }
    }
    if let Some(TensorData::F32(v)) = Some(t.data())
        && let Some(i) = v.iter().position(|x| !x.is_finite())
    {
        return Err(err(format!("element {i} is {}, not a finite number", v[i])));
    }
    Ok(())
}

pub(crate) fn eval_op(op: &Op, x: &[&Tensor], syms: &HashMap<String, usize>) -> Result<Tensor, String> {
    Ok(match op {
        Op::Input { .. } => unreachable!("inputs are bound"),
        Op::Output { .. } | Op::Identity => x[0].clone(),
        Op::Const(t) => t.clone(),
        Op::Dense(d) => dense(d, x[0])?,
        Op::Gemm(g) => gemm(g, x)?,
        Op::MatMul => matmul(x[0], x[1])?,
        Op::Lif(l) => lif(l, x[0])?,
        Op::Relu => map_unary(x[0], |v| v.max(0.0)),
        Op::SoftRellif(s) => map_unary(x[0], |v| s.rate_at_current(v)),
        Op::Neg => map_unary(x[0], |v| -v),
        Op::Exp => map_unary(x[0], f64::exp),
        Op::Log => map_unary(x[0], f64::ln),
        Op::Softplus => map_unary(x[0], |v| v.max(0.0) + (-v.abs()).exp().ln_1p()),
        Op::Reciprocal => map_unary(x[0], |v| 1.0 / v),
        Op::Sigmoid => map_unary(x[0], |v| 1.0 / (1.0 + (-v).exp())),
        Op::Tanh => map_unary(x[0], f64::tanh),
        Op::Add => binary(x[0], x[1], |a, b| a + b, i64::wrapping_add)?,
        Op::Sub => binary(x[0], x[1], |a, b| a - b, i64::wrapping_sub)?,
        Op::Mul => binary(x[0], x[1], |a, b| a * b, i64::wrapping_mul)?,
        Op::Div => binary(x[0], x[1], |a, b| a / b, |a, b| if b == 0 { 0 } else { a.wrapping_div(b) })?,
        Op::Greater => compare(x[0], x[1], |a, b| a > b)?,
        Op::Less => compare(x[0], x[1], |a, b| a < b)?,
        Op::Where => select(x[0], x[1], x[2])?,
        Op::Reshape { shape } => reshape(x[0], shape, syms)?,
        Op::Flatten { axis } => {
            let s = x[0].shape();
            let (a, b): (usize, usize) = (s[..*axis].iter().product(), s[*axis..].iter().product());
            x[0].reshaped(vec![a, b])?
        }
        Op::Expand { shape } => {
            let target: Vec<usize> = shape.iter().map(|d| resolve(d, syms)).collect::<Result<_, _>>()?;
            let out_shape = broadcast(x[0].shape(), &target)?;
            let map = index_map(x[0].shape(), &out_shape);
            Tensor::new(out_shape, crate::tensor_ops::select(x[0].data(), &map))?
        }
        Op::Cast { to } => cast_tensor(x[0], *to),
        Op::Unsupported(u) => return Err(format!("the unsupported operator `{}` cannot be evaluated", u.op_type)),
    })
}

fn resolve(d: &Dim, syms: &HashMap<String, usize>) -> Result<usize, String> {
    match d {
        Dim::Fixed(n) => Ok(*n),
        Dim::Sym(s) => syms.get(s).copied().ok_or_else(|| format!("symbolic dimension {s} is not bound by any input")),
    }
}

/// Applies `f` element-wise in `f64`, rounding back to the operand's float type.
fn map_unary(t: &Tensor, f: impl Fn(f64) -> f64) -> Tensor {
    let data = match t.data() {
        TensorData::F32(v) => TensorData::F32(v.iter().map(|&a| f(f64::from(a)) as f32).collect()),
        TensorData::F64(v) => TensorData::F64(v.iter().map(|&a| f(a)).collect()),
        TensorData::I64(v) => TensorData::I64(v.iter().map(|&a| f(a as f64) as i64).collect()),
        TensorData::I32(v) => TensorData::I32(v.iter().map(|&a| f(f64::from(a)) as i32).collect()),
        other => {
            let n = other.len();
            TensorData::F64((0..n).map(|i| f(other.get_f64(i))).collect())
        }
    };
    Tensor::new(t.shape().to_vec(), data).expect("same size")
}

fn broadcast(a: &[usize], b: &[usize]) -> Result<Vec<usize>, String> {
    let rank = a.len().max(b.len());
    (0..rank)
        .map(|i| {
            let da = if i + a.len() >= rank { a[i + a.len() - rank] } else { 1 };
            let db = if i + b.len() >= rank { b[i + b.len() - rank] } else { 1 };
            match (da, db) {
                (x, y) if x == y => Ok(x),
                (1, y) => Ok(y),
                (x, 1) => Ok(x),
                (x, y) => Err(format!("run-time shapes {a:?} and {b:?} do not broadcast ({x} vs {y})")),
            }
        })
        .collect()
}

/// For every element of `out`, the flat index of the element of `input` it reads.
fn index_map(input: &[usize], out: &[usize]) -> Vec<usize> {
    let rank = out.len();
    let mut strides = vec![0usize; rank];
    let mut s = 1usize;
    for i in (0..input.len()).rev() {
        let oi = i + rank - input.len();
        strides[oi] = if input[i] == 1 { 0 } else { s };
        s *= input[i];
    }
    let n: usize = out.iter().product();
    let mut map = Vec::with_capacity(n);
    let mut idx = vec![0usize; rank];
    for _ in 0..n {
        map.push(idx.iter().zip(&strides).map(|(i, s)| i * s).sum());
        for d in (0..rank).rev() {
            idx[d] += 1;
            if idx[d] < out[d] {
                break;
            }
            idx[d] = 0;
        }
    }
    map
}

fn binary(a: &Tensor, b: &Tensor, f: impl Fn(f64, f64) -> f64, fi: impl Fn(i64, i64) -> i64) -> Result<Tensor, String> {
    let shape = broadcast(a.shape(), b.shape())?;
    let (ma, mb) = (index_map(a.shape(), &shape), index_map(b.shape(), &shape));
    let data = match (a.data(), b.data()) {
        (TensorData::F32(x), TensorData::F32(y)) => {
            TensorData::F32(ma.iter().zip(&mb).map(|(&i, &j)| f(f64::from(x[i]), f64::from(y[j])) as f32).collect())
        }
        (TensorData::I64(x), TensorData::I64(y)) => {
            TensorData::I64(ma.iter().zip(&mb).map(|(&i, &j)| fi(x[i], y[j])).collect())
        }
        (x, y) if x.dtype() == y.dtype() => {
            let v: Vec<f64> = ma.iter().zip(&mb).map(|(&i, &j)| f(x.get_f64(i), y.get_f64(j))).collect();
            return Ok(cast_tensor(&Tensor::new(shape, TensorData::F64(v))?, a.dtype()));
        }
        (x, y) => return Err(format!("operands have different element types ({} and {})", x.dtype(), y.dtype())),
    };
    Tensor::new(shape, data)
}

fn compare(a: &Tensor, b: &Tensor, f: impl Fn(f64, f64) -> bool) -> Result<Tensor, String> {
    let shape = broadcast(a.shape(), b.shape())?;
    let (ma, mb) = (index_map(a.shape(), &shape), index_map(b.shape(), &shape));
    let v = ma.iter().zip(&mb).map(|(&i, &j)| f(a.data().get_f64(i), b.data().get_f64(j))).collect();
    Tensor::new(shape, TensorData::Bool(v))
}

fn select(c: &Tensor, a: &Tensor, b: &Tensor) -> Result<Tensor, String> {
    let TensorData::Bool(cond) = c.data() else { return Err("the condition must be bool".into()) };
    let shape = broadcast(&broadcast(c.shape(), a.shape())?, b.shape())?;
    let (mc, ma, mb) = (index_map(c.shape(), &shape), index_map(a.shape(), &shape), index_map(b.shape(), &shape));
    let pick: Vec<(bool, usize)> =
        (0..mc.len()).map(|k| if cond[mc[k]] { (true, ma[k]) } else { (false, mb[k]) }).collect();
    let data = match (a.data(), b.data()) {
        (TensorData::F32(x), TensorData::F32(y)) => {
            TensorData::F32(pick.iter().map(|&(t, i)| if t { x[i] } else { y[i] }).collect())
        }
        (x, y) => {
            let v: Vec<f64> = pick.iter().map(|&(t, i)| if t { x.get_f64(i) } else { y.get_f64(i) }).collect();
            return Ok(cast_tensor(&Tensor::new(shape, TensorData::F64(v))?, a.dtype()));
        }
    };
    Tensor::new(shape, data)
}

fn reshape(t: &Tensor, target: &[ReshapeDim], syms: &HashMap<String, usize>) -> Result<Tensor, String> {
    let total = t.len();
    let mut out = Vec::with_capacity(target.len());
    let mut infer = None;
    for (i, d) in target.iter().enumerate() {
        out.push(match d {
            ReshapeDim::Keep => *t.shape().get(i).ok_or("reshape copies a dimension the input does not have")?,
            ReshapeDim::Infer => {
                infer = Some(i);
                1
            }
            ReshapeDim::Fixed(n) => *n,
            ReshapeDim::Sym(s) => resolve(&Dim::Sym(s.clone()), syms)?,
        });
    }
    if let Some(i) = infer {
        let known: usize = out.iter().product();
        if known == 0 || !total.is_multiple_of(known) {
            return Err(format!("cannot reshape {:?} to {out:?}", t.shape()));
        }
        out[i] = total / known;
    }
    t.reshaped(out)
}

/// `x[..., in] · Wᵀ + b`, accumulating in `f64`.
fn dense(d: &Dense, x: &Tensor) -> Result<Tensor, String> {
    let w = d.weight.to_f64_vec();
    let b = d.bias.as_ref().map(Tensor::to_f64_vec);
    affine(x, &w, b.as_deref(), d.out_features(), d.in_features(), 1.0)
}

fn affine(x: &Tensor, w: &[f64], b: Option<&[f64]>, out: usize, inp: usize, b_scale: f64) -> Result<Tensor, String> {
    let shape = x.shape();
    if shape.last() != Some(&inp) {
        return Err(format!("input has shape {shape:?}, the layer expects {inp} features"));
    }
    let rows = x.len() / inp.max(1);
    let xs = x.to_f64_vec();
    let mut y = Vec::with_capacity(rows * out);
    for r in 0..rows {
        let xr = &xs[r * inp..(r + 1) * inp];
        for j in 0..out {
            let wj = &w[j * inp..(j + 1) * inp];
            let dot: f64 = wj.iter().zip(xr).map(|(a, b)| a * b).sum();
            y.push(dot + b.map_or(0.0, |b| b[j] * b_scale));
        }
    }
    let mut out_shape = shape.to_vec();
    *out_shape.last_mut().expect("rank >= 1") = out;
    let data = match x.dtype() {
        DType::F64 => TensorData::F64(y),
        _ => TensorData::F32(y.iter().map(|&v| v as f32).collect()),
    };
    Tensor::new(out_shape, data)
}

fn gemm(g: &Gemm, x: &[&Tensor]) -> Result<Tensor, String> {
    let (a, b) = (x[0], x[1]);
    let (sa, sb) = (a.shape(), b.shape());
    if sa.len() != 2 || sb.len() != 2 {
        return Err("gemm operands must be 2-D".into());
    }
    let av = if g.trans_a { transpose(&a.to_f64_vec(), sa[0], sa[1]) } else { a.to_f64_vec() };
    let (m, k) = if g.trans_a { (sa[1], sa[0]) } else { (sa[0], sa[1]) };
    // Dense wants W as [n, k]: B' = B when trans_b (B is [n, k]), else Bᵀ.
    let (n, w) = if g.trans_b { (sb[0], b.to_f64_vec()) } else { (sb[1], transpose(&b.to_f64_vec(), sb[0], sb[1])) };
    let w: Vec<f64> = w.iter().map(|v| v * g.alpha).collect();
    let a2 = Tensor::new(vec![m, k], TensorData::F64(av))?;
    let mut y = affine(&a2, &w, None, n, k, 1.0)?.to_f64_vec();
    if let Some(c) = x.get(2) {
        let map = index_map(c.shape(), &[m, n]);
        for (i, yi) in y.iter_mut().enumerate() {
            *yi += g.beta * c.data().get_f64(map[i]);
        }
    }
    let data = if a.dtype() == DType::F64 {
        TensorData::F64(y)
    } else {
        TensorData::F32(y.iter().map(|&v| v as f32).collect())
    };
    Tensor::new(vec![m, n], data)
}

fn matmul(a: &Tensor, b: &Tensor) -> Result<Tensor, String> {
    let (sa, sb) = (a.shape().to_vec(), b.shape().to_vec());
    if sb.len() != 2 || sa.is_empty() {
        return Err("s2act evaluates matmul with a 2-D right operand only".into());
    }
    let (k, n) = (sb[0], sb[1]);
    let w = transpose(&b.to_f64_vec(), k, n);
    let x = if sa.len() == 1 { a.reshaped(vec![1, sa[0]])? } else { a.clone() };
    let y = affine(&x, &w, None, n, k, 1.0)?;
    if sa.len() == 1 { y.reshaped(vec![n]) } else { Ok(y) }
}

/// The integer bias the chip represents for `b` (mantissa, exponent), as the quantizer and
/// the simulator's host writes compute it.
pub fn quantized_bias(b: f64) -> (i32, u8) {
    let (m, e, _) = crate::quantize::fixed::bias_manexp(b);
    (m, e)
}

/// A population with its integers dequantized, through its rate model.
fn lif(l: &LifLayer, x: &Tensor) -> Result<Tensor, String> {
    let shape = x.shape().to_vec();
    let width = *shape.last().ok_or("the input must have rank at least 1")?;
    let rows = x.len() / width.max(1);
    let xs = x.to_f64_vec();
    let bias: Vec<f64> = match (l.bias_mant.as_i32(), l.bias_exp.as_i32()) {
        (Some(m), Some(e)) => m.iter().zip(e).map(|(&m, &e)| f64::from(m) * 2f64.powi(e)).collect(),
        _ => return Err("bias mantissas and exponents must be i32".into()),
    };
    let mut y = Vec::with_capacity(rows * l.size);
    match &l.input {
        LifInput::Observation { on_off } => {
            let per = if *on_off { 2 } else { 1 };
            if width * per != l.size {
                return Err(format!("the encoder has {} compartments for {width} values", l.size));
            }
            for v in &xs {
                let parts: &[f64] = if *on_off { &[v.max(0.0), (-v).max(0.0)] } else { &[v.max(0.0)] };
                for &p in parts {
                    let (m, e) = quantized_bias(p * l.b_scale);
                    y.push(f64::from(m) * f64::from(1u32 << e) / l.b_scale);
                }
            }
        }
        LifInput::HostSpikes { on_off } => {
            // The host's spike trains carry the value itself, up to one spike per step.
            let per = if *on_off { 2 } else { 1 };
            if width * per != l.size {
                return Err(format!("the encoder has {} channels for {width} values", l.size));
            }
            let top = 1.0 / l.gain;
            for v in &xs {
                let parts: &[f64] = if *on_off { &[v.max(0.0), (-v).max(0.0)] } else { &[v.max(0.0)] };
                y.extend(parts.iter().map(|p| p.min(top)));
            }
        }
        LifInput::Synapses(s) => {
            let mant = s.weight_mant.as_i32().ok_or("weight mantissas must be i32")?;
            if width != l.fan_in() {
                return Err(format!("input has {width} values, the population reads {}", l.fan_in()));
            }
            let w: Vec<f64> =
                mant.iter().map(|&m| f64::from(m) * 2f64.powi(6 + i32::from(s.wgt_exp)) / l.w_scale).collect();
            for r in 0..rows {
                let xr = &xs[r * width..(r + 1) * width];
                for j in 0..l.size {
                    let dot: f64 = w[j * width..(j + 1) * width].iter().zip(xr).map(|(a, b)| a * b).sum();
                    y.push(l.rate.eval(dot + bias[j] / l.b_scale));
                }
            }
        }
        LifInput::HostAffine(h) => {
            let w = h.weight.to_f64_vec();
            let b = h.bias.to_f64_vec();
            if width * l.size != w.len() {
                return Err(format!("input has {width} values, the host weights expect {}", w.len() / l.size.max(1)));
            }
            for r in 0..rows {
                let xr = &xs[r * width..(r + 1) * width];
                for j in 0..l.size {
                    let dot: f64 = w[j * width..(j + 1) * width].iter().zip(xr).map(|(a, b)| a * b).sum::<f64>() + b[j];
                    let (m, e) = quantized_bias(dot * l.b_scale);
                    y.push(l.rate.eval(f64::from(m) * f64::from(1u32 << e) / l.b_scale));
                }
            }
        }
    }
    debug_assert!(
        l.role != LifRole::Encoder || matches!(l.input, LifInput::Observation { .. } | LifInput::HostSpikes { .. })
    );
    let mut out_shape = shape;
    *out_shape.last_mut().expect("rank >= 1") = l.size;
    Tensor::new(out_shape, TensorData::F32(y.iter().map(|&v| v as f32).collect()))
}
