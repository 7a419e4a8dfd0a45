//! PopSAN on the chip (METHOD.md §6.1): an actor written by the trainer's NIR export compiles
//! through `s2act-compile`'s NIR import, with the population encoder and the decoder on the
//! host and the biases carried by relay neurons, and the chip computes its spiking float
//! model's steps exactly when its weights are on the chip's grid.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_compiler::Source;
use s2act_compiler::nir::{NirImportOptions, import_nir};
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

fn grid_net(seed: u64) -> PopSanNet {
    let cfg = PopSanConfig { decoder_pop: 4, ..PopSanConfig::default() };
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let obs_dim = 3;
    let n_enc = obs_dim * cfg.encoder_pop;
    let layers = vec![
        grid_layer(&mut rng, 12, n_enc, true),
        grid_layer(&mut rng, 9, 12, true),
        grid_layer(&mut rng, 8, 9, true),
    ];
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

fn compile(net: &PopSanNet) -> s2act_ir::program::Program {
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
        source: Source::of("popsan.nir", &[]),
    };
    let imported = import_nir(&graph, &o).expect("compiles");
    // On the grid: no weight is rounded.
    for r in &imported.layers {
        assert!(r.max_weight_error < 1e-12, "{}: weight error {}", r.name, r.max_weight_error);
    }
    imported.program
}

#[test]
fn a_popsan_actor_on_the_chip_grid_is_computed_exactly() {
    let net = grid_net(4);
    let program = compile(&net);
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
    let mut sim = Simulator::new(&program).expect("loads");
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
    assert!(spiking > 300, "the output populations should spike ({spiking})");
}
