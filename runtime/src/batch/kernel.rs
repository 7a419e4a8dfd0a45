//! The batched simulator's compartment update: LOIHI.md §4.2 over one segment of one lane,
//! branch-free in 32-bit integers so that it vectorizes, in copies specialized by what the
//! segment can do.
//!
//! The decay multiply `sign(x) · ((|x| · r) >> 12)` splits `|x|` at bit 12
//! (`(hi · r) + ((lo · r) >> 12)`, both products below 2^24), which is exact for the 24-bit
//! registers; wraps are shifts; every overflow counter is a vector sum.
//!
//! **Specialization.** [`Shape::of`] works out at load, from the program alone, what a
//! segment's registers can reach in any inference that starts from zero state:
//!
//! * a segment that no synapse reaches (its core has no input axons, or every synapse's
//!   target is elsewhere) never has synaptic input, so its `u` stays 0 ([`NoInput`]: `q`
//!   and `u` are not touched);
//! * the step's input is bounded by the summed magnitude of every synapse into the
//!   compartment times the deliveries its axon can get in one step; `u` by that bound over
//!   `1 − r_u / 4096` (the fixed point of the decay, by induction from 0); `u + bias` by
//!   that plus the largest bias a host write can set; `v` before clipping by the threshold
//!   plus that. When none of these reaches its register's limit and `vmin ≥ 0`, no wrap or
//!   clip can be counted and the copy without checks runs (`CHECKS = false`), whose
//!   arithmetic is then the same as the checked one's;
//! * with every refractory delay at most 1, the refractory counter stays 0
//!   (`REFRACT = false`).
//!
//! Debug builds assert those facts inside the unchecked copies, so a wrong bound fails the
//! tests instead of silently diverging from the reference.

#[cfg(target_arch = "x86_64")]
mod avx2;
#[cfg(target_arch = "x86_64")]
mod avx512;

use crate::counters::Counts;
use crate::lif;
use crate::sim::SegmentStats;
use crate::tables::{CoreTables, Segment};

/// The per-compartment parameters of one segment.
#[derive(Clone, Copy)]
pub(super) struct Params<'a> {
    pub r_u: &'a [i32],
    pub r_v: &'a [i32],
    pub vth: &'a [i32],
    pub refract: &'a [i32],
}

/// The registers of one segment of one lane, and each compartment's spike count.
pub(super) struct Registers<'a> {
    pub q: &'a mut [i32],
    pub u: &'a mut [i32],
    pub v: &'a mut [i32],
    pub refc: &'a mut [i32],
    pub bias: &'a [i32],
    pub spike_count: &'a mut [u32],
}

/// One segment's registers in every lane, and where each lane's fire flags and totals go:
/// lane `l`'s registers are `l * stride + at..l * stride + at + n` of each array, its fire
/// words `fired[l * word_stride + w0..l * word_stride + w1]` (the segment's core's words,
/// into which it ORs its flags from bit `bit0`), its totals `totals[l * tot_stride + tot_at]`
/// and its core's active updates and spikes, `active[l]` and `spikes[l]` (set by the core's
/// `first` segment, added to by the others: zeroing them per core and step took a call to
/// `memset` each).
pub(super) struct Lanes<'a> {
    /// Every lane's registers: the whole arrays.
    pub regs: Registers<'a>,
    pub stride: usize,
    pub at: usize,
    pub n: usize,
    pub fired: &'a mut [u64],
    pub word_stride: usize,
    pub w0: usize,
    pub w1: usize,
    pub bit0: usize,
    pub totals: &'a mut [Counts],
    pub tot_stride: usize,
    pub tot_at: usize,
    pub active: &'a mut [u32],
    pub spikes: &'a mut [u32],
    pub first: bool,
}

/// The arrays of one segment as a vector kernel's loop reads them (`avx2`, `avx512`): raw
/// pointers, taken by [`Ptrs::checked`] from slices whose lengths it checked.
#[cfg(target_arch = "x86_64")]
#[derive(Clone, Copy)]
pub(super) struct Ptrs {
    pub q: *mut i32,
    pub u: *mut i32,
    pub v: *mut i32,
    pub refc: *mut i32,
    pub bias: *const i32,
    pub spike_count: *mut u32,
    pub r_u: *const i32,
    pub r_v: *const i32,
    pub vth: *const i32,
    pub refract: *const i32,
    /// Lane 0's fire words of the core (`Lanes::w0` on).
    pub fired: *mut u64,
}

#[cfg(target_arch = "x86_64")]
impl Ptrs {
    /// The pointers of a segment of lanes `0..k` (`k ≥ 1`), after checking that every
    /// register array holds the last lane's `at + regs_span` values, every parameter array
    /// `params_span`, and the fire words every lane's: the pointers once for every lane
    /// (rebuilt per lane, they were copied to the stack each time: a fifth of a small
    /// segment's instructions).
    ///
    /// # Panics
    /// Where one does not.
    #[inline(always)]
    pub(super) fn checked(p: &Params<'_>, s: &mut Lanes<'_>, k: usize, regs_span: usize, params_span: usize) -> Ptrs {
        let end = (k - 1) * s.stride + s.at + regs_span;
        let words_end = (k - 1) * s.word_stride + s.w1;
        let r = &s.regs;
        assert!(
            [r.q.len(), r.u.len(), r.v.len(), r.refc.len(), r.bias.len(), r.spike_count.len()]
                .iter()
                .all(|&len| len >= end)
                && [p.r_u.len(), p.r_v.len(), p.vth.len(), p.refract.len()].iter().all(|&len| len >= params_span)
                && s.fired.len() >= words_end
                && s.w0 <= s.w1,
            "a segment's lanes reach past their arrays"
        );
        Ptrs {
            q: s.regs.q.as_mut_ptr(),
            u: s.regs.u.as_mut_ptr(),
            v: s.regs.v.as_mut_ptr(),
            refc: s.regs.refc.as_mut_ptr(),
            bias: s.regs.bias.as_ptr(),
            spike_count: s.regs.spike_count.as_mut_ptr(),
            r_u: p.r_u.as_ptr(),
            r_v: p.r_v.as_ptr(),
            vth: p.vth.as_ptr(),
            refract: p.refract.as_ptr(),
            fired: s.fired[s.w0..].as_mut_ptr(),
        }
    }
}

/// ORs `bits` into `words` from bit `at` on (bit `i` of `bits` to bit `at + i`). Whole
/// words only: a wider read of narrower stores just made stalls on store forwarding, and
/// the words are read back soon, by the step record and the delivery.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
pub(super) fn or_bits(words: &mut [u64], at: usize, bits: u64) {
    let (w, r) = (at / 64, at % 64);
    words[w] |= bits << r;
    if r > 0 && bits >> (64 - r) != 0 {
        words[w + 1] |= bits >> (64 - r);
    }
}

impl Lanes<'_> {
    /// Lane `l`'s registers and fire words.
    #[inline(always)]
    pub(super) fn lane(&mut self, l: usize) -> (Registers<'_>, &mut [u64]) {
        let r = l * self.stride + self.at..l * self.stride + self.at + self.n;
        let all = &mut self.regs;
        let regs = Registers {
            q: &mut all.q[r.clone()],
            u: &mut all.u[r.clone()],
            v: &mut all.v[r.clone()],
            refc: &mut all.refc[r.clone()],
            bias: &all.bias[r.clone()],
            spike_count: &mut all.spike_count[r],
        };
        let words = &mut self.fired[l * self.word_stride + self.w0..l * self.word_stride + self.w1];
        (regs, words)
    }

    /// Adds lane `l`'s step counts to its totals: the activity, and the overflows, which are
    /// rare, only when there are some (`cx_inactive` follows from `cx_active` at the end).
    #[inline(always)]
    pub(super) fn record(&mut self, l: usize, st: &SegmentStats) {
        let t = &mut self.totals[l * self.tot_stride + self.tot_at];
        t.cx_active += u64::from(st.active);
        if (st.q_wrap | st.u_wrap | st.u2_wrap | st.v_clip_max | st.v_clip_min) != 0 {
            st.add_overflows_to(&mut t.overflows);
        }
        if self.first {
            (self.active[l], self.spikes[l]) = (st.active, st.spikes);
        } else {
            self.active[l] += st.active;
            self.spikes[l] += st.spikes;
        }
    }
}

impl<'a> Params<'a> {
    /// Compartments `r` of these.
    pub fn range(&self, r: std::ops::Range<usize>) -> Params<'a> {
        Params {
            r_u: &self.r_u[r.clone()],
            r_v: &self.r_v[r.clone()],
            vth: &self.vth[r.clone()],
            refract: &self.refract[r],
        }
    }
}

/// What the update of one segment needs to know beyond its parameters: the decays, whether
/// checks can fire and whether compartments can be refractory.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) struct Shape {
    pub du: DecayKind,
    pub dv: DecayKind,
    pub checks: bool,
    /// With checks: whether `q`, `u` or `u + bias` can wrap at all (otherwise only `v` can
    /// clip, and the vector kernel tests only that).
    pub wraps: bool,
    pub refract: bool,
}

/// The largest bias magnitude a host write can set (LOIHI.md §4.4: a 13-bit mantissa at
/// exponent 7, clamped; one more than the mantissa's top for the negative side).
const HOST_BIAS_MAX: i64 = (lif::BIAS_MANT_MAX + 1) << lif::BIAS_EXP_MAX;

impl Shape {
    /// The shape of segment `seg` of core `t` (its input bound is the tables' `q_bound`).
    pub fn of(t: &CoreTables, seg: &Segment) -> Shape {
        let r = seg.start..seg.end;
        let q_max = t.q_bound[r.clone()].iter().copied().max().unwrap_or(0);
        // No synapse of the core reaches the segment (the core has no input axons, or its
        // synapses go elsewhere, as to a compiled actor's hidden layers beside its encoder).
        let input = !t.rows.is_empty() && q_max > 0;
        let du = if input { DecayKind::of(&t.r_u[r.clone()]) } else { DecayKind::NoInput };
        let dv = DecayKind::of(&t.r_v[r.clone()]);
        let refract = t.refract[r.clone()].iter().any(|&d| d > 1);
        let r_u_max = t.r_u[r.clone()].iter().copied().max().unwrap_or(0).clamp(0, 4095);
        let den = 4096 - i64::from(r_u_max);
        let u_max = (q_max * 4096 + den - 1) / den;
        let bias_max = t.bias[r.clone()].iter().map(|&b| i64::from(b).abs()).max().unwrap_or(0).max(HOST_BIAS_MAX);
        let vth_max = t.vth[r].iter().copied().max().unwrap_or(0).max(0);
        let q_limit = (1i64 << lif::Q_BITS) - 1;
        let u_limit = (1i64 << lif::U_BITS) - 1;
        let wraps = q_max > q_limit || u_max > u_limit || u_max + bias_max > u_limit;
        let checks = wraps || i64::from(vth_max) + u_max + bias_max > i64::from(t.vmax) || t.vmin < 0;
        Shape { du, dv, checks, wraps, refract }
    }

    /// The update of one segment of one lane on the copy this shape selects.
    #[inline(always)]
    /// Fire flags go to `words` from bit `bit0`; `fired` is scratch of at least the segment's
    /// length rounded up to 8. `VECTOR` selects the kernel: the intrinsics kernel of 8
    /// (AVX2) or 16 (AVX-512) compartments per vector, or with 0 the portable one. Only the
    /// copy of the step loop compiled with a kernel's features passes its width, and that copy
    /// runs only where the CPU has them.
    #[allow(clippy::too_many_arguments)] // the kernel's inputs, passed through
    pub fn update<const VECTOR: usize>(
        self,
        vmin: i32,
        vmax: i32,
        p: Params<'_>,
        s: &mut Lanes<'_>,
        k: usize,
        fired: &mut [u8],
    ) {
        use DecayKind as D;
        macro_rules! flags {
            ($du:expr, $dv:expr) => {{
                let c = Consts { du: $du, dv: $dv, vmin, vmax, wraps: self.wraps };
                match (self.checks, self.refract) {
                    (true, true) => run::<_, _, true, true, VECTOR>(c, p, s, k, fired),
                    (true, false) => run::<_, _, true, false, VECTOR>(c, p, s, k, fired),
                    (false, true) => run::<_, _, false, true, VECTOR>(c, p, s, k, fired),
                    (false, false) => run::<_, _, false, false, VECTOR>(c, p, s, k, fired),
                }
            }};
        }
        // One copy per pair of decay kinds (LOIHI.md §4.3: decay_u = 4095 drops the current,
        // decay_v = 0 keeps the voltage; those are the compiler's rate neurons).
        match (self.du, self.dv) {
            (D::NoInput, D::Keep) => flags!(NoInput, Keep),
            (D::NoInput, D::Uniform(b)) => flags!(NoInput, Uniform(b)),
            (D::NoInput, _) => flags!(NoInput, PerCx),
            (D::Zero, D::Keep) => flags!(Zero, Keep),
            (D::Zero, D::Uniform(b)) => flags!(Zero, Uniform(b)),
            (D::Zero, _) => flags!(Zero, PerCx),
            (D::Uniform(a), D::Keep) => flags!(Uniform(a), Keep),
            (D::Uniform(a), D::Uniform(b)) => flags!(Uniform(a), Uniform(b)),
            _ => flags!(PerCx, PerCx),
        }
    }
}

/// One segment of lanes `0..k` on the intrinsics kernel of `VECTOR` compartments per vector
/// (8 or 16), or with 0 on the portable one: the copy is chosen once per segment and step,
/// and the lanes run inside it.
#[inline(always)]
fn run<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool, const VECTOR: usize>(
    c: Consts<DU, DV>,
    p: Params<'_>,
    s: &mut Lanes<'_>,
    k: usize,
    fired: &mut [u8],
) {
    #[cfg(target_arch = "x86_64")]
    if VECTOR == 16 {
        #[allow(unsafe_code)]
        // SAFETY: `VECTOR` is 16 only in the AVX-512 copy of the step loop, which runs only
        // when `is_x86_feature_detected!` said the CPU has AVX-512 F, BW, VL and DQ, AVX2,
        // POPCNT and BMI1 (`Isa::available`), all `lanes16` enables.
        unsafe {
            if CHECKS && c.vmin < 0 {
                avx512::lanes16::<DU, DV, CHECKS, REFRACT, true>(c, p, s, k)
            } else {
                avx512::lanes16::<DU, DV, CHECKS, REFRACT, false>(c, p, s, k)
            }
        };
        return;
    }
    #[cfg(target_arch = "x86_64")]
    if VECTOR == 8 {
        #[allow(unsafe_code)]
        // SAFETY: `VECTOR` is 8 only in the AVX2 copy of the step loop, which runs only when
        // `is_x86_feature_detected!` said the CPU has AVX2, POPCNT and BMI1 (`Isa::available`),
        // all `lanes8` enables.
        unsafe {
            // Without checks, vmin ≥ 0 (`Shape::of`).
            if CHECKS && c.vmin < 0 {
                avx2::lanes8::<DU, DV, CHECKS, REFRACT, true>(c, p, s, k)
            } else {
                avx2::lanes8::<DU, DV, CHECKS, REFRACT, false>(c, p, s, k)
            }
        };
        return;
    }
    let bit0 = s.bit0;
    for l in 0..k {
        let (regs, words) = s.lane(l);
        let st = portable::<DU, DV, CHECKS, REFRACT>(c, p, regs, fired, words, bit0);
        s.record(l, &st);
    }
}

/// One segment of one lane on the portable kernel, its flags packed into `words`.
#[inline(always)]
fn portable<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool>(
    c: Consts<DU, DV>,
    p: Params<'_>,
    regs: Registers<'_>,
    fired: &mut [u8],
    words: &mut [u64],
    bit0: usize,
) -> SegmentStats {
    let n = regs.v.len();
    let mut st = kernel::<DU, DV, CHECKS, REFRACT>(c, p, regs, &mut fired[..n]);
    st.spikes = fired[..n].iter().map(|&f| u32::from(f)).sum();
    pack_flags(fired, n, bit0, words);
    st
}

/// ORs the fire flags of one segment (`flags[..n]`, one byte each, of the segment starting at
/// compartment `start` of its core) into the core's bit words. Eight bytes of 0/1 become
/// eight bits by one multiply: byte `i` lands on bit `56 + i` and no partial sums carry.
#[inline(always)]
pub(super) fn pack_flags(flags: &mut [u8], n: usize, start: usize, words: &mut [u64]) {
    let padded = n.div_ceil(8) * 8;
    flags[n..padded].fill(0);
    for (j, chunk) in flags[..padded].chunks_exact(8).enumerate() {
        let bytes = u64::from_le_bytes(chunk.try_into().expect("eight bytes"));
        if bytes == 0 {
            continue;
        }
        let bits = bytes.wrapping_mul(0x0102_0408_1020_4080) >> 56;
        let p = start + 8 * j;
        words[p / 64] |= bits << (p % 64);
        if p % 64 > 56 {
            words[p / 64 + 1] |= bits >> (64 - p % 64);
        }
    }
}

/// `sign(x) · ((|x| · r) >> 12)` in 32 bits, exact for `|x| ≤ 2^23` and `0 ≤ r ≤ 4096`:
/// with `|x| = hi · 4096 + lo`, `(|x| · r) >> 12 = hi · r + ((lo · r) >> 12)`, and both
/// products stay below 2^24 (`lif::sdiv12` computes the same in 64 bits).
#[inline(always)]
pub(super) fn sdiv12(x: i32, r: i32) -> i32 {
    let a = x.wrapping_abs();
    let m = (a >> 12) * r + (((a & 4095) * r) >> 12);
    let sign = x >> 31;
    (m ^ sign) - sign
}

/// Two's-complement wrap into `bits` bits plus sign (`lif::wrap_signed` in 32 bits).
#[inline(always)]
pub(super) fn wrap(x: i32, bits: u32) -> i32 {
    let shift = 31 - bits;
    (x << shift) >> shift
}

/// The parameters of a kernel copy that do not vary by compartment.
#[derive(Clone, Copy)]
pub(super) struct Consts<DU, DV> {
    du: DU,
    dv: DV,
    vmin: i32,
    vmax: i32,
    /// Whether `q`, `u` or `u + bias` can wrap (`Shape::wraps`).
    wraps: bool,
}

/// LOIHI.md §4.2 over one segment of one lane. Adds each compartment's spike to its spike
/// count and writes its fire flag (0 or 1) to `fired`; returns the segment's counts of
/// activity and overflows. One loop over the segment, which LLVM vectorizes (a fixed-size
/// inner block of eight did not, with the flags packed in the loop).
#[inline(always)]
fn kernel<DU: Decay, DV: Decay, const CHECKS: bool, const REFRACT: bool>(
    k: Consts<DU, DV>,
    p: Params<'_>,
    s: Registers<'_>,
    fired: &mut [u8],
) -> SegmentStats {
    let n = s.v.len();
    let (r_u, r_v, vth, refract) = (&p.r_u[..n], &p.r_v[..n], &p.vth[..n], &p.refract[..n]);
    let (q, u, v, refc, bias) = (&mut s.q[..n], &mut s.u[..n], s.v, &mut s.refc[..n], &s.bias[..n]);
    let (spike_count, fired) = (&mut s.spike_count[..n], &mut fired[..n]);
    let (du, dv, vmin, vmax) = (k.du, k.dv, k.vmin, k.vmax);
    let neg_vmin = u32::from(vmin < 0);
    let (mut active, mut q_wrap, mut u_wrap, mut u2_wrap, mut clip_max, mut clip_min) = (0u32, 0u32, 0, 0, 0, 0);
    for i in 0..n {
        let q_raw = if DU::INPUT {
            let x = q[i];
            q[i] = 0;
            x
        } else {
            0
        };
        let q_in = if CHECKS { wrap(q_raw, lif::Q_BITS) } else { q_raw };
        let u0 = if DU::INPUT { u[i] } else { 0 };
        let u_sum = du.apply(u0, r_u[i]) + q_in;
        let u1 = if CHECKS { wrap(u_sum, lif::U_BITS) } else { u_sum };
        let u2_sum = u1 + bias[i];
        let u2 = if CHECKS { wrap(u2_sum, lif::U_BITS) } else { u2_sum };
        let v0 = v[i];
        let v_sum = dv.apply(v0, r_v[i]) + u2;
        let v1 = if CHECKS {
            q_wrap += u32::from(q_in != q_raw);
            u_wrap += u32::from(u1 != u_sum);
            u2_wrap += u32::from(u2 != u2_sum);
            clip_max += u32::from(v_sum > vmax);
            clip_min += u32::from(v_sum < vmin) & neg_vmin;
            v_sum.min(vmax).max(vmin)
        } else {
            debug_assert!(
                wrap(q_raw, lif::Q_BITS) == q_raw
                    && wrap(u_sum, lif::U_BITS) == u_sum
                    && wrap(u2_sum, lif::U_BITS) == u2_sum
                    && v_sum <= vmax,
                "a segment proved free of overflows overflowed (q {q_raw}, u {u_sum}, u + bias {u2_sum}, v {v_sum})"
            );
            v_sum.max(vmin)
        };
        let r0 = if REFRACT { refc[i] } else { 0 };
        active += u32::from((q_raw | u0 | v0 | v1 | r0) != 0);
        // Selects as masks, and every store unconditional: a conditional store compiles to
        // masked stores, which cost several times a plain one on some CPUs (AMD Zen).
        let v2 = if REFRACT { v1 & !-i32::from(r0 > 0) } else { v1 };
        let fire = v2 > vth[i];
        let f = -i32::from(fire);
        v[i] = v2 & !f;
        if REFRACT {
            refc[i] = ((refract[i] & f) | (r0 & !f)).wrapping_sub(1).max(0);
        } else {
            debug_assert!(refc[i] == 0 && refract[i] <= 1, "a segment proved free of refractory periods has one");
        }
        if DU::INPUT {
            u[i] = u1;
        }
        spike_count[i] += u32::from(fire);
        fired[i] = u8::from(fire);
    }
    let mut st = SegmentStats::default();
    (st.active, st.q_wrap, st.u_wrap, st.u2_wrap, st.v_clip_max, st.v_clip_min) =
        (active, q_wrap, u_wrap, u2_wrap, clip_max, clip_min);
    st
}

/// How a segment's compartments decay one register: the factor `r` of `sdiv12(x, r)`.
#[derive(Clone, Copy, Debug, PartialEq)]
pub(super) enum DecayKind {
    /// The core has no input axons: `q` and `u` stay 0 whatever the decay.
    NoInput,
    /// `r = 0` for every compartment: nothing is kept (`decay_u = 4095`).
    Zero,
    /// `r = 4096` for every compartment: everything is kept (`decay_v = 0`).
    Keep,
    /// One `r` for every compartment.
    Uniform(i32),
    /// Compartments differ.
    PerCx,
}

impl DecayKind {
    pub(super) fn of(r: &[i32]) -> DecayKind {
        match r.first() {
            Some(&first) if r.iter().all(|&x| x == first) => match first {
                0 => DecayKind::Zero,
                4096 => DecayKind::Keep,
                r => DecayKind::Uniform(r),
            },
            _ => DecayKind::PerCx,
        }
    }
}

/// A decay as the kernel applies it: `apply(x, r)` equals `sdiv12(x, r)` for the `r` of the
/// compartment, whose kind the implementation was chosen by. `INPUT` is false only for
/// [`NoInput`], whose `u` is never read.
pub(super) trait Decay: Copy {
    const INPUT: bool = true;
    /// What the decay does, for the vector kernels.
    const KIND: Kind = Kind::Mul;
    fn apply(self, x: i32, r: i32) -> i32;
    /// The one factor of every compartment, if there is one.
    fn factor(self) -> Option<i32> {
        None
    }
}

/// What a decay does to its register: nothing is kept, everything is, or a multiply.
#[derive(Clone, Copy, PartialEq, Eq)]
pub(super) enum Kind {
    Zero,
    Keep,
    Mul,
}

#[derive(Clone, Copy)]
pub(super) struct NoInput;
#[derive(Clone, Copy)]
pub(super) struct Zero;
#[derive(Clone, Copy)]
pub(super) struct Keep;
#[derive(Clone, Copy)]
pub(super) struct Uniform(pub i32);
#[derive(Clone, Copy)]
pub(super) struct PerCx;

impl Decay for NoInput {
    const INPUT: bool = false;
    const KIND: Kind = Kind::Zero;
    #[inline(always)]
    fn apply(self, _: i32, _: i32) -> i32 {
        0
    }
}

impl Decay for Zero {
    const KIND: Kind = Kind::Zero;
    #[inline(always)]
    fn apply(self, _: i32, _: i32) -> i32 {
        0
    }
}

impl Decay for Keep {
    const KIND: Kind = Kind::Keep;
    #[inline(always)]
    fn apply(self, x: i32, _: i32) -> i32 {
        x
    }
}

impl Decay for Uniform {
    #[inline(always)]
    fn apply(self, x: i32, _: i32) -> i32 {
        sdiv12(x, self.0)
    }

    fn factor(self) -> Option<i32> {
        Some(self.0)
    }
}

impl Decay for PerCx {
    #[inline(always)]
    fn apply(self, x: i32, r: i32) -> i32 {
        sdiv12(x, r)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The AVX2 and AVX-512 kernels (each where the CPU has it) against the portable one on
    /// random registers across their whole ranges (inputs that wrap `q`, `u` and `u + bias`
    /// alone or together, voltages at both clips, refractory counters), on segments of 1 to
    /// 40 compartments (a masked vector at the end of those that do not fill their last one)
    /// that start anywhere in their core's first fire word: registers, fire flags and counts
    /// must agree, and the 8 compartments past the segment must be left as they were.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_vector_kernels_equal_the_portable_one_on_random_registers() {
        use crate::batch::Isa;
        let available = Isa::available();
        for (width, isa) in [(8, Isa::Avx2), (16, Isa::Avx512)] {
            if available.contains(&isa) {
                check_vector_kernel(width);
            }
        }
    }

    /// [`the_vector_kernels_equal_the_portable_one_on_random_registers`] for the kernel of
    /// `width` compartments per vector.
    #[cfg(target_arch = "x86_64")]
    fn check_vector_kernel(width: usize) {
        use rand::{RngExt, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let (mut odd, mut tails) = (0, 0);
        for trial in 0..4000 {
            let n = rng.random_range(1..=40);
            // Where the segment starts in its core's fire words (anywhere in the first word,
            // so that its flags may run on into the second).
            let bit0 = rng.random_range(0..64);
            // The segment, then 8 compartments of whatever follows it.
            let m = n + 8;
            let reg = |rng: &mut rand_chacha::ChaCha8Rng, bits: u32| {
                let wide: bool = rng.random_bool(0.3);
                if wide {
                    rng.random_range(-(1 << bits)..(1 << bits))
                } else {
                    rng.random_range(-(1 << (bits - 3))..(1 << (bits - 3)))
                }
            };
            let vmin = if rng.random_bool(0.5) { 0 } else { rng.random_range(-(1 << 23) + 1..=0) };
            let vmax = if rng.random_bool(0.5) { (1 << 23) - 1 } else { rng.random_range(1..(1 << 23)) };
            let q: Vec<i32> =
                (0..m).map(|_| if rng.random_bool(0.2) { rng.random() } else { reg(&mut rng, 22) }).collect();
            let u: Vec<i32> = (0..m).map(|_| reg(&mut rng, 23)).collect();
            let v: Vec<i32> = (0..m).map(|_| rng.random_range(vmin..=vmax)).collect();
            let refc: Vec<i32> = (0..m).map(|_| rng.random_range(0..3)).collect();
            let bias: Vec<i32> = (0..m).map(|_| reg(&mut rng, 23)).collect();
            let sc: Vec<u32> = (0..m).map(|_| rng.random_range(0..100)).collect();
            let r_u: Vec<i32> = (0..m).map(|_| rng.random_range(0..=4096)).collect();
            let r_v: Vec<i32> = (0..m).map(|_| rng.random_range(0..=4096)).collect();
            let vth: Vec<i32> = (0..m).map(|_| rng.random_range(0..(1 << 23))).collect();
            let refract: Vec<i32> = (0..m).map(|_| rng.random_range(0..4)).collect();
            // Some compartments at rest (all registers and the bias 0: inactive, if nothing
            // arrives), in the segment and past it.
            let (mut q, mut u, mut v, mut refc, mut bias) = (q, u, v, refc, bias);
            for i in 0..m {
                if rng.random_bool(0.3) {
                    (q[i], u[i], v[i], refc[i], bias[i]) = (0, 0, 0, 0, 0);
                }
            }
            let p = Params { r_u: &r_u, r_v: &r_v, vth: &vth, refract: &refract };
            let c = Consts { du: PerCx, dv: PerCx, vmin, vmax, wraps: true };
            // The portable kernel on one copy of the segment.
            let (mut q1, mut u1, mut v1, mut refc1, mut sc1) =
                (q[..n].to_vec(), u[..n].to_vec(), v[..n].to_vec(), refc[..n].to_vec(), sc[..n].to_vec());
            let mut fired1 = vec![0u8; n];
            let regs = Registers {
                q: &mut q1,
                u: &mut u1,
                v: &mut v1,
                refc: &mut refc1,
                bias: &bias[..n],
                spike_count: &mut sc1,
            };
            let st = kernel::<PerCx, PerCx, true, true>(c, p, regs, &mut fired1);
            // The vector one on the whole, as one lane of a segment.
            let (mut q2, mut u2, mut v2, mut refc2, mut sc2) =
                (q.clone(), u.clone(), v.clone(), refc.clone(), sc.clone());
            let (mut words, mut totals, mut active, mut spikes) =
                (vec![0u64; 2], vec![Counts::default()], vec![0u32], vec![0u32]);
            let mut lanes = Lanes {
                regs: Registers {
                    q: &mut q2,
                    u: &mut u2,
                    v: &mut v2,
                    refc: &mut refc2,
                    bias: &bias,
                    spike_count: &mut sc2,
                },
                stride: m,
                at: 0,
                n,
                fired: &mut words,
                word_stride: 1,
                w0: 0,
                w1: 2,
                bit0,
                totals: &mut totals,
                tot_stride: 1,
                tot_at: 0,
                active: &mut active,
                spikes: &mut spikes,
                first: true,
            };
            #[allow(unsafe_code)]
            // SAFETY: the CPU has the features of the kernel of this width (the caller checked
            // `Isa::available`).
            unsafe {
                match (width, vmin < 0) {
                    (8, true) => avx2::lanes8::<PerCx, PerCx, true, true, true>(c, p, &mut lanes, 1),
                    (8, false) => avx2::lanes8::<PerCx, PerCx, true, true, false>(c, p, &mut lanes, 1),
                    (_, true) => avx512::lanes16::<PerCx, PerCx, true, true, true>(c, p, &mut lanes, 1),
                    (_, false) => avx512::lanes16::<PerCx, PerCx, true, true, false>(c, p, &mut lanes, 1),
                }
            };
            let bits = u128::from(words[0]) | (u128::from(words[1]) << 64);
            let flags: Vec<u8> = (0..n).map(|i| ((bits >> (bit0 + i)) & 1) as u8).collect();
            assert_eq!(bits & ((1 << bit0) - 1), 0, "width {width} trial {trial}: flags before the segment");
            assert_eq!(bits >> (bit0 + n), 0, "width {width} trial {trial}: flags past the segment");
            assert_eq!(
                (&q1[..], &u1[..], &v1[..], &refc1[..], &sc1[..], &fired1[..]),
                (&q2[..n], &u2[..n], &v2[..n], &refc2[..n], &sc2[..n], &flags[..]),
                "width {width} trial {trial}"
            );
            assert_eq!(
                (&q[n..], &u[n..], &v[n..], &refc[n..], &sc[n..]),
                (&q2[n..], &u2[n..], &v2[n..], &refc2[n..], &sc2[n..]),
                "width {width} trial {trial}: past the segment"
            );
            let mut o = crate::counters::Overflows::default();
            st.add_overflows_to(&mut o);
            assert_eq!(totals[0].overflows, o, "width {width} trial {trial}: overflow counts");
            assert_eq!(
                (totals[0].cx_active, active[0]),
                (u64::from(st.active), st.active),
                "width {width} trial {trial}: activity"
            );
            let fired_n = fired1.iter().map(|&f| u32::from(f)).sum::<u32>();
            assert_eq!(spikes[0], fired_n, "width {width} trial {trial}: spikes");
            odd += usize::from(o.total() > 0);
            tails += usize::from(n % width != 0);
        }
        assert!(odd > 300 && tails > 2000, "width {width}: only {odd} trials overflowed, {tails} had a tail");
    }

    #[test]
    fn the_32_bit_decay_equals_the_64_bit_one_at_every_corner() {
        let xs = [0, 1, -1, 4095, -4095, 4096, -4096, 4097, (1 << 23) - 1, -(1 << 23), 12_800, -12_800, 777_777];
        for &x in &xs {
            for r in [0, 1, 2, 1024, 3072, 3686, 4094, 4095, 4096] {
                assert_eq!(i64::from(sdiv12(x, r)), crate::lif::sdiv12(i64::from(x), i64::from(r)), "x {x} r {r}");
            }
        }
    }

    #[test]
    fn each_decay_kind_equals_the_64_bit_decay() {
        for x in [0, 1, -1, 4095, -4096, (1 << 23) - 1, -(1 << 23), 12_800, -777_777] {
            let exact = |r: i32| crate::lif::sdiv12(i64::from(x), i64::from(r));
            assert_eq!(i64::from(Zero.apply(x, 0)), exact(0), "x {x}");
            assert_eq!(i64::from(Keep.apply(x, 4096)), exact(4096), "x {x}");
            assert_eq!(i64::from(Uniform(3686).apply(x, 3686)), exact(3686), "x {x}");
            assert_eq!(i64::from(PerCx.apply(x, 1024)), exact(1024), "x {x}");
        }
        assert_eq!(DecayKind::of(&[0, 0]), DecayKind::Zero);
        assert_eq!(DecayKind::of(&[4096]), DecayKind::Keep);
        assert_eq!(DecayKind::of(&[3072, 3072]), DecayKind::Uniform(3072));
        assert_eq!(DecayKind::of(&[0, 4096]), DecayKind::PerCx);
    }

    #[test]
    fn the_32_bit_wrap_equals_the_64_bit_one() {
        for x in [0, 1, -1, (1 << 21) - 1, 1 << 21, -(1 << 21), -(1 << 21) - 1, 1 << 23, -(1 << 23) - 1, 3 << 22] {
            for bits in [21, 23] {
                assert_eq!(i64::from(wrap(x, bits)), crate::lif::wrap_signed(i64::from(x), bits), "x {x} bits {bits}");
            }
        }
    }
}
