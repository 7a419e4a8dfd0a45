//! Writing dense layers and the soft-ReLLIF activation as standard ONNX operators, in the
//! forms `torch.onnx.export` produces (METHOD.md §2.7), so any ONNX runtime can run the model
//! and s2act's recognizer reads it back. Used by the trainer's actor export, the test models
//! and the benchmarks.

use s2act_ir::SoftRellif;

use crate::build::{ModelBuilder, NodeAttr};

/// Scalar initializers shared by value, as torch's exporter merges equal constants.
#[derive(Default)]
pub struct ScalarPool {
    names: Vec<(u32, String)>,
}

impl ScalarPool {
    /// The initializer holding `v`, added on first use.
    pub fn get(&mut self, m: &mut ModelBuilder, v: f32) -> String {
        if let Some((_, n)) = self.names.iter().find(|(bits, _)| *bits == v.to_bits()) {
            return n.clone();
        }
        let n = format!("scalar_{}", self.names.len());
        m.init_f32(&n, &[], &[v]);
        self.names.push((v.to_bits(), n.clone()));
        n
    }
}

/// Which of the exporters' forms to write.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SoftRellifForm {
    /// `amp / (τ_ref + τ_m · log1p(V_th / (γ · softplus(y/γ))))`; exact in float32 only above
    /// `y ≈ −0.3` (METHOD.md §2.5).
    Plain,
    /// nengo-dl's safe form: `Where(y/γ > −20, plain, amp / (τ_ref + τ_m · (ln V_th − ln γ −
    /// y/γ)))`, finite everywhere.
    TwoBranch,
}

/// One exported activation: the curve (the one definition, `s2act_ir::SoftRellif`) and how
/// an exporter spells it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SoftRellifExport {
    /// The curve's parameters, written as float32 constants (`τ_ref = 0` and `amplitude = 1`
    /// are not written).
    pub params: SoftRellif,
    /// Whether the input includes the threshold and a `Sub(x, V_th)` is written; otherwise the
    /// input is `y = I − V_th` already (the shift folded into the previous layer's bias).
    pub explicit_sub: bool,
    /// Which form.
    pub form: SoftRellifForm,
}

impl SoftRellifExport {
    /// The paper's parameters (V_th = 1, γ = 0.003, τ_m = 1, τ_ref = 0), safe form.
    pub const PAPER: SoftRellifExport =
        SoftRellifExport { params: SoftRellif::PAPER, explicit_sub: false, form: SoftRellifForm::TwoBranch };
}

/// The parameters as the file stores them (float32), with the export choices.
#[derive(Clone, Copy)]
struct Written {
    v_th: f32,
    gamma: f32,
    tau_m: f32,
    tau_ref: f32,
    amplitude: f32,
    explicit_sub: bool,
}

impl Written {
    fn of(e: &SoftRellifExport) -> Written {
        let p = &e.params;
        Written {
            v_th: p.v_th as f32,
            gamma: p.gamma as f32,
            tau_m: p.tau_m as f32,
            tau_ref: p.tau_ref as f32,
            amplitude: p.amplitude as f32,
            explicit_sub: e.explicit_sub,
        }
    }
}

/// Writes `Gemm(x, W, b)` with `transB = 1` (PyTorch's `nn.Linear`; `weight` is `[out, in]`
/// row-major) as node `/{prefix}/Gemm`, and returns its output name.
pub fn write_linear(m: &mut ModelBuilder, prefix: &str, x: &str, weight: &[f32], bias: &[f32]) -> String {
    let (out, inp) = (bias.len(), weight.len() / bias.len().max(1));
    let (w, b, y) = (format!("{prefix}.weight"), format!("{prefix}.bias"), format!("/{prefix}/Gemm_output_0"));
    m.init_f32(&w, &[out, inp], weight);
    m.init_f32(&b, &[out], bias);
    let attrs = [("alpha", NodeAttr::Float(1.0)), ("beta", NodeAttr::Float(1.0)), ("transB", NodeAttr::Int(1))];
    m.named_node(&format!("/{prefix}/Gemm"), "Gemm", &[x, &w, &b], &[&y], &attrs);
    y
}

/// Writes the activation on `x` under node names `/{prefix}/...` and returns its output name.
pub fn write_soft_rellif(
    m: &mut ModelBuilder,
    prefix: &str,
    x: &str,
    a: SoftRellifExport,
    pool: &mut ScalarPool,
) -> String {
    let written = Written::of(&a);
    match a.form {
        SoftRellifForm::Plain => plain(m, prefix, x, written, pool),
        SoftRellifForm::TwoBranch => two_branch(m, prefix, x, written, pool),
    }
}

struct Names<'a> {
    prefix: &'a str,
}

impl Names<'_> {
    fn out(&self, s: &str) -> String {
        format!("/{}/{s}_output_0", self.prefix)
    }

    fn node(&self, m: &mut ModelBuilder, op: &str, inputs: &[&str], name: &str) -> String {
        let out = self.out(name);
        m.named_node(&format!("/{}/{name}", self.prefix), op, inputs, &[&out], &[]);
        out
    }
}

/// The plain form; with `amplitude` and `τ_ref` applied after the reciprocal as torch writes
/// `amp / (τ_ref + τ_m · q)`.
fn plain(m: &mut ModelBuilder, prefix: &str, x: &str, a: Written, pool: &mut ScalarPool) -> String {
    let n = Names { prefix };
    let den = plain_denominator(m, &n, x, a, pool);
    finish(m, &n, &den, a, pool, "")
}

/// `τ_ref + τ_m · log1p(V_th / (γ · softplus(y/γ)))`, with torch's softplus threshold.
fn plain_denominator(m: &mut ModelBuilder, n: &Names, x: &str, a: Written, pool: &mut ScalarPool) -> String {
    let y = if a.explicit_sub {
        let v = pool.get(m, a.v_th);
        n.node(m, "Sub", &[x, &v], "Sub")
    } else {
        x.to_string()
    };
    let g = pool.get(m, a.gamma);
    let s = n.node(m, "Div", &[&y, &g], "Div");
    let twenty = pool.get(m, 20.0);
    let gt = n.node(m, "Greater", &[&s, &twenty], "Greater");
    let sp = n.node(m, "Softplus", &[&s], "Softplus");
    let sp = n.node(m, "Where", &[&gt, &s, &sp], "Where");
    let z = n.node(m, "Mul", &[&g, &sp], "Mul");
    let r = n.node(m, "Reciprocal", &[&z], "Reciprocal");
    let frac = if a.v_th == 1.0 {
        r
    } else {
        let v = pool.get(m, a.v_th);
        n.node(m, "Mul", &[&r, &v], "Mul_vth")
    };
    let one = pool.get(m, 1.0);
    let q = n.node(m, "Add", &[&frac, &one], "Add");
    let l = n.node(m, "Log", &[&q], "Log");
    scaled_sum(m, n, &l, a, pool, "")
}

/// `τ_ref + τ_m · q`.
fn scaled_sum(m: &mut ModelBuilder, n: &Names, q: &str, a: Written, pool: &mut ScalarPool, tag: &str) -> String {
    let tm = pool.get(m, a.tau_m);
    let d = n.node(m, "Mul", &[q, &tm], &format!("Mul_1{tag}"));
    if a.tau_ref == 0.0 {
        return d;
    }
    let tr = pool.get(m, a.tau_ref);
    n.node(m, "Add", &[&tr, &d], &format!("Add_1{tag}"))
}

/// `amp / den`, as `Reciprocal` then `Mul` (or the reciprocal alone when `amp = 1`).
fn finish(m: &mut ModelBuilder, n: &Names, den: &str, a: Written, pool: &mut ScalarPool, tag: &str) -> String {
    let r = n.node(m, "Reciprocal", &[den], &format!("Reciprocal_1{tag}"));
    if a.amplitude == 1.0 {
        return r;
    }
    let amp = pool.get(m, a.amplitude);
    n.node(m, "Mul", &[&r, &amp], &format!("Mul_2{tag}"))
}

fn two_branch(m: &mut ModelBuilder, prefix: &str, x: &str, a: Written, pool: &mut ScalarPool) -> String {
    let n = Names { prefix };
    let den = plain_denominator(m, &n, x, a, pool);
    let s = n.out("Div");
    let minus20 = pool.get(m, -20.0);
    let gt = n.node(m, "Greater", &[&s, &minus20], "Greater_safe");
    let c0 = pool.get(m, (f64::from(a.v_th).ln() - f64::from(a.gamma).ln()) as f32);
    let shape = n.node(m, "Shape", &[&s], "Shape");
    let c0 = n.node(m, "Expand", &[&c0, &shape], "Expand");
    let tail = n.node(m, "Sub", &[&c0, &s], "Sub_tail");
    let tail_den = scaled_sum(m, &n, &tail, a, pool, "_tail");
    let den = n.node(m, "Where", &[&gt, &den, &tail_den], "Where_safe");
    finish(m, &n, &den, a, pool, "")
}
