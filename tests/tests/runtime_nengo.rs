//! Conformance of the simulator with nengo-loihi 1.1.0's integer emulator, a Loihi model we
//! did not write (LOIHI.md §12.1).
//!
//! 24 random feed-forward networks (`synth::random_network`, seeds fixed; 1–3 spiking layers
//! of up to 48 neurons, rate-encoded or host-driven inputs, some with an accumulator
//! readout, two thirds drawn with register-stressing parameters) run 1000 steps in both; the
//! spike count of every compartment, and its final `u` and `v`, must be identical. A
//! one-compartment network driven by host spikes (the golden trace's) is case 25.
//!
//! **How the integer parameters reach nengo-loihi.** No nengo model is built and nothing is
//! discretized: `tests/interop/nengo/loihi_program.py` reads the program JSON and builds raw
//! objects, as nengo-loihi's own emulator tests do (`emulator/tests/test_interface.py`). One
//! `LoihiBlock` per core, whose `Compartment` gets int32 arrays `vth = vth_mant << 6`,
//! `bias` (the biases the simulator holds after the host's input writes, passed alongside
//! the program), `decay_u`, `decay_v`, `refract_delay`, the core's `vmin`/`vmax` from its
//! `neg_vm_limit`/`pos_vm_limit`, and `scale_u = scale_v = False`; one `Synapse` per core with
//! integer weights `wgt_mant · 2^(6 + wgt_exp)` computed in Python from the mantissas; one
//! `Axon` per (source core, destination core) mapping each compartment to its destination
//! axon; host spikes as a `SpikeInput`. `EmulatorInterface(model).run_steps(1000)` runs it.
//!
//! **Conventions.** nengo counts steps from 1; both sides here count spikes over the same
//! 1000 updates. A spike at step t reaches the next layer at t + 1 on both. nengo's
//! `SpikeInput.add_spikes(k + 1)` is the simulator's injection before step k (nengo delays
//! input spikes by one step, the simulator delivers host spikes one step later).

#![allow(clippy::print_stderr)] // each network's spike count and register wraps are reported for the record

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::program::{Board, CompartmentRef, CxProfile, Program};
use s2act_runtime::synth::{self, Neurons, RandomOptions};
use s2act_runtime::{Overflows, Simulator};
use serde_json::{Value, json};

const STEPS: u32 = 1000;

struct Case {
    name: String,
    program: Program,
    bias: Vec<Vec<i32>>,
    inject: Vec<(u32, u32, u32)>,
    /// Per core: spike counts, final v, final u.
    ours: Vec<CoreState>,
    overflows: Overflows,
}

/// One core's spike counts, final `v` and final `u`, by compartment.
type CoreState = (Vec<u32>, Vec<i32>, Vec<i32>);

fn state(sim: &Simulator, program: &Program) -> (Vec<Vec<i32>>, Vec<CoreState>) {
    let mut bias = Vec::new();
    let mut ours = Vec::new();
    for core in &program.cores {
        let cx = |i: usize| CompartmentRef { core: core.id, compartment: i as u16 };
        let n = core.compartments.len();
        bias.push((0..n).map(|i| sim.bias(cx(i)).unwrap()).collect());
        ours.push((
            (0..n).map(|i| sim.spike_count(cx(i)).unwrap()).collect(),
            (0..n).map(|i| sim.voltage(cx(i)).unwrap()).collect(),
            (0..n).map(|i| sim.current(cx(i)).unwrap()).collect(),
        ));
    }
    (bias, ours)
}

fn random_case(seed: u64) -> Case {
    let mut rng = ChaCha8Rng::seed_from_u64(1000 + seed);
    let n_layers = rng.random_range(1..=3);
    let opts = RandomOptions {
        n_inputs: rng.random_range(2..=8),
        hidden: (0..n_layers).map(|_| rng.random_range(4..=48)).collect(),
        n_outputs: if seed % 3 == 2 { rng.random_range(1..=4) } else { 0 },
        rate_input: seed.is_multiple_of(2),
        stress: !seed.is_multiple_of(3),
        timesteps: STEPS,
        board: Board::preset("kapoho-bay").unwrap(),
    };
    let program = synth::build(&synth::random_network(seed, &opts)).expect("a valid random network");
    let observation: Vec<f32> = (0..opts.n_inputs).map(|_| rng.random_range(-1.0f32..1.0)).collect();
    let mut sim = Simulator::new(&program).unwrap();
    let inference = sim.infer(&observation).unwrap();
    let (bias, ours) = state(&sim, &program);
    let name = format!("seed {seed}: {:?} {}", opts.hidden, if opts.stress { "stress" } else { "plain" });
    Case { name, program, bias, inject: vec![], ours, overflows: inference.counters.total.overflows }
}

/// The golden trace's compartment (LOIHI.md §10.1) under a long irregular spike train.
fn host_spike_case() -> Case {
    let neurons = Neurons {
        vth_mant: 400,
        profile: CxProfile { decay_u: 1023, decay_v: 410, refract_delay: 2 },
        neg_vm_limit: 23,
        pos_vm_limit: 7,
    };
    let mut program = synth::single_compartment(neurons, 0, 0, &[(200, 0), (-100, 0)]);
    program.timesteps = STEPS;
    let mut sim = Simulator::new(&program).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(99);
    let mut inject = Vec::new();
    for t in 0..STEPS {
        for axon in 0..2 {
            if rng.random_bool(if axon == 0 { 0.4 } else { 0.2 }) {
                sim.inject_spike(0, axon).unwrap();
                inject.push((t, 0, axon));
            }
        }
        sim.step();
    }
    let (bias, ours) = state(&sim, &program);
    Case { name: "host spikes".into(), program, bias, inject, ours, overflows: sim.counters().total.overflows }
}

#[test]
fn spike_counts_match_nengo_loihi_emulator() {
    let mut cases: Vec<Case> = (0..24).map(random_case).collect();
    cases.push(host_spike_case());
    let request = json!({
        "cases": cases.iter().map(|c| json!({
            "program": serde_json::to_value(&c.program).unwrap(),
            "bias": c.bias,
            "inject": c.inject.iter().map(|&(t, core, axon)| json!([t, core, axon])).collect::<Vec<_>>(),
            "steps": STEPS,
        })).collect::<Vec<_>>(),
    });
    let out = s2act_tests::interop::run_script("nengo", "nengo/conformance.py", &[], &request.to_string());
    let response: Value = serde_json::from_str(&out).expect("the script prints JSON");
    let results = response["results"].as_array().expect("results");
    assert_eq!(results.len(), cases.len());
    let mut total = Overflows::default();
    let mut spiking_cases = 0;
    for (case, result) in cases.iter().zip(results) {
        let cores = result.as_array().unwrap();
        let ints = |v: &Value| -> Vec<i64> { v.as_array().unwrap().iter().map(|x| x.as_i64().unwrap()).collect() };
        let mut spikes = 0u64;
        for (core_idx, ((counts, v, u), theirs)) in case.ours.iter().zip(cores).enumerate() {
            let to64 = |xs: &[i32]| xs.iter().map(|&x| i64::from(x)).collect::<Vec<_>>();
            let counts64: Vec<i64> = counts.iter().map(|&x| i64::from(x)).collect();
            assert_eq!(counts64, ints(&theirs["spikes"]), "{}: core {core_idx}: spike counts", case.name);
            assert_eq!(to64(v), ints(&theirs["v"]), "{}: core {core_idx}: final v", case.name);
            assert_eq!(to64(u), ints(&theirs["u"]), "{}: core {core_idx}: final u", case.name);
            spikes += counts.iter().map(|&c| u64::from(c)).sum::<u64>();
        }
        spiking_cases += usize::from(spikes > 0);
        let o = &case.overflows;
        total.q_wrap += o.q_wrap;
        total.u_wrap += o.u_wrap;
        total.u2_wrap += o.u2_wrap;
        total.v_clip_max += o.v_clip_max;
        total.v_clip_min += o.v_clip_min;
        eprintln!("{}: {} spikes, {:?}", case.name, spikes, o);
    }
    assert!(spiking_cases >= 20, "only {spiking_cases} networks spiked at all");
    // The suite must exercise the register limits, not just agree on easy networks.
    assert!(total.q_wrap > 0, "no network wrapped q: {total:?}");
    assert!(total.u_wrap > 0, "no network wrapped u: {total:?}");
    assert!(total.v_clip_max > 0, "no network clipped v at vmax: {total:?}");
    assert!(total.v_clip_min > 0, "no network clipped v at a negative vmin: {total:?}");
}
