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

#![allow(unsafe_code)] // unaligned vector loads and stores through `&[i32; 8]`

use std::arch::x86_64::{
    __m256i, _mm_add_epi32, _mm_cvtsi128_si32, _mm_shuffle_epi32, _mm256_abs_epi32, _mm256_add_epi32, _mm256_and_si256,
    _mm256_andnot_si256, _mm256_blendv_epi8, _mm256_castsi256_ps, _mm256_cmpeq_epi32, _mm256_cmpgt_epi32,
    _mm256_extracti128_si256, _mm256_loadu_si256, _mm256_max_epi32, _mm256_min_epi32, _mm256_movemask_ps,
    _mm256_mullo_epi32, _mm256_or_si256, _mm256_set1_epi32, _mm256_setzero_si256, _mm256_slli_epi32, _mm256_srai_epi32,
    _mm256_srli_epi32, _mm256_storeu_si256, _mm256_sub_epi32, _mm256_testz_si256, _mm256_xor_si256,
};

use super::{Consts, Decay, Kind, Params, Registers, kernel, pack_flags};
use crate::lif;
use crate::sim::SegmentStats;

/// Eight 32-bit values (`i32` or `u32`) from `at`.
#[target_feature(enable = "avx2")]
#[inline]
fn load<T: Copy>(x: &[T], at: usize) -> __m256i {
    const { assert!(size_of::<T>() == 4, "a vector holds eight 32-bit values") };
    let a: &[T; 8] = x[at..at + 8].try_into().expect("eight values");
    // SAFETY: `a` is 32 readable bytes; `loadu` has no alignment requirement.
    unsafe { _mm256_loadu_si256(a.as_ptr().cast()) }
}

/// Stores eight 32-bit values from `at`.
#[target_feature(enable = "avx2")]
#[inline]
fn store<T: Copy>(x: &mut [T], at: usize, v: __m256i) {
    const { assert!(size_of::<T>() == 4, "a vector holds eight 32-bit values") };
    let a: &mut [T; 8] = (&mut x[at..at + 8]).try_into().expect("eight values");
    // SAFETY: `a` is 32 writable bytes, borrowed exclusively; `storeu` has no alignment
    // requirement.
    unsafe { _mm256_storeu_si256(a.as_mut_ptr().cast(), v) }
}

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

/// The decay `d` of `x` (compartments `at..at + 8`), reading the factors `r` only where `d`
/// has no single one.
#[target_feature(enable = "avx2")]
#[inline]
fn decay<D: Decay>(d: D, x: __m256i, r: &[i32], at: usize) -> __m256i {
    match D::KIND {
        Kind::Zero => _mm256_setzero_si256(),
        Kind::Keep => x,
        Kind::Mul => sdiv12(
            x,
            match d.factor() {
                Some(f) => _mm256_set1_epi32(f),
                None => load(r, at),
            },
        ),
    }
}

/// `super::kernel` on AVX2: eight compartments per vector, the remainder on the portable
/// kernel; fire flags go to `words` from bit `bit0` (`fired` is scratch for the remainder).
#[target_feature(enable = "avx2")]
#[inline]
pub(in crate::batch) fn kernel8<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool>(
    k: Consts<DU, DV>,
    p: Params<'_>,
    mut s: Registers<'_>,
    fired: &mut [u8],
    words: &mut [u64],
    bit0: usize,
) -> SegmentStats {
    let n = s.v.len();
    let full = n / 8 * 8;
    let zero = _mm256_setzero_si256();
    let one = _mm256_set1_epi32(1);
    let (vmin, vmax) = (_mm256_set1_epi32(k.vmin), _mm256_set1_epi32(k.vmax));
    let count_min = _mm256_set1_epi32(-i32::from(k.vmin < 0));
    // Every array cut to the vector part once, so that the loop's index checks fold away.
    let (r_u, r_v, vth, refract) = (&p.r_u[..full], &p.r_v[..full], &p.vth[..full], &p.refract[..full]);
    let (bias, q, u) = (&s.bias[..full], &mut s.q[..full], &mut s.u[..full]);
    let (v, refc, spike_count) = (&mut s.v[..full], &mut s.refc[..full], &mut s.spike_count[..full]);
    // Per lane: compartments that were inactive (subtracted from the total at the end).
    let mut idle = zero;
    let mut st = SegmentStats::default();
    let (mut word, mut word_at, mut shift) = (0u64, bit0 / 64, bit0 % 64);
    for c in 0..full / 8 {
        let at = 8 * c;
        let q_raw = if DU::INPUT {
            let x = load(q, at);
            store(q, at, zero);
            x
        } else {
            zero
        };
        let q_in = if CHECKS { wrap::<{ 31 - lif::Q_BITS as i32 }>(q_raw) } else { q_raw };
        let u0 = if DU::INPUT { load(u, at) } else { zero };
        let u_sum = _mm256_add_epi32(decay(k.du, u0, r_u, at), q_in);
        let u1 = if CHECKS { wrap::<{ 31 - lif::U_BITS as i32 }>(u_sum) } else { u_sum };
        let u2_sum = _mm256_add_epi32(u1, load(bias, at));
        let u2 = if CHECKS { wrap::<{ 31 - lif::U_BITS as i32 }>(u2_sum) } else { u2_sum };
        let v0 = load(v, at);
        let v_sum = _mm256_add_epi32(decay(k.dv, v0, r_v, at), u2);
        let v1 = if CHECKS {
            // Wraps and clips are rare: one test of their union per vector, and the counts
            // only when there is one.
            let wrapped = _mm256_or_si256(
                _mm256_or_si256(_mm256_xor_si256(q_in, q_raw), _mm256_xor_si256(u1, u_sum)),
                _mm256_xor_si256(u2, u2_sum),
            );
            let over = _mm256_cmpgt_epi32(v_sum, vmax);
            // Clipping at vmin = 0 is rectification, not counted: `count_min` is 0 then.
            let under = _mm256_and_si256(_mm256_cmpgt_epi32(vmin, v_sum), count_min);
            let odd = _mm256_or_si256(wrapped, _mm256_or_si256(over, under));
            if _mm256_testz_si256(odd, odd) == 0 {
                let count = |m: __m256i| _mm256_movemask_ps(_mm256_castsi256_ps(m)).count_ones();
                let differ = |a: __m256i, b: __m256i| 8 - count(_mm256_cmpeq_epi32(a, b));
                st.q_wrap += differ(q_in, q_raw);
                st.u_wrap += differ(u1, u_sum);
                st.u2_wrap += differ(u2, u2_sum);
                st.v_clip_max += count(over);
                st.v_clip_min += count(under);
            }
            _mm256_max_epi32(_mm256_min_epi32(v_sum, vmax), vmin)
        } else {
            _mm256_max_epi32(v_sum, vmin)
        };
        let r0 = if REFRACT { load(refc, at) } else { zero };
        let any = _mm256_or_si256(_mm256_or_si256(_mm256_or_si256(q_raw, u0), _mm256_or_si256(v0, v1)), r0);
        idle = _mm256_sub_epi32(idle, _mm256_cmpeq_epi32(any, zero));
        let v2 = if REFRACT { _mm256_andnot_si256(_mm256_cmpgt_epi32(r0, zero), v1) } else { v1 };
        let fire = _mm256_cmpgt_epi32(v2, load(vth, at));
        store(v, at, _mm256_andnot_si256(fire, v2));
        if REFRACT {
            let next = _mm256_blendv_epi8(r0, load(refract, at), fire);
            store(refc, at, _mm256_max_epi32(_mm256_sub_epi32(next, one), zero));
        }
        if DU::INPUT {
            store(u, at, u1);
        }
        store(spike_count, at, _mm256_sub_epi32(load(spike_count, at), fire));
        // The flags gather in `word` (bit `shift` on) and go out a word at a time.
        let bits = _mm256_movemask_ps(_mm256_castsi256_ps(fire)) as u32 as u64;
        word |= bits << shift;
        shift += 8;
        if shift >= 64 {
            words[word_at] |= word;
            word_at += 1;
            shift -= 64;
            word = if shift == 0 { 0 } else { bits >> (8 - shift) };
        }
    }
    if shift > 0 {
        words[word_at] |= word;
    }
    st.active = full as u32 - hsum(idle);
    if full < n {
        let t = kernel::<DU, DV, CHECKS, REFRACT>(k, p.range(full..n), s.range(full..n), &mut fired[..n - full]);
        pack_flags(fired, n - full, bit0 + full, words);
        st.add_activity(&t);
    }
    st
}
