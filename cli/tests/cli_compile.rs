//! Runs `s2act-compile` and `s2act ir eval` on the ONNX case files: outputs, dumps, reports,
//! exit codes and error messages.

use std::path::PathBuf;
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn onnx(name: &str) -> String {
    root().join("tests/cases/onnx").join(format!("{name}.onnx")).to_string_lossy().into_owned()
}

fn tmp(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-cli-compile-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    dir.join(name)
}

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().expect("running the binary")
}

fn compile(args: &[&str]) -> Output {
    run(env!("CARGO_BIN_EXE_s2act-compile"), args)
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn compile_emits_optimized_ir_and_a_report() {
    let out = tmp("actor.s2ir");
    let report = tmp("report.json");
    let o = compile(&[
        &onnx("actor-soft-rellif-plain-30-64-64-5"),
        "-o",
        out.to_str().unwrap(),
        "--emit",
        "ir",
        "--report",
        report.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let graph = s2act_ir::parse(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(graph.phase, s2act_ir::Phase::Optimized);
    assert_eq!(graph.node_ids().iter().filter(|&&n| matches!(graph[n].op, s2act_ir::Op::SoftRellif(_))).count(), 2);
    let r: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    let passes = r["passes"].as_array().unwrap();
    let recognize = passes.iter().find(|p| p["pass"] == "recognize-activations").unwrap();
    assert!(recognize["notes"][0].as_str().unwrap().contains("egg stopped: saturated"), "{recognize}");
    assert!(passes.iter().all(|p| p["micros"].is_u64()));
}

#[test]
fn dump_after_prints_the_graph_and_rejects_unknown_passes() {
    let out = tmp("dump.s2ir");
    let o = compile(&[&onnx("matmul-add-relu"), "-o", out.to_str().unwrap(), "--dump-after", "canonicalize-dense"]);
    assert!(o.status.success());
    let err = text(&o.stderr);
    assert!(err.contains("// after canonicalize-dense"), "{err}");
    assert!(err.contains("= dense(%0)"), "{err}");

    let o = compile(&[&onnx("matmul-add-relu"), "-o", out.to_str().unwrap(), "--dump-after", "inline-everything"]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(err.contains("unknown pass `inline-everything`"), "{err}");
    assert!(err.contains("recognize-activations"), "the valid names are listed: {err}");
}

#[test]
fn unsupported_operators_are_all_listed_and_nothing_is_written() {
    let out = tmp("unsupported.s2ir");
    let _ = std::fs::remove_file(&out);
    let o = compile(&[&onnx("unsupported-operators"), "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(err.contains("2 node(s) cannot be compiled"), "{err}");
    assert!(err.contains("`/LeakyRelu`: ONNX operator `LeakyRelu`"), "{err}");
    assert!(err.contains("`/LayerNorm`: ONNX operator `LayerNormalization`"), "{err}");
    assert!(!out.exists(), "a failed compile must not leave an output file");
}

#[test]
fn compile_refuses_files_that_are_not_onnx() {
    let o = compile(&[
        &root().join("tests/cases/ir/mlp-relu.s2ir").to_string_lossy(),
        "-o",
        tmp("x.s2ir").to_str().unwrap(),
    ]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("not an ONNX model: the file is text"), "{}", text(&o.stderr));
    let o = compile(&["/nonexistent/model.onnx"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("reading /nonexistent/model.onnx"));
}

#[test]
fn ir_eval_runs_onnx_and_ir_files_alike() {
    let obs = tmp("obs.json");
    std::fs::write(&obs, "[[0.1, -0.2, 0.3, -0.4], [1, 0, 0, 1]]").unwrap();
    let onnx_out = run(
        env!("CARGO_BIN_EXE_s2act"),
        &["ir", "eval", &onnx("matmul-add-relu"), "--input", obs.to_str().unwrap(), "--json"],
    );
    assert!(onnx_out.status.success(), "{}", text(&onnx_out.stderr));
    let v: serde_json::Value = serde_json::from_slice(&onnx_out.stdout).unwrap();
    assert_eq!(v.as_array().unwrap().len(), 2);
    assert_eq!(v[0]["out"].as_array().unwrap().len(), 3);

    let ir = tmp("mm.s2ir");
    assert!(compile(&[&onnx("matmul-add-relu"), "-o", ir.to_str().unwrap(), "--emit", "ir"]).status.success());
    let ir_out = run(
        env!("CARGO_BIN_EXE_s2act"),
        &["ir", "eval", ir.to_str().unwrap(), "--input", obs.to_str().unwrap(), "--json"],
    );
    assert_eq!(serde_json::from_slice::<serde_json::Value>(&ir_out.stdout).unwrap(), v);

    std::fs::write(&obs, "[0.1, \"x\", 0.3, 0.4]").unwrap();
    let bad =
        run(env!("CARGO_BIN_EXE_s2act"), &["ir", "eval", &onnx("matmul-add-relu"), "--input", obs.to_str().unwrap()]);
    assert_eq!(bad.status.code(), Some(2));
    assert!(text(&bad.stderr).contains("value 1: expected a finite number"), "{}", text(&bad.stderr));
}

#[test]
fn compile_emits_a_valid_program_by_default_and_program_show_diff_read_it() {
    let out = tmp("actor.program.json");
    let o = compile(&[&onnx("actor-relu-6-64-64-5"), "-o", out.to_str().unwrap(), "--timesteps", "32"]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    let program = s2act_ir::program::Program::from_json(&std::fs::read_to_string(&out).unwrap()).unwrap();
    assert_eq!(program.timesteps, 32);
    assert_eq!(program.head, s2act_ir::program::Head::Categorical { n: 5 });

    let show = run(env!("CARGO_BIN_EXE_s2act"), &["program", "show", out.to_str().unwrap()]);
    assert!(show.status.success());
    let table = text(&show.stdout);
    assert!(table.contains("board kapoho-bay, 2 core(s) on 1 chip(s), 32 time steps per inference"), "{table}");
    assert!(table.contains("/fc1/Gemm"), "{table}");

    let same = run(env!("CARGO_BIN_EXE_s2act"), &["program", "diff", out.to_str().unwrap(), out.to_str().unwrap()]);
    assert_eq!(same.status.code(), Some(0));
    let other = tmp("actor64.program.json");
    assert!(compile(&[&onnx("actor-relu-6-64-64-5"), "-o", other.to_str().unwrap()]).status.success());
    let d = run(
        env!("CARGO_BIN_EXE_s2act"),
        &["program", "diff", out.to_str().unwrap(), other.to_str().unwrap(), "--json"],
    );
    assert_eq!(d.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&d.stdout).unwrap();
    assert!(
        v["program"].as_array().unwrap().iter().any(|l| l.as_str().unwrap().starts_with("timesteps: 32 -> 64")),
        "{v}"
    );
}

#[test]
fn an_invalid_program_lists_every_problem() {
    let out = tmp("broken.program.json");
    assert!(compile(&[&onnx("matmul-add-relu"), "-o", out.to_str().unwrap()]).status.success());
    let mut v: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&out).unwrap()).unwrap();
    v["timesteps"] = serde_json::json!(0);
    v["cores"][0]["vth_profiles"][0] = serde_json::json!(200000);
    std::fs::write(&out, v.to_string()).unwrap();
    let o = run(env!("CARGO_BIN_EXE_s2act"), &["program", "show", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(err.contains("timesteps must be at least 1"), "{err}");
    assert!(err.contains("vth_mant 200000, outside 1..=131071"), "{err}");
}

#[test]
fn compile_refuses_an_output_error_above_max_error_and_writes_nothing() {
    let out = tmp("max-error.program.json");
    let _ = std::fs::remove_file(&out);
    // Every quantized graph has some error, so a bound of 1e-12 always refuses.
    let o = compile(&[&onnx("matmul-add-relu"), "--max-error", "1e-12", "-o", out.to_str().unwrap()]);
    assert_eq!(o.status.code(), Some(2));
    let err = text(&o.stderr);
    assert!(err.contains("the quantized graph's output error is"), "{err}");
    assert!(err.contains("above --max-error 0.000000000001"), "{err}");
    assert!(!out.exists(), "a refused compile must not leave an output file");
    // The default bound (0.1) passes the same model.
    let o = compile(&[&onnx("matmul-add-relu"), "-o", out.to_str().unwrap()]);
    assert!(o.status.success(), "{}", text(&o.stderr));
    assert!(out.exists());
    let o = compile(&[&onnx("matmul-add-relu"), "--max-error", "0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(text(&o.stderr).contains("is not a positive relative error"), "{}", text(&o.stderr));
}

#[test]
fn compile_emits_a_program_for_every_torch_exported_activation_form() {
    let forms: Vec<String> = std::fs::read_dir(root().join("tests/cases/onnx"))
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter_map(|p| p.file_stem()?.to_str().filter(|s| s.starts_with("torch-")).map(str::to_string))
        .collect();
    assert!(forms.len() >= 10, "only {forms:?}");
    for form in forms {
        let out = tmp(&format!("{form}.program.json"));
        let o = compile(&[&onnx(&form), "-o", out.to_str().unwrap(), "--timings"]);
        assert!(o.status.success(), "{form}: {}", text(&o.stderr));
        s2act_ir::program::Program::from_json(&std::fs::read_to_string(&out).unwrap())
            .unwrap_or_else(|e| panic!("{form}: {e}"));
        // The timings carry the recognition notes: each hidden layer's activation and how.
        let timings = text(&o.stderr);
        let how = timings.matches(" by rules ").count() + timings.matches(" by fit ").count();
        assert_eq!(how, 2, "{form}: {timings}");
    }
}
