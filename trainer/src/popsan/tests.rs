//! PopSAN's unit tests: the burn module against the plain copy, gradients, the NIR file's
//! round trip and the folded normalization.

use rand::SeedableRng;

use super::*;

fn net(seed: u64) -> (PopSanConfig, Vec<NamedParam>) {
    let cfg = PopSanConfig::default();
    let layout = param_layout(&cfg, 3, &[8, 6], 2);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut params = init_params(&cfg, &layout, &mut rng);
    // Larger weights than the default init, so that every layer spikes.
    for p in &mut params {
        if p.name.ends_with(".weight") || p.name.ends_with(".bias") {
            p.values.iter_mut().for_each(|v| *v *= 4.0);
        }
    }
    (cfg, params)
}

#[test]
fn the_burn_module_and_the_plain_copy_compute_the_same_outputs() {
    let (cfg, params) = net(3);
    let device = Device::flex();
    let mut ids = 0;
    let m = module(&mut params.iter(), 2, &mut ids, &device);
    let rows = [[0.3f32, -1.2, 2.0], [0.0, 0.5, -0.7], [-2.5, 2.9, 1.1]];
    let x = Tensor::<2>::from_data(TensorData::new(rows.concat(), [3, 3]), &device);
    let got = m.forward(x, &cfg).into_data().try_into_vec::<f32>().unwrap();
    let plain = PopSanNet::from_params(&params, &cfg, 3);
    let mut spiking = 0;
    for (r, row) in rows.iter().enumerate() {
        let (want, counts) = plain.run_spikes(&plain.encode(row));
        spiking += counts.iter().flatten().filter(|&&n| n > 0).count();
        for (a, w) in want.iter().enumerate() {
            assert!((got[r * 2 + a] - w).abs() < 1e-5, "row {r} output {a}: {} vs {w}", got[r * 2 + a]);
        }
    }
    assert!(spiking > 10, "the test network should spike ({spiking} spiking neurons)");
}

#[test]
fn gradients_reach_every_parameter() {
    let (cfg, params) = net(5);
    let device = Device::flex().autodiff();
    let mut ids = 0;
    let m = module(&mut params.iter(), 2, &mut ids, &device);
    let x = Tensor::<2>::from_data(TensorData::new(vec![0.3f32, -1.2, 2.0, 0.1, 0.2, 0.3], [2, 3]), &device);
    let loss = m.forward(x, &cfg).sum();
    let grads = loss.backward();
    let g1 = |p: &Param<Tensor<1>>| p.val().grad(&grads).map(|g| g.into_data().try_to_vec::<f32>().unwrap());
    for (name, g) in [("mu", g1(&m.mu)), ("sigma", g1(&m.sigma)), ("dec_b", g1(&m.dec_b))] {
        let g = g.unwrap_or_else(|| panic!("{name} has no gradient"));
        assert!(g.iter().any(|&v| v != 0.0), "{name}'s gradient is zero");
    }
    let w =
        m.hidden[0].weight.val().grad(&grads).expect("first layer gradient").into_data().try_to_vec::<f32>().unwrap();
    assert!(w.iter().any(|&v| v != 0.0), "the first layer's gradient is zero");
}

#[test]
fn the_nir_file_reads_back_as_the_same_network() {
    let (cfg, params) = net(11);
    let plain = PopSanNet::from_params(&params, &cfg, 3);
    let info = NirInfo {
        env: "ctf-1v1",
        head: "categorical:2".into(),
        train_config_json: "{}".into(),
        log_std: None,
        obs_clip: Some((vec![-1.0; 3], vec![1.0; 3])),
    };
    let bytes = s2act_hdf5::nir::write(&export_nir(&plain, &info)).unwrap();
    let file = s2act_hdf5::nir::read(bytes).unwrap();
    let back = PopSanModel::from_nir(&file.graph).unwrap();
    assert_eq!(back.net.layers, plain.layers);
    assert_eq!((back.net.dec_w.clone(), back.net.dec_b.clone()), (plain.dec_w.clone(), plain.dec_b.clone()));
    assert_eq!((back.net.mu.clone(), back.net.sigma.clone()), (plain.mu.clone(), plain.sigma.clone()));
    assert!((back.net.cfg.current_decay - 0.5).abs() < 1e-12 && (back.net.cfg.voltage_decay - 0.75).abs() < 1e-12);
    let x = [0.4f32, -0.9, 1.7];
    assert_eq!(back.net.forward(&x), plain.forward(&x));
    assert_eq!(back.head.as_deref(), Some("categorical:2"));
    let mut g = export_nir(&plain, &info);
    g.metadata.remove("s2act.method");
    assert!(PopSanModel::from_nir(&g).unwrap_err().contains("not a PopSAN actor"));
}

#[test]
fn folding_the_normalization_gives_the_same_spikes_on_raw_observations() {
    let (cfg, params) = net(7);
    let plain = PopSanNet::from_params(&params, &cfg, 3);
    let mut norm = ObsNormalizer::new(3, 3.0);
    let mut scratch = [0.0f32; 3];
    for row in [[1.0f32, 10.0, -4.0], [3.0, 12.0, -2.0], [2.0, 7.0, -3.5]] {
        norm.update_and_normalize(&row, &mut scratch);
    }
    let folded = plain.fold_normalization(Some(&norm));
    let raw = [2.2f32, 9.0, -3.0];
    norm.normalize(&raw, &mut scratch);
    assert_eq!(plain.encode(&scratch), folded.encode(&raw));
}
