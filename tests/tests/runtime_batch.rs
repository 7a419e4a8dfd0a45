//! The batched simulator against the reference path: every lane's outputs, action,
//! counters (per core, per layer, overflows), step log, and final `u`, `v` and spike count of
//! every compartment equal a single-inference run of the same observation, on random,
//! stress, rate-input, host-spike and compiled programs, with group sizes that do and do not
//! divide the batch.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{CompileOptions, LowerOptions, compile};
use s2act_ir::program::{CompartmentRef, Program};
use s2act_runtime::synth::{self, RandomOptions};
use s2act_runtime::{BatchSimulator, Overflows, SimError, Simulator};
use s2act_tests::{random_rows, workspace_root};

fn observations(n: usize, dim: usize, seed: u64, lo: f32, hi: f32) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| (0..dim).map(|_| rng.random_range(lo..hi)).collect()).collect()
}

/// Runs `obs` through a batch of `lanes` on every kernel this CPU runs, and one by one
/// through the reference, and compares everything, including every compartment's registers
/// and each layer's spike counts for the last group's lanes. Returns the spikes and overflow
/// events the reference counted.
fn check(program: &Program, obs: &[Vec<f32>], lanes: usize, expect_kernel: Option<&str>) -> (u64, Overflows) {
    let mut reference = Simulator::new(program).unwrap();
    let expected: Vec<_> = obs.iter().map(|o| reference.infer(o).unwrap()).collect();
    let mut last = Simulator::new(program).unwrap();
    let last_group = (obs.len() - 1) / lanes * lanes;
    let kernels = BatchSimulator::kernels();
    assert!(kernels.contains(&"portable"), "{kernels:?}");
    for kernel in kernels {
        let mut batch = BatchSimulator::new(program, lanes).unwrap();
        if let Some(k) = expect_kernel {
            assert!(
                batch.kernel() == k || (k == "vector" && batch.kernel() != "reference"),
                "kernel {}",
                batch.kernel()
            );
        }
        batch.set_kernel(kernel).unwrap();
        let got = batch.infer_batch(obs).unwrap();
        assert_eq!(got.len(), obs.len());
        // Into buffers that hold other results (these, reversed, plus one too many): every
        // field is overwritten and the extra one dropped.
        let mut reused: Vec<_> = got.iter().rev().cloned().chain(got.first().cloned()).collect();
        batch.infer_batch_into(obs, &mut reused).unwrap();
        assert!(reused == got, "{kernel}: infer_batch_into into used buffers differs from infer_batch");
        for (i, (b, r)) in got.iter().zip(&expected).enumerate() {
            assert_eq!(b.outputs, r.outputs, "{kernel}: observation {i}: outputs");
            assert_eq!(b.action, r.action, "{kernel}: observation {i}: action");
            assert_eq!(b.counters, r.counters, "{kernel}: observation {i}: counters");
            assert_eq!(b.step_log, r.step_log, "{kernel}: observation {i}: step log");
            assert_eq!(b.footprint, r.footprint);
        }
        for (lane, o) in obs[last_group..].iter().enumerate() {
            last.infer(o).unwrap();
            for core in &program.cores {
                for cx in 0..core.compartments.len() {
                    let c = CompartmentRef { core: core.id, compartment: cx as u16 };
                    assert_eq!(batch.current(lane, c).unwrap(), last.current(c).unwrap(), "{kernel}: u of {c:?}");
                    assert_eq!(batch.voltage(lane, c).unwrap(), last.voltage(c).unwrap(), "{kernel}: v of {c:?}");
                    assert_eq!(batch.spike_count(lane, c).unwrap(), last.spike_count(c).unwrap(), "{kernel}: {c:?}");
                }
            }
            for layer in 0..program.layers.len() {
                assert_eq!(batch.layer_spike_counts(lane, layer).unwrap(), last.layer_spike_counts(layer));
            }
        }
    }
    let spikes = expected.iter().map(|r| r.counters.total.spikes).sum();
    let mut overflows = Overflows::default();
    for r in &expected {
        overflows.add(&r.counters.total.overflows);
    }
    (spikes, overflows)
}

#[test]
fn random_networks_match_the_reference_lane_for_lane() {
    for seed in 0..8u64 {
        let opts = RandomOptions::mlp(6 + seed as usize, &[24, 16], 4);
        let program = synth::build(&synth::random_network(seed, &opts)).unwrap();
        let obs = observations(13, program.n_inputs(), seed + 100, 0.0, 1.0);
        for lanes in [1, 4, 8] {
            let (spikes, _) = check(&program, &obs, lanes, None);
            assert!(spikes > 0, "seed {seed}: a comparison without spikes proves little");
        }
    }
}

#[test]
fn stress_networks_with_wraps_and_clips_match_the_reference() {
    let (mut spikes, mut overflows) = (0, Vec::new());
    for seed in 0..12u64 {
        let opts = RandomOptions { stress: true, ..RandomOptions::mlp(5, &[20, 12], 3) };
        let program = synth::build(&synth::random_network(seed, &opts)).unwrap();
        let obs = observations(9, program.n_inputs(), seed, -2.0, 2.0);
        let (s, o) = check(&program, &obs, 4, None);
        spikes += s;
        overflows.push(o);
    }
    // Every kind of overflow, each on its own somewhere (the vector kernel tests all of them
    // at once and takes the exact registers only when one happened).
    let sum = |f: fn(&Overflows) -> u64| overflows.iter().map(f).sum::<u64>();
    let kinds = [
        ("q wraps", sum(|o| o.q_wrap)),
        ("u wraps", sum(|o| o.u_wrap)),
        ("u + bias wraps", sum(|o| o.u2_wrap)),
        ("clips at vmax", sum(|o| o.v_clip_max)),
        ("clips at vmin", sum(|o| o.v_clip_min)),
    ];
    assert!(spikes > 0, "the stress programs should spike");
    for (kind, n) in kinds {
        assert!(n > 0, "the stress programs should have {kind}");
    }
}

#[test]
fn rate_input_programs_match_the_reference() {
    for seed in 0..4u64 {
        let opts = RandomOptions { rate_input: true, ..RandomOptions::mlp(7, &[16], 3) };
        let program = synth::build(&synth::random_network(seed, &opts)).unwrap();
        let obs = observations(10, program.n_inputs(), seed, -1.0, 1.0);
        assert!(check(&program, &obs, 3, None).0 > 0, "seed {seed}: no spikes");
    }
}

fn compiled(encoding: InputEncoding) -> Program {
    let bytes = std::fs::read(workspace_root().join("tests/cases/onnx/actor-relu-6-64-64-5.onnx")).unwrap();
    let quant = QuantOptions {
        timesteps: 32,
        input_encoding: encoding,
        calibration: Some(random_rows(64, 6, 1)),
        ..QuantOptions::default()
    };
    let options = CompileOptions { lower: LowerOptions { quant, ..LowerOptions::default() }, ..Default::default() };
    compile(&bytes, &options, |_, _| {}).unwrap().program
}

#[test]
fn compiled_programs_match_the_reference_with_every_input_encoding() {
    for encoding in [InputEncoding::Spike, InputEncoding::Bias, InputEncoding::Rate] {
        let program = compiled(encoding);
        let obs = observations(11, program.n_inputs(), 5, -1.0, 1.0);
        assert!(check(&program, &obs, 8, Some("vector")).0 > 0, "{encoding:?}: no spikes");
    }
}

#[test]
fn a_program_that_needs_64_bit_input_runs_on_the_reference_lanes() {
    // 1100 full-scale weights at the top exponent into one neuron: one step's input can
    // exceed i32, so the reference keeps q in 64 bits and the batch uses reference lanes.
    let mut spec = synth::random_network(3, &RandomOptions::mlp(5, &[1100, 4], 3));
    spec.layers[1].wgt_exp = 7;
    spec.layers[1].wgt_mant.iter_mut().for_each(|m| *m = if *m < 0 { -254 } else { 254 });
    let program = synth::build(&spec).unwrap();
    let obs = observations(5, program.n_inputs(), 3, 0.0, 1.0);
    let (spikes, _) = check(&program, &obs, 2, Some("reference"));
    assert!(spikes > 0);
}

#[test]
fn bad_input_is_an_error_naming_the_observation() {
    let program = synth::build(&synth::random_network(1, &RandomOptions::mlp(4, &[8], 3))).unwrap();
    assert!(matches!(BatchSimulator::new(&program, 0), Err(SimError::Option(_))));
    let mut batch = BatchSimulator::new(&program, 4).unwrap();
    let err = batch.set_kernel("avx9").unwrap_err().to_string();
    assert!(err.contains("kernel `avx9` does not run here") && err.contains("portable"), "{err}");
    let mut obs = observations(6, 4, 1, 0.0, 1.0);
    obs[5][2] = f32::NAN;
    let err = batch.infer_batch(&obs).unwrap_err();
    assert!(matches!(err, SimError::InBatch { index: 5, .. }), "{err}");
    obs[5] = vec![0.0; 3];
    let err = batch.infer_batch(&obs).unwrap_err().to_string();
    assert!(err.contains("observation 5"), "{err}");
    // Into a buffer: it keeps the group that ran before the bad one.
    let mut out = Vec::new();
    assert!(batch.infer_batch_into(&obs, &mut out).is_err());
    assert_eq!(out.len(), 4, "the first group of four ran");
    let c = CompartmentRef { core: program.cores[0].id, compartment: 0 };
    assert!(batch.voltage(4, c).is_err(), "lane 4 of 4 does not exist");
}

#[test]
fn a_cloned_simulator_logs_and_costs_every_step() {
    // Clones (one chip per environment with carried state, the batch's reference lanes)
    // once lost the step log's capacity, so their windows went unlogged and cost no time.
    let program = synth::build(&synth::random_network(2, &RandomOptions::mlp(4, &[8], 3))).unwrap();
    let mut sim = Simulator::new(&program).unwrap().clone();
    let inf = sim.infer(&[0.5, 0.1, 0.9, 0.3]).unwrap();
    assert_eq!(inf.step_log.n_steps(), program.timesteps as usize);
    assert!(!inf.step_log.truncated);
    let e = inf.energy(&s2act_runtime::EnergyModel::new(s2act_runtime::Profile::SanaFe));
    assert!(e.chip_time_s > 0.0);
}

#[test]
fn sparse_rows_and_partial_rows_match_the_reference() {
    // Every other axon's row becomes sparse with its targets reversed (a scatter), and every
    // third keeps only its second half (a dense row that starts inside the core): projection
    // runs break at each, and sparse rows take the scatter path.
    use s2act_ir::program::SynapseList;
    for seed in 0..4u64 {
        let mut program = synth::build(&synth::random_network(seed, &RandomOptions::mlp(6, &[24, 20], 4))).unwrap();
        for core in &mut program.cores {
            for (a, axon) in core.input_axons.iter_mut().enumerate() {
                let SynapseList::Dense { base, wgt_mant } = &axon.synapses else { continue };
                let (base, wgt_mant) = (*base, wgt_mant.clone());
                if a % 2 == 0 {
                    let targets: Vec<u16> = (0..wgt_mant.len() as u16).rev().map(|i| base + i).collect();
                    axon.synapses = SynapseList::Sparse { targets, wgt_mant: wgt_mant.into_iter().rev().collect() };
                } else if a % 3 == 0 && wgt_mant.len() > 2 {
                    let half = wgt_mant.len() / 2;
                    axon.synapses =
                        SynapseList::Dense { base: base + half as u16, wgt_mant: wgt_mant[half..].to_vec() };
                }
            }
        }
        let obs = observations(9, program.n_inputs(), seed + 7, 0.0, 1.0);
        assert!(check(&program, &obs, 4, Some("vector")).0 > 0, "seed {seed}: no spikes");
    }
}

#[test]
fn a_network_split_over_several_cores_matches_the_reference() {
    // Layers wider than a core's synapse memory are split, so a neuron's spike goes to
    // several cores: several projections per compartment, and sends that differ by core.
    let opts = RandomOptions { timesteps: 12, ..RandomOptions::mlp(40, &[700, 600], 5) };
    let program = synth::build(&synth::random_network(9, &opts)).unwrap();
    assert!(program.cores.len() >= 4, "{} cores: the split is not exercised", program.cores.len());
    // 700 rows of 8-bit mantissas can sum past 16 bits: the second layer's projections are
    // summed in 32 bits, the readout's (600 rows, split) too or in 16.
    let (narrow, dense) = BatchSimulator::new(&program, 1).unwrap().narrow_projections();
    assert!(narrow < dense, "{narrow} of {dense} projections narrow: the 32-bit sums are not exercised");
    let obs = observations(5, program.n_inputs(), 9, 0.0, 1.0);
    assert!(check(&program, &obs, 3, Some("vector")).0 > 0);
}

#[test]
fn compartments_of_one_core_that_send_differently_match_the_reference() {
    // Every third neuron of the first hidden layer loses its output axon: its core's spikes
    // no longer all send the same, so the step records count messages spike by spike.
    let mut program = synth::build(&synth::random_network(4, &RandomOptions::mlp(6, &[24, 16], 4))).unwrap();
    let core = program.layers[0].parts[0].core;
    let core = program.cores.iter_mut().find(|c| c.id == core).unwrap();
    let before = core.output_axons.len();
    core.output_axons.retain(|a| a.source % 3 != 0);
    assert!(core.output_axons.len() < before);
    program.validate().unwrap();
    let obs = observations(9, program.n_inputs(), 4, 0.0, 1.0);
    assert!(check(&program, &obs, 4, Some("vector")).0 > 0);
}

#[test]
fn segments_without_possible_overflows_get_the_unchecked_kernel() {
    // The bench actor's host-driven first layer has no synaptic input: nothing can wrap.
    // Its second layer can (64 full inputs exceed q's 21 bits), its readout clips at a
    // negative vmin; the stress programs' overflows need the checked copy everywhere they
    // happen (the debug build asserts the unchecked copies' bounds as they run).
    let program = synth::build(&synth::random_network(30, &RandomOptions::mlp(30, &[64, 64], 5))).unwrap();
    assert_eq!(BatchSimulator::new(&program, 2).unwrap().unchecked_segments(), (1, 3));
    // The compiled actor's rate neurons (no leak, no refractory period) are bounded by their
    // thresholds; its readout's voltage accumulates and needs the checks.
    let compiled = compiled(InputEncoding::Bias);
    assert_eq!(BatchSimulator::new(&compiled, 2).unwrap().unchecked_segments(), (2, 3));
    // Reference lanes have no kernel copies to count.
    let mut spec = synth::random_network(3, &RandomOptions::mlp(5, &[1100, 4], 3));
    spec.layers[1].wgt_exp = 7;
    spec.layers[1].wgt_mant.iter_mut().for_each(|m| *m = if *m < 0 { -254 } else { 254 });
    let wide = BatchSimulator::new(&synth::build(&spec).unwrap(), 2).unwrap();
    assert_eq!((wide.kernel(), wide.unchecked_segments()), ("reference", (0, 0)));
}

#[test]
fn projections_of_few_8_bit_rows_sum_in_16_bits() {
    // The bench actor's two projections (64 rows into the second layer, 64 into the
    // readout) and the compiled actor's cannot leave `i16`; the split network's 700-row
    // ones can (`a_network_split_over_several_cores_matches_the_reference` runs them).
    let program = synth::build(&synth::random_network(30, &RandomOptions::mlp(30, &[64, 64], 5))).unwrap();
    assert_eq!(BatchSimulator::new(&program, 2).unwrap().narrow_projections(), (2, 2));
    let (narrow, dense) = BatchSimulator::new(&compiled(InputEncoding::Bias), 2).unwrap().narrow_projections();
    assert!(narrow == dense && dense > 0, "{narrow} of {dense} of the compiled actor's projections narrow");
}

#[test]
fn the_golden_programs_match_the_reference() {
    // Compiled programs with several layers on one core (an encoder, two hidden layers):
    // segments that start inside a core and off the 8-compartment grid.
    let dir = workspace_root().join("tests/cases/programs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        if !path.to_string_lossy().ends_with(".program.json") {
            continue;
        }
        let program = Program::from_json(&std::fs::read_to_string(&path).unwrap()).unwrap();
        let obs = observations(10, program.n_inputs(), 21, -1.0, 1.0);
        let (spikes, _) = check(&program, &obs, 4, Some("vector"));
        assert!(spikes > 0, "{}: no spikes", path.display());
        n += 1;
    }
    assert!(n >= 4, "{n} golden programs found in {}", dir.display());
}

#[test]
fn many_lanes_and_rows_between_chunk_widths_match_the_reference() {
    // 64 lanes, then a group that fills only some of them (70 observations); and rows 24
    // wide, delivered as a 16-column chunk and an 8-column one: a row of more than one chunk
    // but less than two, whose chunks do not line up with the rows' stride.
    let program = synth::build(&synth::random_network(3, &RandomOptions::mlp(21, &[24, 24], 5))).unwrap();
    let obs = observations(70, program.n_inputs(), 3, 0.0, 1.0);
    assert!(check(&program, &obs, 64, Some("vector")).0 > 0);
}
