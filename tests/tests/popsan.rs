//! PopSAN on the chip (METHOD.md §6.1): an actor written by the trainer's NIR export compiles
//! through `s2act-compile`'s NIR import, with the population encoder and the decoder on the
//! host and the biases carried by relay neurons, and the chip computes its spiking float
//! model's steps exactly when its weights are on the chip's grid: the 8-bit grid of one
//! excitatory/inhibitory pair of formats, and the finer one of fine weight bits.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_compiler::Source;
use s2act_compiler::nir::{NirImportOptions, NirImported, NirLayerReport, import_nir};
use s2act_ir::program::{Board, InputEncoding};
use s2act_runtime::Simulator;
use s2act_trainer::config::PopSanConfig;
use s2act_trainer::model::DenseLayer;
use s2act_trainer::popsan::{NirInfo, PopSanModel, PopSanNet, export_nir};

/// Weights on the grid the import picks when the largest weight is 252/128 (threshold ½): the
/// largest weight is held to mantissa 254 of the sign-split 8-bit formats, so the threshold is
/// 64 · 64 integers and every multiple of 1/128 is a whole mantissa (as the relays' 9/32 of
/// the threshold are).
fn grid_layer(rng: &mut ChaCha8Rng, n_out: usize, n_in: usize, force_max: bool) -> DenseLayer {
    let mut weight: Vec<f32> = (0..n_out * n_in).map(|_| rng.random_range(-96i32..=96) as f32 / 128.0).collect();
    if force_max {
        weight[0] = 252.0 / 128.0;
    }
    let bias = (0..n_out).map(|_| rng.random_range(-24i32..=24) as f32 / 128.0).collect();
    DenseLayer { weight, bias }
}

/// Weights on the grid of fine weight bits: multiples of 2^−15 (2^−14 of the threshold ½)
/// with every row's |weights| and |bias| below 1.9 thresholds, so the threshold stays at the
/// import's target 2^20 (the 21-bit synaptic input holds any row's sum) and is 2^14 · 64
/// integers. The relays' 9/32 of the threshold (mantissa 4608) are then the largest weights
/// of the layers that have relays, and 255 · 2^f holds them with f = 5 fine bits; the last
/// layer's largest weight or bias, at most 4000 · 2^−14 of the threshold, takes f = 4. The
/// biases, 0.09 to 0.24 thresholds per step, make every layer spike.
fn fine_grid_layer(rng: &mut ChaCha8Rng, n_out: usize, n_in: usize) -> DenseLayer {
    let mut weight = Vec::with_capacity(n_out * n_in);
    let mut bias = Vec::with_capacity(n_out);
    for _ in 0..n_out {
        let mut row: Vec<i32> = (0..n_in).map(|_| rng.random_range(-2500i32..=2500)).collect();
        let b = rng.random_range(1500i32..=4000);
        while row.iter().map(|m| m.abs()).sum::<i32>() + b.abs() > 31_000 {
            let k = (0..n_in).max_by_key(|&k| row[k].abs()).expect("a weight");
            row[k] /= 2;
        }
        weight.extend(row.iter().map(|&m| m as f32 / 32_768.0));
        bias.push(b as f32 / 32_768.0);
    }
    weight[0] = 2500.0 / 32_768.0;
    DenseLayer { weight, bias }
}

fn grid_net(seed: u64) -> PopSanNet {
    net_with(seed, |rng, n_out, n_in| grid_layer(rng, n_out, n_in, true))
}

fn fine_grid_net(seed: u64) -> PopSanNet {
    net_with(seed, fine_grid_layer)
}

fn net_with(seed: u64, layer: fn(&mut ChaCha8Rng, usize, usize) -> DenseLayer) -> PopSanNet {
    let cfg = PopSanConfig { decoder_pop: 4, ..PopSanConfig::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs_dim = 3;
    let n_enc = obs_dim * cfg.encoder_pop;
    let layers = vec![layer(&mut rng, 12, n_enc), layer(&mut rng, 9, 12), layer(&mut rng, 8, 9)];
    let mu = (0..n_enc).map(|j| -3.0 + (j % cfg.encoder_pop) as f64 * 6.0 / 9.0).collect();
    PopSanNet {
        obs_dim,
        sigma: vec![0.15f64.sqrt(); n_enc],
        mu,
        layers,
        dec_w: (0..8).map(|_| rng.random_range(-1.0f32..1.0)).collect(),
        dec_b: vec![0.1, -0.2],
        cfg,
    }
}

/// `net` through the NIR export and the import.
fn import(net: &PopSanNet, fine_weights: bool) -> NirImported {
    let info = NirInfo {
        env: "test",
        head: "categorical:2".into(),
        train_config_json: "{}".into(),
        log_std: None,
        obs_clip: Some((vec![-3.0; 3], vec![3.0; 3])),
    };
    let bytes = s2act_hdf5::nir::write(&export_nir(net, &info)).expect("writes");
    let graph = s2act_hdf5::nir::read(bytes).expect("reads").graph;
    let back = PopSanModel::from_nir(&graph).expect("reads back");
    assert_eq!(&back.net, net, "the NIR file holds the network");
    let o = NirImportOptions {
        dt: 1e-4,
        discretization: Default::default(),
        timesteps: None,
        warmup: None,
        board: Board::preset("kapoho-bay").expect("preset"),
        packing: true,
        head: None,
        fine_weights,
        source: Source::of("popsan.nir", &[]),
    };
    import_nir(&graph, &o).expect("compiles")
}

/// [`import`], checking that no weight was rounded and that the placed graph's text form
/// round-trips.
fn compile(net: &PopSanNet, fine_weights: bool) -> (s2act_ir::program::Program, Vec<NirLayerReport>) {
    let imported = import(net, fine_weights);
    // On the grid: no weight is rounded.
    for r in &imported.layers {
        assert!(r.max_weight_error < 1e-12, "{}: weight error {}", r.name, r.max_weight_error);
    }
    // The placed graph's text form carries the fine bits.
    let text = s2act_ir::print(&imported.placed, s2act_ir::Form::Full);
    let back = s2act_ir::parse(&text).expect("the placed graph reparses");
    assert_eq!(s2act_ir::print(&back, s2act_ir::Form::Full), text);
    (imported.program, imported.layers)
}

/// Runs `program` and `net` on 300 random observations (some beyond the ±3 clip) and checks
/// that the chip's decoded outputs equal the float model's; returns how many output neurons
/// spiked.
fn chip_equals_float(program: &s2act_ir::program::Program, net: &PopSanNet) -> usize {
    let mut sim = Simulator::new(program).expect("loads");
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let (mut spiking, mut outputs_checked) = (0, 0);
    for _ in 0..300 {
        let x: Vec<f32> = (0..3).map(|_| rng.random_range(-3.5f32..3.5)).collect();
        let clipped: Vec<f32> = x.iter().map(|v| v.clamp(-3.0, 3.0)).collect();
        let (want, counts) = net.run_spikes(&net.encode(&clipped));
        spiking += counts.last().unwrap().iter().filter(|&&c| c > 0).count();
        let got = sim.infer(&x).expect("runs");
        for (g, w) in got.outputs.iter().zip(&want) {
            assert!((g - f64::from(*w)).abs() < 1e-5, "observation {x:?}: chip {:?}, float {want:?}", got.outputs);
            outputs_checked += 1;
        }
    }
    assert_eq!(outputs_checked, 600);
    spiking
}

#[test]
fn a_popsan_actor_on_the_chip_grid_is_computed_exactly() {
    let net = grid_net(4);
    let (program, layers) = compile(&net, false);
    assert!(layers.iter().all(|l| l.fine_bits == 0 && l.vth_mant == 64), "the 8-bit grid");
    // The network's 5 steps plus one per chip layer; the window is the last 5.
    assert_eq!((program.timesteps, program.warmup), (8, 3));
    assert_eq!(program.format_version, 4);
    let InputEncoding::Population { channels, always, steps, .. } = &program.inputs[0].encoding else {
        panic!("a population port")
    };
    assert_eq!((channels.len(), always.is_empty(), *steps), (30, false, Some(5)));
    assert!(program.outputs[0].host_affine.is_some());
    // Four relay neurons per layer carry the biases of the layers after the first.
    let sizes: Vec<u32> = program.layers.iter().map(|l| l.size).collect();
    assert_eq!(sizes, [12 + 4, 9 + 4, 8]);
    // One excitatory and one inhibitory format on the one core.
    assert_eq!(program.cores.iter().map(|c| c.synapse_formats.len()).collect::<Vec<_>>(), [2]);
    let spiking = chip_equals_float(&program, &net);
    assert!(spiking > 300, "the output populations should spike ({spiking})");
}

#[test]
fn fine_weight_bits_are_computed_exactly_on_their_grid() {
    let net = fine_grid_net(5);
    let (program, layers) = compile(&net, true);
    let got: Vec<(u32, u8)> = layers.iter().map(|l| (l.vth_mant, l.fine_bits)).collect();
    assert_eq!(got, [(16_384, 5), (16_384, 5), (16_384, 4)], "{layers:#?}");
    // Coarse pairs at exponents 5 and 4, the excitatory fine format at 0: five formats, and
    // every source has its fine axon where its low bits are not all zero.
    let formats = &program.cores[0].synapse_formats;
    let mut exps: Vec<(i8, bool)> = formats.iter().map(|f| (f.wgt_exp, f.inhibitory)).collect();
    exps.sort();
    assert_eq!(exps, [(0, false), (4, false), (4, true), (5, false), (5, true)]);
    let fine_axons = program.cores[0].input_axons.iter().filter(|a| formats[a.format as usize].wgt_exp == 0).count();
    assert!(fine_axons > 30, "{fine_axons} fine axons");
    let spiking = chip_equals_float(&program, &net);
    assert!(spiking > 300, "the output populations should spike ({spiking})");
    // The same network in one pair of 8-bit formats is rounded, and the chip no longer
    // computes the float model exactly.
    let plain = import(&net, false).layers;
    assert!(plain.iter().any(|l| l.max_weight_error > 1e-4), "{plain:#?}");
}
