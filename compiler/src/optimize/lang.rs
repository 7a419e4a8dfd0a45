//! The e-graph language of element-wise activation subgraphs, and its constant-folding
//! analysis.
//!
//! Leaves are scalar constants ([`Scalar`]) and opaque values (`Var`, any tensor that is not
//! an element-wise result: a dense output, a graph input, a vector constant). The `srl-*`
//! operators are named intermediate stages of soft-ReLLIF recognition: each denotes exactly
//! the sub-expression it replaced (documented on the variant), so every rule is an
//! equivalence; the cost model never extracts them.

use std::fmt;
use std::str::FromStr;

use egg::{Analysis, DidMerge, EGraph, Id, Language};

/// A scalar constant, compared by its `f64` bits (so it can be hashed and ordered).
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Debug)]
pub struct Scalar(pub u64);

impl Scalar {
    /// The constant for `v`.
    pub fn new(v: f64) -> Scalar {
        // One zero: -0.0 and 0.0 are the same constant for recognition purposes.
        Scalar(if v == 0.0 { 0 } else { v.to_bits() })
    }

    /// The value.
    pub fn get(self) -> f64 {
        f64::from_bits(self.0)
    }
}

impl fmt::Display for Scalar {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&s2act_ir::text::num::fmt_f64(self.get()))
    }
}

impl FromStr for Scalar {
    type Err = String;

    fn from_str(s: &str) -> Result<Scalar, String> {
        // Only strings that start like a number: anything else is a variable name.
        if !s.starts_with(|c: char| c.is_ascii_digit() || c == '-' || c == '.') {
            return Err(format!("`{s}` is not a number"));
        }
        s2act_ir::text::num::parse_f64(s).map(Scalar::new).ok_or_else(|| format!("`{s}` is not a number"))
    }
}

mod language {
    // define_language! cannot attach docs to variants; each is documented by the comment
    // above it and by the crate-level description of the rule stages.
    #![allow(missing_docs)]
    use super::Scalar;
    use egg::{Id, Symbol, define_language};

    define_language! {
        /// Element-wise expressions over scalar constants and opaque tensor values.
        pub enum Act {
            "add" = Add([Id; 2]),
            "sub" = Sub([Id; 2]),
            "mul" = Mul([Id; 2]),
            "div" = Div([Id; 2]),
            "neg" = Neg(Id),
            "recip" = Recip(Id),
            "exp" = Exp(Id),
            "log" = Log(Id),
            "log1p" = Log1p(Id),
            "softplus" = Softplus(Id),
            "sigmoid" = Sigmoid(Id),
            "tanh" = Tanh(Id),
            "relu" = Relu(Id),
            "gt" = Gt([Id; 2]),
            "lt" = Lt([Id; 2]),
            "where" = Where([Id; 3]),
            // (srl-arg y ig k) = k / softplus(ig · y)
            "srl-arg" = SrlArg([Id; 3]),
            // (srl-log y ig k) = log1p(srl-arg y ig k)
            "srl-log" = SrlLog([Id; 3]),
            // (srl-den y ig k tm tr) = tr + tm · srl-log y ig k
            "srl-den" = SrlDen([Id; 5]),
            // (srl-rate y ig k tm tr a) = a / srl-den y ig k tm tr
            "srl-rate" = SrlRate([Id; 6]),
            // (srl-tail y ig c0) = c0 − ig · y, the log term's asymptote far below threshold
            "srl-tail" = SrlTail([Id; 3]),
            // (srl-tden y ig c0 tm tr) = tr + tm · srl-tail y ig c0
            "srl-tden" = SrlTden([Id; 5]),
            // (srl-trate y ig c0 tm tr a) = a / srl-tden y ig c0 tm tr
            "srl-trate" = SrlTrate([Id; 6]),
            // (srl-gsp s t) = softplus(where(s > t, s, 0)), nengo-dl's guarded softplus
            "srl-gsp" = SrlGsp([Id; 2]),
            // (srl-garg y ig k t) = k / srl-gsp (ig · y) t
            "srl-garg" = SrlGarg([Id; 4]),
            // (srl-glog y ig k t) = log1p(srl-garg y ig k t)
            "srl-glog" = SrlGlog([Id; 4]),
            // (soft-rellif i gamma v_th tau_m tau_ref amplitude), the IR's `soft_rellif`
            "soft-rellif" = SoftRellif([Id; 6]),
            Num(Scalar),
            Var(Symbol),
        }
    }
}

pub use language::Act;

impl Act {
    /// Whether the node is one of soft-ReLLIF's named intermediate stages (`srl-*`), which
    /// only the rules create and extraction must never keep.
    pub fn is_named_stage(&self) -> bool {
        matches!(
            self,
            Act::SrlArg(_)
                | Act::SrlLog(_)
                | Act::SrlDen(_)
                | Act::SrlRate(_)
                | Act::SrlTail(_)
                | Act::SrlTden(_)
                | Act::SrlTrate(_)
                | Act::SrlGsp(_)
                | Act::SrlGarg(_)
                | Act::SrlGlog(_)
        )
    }
}

/// Constant folding: every e-class whose value is a known scalar gets a `Num` node.
#[derive(Default, Clone, Copy, Debug)]
pub struct ConstFold;

/// The e-graph type of the activation pass.
pub type ActGraph = EGraph<Act, ConstFold>;

impl Analysis<Act> for ConstFold {
    type Data = Option<Scalar>;

    fn make(egraph: &mut ActGraph, enode: &Act, _id: Id) -> Option<Scalar> {
        let c = |i: &Id| egraph[*i].data.map(Scalar::get);
        let v = match enode {
            Act::Num(n) => n.get(),
            Act::Add([a, b]) => c(a)? + c(b)?,
            Act::Sub([a, b]) => c(a)? - c(b)?,
            Act::Mul([a, b]) => c(a)? * c(b)?,
            Act::Div([a, b]) => c(a)? / c(b)?,
            Act::Neg(a) => -c(a)?,
            Act::Recip(a) => 1.0 / c(a)?,
            Act::Exp(a) => c(a)?.exp(),
            Act::Log(a) => c(a)?.ln(),
            Act::Log1p(a) => c(a)?.ln_1p(),
            Act::Softplus(a) => {
                let x = c(a)?;
                x.max(0.0) + (-x.abs()).exp().ln_1p()
            }
            Act::Sigmoid(a) => 1.0 / (1.0 + (-c(a)?).exp()),
            Act::Tanh(a) => c(a)?.tanh(),
            Act::Relu(a) => c(a)?.max(0.0),
            _ => return None,
        };
        // Only finite results are constants: folding 1/0 would hide a real division by zero.
        v.is_finite().then(|| Scalar::new(v))
    }

    fn merge(&mut self, a: &mut Option<Scalar>, b: Option<Scalar>) -> DidMerge {
        // Two constants can meet only through an approximate rule (torch's softplus threshold,
        // the far-below-threshold branch) or folding in another order; they agree to rounding,
        // so keeping either is right.
        egg::merge_option(a, b, |_, _| DidMerge(false, false))
    }

    fn modify(egraph: &mut ActGraph, id: Id) {
        if let Some(c) = egraph[id].data {
            let added = egraph.add(Act::Num(c));
            egraph.union(id, added);
            // A constant class needs no structure: keep only the leaf.
            egraph[id].nodes.retain(|n| n.is_leaf());
        }
    }
}

/// The constant value of an e-class, if it is one.
pub fn constant(egraph: &ActGraph, id: Id) -> Option<f64> {
    egraph[id].data.map(Scalar::get)
}
