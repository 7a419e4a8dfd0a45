//! The numeric check behind the rules: an element-wise function of one value with scalar
//! constants is evaluated on a dense probe of its input range and fitted to ReLU and to the
//! soft-ReLLIF family; a fit is accepted only when it agrees everywhere on the probe within
//! [`TOLERANCE`].
//!
//! The error at a point is `|f − g| / max(1, |f|)`: absolute where the values are below 1,
//! relative above. ReLU is fitted as `a · max(x − c, 0)` by a line through the positive part.
//! Soft-ReLLIF is fitted as `A / (R + ln(1 + V / (γ · softplus((x − c)/γ))))` (τ_m = 1: only
//! `amplitude/τ_m` and `τ_ref/τ_m` shape the curve, and the quantizer reads only those): for
//! each threshold `c`, softening `γ` and `V_th` of a grid the best `A` and `R` are a linear
//! least-squares problem in `1/f`, the grid is refined around its best point, and
//! Levenberg–Marquardt polishes all five parameters.

use egg::{RecExpr, Symbol};
use s2act_ir::SoftRellif;

use super::lang::{Act, Scalar};

/// Largest accepted error, `|f − g| / max(1, |f|)`, anywhere on the probe.
pub const TOLERANCE: f64 = 1e-5;

/// Points of the uniform probe over the input range.
pub const PROBE_POINTS: usize = 4097;

/// Evaluates a base-language expression (no `srl-*` stages) with every variable set to `x`.
/// Comparisons are 1 or 0; `log(u + 1)` is `log1p(u)`; `soft-rellif` is the IR's two-branch
/// curve.
pub fn eval(expr: &RecExpr<Act>, x: f64) -> f64 {
    let nodes = expr.as_ref();
    let mut v: Vec<f64> = Vec::with_capacity(nodes.len());
    for n in nodes {
        let c = |i: &egg::Id| v[usize::from(*i)];
        let y = match n {
            Act::Num(s) => s.get(),
            Act::Var(_) => x,
            Act::Add([a, b]) => c(a) + c(b),
            Act::Sub([a, b]) => c(a) - c(b),
            Act::Mul([a, b]) => c(a) * c(b),
            Act::Div([a, b]) => c(a) / c(b),
            Act::Neg(a) => -c(a),
            Act::Recip(a) => 1.0 / c(a),
            Act::Exp(a) => c(a).exp(),
            Act::Log(a) => match one_plus(nodes, *a) {
                // Exporters write log1p(u) as log(u + 1) (ONNX has no log1p); read it back as
                // the rules do, or the plain formula would lose its tail to rounding in 1 + u.
                Some(u) => c(&u).ln_1p(),
                None => c(a).ln(),
            },
            Act::Log1p(a) => c(a).ln_1p(),
            Act::Softplus(a) => softplus(c(a)),
            Act::Sigmoid(a) => 1.0 / (1.0 + (-c(a)).exp()),
            Act::Tanh(a) => c(a).tanh(),
            Act::Relu(a) => c(a).max(0.0),
            Act::Gt([a, b]) => f64::from(u8::from(c(a) > c(b))),
            Act::Lt([a, b]) => f64::from(u8::from(c(a) < c(b))),
            Act::Where([k, a, b]) => {
                if c(k) != 0.0 {
                    c(a)
                } else {
                    c(b)
                }
            }
            Act::SoftRellif([i, g, vt, tm, tr, a]) => {
                SoftRellif { gamma: c(g), v_th: c(vt), tau_m: c(tm), tau_ref: c(tr), amplitude: c(a) }
                    .rate_at_current(c(i))
            }
            _ => f64::NAN,
        };
        v.push(y);
    }
    v.last().copied().unwrap_or(f64::NAN)
}

/// `u` when node `i` is `u + 1` or `1 + u`.
fn one_plus(nodes: &[Act], i: egg::Id) -> Option<egg::Id> {
    let is_one = |j: &egg::Id| matches!(nodes[usize::from(*j)], Act::Num(n) if n.get() == 1.0);
    match &nodes[usize::from(i)] {
        Act::Add([u, one]) if is_one(one) => Some(*u),
        Act::Add([one, u]) if is_one(one) => Some(*u),
        _ => None,
    }
}

/// The one variable of `expr`, if it has exactly one and no `srl-*` stage: the expressions the
/// fit accepts ("scalar-parameterised": every other leaf is a scalar constant).
pub fn single_variable(expr: &RecExpr<Act>) -> Option<Symbol> {
    let mut var = None;
    for n in expr.as_ref() {
        match n {
            Act::Var(s) if var.is_some_and(|v| v != *s) => return None,
            Act::Var(s) => var = Some(*s),
            n if n.is_named_stage() => return None,
            _ => {}
        }
    }
    var
}

/// The stable softplus.
fn softplus(x: f64) -> f64 {
    x.max(0.0) + (-x.abs()).exp().ln_1p()
}

/// The uniform probe of `[lo, hi]`.
pub fn probe(lo: f64, hi: f64) -> Vec<f64> {
    grid(lo, hi, PROBE_POINTS)
}

fn grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    (0..n).map(|k| lo + (hi - lo) * k as f64 / (n - 1) as f64).collect()
}

/// `max |f − g| / max(1, |f|)` over `points`, with the point where it is reached; a point where
/// either is not finite (or they disagree on being finite) counts as an infinite error.
pub fn max_error(f: impl Fn(f64) -> f64, g: impl Fn(f64) -> f64, points: &[f64]) -> (f64, f64) {
    let mut worst = (0.0, points.first().copied().unwrap_or(0.0));
    for &x in points {
        let (a, b) = (f(x), g(x));
        let e = if a.is_finite() && b.is_finite() { (a - b).abs() / a.abs().max(1.0) } else { f64::INFINITY };
        if e > worst.0 || e.is_nan() {
            worst = (e, x);
        }
    }
    worst
}

/// A member of a family the chip runs.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Family {
    /// `scale · max(x − offset, 0)`.
    Relu {
        /// Slope above the kink.
        scale: f64,
        /// Where the kink is.
        offset: f64,
    },
    /// `soft_rellif(x + shift)`: the IR's activation reads the current including `V_th`.
    SoftRellif {
        /// The curve.
        params: SoftRellif,
        /// Added to the input: `V_th` minus the threshold's position in `x`.
        shift: f64,
    },
}

impl Family {
    /// The value at `x`.
    pub fn eval(&self, x: f64) -> f64 {
        match *self {
            Family::Relu { scale, offset } => scale * (x - offset).max(0.0),
            Family::SoftRellif { params, shift } => params.rate_at_current(x + shift),
        }
    }

    /// The expression of this member applied to `leaf`, without identity operations.
    pub fn to_expr(&self, leaf: Symbol) -> RecExpr<Act> {
        let mut e = RecExpr::default();
        let mut x = e.add(Act::Var(leaf));
        let num = |e: &mut RecExpr<Act>, v: f64| e.add(Act::Num(Scalar::new(v)));
        match *self {
            Family::Relu { scale, offset } => {
                if offset != 0.0 {
                    let c = num(&mut e, -offset);
                    x = e.add(Act::Add([x, c]));
                }
                let r = e.add(Act::Relu(x));
                if scale != 1.0 {
                    let a = num(&mut e, scale);
                    e.add(Act::Mul([r, a]));
                }
            }
            Family::SoftRellif { params: p, shift } => {
                if shift != 0.0 {
                    let c = num(&mut e, shift);
                    x = e.add(Act::Add([x, c]));
                }
                let ids = [p.gamma, p.v_th, p.tau_m, p.tau_ref, p.amplitude].map(|v| num(&mut e, v));
                e.add(Act::SoftRellif([x, ids[0], ids[1], ids[2], ids[3], ids[4]]));
            }
        }
        e
    }

    /// How the member reads in a note.
    pub fn describe(&self) -> String {
        // Seven significant digits are as many as the float32 graphs have.
        let f = |v: f64| if v != 0.0 && v.abs() < 1e-4 { format!("{:e}", v as f32) } else { format!("{}", v as f32) };
        match *self {
            Family::Relu { scale, offset } => format!("relu (scale {}, kink at {})", f(scale), f(offset)),
            Family::SoftRellif { params: p, shift } => format!(
                "soft_rellif (gamma {}, v_th {}, tau_m {}, tau_ref {}, amplitude {}, threshold at {})",
                f(p.gamma),
                f(p.v_th),
                f(p.tau_m),
                f(p.tau_ref),
                f(p.amplitude),
                f(p.v_th - shift)
            ),
        }
    }
}

/// An accepted fit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fit {
    /// The member found.
    pub family: Family,
    /// Its largest error on the probe.
    pub max_error: f64,
}

/// Why no member of either family agrees with the function.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Bad input: the function is not finite somewhere on the probe.
    #[error("its value is {value} at {x}, and ReLU and soft-ReLLIF are finite")]
    NotFinite {
        /// The point.
        x: f64,
        /// The value there.
        value: f64,
    },
    /// Bad input: the function falls somewhere, or is not positive where soft-ReLLIF is.
    #[error("it is not a rate curve: {reason}")]
    NotARate {
        /// What was seen.
        reason: String,
    },
    /// Bad input: the closest member found is too far.
    #[error(
        "the closest curve found, {closest}, differs from it by {error:.2e} at {at:.6} (error |f - g| / max(1, |f|), at most {TOLERANCE:e} accepted)"
    )]
    TooFar {
        /// The closest member found, described.
        closest: String,
        /// Its largest error on the probe.
        error: f64,
        /// Where that error is.
        at: f64,
    },
}

/// Fits `f` on `[lo, hi]` to ReLU, then to soft-ReLLIF, and accepts the first whose largest
/// error on the probe is at most [`TOLERANCE`].
pub fn fit(f: impl Fn(f64) -> f64, lo: f64, hi: f64) -> Result<Fit, FitError> {
    let points = probe(lo, hi);
    let values: Vec<f64> = points.iter().map(|&x| f(x)).collect();
    if let Some((x, v)) = points.iter().zip(&values).find(|(_, v)| !v.is_finite()) {
        return Err(FitError::NotFinite { x: *x, value: *v });
    }
    let relu = fit_relu(&points, &values);
    if let Some(r) = relu
        && r.max_error <= TOLERANCE
    {
        return Ok(r);
    }
    check_rate(&points, &values)?;
    let (family, (error, at)) = fit_soft_rellif(&f, &points, &values, lo, hi);
    if error <= TOLERANCE {
        return Ok(Fit { family, max_error: error });
    }
    // Report whichever family came closer.
    let (closest, error, at) = match relu {
        Some(r) if r.max_error < error => {
            let (e, at) = max_error(&f, |x| r.family.eval(x), &points);
            (r.family.describe(), e, at)
        }
        _ => (family.describe(), error, at),
    };
    Err(FitError::TooFar { closest, error, at })
}

/// A soft-ReLLIF rate is positive and increasing.
fn check_rate(points: &[f64], values: &[f64]) -> Result<(), FitError> {
    if let Some((x, v)) = points.iter().zip(values).find(|(_, v)| **v <= 0.0) {
        return Err(FitError::NotARate { reason: format!("its value is {v} at {x}, and soft-ReLLIF is positive") });
    }
    for k in 1..values.len() {
        // Rounding may wiggle a flat stretch; a real fall is larger than that.
        if values[k] < values[k - 1] - 1e-12 * values[k - 1].abs().max(1.0) {
            return Err(FitError::NotARate {
                reason: format!(
                    "it falls from {} to {} at {}, and soft-ReLLIF increases",
                    values[k - 1],
                    values[k],
                    points[k]
                ),
            });
        }
    }
    Ok(())
}

/// `a · max(x − c, 0)` through the positive part of `values`, exact for a ReLU.
fn fit_relu(points: &[f64], values: &[f64]) -> Option<Fit> {
    let top = values.iter().fold(0.0f64, |m, v| m.max(*v));
    let pos: Vec<(f64, f64)> =
        points.iter().zip(values).filter(|(_, v)| **v > 1e-9 * top.max(1e-300)).map(|(x, v)| (*x, *v)).collect();
    if pos.len() < 2 {
        return None;
    }
    let n = pos.len() as f64;
    let (mx, my) = (pos.iter().map(|p| p.0).sum::<f64>() / n, pos.iter().map(|p| p.1).sum::<f64>() / n);
    let sxy: f64 = pos.iter().map(|(x, y)| (x - mx) * (y - my)).sum();
    let sxx: f64 = pos.iter().map(|(x, _)| (x - mx) * (x - mx)).sum();
    let scale = sxy / sxx;
    // Also refuses NaN.
    if scale.is_nan() || scale <= 0.0 {
        return None;
    }
    let offset = mx - my / scale;
    // Exact members come out within rounding of 1 and 0: take those values.
    let scale = if (scale - 1.0).abs() <= 1e-9 { 1.0 } else { scale };
    let offset = if offset.abs() <= 1e-9 * (points[points.len() - 1] - points[0]) { 0.0 } else { offset };
    let family = Family::Relu { scale, offset };
    let max_error =
        points.iter().zip(values).map(|(&x, &y)| (family.eval(x) - y).abs() / y.abs().max(1.0)).fold(0.0, f64::max);
    Some(Fit { family, max_error })
}

/// Soft-ReLLIF parameters in fitting coordinates: threshold `c`, `ln γ`, `ln V_th`, `ln A`, `R`.
type Params = [f64; 5];

fn to_family(p: &Params) -> Family {
    let (gamma, v_th) = (p[1].exp(), p[2].exp());
    // A refractory period of rounding size is none.
    let tau_ref = if p[4] > 1e-9 { p[4] } else { 0.0 };
    let params = SoftRellif { gamma, v_th, tau_m: 1.0, tau_ref, amplitude: p[3].exp() };
    Family::SoftRellif { params, shift: v_th - p[0] }
}

/// `ln(1 + V/(γ · softplus(s)))` with `s = (x − c)/γ`, and its asymptote below the IR's switch.
fn log_term(x: f64, c: f64, gamma: f64, v_th: f64) -> f64 {
    let s = (x - c) / gamma;
    if s > SoftRellif::TAIL_SWITCH { (v_th / (gamma * softplus(s))).ln_1p() } else { v_th.ln() - gamma.ln() - s }
}

/// The best `A` and `R` for threshold `c`, `γ`, `V_th`: `1/f = (R + q)/A` is linear in
/// `(R/A, 1/A)`; residuals are weighted to approximate the error measure in `f`.
fn best_linear(points: &[f64], values: &[f64], c: f64, gamma: f64, v_th: f64) -> Option<(f64, f64)> {
    let (mut a11, mut a12, mut a22, mut b1, mut b2) = (0.0, 0.0, 0.0, 0.0, 0.0);
    for (&x, &y) in points.iter().zip(values) {
        let q = log_term(x, c, gamma, v_th);
        let w = 1.0 / y.max(1.0);
        let (u1, u2, t) = (y * y * w, y * y * q * w, y * w);
        a11 += u1 * u1;
        a12 += u1 * u2;
        a22 += u2 * u2;
        b1 += u1 * t;
        b2 += u2 * t;
    }
    let det = a11 * a22 - a12 * a12;
    if det.is_nan() || det == 0.0 {
        return None;
    }
    let alpha = (b1 * a22 - b2 * a12) / det;
    let beta = (a11 * b2 - a12 * b1) / det;
    (beta > 0.0).then(|| (1.0 / beta, (alpha / beta).max(0.0)))
}

fn model(p: &Params, x: f64) -> f64 {
    p[3].exp() / (p[4] + log_term(x, p[0], p[1].exp(), p[2].exp()))
}

fn worst(p: &Params, points: &[f64], values: &[f64]) -> f64 {
    points
        .iter()
        .zip(values)
        .map(|(&x, &y)| {
            let e = (model(p, x) - y).abs() / y.abs().max(1.0);
            if e.is_finite() { e } else { f64::INFINITY }
        })
        .fold(0.0, f64::max)
}

/// The `keep` best points of the grid of `(c, ln γ, ln V)` around `center` with `steps`, each
/// with its `A` and `R` solved, best first.
fn grid_search(
    points: &[f64],
    values: &[f64],
    center: [f64; 3],
    steps: [f64; 3],
    n: i32,
    keep: usize,
) -> Vec<(Params, f64)> {
    let mut found: Vec<(Params, f64)> = Vec::new();
    for i in -n..=n {
        for j in -n..=n {
            for k in -n..=n {
                let c = center[0] + f64::from(i) * steps[0];
                let (lg, lv) = (center[1] + f64::from(j) * steps[1], center[2] + f64::from(k) * steps[2]);
                let Some((a, r)) = best_linear(points, values, c, lg.exp(), lv.exp()) else { continue };
                let p = [c, lg, lv, a.ln(), r];
                found.push((p, worst(&p, points, values)));
            }
        }
    }
    found.sort_by(|a, b| a.1.total_cmp(&b.1));
    // Starts that differ only in γ are one start where γ has no visible effect.
    let mut kept: Vec<(Params, f64)> = Vec::with_capacity(keep);
    for (p, e) in found {
        if kept.len() == keep {
            break;
        }
        if !kept.iter().any(|(q, _)| q[0] == p[0] && q[2] == p[2]) {
            kept.push((p, e));
        }
    }
    kept
}

fn fit_soft_rellif(f: &impl Fn(f64) -> f64, points: &[f64], values: &[f64], lo: f64, hi: f64) -> (Family, (f64, f64)) {
    let width = hi - lo;
    let bends = bend_sample(points, values, 128);
    let mut coarse: Vec<f64> = grid(lo, hi, 129);
    coarse.extend(&bends);
    let coarse_values: Vec<f64> = coarse.iter().map(|&x| f(x)).collect();
    // The threshold may lie below the range (every input fires); γ and V_th span the scales a
    // layer's range can show.
    let center = [lo, (1e-2 * width).ln(), width.ln()];
    let steps = [width / 20.0, 10f64.ln() / 4.0, 10f64.ln() / 4.0];
    // Where the range never reaches the threshold, γ has no effect and the valleys of the
    // least-squares problem are long and flat: several starts, and bounds that keep γ and V_th
    // at sizes the range can show instead of drifting off.
    let bounds = [(width * 1e-6).ln(), (width * 10.0).ln(), (width * 1e-4).ln(), (width * 1e4).ln()];
    let mut best: Option<(Family, (f64, f64))> = None;
    for (start, _) in grid_search(&coarse, &coarse_values, center, steps, 10, 6) {
        let mut p = start;
        let mut steps = steps;
        for _ in 0..6 {
            steps = steps.map(|s| s / 3.0);
            if let Some((q, _)) = grid_search(&coarse, &coarse_values, [p[0], p[1], p[2]], steps, 3, 1).pop() {
                p = q;
            }
        }
        let mut sample = fitting_sample(&p, lo, hi);
        sample.extend(&bends);
        let sample_values: Vec<f64> = sample.iter().map(|&x| f(x)).collect();
        p = levenberg_marquardt(p, &sample, &sample_values, bounds);
        // A threshold within rounding of 0 is at 0 (the usual place; then no shift is added).
        if p[0].abs() <= 1e-9 * width {
            p[0] = 0.0;
        }
        let family = to_family(&p);
        let mut check = points.to_vec();
        check.extend(fitting_sample(&p, lo, hi));
        let error = max_error(f, |x| family.eval(x), &check);
        if best.as_ref().is_none_or(|b| error.0 < b.1.0) {
            best = Some((family, error));
        }
        if error.0 <= TOLERANCE / 100.0 {
            break;
        }
    }
    best.unwrap_or_else(|| (to_family(&[lo, (1e-2 * width).ln(), width.ln(), 0.0, 0.0]), (f64::INFINITY, lo)))
}

/// `n` probe points spread by how fast the slope changes: a soft-ReLLIF bends within a few γ
/// of its threshold, which a uniform sample of a wide range would step over.
fn bend_sample(points: &[f64], values: &[f64], n: usize) -> Vec<f64> {
    let bend: Vec<f64> =
        (1..values.len() - 1).map(|k| (values[k + 1] - 2.0 * values[k] + values[k - 1]).abs()).collect();
    let total: f64 = bend.iter().sum();
    if total.is_nan() || total <= 0.0 {
        return vec![];
    }
    let mut out = Vec::with_capacity(n);
    let (mut acc, mut k) = (0.0, 0);
    for i in 0..n {
        let target = (i as f64 + 0.5) / n as f64 * total;
        while k + 1 < bend.len() && acc + bend[k] < target {
            acc += bend[k];
            k += 1;
        }
        out.push(points[k + 1]);
    }
    out
}

/// A uniform sample of the range plus a dense one around the fitted threshold, where the
/// curve bends within a few γ.
fn fitting_sample(p: &Params, lo: f64, hi: f64) -> Vec<f64> {
    let gamma = p[1].exp();
    let (a, b) = ((p[0] - 50.0 * gamma).max(lo), (p[0] + 50.0 * gamma).min(hi));
    let mut s = grid(lo, hi, 513);
    if a < b {
        s.extend(grid(a, b, 257));
    }
    s
}

/// Least squares on `(model − y) / max(1, |y|)` with a forward-difference Jacobian.
fn levenberg_marquardt(mut p: Params, xs: &[f64], ys: &[f64], [g_lo, g_hi, v_lo, v_hi]: [f64; 4]) -> Params {
    let residuals = |p: &Params| -> Vec<f64> {
        xs.iter().zip(ys).map(|(&x, &y)| (model(p, x) - y) / y.abs().max(1.0)).collect::<Vec<f64>>()
    };
    let cost = |r: &[f64]| if r.iter().all(|v| v.is_finite()) { r.iter().map(|v| v * v).sum() } else { f64::INFINITY };
    let mut r = residuals(&p);
    let mut current: f64 = cost(&r);
    let mut lambda = 1e-3;
    for _ in 0..2000 {
        let jac: Vec<Vec<f64>> = (0..5)
            .map(|k| {
                let h = 1e-7 * p[k].abs().max(1e-3);
                let mut q = p;
                q[k] += h;
                residuals(&q).iter().zip(&r).map(|(a, b)| (a - b) / h).collect()
            })
            .collect();
        let mut jtj = [[0.0; 5]; 5];
        let mut jtr = [0.0; 5];
        for a in 0..5 {
            jtr[a] = jac[a].iter().zip(&r).map(|(j, r)| j * r).sum();
            for b in 0..5 {
                jtj[a][b] = jac[a].iter().zip(&jac[b]).map(|(x, y)| x * y).sum();
            }
        }
        let mut improved = false;
        for _ in 0..12 {
            let mut m = jtj;
            for (d, row) in m.iter_mut().enumerate() {
                row[d] += lambda * row[d].max(1e-12);
            }
            let Some(step) = solve(m, jtr.map(|v| -v)) else { break };
            let mut q = p;
            q.iter_mut().zip(step).for_each(|(a, s)| *a += s);
            (q[1], q[2]) = (q[1].clamp(g_lo, g_hi), q[2].clamp(v_lo, v_hi));
            let rq = residuals(&q);
            let c = cost(&rq);
            if c < current {
                (p, r, current) = (q, rq, c);
                lambda = (lambda / 3.0).max(1e-12);
                improved = true;
                break;
            }
            lambda *= 4.0;
        }
        if !improved || current < 1e-28 {
            break;
        }
    }
    p
}

/// Solves `m · x = b` by Gaussian elimination with partial pivoting.
fn solve(mut m: [[f64; 5]; 5], mut b: [f64; 5]) -> Option<[f64; 5]> {
    for col in 0..5 {
        let pivot = (col..5).max_by(|&i, &j| m[i][col].abs().total_cmp(&m[j][col].abs()))?;
        if m[pivot][col].is_nan() || m[pivot][col] == 0.0 {
            return None;
        }
        m.swap(col, pivot);
        b.swap(col, pivot);
        let pivot_row = m[col];
        for row in col + 1..5 {
            let f = m[row][col] / pivot_row[col];
            m[row].iter_mut().zip(&pivot_row).skip(col).for_each(|(x, p)| *x -= f * p);
            b[row] -= f * b[col];
        }
    }
    let mut x = [0.0; 5];
    for row in (0..5).rev() {
        let s: f64 = (row + 1..5).map(|k| m[row][k] * x[k]).sum();
        x[row] = (b[row] - s) / m[row][row];
    }
    x.iter().all(|v| v.is_finite()).then_some(x)
}

#[cfg(test)]
#[path = "fit_tests.rs"]
mod tests;
