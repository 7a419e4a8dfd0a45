//! ONNX front-half suites: the committed case files match their generator; the IR after every
//! pass is snapshotted for every case in `tests/cases/onnx/`; the optimized graph computes the
//! same function as the imported one; bad models give located errors (snapshotted).

use s2act_compiler::onnx::import_onnx;
use s2act_compiler::passes::PassManager;
use s2act_compiler::pipeline::front_half;
use s2act_ir::{Form, Graph, Tensor, print};
use s2act_tests::onnx_cases::{all_cases, error_cases};
use s2act_tests::{random_rows, workspace_root};

fn case_bytes(path: &std::path::Path) -> Vec<u8> {
    std::fs::read(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

#[test]
fn onnx_case_files_match_their_generator() {
    let dir = workspace_root().join("tests/cases/onnx");
    for case in all_cases() {
        let path = dir.join(format!("{}.onnx", case.name));
        let committed = std::fs::read(&path).unwrap_or_else(|_| {
            panic!("{} is missing: run `cargo run -p s2act-tests --bin make-onnx-cases`", path.display())
        });
        assert!(
            committed == case.bytes,
            "{} is stale: run `cargo run -p s2act-tests --bin make-onnx-cases`",
            path.display()
        );
    }
}

/// The IR after import and after every pass that changed it, with the pass notes.
fn pass_by_pass(bytes: &[u8]) -> String {
    let mut graph = import_onnx(bytes).expect("imports");
    let mut out = format!("== import\n{}", print(&graph, Form::Summary));
    let mut dumps: Vec<(String, String)> = Vec::new();
    let result = PassManager::new(front_half(&Default::default())).run(&mut graph, |pass, g| {
        dumps.push((pass.to_string(), print(g, Form::Summary)));
    });
    let reports = match result {
        Ok(r) => r,
        Err(e) => return format!("{out}== compile error\n{e}\n"),
    };
    let mut last = String::new();
    for ((pass, text), report) in dumps.into_iter().zip(reports) {
        let notes = if report.notes.is_empty() { String::new() } else { format!(": {}", report.notes.join("; ")) };
        if text == last || !report.changed {
            out.push_str(&format!("== {pass} (unchanged){notes}\n"));
        } else {
            out.push_str(&format!("== {pass}{notes}\n{text}"));
        }
        last = text;
    }
    out
}

#[test]
fn onnx_cases_after_each_pass() {
    insta::glob!("../cases/onnx", "*.onnx", |path| {
        insta::assert_snapshot!(pass_by_pass(&case_bytes(path)));
    });
}

fn run(graph: &Graph, rows: &[Vec<f32>]) -> Vec<Vec<f32>> {
    s2act_compiler::interp::eval_rows(graph, rows).expect("evaluates").remove(0)
}

#[test]
fn optimized_graphs_compute_what_the_imported_ones_do() {
    for case in all_cases() {
        let imported = import_onnx(&case.bytes).expect("imports");
        let mut optimized = imported.clone();
        if PassManager::new(front_half(&Default::default())).run(&mut optimized, |_, _| {}).is_err() {
            continue; // The unsupported-operator case is covered by its snapshot.
        }
        let width = imported[imported.inputs[0]].outputs[0].shape.iter().skip(1).map(|d| d.fixed().unwrap()).product();
        let rows = random_rows(64, width, 11);
        let shape = imported[imported.inputs[0]].outputs[0]
            .shape
            .iter()
            .skip(1)
            .map(|d| d.fixed().unwrap())
            .collect::<Vec<_>>();
        let (a, b) = if shape.len() == 1 {
            (run(&imported, &rows), run(&optimized, &rows))
        } else {
            let mut full = vec![rows.len()];
            full.extend(&shape);
            let x = Tensor::from_f32(full, rows.concat());
            let ea = s2act_compiler::interp::eval(&imported, std::slice::from_ref(&x)).unwrap()[0].to_f64_vec();
            let eb = s2act_compiler::interp::eval(&optimized, &[x]).unwrap()[0].to_f64_vec();
            (vec![ea.iter().map(|&v| v as f32).collect()], vec![eb.iter().map(|&v| v as f32).collect()])
        };
        let scale = a.iter().flatten().fold(1.0f32, |m, v| m.max(v.abs()));
        let worst = a.iter().flatten().zip(b.iter().flatten()).map(|(x, y)| (x - y).abs()).fold(0.0f32, f32::max);
        assert!(worst <= 1e-5 * scale, "{}: optimized graph differs by {worst} (output scale {scale})", case.name);
    }
}

#[test]
fn bad_onnx_models_give_located_errors() {
    for (name, bytes) in error_cases() {
        let rendered = match import_onnx(&bytes) {
            Err(e) => format!("import error: {e}"),
            Ok(mut g) => match PassManager::new(front_half(&Default::default())).run(&mut g, |_, _| {}) {
                Err(e) => format!("compile error: {e}"),
                Ok(_) => "no error".to_string(),
            },
        };
        insta::assert_snapshot!(format!("onnx_error_{name}"), rendered);
    }
}

/// A one-layer model `y = x Wᵀ + b` with one weight replaced by `bad`.
fn linear_with_weight(bad: f32) -> Vec<u8> {
    let mut m = s2act_onnx::ModelBuilder::new("bad-weight", 18);
    m.input("obs", s2act_ir::DType::F32, &[s2act_ir::Dim::Sym("batch".into()), s2act_ir::Dim::Fixed(3)]);
    let mut weight = vec![0.5f32; 6];
    weight[4] = bad;
    let y = s2act_onnx::export::write_linear(&mut m, "fc", "obs", &weight, &[0.1, -0.1]);
    m.output(&y, s2act_ir::DType::F32, &[s2act_ir::Dim::Sym("batch".into()), s2act_ir::Dim::Fixed(2)]);
    m.to_bytes()
}

#[test]
fn onnx_import_refuses_non_finite_weights_naming_tensor_node_and_element() {
    for (bad, shown) in [(f32::NAN, "NaN"), (f32::INFINITY, "inf"), (f32::NEG_INFINITY, "-inf")] {
        let err = import_onnx(&linear_with_weight(bad)).unwrap_err().to_string();
        assert_eq!(
            err,
            format!(
                "initializer `fc.weight` read by node `/fc/Gemm` (Gemm): element 4 [1, 1] is {shown}; weights and biases must be finite numbers"
            )
        );
    }
    assert!(import_onnx(&linear_with_weight(-1e6)).is_ok(), "a large finite weight is not refused at import");
}

/// `fc1 → op(h, 0 …) → fc2` for an element-wise `op` with the given extra operands.
fn between_layers(op: &str, extra: &[&str]) -> Vec<u8> {
    let mut m = s2act_onnx::ModelBuilder::new("clamp", 18);
    let batch = || s2act_ir::Dim::Sym("batch".into());
    m.input("obs", s2act_ir::DType::F32, &[batch(), s2act_ir::Dim::Fixed(2)]);
    let h = s2act_onnx::export::write_linear(&mut m, "fc1", "obs", &[0.5, -1.0, 1.0, 0.25], &[0.1, -0.2]);
    m.init_f32("zero", &[], &[0.0]);
    let mut inputs = vec![h.as_str()];
    inputs.extend_from_slice(extra);
    m.named_node(&format!("/act/{op}"), op, &inputs, &["a"], &[]);
    let y = s2act_onnx::export::write_linear(&mut m, "fc2", "a", &[1.0, -1.0], &[0.0]);
    m.output(&y, s2act_ir::DType::F32, &[batch(), s2act_ir::Dim::Fixed(1)]);
    m.to_bytes()
}

#[test]
fn onnx_max_and_clip_with_zero_become_relu_and_min_with_three_operands_is_refused() {
    for (op, extra) in [("Max", &["zero"][..]), ("Clip", &["zero"][..])] {
        let graph = s2act_compiler::import(&between_layers(op, extra)).unwrap_or_else(|e| panic!("{op}: {e}"));
        let relus = graph.node_ids().into_iter().filter(|&n| matches!(graph[n].op, s2act_ir::Op::Relu)).count();
        assert_eq!(relus, 1, "{op}: {}", print(&graph, Form::Summary));
    }
    let err = import_onnx(&between_layers("Min", &["zero", "zero"])).unwrap_err().to_string();
    assert!(err.contains("Min with 3 operands is not supported (s2act reads two)"), "{err}");
}
