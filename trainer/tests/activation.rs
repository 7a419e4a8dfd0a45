//! Soft-ReLLIF against finite differences over the whole input range (far below threshold
//! included), its tensor form's value and gradient against the scalar form, and finiteness in
//! float32 from −1e4 to 1e4 (METHOD.md §2.3–2.5).

use burn::tensor::{Tensor, TensorData};
use s2act_trainer::activation::{Activation, SoftRellif};

/// −1e4 … 1e4, dense around the threshold and the branch switch at y = −0.06.
fn grid() -> Vec<f64> {
    let mut v = Vec::new();
    for k in -400..=400 {
        let t = f64::from(k) / 100.0; // −4 … 4 in log-ish steps below
        v.push(t.signum() * (10f64.powf(t.abs()) - 1.0));
    }
    for k in -200..=200 {
        v.push(f64::from(k) * 1e-3); // −0.2 … 0.2 finely
    }
    v.extend([-1e4, -5e3, -0.06, -0.0600001, -0.0599999, 1e4]);
    v
}

#[test]
fn derivative_matches_central_differences_everywhere() {
    for p in [SoftRellif::PAPER, SoftRellif { v_th: 2.5, gamma: 0.01, tau_m: 0.7, tau_ref: 0.05, amplitude: 1.0 }] {
        for y in grid() {
            let (_, dr) = p.rate_and_slope_at_offset(y);
            // A step relative to the scale on which the curve changes: γ near the kink, |y|
            // far from it.
            let h = 1e-4 * p.gamma.max(1e-3 * y.abs());
            let fd = (p.rate_at_offset(y + h) - p.rate_at_offset(y - h)) / (2.0 * h);
            let err = (dr - fd).abs();
            assert!(err <= 1e-5 * dr.abs() + 1e-12, "{p:?} y = {y}: analytic {dr}, finite difference {fd}");
            assert!(dr > 0.0, "{p:?} y = {y}: slope {dr} is not positive");
        }
    }
}

#[test]
fn tensor_form_gives_the_scalar_values_and_the_analytic_gradient() {
    let device = burn::tensor::Device::flex().autodiff();
    let ys: Vec<f32> = grid().iter().map(|&y| y as f32).collect();
    let n = ys.len();
    let p = SoftRellif::PAPER;
    let x = Tensor::<2>::from_data(TensorData::new(ys.clone(), [1, n]), &device).require_grad();
    let r = Activation::SoftRellif(p).forward(x.clone());
    let values = r.clone().into_data().try_into_vec::<f32>().unwrap();
    let grads = r.sum().backward();
    let g = x.grad(&grads).expect("x has a gradient").into_data().try_into_vec::<f32>().unwrap();
    for i in 0..n {
        let (want_r, want_dr) = p.rate_and_slope_at_offset(f64::from(ys[i]));
        assert_eq!(values[i], want_r as f32, "r at {}", ys[i]);
        assert_eq!(g[i], want_dr as f32, "dr at {}", ys[i]);
    }
}

#[test]
fn float32_values_and_gradients_are_finite_from_minus_1e4_to_1e4() {
    let device = burn::tensor::Device::flex().autodiff();
    let ys: Vec<f32> = (0..=200_000).map(|k| -1e4 + k as f32 * 0.1).collect();
    let n = ys.len();
    let x = Tensor::<2>::from_data(TensorData::new(ys.clone(), [1, n]), &device).require_grad();
    let r = Activation::SoftRellif(SoftRellif::PAPER).forward(x.clone());
    let values = r.clone().into_data().try_into_vec::<f32>().unwrap();
    let grads = r.sum().backward();
    let g = x.grad(&grads).unwrap().into_data().try_into_vec::<f32>().unwrap();
    for i in 0..n {
        assert!(values[i].is_finite() && values[i] >= 0.0, "r({}) = {}", ys[i], values[i]);
        assert!(g[i].is_finite() && g[i] >= 0.0, "dr({}) = {}", ys[i], g[i]);
    }
    // Far below threshold the gradient is small but not lost (≈ γ/y², METHOD.md §2.2).
    assert!(g[0] > 0.0, "the gradient at −1e4 underflowed to {}", g[0]);
}
