//! The compartment update in AVX2 intrinsics: the same arithmetic as the portable kernel
//! (`super::kernel`), eight compartments per vector with no scalar remainder where the
//! segment is padded to a multiple of 8, fire flags taken with one `movemask` per vector,
//! and the counters kept as per-lane vector sums.
//!
//! The portable kernel auto-vectorizes too, but LLVM's vector loop needs 32 compartments
//! (8 lanes, interleaved 4 times) before it leaves its scalar remainder, which is where a
//! small core (the actor's 5-neuron readout) spent its time, and it spills several vectors
//! per iteration in the checked copy. Only pointer loads and stores need `unsafe`; each is
//! wrapped over a fixed-size array, whose reference proves the 32 bytes are there.

#![allow(unsafe_code)] // unaligned vector loads and stores through pointers checked once per segment

use std::arch::x86_64::{
    __m256i, _mm_add_epi32, _mm_cvtsi128_si32, _mm_shuffle_epi32, _mm256_abs_epi32, _mm256_add_epi32, _mm256_and_si256,
    _mm256_andnot_si256, _mm256_blendv_epi8, _mm256_castsi256_ps, _mm256_cmpeq_epi32, _mm256_cmpgt_epi32,
    _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_max_epi32, _mm256_min_epi32, _mm256_movemask_ps,
    _mm256_mullo_epi32, _mm256_or_si256, _mm256_set1_epi32, _mm256_setr_epi32, _mm256_setzero_si256, _mm256_slli_epi32,
    _mm256_srai_epi32, _mm256_srli_epi32, _mm256_storeu_si256, _mm256_sub_epi32, _mm256_testz_si256, _mm256_xor_si256,
};

use super::{Consts, Decay, Kind, Lanes, Params, Ptrs, or_bits};
use crate::lif;
use crate::sim::SegmentStats;

/// The sum of the eight lanes.
#[target_feature(enable = "avx2")]
#[inline]
fn hsum(v: __m256i) -> u32 {
    let x = _mm_add_epi32(_mm256_extracti128_si256::<0>(v), _mm256_extracti128_si256::<1>(v));
    let x = _mm_add_epi32(x, _mm_shuffle_epi32::<0b01_00_11_10>(x));
    let x = _mm_add_epi32(x, _mm_shuffle_epi32::<0b10_11_00_01>(x));
    _mm_cvtsi128_si32(x) as u32
}

/// `wrap(x, bits)` on every lane: two's complement in `bits` bits plus sign.
#[target_feature(enable = "avx2")]
#[inline]
fn wrap<const SHIFT: i32>(x: __m256i) -> __m256i {
    _mm256_srai_epi32::<SHIFT>(_mm256_slli_epi32::<SHIFT>(x))
}

/// `super::sdiv12` on every lane.
#[target_feature(enable = "avx2")]
#[inline]
fn sdiv12(x: __m256i, r: __m256i) -> __m256i {
    let a = _mm256_abs_epi32(x);
    let hi = _mm256_mullo_epi32(_mm256_srli_epi32::<12>(a), r);
    let lo = _mm256_srli_epi32::<12>(_mm256_mullo_epi32(_mm256_and_si256(a, _mm256_set1_epi32(4095)), r));
    let sign = _mm256_srai_epi32::<31>(x);
    _mm256_sub_epi32(_mm256_xor_si256(_mm256_add_epi32(hi, lo), sign), sign)
}

/// `super::sdiv12` on every lane, for `0 ≤ x < 2^24`: no sign to take off and put back.
#[target_feature(enable = "avx2")]
#[inline]
fn sdiv12_pos(x: __m256i, r: __m256i) -> __m256i {
    let hi = _mm256_mullo_epi32(_mm256_srli_epi32::<12>(x), r);
    let lo = _mm256_srli_epi32::<12>(_mm256_mullo_epi32(_mm256_and_si256(x, _mm256_set1_epi32(4095)), r));
    _mm256_add_epi32(hi, lo)
}

/// The decay `d` of `x` (compartments `at..at + 8` of the factors `r`), reading the factors
/// only where `d` has no single one; `NEG` is false where `x` cannot be negative.
///
/// # Safety
/// Where `d` has no single factor, `r + at..r + at + 8` must be readable.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn decay<D: Decay, const NEG: bool>(d: D, x: __m256i, r: *const i32, at: usize) -> __m256i {
    match D::KIND {
        Kind::Zero => _mm256_setzero_si256(),
        Kind::Keep => x,
        Kind::Mul => {
            let r = match d.factor() {
                Some(f) => _mm256_set1_epi32(f),
                // SAFETY: the caller's.
                None => unsafe { ld(r, at) },
            };
            if NEG { sdiv12(x, r) } else { sdiv12_pos(x, r) }
        }
    }
}

/// Eight values from `p + at`.
///
/// # Safety
/// `p + at..p + at + 8` must be readable.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn ld<T>(p: *const T, at: usize) -> __m256i {
    // SAFETY: the caller's; `loadu` has no alignment requirement.
    unsafe { _mm256_loadu_si256(p.add(at).cast()) }
}

/// Stores eight values at `p + at`.
///
/// # Safety
/// `p + at..p + at + 8` must be writable and not borrowed elsewhere.
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn st<T>(p: *mut T, at: usize, v: __m256i) {
    // SAFETY: the caller's; `storeu` has no alignment requirement.
    unsafe { _mm256_storeu_si256(p.add(at).cast(), v) }
}

/// `super::kernel` on AVX2 for one segment of lanes `0..k` (see [`Lanes`]): eight
/// compartments per vector, and the remainder (a segment that neither fills nor pads to a
/// multiple of 8) as one more, masked. `NEG_V` is false where `vmin ≥ 0`: `v` is then never
/// negative (it starts at 0, is clipped at vmin and reset to 0), and its decay skips the
/// sign.
///
/// The lengths are checked once here, and the vector loop reads and writes through raw
/// pointers: slicing each of the ten arrays per lane and segment cost more than the loop
/// itself on a small core, and a function of its own keeps the loop's registers free of the
/// step loop's.
#[target_feature(enable = "avx2,popcnt,bmi1")]
#[inline(never)]
pub(in crate::batch) fn lanes8<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool>(
    c: Consts<DU, DV>,
    p: Params<'_>,
    s: &mut Lanes<'_>,
    k: usize,
) {
    let (n, stride, bit0) = (s.n, s.stride, s.bit0);
    let (full, tail) = (n / 8 * 8, n % 8);
    if k == 0 {
        return;
    }
    // What the vectors touch: a tail's vector runs on past the segment, into the core's next
    // compartments or the padding that every register and parameter array has for it.
    let span = if tail > 0 { full + 8 } else { full };
    let ptrs = Ptrs::checked(&p, s, k, span, span);
    let n_words = s.w1 - s.w0;
    for l in 0..k {
        let at = l * stride + s.at;
        // SAFETY: lane `l`'s words `l * word_stride + w0..l * word_stride + w1` are in
        // `fired` (`Ptrs::checked`), and no other reference to `fired` is used while `words`
        // lives.
        let words = unsafe { std::slice::from_raw_parts_mut(ptrs.fired.add(l * s.word_stride), n_words) };
        // SAFETY: every register array holds the last lane's `at + span`
        // (`Ptrs::checked`); the parameters hold `span`. The arrays are distinct `Vec`s,
        // borrowed exclusively (or shared, for `bias` and the parameters) through `s` and `p`
        // for this call, and nothing else touches them while `vector` runs.
        let mut stats = unsafe { vector::<DU, DV, CHECKS, REFRACT, NEG_V>(c, ptrs, at, full, words, bit0) };
        if tail > 0 {
            // SAFETY: as for `vector`: the tail's vector is in the ranges checked above.
            let (t, m) = unsafe { masked::<DU, DV, CHECKS, REFRACT, NEG_V>(c, ptrs, at + full, full, tail) };
            or_bits(words, bit0 + full, u64::from(m));
            stats.add_activity(&t);
            stats.spikes += m.count_ones();
        }
        s.record(l, &stats);
    }
}

/// The vector part of one lane's segment: compartments `0..full` (a multiple of 8), at
/// `at..at + full` of the registers and `0..full` of the parameters; the fire flags go to
/// `words` from bit `bit0`, gathered 64 at a time.
///
/// # Safety
/// Those ranges must be in bounds of `ptrs`' arrays, the mutable ones not borrowed
/// elsewhere.
#[target_feature(enable = "avx2,popcnt,bmi1")]
#[inline]
unsafe fn vector<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool>(
    k: Consts<DU, DV>,
    p: Ptrs,
    at: usize,
    full: usize,
    words: &mut [u64],
    bit0: usize,
) -> SegmentStats {
    let c = VConsts::new(&k);
    // Per lane: compartments that were inactive (subtracted from the total at the end).
    let mut idle = _mm256_setzero_si256();
    let mut stats = SegmentStats::default();
    let (mut acc, mut shift) = (0u64, 0);
    for i in (0..full).step_by(8) {
        // SAFETY: `at + i + 8 ≤ at + full`, `i + 8 ≤ full`.
        let m = unsafe {
            step8::<DU, DV, CHECKS, REFRACT, NEG_V, false>(&k, c, p, at + i, i, c.all, &mut idle, &mut stats)
        };
        acc |= u64::from(m) << shift;
        shift += 8;
        if shift == 64 {
            stats.spikes += acc.count_ones();
            or_bits(words, bit0 + i + 8 - 64, acc);
            (acc, shift) = (0, 0);
        }
    }
    if shift > 0 {
        stats.spikes += acc.count_ones();
        or_bits(words, bit0 + full - shift, acc);
    }
    stats.active = full as u32 - hsum(idle);
    stats
}

/// The masked vector at the end of a segment that does not fill its last one (see
/// [`vector`]): compartments `x..x + tail` of the registers and `i..i + tail` of the
/// parameters count, the vector's other lanes are computed and thrown away; returns its
/// counts and fire mask. A function of its own: inlined with the loop, it made the loop
/// spill.
///
/// # Safety
/// `x..x + 8` of the registers and `i..i + 8` of the parameters must be in bounds, the
/// mutable ones not borrowed elsewhere.
#[target_feature(enable = "avx2,popcnt,bmi1")]
#[inline(never)]
unsafe fn masked<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool>(
    k: Consts<DU, DV>,
    p: Ptrs,
    x: usize,
    i: usize,
    tail: usize,
) -> (SegmentStats, u8) {
    let c = VConsts::new(&k);
    let m = _mm256_cmpgt_epi32(_mm256_set1_epi32(tail as i32), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
    let (mut idle, mut stats) = (_mm256_setzero_si256(), SegmentStats::default());
    // SAFETY: the caller's.
    let fired = unsafe { step8::<DU, DV, CHECKS, REFRACT, NEG_V, true>(&k, c, p, x, i, m, &mut idle, &mut stats) };
    stats.active = tail as u32 - hsum(idle);
    (stats, fired)
}

/// The vectors [`vector`] keeps across its loop.
#[derive(Clone, Copy)]
struct VConsts {
    zero: __m256i,
    all: __m256i,
    one: __m256i,
    vmin: __m256i,
    vmax: __m256i,
    /// Clips at vmin are counted only below a negative vmin (at vmin = 0 they are the
    /// rectification of spiking layers): compared against i32::MIN otherwise, never below.
    counted_min: __m256i,
    q_half: __m256i,
    u_half: __m256i,
}

impl VConsts {
    #[target_feature(enable = "avx2")]
    #[inline]
    fn new<DU, DV>(k: &Consts<DU, DV>) -> VConsts {
        VConsts {
            zero: _mm256_setzero_si256(),
            all: _mm256_set1_epi32(-1),
            one: _mm256_set1_epi32(1),
            vmin: _mm256_set1_epi32(k.vmin),
            vmax: _mm256_set1_epi32(k.vmax),
            counted_min: _mm256_set1_epi32(if k.vmin < 0 { k.vmin } else { i32::MIN }),
            q_half: _mm256_set1_epi32(1 << lif::Q_BITS),
            u_half: _mm256_set1_epi32(1 << lif::U_BITS),
        }
    }
}

/// Compartments `x..x + 8` of the registers and `i..i + 8` of the parameters: one vector of
/// [`vector`]; returns its fire mask. With `TAIL`, only the lanes of `m` count: the others'
/// registers are written back unchanged, and their flags and counts are masked off (`m` is
/// all lanes otherwise, and unused).
///
/// # Safety
/// Those ranges must be in bounds, the mutable ones not borrowed elsewhere.
#[target_feature(enable = "avx2")]
#[inline]
#[allow(clippy::too_many_arguments)] // the loop's state, passed through
unsafe fn step8<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const NEG_V: bool, const TAIL: bool>(
    k: &Consts<DU, DV>,
    c: VConsts,
    p: Ptrs,
    x: usize,
    i: usize,
    m: __m256i,
    idle: &mut __m256i,
    stats: &mut SegmentStats,
) -> u8 {
    let zero = c.zero;
    // Lanes outside a tail keep `old`.
    let keep = |old: __m256i, new: __m256i| if TAIL { _mm256_blendv_epi8(old, new, m) } else { new };
    let within = |x: __m256i| if TAIL { _mm256_and_si256(x, m) } else { x };
    // SAFETY (every `ld` and `st` below): `x..x + 8` of the registers and `i..i + 8` of the
    // parameters are in bounds (the caller's contract).
    let q_raw = if DU::INPUT {
        let q = unsafe { ld(p.q, x) };
        unsafe { st(p.q, x, keep(q, zero)) };
        q
    } else {
        zero
    };
    let u0 = if DU::INPUT { unsafe { ld(p.u, x) } } else { zero };
    let du = unsafe { decay::<DU, true>(k.du, u0, p.r_u, i) };
    let bias = unsafe { ld(p.bias, x) };
    let v0 = unsafe { ld(p.v, x) };
    debug_assert!(
        NEG_V || _mm256_movemask_ps(_mm256_castsi256_ps(within(v0))) == 0,
        "a voltage below 0 where vmin ≥ 0 (compartments {x}..{})",
        x + 8
    );
    let dv = unsafe { decay::<DV, NEG_V>(k.dv, v0, p.r_v, i) };
    // The sums without wraps; with checks, one test per vector of whether any of them left
    // its register's range (then the wrapped sums and the counts are taken again).
    let u_sum = _mm256_add_epi32(du, q_raw);
    let u2_sum = _mm256_add_epi32(u_sum, bias);
    let v_sum = _mm256_add_epi32(dv, u2_sum);
    let (u1, v1) = if CHECKS {
        // `x` is in `bits` bits plus sign exactly when `x + 2^bits`, unsigned, is below
        // `2^(bits + 1)`.
        let over = _mm256_cmpgt_epi32(v_sum, c.vmax);
        // (Below a vmin ≥ 0 nothing is counted: `NEG_V` is false then.)
        let under = if NEG_V { _mm256_cmpgt_epi32(c.counted_min, v_sum) } else { zero };
        let clips = _mm256_or_si256(over, under);
        // Where the bounds rule wraps out, only the clips are tested (a branch on a value
        // fixed for the segment).
        let wrapped = || {
            let q_out = _mm256_srli_epi32::<{ lif::Q_BITS as i32 + 1 }>(_mm256_add_epi32(q_raw, c.q_half));
            let u_out = _mm256_srli_epi32::<{ lif::U_BITS as i32 + 1 }>(_mm256_or_si256(
                _mm256_add_epi32(u_sum, c.u_half),
                _mm256_add_epi32(u2_sum, c.u_half),
            ));
            within(_mm256_or_si256(q_out, u_out))
        };
        let odd = within(if k.wraps {
            _mm256_or_si256(wrapped(), clips)
        } else {
            debug_assert!(
                _mm256_testz_si256(wrapped(), wrapped()) == 1,
                "a segment proved free of wraps wrapped (compartments {x}..{})",
                x + 8
            );
            clips
        });
        if _mm256_testz_si256(odd, odd) == 0 {
            // Wraps and clips are rare: the exact registers and counts only here.
            let q_in = wrap::<{ 31 - lif::Q_BITS as i32 }>(q_raw);
            let u_sum = _mm256_add_epi32(du, q_in);
            let u1 = wrap::<{ 31 - lif::U_BITS as i32 }>(u_sum);
            let u2_sum = _mm256_add_epi32(u1, bias);
            let u2 = wrap::<{ 31 - lif::U_BITS as i32 }>(u2_sum);
            let v_sum = _mm256_add_epi32(dv, u2);
            let over = _mm256_cmpgt_epi32(v_sum, c.vmax);
            let under = if NEG_V { _mm256_cmpgt_epi32(c.counted_min, v_sum) } else { zero };
            let count = |m: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(within(m))).count_ones();
            let differ = |a: __m256i, b: __m256i| count(_mm256_andnot_si256(_mm256_cmpeq_epi32(a, b), c.all));
            stats.q_wrap += differ(q_in, q_raw);
            stats.u_wrap += differ(u1, u_sum);
            stats.u2_wrap += differ(u2, u2_sum);
            stats.v_clip_max += count(over);
            stats.v_clip_min += count(under);
            (u1, _mm256_max_epi32(_mm256_min_epi32(v_sum, c.vmax), c.vmin))
        } else {
            // Nothing overflowed: the sums are the registers, and `v` is not above vmax.
            (u_sum, _mm256_max_epi32(v_sum, c.vmin))
        }
    } else {
        (u_sum, _mm256_max_epi32(v_sum, c.vmin))
    };
    let r0 = if REFRACT { unsafe { ld(p.refc, x) } } else { zero };
    let any = _mm256_or_si256(_mm256_or_si256(_mm256_or_si256(q_raw, u0), _mm256_or_si256(v0, v1)), r0);
    *idle = _mm256_sub_epi32(*idle, within(_mm256_cmpeq_epi32(any, zero)));
    let v2 = if REFRACT { _mm256_andnot_si256(_mm256_cmpgt_epi32(r0, zero), v1) } else { v1 };
    let fire = within(_mm256_cmpgt_epi32(v2, unsafe { ld(p.vth, i) }));
    unsafe { st(p.v, x, keep(v0, _mm256_andnot_si256(fire, v2))) };
    if REFRACT {
        let next = _mm256_blendv_epi8(r0, unsafe { ld(p.refract, i) }, fire);
        unsafe { st(p.refc, x, keep(r0, _mm256_max_epi32(_mm256_sub_epi32(next, c.one), zero))) };
    }
    if DU::INPUT {
        unsafe { st(p.u, x, keep(u0, u1)) };
    }
    // (`fire` is 0 outside a tail's lanes: their counts stay.)
    unsafe { st(p.spike_count, x, _mm256_sub_epi32(ld(p.spike_count, x), fire)) };
    _mm256_movemask_ps(_mm256_castsi256_ps(fire)) as u8
}
