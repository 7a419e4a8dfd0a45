//! Loihi fixed-point encodings: decays from time constants, thresholds, weight mantissas with a
//! shared exponent, bias mantissa and exponent (LOIHI.md §4–§6, with s2act's choices).

/// Largest threshold mantissa (17 bits, LOIHI.md §4.1).
pub const VTH_MANT_MAX: u32 = 131_071;
/// Largest representable bias, `4095 << 7` (LOIHI.md §4.1).
pub const BIAS_MAX: f64 = 524_160.0;
/// Largest weight mantissa magnitude of an 8-bit mixed-sign synapse (LOIHI.md §5).
pub const WGT_MANT_MAX: i32 = 254;
/// The synaptic input accumulator wraps above this (21 bits + sign, LOIHI.md §4.1).
pub const Q_LIMIT: f64 = 2_097_152.0;
/// The current and voltage registers wrap (u) or clip (v) above this (24-bit, LOIHI.md §4.1).
pub const UV_LIMIT: f64 = 8_388_608.0;

/// `decayV` for a membrane time constant of `tau` steps: `round(4096 (1 − e^(−1/τ)))`
/// (METHOD.md §3.1, against 4096 as the chip divides), clamped to 0..=4095.
pub fn decay_v_for(tau_steps: f64) -> u16 {
    if !tau_steps.is_finite() || tau_steps <= 0.0 {
        return 4095;
    }
    (4096.0 * (1.0 - (-1.0 / tau_steps).exp())).round().clamp(0.0, 4095.0) as u16
}

/// `decayU` for a synaptic time constant of `tau` steps; `None` (no filter) gives 4095, where
/// `u = q` (LOIHI.md §4.3: the chip adds 1 to decayU).
pub fn decay_u_for(tau_steps: Option<f64>) -> u16 {
    match tau_steps {
        None => 4095,
        Some(t) if !t.is_finite() || t <= 0.0 => 4095,
        Some(t) => ((4096.0 * (1.0 - (-1.0 / t).exp())).round() - 1.0).clamp(0.0, 4095.0) as u16,
    }
}

/// Voltage retention per step `α = (4096 − decayV) / 4096`.
pub fn alpha(decay_v: u16) -> f64 {
    f64::from(4096 - u32::from(decay_v)) / 4096.0
}

/// Current retention per step `β = (4096 − decayU − 1) / 4096`.
pub fn beta(decay_u: u16) -> f64 {
    f64::from(4096 - u32::from(decay_u) - 1) / 4096.0
}

/// The time constant in steps implied by a retention factor (`∞` for a perfect integrator).
pub fn tau_of(retention: f64) -> f64 {
    if retention >= 1.0 { f64::INFINITY } else { -1.0 / retention.ln() }
}

/// nengo-loihi's `bias_to_manexp` (LOIHI.md §4.4): the chip's bias nearest `b`, saturated at
/// ±524,160. Returns `(mantissa, exponent, saturated)`. Like the simulator's host writes, `b`
/// is first rounded to an integer (ties away from zero), then the smallest exponent whose range
/// holds it is chosen and the mantissa rounded half to even, so a bias the compiler stores and
/// one the host writes at run time are the same integers.
pub fn bias_manexp(b: f64) -> (i32, u8, bool) {
    let saturated = b.abs() > BIAS_MAX;
    // Clamped first, so the integer is always in range and the split never saturates again.
    let write = s2act_ir::fixed::bias_to_manexp(b.clamp(-BIAS_MAX, BIAS_MAX).round() as i64);
    (write.mant, write.exp, saturated)
}

/// The integer value of a bias mantissa and exponent.
pub fn bias_value(mant: i32, exp: u8) -> f64 {
    f64::from(mant) * f64::from(1u32 << exp)
}

/// Rounds half away from zero (LOIHI.md §5: s2act rounds to nearest, ties away from zero).
fn round_away(x: f64) -> f64 {
    x.round()
}

/// Encodes real-valued effective weights (`W_eff`, in the chip's `q` units) into 8-bit
/// mixed-sign mantissas with one exponent for the group: the smallest `wgt_exp` in −1..=7
/// whose range holds the largest weight, mantissas rounded to the nearest multiple of the
/// precision step (2, LOIHI.md §5). Returns `(mantissas, wgt_exp)`; weights beyond
/// `254 · 2^13` saturate (the caller keeps them in range).
pub fn weight_mantissas(w_eff: &[f64]) -> (Vec<i32>, i8) {
    let max = w_eff.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    // −1 is the smallest exponent at which no bit is dropped with 8-bit mixed sign (§5).
    let mut exp = -1i8;
    while exp < 7 && max > f64::from(WGT_MANT_MAX) * 2f64.powi(6 + i32::from(exp)) {
        exp += 1;
    }
    let unit = 2f64.powi(6 + i32::from(exp));
    let step = 2.0;
    let mant = w_eff
        .iter()
        .map(|&w| {
            let m = round_away(w / unit / step) * step;
            m.clamp(-f64::from(WGT_MANT_MAX), f64::from(WGT_MANT_MAX)) as i32
        })
        .collect();
    (mant, exp)
}

/// Largest weight mantissa magnitude of an 8-bit excitatory or inhibitory synapse (LOIHI.md §5).
pub const SPLIT_MANT_MAX: i32 = 255;

/// Mantissas and exponent for 8-bit excitatory/inhibitory synapses (the sign split) with
/// `fine_bits` low bits on a third format (`Synapses::fine_bits`): every integer in
/// `±255 · 2^fine_bits` at the smallest exponent from 0 up that holds the largest weight
/// (below 0 the chip's shift drops bits; the coarse pair's exponent, `exp + fine_bits`, stays
/// within 7), rounded to nearest, ties away from zero.
pub fn split_weight_mantissas(w_eff: &[f64], fine_bits: u8) -> (Vec<i32>, i8) {
    let max = w_eff.iter().fold(0.0f64, |m, w| m.max(w.abs()));
    let mant_max = f64::from(SPLIT_MANT_MAX << fine_bits);
    let mut exp = 0i8;
    while i32::from(exp) + i32::from(fine_bits) < 7 && max > mant_max * 2f64.powi(6 + i32::from(exp)) {
        exp += 1;
    }
    let unit = 2f64.powi(6 + i32::from(exp));
    let mant = w_eff.iter().map(|&w| round_away(w / unit).clamp(-mant_max, mant_max) as i32).collect();
    (mant, exp)
}

/// A sign-split mantissa with `fine_bits` low bits as its coarse and fine parts, `mant =
/// coarse · 2^fine_bits + fine`: the coarse part rounded down, so the fine part is the low
/// bits, `0 ≤ fine < 2^fine_bits`, and one excitatory format carries it; for `|mant| ≤ 255 ·
/// 2^fine_bits` the coarse part fits an 8-bit synapse of either sign.
pub fn split_fine(mant: i32, fine_bits: u8) -> (i32, i32) {
    let coarse = mant >> fine_bits;
    (coarse, mant - (coarse << fine_bits))
}

/// The effective weight `mant · 2^(6 + exp)`.
pub fn weight_value(mant: i32, exp: i8) -> f64 {
    f64::from(mant) * 2f64.powi(6 + i32::from(exp))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn decays_follow_method_examples() {
        // METHOD.md §3.1: τ_s = 20 gives decayV = 200; §3.2: τ_u = 5 gives decayU = 741.
        assert_eq!(decay_v_for(20.0), 200);
        assert_eq!(decay_u_for(Some(5.0)), 741);
        assert_eq!(decay_u_for(None), 4095);
        assert!((tau_of(alpha(200)) - 19.976).abs() < 1e-3);
        assert_eq!(beta(4095), 0.0);
    }

    #[test]
    fn bias_encoding_matches_nengo() {
        assert_eq!(bias_manexp(1000.4), (1000, 0, false));
        assert_eq!(bias_manexp(-4095.0), (-4095, 0, false));
        let (m, e, _) = bias_manexp(10_000.0);
        assert_eq!((m, e), (2500, 2));
        assert_eq!(bias_manexp(1e7), (4095, 7, true));
    }

    #[test]
    fn weight_mantissas_are_even_and_use_the_range() {
        let (m, e) = weight_mantissas(&[16_256.0, -8_000.0, 31.0, 33.0, 0.0]);
        assert_eq!(e, 0);
        assert_eq!(m, vec![254, -126, 0, 0, 0]);
        assert!(m.iter().all(|x| x % 2 == 0));
        let (m, e) = weight_mantissas(&[100.0, -50.0]);
        assert_eq!(e, -1);
        assert_eq!(m, vec![4, -2]);
        let (m, e) = weight_mantissas(&[1_000_000.0]);
        assert_eq!(e, 6);
        assert_eq!(weight_value(m[0], e), 999_424.0);
    }

    #[test]
    fn fine_bits_widen_split_mantissas_and_split_back_exactly() {
        // 8-bit split: 255 at exponent 0 holds 16,320; three fine bits hold 8 times more.
        let (m, e) = split_weight_mantissas(&[16_320.0, -100.0], 0);
        assert_eq!((m, e), (vec![255, -2], 0));
        let (m, e) = split_weight_mantissas(&[130_560.0, -100.0, 70.0], 3);
        assert_eq!((m, e), (vec![2040, -2, 1], 0));
        // Beyond the coarse pair's exponent 7 the fine exponent stops at 7 − fine_bits.
        let (_, e) = split_weight_mantissas(&[1e9], 3);
        assert_eq!(e, 4);
        for f in 1..=7u8 {
            let max = 255i32 << f;
            for mant in (-max..=max).step_by(7).chain([max, -max]) {
                let (c, r) = split_fine(mant, f);
                assert_eq!(c * (1 << f) + r, mant, "mant {mant}, fine_bits {f}");
                assert!(c.abs() <= 255 && (0..1 << f).contains(&r), "mant {mant} split into {c}, {r}");
            }
        }
        assert_eq!(split_fine(-77, 0), (-77, 0));
        assert_eq!(split_fine(-1, 3), (-1, 7));
    }
}
