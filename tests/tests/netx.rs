//! lava-dl netx export against Lava itself: the exported network, loaded by
//! `lava.lib.dl.netx.hdf5.Network` (lava-dl 0.6.0) and run on lava-nc 0.10.0's bit-accurate
//! CPU models, gives our simulator's u, v and spikes in every layer at every step; what netx
//! cannot carry is refused with every reason.

use s2act_compiler::Source;
use s2act_compiler::netx::export_netx;
use s2act_compiler::nir::{NirImportOptions, import_nir};
use s2act_hdf5::nir as nirfile;
use s2act_ir::program::{Board, CompartmentRef, Program};
use s2act_runtime::Simulator;
use s2act_tests::{reference_dir, workspace_root};

/// Per layer, per step: (u, v, spiking neurons) of every neuron.
type States = Vec<Vec<(Vec<i64>, Vec<i64>, Vec<u64>)>>;

fn ours(program: &Program, trains: &[Vec<u32>]) -> States {
    let cells: Vec<Vec<CompartmentRef>> = program
        .layers
        .iter()
        .map(|l| {
            let mut c = vec![CompartmentRef { core: 0, compartment: 0 }; l.size as usize];
            for p in &l.parts {
                for i in 0..p.len {
                    c[p.offset as usize + usize::from(i)] =
                        CompartmentRef { core: p.core, compartment: p.first_compartment + i };
                }
            }
            c
        })
        .collect();
    let mut out: States = vec![Vec::new(); cells.len()];
    let mut sim = Simulator::new(program).expect("loads");
    sim.infer_spike_trains_observed(trains, |_, sim| {
        let fired: std::collections::HashSet<CompartmentRef> = sim.fired().collect();
        for (k, layer) in cells.iter().enumerate() {
            let u = layer.iter().map(|&r| i64::from(sim.current(r).expect("u"))).collect();
            let v = layer.iter().map(|&r| i64::from(sim.voltage(r).expect("v"))).collect();
            let s = layer.iter().enumerate().filter(|(_, r)| fired.contains(r)).map(|(j, _)| j as u64).collect();
            out[k].push((u, v, s));
        }
    })
    .expect("runs");
    out
}

fn lava(program: &Program, trains: &[Vec<u32>], name: &str) -> States {
    let dir = std::env::temp_dir().join(format!("s2act-netx-{}-{name}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("dir");
    let net = export_netx(program).unwrap_or_else(|e| panic!("{name}: {e}"));
    let (path, input, output) = (dir.join("net.h5"), dir.join("in.json"), dir.join("out.json"));
    std::fs::write(&path, s2act_hdf5::netx::write(&net).expect("writes")).expect("file");
    let spec = serde_json::json!({"steps": trains.len(), "spikes": trains});
    std::fs::write(&input, spec.to_string()).expect("file");
    let python = s2act_tests::interop::python("lava");
    let script = workspace_root().join("tests/interop/lava/run_netx.py");
    let status = std::process::Command::new(&python)
        .args([&script, &path, &input, &output])
        .stdout(std::process::Stdio::null())
        .status()
        .expect("runs python");
    assert!(status.success(), "{name}: run_netx.py failed");
    let v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&output).expect("out")).expect("json");
    let _ = std::fs::remove_dir_all(&dir);
    let ints = |x: &serde_json::Value| -> Vec<i64> {
        x.as_array().expect("list").iter().map(|y| y.as_f64().expect("number") as i64).collect()
    };
    v["layers"]
        .as_array()
        .expect("layers")
        .iter()
        .map(|l| {
            let n = l["u"].as_array().expect("u").len();
            (0..n)
                .map(|t| {
                    let s =
                        l["spikes"][t].as_array().expect("spikes").iter().map(|x| x.as_u64().expect("index")).collect();
                    (ints(&l["u"][t]), ints(&l["v"][t]), s)
                })
                .collect()
        })
        .collect()
}

fn import(name: &str, bytes: Vec<u8>, steps: u32) -> Program {
    let graph = nirfile::read(bytes).expect("reads").graph;
    let o = NirImportOptions {
        dt: 1e-4,
        discretization: Default::default(),
        timesteps: Some(steps),
        warmup: Some(0),
        board: Board::preset("kapoho-bay").expect("preset"),
        packing: true,
        head: None,
        fine_weights: false,
        source: Source::of(name, &[]),
    };
    import_nir(&graph, &o).unwrap_or_else(|e| panic!("{name}: {e}")).program
}

fn random_trains(n_in: usize, steps: usize, p: f64, seed: u64) -> Vec<Vec<u32>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..steps).map(|_| (0..n_in as u32).filter(|_| rng.random_bool(p)).collect()).collect()
}

#[test]
fn lava_runs_exported_networks_bit_for_bit_like_our_simulator() {
    let corpus = reference_dir().join("nir");
    // The NIR paper's input to its single LIF, and random input to the other networks.
    let lif_input: Vec<Vec<u32>> = std::fs::read_to_string(corpus.join("lif_exact.csv"))
        .expect("trace")
        .lines()
        .map(|l| {
            if l.split(',').next().expect("column").trim().parse::<f64>().expect("number") > 0.0 {
                vec![0]
            } else {
                vec![]
            }
        })
        .collect();
    let cases: Vec<(&str, Program, Vec<Vec<u32>>)> = vec![
        ("lif_norse", import("lif_norse", std::fs::read(corpus.join("lif_norse.nir")).expect("file"), 1000), lif_input),
        (
            "two_lif_neurons",
            import("two_lif", std::fs::read(corpus.join("two_lif_neurons.nir")).expect("file"), 300),
            random_trains(1, 300, 0.2, 1),
        ),
        ("cuba_chain", import("cuba", cuba_chain(), 200), random_trains(5, 200, 0.3, 2)),
        // A soft-ReLLIF actor from ONNX, quantized the way Lava computes like Loihi 1, driven
        // by host spike trains on its 60 on/off channels.
        ("actor", lava_actor(), random_trains(60, 64, 0.2, 3)),
    ];
    for (name, program, trains) in cases {
        let (a, b) = (ours(&program, &trains), lava(&program, &trains, name));
        assert_eq!(a.len(), b.len(), "{name}: layers");
        let mut spikes = 0;
        for (k, (la, lb)) in a.iter().zip(&b).enumerate() {
            for (t, (sa, sb)) in la.iter().zip(lb).enumerate() {
                assert_eq!(sa, sb, "{name}: layer {k} differs at step {t}");
                spikes += sa.2.len();
            }
        }
        assert!(spikes > 0, "{name}: something spikes");
    }
}

/// The 30-64-64-5 soft-ReLLIF actor case compiled with `lava_compatible` (what
/// `s2act-compile --emit lava-netx` does), its scales from random observations.
fn lava_actor() -> Program {
    let case = s2act_tests::onnx_cases::all_cases()
        .into_iter()
        .find(|c| c.name == "actor-soft-rellif-plain-30-64-64-5")
        .expect("case");
    let mut o = s2act_compiler::CompileOptions::default();
    o.lower.quant.lava_compatible = true;
    o.lower.quant.calibration = Some(s2act_tests::random_rows(256, 30, 5));
    s2act_compiler::compile(&case.bytes, &o, |_, _| {}).expect("compiles").program
}

/// A 5 → 8 CubaLIF → 3 LIF → readout chain written as NIR, with biases and per-neuron
/// thresholds.
fn cuba_chain() -> Vec<u8> {
    use s2act_hdf5::Array;
    use s2act_hdf5::nir::{Graph, Node};
    let f = |n: usize, x: f64| Array::f64(vec![x; n]);
    let w = |rows: usize, cols: usize, seed: u32| {
        Array::f32_shaped(
            vec![rows, cols],
            (0..rows * cols)
                .map(|i| (((i as u32).wrapping_mul(2_654_435_761) ^ seed) % 1000) as f32 / 1000.0 - 0.3)
                .collect(),
        )
    };
    let mut g = Graph::default();
    g.nodes.insert("in".into(), Node::new("Input", [("shape", Array::i64(vec![5]))]));
    g.nodes.insert("fc1".into(), Node::new("Affine", [("weight", w(8, 5, 1)), ("bias", Array::f32(vec![0.02; 8]))]));
    g.nodes.insert(
        "cuba".into(),
        Node::new(
            "CubaLIF",
            [
                ("tau_syn", f(8, 1e-3)),
                ("tau_mem", f(8, 2e-3)),
                ("r", f(8, 12.0)),
                ("v_leak", f(8, 0.0)),
                ("v_threshold", f(8, 1.0)),
                ("w_in", f(8, 2.0)),
            ],
        ),
    );
    g.nodes.insert("fc2".into(), Node::new("Linear", [("weight", w(3, 8, 7))]));
    g.nodes.insert(
        "lif".into(),
        Node::new(
            "LIF",
            [
                ("tau", f(1, 2.5e-3)),
                ("r", f(1, 20.0)),
                ("v_leak", f(1, 0.0)),
                ("v_threshold", Array::f64(vec![0.8, 1.0, 1.2])),
            ],
        ),
    );
    g.nodes.insert("fc3".into(), Node::new("Affine", [("weight", w(2, 3, 3)), ("bias", Array::f32(vec![0.0, 0.1]))]));
    g.nodes.insert("out".into(), Node::new("Output", [("shape", Array::i64(vec![2]))]));
    for (a, b) in [("in", "fc1"), ("fc1", "cuba"), ("cuba", "fc2"), ("fc2", "lif"), ("lif", "fc3"), ("fc3", "out")] {
        g.edges.push((a.into(), b.into()));
    }
    nirfile::write(&g).expect("writes")
}

#[test]
fn programs_netx_cannot_carry_are_refused_with_every_reason() {
    let case =
        s2act_tests::onnx_cases::all_cases().into_iter().find(|c| c.name == "actor-relu-6-64-64-5").expect("case");
    let compiled = s2act_compiler::compile(&case.bytes, &Default::default(), |_, _| {}).expect("compiles");
    let e = export_netx(&compiled.program).expect_err("the ONNX path's program uses what netx cannot carry");
    let text = e.to_string();
    assert!(text.contains("clips its voltage at [0, 8388607]"), "{text}");
    assert!(e.0.len() >= 2, "every layer's reason is listed: {text}");
}
