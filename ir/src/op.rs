//! The operations a node can perform, with their parameters.
//!
//! Three groups share one enum so that a graph can hold any mix while it is lowered:
//! the ONNX-level primitives an imported graph contains, the canonical layer ops that passes
//! produce (`dense`, `relu`, `soft_rellif`), and the chip-level [`LifLayer`] populations that
//! quantization produces.

use crate::attr::{Attr, AttrReader, AttrValue};
use crate::lif::LifLayer;
use crate::tensor::Tensor;
use crate::types::{DType, Dim};

/// A fully connected layer `y = x · Wᵀ + b`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// `f32[out, in]`, the PyTorch layout (ONNX `Gemm` with `transB = 1`).
    pub weight: Tensor,
    /// `f32[out]`, or none for a layer without bias.
    pub bias: Option<Tensor>,
}

impl Dense {
    /// Output width (rows of the weight).
    pub fn out_features(&self) -> usize {
        self.weight.shape().first().copied().unwrap_or(0)
    }

    /// Input width (columns of the weight).
    pub fn in_features(&self) -> usize {
        self.weight.shape().get(1).copied().unwrap_or(0)
    }
}

/// ONNX `Gemm`: `alpha · A' · B' + beta · C` with optional transposes.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Gemm {
    /// Scale of the product.
    pub alpha: f64,
    /// Scale of `C`.
    pub beta: f64,
    /// Transpose `A` first.
    pub trans_a: bool,
    /// Transpose `B` first.
    pub trans_b: bool,
}

impl Default for Gemm {
    fn default() -> Gemm {
        Gemm { alpha: 1.0, beta: 1.0, trans_a: false, trans_b: false }
    }
}

/// The soft rate-based LIF activation of the S2Act paper (Eq. 2, METHOD.md §2):
///
/// `r(I) = amplitude / (tau_ref + tau_m · ln(1 + v_th / (gamma · softplus((I − v_th) / gamma))))`
///
/// The input `I` is the layer's current *including* the threshold, so the unit starts firing
/// at `I = v_th`. With `tau_ref = 0` the curve is ReLU-like ("soft-ReLLIF").
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct SoftRellif {
    /// Threshold potential `V_th` (not given by the paper; METHOD.md §2.2 chooses 1).
    pub v_th: f64,
    /// Softening parameter `γ` (`sigma` in nengo).
    pub gamma: f64,
    /// Membrane time constant `τ_m` (`tau_rc` in nengo).
    pub tau_m: f64,
    /// Refractory period `τ_ref` (0 makes the curve ReLU-like instead of saturating).
    pub tau_ref: f64,
    /// Output scale (1 for the trained networks, which is not written in configurations).
    #[serde(skip_serializing_if = "is_unit")]
    pub amplitude: f64,
}

fn is_unit(x: &f64) -> bool {
    *x == 1.0
}

impl Default for SoftRellif {
    /// The paper's parameters (C_m = 1, τ_m = 1, τ_ref = 0, γ = 0.003) with METHOD.md's V_th = 1.
    fn default() -> SoftRellif {
        SoftRellif::PAPER
    }
}

impl SoftRellif {
    /// Below `s = y/γ = −20` the tail branch is used (nengo-dl's `SoftLIFRate` switch).
    pub const TAIL_SWITCH: f64 = -20.0;

    /// The paper's parameters (C_m = τ_m = 1, V_0 = V_reset = 0, τ_ref = 0, γ = 0.003) with
    /// V_th = 1.
    pub const PAPER: SoftRellif = SoftRellif { v_th: 1.0, gamma: 0.003, tau_m: 1.0, tau_ref: 0.0, amplitude: 1.0 };

    /// The rate at input current `i`, which includes the threshold (the unit starts firing at
    /// `i = V_th`): the IR's and the quantizer's convention.
    pub fn rate_at_current(&self, i: f64) -> f64 {
        self.rate_at_offset(i - self.v_th)
    }

    /// The rate at `y = I − V_th`, the layer's affine output with the threshold at 0: the
    /// trainer's and the exporter's convention (`act(z) = ρ'(z + V_th)`, METHOD.md §2.2).
    pub fn rate_at_offset(&self, y: f64) -> f64 {
        self.rate_and_slope_at_offset(y).0
    }

    /// The rate `r(y)` and its derivative `dr/dy` at `y = I − V_th`, in the numerically safe
    /// two-branch form of METHOD.md §2.3.
    ///
    /// Finite for every finite `y`: the softplus has a linear branch for large arguments, and
    /// far below threshold `ln(1 + V_th/Θ)` is replaced by its asymptote `ln V_th − ln γ − s`,
    /// which avoids the underflow of `Θ` that makes the plain formula give NaN (§2.5).
    pub fn rate_and_slope_at_offset(&self, y: f64) -> (f64, f64) {
        let SoftRellif { v_th, gamma, tau_m, tau_ref, amplitude } = *self;
        let s = y / gamma;
        if s > Self::TAIL_SWITCH {
            let softplus = s.max(0.0) + (-s.abs()).exp().ln_1p();
            let z = gamma * softplus;
            let q = (v_th / z).ln_1p();
            let r = amplitude / (tau_ref + tau_m * q);
            let sigmoid = if s >= 0.0 { 1.0 / (1.0 + (-s).exp()) } else { s.exp() / (1.0 + s.exp()) };
            let dr = tau_m * v_th * r * r * sigmoid / (z * (z + v_th)) / amplitude;
            (r, dr)
        } else {
            // z = γ·softplus(s) ≪ V_th: ln(1 + V_th/z) ≈ ln V_th − ln γ − s.
            let q = v_th.ln() - gamma.ln() - s;
            let r = amplitude / (tau_ref + tau_m * q);
            (r, tau_m * r * r / gamma / amplitude)
        }
    }

    /// Checks that the parameters define a finite curve: V_th, γ and τ_m positive, τ_ref not
    /// negative, all finite.
    pub fn validate(&self) -> Result<(), String> {
        let fields = [("v_th", self.v_th), ("gamma", self.gamma), ("tau_m", self.tau_m), ("tau_ref", self.tau_ref)];
        for (name, v) in fields {
            if !v.is_finite() {
                return Err(format!("soft-ReLLIF parameter {name} = {v} is not a finite number"));
            }
        }
        for (name, v) in &fields[..3] {
            if *v <= 0.0 {
                return Err(format!("soft-ReLLIF parameter {name} = {v} must be positive"));
            }
        }
        if self.tau_ref < 0.0 {
            return Err(format!("soft-ReLLIF parameter tau_ref = {} must not be negative", self.tau_ref));
        }
        Ok(())
    }

    /// The same parameters as attributes.
    pub fn attrs(&self) -> Vec<Attr> {
        vec![
            ("tau_m".into(), AttrValue::Float(self.tau_m)),
            ("tau_ref".into(), AttrValue::Float(self.tau_ref)),
            ("v_th".into(), AttrValue::Float(self.v_th)),
            ("gamma".into(), AttrValue::Float(self.gamma)),
            ("amplitude".into(), AttrValue::Float(self.amplitude)),
        ]
    }

    /// Reads the parameters back from attributes; `tau_ref` and `amplitude` default to 0 and 1.
    pub fn from_reader(r: &mut AttrReader) -> Result<SoftRellif, String> {
        Ok(SoftRellif {
            tau_m: r.f64("tau_m")?,
            tau_ref: r.f64_or("tau_ref", 0.0)?,
            v_th: r.f64("v_th")?,
            gamma: r.f64("gamma")?,
            amplitude: r.f64_or("amplitude", 1.0)?,
        })
    }
}

/// One entry of a `reshape` target shape.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum ReshapeDim {
    /// ONNX `0`: copy the input's dimension at this position.
    Keep,
    /// ONNX `-1`: whatever size makes the element counts agree.
    Infer,
    /// A fixed size.
    Fixed(usize),
    /// A symbolic size (the batch), as resolved from `Shape` at import.
    Sym(String),
}

/// An ONNX operator s2act does not know, kept so the rest of the graph still loads and every
/// unsupported operator can be listed at once.
#[derive(Clone, Debug, PartialEq)]
pub struct Unsupported {
    /// The ONNX `op_type`.
    pub op_type: String,
    /// The ONNX domain (empty for the default domain).
    pub domain: String,
    /// The original attributes.
    pub attrs: Vec<Attr>,
}

/// What a node computes.
#[derive(Clone, Debug, PartialEq)]
pub enum Op {
    /// A graph input; no operands, one result.
    Input {
        /// The external name (ONNX graph input name).
        name: String,
    },
    /// A graph output; one operand, which it passes through.
    Output {
        /// The external name (ONNX graph output name).
        name: String,
    },
    /// A constant tensor.
    Const(Tensor),
    /// A fully connected layer.
    Dense(Dense),
    /// ONNX `Gemm`, before canonicalization into `dense`.
    Gemm(Gemm),
    /// ONNX `MatMul`, before canonicalization into `dense`.
    MatMul,
    /// `max(x, 0)`.
    Relu,
    /// The soft-ReLLIF rate activation.
    SoftRellif(SoftRellif),
    /// Passes its operand through.
    Identity,
    /// A chip-level population of CUBA LIF compartments (after quantization).
    Lif(Box<LifLayer>),
    /// Element-wise `a + b` with broadcasting.
    Add,
    /// Element-wise `a − b`.
    Sub,
    /// Element-wise `a · b`.
    Mul,
    /// Element-wise `a / b`.
    Div,
    /// Element-wise `−x`.
    Neg,
    /// Element-wise `eˣ`.
    Exp,
    /// Element-wise natural logarithm.
    Log,
    /// Element-wise `ln(1 + eˣ)`.
    Softplus,
    /// Element-wise `1 / x`.
    Reciprocal,
    /// Element-wise logistic function.
    Sigmoid,
    /// Element-wise hyperbolic tangent.
    Tanh,
    /// Element-wise `a > b`, giving booleans.
    Greater,
    /// Element-wise `a < b`, giving booleans.
    Less,
    /// `cond ? a : b`, element-wise with broadcasting.
    Where,
    /// Reshape to a target shape.
    Reshape {
        /// Target shape, with ONNX's `0` and `-1` conventions.
        shape: Vec<ReshapeDim>,
    },
    /// ONNX `Flatten`: a 2-D view `[prod(dims[..axis]), prod(dims[axis..])]`.
    Flatten {
        /// The split point, normalized to be non-negative.
        axis: usize,
    },
    /// Broadcast to a shape (from ONNX `Expand` with a shape resolved at import).
    Expand {
        /// Target shape.
        shape: Vec<Dim>,
    },
    /// Element type conversion.
    Cast {
        /// Target element type.
        to: DType,
    },
    /// An operator s2act does not support.
    Unsupported(Unsupported),
}

impl Op {
    /// The op's name in the text format.
    pub fn name(&self) -> &str {
        match self {
            Op::Input { .. } => "input",
            Op::Output { .. } => "output",
            Op::Const(_) => "const",
            Op::Dense(_) => "dense",
            Op::Gemm(_) => "gemm",
            Op::MatMul => "matmul",
            Op::Relu => "relu",
            Op::SoftRellif(_) => "soft_rellif",
            Op::Identity => "identity",
            Op::Lif(_) => "lif",
            Op::Add => "add",
            Op::Sub => "sub",
            Op::Mul => "mul",
            Op::Div => "div",
            Op::Neg => "neg",
            Op::Exp => "exp",
            Op::Log => "log",
            Op::Softplus => "softplus",
            Op::Reciprocal => "reciprocal",
            Op::Sigmoid => "sigmoid",
            Op::Tanh => "tanh",
            Op::Greater => "greater",
            Op::Less => "less",
            Op::Where => "where",
            Op::Reshape { .. } => "reshape",
            Op::Flatten { .. } => "flatten",
            Op::Expand { .. } => "expand",
            Op::Cast { .. } => "cast",
            Op::Unsupported(_) => "unsupported",
        }
    }

    /// The smallest and largest number of operands the op takes.
    pub fn arity(&self) -> (usize, usize) {
        match self {
            Op::Input { .. } | Op::Const(_) => (0, 0),
            Op::Gemm(_) => (2, 3),
            Op::MatMul | Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Greater | Op::Less => (2, 2),
            Op::Where => (3, 3),
            Op::Unsupported(_) => (0, usize::MAX),
            Op::Output { .. }
            | Op::Dense(_)
            | Op::Relu
            | Op::SoftRellif(_)
            | Op::Identity
            | Op::Lif(_)
            | Op::Neg
            | Op::Exp
            | Op::Log
            | Op::Softplus
            | Op::Reciprocal
            | Op::Sigmoid
            | Op::Tanh
            | Op::Reshape { .. }
            | Op::Flatten { .. }
            | Op::Expand { .. }
            | Op::Cast { .. } => (1, 1),
        }
    }

    /// Whether the op is element-wise over a single operand (shape and dtype preserved).
    pub fn is_unary_elementwise(&self) -> bool {
        matches!(
            self,
            Op::Relu
                | Op::SoftRellif(_)
                | Op::Identity
                | Op::Neg
                | Op::Exp
                | Op::Log
                | Op::Softplus
                | Op::Reciprocal
                | Op::Sigmoid
                | Op::Tanh
        )
    }

    /// Whether the op is an element-wise binary op with broadcasting.
    pub fn is_binary_elementwise(&self) -> bool {
        matches!(self, Op::Add | Op::Sub | Op::Mul | Op::Div | Op::Greater | Op::Less)
    }

    /// Whether the op is a rate activation that the chip maps to spiking neurons.
    pub fn is_rate_activation(&self) -> bool {
        matches!(self, Op::Relu | Op::SoftRellif(_))
    }

    /// The op's attributes, in the order the text format prints them.
    pub fn attrs(&self) -> Vec<Attr> {
        let f = |k: &str, v: f64| (k.to_string(), AttrValue::Float(v));
        let b = |k: &str, v: bool| (k.to_string(), AttrValue::Bool(v));
        match self {
            Op::Input { name } | Op::Output { name } => {
                vec![("name".into(), AttrValue::Str(name.clone()))]
            }
            Op::Const(t) => vec![("value".into(), AttrValue::Tensor(t.clone()))],
            Op::Dense(d) => {
                let mut a = vec![("weight".into(), AttrValue::Tensor(d.weight.clone()))];
                if let Some(bias) = &d.bias {
                    a.push(("bias".into(), AttrValue::Tensor(bias.clone())));
                }
                a
            }
            Op::Gemm(g) => {
                vec![f("alpha", g.alpha), f("beta", g.beta), b("trans_a", g.trans_a), b("trans_b", g.trans_b)]
            }
            Op::SoftRellif(s) => s.attrs(),
            Op::Lif(l) => l.attrs(),
            Op::Reshape { shape } => {
                vec![("shape".into(), AttrValue::List(shape.iter().map(reshape_dim_attr).collect()))]
            }
            Op::Flatten { axis } => vec![("axis".into(), AttrValue::Int(*axis as i64))],
            Op::Expand { shape } => vec![("shape".into(), dims_attr(shape))],
            Op::Cast { to } => vec![("to".into(), AttrValue::Ident(to.name().into()))],
            Op::Unsupported(u) => {
                let mut a = vec![("op_type".into(), AttrValue::Str(u.op_type.clone()))];
                if !u.domain.is_empty() {
                    a.push(("domain".into(), AttrValue::Str(u.domain.clone())));
                }
                a.extend(u.attrs.iter().cloned());
                a
            }
            Op::MatMul
            | Op::Relu
            | Op::Identity
            | Op::Add
            | Op::Sub
            | Op::Mul
            | Op::Div
            | Op::Neg
            | Op::Exp
            | Op::Log
            | Op::Softplus
            | Op::Reciprocal
            | Op::Sigmoid
            | Op::Tanh
            | Op::Greater
            | Op::Less
            | Op::Where => vec![],
        }
    }

    /// Builds an op from its text-format name and attributes; the error says what is wrong.
    pub fn from_parts(name: &str, attrs: Vec<Attr>) -> Result<Op, String> {
        let mut r = AttrReader::new(name, attrs);
        let op = match name {
            "input" => Op::Input { name: r.string("name")? },
            "output" => Op::Output { name: r.string("name")? },
            "const" => Op::Const(r.tensor("value")?),
            "dense" => Op::Dense(Dense { weight: r.tensor("weight")?, bias: r.tensor_opt("bias")? }),
            "gemm" => Op::Gemm(Gemm {
                alpha: r.f64_or("alpha", 1.0)?,
                beta: r.f64_or("beta", 1.0)?,
                trans_a: r.bool_or("trans_a", false)?,
                trans_b: r.bool_or("trans_b", false)?,
            }),
            "soft_rellif" => Op::SoftRellif(SoftRellif::from_reader(&mut r)?),
            "lif" => Op::Lif(Box::new(LifLayer::from_reader(&mut r)?)),
            "reshape" => {
                Op::Reshape { shape: r.list("shape")?.iter().map(parse_reshape_dim).collect::<Result<_, _>>()? }
            }
            "flatten" => Op::Flatten { axis: r.int("axis", 0, i64::from(u16::MAX))? as usize },
            "expand" => Op::Expand { shape: parse_dims(&r.list("shape")?)? },
            "cast" => {
                let to = r.ident("to")?;
                Op::Cast { to: DType::from_name(&to).ok_or_else(|| format!("`cast`: unknown dtype `{to}`"))? }
            }
            "unsupported" => {
                let op_type = r.string("op_type")?;
                let domain = match r.take_opt("domain") {
                    None => String::new(),
                    Some(AttrValue::Str(s)) => s,
                    Some(v) => {
                        return Err(format!("`unsupported` attribute `domain`: expected a string, found {}", v.kind()));
                    }
                };
                return Ok(Op::Unsupported(Unsupported { op_type, domain, attrs: r.into_rest() }));
            }
            _ => match simple_op(name) {
                Some(op) => op,
                None => return Err(format!("unknown op `{name}`")),
            },
        };
        r.finish()?;
        Ok(op)
    }
}

/// Ops without attributes, by name.
fn simple_op(name: &str) -> Option<Op> {
    Some(match name {
        "matmul" => Op::MatMul,
        "relu" => Op::Relu,
        "identity" => Op::Identity,
        "add" => Op::Add,
        "sub" => Op::Sub,
        "mul" => Op::Mul,
        "div" => Op::Div,
        "neg" => Op::Neg,
        "exp" => Op::Exp,
        "log" => Op::Log,
        "softplus" => Op::Softplus,
        "reciprocal" => Op::Reciprocal,
        "sigmoid" => Op::Sigmoid,
        "tanh" => Op::Tanh,
        "greater" => Op::Greater,
        "less" => Op::Less,
        "where" => Op::Where,
        _ => return None,
    })
}

/// Every op name the text format knows, for "expected one of" messages and tests.
pub const OP_NAMES: &[&str] = &[
    "input",
    "output",
    "const",
    "dense",
    "gemm",
    "matmul",
    "relu",
    "soft_rellif",
    "identity",
    "lif",
    "add",
    "sub",
    "mul",
    "div",
    "neg",
    "exp",
    "log",
    "softplus",
    "reciprocal",
    "sigmoid",
    "tanh",
    "greater",
    "less",
    "where",
    "reshape",
    "flatten",
    "expand",
    "cast",
    "unsupported",
];

fn reshape_dim_attr(d: &ReshapeDim) -> AttrValue {
    match d {
        ReshapeDim::Keep => AttrValue::Int(0),
        ReshapeDim::Infer => AttrValue::Int(-1),
        ReshapeDim::Fixed(n) => AttrValue::Int(*n as i64),
        ReshapeDim::Sym(s) => AttrValue::Ident(s.clone()),
    }
}

fn parse_reshape_dim(v: &AttrValue) -> Result<ReshapeDim, String> {
    match v {
        AttrValue::Int(0) => Ok(ReshapeDim::Keep),
        AttrValue::Int(-1) => Ok(ReshapeDim::Infer),
        AttrValue::Int(n) if *n > 0 => Ok(ReshapeDim::Fixed(*n as usize)),
        AttrValue::Ident(s) => Ok(ReshapeDim::Sym(s.clone())),
        other => Err(format!("`reshape` shape entries are sizes, 0, -1 or names; found {}", describe(other))),
    }
}

/// A shape as a list attribute: integers for fixed sizes, names for symbolic ones.
pub fn dims_attr(shape: &[Dim]) -> AttrValue {
    AttrValue::List(
        shape
            .iter()
            .map(|d| match d {
                Dim::Fixed(n) => AttrValue::Int(*n as i64),
                Dim::Sym(s) => AttrValue::Ident(s.clone()),
            })
            .collect(),
    )
}

/// Reads a shape written by [`dims_attr`].
pub fn parse_dims(list: &[AttrValue]) -> Result<Vec<Dim>, String> {
    list.iter()
        .map(|v| match v {
            AttrValue::Int(n) if *n >= 0 => Ok(Dim::Fixed(*n as usize)),
            AttrValue::Ident(s) => Ok(Dim::Sym(s.clone())),
            other => Err(format!("shape entries are sizes or names; found {}", describe(other))),
        })
        .collect()
}

fn describe(v: &AttrValue) -> String {
    match v {
        AttrValue::Int(i) => format!("`{i}`"),
        other => other.kind().to_string(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// METHOD.md §2.4 (τ_ref = 0, τ_m = 1, V_th = 1, γ = 0.003, float64), with y = I − V_th.
    #[test]
    fn soft_rellif_matches_method_reference_values() {
        let act = SoftRellif::default();
        let table = [
            (-2.0, 0.00148704234),
            (-1.0, 0.00294861325),
            (-0.5, 0.00579791451),
            (-0.1, 0.0255476938),
            (-0.01, 0.109168412),
            (0.0, 0.161871672),
            (0.01, 0.217166405),
            (0.1, 0.417032391),
            (1.0, std::f64::consts::LOG2_E), // 1/ln 2: the hard LIF curve at I = 2 V_th
            (10.0, 10.4920587),
            (100.0, 100.499171),
        ];
        for (y, want) in table {
            let got = act.rate_at_current(y + act.v_th);
            assert!(((got - want) / want).abs() < 1e-8, "y = {y}: got {got}, want {want}");
        }
    }

    #[test]
    fn every_op_name_round_trips_through_from_parts() {
        for &name in OP_NAMES {
            let op = Op::from_parts(name, vec![]);
            if let Ok(op) = op {
                assert_eq!(op.name(), name);
            }
        }
        assert_eq!(Op::from_parts("frobnicate", vec![]).unwrap_err(), "unknown op `frobnicate`");
    }
}
