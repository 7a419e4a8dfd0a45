//! Register corner cases of the simulator's compartment update (LOIHI.md §4): the 21-bit `q`
//! wrap, the 24-bit `u` wrap at exactly ±2^23, the `u + bias` wrap, the voltage clamps at
//! `vmax`, at `vmin = 0` and at a negative `vmin`, negative weight exponents, bias exponents
//! and refractory delays. Each case checks the simulator against a direct transcription of
//! the §4.2 pseudo-code and checks the overflow counters.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::program::{CompartmentRef, CxProfile};
use s2act_runtime::synth::{Neurons, single_compartment};
use s2act_runtime::{Overflows, Simulator, lif};

const CX: CompartmentRef = CompartmentRef { core: 0, compartment: 0 };

/// LOIHI.md §4.2, one compartment, written as plainly as possible.
struct Reference {
    n: Neurons,
    bias: i64,
    u: i64,
    v: i64,
    refc: u8,
    overflows: Overflows,
}

impl Reference {
    fn new(n: Neurons, bias: i64) -> Reference {
        Reference { n, bias, u: 0, v: 0, refc: 0, overflows: Overflows::default() }
    }

    fn wrap(x: i64, bits: u32) -> i64 {
        let m = 1i64 << bits;
        (x + m).rem_euclid(2 * m) - m
    }

    fn sdiv12(x: i64, r: i64) -> i64 {
        x.signum() * ((x.abs() * r) / 4096)
    }

    /// One step with synaptic input `q`; returns whether it spiked.
    fn step(&mut self, q: i64) -> bool {
        let o = &mut self.overflows;
        let qw = Self::wrap(q, 21);
        o.q_wrap += u64::from(qw != q);
        let u = Self::sdiv12(self.u, 4096 - (i64::from(self.n.profile.decay_u) + 1)) + qw;
        self.u = Self::wrap(u, 23);
        o.u_wrap += u64::from(self.u != u);
        let u2 = Self::wrap(self.u + self.bias, 23);
        o.u2_wrap += u64::from(u2 != self.u + self.bias);
        let (vmin, vmax) = (i64::from(lif::vmin(self.n.neg_vm_limit)), i64::from(lif::vmax(self.n.pos_vm_limit)));
        let v = Self::sdiv12(self.v, 4096 - i64::from(self.n.profile.decay_v)) + u2;
        o.v_clip_max += u64::from(v > vmax);
        o.v_clip_min += u64::from(v < vmin && vmin < 0);
        self.v = v.clamp(vmin, vmax);
        if self.refc > 0 {
            self.v = 0;
        }
        let spiked = self.v > i64::from(self.n.vth_mant) * 64;
        if spiked {
            self.v = 0;
            self.refc = self.n.profile.refract_delay;
        }
        self.refc = self.refc.saturating_sub(1);
        spiked
    }
}

/// A case: neurons, bias, the axons' `(mant, exp)` and which axons fire before each step.
struct Case {
    neurons: Neurons,
    bias: (i32, u8),
    axons: Vec<(i16, i8)>,
    schedule: Vec<Vec<usize>>,
}

/// What a case produced: per step `(u, v, spiked)`, and the overflow counts.
struct Run {
    trace: Vec<(i64, i64, bool)>,
    overflows: Overflows,
}

fn simulate(case: &Case) -> Run {
    let program = single_compartment(case.neurons, case.bias.0, case.bias.1, &case.axons);
    let mut sim = Simulator::new(&program).expect("a valid program");
    let mut trace = Vec::new();
    for fired in case.schedule.iter().chain(std::iter::once(&vec![])) {
        for &a in fired {
            sim.inject_spike(0, a as u32).unwrap();
        }
        sim.step();
        let spiked = sim.fired().next().is_some();
        trace.push((i64::from(sim.current(CX).unwrap()), i64::from(sim.voltage(CX).unwrap()), spiked));
    }
    Run { trace, overflows: sim.counters().total.overflows }
}

/// The reference: host spikes injected before step t arrive at step t + 1.
fn reference(case: &Case) -> Run {
    let mut r = Reference::new(case.neurons, i64::from(lif::bias(case.bias.0, case.bias.1)));
    let mut pending = 0i64;
    let mut trace = Vec::new();
    for fired in case.schedule.iter().chain(std::iter::once(&vec![])) {
        let spiked = r.step(pending);
        trace.push((r.u, r.v, spiked));
        pending = fired.iter().map(|&a| i64::from(lif::effective_weight(case.axons[a].0, case.axons[a].1))).sum();
    }
    Run { trace, overflows: r.overflows }
}

/// Runs both and requires identical traces and counts.
fn check(case: &Case) -> Run {
    let (sim, reference) = (simulate(case), reference(case));
    assert_eq!(sim.trace, reference.trace, "trace differs from the §4.2 reference");
    assert_eq!(sim.overflows, reference.overflows, "overflow counts differ from the reference");
    sim
}

fn integrator(decay_u: u16, decay_v: u16) -> Neurons {
    Neurons {
        vth_mant: 131_071,
        profile: CxProfile { decay_u, decay_v, refract_delay: 1 },
        neg_vm_limit: 23,
        pos_vm_limit: 7,
    }
}

/// Axons with weights `sign · 64 · 2^i`, `i = 1..=14`, using all 8 synapse formats, so that
/// any multiple of 128 below 2^21 is one step's input of some subset.
fn binary_axons(sign: i16) -> Vec<(i16, i8)> {
    (1..=14)
        .map(|i: i32| match i {
            1..=6 => (2 * sign, (i - 1) as i8),
            7..=13 => ((1 << (i - 6)) * sign, 6),
            _ => (128 * sign, 7),
        })
        .collect()
}

/// The axons of `binary_axons` whose weights sum to `q` (a multiple of 128).
fn subset(q: i64) -> Vec<usize> {
    assert_eq!(q % 128, 0);
    (1..=14).filter(|i| (q / 64) >> i & 1 == 1).map(|i| i - 1).collect()
}

/// A schedule that drives `u` (decay_u = 511, factor 7/8) through multiples of 4096 up to
/// `4096 · m_end` and then adds `last` in one more step.
fn climb(m_end: i64, last: i64) -> Vec<Vec<usize>> {
    let mut schedule = Vec::new();
    let mut m = 0i64;
    while m < m_end {
        // u' = 7u/8 + q with u = 4096 m is a multiple of 4096 iff q / 512 ≡ m (mod 8).
        let max = (8 * m_end - 7 * m).min(4095);
        let a = (0..=max).rev().find(|a| (a - m).rem_euclid(8) == 0).unwrap();
        schedule.push(subset(512 * a));
        m = (7 * m + a) / 8;
    }
    assert_eq!(m, m_end);
    schedule.push(subset(last));
    schedule
}

#[test]
fn q_wraps_at_21_bits_plus_sign() {
    let case = Case {
        neurons: integrator(4095, 4095),
        bias: (0, 0),
        axons: vec![(254, 7), (254, 7)],
        schedule: vec![vec![0, 1]],
    };
    let run = check(&case);
    // 2 · 254 · 2^13 = 4,161,536 ≥ 2^21 wraps to 4,161,536 − 2^22 = −32,768 (u = q here).
    assert_eq!(run.trace[1].0, -32_768);
    assert_eq!(run.overflows.q_wrap, 1);
    let one = Case { axons: vec![(254, 7)], schedule: vec![vec![0]], ..case };
    assert_eq!(check(&one).overflows.q_wrap, 0, "254 · 2^13 = 2,080,768 < 2^21 does not wrap");
}

#[test]
fn u_wraps_at_exactly_plus_2_pow_23_but_holds_minus_2_pow_23() {
    // 7/8 · 4096 · 1792 + 1,966,080 = 2^23 exactly.
    let up =
        Case { neurons: integrator(511, 4095), bias: (0, 0), axons: binary_axons(1), schedule: climb(1792, 1_966_080) };
    let run = check(&up);
    let last = run.trace.len() - 1;
    assert_eq!(run.trace[last - 1].0, 4096 * 1792);
    assert_eq!(run.trace[last].0, -(1 << 23), "2^23 wraps to -2^23");
    assert_eq!(run.overflows.u_wrap, 1);

    let down = Case { axons: binary_axons(-1), ..up };
    let run = check(&down);
    assert_eq!(run.trace[run.trace.len() - 1].0, -(1 << 23), "-2^23 is representable");
    assert_eq!(run.overflows.u_wrap, 0);
}

#[test]
fn u_plus_bias_wraps_at_24_bits() {
    // u climbs to 4096 · 2040 = 8,355,840; + 524,160 crosses 2^23.
    let case =
        Case { neurons: integrator(511, 4095), bias: (4095, 7), axons: binary_axons(1), schedule: climb(2040, 0) };
    let run = check(&case);
    assert!(run.overflows.u2_wrap > 0, "{:?}", run.overflows);
    assert_eq!(run.overflows.u_wrap, 0);
}

#[test]
fn v_clamps_at_vmax_and_at_vmin() {
    let mut n = integrator(4095, 0);
    n.pos_vm_limit = 0;
    let at_vmax = Case { neurons: n, bias: (1000, 0), axons: vec![], schedule: vec![vec![]; 5] };
    let run = check(&at_vmax);
    assert!(run.trace[1..].iter().all(|&(_, v, _)| v == 511), "vmax = 2^9 - 1");
    assert_eq!(run.overflows.v_clip_max, 6, "every step clips, the first included");

    let mut relu = integrator(4095, 0);
    relu.neg_vm_limit = 0;
    let at_zero = Case { neurons: relu, bias: (-1000, 0), axons: vec![], schedule: vec![vec![]; 5] };
    let run = check(&at_zero);
    assert!(run.trace.iter().all(|&(_, v, _)| v == 0));
    assert_eq!(run.overflows.v_clip_min, 0, "clipping at vmin = 0 is rectification, not an overflow");

    let mut signed = integrator(4095, 0);
    signed.neg_vm_limit = 4;
    let at_vmin = Case { neurons: signed, bias: (-1000, 0), axons: vec![], schedule: vec![vec![]; 5] };
    let run = check(&at_vmin);
    assert!(run.trace.iter().all(|&(_, v, _)| v == -15), "vmin = -2^4 + 1");
    assert_eq!(run.overflows.v_clip_min, 6);
}

#[test]
fn negative_weight_exponents_deliver_exact_weights() {
    let case = Case {
        neurons: integrator(4095, 0),
        bias: (0, 0),
        axons: vec![(128, -7), (-128, -7), (64, -6), (2, -1), (-256, -7), (-4, -2)],
        schedule: vec![vec![0], vec![1], vec![2], vec![3], vec![4], vec![5], vec![0, 2, 3]],
    };
    let run = check(&case);
    let u: Vec<i64> = run.trace.iter().map(|t| t.0).collect();
    assert_eq!(u, vec![0, 64, -64, 64, 64, -128, -64, 192]);
}

#[test]
fn bias_exponents_scale_the_bias_without_the_weight_shift() {
    let case = Case { neurons: integrator(4095, 0), bias: (3, 7), axons: vec![], schedule: vec![vec![]; 3] };
    let run = check(&case);
    let v: Vec<i64> = run.trace.iter().map(|t| t.1).collect();
    assert_eq!(v, vec![384, 768, 1152, 1536], "bias = 3 << 7, integrated by decay_v = 0");
}

#[test]
fn refractory_delay_spaces_spikes_by_r_steps() {
    for r in [1u8, 2, 5, 63] {
        let n = Neurons {
            vth_mant: 1,
            profile: CxProfile { decay_u: 4095, decay_v: 0, refract_delay: r },
            ..integrator(0, 0)
        };
        let case = Case { neurons: n, bias: (4095, 0), axons: vec![], schedule: vec![vec![]; 200] };
        let run = check(&case);
        let spikes: Vec<usize> = run.trace.iter().enumerate().filter(|(_, t)| t.2).map(|(i, _)| i).collect();
        assert_eq!(spikes[0], 0);
        assert!(spikes.windows(2).all(|w| w[1] - w[0] == usize::from(r)), "R = {r}: {spikes:?}");
    }
}

#[test]
fn random_compartments_match_the_reference() {
    for seed in 0..60u64 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let neurons = Neurons {
            vth_mant: rng.random_range(1..131_072),
            profile: CxProfile {
                decay_u: rng.random_range(0..4096),
                decay_v: rng.random_range(0..4096),
                refract_delay: rng.random_range(1..64),
            },
            neg_vm_limit: rng.random_range(0..24),
            pos_vm_limit: rng.random_range(0..8),
        };
        let axons: Vec<(i16, i8)> = (0..6)
            .map(|_| {
                let exp: i8 = rng.random_range(-1..=7);
                (rng.random_range(-128i16..128) * 2, exp)
            })
            .collect();
        let schedule = (0..300).map(|_| (0..axons.len()).filter(|_| rng.random_bool(0.4)).collect()).collect();
        let case = Case { neurons, bias: (rng.random_range(-4096..4096), rng.random_range(0..8)), axons, schedule };
        check(&case);
    }
}
