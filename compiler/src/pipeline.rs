//! The compiler's entry points, on one screen: import, then the pass pipeline.

use std::path::Path;

use s2act_ir::Graph;

use s2act_ir::program::{Board, Program, Provenance};

use crate::emit::{EmitError, emit_program};
use crate::onnx::{ImportError, import_onnx};
use crate::optimize::EgraphLimits;
use crate::partition::Partition;
use crate::passes::{Pass, PassError, PassManager, PassReport, optimize_pipeline};
use crate::place::{Place, PlaceOptions};
use crate::quantize::{QuantOptions, QuantReport, Quantize};

/// Any compile failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CompileError {
    /// The ONNX file could not be imported.
    #[error(transparent)]
    Import(#[from] ImportError),
    /// A pass failed.
    #[error(transparent)]
    Pass(#[from] PassError),
    /// The program could not be emitted.
    #[error(transparent)]
    Emit(#[from] EmitError),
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

/// Everything that shapes a compiled program.
#[derive(Clone, Debug)]
pub struct CompileOptions {
    /// Front-half options.
    pub optimize: OptimizeOptions,
    /// Quantisation options.
    pub quant: QuantOptions,
    /// The target board.
    pub board: Board,
    /// Share cores between small layers.
    pub packing: bool,
    /// Overrides the action head (`categorical:5`, `multi_categorical:5,5`, `continuous:2`).
    pub head: Option<String>,
    /// The source model's file name, for the provenance record.
    pub model_name: String,
}

impl Default for CompileOptions {
    fn default() -> CompileOptions {
        CompileOptions {
            optimize: OptimizeOptions::default(),
            quant: QuantOptions::default(),
            board: Board::preset("kapoho-bay").expect("a preset"),
            packing: true,
            head: None,
            model_name: "model.onnx".into(),
        }
    }
}

/// A compiled model: the program, the graph at every phase boundary, and the reports.
pub struct Compiled {
    /// The placement program.
    pub program: Program,
    /// The optimised graph (`optimized`).
    pub optimized: Graph,
    /// The placed graph (`placed`).
    pub placed: Graph,
    /// Every pass's report, front and back half.
    pub passes: Vec<PassReport>,
    /// Quantisation's per-layer report.
    pub quant: QuantReport,
}

/// The passes after optimisation, in order.
pub const BACK_HALF_PASSES: [&str; 3] = ["quantize", "partition", "place"];

/// Compiles ONNX bytes into a placement program, calling `after(pass, graph)` after every
/// pass.
pub fn compile(
    bytes: &[u8],
    o: &CompileOptions,
    mut after: impl FnMut(&str, &Graph),
) -> Result<Compiled, CompileError> {
    let mut graph = import_onnx(bytes)?;
    let mut passes = optimize(&mut graph, &o.optimize, &mut after)?;
    let optimized = graph.clone();
    let mut quantize = Quantize::new(o.quant.clone());
    let back: Vec<Box<dyn Pass + '_>> = vec![
        Box::new(QuantizeRef(&mut quantize)),
        Box::new(Partition),
        Box::new(Place::new(PlaceOptions { board: o.board.clone(), packing: o.packing })),
    ];
    passes.extend(PassManager::new(back).run(&mut graph, &mut after)?);
    let quant = quantize.report.take().expect("quantize ran");
    let mut options = quant_options_record(o);
    options.insert("board".into(), o.board.name.clone());
    let provenance = Provenance {
        model_sha256: sha256_hex(bytes),
        model_name: o.model_name.clone(),
        compiler: format!("s2act-compile {}", env!("CARGO_PKG_VERSION")),
        options,
    };
    let program = emit_program(&graph, &o.board, provenance, o.head.as_deref())?;
    Ok(Compiled { program, optimized, placed: graph, passes, quant })
}

/// Runs a borrowed pass (the pass manager owns its passes; this keeps `quantize`'s report).
struct QuantizeRef<'a>(&'a mut Quantize);

impl Pass for QuantizeRef<'_> {
    fn name(&self) -> &'static str {
        self.0.name()
    }

    fn phases(&self) -> (s2act_ir::Phase, s2act_ir::Phase) {
        self.0.phases()
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut crate::passes::PassContext) -> Result<bool, PassError> {
        self.0.run(graph, cx)
    }
}

fn quant_options_record(o: &CompileOptions) -> std::collections::BTreeMap<String, String> {
    let q = &o.quant;
    let mut m = std::collections::BTreeMap::new();
    m.insert("timesteps".into(), q.timesteps.to_string());
    m.insert("warmup".into(), q.warmup.map_or("auto".into(), |w| w.to_string()));
    m.insert("max_rate".into(), q.rate().to_string());
    m.insert("percentile".into(), q.percentile.to_string());
    m.insert("tau_syn".into(), q.tau_syn.map_or("none".into(), |t| t.to_string()));
    m.insert("input_encoding".into(), format!("{:?}", q.input_encoding).to_lowercase());
    m.insert("calibration_inputs".into(), q.calibration.as_ref().map_or(0, Vec::len).to_string());
    m.insert("signed_inputs".into(), q.signed_inputs.map_or("auto".into(), |s| s.to_string()));
    m.insert("packing".into(), o.packing.to_string());
    if let Some(h) = &o.head {
        m.insert("head".into(), h.clone());
    }
    m
}

/// The SHA-256 of `bytes`, as lowercase hex.
pub fn sha256_hex(bytes: &[u8]) -> String {
    use sha2::Digest;
    sha2::Sha256::digest(bytes).iter().map(|b| format!("{b:02x}")).collect()
}
