//! Type inference: the result types each op implies from its operand types.
//!
//! The verifier compares these with the types recorded on the nodes, which is how shape
//! mismatches are found; the importer and the passes use them to type new nodes.

use crate::lif::LifInput;
use crate::op::{Op, ReshapeDim};
use crate::types::{DType, Dim, TensorType, broadcast_shapes, join_dims};

/// The result types of `op` applied to operands of the given types.
///
/// `Ok(None)` means the op's result type is declared rather than derived (`input`,
/// `unsupported`). An `Err` says, in words, why the operands do not fit the op.
pub fn infer_types(op: &Op, operands: &[&TensorType]) -> Result<Option<Vec<TensorType>>, String> {
    let one = |t: TensorType| Ok(Some(vec![t]));
    match op {
        Op::Input { .. } | Op::Unsupported(_) => Ok(None),
        Op::Const(t) => one(t.tensor_type()),
        Op::Output { .. } => one(operands[0].clone()),
        Op::Dense(d) => {
            let x = operands[0];
            require_float(x, "input")?;
            let w = d.weight.shape();
            if w.len() != 2 {
                return Err(format!("weight must be 2-D [out, in], found shape {w:?}"));
            }
            if let Some(b) = &d.bias
                && b.shape() != [w[0]]
            {
                return Err(format!("bias must have shape [{}], found {:?}", w[0], b.shape()));
            }
            one(replace_last(x, w[1], w[0], "weight")?)
        }
        Op::Gemm(g) => infer_gemm(g.trans_a, g.trans_b, operands),
        Op::MatMul => infer_matmul(operands[0], operands[1]),
        Op::Lif(l) => {
            let x = operands[0];
            require_float(x, "input")?;
            let fan_in = l.fan_in();
            if let LifInput::Synapses(s) = &l.input
                && s.weight_mant.shape() != [l.size, fan_in]
            {
                return Err(format!(
                    "weight mantissas must have shape [{}, {fan_in}], found {:?}",
                    l.size,
                    s.weight_mant.shape()
                ));
            }
            one(replace_last(x, fan_in, l.size, "fan-in")?)
        }
        op if op.is_unary_elementwise() => {
            if !matches!(op, Op::Neg | Op::Identity | Op::Relu) {
                require_float(operands[0], "operand")?;
            }
            one(operands[0].clone())
        }
        Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Greater | Op::Less => {
            let (a, b) = (operands[0], operands[1]);
            if a.dtype != b.dtype {
                return Err(format!("operands have different element types ({} and {})", a.dtype, b.dtype));
            }
            let shape = broadcast_shapes(&a.shape, &b.shape)?;
            let dtype = if matches!(op, Op::Greater | Op::Less) { DType::Bool } else { a.dtype };
            one(TensorType { dtype, shape })
        }
        Op::Where => {
            let (c, a, b) = (operands[0], operands[1], operands[2]);
            if c.dtype != DType::Bool {
                return Err(format!("condition must be bool, found {}", c.dtype));
            }
            if a.dtype != b.dtype {
                return Err(format!("branches have different element types ({} and {})", a.dtype, b.dtype));
            }
            let shape = broadcast_shapes(&broadcast_shapes(&c.shape, &a.shape)?, &b.shape)?;
            one(TensorType { dtype: a.dtype, shape })
        }
        Op::Reshape { shape } => {
            one(TensorType { dtype: operands[0].dtype, shape: infer_reshape(&operands[0].shape, shape)? })
        }
        Op::Flatten { axis } => {
            one(TensorType { dtype: operands[0].dtype, shape: infer_flatten(&operands[0].shape, *axis)? })
        }
        Op::Expand { shape } => {
            one(TensorType { dtype: operands[0].dtype, shape: broadcast_shapes(&operands[0].shape, shape)? })
        }
        Op::Cast { to } => one(operands[0].with_dtype(*to)),
        _ => unreachable!("every op is handled above"),
    }
}

fn require_float(t: &TensorType, what: &str) -> Result<(), String> {
    if t.dtype.is_float() { Ok(()) } else { Err(format!("{what} must be a float tensor, found {}", t.dtype)) }
}

/// `x[..., from]` → `x[..., to]`, checking the last dimension.
fn replace_last(x: &TensorType, from: usize, to: usize, what: &str) -> Result<TensorType, String> {
    match x.shape.last() {
        Some(Dim::Fixed(n)) if *n == from => {
            let mut shape = x.shape.clone();
            *shape.last_mut().expect("non-empty") = Dim::Fixed(to);
            Ok(TensorType { dtype: x.dtype, shape })
        }
        _ => {
            Err(format!("input has shape [{}] but the {what} expects a last dimension of {from}", join_dims(&x.shape)))
        }
    }
}

fn dims_agree(a: &Dim, b: &Dim) -> bool {
    a == b
}

fn infer_gemm(trans_a: bool, trans_b: bool, ops: &[&TensorType]) -> Result<Option<Vec<TensorType>>, String> {
    let (a, b) = (ops[0], ops[1]);
    if a.rank() != 2 || b.rank() != 2 {
        return Err(format!("A and B must be 2-D, found [{}] and [{}]", join_dims(&a.shape), join_dims(&b.shape)));
    }
    if a.dtype != b.dtype {
        return Err(format!("A and B have different element types ({} and {})", a.dtype, b.dtype));
    }
    let (m, ka) = if trans_a { (&a.shape[1], &a.shape[0]) } else { (&a.shape[0], &a.shape[1]) };
    let (kb, n) = if trans_b { (&b.shape[1], &b.shape[0]) } else { (&b.shape[0], &b.shape[1]) };
    if !dims_agree(ka, kb) {
        return Err(format!("inner dimensions differ: A' is [{m},{ka}], B' is [{kb},{n}]"));
    }
    let out = vec![m.clone(), n.clone()];
    if let Some(c) = ops.get(2) {
        let bc = broadcast_shapes(&c.shape, &out)?;
        if bc != out {
            return Err(format!("C of shape [{}] does not broadcast to [{}]", join_dims(&c.shape), join_dims(&out)));
        }
    }
    Ok(Some(vec![TensorType { dtype: a.dtype, shape: out }]))
}

fn infer_matmul(a: &TensorType, b: &TensorType) -> Result<Option<Vec<TensorType>>, String> {
    if a.rank() == 0 || b.rank() == 0 {
        return Err("matmul operands must have rank at least 1".into());
    }
    if a.dtype != b.dtype {
        return Err(format!("operands have different element types ({} and {})", a.dtype, b.dtype));
    }
    let mut sa = a.shape.clone();
    let mut sb = b.shape.clone();
    let (drop_m, drop_n) = (sa.len() == 1, sb.len() == 1);
    if drop_m {
        sa.insert(0, Dim::Fixed(1));
    }
    if drop_n {
        sb.push(Dim::Fixed(1));
    }
    let (m, ka) = (&sa[sa.len() - 2], &sa[sa.len() - 1]);
    let (kb, n) = (&sb[sb.len() - 2], &sb[sb.len() - 1]);
    if !dims_agree(ka, kb) {
        return Err(format!("inner dimensions differ: [{}] · [{}]", join_dims(&a.shape), join_dims(&b.shape)));
    }
    let mut shape = broadcast_shapes(&sa[..sa.len() - 2], &sb[..sb.len() - 2])?;
    if !drop_m {
        shape.push(m.clone());
    }
    if !drop_n {
        shape.push(n.clone());
    }
    Ok(Some(vec![TensorType { dtype: a.dtype, shape }]))
}

/// A product of dimensions: a fixed factor and a sorted list of symbolic factors.
#[derive(PartialEq, Debug)]
struct Product {
    fixed: usize,
    syms: Vec<String>,
}

fn product<'a>(dims: impl IntoIterator<Item = &'a Dim>) -> Product {
    let mut p = Product { fixed: 1, syms: Vec::new() };
    for d in dims {
        match d {
            Dim::Fixed(n) => p.fixed = p.fixed.saturating_mul(*n),
            Dim::Sym(s) => p.syms.push(s.clone()),
        }
    }
    p.syms.sort();
    p
}

fn infer_reshape(input: &[Dim], target: &[ReshapeDim]) -> Result<Vec<Dim>, String> {
    let mut out: Vec<Option<Dim>> = Vec::with_capacity(target.len());
    let mut infer_at = None;
    for (i, t) in target.iter().enumerate() {
        out.push(match t {
            ReshapeDim::Keep => Some(
                input
                    .get(i)
                    .cloned()
                    .ok_or_else(|| format!("reshape entry {i} is 0 but the input has rank {}", input.len()))?,
            ),
            ReshapeDim::Infer => {
                if infer_at.replace(i).is_some() {
                    return Err("reshape target has more than one -1".into());
                }
                None
            }
            ReshapeDim::Fixed(n) => Some(Dim::Fixed(*n)),
            ReshapeDim::Sym(s) => Some(Dim::Sym(s.clone())),
        });
    }
    let have = product(input);
    let known = product(out.iter().flatten());
    let mismatch = || {
        let shown: Vec<String> = target
            .iter()
            .map(|t| match t {
                ReshapeDim::Keep => "0".into(),
                ReshapeDim::Infer => "-1".into(),
                ReshapeDim::Fixed(n) => n.to_string(),
                ReshapeDim::Sym(s) => s.clone(),
            })
            .collect();
        format!("cannot reshape [{}] to [{}]", join_dims(input), shown.join(","))
    };
    match infer_at {
        None if have == known => Ok(out.into_iter().flatten().collect()),
        None => Err(mismatch()),
        Some(at) => {
            let mut rest = have.syms.clone();
            for s in &known.syms {
                let pos = rest.iter().position(|r| r == s).ok_or_else(mismatch)?;
                rest.remove(pos);
            }
            if known.fixed == 0 || have.fixed % known.fixed != 0 {
                return Err(mismatch());
            }
            let fixed = have.fixed / known.fixed;
            out[at] = Some(match (rest.as_slice(), fixed) {
                ([], n) => Dim::Fixed(n),
                ([s], 1) => Dim::Sym(s.clone()),
                _ => return Err(mismatch()),
            });
            Ok(out.into_iter().flatten().collect())
        }
    }
}

fn infer_flatten(input: &[Dim], axis: usize) -> Result<Vec<Dim>, String> {
    if axis > input.len() {
        return Err(format!("flatten axis {axis} exceeds the input rank {}", input.len()));
    }
    let group = |dims: &[Dim]| -> Result<Dim, String> {
        let p = product(dims);
        match (p.syms.as_slice(), p.fixed) {
            ([], n) => Ok(Dim::Fixed(n)),
            ([s], 1) => Ok(Dim::Sym(s.clone())),
            _ => Err(format!(
                "flatten at axis {axis} of [{}] would multiply a symbolic dimension with others",
                join_dims(input)
            )),
        }
    };
    Ok(vec![group(&input[..axis])?, group(&input[axis..])?])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sym(s: &str) -> Dim {
        Dim::Sym(s.into())
    }

    #[test]
    fn reshape_infers_symbolic_batch() {
        let input = [sym("N"), Dim::Fixed(2), Dim::Fixed(3)];
        let got = infer_reshape(&input, &[ReshapeDim::Sym("N".into()), ReshapeDim::Infer]).unwrap();
        assert_eq!(got, vec![sym("N"), Dim::Fixed(6)]);
        let got = infer_reshape(&input, &[ReshapeDim::Infer, ReshapeDim::Fixed(6)]).unwrap();
        assert_eq!(got, vec![sym("N"), Dim::Fixed(6)]);
        assert!(infer_reshape(&input, &[ReshapeDim::Fixed(5), ReshapeDim::Infer]).is_err());
    }

    #[test]
    fn flatten_keeps_batch_and_rejects_mixing() {
        let input = [sym("N"), Dim::Fixed(2), Dim::Fixed(3)];
        assert_eq!(infer_flatten(&input, 1).unwrap(), vec![sym("N"), Dim::Fixed(6)]);
        assert!(infer_flatten(&input, 2).is_err());
    }

    #[test]
    fn matmul_handles_vectors_and_batches() {
        let a = TensorType::f32([sym("N"), Dim::Fixed(6)]);
        let b = TensorType::f32([6usize, 64]);
        let got = infer_matmul(&a, &b).unwrap().unwrap();
        assert_eq!(got[0], TensorType::f32([sym("N"), Dim::Fixed(64)]));
        let v = TensorType::f32([6usize]);
        assert_eq!(infer_matmul(&v, &b).unwrap().unwrap()[0], TensorType::f32([64usize]));
    }
}
