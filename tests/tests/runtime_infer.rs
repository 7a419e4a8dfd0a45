//! The simulator's inference API on synthetic programs: one step of delay per hop, input
//! encodings, voltage decoding and heads, reset and carry-over semantics, errors for bad
//! programs and observations, counters that add up, threads that change nothing, and the
//! placement of a network large enough to need splitting.

use s2act_ir::program::{CompartmentRef, Head, Program};
use s2act_runtime::synth::{self, DenseLayer, Input, NetworkSpec, Neurons, RandomOptions, Readout};
use s2act_runtime::{Action, EnergyModel, Inference, Profile, SimError, SimOptions, Simulator, lif};

fn board() -> s2act_ir::program::Board {
    s2act_ir::program::Board::preset("kapoho-bay").unwrap()
}

/// A chain of one-neuron layers whose first neuron is driven hard by the host: each
/// spike crosses the next threshold at once.
fn chain(n_layers: usize) -> Program {
    let neurons = Neurons::relu(10);
    let layer = |i: usize| DenseLayer {
        name: format!("l{i}"),
        size: 1,
        wgt_mant: if i == 0 { vec![] } else { vec![254] },
        wgt_exp: 0,
        bias_mant: vec![0],
        bias_exp: 0,
        neurons,
    };
    synth::build(&NetworkSpec {
        name: "chain".into(),
        n_inputs: 1,
        input: Input::HostAffine { weight: vec![0.0], bias: vec![1.0], scale: 4000.0 },
        layers: (0..n_layers).map(layer).collect(),
        readout: None,
        head: None,
        timesteps: 8,
        warmup: 0,
        board: board(),
    })
    .unwrap()
}

#[test]
fn spikes_take_one_step_per_hop() {
    let program = chain(4);
    assert_eq!(program.cores.len(), 4, "one layer per core");
    let mut sim = Simulator::new(&program).unwrap();
    let mut first_spike = vec![None; 4];
    sim.infer_observed(&[0.0], |t, sim| {
        for cx in sim.fired() {
            let layer = program.cores.iter().position(|c| c.id == cx.core).unwrap();
            first_spike[layer].get_or_insert(t);
        }
    })
    .unwrap();
    assert_eq!(first_spike, vec![Some(0), Some(1), Some(2), Some(3)]);
}

fn readout_net(head: Head, bias: Vec<i32>, warmup: u32) -> Program {
    let n = bias.len();
    synth::build(&NetworkSpec {
        name: "readout".into(),
        n_inputs: 2,
        input: Input::HostAffine { weight: vec![0.0; 4], bias: vec![0.0; 2], scale: 1.0 },
        layers: vec![DenseLayer {
            name: "h".into(),
            size: 2,
            wgt_mant: vec![],
            wgt_exp: 0,
            bias_mant: vec![0; 2],
            bias_exp: 0,
            neurons: Neurons::relu(100),
        }],
        readout: Some(Readout {
            name: "out".into(),
            size: n,
            wgt_mant: vec![0; 2 * n],
            wgt_exp: 0,
            bias_mant: bias,
            bias_exp: 0,
            scale: 64.0,
        }),
        head: Some(head),
        timesteps: 16,
        warmup,
        board: board(),
    })
    .unwrap()
}

#[test]
fn voltage_decoding_divides_by_scale_and_window() {
    for warmup in [0, 5] {
        let program = readout_net(Head::Continuous { dim: 3 }, vec![64, -32, 0], warmup);
        let inf = Simulator::new(&program).unwrap().infer(&[0.0, 0.0]).unwrap();
        // v grows by the bias every step; y = Δv / (64 · (T − warmup)).
        assert_eq!(inf.outputs, vec![1.0, -0.5, 0.0], "warmup {warmup}");
        assert_eq!(inf.action, Action::Continuous(vec![1.0, -0.5, 0.0]));
    }
}

#[test]
fn heads_take_argmax_with_ties_to_the_lowest_index() {
    let program = readout_net(Head::Categorical { n: 4 }, vec![3, 7, 7, 1], 0);
    let inf = Simulator::new(&program).unwrap().infer(&[0.0, 0.0]).unwrap();
    assert_eq!(inf.action, Action::Discrete(1));
    let program = readout_net(Head::MultiCategorical { sizes: vec![2, 3] }, vec![5, 5, -1, 4, 2], 0);
    let inf = Simulator::new(&program).unwrap().infer(&[0.0, 0.0]).unwrap();
    assert_eq!(inf.action, Action::MultiDiscrete(vec![0, 1]));
}

#[test]
fn host_affine_input_writes_rounded_split_biases() {
    let spec = synth::random_network(7, &RandomOptions::mlp(3, &[5], 2));
    let program = synth::build(&spec).unwrap();
    let Input::HostAffine { weight, bias, scale } = &spec.input else { unreachable!() };
    let obs = [0.25f32, -1.5, 0.75];
    let mut sim = Simulator::new(&program).unwrap();
    sim.encode(&obs).unwrap();
    for i in 0..5 {
        let j = f64::from(bias[i]) + (0..3).map(|k| f64::from(weight[i * 3 + k]) * f64::from(obs[k])).sum::<f64>();
        let expected = lif::bias_to_manexp((scale * j).round() as i64).value();
        let cx = CompartmentRef { core: program.layers[0].parts[0].core, compartment: i as u16 };
        assert_eq!(sim.bias(cx).unwrap(), expected, "target {i}");
    }
}

#[test]
fn rate_input_encodes_on_off_pairs_and_counts_saturation() {
    let mut opts = RandomOptions::mlp(2, &[4], 0);
    opts.rate_input = true;
    let spec = synth::random_network(3, &opts);
    let Input::Rate { scale, .. } = spec.input else { unreachable!() };
    let program = synth::build(&spec).unwrap();
    let mut sim = Simulator::new(&program).unwrap();
    let input_core = program.layers[0].parts[0].core;
    let bias = |sim: &Simulator, cx: u16| sim.bias(CompartmentRef { core: input_core, compartment: cx }).unwrap();
    sim.encode(&[0.5, -0.25]).unwrap();
    let on = lif::bias_to_manexp((scale * 0.5).round() as i64).value();
    let off = lif::bias_to_manexp((scale * 0.25).round() as i64).value();
    assert_eq!([bias(&sim, 0), bias(&sim, 1), bias(&sim, 2), bias(&sim, 3)], [on, 0, 0, off]);
    // A value far beyond the 13-bit mantissa at exponent 7 saturates, and is counted.
    let inf = sim.infer(&[1e6, 0.0]).unwrap();
    assert_eq!(inf.counters.total.overflows.bias_saturation, 1);
    assert_eq!(inf.counters.per_layer[0].counts.overflows.bias_saturation, 1);
    assert_eq!(bias(&sim, 0), 4095 << 7);
}

#[test]
fn bad_observations_are_clear_errors_and_change_nothing() {
    let program = synth::build(&synth::random_network(1, &RandomOptions::mlp(4, &[8, 8], 3))).unwrap();
    let mut sim = Simulator::new(&program).unwrap();
    let good = [0.1, 0.2, 0.3, 0.4];
    let reference = sim.infer(&good).unwrap();
    assert_eq!(sim.infer(&[0.0; 3]), Err(SimError::ObservationLength { expected: 4, found: 3 }));
    assert!(matches!(sim.infer(&[0.0, f32::NAN, 0.0, 0.0]), Err(SimError::NonFiniteObservation { index: 1, .. })));
    assert!(matches!(sim.infer(&[0.0, 0.0, f32::INFINITY, 0.0]), Err(SimError::NonFiniteObservation { index: 2, .. })));
    let message = sim.infer(&[f32::NEG_INFINITY, 0.0, 0.0, 0.0]).unwrap_err().to_string();
    assert_eq!(message, "observation value 0 is -inf, not a finite number");
    assert_eq!(sim.infer(&good).unwrap(), reference);
    let batch = sim.infer_batch(&[good.to_vec(), vec![1.0]]).unwrap_err();
    assert_eq!(
        batch.to_string(),
        "observation 1 of the batch: the observation has 1 values but the program's inputs expect 4"
    );
}

#[test]
fn non_finite_program_weights_are_an_error_not_a_panic() {
    let mut program = synth::build(&synth::random_network(1, &RandomOptions::mlp(2, &[3], 0))).unwrap();
    if let s2act_ir::program::InputEncoding::HostAffine { weight, .. } = &mut program.inputs[0].encoding {
        weight[0] = f32::NAN;
    }
    // Refused when the program is loaded, before any inference, naming the port and value.
    let err = Simulator::new(&program).unwrap_err();
    assert!(matches!(err, SimError::Program(_)), "{err}");
    assert!(err.to_string().contains("host weight or bias value 0 is not a finite number"), "{err}");
}

#[test]
fn a_bias_that_overflows_is_an_error_naming_the_port_and_target() {
    // Finite weights and observations, but a scale that takes the current past f64.
    let mut program = synth::build(&synth::random_network(1, &RandomOptions::mlp(2, &[3], 0))).unwrap();
    let s2act_ir::program::InputEncoding::HostAffine { scale, weight, .. } = &mut program.inputs[0].encoding else {
        unreachable!()
    };
    *scale = 1e300;
    weight.iter_mut().for_each(|w| *w = 0.0);
    weight[2] = 1e30; // target 1, observation value 0
    let port = program.inputs[0].name.clone();
    let mut sim = Simulator::new(&program).unwrap();
    let err = sim.infer(&[1.0, 0.0]).unwrap_err();
    assert!(
        matches!(&err, SimError::NonFiniteBias { port: p, target: 1, value } if *p == port && value.is_infinite()),
        "{err}"
    );
    let mut batch = s2act_runtime::BatchSimulator::new(&program, 2).unwrap();
    let err = batch.infer_batch(&[[0.0f32, 0.0], [1.0, 0.0]]).unwrap_err();
    assert!(err.to_string().starts_with("observation 1 of the batch"), "{err}");
    // Without the overflowing input, both run.
    assert!(sim.infer(&[0.0, 1.0]).is_ok() && batch.infer_batch(&[[0.0f32, 1.0]]).is_ok());
}

#[test]
fn invalid_programs_report_every_problem() {
    let mut program = chain(2);
    program.cores[0].output_axons[0].dest_axon = 99;
    program.cores[1].compartments[0].vth_profile = 5;
    program.timesteps = 0;
    let err = Simulator::new(&program).unwrap_err();
    let SimError::Program(s2act_ir::ProgramError::Invalid(problems)) = &err else { panic!("{err}") };
    assert_eq!(problems.len(), 3, "{problems:#?}");
    assert!(err.to_string().contains("goes to input axon 99"));
    let json_err = Simulator::from_json("{\"format_version\": 1}", SimOptions::default()).unwrap_err();
    assert!(json_err.to_string().starts_with("not a valid program file"), "{json_err}");
}

#[test]
fn state_resets_between_inferences_unless_carried_over() {
    let program = synth::build(&synth::random_network(5, &RandomOptions::mlp(4, &[16, 16], 3))).unwrap();
    let obs = [0.9, 0.1, 0.5, 0.3];
    let mut sim = Simulator::new(&program).unwrap();
    let first = sim.infer(&obs).unwrap();
    let other = sim.infer(&[0.0, 1.0, 0.0, 1.0]).unwrap();
    assert_eq!(sim.infer(&obs).unwrap(), first, "a reset makes inferences independent");
    assert_ne!(other.counters, first.counters);

    let carry = SimOptions { carry_state: true, ..SimOptions::default() };
    let mut sim = Simulator::with_options(&program, carry).unwrap();
    let a = sim.infer(&obs).unwrap();
    let b = sim.infer(&obs).unwrap();
    assert_eq!(a, first, "the first inference starts from zero either way");
    assert_ne!(b.counters.total, a.counters.total, "the second starts from the first's state");
    assert_eq!(b.counters.steps, u64::from(program.timesteps), "counters cover one inference");
}

fn check_counters_add_up(program: &Program, inf: &Inference, sim: &Simulator) {
    let c = &inf.counters;
    let n_cx: u64 = program.cores.iter().map(|c| c.compartments.len() as u64).sum();
    assert_eq!(c.total.cx_updates(), n_cx * u64::from(program.timesteps));
    let mut sum = s2act_runtime::Counts::default();
    for core in &c.per_core {
        sum.add(&core.counts);
    }
    assert_eq!(sum, c.total);
    // Feed-forward: every spike of layer l is one message per part of layer l+1 and one
    // synaptic operation per neuron of layer l+1 (the last step's spikes are delivered too).
    let (mut synops, mut msgs) = (0u64, 0u64);
    for (l, layer) in program.layers.iter().enumerate() {
        let spikes: u64 = sim.layer_spike_counts(l).iter().map(|&s| u64::from(s)).sum();
        assert_eq!(spikes, c.per_layer[l].counts.spikes);
        if let Some(next) = program.layers.get(l + 1) {
            synops += spikes * u64::from(next.size);
            msgs += spikes * next.parts.len() as u64;
            assert_eq!(c.per_layer[l + 1].counts.synops, spikes * u64::from(next.size), "layer {}", next.name);
        }
        assert_eq!(layer.size as usize, sim.layer_spike_counts(l).len());
    }
    assert_eq!(c.total.synops, synops);
    assert_eq!(c.total.spike_msgs, msgs);
    let log = &inf.step_log;
    assert_eq!(log.n_steps(), program.timesteps as usize);
    assert!(!log.truncated);
    assert_eq!(log.steps.iter().map(|s| u64::from(s.synops)).sum::<u64>(), c.total.synops);
    assert_eq!(log.steps.iter().map(|s| u64::from(s.spikes)).sum::<u64>(), c.total.spikes);
}

#[test]
fn counters_add_up_per_core_per_layer_and_per_step() {
    let mut opts = RandomOptions::mlp(6, &[40, 30], 4);
    opts.rate_input = true;
    let program = synth::build(&synth::random_network(11, &opts)).unwrap();
    let mut sim = Simulator::new(&program).unwrap();
    let inf = sim.infer(&[0.5, -0.5, 1.0, 0.0, 0.25, -1.0]).unwrap();
    assert!(inf.counters.total.spikes > 0);
    check_counters_add_up(&program, &inf, &sim);
    for profile in Profile::ALL {
        let report = inf.energy(&EnergyModel::new(profile));
        assert_eq!(report.profile, profile.name());
        assert_eq!(report.steps, u64::from(program.timesteps));
        assert!(report.energy_j.dynamic > 0.0 && report.chip_time_s > 0.0);
        assert_eq!(report.energy_j.total, report.energy_j.dynamic + report.energy_j.static_);
    }
}

/// The 1024-1024-1024-10 MLP (1024 observations into a host-driven first layer): 1024
/// axons of dense 1024-target lists need 9 Mbit of synapse memory; in 9 parts (114 targets:
/// 1024 × 1024 bits) each fits exactly, and the first layer is split in 3 so that its 9
/// output axons per neuron fit in 4096 (LOIHI.md §3).
fn mlp_1024() -> Program {
    let mut opts = RandomOptions::mlp(1024, &[1024, 1024], 10);
    opts.timesteps = 16;
    synth::build(&synth::random_network(2, &opts)).unwrap()
}

#[test]
fn a_1024_wide_mlp_is_split_by_synapse_memory_and_output_axons() {
    let program = mlp_1024();
    let parts: Vec<usize> = program.layers.iter().map(|l| l.parts.len()).collect();
    assert_eq!(parts, vec![3, 9, 1]);
    for core in &program.cores {
        assert!(Program::synapse_bits(core) <= s2act_ir::program::limits::SYNAPSE_BITS);
        assert!(core.output_axons.len() <= 4096);
    }
    let mut sim = Simulator::new(&program).unwrap();
    let obs: Vec<f32> = (0..1024).map(|i| (i % 7) as f32 / 7.0).collect();
    let inf = sim.infer(&obs).unwrap();
    check_counters_add_up(&program, &inf, &sim);
}

#[test]
fn threads_give_bit_identical_results() {
    let program = mlp_1024();
    let obs: Vec<f32> = (0..1024).map(|i| ((i * 37) % 11) as f32 / 11.0).collect();
    let single = Simulator::new(&program).unwrap().infer(&obs).unwrap();
    let per_layer: Vec<u64> = single.counters.per_layer.iter().map(|l| l.counts.spikes).collect();
    assert!(per_layer.iter().take(2).all(|&s| s > 1000), "both hidden layers are busy: {per_layer:?}");
    for threads in [2, 3, 8, 64] {
        let options = SimOptions { threads, ..SimOptions::default() };
        let mut sim = Simulator::with_options(&program, options).unwrap();
        let threaded = sim.infer(&obs).unwrap();
        assert_eq!(threaded, single, "{threads} threads");
        assert_eq!(threaded.step_log, single.step_log, "{threads} threads");
    }
    assert!(Simulator::with_options(&program, SimOptions { threads: 0, ..SimOptions::default() }).is_err());
}

/// With carried state the readout restarts every inference while the hidden layers keep
/// theirs: after the first step of a later decision its voltages are those of a fresh
/// inference's first step (its bias alone; nothing has reached it yet), and over many
/// decisions on the same observation the outputs stay those of one decision.
#[test]
fn carried_state_restarts_the_readout_every_decision() {
    let program = synth::build(&synth::random_network(5, &RandomOptions::mlp(4, &[16, 16], 3))).unwrap();
    let obs = [0.9, 0.1, 0.5, 0.3];
    let readout = program.layers.iter().position(|l| l.role == "readout").unwrap();
    let cells: Vec<CompartmentRef> = program.layers[readout]
        .parts
        .iter()
        .flat_map(|p| {
            (p.first_compartment..p.first_compartment + p.len).map(|c| CompartmentRef { core: p.core, compartment: c })
        })
        .collect();
    let first_step = |sim: &mut Simulator| {
        let mut v = Vec::new();
        let out = sim
            .infer_observed(&obs, |t, s| {
                if t == 0 {
                    v = cells.iter().map(|&r| s.voltage(r).unwrap()).collect();
                }
            })
            .unwrap()
            .outputs;
        (v, out)
    };
    let (fresh_v, fresh) = first_step(&mut Simulator::new(&program).unwrap());
    let scale = fresh.iter().fold(1e-9f64, |m, v| m.max(v.abs()));
    let carry = SimOptions { carry_state: true, ..SimOptions::default() };
    let mut sim = Simulator::with_options(&program, carry).unwrap();
    for k in 0..20 {
        let (v, out) = first_step(&mut sim);
        assert_eq!(v, fresh_v, "decision {k}: the readout starts from zero");
        let worst = out.iter().zip(&fresh).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(worst <= 0.5 * scale, "decision {k}: {out:?} strays from {fresh:?}");
    }
}
