//! Shared helpers for the workspace-level test suites: locating case files and running the
//! Python reference implementations of the interop suites.

pub mod interop;
pub mod onnx_cases;
pub mod passes;

use std::path::PathBuf;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ is inside the workspace").to_path_buf()
}

/// The repository's reference folder (`reference/`, provenance in its README), where the
/// golden traces and maps live.
pub fn reference_dir() -> PathBuf {
    workspace_root().join("reference")
}

/// Reads a case file, panicking with the path on failure (test helper).
pub fn read_case(path: &std::path::Path) -> String {
    std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()))
}

/// What a human reviews for a failing IR case: the parse error, or the graph printed with
/// each verifier diagnostic under its node followed by the list of diagnostics.
pub fn render_ir_failure(src: &str) -> String {
    match s2act_ir::parse(src) {
        Err(e) => format!("parse error at {e}\n"),
        Ok(graph) => match s2act_ir::verify(&graph) {
            Ok(()) => "no error: the case parses and verifies\n".to_string(),
            Err(diags) => {
                let mut notes: std::collections::HashMap<s2act_ir::NodeId, Vec<String>> = Default::default();
                for d in &diags {
                    if let Some(n) = d.node {
                        notes.entry(n).or_default().push(format!("error: {}", d.message));
                    }
                }
                let mut out = s2act_ir::text::print_annotated(&graph, &notes);
                out.push('\n');
                out.push_str(&s2act_ir::render_diagnostics(&diags));
                out
            }
        },
    }
}

/// `n` observation rows of `width` values, uniform in [−1, 1], from a seeded generator.
pub fn random_rows(n: usize, width: usize, seed: u64) -> Vec<Vec<f32>> {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| (0..width).map(|_| rng.random_range(-1.0f32..1.0)).collect()).collect()
}
