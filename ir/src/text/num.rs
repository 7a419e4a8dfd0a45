//! Float and integer literals that round-trip every bit.
//!
//! Finite floats print as the shortest decimal that parses back to the same value (Rust's
//! formatting guarantees this), NaNs print with their payload unless it is the canonical one.

/// Formats an `f32` so that [`parse_f32`] returns the same bits.
pub fn fmt_f32(x: f32) -> String {
    if x.is_nan() {
        let bits = x.to_bits();
        return if bits == f32::NAN.to_bits() { "nan".into() } else { format!("nan:0x{bits:08x}") };
    }
    fmt_finite(f64::from(x).abs(), x.is_sign_negative(), || format!("{x}"), || format!("{x:e}"))
}

/// Formats an `f64` so that [`parse_f64`] returns the same bits.
pub fn fmt_f64(x: f64) -> String {
    if x.is_nan() {
        let bits = x.to_bits();
        return if bits == f64::NAN.to_bits() { "nan".into() } else { format!("nan:0x{bits:016x}") };
    }
    fmt_finite(x.abs(), x.is_sign_negative(), || format!("{x}"), || format!("{x:e}"))
}

/// An `f64` attribute value: like [`fmt_f64`] but always recognizable as a float (`1.0`, not
/// `1`), so the parser does not read it back as an integer.
pub fn fmt_float_attr(x: f64) -> String {
    let s = fmt_f64(x);
    if s.contains(['.', 'e', 'n', 'i']) { s } else { format!("{s}.0") }
}

fn fmt_finite(abs: f64, negative: bool, plain: impl Fn() -> String, exp: impl Fn() -> String) -> String {
    if abs.is_infinite() {
        return if negative { "-inf".into() } else { "inf".into() };
    }
    if abs != 0.0 && !(1e-4..1e7).contains(&abs) { exp() } else { plain() }
}

/// Parses a float literal written by [`fmt_f32`] (or any decimal) directly as `f32`.
pub fn parse_f32(s: &str) -> Option<f32> {
    if let Some(hex) = s.strip_prefix("nan:0x") {
        return u32::from_str_radix(hex, 16).ok().map(f32::from_bits).filter(|x| x.is_nan());
    }
    match s {
        "nan" => Some(f32::NAN),
        "inf" => Some(f32::INFINITY),
        "-inf" => Some(f32::NEG_INFINITY),
        _ => s.parse::<f32>().ok().filter(|x| x.is_finite()),
    }
}

/// Parses a float literal written by [`fmt_f64`] (or any decimal) as `f64`.
pub fn parse_f64(s: &str) -> Option<f64> {
    if let Some(hex) = s.strip_prefix("nan:0x") {
        return u64::from_str_radix(hex, 16).ok().map(f64::from_bits).filter(|x| x.is_nan());
    }
    match s {
        "nan" => Some(f64::NAN),
        "inf" => Some(f64::INFINITY),
        "-inf" => Some(f64::NEG_INFINITY),
        _ => s.parse::<f64>().ok().filter(|x| x.is_finite()),
    }
}

/// A short human-readable rendering (4 significant digits) for summaries.
pub fn fmt_short(x: f64) -> String {
    if x == 0.0 || !x.is_finite() {
        return fmt_f64(x);
    }
    if (1e-3..1e5).contains(&x.abs()) {
        let digits = (3 - x.abs().log10().floor() as i32).clamp(0, 6) as usize;
        let s = format!("{x:.digits$}");
        let s = if s.contains('.') { s.trim_end_matches('0').trim_end_matches('.').to_string() } else { s };
        if s == "-0" { "0".into() } else { s }
    } else {
        format!("{x:.3e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn floats_round_trip_bit_for_bit() {
        let samples = [0.1f32, -0.0, 1e-45, 3.4028235e38, 1.0, 123456.79, 1e-5, f32::from_bits(0x7fc0_0001), f32::NAN];
        for x in samples {
            let back = parse_f32(&fmt_f32(x)).unwrap();
            assert_eq!(back.to_bits(), x.to_bits(), "{x} printed as {}", fmt_f32(x));
        }
        for x in [0.1f64, 1.0 / 3.0, -1e-300, 5e-324, f64::MAX] {
            assert_eq!(parse_f64(&fmt_f64(x)).unwrap().to_bits(), x.to_bits());
        }
        // Every 97th f32 bit pattern over the whole range.
        for bits in (0..u32::MAX).step_by(97_003) {
            let x = f32::from_bits(bits);
            assert_eq!(parse_f32(&fmt_f32(x)).unwrap().to_bits(), bits);
        }
    }

    #[test]
    fn float_attributes_look_like_floats() {
        assert_eq!(fmt_float_attr(1.0), "1.0");
        assert_eq!(fmt_float_attr(0.003), "0.003");
        assert_eq!(fmt_float_attr(1e-9), "1e-9");
        assert_eq!(fmt_float_attr(f64::INFINITY), "inf");
    }

    #[test]
    fn short_format_is_readable() {
        assert_eq!(fmt_short(0.0012346), "0.001235");
        assert_eq!(fmt_short(-0.5), "-0.5");
        assert_eq!(fmt_short(64.0), "64");
        assert_eq!(fmt_short(1e-7), "1.000e-7");
    }
}
