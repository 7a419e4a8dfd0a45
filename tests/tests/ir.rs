//! IR suites: printed snapshots of every case in `tests/cases/ir/`, text and JSON round trips,
//! verifier and parser error snapshots for `tests/cases/ir-errors/`, and diffs.

use s2act_ir::{Form, Graph, parse, print, verify};
use s2act_tests::{read_case, render_ir_failure};

fn load(path: &std::path::Path) -> Graph {
    let graph = parse(&read_case(path)).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    if let Err(d) = verify(&graph) {
        panic!("{} does not verify:\n{}", path.display(), s2act_ir::render_diagnostics(&d));
    }
    graph
}

#[test]
fn ir_cases_print_in_summary_form() {
    insta::glob!("../cases/ir", "*.s2ir", |path| {
        insta::assert_snapshot!(print(&load(path), Form::Summary));
    });
}

#[test]
fn ir_cases_round_trip_through_text() {
    insta::glob!("../cases/ir", "*.s2ir", |path| {
        let graph = load(path);
        let text = print(&graph, Form::Full);
        let back = parse(&text).unwrap_or_else(|e| panic!("{}: reparse: {e}\n{text}", path.display()));
        assert_eq!(back, graph, "{}: parse(print(g)) != g", path.display());
        assert_eq!(print(&back, Form::Full), text, "{}: printing is not idempotent", path.display());
    });
}

#[test]
fn ir_cases_round_trip_through_json() {
    insta::glob!("../cases/ir", "*.s2ir", |path| {
        let graph = load(path);
        let json = serde_json::to_string(&graph).expect("serializing");
        let back: Graph = serde_json::from_str(&json).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert_eq!(back, graph, "{}: JSON round trip differs", path.display());
        assert_eq!(back.node_ids(), graph.node_ids(), "{}: JSON must keep node ids", path.display());
    });
}

#[test]
fn ir_error_cases_are_reported_at_their_location() {
    insta::glob!("../cases/ir-errors", "*.s2ir", |path| {
        insta::assert_snapshot!(render_ir_failure(&read_case(path)));
    });
}

/// Graphs that parse but do not verify must still print and parse back unchanged: `ir show`
/// is how users look at a broken graph (found by the `parse_ir` fuzzer: an output node read
/// by another node was printed among the live nodes, reordering the graph's outputs).
#[test]
fn ir_error_cases_that_parse_round_trip_through_text() {
    let mut parsed = 0;
    insta::glob!("../cases/ir-errors", "*.s2ir", |path| {
        let Ok(graph) = parse(&read_case(path)) else { return };
        parsed += 1;
        let text = print(&graph, Form::Full);
        let back = parse(&text).unwrap_or_else(|e| panic!("{}: reparse: {e}\n{text}", path.display()));
        assert_eq!(back, graph, "{}: parse(print(g)) != g\n{text}", path.display());
        assert_eq!(print(&back, Form::Full), text, "{}: printing is not idempotent", path.display());
    });
    assert!(parsed >= 5, "only {parsed} error cases parse; the structural ones should");
}

/// A NaN attribute is equal to itself (by bits), so such a graph round-trips; a different
/// float, or a NaN with another payload, still makes graphs differ (a `parse_ir` fuzzer find).
/// Other floats compare by value, as `==` does.
#[test]
fn float_attributes_compare_by_bits() {
    let graph = |alpha: &str| {
        let text = format!(
            "graph @g {{\n  %0 = input {{name=\"x\"}} : f32[N,2]\n  \
             %1 = const {{value=tensor<f32[3,2]>[1, 2, 3, 4, 5, 6]}} : f32[3,2]\n  \
             %2 = gemm(%0, %1) {{alpha={alpha}, beta=1.0, trans_a=false, trans_b=true}} : f32[N,3] @\"/fc\"\n  \
             %3 = output(%2) {{name=\"y\"}} : f32[N,3]\n}}\n"
        );
        parse(&text).unwrap_or_else(|e| panic!("{e}\n{text}"))
    };
    let nan = graph("nan");
    assert_eq!(nan, nan.clone());
    assert_eq!(parse(&print(&nan, Form::Full)).unwrap(), nan);
    assert_ne!(nan, graph("nan:0x7ff8000000000001"));
    assert_ne!(nan, graph("1.0"));
    assert_eq!(graph("-0.0"), graph("-0.0"));
}

#[test]
fn ir_diff_of_case_pairs() {
    insta::glob!("../cases/ir-diff", "*.a.s2ir", |path| {
        let b_path = path.with_file_name(path.file_name().unwrap().to_string_lossy().replace(".a.", ".b."));
        let (a, b) = (load(path), load(&b_path));
        let d = s2act_ir::diff(&a, &b);
        let json = serde_json::to_string_pretty(&d).unwrap();
        insta::assert_snapshot!(format!("{d}\n{json}"));
    });
}

#[test]
fn ir_diff_ignores_renumbering() {
    let path = s2act_tests::workspace_root().join("tests/cases/ir/soft-rellif-imported.s2ir");
    let graph = load(&path);
    let mut renumbered = graph.clone();
    renumbered.compact();
    assert!(s2act_ir::diff(&graph, &renumbered).is_empty());
    assert_eq!(graph, renumbered);
}
