//! NIR in and out: the conformance corpus (`reference/nir/`, graphs other frameworks wrote), the single-LIF trace against the exact solution and Loihi 2 hardware, imported
//! spiking chains against their float model, and the export of trained actors.

use std::path::PathBuf;

use s2act_compiler::nir::{Discretization, NirError, NirImportOptions, export_nir, import_nir};
use s2act_compiler::{Source, import};
use s2act_hdf5::nir::{self as nirfile, Graph as NirGraph, Node};
use s2act_hdf5::{Array, Data};
use s2act_ir::program::{Board, CompartmentRef, InputEncoding};
use s2act_runtime::Simulator;
use s2act_tests::onnx_cases::all_cases;
use s2act_tests::reference_dir;

fn corpus() -> PathBuf {
    reference_dir().join("nir")
}

fn options(name: &str, timesteps: u32) -> NirImportOptions {
    NirImportOptions {
        dt: 1e-4,
        discretization: Default::default(),
        timesteps: Some(timesteps),
        warmup: Some(0),
        board: Board::preset("kapoho-bay").expect("preset"),
        packing: true,
        head: None,
        fine_weights: true,
        source: Source::of(name, &[]),
    }
}

fn read(name: &str) -> NirGraph {
    let bytes = std::fs::read(corpus().join(name)).unwrap_or_else(|e| panic!("{name}: {e}"));
    nirfile::read(bytes).unwrap_or_else(|e| panic!("{name}: {e}")).graph
}

#[test]
fn every_corpus_file_imports_or_is_refused_with_every_problem_named() {
    let imports = ["lif_norse.nir", "lif_rockpool.nir", "two_lif_neurons.nir"];
    // (file, substrings the one error must contain)
    let refused: [(&str, &[&str]); 5] = [
        ("braille_noDelay_bias_zero.nir", &["recurrence: lif1.lif -> lif1.w_rec -> lif1.lif", "receives from 2 nodes"]),
        ("braille_noDelay_noBias_subtract.nir", &["recurrence: lif1.lif -> lif1.w_rec -> lif1.lif"]),
        (
            "braille_noDelay_bias_zero_subgraph.nir",
            &["recurrence: lif1.lif -> lif1.lin -> lif1.lif", "graph `lif1` has: input, lif1, lin, output"],
        ),
        ("braille_noDelay_noBias_subtract_subgraph.nir", &["recurrence: lif1.lif -> lif1.lin -> lif1.lif"]),
        (
            "cnn_sinabs.nir",
            &["`0` (Conv2d)", "`2` (Conv2d)", "`5` (Conv2d)", "`4` (SumPool2d)", "`7` (SumPool2d)", "5 problems"],
        ),
    ];
    let mut seen = 0;
    for entry in std::fs::read_dir(corpus()).expect("the corpus") {
        let name = entry.expect("entry").file_name().to_string_lossy().into_owned();
        if !name.ends_with(".nir") {
            continue;
        }
        seen += 1;
        let result = import_nir(&read(&name), &options(&name, 64));
        if imports.contains(&name.as_str()) {
            let imported = result.unwrap_or_else(|e| panic!("{name} should import: {e}"));
            imported.program.validate().expect("a valid program");
        } else {
            let (_, needles) = refused.iter().find(|(f, _)| *f == name).unwrap_or_else(|| panic!("{name} is new"));
            let e = result.err().unwrap_or_else(|| panic!("{name} should be refused"));
            assert!(matches!(e, NirError::Unsupported(_)), "{name}: {e}");
            let text = e.to_string();
            for n in *needles {
                assert!(text.contains(n), "{name}: `{n}` missing from:\n{text}");
            }
        }
    }
    assert_eq!(seen, imports.len() + refused.len(), "every corpus graph is covered");
}

/// Rows of a trace CSV: (input spike, voltage, output spike).
fn trace(name: &str) -> Vec<(bool, f64, bool)> {
    std::fs::read_to_string(corpus().join(name))
        .expect("trace")
        .lines()
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.trim().parse().expect("a number")).collect();
            (v[0] > 0.0, v[1], v[2] > 0.0)
        })
        .collect()
}

fn spike_steps(rows: &[(bool, f64, bool)]) -> Vec<usize> {
    rows.iter().enumerate().filter(|(_, r)| r.2).map(|(t, _)| t).collect()
}

/// Drives a one-input program with `inputs[t]` and returns per step (spiked, v) of the
/// compartment `probe`.
fn drive(program: &s2act_ir::program::Program, inputs: &[bool], probe: CompartmentRef) -> Vec<(bool, i32)> {
    let mut sim = Simulator::new(program).expect("loads");
    let InputEncoding::HostSpikes { targets, .. } = &program.inputs[0].encoding else { panic!("spike input") };
    let axons = targets[0].axons.clone();
    let mut out = Vec::new();
    for &x in inputs {
        if x {
            for a in &axons {
                sim.inject_spike(a.core, a.axon).expect("axon");
            }
        }
        sim.step();
        out.push((sim.fired().any(|c| c == probe), sim.voltage(probe).expect("probe")));
    }
    out
}

#[test]
fn the_single_lif_graph_fires_one_step_after_the_exact_solution_exactly_as_loihi_2_does() {
    let exact = trace("lif_exact.csv");
    let loihi2 = trace("lif_lava_loihi_fixed.csv");
    let imported = import_nir(&read("lif_norse.nir"), &options("lif_norse.nir", 1000)).expect("imports");
    let p = &imported.program;
    let layer = &p.layers[0];
    let probe = CompartmentRef { core: layer.parts[0].core, compartment: layer.parts[0].first_compartment };
    let inputs: Vec<bool> = exact.iter().map(|r| r.0).collect();
    let ours = drive(p, &inputs, probe);
    let ours_steps: Vec<usize> = ours.iter().enumerate().filter(|(_, r)| r.0).map(|(t, _)| t).collect();
    let exact_steps = spike_steps(&exact);
    assert_eq!(exact_steps, [460, 510, 710, 760]);
    // The host's spike reaches the chip one step later, so every spike is one step late ...
    let shifted: Vec<usize> = exact_steps.iter().map(|t| t + 1).collect();
    assert_eq!(ours_steps, shifted, "within one step of the exact solution");
    // ... which is what Lava measured on Loihi 2 hardware, spike for spike.
    assert_eq!(ours_steps, spike_steps(&loihi2));
    // The voltage follows the exact solution, shifted by the same step:
    // v_ours(t + 1) / vth = v_exact(t) / 0.1, up to the 8-bit weight (0.4 % low) and the 12-bit
    // decay (0.52 % of threshold at worst) until
    // the first spike. After a spike the exact solution keeps what the input added after the
    // crossing within the step (0.00623 = 6.2 % of threshold at step 460), which a reset at
    // the step's end cannot; that residue decays with τ.
    let vth = f64::from(imported.layers[0].vth_mant) * 64.0;
    let error = |range: std::ops::Range<usize>| {
        range
            .filter(|&t| !exact_steps.contains(&t) && !ours[t + 1].0)
            .map(|t| (f64::from(ours[t + 1].1) / vth - exact[t].1 / 0.1).abs())
            .fold(0.0f64, f64::max)
    };
    let before = error(0..exact_steps[0]);
    let after = error(exact_steps[0]..exact.len() - 1);
    assert!(before < 0.006, "before the first spike the voltage is off by {before:.4} of threshold");
    assert!(after < 0.065, "after it, by {after:.4} of threshold (the exact solution's in-step residue)");
    // Discretized as Norse does (Euler, reset to 0), the import follows Norse's own trace of
    // the same input everywhere, one step later.
    let norse = trace("lif_norse.csv");
    let o = NirImportOptions { discretization: Discretization::Euler, ..options("lif_norse.nir", 1000) };
    let imported = import_nir(&read("lif_norse.nir"), &o).expect("imports");
    let euler = drive(&imported.program, &inputs, probe);
    let steps: Vec<usize> = euler.iter().enumerate().filter(|(_, r)| r.0).map(|(t, _)| t).collect();
    assert_eq!(steps, spike_steps(&norse).iter().map(|t| t + 1).collect::<Vec<_>>());
    let vth = f64::from(imported.layers[0].vth_mant) * 64.0;
    let worst = (0..norse.len() - 1)
        .filter(|&t| !norse[t].2 && !euler[t + 1].0)
        .map(|t| (f64::from(euler[t + 1].1) / vth - norse[t].1 / 0.1).abs())
        .fold(0.0f64, f64::max);
    assert!(worst < 0.005, "off Norse's trace by {worst:.4} of threshold");
}

/// A float model of the chain the import builds: the same exponential discretization and
/// one-step delays, in f64, with reset to zero.
struct FloatLayer {
    w: Vec<f64>,
    b: Vec<f64>,
    /// Synaptic retention `e^(−dt/τ_syn)` (CubaLIF only).
    a_syn: Option<f64>,
    /// Membrane retention `e^(−dt/τ_mem)`.
    a_mem: f64,
    r: f64,
    w_in: f64,
    v_leak: f64,
    v_th: Vec<f64>,
}

/// Spike counts per layer and neuron for input spike trains `inputs[t]`.
fn float_run(layers: &[FloatLayer], inputs: &[Vec<bool>]) -> Vec<Vec<u32>> {
    let zeros = |l: &FloatLayer| vec![0.0; l.b.len()];
    let (mut i_syn, mut v): (Vec<Vec<f64>>, Vec<Vec<f64>>) =
        (layers.iter().map(zeros).collect(), layers.iter().map(zeros).collect());
    let mut counts: Vec<Vec<u32>> = layers.iter().map(|l| vec![0; l.b.len()]).collect();
    // Spikes emitted in the previous step, which arrive now: the host's, then each layer's.
    let mut host = vec![0.0; inputs.first().map_or(0, Vec::len)];
    let mut fired: Vec<Vec<f64>> = layers.iter().map(zeros).collect();
    for x in inputs {
        let mut now = Vec::with_capacity(layers.len());
        for (k, l) in layers.iter().enumerate() {
            let s_in = if k == 0 { &host } else { &fired[k - 1] };
            let fan = s_in.len();
            let mut s = vec![0.0; l.b.len()];
            for j in 0..l.b.len() {
                let input: f64 = (0..fan).map(|i| l.w[j * fan + i] * s_in[i]).sum();
                let drive = match l.a_syn {
                    Some(a_s) => {
                        i_syn[k][j] = a_s * i_syn[k][j] + (1.0 - a_s) * l.w_in * input;
                        (1.0 - l.a_mem) * (l.r * i_syn[k][j] + l.r * l.w_in * l.b[j] + l.v_leak)
                    }
                    None => (1.0 - l.a_mem) * (l.r * (input + l.b[j]) + l.v_leak),
                };
                v[k][j] = l.a_mem * v[k][j] + drive;
                if v[k][j] > l.v_th[j] {
                    v[k][j] = 0.0;
                    s[j] = 1.0;
                    counts[k][j] += 1;
                }
            }
            now.push(s);
        }
        fired = now;
        host = x.iter().map(|&b| f64::from(u8::from(b))).collect();
    }
    counts
}

fn arr(values: &[f64]) -> Array {
    Array::f64(values.to_vec())
}

#[test]
fn imported_spiking_chains_fire_like_their_float_model_in_both_discretizations() {
    chain_fires_like_its_float_model(Discretization::Exact);
    chain_fires_like_its_float_model(Discretization::Euler);
}

fn chain_fires_like_its_float_model(disc: Discretization) {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
    let (n_in, n_h, n_out, steps) = (5, 12, 4, 400);
    let mut w1: Vec<f64> = (0..n_h * n_in).map(|_| rng.random_range(-0.5..1.5)).collect();
    w1[0] = 0.0;
    let b1: Vec<f64> = (0..n_h).map(|_| rng.random_range(-0.05..0.1)).collect();
    let w2: Vec<f64> = (0..n_out * n_h).map(|_| rng.random_range(-0.3..0.9)).collect();
    let (tau_syn, tau_mem, tau2) = (1e-3, 2e-3, 2.5e-3);
    let dt = 1e-4f64;
    let mut g = NirGraph::default();
    g.nodes.insert("in".into(), Node::new("Input", [("shape", Array::i64(vec![n_in as i64]))]));
    let f32s = |v: &[f64]| v.iter().map(|&x| x as f32).collect::<Vec<f32>>();
    g.nodes.insert(
        "fc1".into(),
        Node::new(
            "Affine",
            [("weight", Array::f32_shaped(vec![n_h, n_in], f32s(&w1))), ("bias", Array::f32(f32s(&b1)))],
        ),
    );
    g.nodes.insert(
        "cuba".into(),
        Node::new(
            "CubaLIF",
            [
                ("tau_syn", arr(&vec![tau_syn; n_h])),
                ("tau_mem", arr(&vec![tau_mem; n_h])),
                ("r", arr(&vec![12.0; n_h])),
                ("v_leak", arr(&vec![0.0; n_h])),
                ("v_threshold", arr(&vec![1.0; n_h])),
                ("w_in", arr(&vec![2.0; n_h])),
            ],
        ),
    );
    g.nodes.insert("fc2".into(), Node::new("Linear", [("weight", Array::f32_shaped(vec![n_out, n_h], f32s(&w2)))]));
    g.nodes.insert(
        "lif".into(),
        Node::new(
            "LIF",
            [
                ("tau", arr(&[tau2])),
                ("r", arr(&[20.0])),
                ("v_leak", arr(&[0.05])),
                ("v_threshold", arr(&[0.8, 1.0, 1.2, 0.9])),
            ],
        ),
    );
    g.nodes.insert("out".into(), Node::new("Output", [("shape", Array::i64(vec![n_out as i64]))]));
    for (a, b) in [("in", "fc1"), ("fc1", "cuba"), ("cuba", "fc2"), ("fc2", "lif"), ("lif", "out")] {
        g.edges.push((a.into(), b.into()));
    }
    // Through the file format, as a user's graph would come.
    let g = nirfile::read(nirfile::write(&g).expect("writes")).expect("reads").graph;
    let o = NirImportOptions { discretization: disc, ..options("random.nir", steps as u32) };
    let imported = import_nir(&g, &o).expect("imports");
    let inputs: Vec<Vec<bool>> = (0..steps).map(|_| (0..n_in).map(|_| rng.random_bool(0.3)).collect()).collect();
    let trains: Vec<Vec<u32>> =
        inputs.iter().map(|x| x.iter().enumerate().filter(|(_, b)| **b).map(|(i, _)| i as u32).collect()).collect();
    let mut sim = Simulator::new(&imported.program).expect("loads");
    let inference = sim.infer_spike_trains(&trains).expect("runs");
    let chip: Vec<Vec<u32>> = (0..2).map(|l| sim.layer_spike_counts(l)).collect();
    let e = |t: f64| match disc {
        Discretization::Exact => (-dt / t).exp(),
        Discretization::Euler => 1.0 - dt / t,
    };
    let f64s = |v: &[f64]| v.iter().map(|&x| f64::from(x as f32)).collect::<Vec<f64>>();
    let float = float_run(
        &[
            FloatLayer {
                w: f64s(&w1),
                b: f64s(&b1),
                a_syn: Some(e(tau_syn)),
                a_mem: e(tau_mem),
                r: 12.0,
                w_in: 2.0,
                v_leak: 0.0,
                v_th: vec![1.0; n_h],
            },
            FloatLayer {
                w: f64s(&w2),
                b: vec![0.0; n_out],
                a_syn: None,
                a_mem: e(tau2),
                r: 20.0,
                w_in: 1.0,
                v_leak: 0.05,
                v_th: vec![0.8, 1.0, 1.2, 0.9],
            },
        ],
        &inputs,
    );
    let total: u32 = float[0].iter().sum();
    assert!(total > 200, "the hidden layer fires ({total} spikes)");
    // Rounding (8-bit weights, 12-bit decays) moves a spike now and then, never a rate.
    for (k, (chip, float)) in chip.iter().zip(&float).enumerate() {
        for (j, (c, f)) in chip.iter().zip(float).enumerate() {
            let tol = (f64::from(*f) * 0.05).max(2.0);
            assert!(
                (f64::from(*c) - f64::from(*f)).abs() <= tol,
                "{disc:?}: layer {k} neuron {j}: chip {c} spikes, float {f}"
            );
        }
    }
    assert_eq!(inference.outputs.len(), n_out);
    assert!(chip[1].iter().sum::<u32>() > 0, "the output layer fires");
    let rates: Vec<f64> = chip[1].iter().map(|&c| f64::from(c) / steps as f64).collect();
    assert_eq!(inference.outputs, rates, "spike-count decoding is the rate per step");
}

fn actor_bytes(name: &str) -> Vec<u8> {
    all_cases().into_iter().find(|c| c.name == name).unwrap_or_else(|| panic!("case {name}")).bytes
}

#[test]
fn an_exported_actor_is_the_float_graph_and_says_what_nir_cannot_hold() {
    let g = import(&actor_bytes("soft-rellif-sub-tauref-amplitude")).expect("compiles");
    let export = export_nir(&g, "test", "soft-rellif-sub-tauref-amplitude.onnx").expect("exports");
    let n = &export.graph.nodes;
    let kinds: Vec<(&str, &str)> = n.iter().map(|(k, v)| (k.as_str(), v.kind.as_str())).collect();
    assert_eq!(
        kinds,
        [("fc1", "Affine"), ("fc2", "Affine"), ("input", "Input"), ("lif1", "LIF"), ("output", "Output")]
    );
    let lif = &n["lif1"];
    assert_eq!(lif.param("tau").map(Array::to_f64), Some(vec![f64::from(0.02f32); 8]));
    assert_eq!(lif.param("v_threshold").map(Array::to_f64), Some(vec![f64::from(1.5f32); 8]));
    assert!(export.warnings.iter().any(|w| w.contains("tau_ref = 0.002")), "{:?}", export.warnings);
    // The amplitude 0.02 is folded into the readout's weights.
    let s2act_ir::Op::Dense(d) = &g
        [g.topo_order().unwrap().into_iter().filter(|&x| matches!(g[x].op, s2act_ir::Op::Dense(_))).nth(1).unwrap()]
    .op
    else {
        panic!("dense")
    };
    let Data::F32(w2) = &n["fc2"].param("weight").expect("weight").data else { panic!("f32 weights") };
    let w_float = d.weight.as_f32().expect("f32");
    for (a, b) in w2.iter().zip(w_float) {
        assert!((f64::from(*a) - f64::from(*b) * f64::from(0.02f32)).abs() < 1e-7);
    }
    // Written and read back, the graph is the same; and it compiles to the chip again.
    let back = nirfile::read(nirfile::write(&export.graph).expect("writes")).expect("reads");
    assert_eq!(back.graph, export.graph);
    import_nir(&back.graph, &options("exported.nir", 64)).expect("our own export imports");
}

/// The interop check: Python `nir` 1.0.8 reads what we write into an equal graph, and we read
/// what it writes (deflate-compressed, as `nir.write` does).
#[test]
fn python_nir_reads_our_files_and_we_read_its_files() {
    let dir = std::env::temp_dir().join(format!("s2act-nir-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    for case in ["actor-soft-rellif-plain-30-64-64-5", "actor-relu-6-64-64-5"] {
        let g = import(&actor_bytes(case)).expect("compiles");
        let export = export_nir(&g, "test", case).expect("exports");
        let path = dir.join(format!("{case}.nir"));
        std::fs::write(&path, nirfile::write(&export.graph).expect("writes")).expect("file");
        let expected = describe(&export.graph);
        let out = s2act_tests::interop::run_script(
            "nir",
            "nir/roundtrip.py",
            &["check", path.to_str().expect("utf-8")],
            &expected.to_string(),
        );
        assert_eq!(out.trim(), "equal", "{case}: {out}");
    }
    let path = dir.join("python.nir");
    let written =
        s2act_tests::interop::run_script("nir", "nir/roundtrip.py", &["write", path.to_str().expect("utf-8")], "");
    let expected: serde_json::Value = serde_json::from_str(&written).expect("json");
    let ours = nirfile::read(std::fs::read(&path).expect("file")).expect("we read nir.write's file");
    assert_eq!(describe(&ours.graph), expected);
    // And the graph it wrote is a spiking chain that compiles.
    import_nir(&ours.graph, &options("python.nir", 64)).expect("imports");
    let _ = std::fs::remove_dir_all(&dir);
}

/// A graph as JSON: per node its type and parameters (shape, dtype, values), and the edges,
/// recursively; the form `roundtrip.py` prints and compares.
fn describe(g: &NirGraph) -> serde_json::Value {
    let nodes: serde_json::Map<String, serde_json::Value> = g
        .nodes
        .iter()
        .map(|(k, n)| {
            let mut params: serde_json::Map<String, serde_json::Value> = n
                .params
                .iter()
                .map(|(p, a)| {
                    (p.clone(), serde_json::json!({"shape": a.shape, "dtype": a.dtype_name(), "values": a.to_f64()}))
                })
                .collect();
            if let Some(inner) = &n.graph {
                params.insert("graph".into(), describe(inner));
            }
            (k.clone(), serde_json::json!({"type": n.kind, "params": params}))
        })
        .collect();
    let mut edges: Vec<(String, String)> = g.edges.clone();
    edges.sort();
    serde_json::json!({"nodes": nodes, "edges": edges})
}

/// `input(n) → nodes… → output(n_out)` as one chain.
fn chain_graph(n: i64, nodes: Vec<(&str, Node)>, n_out: i64) -> NirGraph {
    let mut g = NirGraph::default();
    g.nodes.insert("in".into(), Node::new("Input", [("shape", Array::i64(vec![n]))]));
    g.nodes.insert("out".into(), Node::new("Output", [("shape", Array::i64(vec![n_out]))]));
    let mut prev = "in".to_string();
    for (name, node) in nodes {
        g.nodes.insert(name.into(), node);
        g.edges.push((prev, name.into()));
        prev = name.into();
    }
    g.edges.push((prev, "out".into()));
    g
}

fn lif(n: usize) -> Node {
    Node::new(
        "LIF",
        [("tau", arr(&[2e-3])), ("r", arr(&[10.0])), ("v_leak", arr(&[0.0])), ("v_threshold", arr(&vec![1.0; n]))],
    )
}

#[test]
fn bad_or_unusual_graphs_get_errors_or_the_right_program_never_a_panic() {
    use s2act_ir::program::Decode;
    let o = options("edge.nir", 16);
    // A Scale after the last neuron is a linear map too: the output is a readout's voltage.
    let g = chain_graph(2, vec![("lif", lif(2)), ("s", Node::new("Scale", [("scale", arr(&[2.0, 3.0]))]))], 2);
    let p = import_nir(&g, &o).expect("imports").program;
    assert!(matches!(p.outputs[0].decode, Decode::Voltage { .. }), "{:?}", p.outputs[0].decode);
    // Without it, the spikes are the output.
    let p = import_nir(&chain_graph(2, vec![("lif", lif(2))], 2), &o).expect("imports").program;
    assert!(matches!(p.outputs[0].decode, Decode::Spikes { .. }));
    // A duplicated edge is the same edge.
    let mut g = chain_graph(2, vec![("lif", lif(2))], 2);
    g.edges.push(("in".into(), "lif".into()));
    import_nir(&g, &o).expect("a repeated edge is not a branch");
    // No input values, a NaN weight, a one-to-one connection too wide to materialize.
    let e = import_nir(&chain_graph(0, vec![("lif", lif(0))], 0), &o).err().expect("empty");
    assert!(e.to_string().contains("`in`: declares no input values"), "{e}");
    let affine = Node::new(
        "Affine",
        [("weight", Array::f32_shaped(vec![2, 2], vec![1.0, f32::NAN, 0.0, 1.0])), ("bias", Array::f32(vec![0.0; 2]))],
    );
    let e = import_nir(&chain_graph(2, vec![("fc", affine), ("lif", lif(2))], 2), &o).err().expect("NaN");
    assert!(e.to_string().contains("NIR node `fc`: `weight` element 1 is NaN"), "{e}");
    let e = import_nir(&chain_graph(5000, vec![("lif", lif(5000))], 5000), &o).err().expect("too wide");
    assert!(e.to_string().contains("one to one to 5000 values"), "{e}");
    // A membrane time constant the 12-bit decay cannot hold is imported with a warning.
    let slow = Node::new(
        "LIF",
        [("tau", arr(&[1.0])), ("r", arr(&[1.0])), ("v_leak", arr(&[0.0])), ("v_threshold", arr(&[0.1]))],
    );
    let fast = Node::new(
        "LIF",
        [("tau", arr(&[5e-5])), ("r", arr(&[1.0])), ("v_leak", arr(&[0.0])), ("v_threshold", arr(&[0.1]))],
    );
    let euler = NirImportOptions { discretization: Discretization::Euler, ..options("edge.nir", 16) };
    let e = import_nir(&chain_graph(1, vec![("fast", fast)], 1), &euler).err().expect("unstable");
    assert!(e.to_string().contains("shorter than dt = 0.0001 s"), "{e}");
    let r = import_nir(&chain_graph(1, vec![("slow", slow)], 1), &o).expect("imports");
    assert!(r.layers[0].warnings.iter().any(|w| w.contains("no leak at all")), "{:?}", r.layers[0].warnings);
}
