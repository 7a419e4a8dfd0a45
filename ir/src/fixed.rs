//! The chip's fixed-point bias encoding (LOIHI.md §4.1, §4.4), one definition for the
//! compiler, which stores biases in programs, and the runtime, whose host writes them at run
//! time: both split an integer bias into mantissa and exponent exactly as nengo-loihi does.

/// The largest bias mantissa the host writes, `2^12 − 1` (nengo-loihi `BIAS_MAN_MAX`, §4.1).
pub const BIAS_MANT_MAX: i64 = 4095;
/// The largest bias exponent (§4.1).
pub const BIAS_EXP_MAX: u8 = 7;

/// A compartment's bias, `bias_mant << bias_exp` (not shifted by 6, LOIHI.md §4.1).
pub fn bias(bias_mant: i32, bias_exp: u8) -> i32 {
    bias_mant * (1 << bias_exp)
}

/// A bias split into mantissa and exponent as the host writes it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BiasWrite {
    /// Mantissa, `|mant| ≤ 4095`.
    pub mant: i32,
    /// Exponent, 0..=7.
    pub exp: u8,
    /// Whether the requested bias was beyond `4095 · 2^7 = 524,160` and was clamped.
    pub saturated: bool,
}

impl BiasWrite {
    /// The bias the compartment receives, `mant << exp`.
    pub fn value(self) -> i32 {
        bias(self.mant, self.exp)
    }
}

/// Splits an integer bias into mantissa and exponent like nengo-loihi's `bias_to_manexp`
/// (LOIHI.md §4.4): the smallest `exp` with `|b| ≤ 4095 · 2^exp`, then `mant = b / 2^exp`
/// rounded half to even (numpy's `round`). Beyond `exp = 7` the mantissa saturates at ±4095
/// and the write is flagged.
///
/// Branch-free but for the saturation: the host writes one bias per input neuron per
/// inference, and a search over the exponents, or a branch on the rounding, mispredicted on
/// every other write (the magnitudes are the observation's).
#[inline(always)] // into the host's loop over its writes, and its AVX2 copy
pub fn bias_to_manexp(b: i64) -> BiasWrite {
    let magnitude = b.unsigned_abs();
    // With `L` significant bits, `|b| < 2^L`, so `exp = L − 12` fits unless `|b|` is above
    // `4095 · 2^exp = 2^L − 2^exp`; then one more does.
    let low = (u64::BITS - magnitude.leading_zeros()).saturating_sub(12);
    let exp = low + u32::from(magnitude > (BIAS_MANT_MAX as u64) << low.min(63));
    if exp > u32::from(BIAS_EXP_MAX) {
        let mant = if b < 0 { -BIAS_MANT_MAX } else { BIAS_MANT_MAX };
        return BiasWrite { mant: mant as i32, exp: BIAS_EXP_MAX, saturated: true };
    }
    let exp = exp as u8;
    BiasWrite { mant: round_half_even_shift(b, exp) as i32, exp, saturated: false }
}

/// `b / 2^exp` rounded to the nearest integer, ties to even (`exp ≤ 62`).
#[inline(always)]
fn round_half_even_shift(b: i64, exp: u8) -> i64 {
    // For a power of two, Euclidean division is an arithmetic shift and the remainder a mask
    // (a division instruction here cost more than the rest of a host bias write). At exp 0
    // the remainder is 0 and nothing rounds.
    let divisor = 1i64 << exp;
    let floor = b >> exp;
    let rest = b & (divisor - 1);
    let half = divisor >> 1;
    let up = (rest > half) | ((exp > 0) & (rest == half) & (floor & 1 != 0));
    floor + i64::from(up)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shifted_rounding_equals_euclidean_division() {
        let reference = |b: i64, exp: u8| {
            let d = 1i64 << exp;
            let (floor, rest) = (b.div_euclid(d), b.rem_euclid(d));
            if rest > d / 2 || (rest == d / 2 && floor % 2 != 0) { floor + 1 } else { floor }
        };
        for exp in 1..=BIAS_EXP_MAX {
            for b in (-70_000..70_000).chain([i64::from(i32::MIN), i64::from(i32::MAX), -(1 << 40) - 3, (1 << 40) + 5])
            {
                assert_eq!(round_half_even_shift(b, exp), reference(b, exp), "b {b} exp {exp}");
            }
        }
    }

    #[test]
    fn the_branch_free_split_equals_the_search_over_exponents() {
        let reference = |b: i64| {
            let magnitude = b.unsigned_abs();
            for exp in 0..=BIAS_EXP_MAX {
                if magnitude <= (BIAS_MANT_MAX as u64) << exp {
                    let d = 1i64 << exp;
                    let (floor, rest) = (b.div_euclid(d), b.rem_euclid(d));
                    let up = exp > 0 && (rest > d / 2 || (rest == d / 2 && floor % 2 != 0));
                    return BiasWrite { mant: (floor + i64::from(up)) as i32, exp, saturated: false };
                }
            }
            let mant = if b < 0 { -BIAS_MANT_MAX } else { BIAS_MANT_MAX };
            BiasWrite { mant: mant as i32, exp: BIAS_EXP_MAX, saturated: true }
        };
        let edges = (0..=BIAS_EXP_MAX).flat_map(|e| {
            let bound = BIAS_MANT_MAX << e;
            [bound - 1, bound, bound + 1]
        });
        for b in (-600_000..600_000).chain(edges.clone()).chain(edges.map(|b| -b)).chain([i64::MIN, i64::MAX, 1 << 40])
        {
            assert_eq!(bias_to_manexp(b), reference(b), "b {b}");
        }
    }

    #[test]
    fn bias_split_uses_the_smallest_exponent_and_rounds_half_to_even() {
        assert_eq!(bias_to_manexp(1000), BiasWrite { mant: 1000, exp: 0, saturated: false });
        assert_eq!(bias_to_manexp(-4095), BiasWrite { mant: -4095, exp: 0, saturated: false });
        // 4097 needs exp 1: 4097 / 2 = 2048.5 rounds to the even 2048.
        assert_eq!(bias_to_manexp(4097), BiasWrite { mant: 2048, exp: 1, saturated: false });
        assert_eq!(bias_to_manexp(4099), BiasWrite { mant: 2050, exp: 1, saturated: false });
        assert_eq!(bias_to_manexp(10_000_000), BiasWrite { mant: 4095, exp: 7, saturated: true });
        assert_eq!(bias_to_manexp(-10_000_000).value(), -4095 * 128);
    }
}
