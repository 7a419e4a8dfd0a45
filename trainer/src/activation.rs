//! Hidden-layer activations: soft-ReLLIF (METHOD.md §2) in the numerically safe two-branch
//! form of §2.3 with its analytic derivative, and ReLU and tanh for the baselines.
//!
//! Soft-ReLLIF takes the layer's affine output `z` with the threshold at `z = 0`
//! (`act(z) = ρ'(z + V_th)`, METHOD.md §2.2), so `y = z` below. On tensors it is one operation
//! that carries its own gradient: the rate `r(z)` and slope `r'(z)` are computed together in one
//! pass over the values, and the result is `r + (z − detach(z)) · detach(r')`, whose value is
//! exactly `r` and whose gradient with respect to `z` is exactly `r'` (CRATES.md's detach
//! route to a custom backward).

use burn::tensor::{Tensor, TensorData, activation};

/// The parameters of a soft-ReLLIF unit (paper Eq. 2): the one definition in `s2act-ir`,
/// used here at `y = z` ([`SoftRellif::rate_and_slope_at_offset`]).
pub use s2act_ir::SoftRellif;

/// The nonlinearity of the hidden layers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Activation {
    /// Soft-ReLLIF with the given parameters (the S2Act default).
    SoftRellif(SoftRellif),
    /// `max(z, 0)`.
    Relu,
    /// `tanh(z)`.
    Tanh,
}

impl Activation {
    /// The activation of one value, computed in `f64` and rounded once (the same numbers the
    /// tensor version produces).
    pub fn eval(&self, z: f32) -> f32 {
        match self {
            Activation::SoftRellif(p) => p.rate_at_offset(f64::from(z)) as f32,
            Activation::Relu => z.max(0.0),
            Activation::Tanh => (f64::from(z).tanh()) as f32,
        }
    }

    /// Applies the activation element-wise to a `[batch, units]` tensor. With an autodiff
    /// tensor the result carries the gradient (for soft-ReLLIF the analytic one).
    pub fn forward(&self, z: Tensor<2>) -> Tensor<2> {
        match self {
            Activation::SoftRellif(p) => soft_rellif(p, z),
            Activation::Relu => activation::relu(z),
            Activation::Tanh => activation::tanh(z),
        }
    }
}

/// Soft-ReLLIF as one operation with its analytic gradient (see the module documentation).
fn soft_rellif(p: &SoftRellif, z: Tensor<2>) -> Tensor<2> {
    let device = z.device();
    let dims = z.dims();
    let values = z.clone().inner().into_data();
    let values = values.as_slice::<f32>().expect("hidden activations are f32");
    let with_grad = z.is_autodiff();
    let mut rate = Vec::with_capacity(values.len());
    let mut slope = Vec::with_capacity(if with_grad { values.len() } else { 0 });
    for &v in values {
        let (r, dr) = p.rate_and_slope_at_offset(f64::from(v));
        rate.push(r as f32);
        if with_grad {
            slope.push(dr as f32);
        }
    }
    let rate = Tensor::<2>::from_data(TensorData::new(rate, dims), &device);
    if !with_grad {
        return rate;
    }
    let slope = Tensor::<2>::from_data(TensorData::new(slope, dims), &device);
    // `z − detach(z)` is exactly zero, so the value is exactly `rate`; its gradient is 1, so
    // the gradient reaching `z` is `slope` times the incoming one.
    rate + (z.clone() - z.detach()) * slope
}

#[cfg(test)]
mod tests {
    use super::*;

    /// METHOD.md §2.4 (float64 oracle).
    const REFERENCE: [(f64, f64, f64); 11] = [
        (-2.0, 0.00148704234, 0.000737098305),
        (-1.0, 0.00294861325, 0.0028981067),
        (-0.5, 0.00579791451, 0.0112052709),
        (-0.1, 0.0255476938, 0.217561553),
        (-0.01, 0.109168412, 3.90335242),
        (0.0, 0.161871672, 6.28728056),
        (0.01, 0.217166405, 4.46120877),
        (0.1, 0.417032391, 1.58105469),
        // r(1) = 1/ln 2 = log2(e), as the table's 1.44269504.
        (1.0, std::f64::consts::LOG2_E, 1.04068449),
        (10.0, 10.4920587, 1.00075723),
        (100.0, 100.499171, 1.00000825),
    ];

    fn close(a: f64, b: f64, rel: f64) -> bool {
        (a - b).abs() <= rel * b.abs().max(1e-300)
    }

    #[test]
    fn soft_rellif_matches_the_reference_table() {
        for (y, r, dr) in REFERENCE {
            let (got_r, got_dr) = SoftRellif::PAPER.rate_and_slope_at_offset(y);
            // The table has 9 significant digits.
            assert!(close(got_r, r, 2e-8), "r({y}) = {got_r}, expected {r}");
            assert!(close(got_dr, dr, 2e-8), "dr({y}) = {got_dr}, expected {dr}");
        }
    }

    #[test]
    fn soft_rellif_branches_agree_at_the_switch() {
        let p = SoftRellif::PAPER;
        let y = SoftRellif::TAIL_SWITCH * p.gamma;
        let (r_hi, dr_hi) = p.rate_and_slope_at_offset(y + 1e-12);
        let (r_lo, dr_lo) = p.rate_and_slope_at_offset(y - 1e-12);
        // METHOD.md §2.3: the branches agree to about 4e-11 in r and 1e-9 in dr.
        assert!((r_hi - r_lo).abs() < 1e-10, "{r_hi} vs {r_lo}");
        assert!((dr_hi - dr_lo).abs() < 1e-8, "{dr_hi} vs {dr_lo}");
    }

    #[test]
    fn validate_names_the_bad_parameter() {
        let bad = SoftRellif { gamma: 0.0, ..SoftRellif::PAPER };
        assert_eq!(bad.validate().unwrap_err(), "soft-ReLLIF parameter gamma = 0 must be positive");
        let bad = SoftRellif { tau_ref: -1.0, ..SoftRellif::PAPER };
        assert!(bad.validate().unwrap_err().contains("tau_ref"));
        assert!(SoftRellif::PAPER.validate().is_ok());
    }
}
