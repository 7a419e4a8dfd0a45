//! Tests of the numeric fit: ReLU and soft-ReLLIF members it must accept (with the parameters
//! it must find), and near misses and non-rates it must refuse with a message saying why.

use super::*;

fn expr(s: &str) -> RecExpr<Act> {
    s.parse().unwrap_or_else(|e| panic!("{s}: {e}"))
}

fn close(a: f64, b: f64, rel: f64) -> bool {
    (a - b).abs() <= rel * b.abs().max(1e-300)
}

#[test]
fn fit_accepts_a_scaled_shifted_relu() {
    let f = fit(|x| 2.0 * (x - 0.25).max(0.0), -1.0, 1.0).expect("a relu");
    let Family::Relu { scale, offset } = f.family else { panic!("{:?}", f.family) };
    assert!(close(scale, 2.0, 1e-12) && close(offset, 0.25, 1e-12), "{:?}", f.family);
    assert!(f.max_error <= 1e-12, "{}", f.max_error);
}

/// Soft-ReLLIF with a hand-written stable softplus, `max(s, 0) + log1p(exp(−|s|))` with
/// `where`s, which no rule reads: only the fit recognizes it.
const STABLE_SOFTPLUS_FORM: &str = "(recip (log1p (recip (mul 0.003 (add (where (gt (div (sub x 1) 0.003) 0) (div (sub x 1) 0.003) 0) (log1p (exp (neg (where (gt (div (sub x 1) 0.003) 0) (div (sub x 1) 0.003) (neg (div (sub x 1) 0.003))))))))))))";

#[test]
fn fit_accepts_soft_rellif_that_no_rule_reads() {
    let e = expr(STABLE_SOFTPLUS_FORM);
    // In f64 the plain formula is exact down to s = −700, y = −2.1.
    let f = fit(|x| eval(&e, x), -1.0, 3.0).expect("soft-rellif");
    let Family::SoftRellif { params: p, shift } = f.family else { panic!("{:?}", f.family) };
    assert!(f.max_error <= 1e-9, "{:?}: {}", f.family, f.max_error);
    assert!(close(p.gamma, 0.003, 1e-4) && close(p.v_th, 1.0, 1e-4), "{p:?}");
    assert!(close(p.amplitude, 1.0, 1e-4) && p.tau_ref <= 1e-6 && shift.abs() <= 1e-4, "{p:?} {shift}");
}

#[test]
fn fit_finds_refractory_amplitude_and_a_threshold_inside_the_range() {
    let truth = SoftRellif { v_th: 1.5, gamma: 0.02, tau_m: 0.02, tau_ref: 0.002, amplitude: 0.02 };
    // The threshold at x = 0.3: I = x + 1.2.
    let f = fit(|x| truth.rate_at_current(x + 1.2), -2.0, 3.0).expect("soft-rellif");
    assert!(f.max_error <= TOLERANCE, "{:?}: {}", f.family, f.max_error);
    let Family::SoftRellif { params: p, shift } = f.family else { panic!("{:?}", f.family) };
    // τ_m = 1 in the fit: amplitude/τ_m and τ_ref/τ_m are what it can see.
    assert!(close(p.amplitude, 1.0, 1e-4) && close(p.tau_ref, 0.1, 1e-4), "{p:?}");
    assert!(close(p.v_th - shift, 0.3, 1e-4), "threshold at {}", p.v_th - shift);
}

#[test]
fn fit_accepts_a_range_that_never_reaches_the_threshold() {
    // Every input fires: γ has no visible effect, any small one fits.
    let e = expr(STABLE_SOFTPLUS_FORM);
    let f = fit(|x| eval(&e, x + 1.0), 0.1582, 0.8412).expect("soft-rellif");
    assert!(f.max_error <= TOLERANCE, "{:?}: {}", f.family, f.max_error);
}

#[test]
fn fit_refuses_a_two_branch_form_whose_tail_is_off_by_a_little() {
    // The safe form with its asymptote constant 0.5 above ln(V_th/γ): within 1e-3 of the
    // family, which the rules refuse (the branches disagree) and the fit must refuse too.
    let e = expr(
        "(where (gt (div (sub x 1) 0.003) -20) (recip (log1p (recip (mul 0.003 (softplus (div (sub x 1) 0.003)))))) (recip (sub 6.309142497854 (div (sub x 1) 0.003))))",
    );
    let err = fit(|x| eval(&e, x), -1.0, 2.0).expect_err("not in the family");
    let FitError::TooFar { error, .. } = &err else { panic!("{err}") };
    assert!(*error > TOLERANCE && *error < 1e-2, "{err}");
    let text = err.to_string();
    assert!(text.starts_with("the closest curve found, soft_rellif (gamma "), "{text}");
    assert!(text.contains("at most 1e-5 accepted"), "{text}");
}

#[test]
fn fit_refuses_tanh_and_infinities_saying_why() {
    let err = fit(f64::tanh, -1.0, 1.0).expect_err("tanh");
    assert_eq!(
        err.to_string(),
        "it is not a rate curve: its value is -0.7615941559557649 at -1, and soft-ReLLIF is positive"
    );
    let err = fit(|x| 1.0 / x, -1.0, 1.0).expect_err("a pole");
    assert!(matches!(err, FitError::NotFinite { .. }), "{err}");
}

#[test]
fn family_expressions_evaluate_to_the_family() {
    let s = Family::SoftRellif { params: SoftRellif::PAPER, shift: 0.5 };
    let r = Family::Relu { scale: 3.0, offset: -0.5 };
    for fam in [s, r] {
        let e = fam.to_expr(Symbol::from("x"));
        for x in [-1.0, -0.2, 0.0, 0.4, 2.0] {
            assert!(close(eval(&e, x), fam.eval(x), 1e-15), "{fam:?} at {x}");
        }
    }
}
