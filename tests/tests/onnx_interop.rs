//! Interop suite for the compiler's front half, against things we did not write: the Python
//! `onnx` package builds exporter-shaped models (committed as `tests/cases/onnx/py-*.onnx`,
//! regenerated and compared here), torch itself exported `tests/cases/onnx/torch-*.onnx` (by
//! `tests/interop/onnx/export_torch_forms.py`, not rerun here: torch is not installed in CI),
//! `onnx.checker` validates the models our Rust builder
//! writes, and onnxruntime evaluates every original model on random inputs, which the
//! optimized IR, run by our interpreter, must match within 1e-5 relative error.
//!
//! Relative error is measured against the output's scale: `max |ours − ort| ≤ 1e-5 ·
//! max(1, max |ort|)` over a batch of 64 observations uniform in [−1, 1].

#![allow(clippy::print_stderr)] // each case's largest difference is reported for the record

use std::path::PathBuf;

use s2act_ir::{Dim, Tensor};
use s2act_tests::interop::run_script;
use s2act_tests::{random_rows, workspace_root};

fn case_dir() -> PathBuf {
    workspace_root().join("tests/cases/onnx")
}

fn all_case_files() -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(case_dir())
        .unwrap()
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "onnx"))
        .collect();
    v.sort();
    v
}

#[test]
fn python_generated_cases_are_up_to_date() {
    let out = workspace_root().join("target/interop/onnx-cases");
    let listed = run_script("onnx", "onnx/make_cases.py", &[out.to_str().unwrap()], "");
    let names: Vec<&str> = listed.lines().collect();
    assert!(names.len() >= 6, "make_cases.py wrote only {names:?}");
    for name in names {
        let fresh = std::fs::read(out.join(format!("{name}.onnx"))).unwrap();
        let committed = std::fs::read(case_dir().join(format!("{name}.onnx")))
            .unwrap_or_else(|_| panic!("{name}.onnx is not committed: copy it from {}", out.display()));
        assert!(
            fresh == committed,
            "{name}.onnx differs from what make_cases.py writes now: copy it from {}",
            out.display()
        );
    }
}

#[test]
fn rust_written_models_pass_the_onnx_checker() {
    let requests: String = s2act_tests::onnx_cases::all_cases()
        .iter()
        .map(|c| format!("{}\n", serde_json::json!({ "check": case_dir().join(format!("{}.onnx", c.name)) })))
        .collect();
    let replies = run_script("onnx", "onnx/run_ort.py", &[], &requests);
    for (case, reply) in s2act_tests::onnx_cases::all_cases().iter().zip(replies.lines()) {
        let v: serde_json::Value = serde_json::from_str(reply).unwrap();
        assert_eq!(v["ok"], true, "{}: onnx.checker rejects it: {}", case.name, v["error"]);
    }
}

#[test]
fn optimized_ir_matches_onnxruntime_on_every_case() {
    let mut requests = String::new();
    let mut ours = Vec::new();
    for path in all_case_files() {
        let bytes = std::fs::read(&path).unwrap();
        let Ok(graph) = s2act_compiler::import(&bytes) else {
            // Only the deliberately unsupported case fails to compile; its snapshot covers it.
            assert!(path.to_string_lossy().contains("unsupported"), "{} does not compile", path.display());
            continue;
        };
        let ty = &graph[graph.inputs[0]].outputs[0];
        let feature: Vec<usize> = ty.shape.iter().skip(1).map(|d| d.fixed().expect("fixed features")).collect();
        assert!(matches!(ty.shape[0], Dim::Sym(_)), "{}: the batch must be symbolic", path.display());
        let width: usize = feature.iter().product();
        let rows = random_rows(64, width, 2026);
        let mut shape = vec![rows.len()];
        shape.extend(&feature);
        let x = Tensor::from_f32(shape, rows.concat());
        let out = s2act_compiler::interp::eval(&graph, &[x]).unwrap().remove(0).to_f64_vec();
        requests.push_str(&format!("{}\n", serde_json::json!({ "model": path, "obs": rows, "shape": feature })));
        ours.push((path, out));
    }
    let replies = run_script("onnx", "onnx/run_ort.py", &[], &requests);
    let replies: Vec<&str> = replies.lines().collect();
    assert_eq!(replies.len(), ours.len());
    for ((path, mine), reply) in ours.iter().zip(replies) {
        let v: serde_json::Value = serde_json::from_str(reply).unwrap();
        let outputs = v["outputs"].as_object().unwrap();
        let reference: Vec<f64> = outputs
            .values()
            .next()
            .unwrap()
            .as_array()
            .unwrap()
            .iter()
            .flat_map(|r| r.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()))
            .collect();
        assert_eq!(reference.len(), mine.len(), "{}", path.display());
        let scale = reference.iter().fold(1.0f64, |m, x| m.max(x.abs()));
        let worst = reference.iter().zip(mine).map(|(a, b)| (a - b).abs()).fold(0.0, f64::max);
        assert!(
            worst <= 1e-5 * scale,
            "{}: optimized IR differs from onnxruntime by {worst:e} (scale {scale})",
            path.display()
        );
        eprintln!(
            "{}: max |ours - onnxruntime| = {worst:.2e} (output scale {scale:.3})",
            path.file_name().unwrap().to_string_lossy()
        );
    }
}
