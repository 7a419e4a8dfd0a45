//! Equivalence tests, one per rule of the table: each rule fires on its example (the right-hand
//! side lands in the left-hand side's e-class), and both sides evaluate to the same numbers at
//! random points of the variables. Plus `egg::test_fn!` end-to-end recognitions.

use egg::{RecExpr, Runner, test_fn};
use s2act_ir::SoftRellif;

use super::lang::{Act, ActGraph};
use super::rules::{Rule, rules, table};

/// Evaluates an expression; `srl-*` nodes by the meaning documented in `lang.rs`.
fn eval(expr: &RecExpr<Act>, vars: &[(&str, f64)]) -> f64 {
    let nodes = expr.as_ref();
    let mut v: Vec<f64> = Vec::with_capacity(nodes.len());
    for n in nodes {
        let c = |i: &egg::Id, v: &Vec<f64>| v[usize::from(*i)];
        let sp = |x: f64| x.max(0.0) + (-x.abs()).exp().ln_1p();
        let x = match n {
            Act::Num(s) => s.get(),
            Act::Var(s) => vars.iter().find(|(k, _)| *k == s.as_str()).unwrap_or_else(|| panic!("unbound {s}")).1,
            Act::Add([a, b]) => c(a, &v) + c(b, &v),
            Act::Sub([a, b]) => c(a, &v) - c(b, &v),
            Act::Mul([a, b]) => c(a, &v) * c(b, &v),
            Act::Div([a, b]) => c(a, &v) / c(b, &v),
            Act::Neg(a) => -c(a, &v),
            Act::Recip(a) => 1.0 / c(a, &v),
            Act::Exp(a) => c(a, &v).exp(),
            Act::Log(a) => c(a, &v).ln(),
            Act::Log1p(a) => c(a, &v).ln_1p(),
            Act::Softplus(a) => sp(c(a, &v)),
            Act::Sigmoid(a) => 1.0 / (1.0 + (-c(a, &v)).exp()),
            Act::Tanh(a) => c(a, &v).tanh(),
            Act::Relu(a) => c(a, &v).max(0.0),
            Act::Gt([a, b]) => f64::from(u8::from(c(a, &v) > c(b, &v))),
            Act::Lt([a, b]) => f64::from(u8::from(c(a, &v) < c(b, &v))),
            Act::Where([k, a, b]) => {
                if c(k, &v) != 0.0 {
                    c(a, &v)
                } else {
                    c(b, &v)
                }
            }
            Act::SrlArg([y, ig, k]) => c(k, &v) / sp(c(ig, &v) * c(y, &v)),
            Act::SrlLog([y, ig, k]) => (c(k, &v) / sp(c(ig, &v) * c(y, &v))).ln_1p(),
            Act::SrlDen([y, ig, k, tm, tr]) => c(tr, &v) + c(tm, &v) * (c(k, &v) / sp(c(ig, &v) * c(y, &v))).ln_1p(),
            Act::SrlRate([y, ig, k, tm, tr, a]) => {
                c(a, &v) / (c(tr, &v) + c(tm, &v) * (c(k, &v) / sp(c(ig, &v) * c(y, &v))).ln_1p())
            }
            Act::SrlTail([y, ig, c0]) => c(c0, &v) - c(ig, &v) * c(y, &v),
            Act::SrlTden([y, ig, c0, tm, tr]) => c(tr, &v) + c(tm, &v) * (c(c0, &v) - c(ig, &v) * c(y, &v)),
            Act::SrlTrate([y, ig, c0, tm, tr, a]) => {
                c(a, &v) / (c(tr, &v) + c(tm, &v) * (c(c0, &v) - c(ig, &v) * c(y, &v)))
            }
            Act::SrlGsp([s, t]) => sp(if c(s, &v) > c(t, &v) { c(s, &v) } else { 0.0 }),
            Act::SrlGarg([y, ig, k, t]) => {
                let s = c(ig, &v) * c(y, &v);
                c(k, &v) / sp(if s > c(t, &v) { s } else { 0.0 })
            }
            Act::SrlGlog([y, ig, k, t]) => {
                let s = c(ig, &v) * c(y, &v);
                (c(k, &v) / sp(if s > c(t, &v) { s } else { 0.0 })).ln_1p()
            }
            Act::SoftRellif([i, g, vt, tm, tr, a]) => SoftRellif {
                gamma: c(g, &v),
                v_th: c(vt, &v),
                tau_m: c(tm, &v),
                tau_ref: c(tr, &v),
                amplitude: c(a, &v),
            }
            .rate_at_current(c(i, &v)),
        };
        v.push(x);
    }
    *v.last().expect("non-empty")
}

/// One example per rule: the rule, an instance of its left side, the right side it must
/// produce, the range of the free variable `y` (or `x`, `s`, ...), and the agreement tolerance
/// (exact rules: rounding only; approximate rules: their documented error).
struct Case {
    rule: &'static str,
    lhs: &'static str,
    rhs: &'static str,
    var: &'static str,
    range: (f64, f64),
    tol: f64,
}

const EXACT: f64 = 1e-12;

#[rustfmt::skip]
const CASES: &[Case] = &[
    Case { rule: "div-to-mul-recip",  lhs: "(div y 3)",                  rhs: "(mul y (recip 3))",           var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "sub-to-add-neg",    lhs: "(sub y 2)",                  rhs: "(add y (neg 2))",             var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "mul-const-right",   lhs: "(mul 2 y)",                  rhs: "(mul y 2)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "add-const-right",   lhs: "(add 2 y)",                  rhs: "(add y 2)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "mul-assoc-const",   lhs: "(mul (mul y 2) 3)",          rhs: "(mul y 6)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "add-assoc-const",   lhs: "(add (add y 2) 3)",          rhs: "(add y 5)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "mul-one",           lhs: "(mul y 1)",                  rhs: "y",                           var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "add-zero",          lhs: "(add y 0)",                  rhs: "y",                           var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "recip-of-mul",      lhs: "(recip (mul y x))",          rhs: "(mul (recip y) (recip x))",   var: "y", range: (0.5, 5.0), tol: EXACT },
    Case { rule: "recip-recip",       lhs: "(recip (recip y))",          rhs: "y",                           var: "y", range: (0.5, 5.0), tol: EXACT },
    Case { rule: "neg-neg",           lhs: "(neg (neg y))",              rhs: "y",                           var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "neg-of-mul-const",  lhs: "(neg (mul y 3))",            rhs: "(mul y -3)",                  var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "neg-of-add-const",  lhs: "(neg (add y 3))",            rhs: "(add (neg y) -3)",            var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "gt-const-left",     lhs: "(gt 2 y)",                   rhs: "(lt y 2)",                    var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "lt-const-left",     lhs: "(lt 2 y)",                   rhs: "(gt y 2)",                    var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "softplus-log1p-exp", lhs: "(log1p (exp y))",           rhs: "(softplus y)",                var: "y", range: (-30.0, 30.0), tol: 1e-12 },
    Case { rule: "log-of-add-one",    lhs: "(log (add y 1))",            rhs: "(log1p y)",                   var: "y", range: (0.0, 5.0), tol: 1e-12 },
    // torch's F.softplus returns x above its threshold: off by log1p(e^-x) < 2.1e-9 at x > 20.
    Case { rule: "torch-softplus",    lhs: "(where (gt s 20) s (softplus s))", rhs: "(softplus s)",          var: "s", range: (-40.0, 60.0), tol: 3e-9 },
    // torch's softplus(x, beta = 250): x where 250 x > 20, off by log1p(e^-20) / 250 < 1e-11 there.
    Case { rule: "torch-softplus-beta", lhs: "(where (gt (mul y 250) 20) y (mul (softplus (mul y 250)) 0.004))", rhs: "(mul (softplus (mul y 250)) 0.004)", var: "y", range: (-0.5, 0.5), tol: 3e-9 },
    Case { rule: "srl-arg",           lhs: "(mul (recip (softplus (mul y 250))) 375)", rhs: "(srl-arg y 250 375)", var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-arg-unit",      lhs: "(recip (softplus (mul y 250)))", rhs: "(srl-arg y 250 1)",       var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-log",           lhs: "(log1p (srl-arg y 250 375))", rhs: "(srl-log y 250 375)",       var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-den-scale",     lhs: "(mul (srl-log y 250 375) 0.5)", rhs: "(srl-den y 250 375 0.5 0)", var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-den-unit",      lhs: "(srl-log y 250 375)",        rhs: "(srl-den y 250 375 1 0)",     var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-den-refractory", lhs: "(add (srl-den y 250 375 0.5 0) 0.25)", rhs: "(srl-den y 250 375 0.5 0.25)", var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-rate",          lhs: "(recip (srl-den y 250 375 0.5 0.25))", rhs: "(srl-rate y 250 375 0.5 0.25 1)", var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-rate-amplitude", lhs: "(mul (srl-rate y 250 375 0.5 0.25 1) 2)", rhs: "(srl-rate y 250 375 0.5 0.25 2)", var: "y", range: (-0.1, 3.0), tol: EXACT },
    Case { rule: "srl-tail",          lhs: "(add (mul y -250) 5.9)",     rhs: "(srl-tail y 250 5.9)",        var: "y", range: (-3.0, 3.0), tol: EXACT },
    Case { rule: "srl-tail-den-scale", lhs: "(mul (srl-tail y 250 5.9) 0.5)", rhs: "(srl-tden y 250 5.9 0.5 0)", var: "y", range: (-3.0, -0.1), tol: EXACT },
    Case { rule: "srl-tail-den-unit", lhs: "(srl-tail y 250 5.9)",       rhs: "(srl-tden y 250 5.9 1 0)",    var: "y", range: (-3.0, -0.1), tol: EXACT },
    Case { rule: "srl-tail-den-refractory", lhs: "(add (srl-tden y 250 5.9 0.5 0) 0.25)", rhs: "(srl-tden y 250 5.9 0.5 0.25)", var: "y", range: (-3.0, -0.1), tol: EXACT },
    Case { rule: "srl-tail-rate",     lhs: "(recip (srl-tden y 250 5.9 0.5 0.25))", rhs: "(srl-trate y 250 5.9 0.5 0.25 1)", var: "y", range: (-3.0, -0.1), tol: EXACT },
    Case { rule: "srl-tail-rate-amplitude", lhs: "(mul (srl-trate y 250 5.9 0.5 0.25 1) 2)", rhs: "(srl-trate y 250 5.9 0.5 0.25 2)", var: "y", range: (-3.0, -0.1), tol: EXACT },
    // The safe form's branches agree to ~e^{-20}: the tail replaces ln(1 + 1/z) by ln(1/z).
    // 5.926926025970411 = ln(375), the tail constant ln(V_th/γ) for V_th = 1.5, γ = 0.004.
    Case { rule: "srl-guard",         lhs: "(softplus (where (gt s -20) s 0))", rhs: "(srl-gsp s -20)",        var: "s", range: (-40.0, 40.0), tol: EXACT },
    Case { rule: "srl-guard-arg",     lhs: "(mul (recip (srl-gsp (mul y 250) -20)) 375)", rhs: "(srl-garg y 250 375 -20)", var: "y", range: (-1.0, 3.0), tol: EXACT },
    Case { rule: "srl-guard-arg-unit", lhs: "(recip (srl-gsp (mul y 250) -20))", rhs: "(srl-garg y 250 1 -20)", var: "y", range: (-1.0, 3.0), tol: EXACT },
    Case { rule: "srl-guard-log",     lhs: "(log1p (srl-garg y 250 375 -20))", rhs: "(srl-glog y 250 375 -20)", var: "y", range: (-1.0, 3.0), tol: EXACT },
    // nengo-dl's guard: above the switch the guarded log is the plain one; below, the tail.
    Case { rule: "srl-branch-guarded-log", lhs: "(where (gt (mul y 250) -20) (srl-glog y 250 375 -20) (srl-tail y 250 5.926926025970411))", rhs: "(srl-log y 250 375)", var: "y", range: (-1.0, 1.0), tol: 1e-8 },
    Case { rule: "srl-branch-log",    lhs: "(where (gt (mul y 250) -20) (srl-log y 250 375) (srl-tail y 250 5.926926025970411))", rhs: "(srl-log y 250 375)", var: "y", range: (-1.0, 1.0), tol: 1e-8 },
    Case { rule: "srl-branch-den",    lhs: "(where (gt (mul y 250) -20) (srl-den y 250 375 0.5 0.25) (srl-tden y 250 5.926926025970411 0.5 0.25))", rhs: "(srl-den y 250 375 0.5 0.25)", var: "y", range: (-1.0, 1.0), tol: 1e-8 },
    Case { rule: "srl-branch-rate",   lhs: "(where (gt (mul y 250) -20) (srl-rate y 250 375 0.5 0.25 2) (srl-trate y 250 5.926926025970411 0.5 0.25 2))", rhs: "(srl-rate y 250 375 0.5 0.25 2)", var: "y", range: (-1.0, 1.0), tol: 1e-8 },
    Case { rule: "srl-lower",         lhs: "(srl-rate y 250 375 0.5 0.25 2)", rhs: "(soft-rellif (add y 1.5) 0.004 1.5 0.5 0.25 2)", var: "y", range: (-1.0, 3.0), tol: 1e-12 },
    Case { rule: "relu-where-gt",     lhs: "(where (gt y 0) y 0)",        rhs: "(relu y)",                    var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "relu-where-lt",     lhs: "(where (lt y 0) 0 y)",        rhs: "(relu y)",                    var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "relu-mask",         lhs: "(mul y (where (gt y 0) 1 0))", rhs: "(relu y)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
    Case { rule: "relu-mask-left",    lhs: "(mul (where (gt y 0) 1 0) y)", rhs: "(relu y)",                   var: "y", range: (-5.0, 5.0), tol: EXACT },
];

fn single_rule(name: &str) -> Vec<Rule> {
    rules().into_iter().filter(|r| r.name.as_str() == name).collect()
}

#[test]
fn every_rule_has_an_equivalence_case() {
    let names: Vec<String> = table().iter().map(|r| r.name.to_string()).collect();
    let mut seen = std::collections::BTreeSet::new();
    for n in &names {
        assert!(seen.insert(n), "rule `{n}` is defined twice");
        assert!(n.chars().all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-'), "`{n}` is not kebab-case");
        assert!(CASES.iter().any(|c| c.rule == n), "rule `{n}` has no equivalence case");
    }
    for c in CASES {
        assert!(names.iter().any(|n| n == c.rule), "case for unknown rule `{}`", c.rule);
    }
}

#[test]
fn each_rule_fires_on_its_example() {
    for c in CASES {
        let lhs: RecExpr<Act> = c.lhs.parse().unwrap_or_else(|e| panic!("{}: {e}", c.rule));
        let rhs: RecExpr<Act> = c.rhs.parse().unwrap_or_else(|e| panic!("{}: {e}", c.rule));
        let runner =
            Runner::<Act, _, ()>::new(Default::default()).with_iter_limit(3).with_expr(&lhs).run(&single_rule(c.rule));
        let eg: &ActGraph = &runner.egraph;
        let root = eg.find(runner.roots[0]);
        assert_eq!(
            eg.lookup_expr(&rhs).map(|id| eg.find(id)),
            Some(root),
            "rule `{}` did not turn {} into {}",
            c.rule,
            c.lhs,
            c.rhs
        );
    }
}

#[test]
fn each_rule_preserves_values() {
    for c in CASES {
        let lhs: RecExpr<Act> = c.lhs.parse().unwrap();
        let rhs: RecExpr<Act> = c.rhs.parse().unwrap();
        for k in 0..=64 {
            let t = f64::from(k) / 64.0;
            let v = c.range.0 + t * (c.range.1 - c.range.0);
            let vars = [(c.var, v), ("x", 1.0 + 3.0 * t)];
            let (a, b) = (eval(&lhs, &vars), eval(&rhs, &vars));
            let err = (a - b).abs() / a.abs().max(b.abs()).max(1e-300);
            assert!(
                err <= c.tol || (a - b).abs() <= c.tol,
                "rule `{}` at {}={v}: {a} vs {b} (relative error {err:e})",
                c.rule,
                c.var
            );
        }
    }
}

// End to end: the exporters' forms reach `soft-rellif` with the right parameters.
test_fn! {
    recognizes_plain_form_with_sub, table(),
    runner = Runner::default(),
    "(recip (mul (log (add (div 1.5 (mul 0.004 (softplus (div (sub i 1.5) 0.004)))) 1)) 0.5))"
    => "(soft-rellif i 0.004 1.5 0.5 0 1)"
}

test_fn! {
    recognizes_torch_softplus_and_mul_reciprocal, table(),
    runner = Runner::default(),
    "(mul (recip (add (mul (log (add (recip (mul 0.004 (where (gt (div y 0.004) 20) (div y 0.004) (softplus (div y 0.004))))) 1)) 2) 0.25)) 3)"
    => "(soft-rellif (add y 1) 0.004 1 2 0.25 3)"
}

test_fn! {
    recognizes_two_branch_form, table(),
    runner = Runner::default(),
    "(where (gt (div y 0.004) -20) (recip (log (add (recip (mul 0.004 (softplus (div y 0.004)))) 1))) (recip (add 5.521460917862246 (neg (div y 0.004)))))"
    => "(soft-rellif (add y 1) 0.004 1 1 0 1)"
}

test_fn! {
    recognizes_where_relu, table(),
    runner = Runner::default(),
    "(where (lt x 0) 0 x)" => "(relu x)"
}

// nengo-dl's SoftLIFRate as torch exports it: the guard on the scaled input (inside torch's
// thresholded softplus), the log of one plus the reciprocal, the asymptote -js - ln σ, and
// τ_rc = amplitude = σ = 0.02 sharing one constant.
test_fn! {
    recognizes_nengo_dl_guarded_form, table(),
    runner = Runner::default(),
    "(mul (recip (add (mul (where (gt (div (sub j 1) 0.02) -20) (log (add (recip (mul (where (gt (where (gt (div (sub j 1) 0.02) -20) (div (sub j 1) 0.02) 0) 20) (where (gt (div (sub j 1) 0.02) -20) (div (sub j 1) 0.02) 0) (softplus (where (gt (div (sub j 1) 0.02) -20) (div (sub j 1) 0.02) 0))) 0.02)) 1)) (sub (neg (div (sub j 1) 0.02)) (log 0.02))) 0.02) 0.002)) 0.02)"
    => "(soft-rellif j 0.02 1 0.02 0.002 0.02)"
}

// torch.nn.Softplus(beta = 250, threshold = 20) as Θ(y) = γ · softplus(y/γ), exported as
// `Where(y·β > 20, y, Softplus(y·β) / β)`.
test_fn! {
    recognizes_softplus_beta_threshold, table(),
    runner = Runner::default(),
    "(recip (log (add (recip (where (gt (mul y 250) 20) y (div (softplus (mul y 250)) 250))) 1)))"
    => "(soft-rellif (add y 1) 0.004 1 1 0 1)"
}

// ReLU as torch exports `x * (x > 0)` (the cast becomes `where(c, 1, 0)`) and `clamp(min=0)`
// (imported as `where(x < 0, 0, x)`), and `Max(0, x)` (imported as `where(0 < x, x, 0)`).
test_fn! {
    recognizes_mask_relu, table(),
    runner = Runner::default(),
    "(mul x (where (gt x 0) 1 0))" => "(relu x)"
}

test_fn! {
    recognizes_max_with_zero_first, table(),
    runner = Runner::default(),
    "(where (lt 0 x) x 0)" => "(relu x)"
}
