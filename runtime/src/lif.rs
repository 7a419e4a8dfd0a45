//! The integer arithmetic of one Loihi 1 CUBA LIF compartment (LOIHI.md §4), as small pure
//! functions: register wrap-around, the decay multiply with rounding toward zero, the voltage
//! limits, effective weights and the host's float-to-bias split.
//!
//! The simulator's step loop inlines these; the unit tests here pin every corner case.

/// Bits of the synaptic input `q`, not counting the sign (LOIHI.md §4.1: 21 bits + sign).
pub const Q_BITS: u32 = 21;
/// Bits of the current `u` and of `u + bias`, not counting the sign (24-bit registers).
pub const U_BITS: u32 = 23;
/// The largest voltage magnitude a 24-bit `v` register holds, `2^23 − 1` (LOIHI.md §4.1).
pub const V_LIMIT: i32 = (1 << 23) - 1;
pub use s2act_ir::fixed::{BIAS_EXP_MAX, BIAS_MANT_MAX, BiasWrite, bias, bias_to_manexp};
/// Threshold mantissas are shifted by this many bits: `vth = vth_mant << 6` (§4.4).
pub const VTH_SHIFT: u32 = 6;

/// Two's-complement wrap of `x` into `[−2^bits, 2^bits − 1]` (a register of `bits` bits plus
/// sign), as the chip and nengo-loihi's `overflow_signed` do.
#[inline(always)]
pub fn wrap_signed(x: i64, bits: u32) -> i64 {
    let shift = 64 - (bits + 1);
    (x << shift) >> shift
}

/// `sign(x) · ((|x| · r) >> 12)`: multiply by `r / 4096`, rounding toward zero (LOIHI.md §1).
///
/// `|x| < 2^24` and `r ≤ 4096` keep the product below `2^36`, so 64 bits are exact.
#[inline(always)]
pub fn sdiv12(x: i64, r: i64) -> i64 {
    let magnitude = (x.abs() * r) >> 12;
    if x < 0 { -magnitude } else { magnitude }
}

/// The current decay factor's numerator, `4096 − (decay_u + 1)`: the chip adds 1 to `decayU`
/// (LOIHI.md §4.3), so `decay_u = 4095` gives 0 (`u = q` every step).
pub fn current_factor(decay_u: u16) -> i64 {
    4096 - (i64::from(decay_u) + 1)
}

/// The voltage decay factor's numerator, `4096 − decay_v` (no offset, LOIHI.md §4.3).
pub fn voltage_factor(decay_v: u16) -> i64 {
    4096 - i64::from(decay_v)
}

/// `vmin = −2^neg_vm_limit + 1`, which is 0 for `neg_vm_limit = 0` (LOIHI.md §4.1).
///
/// The `v` register has 24 bits, so a limit below `−(2^23 − 1)` cannot be represented; larger
/// `neg_vm_limit` values (24..=31, which the program format admits) are capped there.
pub fn vmin(neg_vm_limit: u8) -> i32 {
    let limit = -(1i64 << neg_vm_limit.min(31)) + 1;
    limit.max(-i64::from(V_LIMIT)) as i32
}

/// `vmax = 2^(9 + 2·pos_vm_limit) − 1`, from 511 to `2^23 − 1` (LOIHI.md §4.1).
pub fn vmax(pos_vm_limit: u8) -> i32 {
    let bits = 9 + 2 * u32::from(pos_vm_limit.min(7));
    ((1i64 << bits) - 1) as i32
}

/// The threshold a compartment must exceed: `vth_mant << 6` (LOIHI.md §4.4).
pub fn threshold(vth_mant: u32) -> i32 {
    (i64::from(vth_mant) << VTH_SHIFT) as i32
}

/// The value one spike adds to `q`: `wgt_mant · 2^(6 + wgt_exp)` (LOIHI.md §5).
///
/// For `wgt_exp = −7` the scale is `2^−1`; the program format guarantees that mantissas are
/// then even (multiples of `2^max(shift_bits, −wgt_exp)`), so the halving is exact. An odd
/// mantissa (which a validated program never has) rounds toward zero, like the chip's shift of
/// the magnitude.
pub fn effective_weight(wgt_mant: i16, wgt_exp: i8) -> i32 {
    let shift = 6 + i32::from(wgt_exp);
    let mant = i32::from(wgt_mant);
    if shift >= 0 { mant * (1 << shift) } else { mant / (1 << -shift) }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wrap_signed_wraps_at_both_ends_of_the_register() {
        let top = 1i64 << 23;
        assert_eq!(wrap_signed(top - 1, 23), top - 1);
        assert_eq!(wrap_signed(top, 23), -top, "exactly 2^23 wraps to -2^23 (nengo's >= 2^23 rule)");
        assert_eq!(wrap_signed(-top, 23), -top, "exactly -2^23 is representable");
        assert_eq!(wrap_signed(-top - 1, 23), top - 1);
        assert_eq!(wrap_signed(3 * top + 5, 23), -top + 5);
        let q = 1i64 << 21;
        assert_eq!(wrap_signed(q, 21), -q);
        assert_eq!(wrap_signed(q + 12_800, 21), -q + 12_800);
        assert_eq!(wrap_signed(-q - 1, 21), q - 1);
    }

    #[test]
    fn sdiv12_rounds_toward_zero() {
        assert_eq!(sdiv12(12_800, 3072), 9600);
        assert_eq!(sdiv12(12_800, 3686), 11_518);
        assert_eq!(sdiv12(-12_800, 3686), -11_518);
        assert_eq!(sdiv12(1, 4095), 0);
        assert_eq!(sdiv12(-1, 4095), 0);
        assert_eq!(sdiv12(-4097, 4095), -4095);
        assert_eq!(sdiv12(i64::from(V_LIMIT), 4096), i64::from(V_LIMIT));
        assert_eq!(sdiv12(-(1 << 23), 4096), -(1 << 23));
    }

    #[test]
    fn decay_factors_follow_the_offsets() {
        assert_eq!(current_factor(1023), 3072);
        assert_eq!(current_factor(4095), 0);
        assert_eq!(current_factor(0), 4095);
        assert_eq!(voltage_factor(0), 4096);
        assert_eq!(voltage_factor(4095), 1);
        assert_eq!(voltage_factor(410), 3686);
    }

    #[test]
    fn voltage_limits_take_the_power_of_two_forms() {
        assert_eq!(vmin(0), 0);
        assert_eq!(vmin(1), -1);
        assert_eq!(vmin(23), -V_LIMIT);
        assert_eq!(vmin(31), -V_LIMIT, "capped at the 24-bit register");
        assert_eq!(vmax(0), 511);
        assert_eq!(vmax(1), 2047);
        assert_eq!(vmax(7), V_LIMIT);
    }

    #[test]
    fn effective_weights_cover_every_exponent() {
        assert_eq!(effective_weight(200, 0), 12_800);
        assert_eq!(effective_weight(-254, 7), -254 << 13);
        assert_eq!(effective_weight(254, -6), 254);
        assert_eq!(effective_weight(-6, -7), -3);
        assert_eq!(effective_weight(254, -7), 127);
        assert_eq!(effective_weight(-256, -1), -8192);
        assert_eq!(threshold(400), 25_600);
        assert_eq!(threshold(131_071), 8_388_544);
        assert_eq!(bias(-4096, 7), -524_288);
        assert_eq!(bias(4095, 3), 32_760);
    }

    #[test]
    fn bias_split_matches_nengo_bias_to_manexp() {
        let split = |b| {
            let w = bias_to_manexp(b);
            (w.mant, w.exp, w.saturated)
        };
        assert_eq!(split(0), (0, 0, false));
        assert_eq!(split(4095), (4095, 0, false));
        assert_eq!(split(-4095), (-4095, 0, false));
        assert_eq!(split(4096), (2048, 1, false));
        assert_eq!(split(4097), (2048, 1, false), "4097 / 2 = 2048.5 rounds to even");
        assert_eq!(split(4099), (2050, 1, false), "2049.5 rounds to even");
        assert_eq!(split(-4097), (-2048, 1, false));
        assert_eq!(split(8190), (4095, 1, false));
        assert_eq!(split(8191), (2048, 2, false));
        assert_eq!(split(524_160), (4095, 7, false));
        assert_eq!(split(524_161), (4095, 7, true));
        assert_eq!(split(-10_000_000), (-4095, 7, true));
        assert_eq!(bias_to_manexp(12_345).value(), 12_344);
    }
}
