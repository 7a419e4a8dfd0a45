//! The compartment update in AVX-512 intrinsics: the AVX2 kernel's arithmetic
//! (`super::avx2`), sixteen compartments per vector, with the comparisons as mask
//! registers. A segment that does not fill its last vector ends in one vector whose loads
//! and stores are masked to the segment (masked-off elements are neither read nor written,
//! so it needs no padding past the segment and no blend to write the others back).
//!
//! Measured on an AMD EPYC of the Zen 5 family (whose AVX-512 units are 512 bits wide); on a
//! CPU that splits 512-bit operations in two, the AVX2 kernel may be as fast.

#![allow(unsafe_code)] // unaligned and masked vector loads and stores through pointers checked once per segment

use std::arch::x86_64::{
    __m512i, __mmask16, _mm512_abs_epi32, _mm512_add_epi32, _mm512_and_si512, _mm512_cmpgt_epi32_mask,
    _mm512_cmpneq_epi32_mask, _mm512_loadu_si512, _mm512_mask_add_epi32, _mm512_mask_blend_epi32,
    _mm512_mask_storeu_epi32, _mm512_maskz_loadu_epi32, _mm512_maskz_mov_epi32, _mm512_max_epi32, _mm512_min_epi32,
    _mm512_mullo_epi32, _mm512_or_si512, _mm512_set1_epi32, _mm512_setzero_si512, _mm512_slli_epi32, _mm512_srai_epi32,
    _mm512_srli_epi32, _mm512_storeu_si512, _mm512_sub_epi32, _mm512_test_epi32_mask, _mm512_xor_si512,
};

use super::{Consts, Decay, Kind, Lanes, Params, Ptrs, or_bits};
use crate::lif;
use crate::sim::SegmentStats;

/// `wrap(x, bits)` on every lane: two's complement in `bits` bits plus sign.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
fn wrap<const SHIFT: u32>(x: __m512i) -> __m512i {
    _mm512_srai_epi32::<SHIFT>(_mm512_slli_epi32::<SHIFT>(x))
}

/// `super::sdiv12` on every lane.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
fn sdiv12(x: __m512i, r: __m512i) -> __m512i {
    let a = _mm512_abs_epi32(x);
    let hi = _mm512_mullo_epi32(_mm512_srli_epi32::<12>(a), r);
    let lo = _mm512_srli_epi32::<12>(_mm512_mullo_epi32(_mm512_and_si512(a, _mm512_set1_epi32(4095)), r));
    let sign = _mm512_srai_epi32::<31>(x);
    _mm512_sub_epi32(_mm512_xor_si512(_mm512_add_epi32(hi, lo), sign), sign)
}

/// `super::sdiv12` on every lane, for `0 ≤ x < 2^24`: no sign to take off and put back.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
fn sdiv12_pos(x: __m512i, r: __m512i) -> __m512i {
    let hi = _mm512_mullo_epi32(_mm512_srli_epi32::<12>(x), r);
    let lo = _mm512_srli_epi32::<12>(_mm512_mullo_epi32(_mm512_and_si512(x, _mm512_set1_epi32(4095)), r));
    _mm512_add_epi32(hi, lo)
}

/// Sixteen values from `p + at`, or with `TAIL` only those of `m` (the others 0).
///
/// # Safety
/// `p + at..p + at + 16` must be readable, or with `TAIL` the elements of `m`.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
unsafe fn ld<T, const TAIL: bool>(p: *const T, at: usize, m: __mmask16) -> __m512i {
    // SAFETY: the caller's; neither load has an alignment requirement, and a masked load
    // does not touch the elements it masks off.
    unsafe { if TAIL { _mm512_maskz_loadu_epi32(m, p.add(at).cast()) } else { _mm512_loadu_si512(p.add(at).cast()) } }
}

/// Stores sixteen values at `p + at`, or with `TAIL` only those of `m`.
///
/// # Safety
/// `p + at..p + at + 16` (with `TAIL`, the elements of `m`) must be writable and not
/// borrowed elsewhere.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
unsafe fn st<T, const TAIL: bool>(p: *mut T, at: usize, m: __mmask16, v: __m512i) {
    // SAFETY: the caller's.
    unsafe {
        if TAIL { _mm512_mask_storeu_epi32(p.add(at).cast(), m, v) } else { _mm512_storeu_si512(p.add(at).cast(), v) }
    }
}

/// The decay `d` of `x` (compartments `at..at + 16` of the factors `r`, those of `m` with
/// `TAIL`), reading the factors only where `d` has no single one; `NEG` is false where `x`
/// cannot be negative.
///
/// # Safety
/// Where `d` has no single factor, those factors must be readable.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
unsafe fn decay<D: Decay, const NEG: bool, const TAIL: bool>(
    d: D,
    x: __m512i,
    r: *const i32,
    at: usize,
    m: __mmask16,
) -> __m512i {
    match D::KIND {
        Kind::Zero => _mm512_setzero_si512(),
        Kind::Keep => x,
        Kind::Mul => {
            let r = match d.factor() {
                Some(f) => _mm512_set1_epi32(f),
                // SAFETY: the caller's.
                None => unsafe { ld::<_, TAIL>(r, at, m) },
            };
            if NEG { sdiv12(x, r) } else { sdiv12_pos(x, r) }
        }
    }
}

/// `super::kernel` on AVX-512 for one segment of lanes `0..k` (see [`Lanes`]): sixteen
/// compartments per vector, and the remainder as one more, masked to the segment. `NEG_V`
/// is false where `vmin ≥ 0` (as in `super::avx2::lanes8`).
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline(never)]
pub(in crate::batch) fn lanes16<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool>(
    c: Consts<DU, DV>,
    p: Params<'_>,
    s: &mut Lanes<'_>,
    k: usize,
) {
    let (n, stride, bit0) = (s.n, s.stride, s.bit0);
    if k == 0 {
        return;
    }
    // Masked loads and stores touch nothing past the segment.
    let ptrs = Ptrs::checked(&p, s, k, n, n);
    let n_words = s.w1 - s.w0;
    for l in 0..k {
        let at = l * stride + s.at;
        // SAFETY: lane `l`'s words `l * word_stride + w0..l * word_stride + w1` are in
        // `fired` (`Ptrs::checked`), and no other reference to `fired` is used while `words`
        // lives.
        let words = unsafe { std::slice::from_raw_parts_mut(ptrs.fired.add(l * s.word_stride), n_words) };
        // SAFETY: every register array holds the last lane's `at + n`
        // (`Ptrs::checked`); the parameters hold `n`. The arrays are distinct `Vec`s,
        // borrowed exclusively (or shared, for `bias` and the parameters) through `s` and `p`
        // for this call, and nothing else touches them while `vector` runs.
        let stats = unsafe { vector::<DU, DV, CHECKS, REFRACT, NEG_V>(c, ptrs, at, n, words, bit0) };
        s.record(l, &stats);
    }
}

/// One lane's segment: compartments `0..n`, at `at..at + n` of the registers and `0..n` of
/// the parameters, 16 per vector, and the remainder as one more vector masked to the segment;
/// the fire flags go to `words` from bit `bit0`, gathered 64 at a time. The masked vector is
/// part of this function: called as a function of its own, its result came back through the
/// stack and reading its narrow fire mask back stalled on store forwarding (inlined, the
/// actors ran 1.1x faster).
///
/// # Safety
/// Those ranges must be in bounds of `ptrs`' arrays, the mutable ones not borrowed
/// elsewhere.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
unsafe fn vector<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool>(
    k: Consts<DU, DV>,
    p: Ptrs,
    at: usize,
    n: usize,
    words: &mut [u64],
    bit0: usize,
) -> SegmentStats {
    let c = VConsts::new(&k);
    let (full, tail) = (n / 16 * 16, n % 16);
    let mut stats = SegmentStats::default();
    let (mut acc, mut shift, mut active) = (0u64, 0, 0);
    for i in (0..full).step_by(16) {
        // SAFETY: `at + i + 16 ≤ at + full`, `i + 16 ≤ full`.
        let (fire, busy) =
            unsafe { step16::<DU, DV, CHECKS, REFRACT, NEG_V, false>(&k, c, p, at + i, i, !0, &mut stats) };
        active += busy.count_ones();
        acc |= u64::from(fire) << shift;
        shift += 16;
        if shift == 64 {
            stats.spikes += acc.count_ones();
            or_bits(words, bit0 + i + 16 - 64, acc);
            (acc, shift) = (0, 0);
        }
    }
    // Bit 0 of `acc` is this compartment's flag.
    let base = full - shift;
    if tail > 0 {
        let m = ((1u32 << tail) - 1) as __mmask16;
        // SAFETY: the tail's compartments `at + full..at + n` and `full..n` are in bounds;
        // the others of the vector are masked off.
        let (fire, busy) =
            unsafe { step16::<DU, DV, CHECKS, REFRACT, NEG_V, true>(&k, c, p, at + full, full, m, &mut stats) };
        active += busy.count_ones();
        // (`shift` is at most 48: the flags fit.)
        acc |= u64::from(fire) << shift;
    }
    if shift > 0 || tail > 0 {
        stats.spikes += acc.count_ones();
        or_bits(words, bit0 + base, acc);
    }
    stats.active = active;
    stats
}

/// The vectors [`vector`] keeps across its loop (as `super::avx2`'s).
#[derive(Clone, Copy)]
struct VConsts {
    zero: __m512i,
    one: __m512i,
    vmin: __m512i,
    vmax: __m512i,
    counted_min: __m512i,
    q_half: __m512i,
    u_half: __m512i,
}

impl VConsts {
    #[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
    #[inline]
    fn new<DU, DV>(k: &Consts<DU, DV>) -> VConsts {
        VConsts {
            zero: _mm512_setzero_si512(),
            one: _mm512_set1_epi32(1),
            vmin: _mm512_set1_epi32(k.vmin),
            vmax: _mm512_set1_epi32(k.vmax),
            counted_min: _mm512_set1_epi32(if k.vmin < 0 { k.vmin } else { i32::MIN }),
            q_half: _mm512_set1_epi32(1 << lif::Q_BITS),
            u_half: _mm512_set1_epi32(1 << lif::U_BITS),
        }
    }
}

/// Compartments `x..x + 16` of the registers and `i..i + 16` of the parameters: one vector
/// of [`vector`]; returns its fire mask and the mask of its active compartments. With
/// `TAIL`, only the compartments of `m` are read, written and counted (`m` is all of them
/// otherwise).
///
/// # Safety
/// Those compartments must be in bounds, the mutable ones not borrowed elsewhere.
#[target_feature(enable = "avx512f,avx512bw,avx512vl,avx512dq,avx2,popcnt,bmi1")]
#[inline]
#[allow(clippy::too_many_arguments)] // the loop's state, passed through
unsafe fn step16<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool, const TAIL: bool>(
    k: &Consts<DU, DV>,
    c: VConsts,
    p: Ptrs,
    x: usize,
    i: usize,
    m: __mmask16,
    stats: &mut SegmentStats,
) -> (u16, u16) {
    let zero = c.zero;
    // SAFETY (every `ld` and `st` below): `x..x + 16` of the registers and `i..i + 16` of
    // the parameters, or with `TAIL` the compartments of `m`, are in bounds (the caller's
    // contract).
    let q_raw = if DU::INPUT {
        let q = unsafe { ld::<_, TAIL>(p.q, x, m) };
        unsafe { st::<_, TAIL>(p.q, x, m, zero) };
        q
    } else {
        zero
    };
    let u0 = if DU::INPUT { unsafe { ld::<_, TAIL>(p.u, x, m) } } else { zero };
    let du = unsafe { decay::<DU, true, TAIL>(k.du, u0, p.r_u, i, m) };
    let bias = unsafe { ld::<_, TAIL>(p.bias, x, m) };
    let v0 = unsafe { ld::<_, TAIL>(p.v, x, m) };
    debug_assert!(
        NEG_V || _mm512_cmpgt_epi32_mask(zero, v0) == 0,
        "a voltage below 0 where vmin ≥ 0 (compartments {x}..{})",
        x + 16
    );
    let dv = unsafe { decay::<DV, NEG_V, TAIL>(k.dv, v0, p.r_v, i, m) };
    // The sums without wraps; with checks, one test per vector of whether any of them left
    // its register's range (then the wrapped sums and the counts are taken again). Masked-off
    // compartments were loaded as 0 and flag nothing.
    let u_sum = _mm512_add_epi32(du, q_raw);
    let u2_sum = _mm512_add_epi32(u_sum, bias);
    let v_sum = _mm512_add_epi32(dv, u2_sum);
    let (u1, v1) = if CHECKS {
        let over = _mm512_cmpgt_epi32_mask(v_sum, c.vmax);
        let under = if NEG_V { _mm512_cmpgt_epi32_mask(c.counted_min, v_sum) } else { 0 };
        let clips = over | under;
        // `x` is in `bits` bits plus sign exactly when `x + 2^bits`, unsigned, is below
        // `2^(bits + 1)`.
        let wrapped = || {
            let q_out = _mm512_srli_epi32::<{ lif::Q_BITS + 1 }>(_mm512_add_epi32(q_raw, c.q_half));
            let u_out = _mm512_srli_epi32::<{ lif::U_BITS + 1 }>(_mm512_or_si512(
                _mm512_add_epi32(u_sum, c.u_half),
                _mm512_add_epi32(u2_sum, c.u_half),
            ));
            let out = _mm512_or_si512(q_out, u_out);
            _mm512_test_epi32_mask(out, out)
        };
        let odd = if k.wraps {
            wrapped() | clips
        } else {
            debug_assert!(wrapped() == 0, "a segment proved free of wraps wrapped (compartments {x}..{})", x + 16);
            clips
        };
        if odd != 0 {
            // Wraps and clips are rare: the exact registers and counts only here.
            let q_in = wrap::<{ 31 - lif::Q_BITS }>(q_raw);
            let u_sum = _mm512_add_epi32(du, q_in);
            let u1 = wrap::<{ 31 - lif::U_BITS }>(u_sum);
            let u2_sum = _mm512_add_epi32(u1, bias);
            let u2 = wrap::<{ 31 - lif::U_BITS }>(u2_sum);
            let v_sum = _mm512_add_epi32(dv, u2);
            let over = _mm512_cmpgt_epi32_mask(v_sum, c.vmax);
            let under = if NEG_V { _mm512_cmpgt_epi32_mask(c.counted_min, v_sum) } else { 0 };
            let differ = |a: __m512i, b: __m512i| _mm512_cmpneq_epi32_mask(a, b).count_ones();
            stats.q_wrap += differ(q_in, q_raw);
            stats.u_wrap += differ(u1, u_sum);
            stats.u2_wrap += differ(u2, u2_sum);
            stats.v_clip_max += over.count_ones();
            stats.v_clip_min += under.count_ones();
            (u1, _mm512_max_epi32(_mm512_min_epi32(v_sum, c.vmax), c.vmin))
        } else {
            // Nothing overflowed: the sums are the registers, and `v` is not above vmax.
            (u_sum, _mm512_max_epi32(v_sum, c.vmin))
        }
    } else {
        (u_sum, _mm512_max_epi32(v_sum, c.vmin))
    };
    let r0 = if REFRACT { unsafe { ld::<_, TAIL>(p.refc, x, m) } } else { zero };
    let any = _mm512_or_si512(_mm512_or_si512(_mm512_or_si512(q_raw, u0), _mm512_or_si512(v0, v1)), r0);
    // (Masked-off compartments are 0 throughout: neither active nor fired.)
    let busy = _mm512_test_epi32_mask(any, any) & m;
    let v2 = if REFRACT { _mm512_maskz_mov_epi32(!_mm512_cmpgt_epi32_mask(r0, zero), v1) } else { v1 };
    let fire = _mm512_cmpgt_epi32_mask(v2, unsafe { ld::<_, TAIL>(p.vth, i, m) }) & m;
    unsafe { st::<_, TAIL>(p.v, x, m, _mm512_maskz_mov_epi32(!fire, v2)) };
    if REFRACT {
        let next = _mm512_mask_blend_epi32(fire, r0, unsafe { ld::<_, TAIL>(p.refract, i, m) });
        unsafe { st::<_, TAIL>(p.refc, x, m, _mm512_max_epi32(_mm512_sub_epi32(next, c.one), zero)) };
    }
    if DU::INPUT {
        unsafe { st::<_, TAIL>(p.u, x, m, u1) };
    }
    let sc = unsafe { ld::<_, TAIL>(p.spike_count, x, m) };
    unsafe { st::<_, TAIL>(p.spike_count, x, m, _mm512_mask_add_epi32(sc, fire, sc, c.one)) };
    (fire, busy)
}
