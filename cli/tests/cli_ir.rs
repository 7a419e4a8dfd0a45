//! Runs the `s2act` binary on the IR case files: output, exit codes and error messages.

use std::path::PathBuf;
use std::process::{Command, Output};

fn root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf()
}

fn case(rel: &str) -> String {
    root().join("tests/cases").join(rel).to_string_lossy().into_owned()
}

fn s2act(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2act")).args(args).output().expect("running s2act")
}

fn stdout(o: &Output) -> String {
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn help_is_available_for_every_ir_command() {
    for args in [
        &["--help"][..],
        &["ir", "--help"],
        &["ir", "show", "--help"],
        &["ir", "diff", "--help"],
        &["ir", "verify", "--help"],
    ] {
        let o = s2act(args);
        assert!(o.status.success(), "{args:?}: {}", stderr(&o));
        assert!(stdout(&o).contains("Usage:"), "{args:?}");
    }
    let o = s2act(&["ir", "diff", "--help"]);
    assert!(stdout(&o).contains("Exit status 0: no difference, 1: differences, 2: error"));
}

#[test]
fn ir_show_prints_summary_full_and_json() {
    let file = case("ir/mlp-relu.s2ir");
    let summary = s2act(&["ir", "show", &file]);
    assert!(summary.status.success(), "{}", stderr(&summary));
    assert!(stdout(&summary).starts_with("graph @mlp phase=optimized {"));

    let full = s2act(&["ir", "show", "--full", &file]);
    let reparsed = s2act_ir::parse(&stdout(&full)).expect("--full output parses");
    let original = s2act_ir::parse(&std::fs::read_to_string(&file).unwrap()).unwrap();
    assert_eq!(reparsed, original);

    let json = s2act(&["ir", "show", "--json", &file]);
    let from_json: s2act_ir::Graph = serde_json::from_slice(&json.stdout).expect("--json output is a graph");
    assert_eq!(from_json, original);
}

#[test]
fn ir_show_reads_json_files() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let json_path = dir.join("g.json");
    let json = s2act(&["ir", "show", "--json", &case("ir/shape-ops.s2ir")]);
    std::fs::write(&json_path, &json.stdout).unwrap();
    let o = s2act(&["ir", "verify", json_path.to_str().unwrap()]);
    assert!(o.status.success(), "{}", stderr(&o));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn ir_verify_accepts_every_good_case() {
    for entry in std::fs::read_dir(root().join("tests/cases/ir")).unwrap() {
        let path = entry.unwrap().path();
        let o = s2act(&["ir", "verify", path.to_str().unwrap()]);
        assert!(o.status.success(), "{}: {}", path.display(), stderr(&o));
        assert!(stdout(&o).starts_with("ok: "));
    }
}

#[test]
fn ir_verify_fails_with_status_2_naming_the_node() {
    let o = s2act(&["ir", "verify", &case("ir-errors/shape-mismatch.s2ir")]);
    assert_eq!(o.status.code(), Some(2));
    let err = stderr(&o);
    assert!(err.contains("3 problem(s) found"), "{err}");
    assert!(err.contains("%1 `/fc/Gemm`: shape mismatch"), "{err}");
    // The graph is printed with the problem under the node.
    assert!(stdout(&o).contains("// error: shape mismatch: shapes [N,4] and [5] do not broadcast"));

    let json = s2act(&["ir", "verify", "--json", &case("ir-errors/cycle.s2ir")]);
    assert_eq!(json.status.code(), Some(2));
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["ok"], false);
    // A cycle is reported once, at its lowest node, naming the others on it.
    assert_eq!(v["diagnostics"][0]["onnx_name"], "/a");
    let message = v["diagnostics"][0]["message"].as_str().unwrap_or_default();
    assert!(message.contains("on a cycle with %2, %3"), "{v}");
}

#[test]
fn bad_files_fail_with_status_2_and_a_location() {
    let o = s2act(&["ir", "show", &case("ir-errors/truncated.s2ir")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("truncated.s2ir:4:1: expected `,` or `]` in tensor elements, found end of input"),
        "{}",
        stderr(&o)
    );

    let o = s2act(&["ir", "show", &case("ir-errors/unknown-op.s2ir")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("unknown-op.s2ir:3:8: unknown op `frobnicate`"));

    let o = s2act(&["ir", "show", "/nonexistent/graph.s2ir"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("reading /nonexistent/graph.s2ir"));

    // A binary file that is not ONNX: it is tried as ONNX (binary protobuf) and refused.
    let o = s2act(&["ir", "show", env!("CARGO_BIN_EXE_s2act")]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("not an ONNX model"), "{}", stderr(&o));
}

#[test]
fn ir_diff_exit_codes_follow_diff() {
    let a = case("ir-diff/retrain.a.s2ir");
    let b = case("ir-diff/retrain.b.s2ir");
    let same = s2act(&["ir", "diff", &a, &a]);
    assert_eq!(same.status.code(), Some(0));
    assert!(stdout(&same).contains("no differences"));

    let differ = s2act(&["ir", "diff", &a, &b]);
    assert_eq!(differ.status.code(), Some(1));
    assert!(stdout(&differ).contains("weight: 2 of 12 elements changed"));

    let json = s2act(&["ir", "diff", "--json", &a, &b]);
    assert_eq!(json.status.code(), Some(1));
    let v: serde_json::Value = serde_json::from_slice(&json.stdout).unwrap();
    assert_eq!(v["changed"][0]["changes"][0]["kind"], "weights");
    assert_eq!(v["changed"][0]["changes"][0]["n_changed"], 2);

    let missing = s2act(&["ir", "diff", &a, "/nonexistent.s2ir"]);
    assert_eq!(missing.status.code(), Some(2));
}
