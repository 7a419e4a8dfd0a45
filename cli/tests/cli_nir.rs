//! NIR in, NIR out and Lava out from the command line: `s2act-compile --emit nir`, a `.nir`
//! model compiled and driven by spike trains through `s2act run`, `--emit lava-netx`, and the
//! errors for graphs and programs that cannot be taken.

use std::path::PathBuf;
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-cli-nir-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn compile(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2act-compile")).args(args).output().expect("running s2act-compile")
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn path(p: &std::path::Path) -> &str {
    p.to_str().unwrap()
}

#[test]
fn an_onnx_actor_goes_out_as_nir_and_comes_back_in_as_a_program() {
    let onnx = root().join("tests/cases/onnx/actor-soft-rellif-plain-30-64-64-5.onnx");
    let nir = tmp("actor.nir");
    let o = compile(&[path(&onnx), "--emit", "nir", "-o", path(&nir)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("warning: NIR has no integers"), "{}", text(&o.stderr));
    let file = s2act_hdf5::nir::read(std::fs::read(&nir).unwrap()).unwrap();
    assert_eq!(file.graph.nodes["lif1"].kind, "LIF");
    let program = tmp("actor-from-nir.program.json");
    let o = compile(&[path(&nir), "-o", path(&program)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    s2act_ir::program::Program::from_json(&std::fs::read_to_string(&program).unwrap()).unwrap();
    let o = compile(&[path(&nir), "--emit", "nir", "-o", path(&tmp("again.nir"))]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("already NIR"), "{}", text(&o.stderr));
}

#[test]
fn the_nir_papers_lif_compiles_runs_on_spike_trains_and_exports_to_lava() {
    let corpus = root().join("reference/nir");
    let program = tmp("lif.program.json");
    let report = tmp("lif.json");
    let o = compile(&[
        path(&corpus.join("lif_norse.nir")),
        "--timesteps",
        "1000",
        "-o",
        path(&program),
        "--report",
        path(&report),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(r["layers"][0]["neuron"], "LIF");
    assert_eq!(r["layers"][0]["decay_v"], 161);
    // The paper's input train, one step per CSV row.
    let trains: Vec<Vec<u32>> = std::fs::read_to_string(corpus.join("lif_exact.csv"))
        .unwrap()
        .lines()
        .map(|l| if l.starts_with("1") { vec![0] } else { vec![] })
        .collect();
    let spikes = tmp("spikes.json");
    std::fs::write(&spikes, serde_json::to_string(&trains).unwrap()).unwrap();
    let trace = tmp("lif.csv");
    let o = Command::new(env!("CARGO_BIN_EXE_s2act"))
        .args(["run", path(&program), "--input-spikes", path(&spikes), "--probe", "1", "--trace", path(&trace)])
        .output()
        .unwrap();
    assert!(o.status.success(), "{}", text(&o.stderr));
    let steps: Vec<u32> = std::fs::read_to_string(&trace)
        .unwrap()
        .lines()
        .skip(1)
        .filter_map(|l| {
            let f: Vec<&str> = l.split(',').collect();
            (f[5] == "1").then(|| f[1].parse().unwrap())
        })
        .collect();
    assert_eq!(steps, [461, 511, 711, 761], "the steps Lava measured on Loihi 2");
    let net = tmp("lif.net");
    let o = compile(&[path(&corpus.join("lif_norse.nir")), "--emit", "lava-netx", "-o", path(&net)]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(s2act_hdf5::nir::is_hdf5(&std::fs::read(&net).unwrap()));
}

#[test]
fn graphs_and_programs_that_cannot_be_taken_list_every_reason_and_write_nothing() {
    let out = tmp("cnn.program.json");
    let o = compile(&[path(&root().join("reference/nir/cnn_sinabs.nir")), "-o", path(&out)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    for node in ["`0` (Conv2d)", "`2` (Conv2d)", "`5` (Conv2d)", "`4` (SumPool2d)", "`7` (SumPool2d)"] {
        assert!(err.contains(node), "{node} missing from:\n{err}");
    }
    assert!(!out.exists());
    let onnx = root().join("tests/cases/onnx/actor-soft-rellif-plain-30-64-64-5.onnx");
    let net = tmp("rate.net");
    let o = compile(&[path(&onnx), "--input-encoding", "rate", "--emit", "lava-netx", "-o", path(&net)]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    assert!(text(&o.stderr).contains("netx networks take input spikes"), "{}", text(&o.stderr));
    assert!(!net.exists());
}

/// An activation neither the rules nor the fit accept (swish, `x · σ(x)`): the error that
/// stops compilation comes with the fit's note on how far it is from the family.
#[test]
fn an_unrecognized_activation_is_reported_with_what_recognition_found() {
    use s2act_ir::{DType, Dim};
    use s2act_onnx::ModelBuilder;
    let mut m = ModelBuilder::new("main_graph", 17);
    m.input("obs", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(3)]);
    m.init_f32("w1", &[4, 3], &[0.5, -0.2, 0.1, 0.3, 0.8, -0.4, -0.6, 0.2, 0.9, 0.1, 0.1, 0.1]);
    m.init_f32("b1", &[4], &[0.1, -0.1, 0.2, 0.0]);
    m.init_f32("w2", &[2, 4], &[0.3, -0.5, 0.2, 0.7, -0.1, 0.4, 0.6, -0.3]);
    m.init_f32("b2", &[2], &[0.0, 0.1]);
    let trans_b = [("transB", s2act_onnx::NodeAttr::Int(1))];
    m.node("Gemm", &["obs", "w1", "b1"], &["h"], &trans_b);
    m.node("Sigmoid", &["h"], &["s"], &[]);
    m.node("Mul", &["h", "s"], &["a"], &[]);
    m.node("Gemm", &["a", "w2", "b2"], &["logits"], &trans_b);
    m.output("logits", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(2)]);
    let model = tmp("swish.onnx");
    std::fs::write(&model, m.to_bytes()).unwrap();
    let o = compile(&[path(&model), "-o", path(&tmp("swish.program.json")), "--no-chip-calibration"]);
    assert_eq!(o.status.code(), Some(2), "{}", text(&o.stderr));
    let err = text(&o.stderr);
    assert!(err.contains("note: activation recognition left these subgraphs as written"), "{err}");
    assert!(err.contains("not recognized"), "{err}");
}
