//! PopSAN's deterministic population encoder (Tang et al. 2020; METHOD.md §6.1), the one
//! definition that the trainer's float model and the chip simulator's host both run, so that
//! the spikes a PopSAN actor sees on the chip are the spikes its float model saw.
//!
//! Each observation value `x` drives a population of neurons with Gaussian receptive fields,
//! `a = exp(−½ ((x − μ) / σ)²)`, and each neuron is a regular-spiking integrate-and-fire
//! encoder: `v += a; spike when v > v_th; v −= v_th · spike`, `v` starting at 0 every
//! inference (`PseudoEncoderSpikeRegular` in the authors' `popsan.py`). Since `a ≤ 1` and
//! `v_th` is just below 1, a neuron spikes at most once per step.
//!
//! The arithmetic is `f64`, in this order, everywhere it runs.

/// The receptive-field drive of one encoder neuron: `exp(−½ ((x − μ) / σ)²)`.
pub fn drive(x: f64, mu: f64, sigma: f64) -> f64 {
    let z = (x - mu) / sigma;
    (-0.5 * z * z).exp()
}

/// One step of one encoder neuron: adds `a` to `v` and returns whether it spikes (`v > v_th`),
/// subtracting `v_th` when it does.
pub fn step(v: &mut f64, a: f64, vth: f64) -> bool {
    *v += a;
    let spike = *v > vth;
    if spike {
        *v -= vth;
    }
    spike
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_centered_value_spikes_every_step_and_a_far_one_never() {
        let (mut near, mut far) = (0.0, 0.0);
        let a_near = drive(0.5, 0.5, 0.387);
        let a_far = drive(3.0, -3.0, 0.387);
        assert_eq!(a_near, 1.0);
        assert!(a_far < 1e-50);
        let spikes: Vec<bool> = (0..5).map(|_| step(&mut near, a_near, 0.999)).collect();
        assert_eq!(spikes, [true; 5]);
        assert!((0..5).all(|_| !step(&mut far, a_far, 0.999)));
    }

    #[test]
    fn half_drive_spikes_every_other_step() {
        // 0.5, 1.0 > 0.999 (spike, v = 0.001), 0.501, 1.001 (spike), ...
        let mut v = 0.0;
        let spikes: Vec<bool> = (0..6).map(|_| step(&mut v, 0.5, 0.999)).collect();
        assert_eq!(spikes, [false, true, false, true, false, true]);
    }
}
