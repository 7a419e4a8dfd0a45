//! The compiler's entry points, on one screen: import, then the pass pipeline.

use std::path::Path;

use s2act_ir::Graph;

use crate::onnx::{ImportError, import_onnx};
use crate::optimize::EgraphLimits;
use crate::passes::{PassError, PassManager, PassReport, optimize_pipeline};

/// Any compile failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompileError {
    /// The ONNX file could not be imported.
    #[error(transparent)]
    Import(#[from] ImportError),
    /// A pass failed.
    #[error(transparent)]
    Pass(#[from] PassError),
}

/// Front-half options.
#[derive(Clone, Copy, Debug, Default)]
pub struct OptimizeOptions {
    /// E-graph runner limits of activation recognition.
    pub egraph: EgraphLimits,
}

/// Runs the optimisation pipeline on an imported graph (to phase `optimized`), calling
/// `after(pass, graph)` after every pass for dumps.
pub fn optimize(
    graph: &mut Graph,
    options: &OptimizeOptions,
    after: impl FnMut(&str, &Graph),
) -> Result<Vec<PassReport>, PassError> {
    PassManager::new(optimize_pipeline(options.egraph)).run(graph, after)
}

/// Imports ONNX bytes and optimises them.
pub fn import_and_optimize(bytes: &[u8], options: &OptimizeOptions) -> Result<(Graph, Vec<PassReport>), CompileError> {
    let mut graph = import_onnx(bytes)?;
    let reports = optimize(&mut graph, options, |_, _| {})?;
    Ok((graph, reports))
}

/// Whether a file looks like an ONNX model rather than a text or JSON graph (by extension,
/// then by content: ONNX files are binary protobuf).
pub fn is_onnx_file(path: &Path, bytes: &[u8]) -> bool {
    match path.extension().and_then(|e| e.to_str()) {
        Some("onnx") => true,
        Some("s2ir" | "json") => false,
        _ => std::str::from_utf8(bytes).is_err(),
    }
}
