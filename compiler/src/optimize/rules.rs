//! The rewrite rules of activation recognition: one table, each rule named and tested.
//!
//! Three groups. *Canonicalization* brings the forms exporters write (division, subtraction,
//! constants on either side, `log(1 + u)`, `log(1 + exp(s))`, torch's thresholded softplus with
//! and without `beta`) to one shape. The *soft-ReLLIF* rules then name, stage by stage, the
//! sub-expressions of `a / (τ_ref + τ_m · ln(1 + V_th / (γ · softplus((I − V_th)/γ))))` and of
//! its far-below-threshold branch, and merge the two branches of the safe form (with the branch
//! on the log term, the denominator or the rate, and nengo-dl's guard that zeroes the softplus
//! argument below the switch); the last rule computes the parameters. *ReLU* rules recognize
//! rectifiers written with `where` (which is also how the importer writes `Clip` and `Max`) or
//! as a product with the mask `x > 0`.
//!
//! Following Cranelift's `opts/README.md`: rules are targeted (constants move right, no
//! general commutativity or associativity), and a rule's right-hand side is never costlier
//! than its left once extraction's cost model is applied.

use egg::{Applier, Id, PatternAst, Rewrite, Subst, Symbol, Var, rewrite};

use super::lang::{Act, ActGraph, ConstFold, Scalar, constant};

/// A rule of the table.
pub type Rule = Rewrite<Act, ConstFold>;

fn var(name: &str) -> Var {
    name.parse().expect("pattern variable")
}

fn is_const(v: &'static str) -> impl Fn(&mut ActGraph, Id, &Subst) -> bool {
    let v = var(v);
    move |g, _, s| constant(g, s[v]).is_some()
}

fn not_const(v: &'static str) -> impl Fn(&mut ActGraph, Id, &Subst) -> bool {
    let v = var(v);
    move |g, _, s| constant(g, s[v]).is_none()
}

fn const_in(v: &'static str, lo: f64, hi: f64) -> impl Fn(&mut ActGraph, Id, &Subst) -> bool {
    let v = var(v);
    move |g, _, s| constant(g, s[v]).is_some_and(|c| (lo..=hi).contains(&c))
}

/// `?a` and `?b` are constants whose product is 1 to float32 rounding: torch writes
/// `softplus(x, beta)` as `Softplus(x · β) / β` with one `β` initializer, which becomes a product
/// with the folded reciprocal.
fn reciprocals(a: &'static str, b: &'static str) -> impl Fn(&mut ActGraph, Id, &Subst) -> bool {
    let (a, b) = (var(a), var(b));
    move |g, _, s| match (constant(g, s[a]), constant(g, s[b])) {
        (Some(a), Some(b)) => a > 0.0 && (a * b - 1.0).abs() <= 1e-6,
        _ => false,
    }
}

/// The two branches of the safe form agree only if the tail's constant is `ln(V_th / γ)`,
/// i.e. `ln k` (k = V_th / γ), and the switch sits far below threshold.
fn branches_agree(g: &mut ActGraph, _: Id, s: &Subst) -> bool {
    let (k, c0) = (constant(g, s[var("?k")]), constant(g, s[var("?c0")]));
    match (k, c0) {
        (Some(k), Some(c0)) if k > 0.0 => (c0 - k.ln()).abs() <= 1e-4 * k.ln().abs().max(1.0),
        _ => false,
    }
}

/// Turns `(srl-rate y ig k tm tr a)` into `(soft-rellif (add y v_th) γ v_th tm tr a)` with
/// `γ = 1/ig` and `V_th = k/ig`; the IR's soft-ReLLIF reads the current `I = y + V_th`.
#[derive(Debug)]
struct LowerSoftRellif;

/// Values computed from `f32` initializers in `f64` (such as `γ = 1 / (1/γ)`) are snapped
/// back to the `f32` they came from when they are within a few `f64` ulps of it, so the
/// parameters extracted from an `f32` model are exactly its initializers.
pub fn snap_to_f32(v: f64) -> f64 {
    let near = f64::from(v as f32);
    if (near - v).abs() <= 8.0 * f64::EPSILON * v.abs() { near } else { v }
}

impl Applier<Act, ConstFold> for LowerSoftRellif {
    fn apply_one(&self, g: &mut ActGraph, id: Id, s: &Subst, _: Option<&PatternAst<Act>>, _: Symbol) -> Vec<Id> {
        let get = |g: &ActGraph, v: &str| constant(g, s[var(v)]);
        let (Some(ig), Some(k), Some(tm), Some(tr), Some(a)) =
            (get(g, "?ig"), get(g, "?k"), get(g, "?tm"), get(g, "?tr"), get(g, "?a"))
        else {
            return vec![];
        };
        if !(ig > 0.0 && k > 0.0 && tm > 0.0 && tr >= 0.0 && a > 0.0) {
            return vec![];
        }
        let (gamma, v_th) = (1.0 / ig, k / ig);
        let mut num = |x: f64| g.add(Act::Num(Scalar::new(x)));
        let (gi, vi, tmi, tri, ai) = (num(gamma), num(v_th), num(tm), num(tr), num(a));
        let current = g.add(Act::Add([s[var("?y")], vi]));
        let new = g.add(Act::SoftRellif([current, gi, vi, tmi, tri, ai]));
        if g.union(id, new) { vec![new] } else { vec![] }
    }

    fn vars(&self) -> Vec<Var> {
        ["?y", "?ig", "?k", "?tm", "?tr", "?a"].into_iter().map(var).collect()
    }
}

/// The rules of pure algebra: the ones a pass note leaves out when it says which rules
/// recognized an activation (every form needs some of them).
pub const ALGEBRA: &[&str] = &[
    "div-to-mul-recip",
    "sub-to-add-neg",
    "mul-const-right",
    "add-const-right",
    "gt-const-left",
    "lt-const-left",
    "mul-assoc-const",
    "add-assoc-const",
    "mul-one",
    "add-zero",
    "recip-of-mul",
    "recip-recip",
    "neg-neg",
    "neg-of-mul-const",
    "neg-of-add-const",
];

/// The rule table, built once per process (patterns are parsed once).
pub fn table() -> &'static [Rule] {
    static TABLE: std::sync::OnceLock<Vec<Rule>> = std::sync::OnceLock::new();
    TABLE.get_or_init(rules)
}

/// Every rule, in one table. Names are kebab-case and unique (a test checks both).
#[rustfmt::skip]
pub fn rules() -> Vec<Rule> {
    vec![
        // Canonicalization.
        rewrite!("div-to-mul-recip";   "(div ?a ?b)"                  => "(mul ?a (recip ?b))"),
        rewrite!("sub-to-add-neg";     "(sub ?a ?b)"                  => "(add ?a (neg ?b))"),
        rewrite!("mul-const-right";    "(mul ?c ?x)"                  => "(mul ?x ?c)" if is_const("?c") if not_const("?x")),
        rewrite!("add-const-right";    "(add ?c ?x)"                  => "(add ?x ?c)" if is_const("?c") if not_const("?x")),
        rewrite!("mul-assoc-const";    "(mul (mul ?x ?a) ?b)"         => "(mul ?x (mul ?a ?b))" if is_const("?a") if is_const("?b")),
        rewrite!("add-assoc-const";    "(add (add ?x ?a) ?b)"         => "(add ?x (add ?a ?b))" if is_const("?a") if is_const("?b")),
        rewrite!("mul-one";            "(mul ?x 1)"                   => "?x"),
        rewrite!("add-zero";           "(add ?x 0)"                   => "?x"),
        rewrite!("recip-of-mul";       "(recip (mul ?a ?b))"          => "(mul (recip ?a) (recip ?b))"),
        rewrite!("recip-recip";        "(recip (recip ?a))"           => "?a"),
        rewrite!("neg-neg";            "(neg (neg ?a))"               => "?a"),
        rewrite!("neg-of-mul-const";   "(neg (mul ?x ?c))"            => "(mul ?x (neg ?c))" if is_const("?c")),
        rewrite!("neg-of-add-const";   "(neg (add ?x ?c))"            => "(add (neg ?x) (neg ?c))" if is_const("?c")),
        rewrite!("gt-const-left";      "(gt ?c ?x)"                   => "(lt ?x ?c)" if is_const("?c") if not_const("?x")),
        rewrite!("lt-const-left";      "(lt ?c ?x)"                   => "(gt ?x ?c)" if is_const("?c") if not_const("?x")),
        rewrite!("log-of-add-one";     "(log (add ?u 1))"             => "(log1p ?u)"),
        rewrite!("softplus-log1p-exp"; "(log1p (exp ?s))"             => "(softplus ?s)"),
        rewrite!("torch-softplus";     "(where (gt ?s ?t) ?s (softplus ?s))" => "(softplus ?s)" if const_in("?t", 15.0, f64::INFINITY)),
        rewrite!("torch-softplus-beta"; "(where (gt (mul ?x ?b) ?t) ?x (mul (softplus (mul ?x ?b)) ?ib))" => "(mul (softplus (mul ?x ?b)) ?ib)" if const_in("?t", 15.0, f64::INFINITY) if reciprocals("?b", "?ib")),
        // Soft-ReLLIF, stage by stage.
        rewrite!("srl-arg";            "(mul (recip (softplus (mul ?y ?ig))) ?k)" => "(srl-arg ?y ?ig ?k)" if is_const("?ig") if is_const("?k")),
        rewrite!("srl-arg-unit";       "(recip (softplus (mul ?y ?ig)))" => "(srl-arg ?y ?ig 1)" if is_const("?ig")),
        rewrite!("srl-log";            "(log1p (srl-arg ?y ?ig ?k))"  => "(srl-log ?y ?ig ?k)"),
        rewrite!("srl-den-scale";      "(mul (srl-log ?y ?ig ?k) ?tm)" => "(srl-den ?y ?ig ?k ?tm 0)" if is_const("?tm")),
        rewrite!("srl-den-unit";       "(srl-log ?y ?ig ?k)"          => "(srl-den ?y ?ig ?k 1 0)"),
        rewrite!("srl-den-refractory"; "(add (srl-den ?y ?ig ?k ?tm 0) ?tr)" => "(srl-den ?y ?ig ?k ?tm ?tr)" if is_const("?tr")),
        rewrite!("srl-rate";           "(recip (srl-den ?y ?ig ?k ?tm ?tr))" => "(srl-rate ?y ?ig ?k ?tm ?tr 1)"),
        rewrite!("srl-rate-amplitude"; "(mul (srl-rate ?y ?ig ?k ?tm ?tr 1) ?a)" => "(srl-rate ?y ?ig ?k ?tm ?tr ?a)" if is_const("?a")),
        rewrite!("srl-tail";           "(add (mul ?y ?nig) ?c0)"      => "(srl-tail ?y (neg ?nig) ?c0)" if const_in("?nig", f64::NEG_INFINITY, -1e-300) if is_const("?c0")),
        rewrite!("srl-tail-den-scale"; "(mul (srl-tail ?y ?ig ?c0) ?tm)" => "(srl-tden ?y ?ig ?c0 ?tm 0)" if is_const("?tm")),
        rewrite!("srl-tail-den-unit";  "(srl-tail ?y ?ig ?c0)"        => "(srl-tden ?y ?ig ?c0 1 0)"),
        rewrite!("srl-tail-den-refractory"; "(add (srl-tden ?y ?ig ?c0 ?tm 0) ?tr)" => "(srl-tden ?y ?ig ?c0 ?tm ?tr)" if is_const("?tr")),
        rewrite!("srl-tail-rate";      "(recip (srl-tden ?y ?ig ?c0 ?tm ?tr))" => "(srl-trate ?y ?ig ?c0 ?tm ?tr 1)"),
        rewrite!("srl-tail-rate-amplitude"; "(mul (srl-trate ?y ?ig ?c0 ?tm ?tr 1) ?a)" => "(srl-trate ?y ?ig ?c0 ?tm ?tr ?a)" if is_const("?a")),
        rewrite!("srl-guard";          "(softplus (where (gt ?s ?t) ?s 0))" => "(srl-gsp ?s ?t)" if is_const("?t")),
        rewrite!("srl-guard-arg";      "(mul (recip (srl-gsp (mul ?y ?ig) ?t)) ?k)" => "(srl-garg ?y ?ig ?k ?t)" if is_const("?ig") if is_const("?k")),
        rewrite!("srl-guard-arg-unit"; "(recip (srl-gsp (mul ?y ?ig) ?t))" => "(srl-garg ?y ?ig 1 ?t)" if is_const("?ig")),
        rewrite!("srl-guard-log";      "(log1p (srl-garg ?y ?ig ?k ?t))" => "(srl-glog ?y ?ig ?k ?t)"),
        rewrite!("srl-branch-guarded-log"; "(where (gt (mul ?y ?ig) ?t) (srl-glog ?y ?ig ?k ?t) (srl-tail ?y ?ig ?c0))" => "(srl-log ?y ?ig ?k)" if const_in("?t", -40.0, -5.0) if branches_agree),
        rewrite!("srl-branch-log";     "(where (gt (mul ?y ?ig) ?t) (srl-log ?y ?ig ?k) (srl-tail ?y ?ig ?c0))" => "(srl-log ?y ?ig ?k)" if const_in("?t", -40.0, -5.0) if branches_agree),
        rewrite!("srl-branch-den";     "(where (gt (mul ?y ?ig) ?t) (srl-den ?y ?ig ?k ?tm ?tr) (srl-tden ?y ?ig ?c0 ?tm ?tr))" => "(srl-den ?y ?ig ?k ?tm ?tr)" if const_in("?t", -40.0, -5.0) if branches_agree),
        rewrite!("srl-branch-rate";    "(where (gt (mul ?y ?ig) ?t) (srl-rate ?y ?ig ?k ?tm ?tr ?a) (srl-trate ?y ?ig ?c0 ?tm ?tr ?a))" => "(srl-rate ?y ?ig ?k ?tm ?tr ?a)" if const_in("?t", -40.0, -5.0) if branches_agree),
        rewrite!("srl-lower";          "(srl-rate ?y ?ig ?k ?tm ?tr ?a)" => { LowerSoftRellif }),
        // ReLU.
        rewrite!("relu-where-gt";      "(where (gt ?x 0) ?x 0)"       => "(relu ?x)"),
        rewrite!("relu-where-lt";      "(where (lt ?x 0) 0 ?x)"       => "(relu ?x)"),
        rewrite!("relu-mask";          "(mul ?x (where (gt ?x 0) 1 0))" => "(relu ?x)"),
        rewrite!("relu-mask-left";     "(mul (where (gt ?x 0) 1 0) ?x)" => "(relu ?x)"),
    ]
}
