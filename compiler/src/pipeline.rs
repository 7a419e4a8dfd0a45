//! The compiler on one screen: [`import`] reads ONNX and runs the front half (to phase
//! `optimized`), [`lower`] runs the back half (quantize, partition, place) and emits the
//! placement program. One imported graph can be lowered many ways (every encoding, every
//! point of a T sweep) without reading the model again.
//!
//! [`front_half`] and [`back_half`] are the only lists of passes; every pass name that the
//! command line prints or accepts (`--dump-after`, `--timings`) comes from [`pass_names`].

use std::collections::BTreeMap;
use std::path::Path;

use s2act_ir::Graph;
use s2act_ir::program::{Board, Program, Provenance};

use crate::emit::{EmitError, emit_program};
use crate::onnx::{ImportError, import_onnx};
use crate::optimize::{EgraphLimits, RecognizeActivations};
use crate::partition::Partition;
use crate::passes::{
    CanonicalizeDense, DeadCode, FoldConstants, FoldIntoDense, FuseDense, Pass, PassDetail, PassError, PassManager,
    PassReport, RequireCanonical, Simplify,
};
use crate::place::{Place, PlaceOptions};
use crate::quantize::{QuantOptions, QuantReport, Quantize};

/// Any compile failure; each stage's error keeps its type (and its fields) up to the caller.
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
    /// Internal bug: the back half ran without its quantizer's report.
    #[error("internal error: the back half produced no quantization report (please report this)")]
    NoQuantReport,
}

/// Front-half options.
#[derive(Clone, Copy, Debug)]
pub struct OptimizeOptions {
    /// E-graph runner limits of activation recognition.
    pub egraph: EgraphLimits,
    /// The range every observation value lies in: it bounds the probes of activation
    /// recognition's numeric check.
    pub input_range: (f64, f64),
}

impl Default for OptimizeOptions {
    fn default() -> OptimizeOptions {
        OptimizeOptions { egraph: EgraphLimits::default(), input_range: crate::optimize::DEFAULT_INPUT_RANGE }
    }
}

/// The front half, `imported` to `optimized`, in order.
pub fn front_half(options: &OptimizeOptions) -> Vec<Box<dyn Pass>> {
    vec![
        Box::new(FoldConstants),
        Box::new(Simplify),
        Box::new(CanonicalizeDense),
        Box::new(DeadCode),
        Box::new(RecognizeActivations::new(options.egraph, options.input_range)),
        Box::new(DeadCode),
        Box::new(FoldConstants),
        Box::new(FoldIntoDense),
        Box::new(FuseDense),
        Box::new(DeadCode),
        Box::new(RequireCanonical),
    ]
}

/// The back half, `optimized` to `placed`, in order.
pub fn back_half(options: &LowerOptions) -> Vec<Box<dyn Pass>> {
    vec![
        Box::new(Quantize::new(options.quant.clone())),
        Box::new(Partition),
        Box::new(Place::new(PlaceOptions { board: options.board.clone(), packing: options.packing })),
    ]
}

/// Every pass name of the pipeline, front half then back half, each once, in pipeline order.
pub fn pass_names() -> Vec<&'static str> {
    let passes = front_half(&OptimizeOptions::default()).into_iter().chain(back_half(&LowerOptions::default()));
    let mut names: Vec<&'static str> = Vec::new();
    for pass in passes {
        if !names.contains(&pass.name()) {
            names.push(pass.name());
        }
    }
    names
}

/// The pass of the pipeline called `name`, built with `front` or `back` options (for tests
/// that run one pass at a time); `None` for a name the pipeline does not have.
pub fn pass_by_name(name: &str, front: &OptimizeOptions, back: &LowerOptions) -> Option<Box<dyn Pass>> {
    front_half(front).into_iter().chain(back_half(back)).find(|p| p.name() == name)
}

/// Imports ONNX bytes and runs the front half: the optimized graph (phase `optimized`).
pub fn import(bytes: &[u8]) -> Result<Graph, CompileError> {
    Ok(import_with(bytes, &OptimizeOptions::default(), |_, _| {})?.0)
}

/// [`import`] with options, calling `after(pass, graph)` after every pass (dumps), and
/// returning every pass's report.
pub fn import_with(
    bytes: &[u8],
    options: &OptimizeOptions,
    after: impl FnMut(&str, &Graph),
) -> Result<(Graph, Vec<PassReport>), CompileError> {
    let mut graph = import_onnx(bytes)?;
    let reports = optimize(&mut graph, options, after)?;
    Ok((graph, reports))
}

/// Runs the front half on an imported graph.
pub fn optimize(
    graph: &mut Graph,
    options: &OptimizeOptions,
    after: impl FnMut(&str, &Graph),
) -> Result<Vec<PassReport>, PassError> {
    PassManager::new(front_half(options)).run(graph, after)
}

/// Where a program's model came from, for its provenance record.
#[derive(Clone, Debug, PartialEq)]
pub struct Source {
    /// The model's file name (or a label).
    pub name: String,
    /// The SHA-256 of the model's bytes, lowercase hex.
    pub sha256: String,
}

impl Source {
    /// The source record of a model read from `bytes`, named `name`.
    pub fn of(name: impl Into<String>, bytes: &[u8]) -> Source {
        Source { name: name.into(), sha256: sha256_hex(bytes) }
    }
}

/// Everything that shapes the back half and the emitted program.
#[derive(Clone, Debug)]
pub struct LowerOptions {
    /// Quantization options.
    pub quant: QuantOptions,
    /// The target board.
    pub board: Board,
    /// Share cores between small layers.
    pub packing: bool,
    /// Overrides the action head (`categorical:5`, `multi_categorical:5,5`, `continuous:2`).
    pub head: Option<String>,
    /// The source model, recorded in the program's provenance.
    pub source: Source,
}

impl Default for LowerOptions {
    fn default() -> LowerOptions {
        LowerOptions {
            quant: QuantOptions::default(),
            board: Board::preset("kapoho-bay").expect("a preset"),
            packing: true,
            head: None,
            source: Source::of("model.onnx", &[]),
        }
    }
}

/// A lowered graph: the program, the placed graph and the back half's reports.
pub struct Lowered {
    /// The placement program.
    pub program: Program,
    /// The placed graph (`placed`).
    pub placed: Graph,
    /// The back half's pass reports.
    pub passes: Vec<PassReport>,
    /// Quantization's per-layer report.
    pub quant: QuantReport,
}

/// Lowers an optimized graph to a placement program.
pub fn lower(graph: &Graph, options: &LowerOptions) -> Result<Lowered, CompileError> {
    lower_with(graph, options, |_, _| {})
}

/// [`lower`], calling `after(pass, graph)` after every pass.
pub fn lower_with(
    graph: &Graph,
    options: &LowerOptions,
    after: impl FnMut(&str, &Graph),
) -> Result<Lowered, CompileError> {
    let mut placed = graph.clone();
    let passes = PassManager::new(back_half(options)).run(&mut placed, after)?;
    let quant = passes
        .iter()
        .find_map(|r| r.detail.as_ref().map(|PassDetail::Quantize(q)| q.clone()))
        .ok_or(CompileError::NoQuantReport)?;
    let mut record = quant_options_record(options);
    record.insert("board".into(), options.board.name.clone());
    let provenance = Provenance {
        model_sha256: options.source.sha256.clone(),
        model_name: options.source.name.clone(),
        compiler: format!("s2act-compile {}", env!("CARGO_PKG_VERSION")),
        options: record,
    };
    let program = emit_validated(&placed, &options.board, provenance, options.head.as_deref())?;
    Ok(Lowered { program, placed, passes, quant })
}

/// Emits the program of a placed graph and validates it: a program the runtime would refuse
/// is our bug, never written. Both front ends (ONNX through [`lower`], NIR) end here.
pub(crate) fn emit_validated(
    placed: &Graph,
    board: &Board,
    provenance: Provenance,
    head: Option<&str>,
) -> Result<Program, EmitError> {
    let program = emit_program(placed, board, provenance, head)?;
    program.validate().map_err(|e| EmitError::NotPlaced(format!("the emitted program does not validate: {e}")))?;
    Ok(program)
}

/// Everything that shapes a compiled program, front and back half.
#[derive(Clone, Debug, Default)]
pub struct CompileOptions {
    /// Front-half options.
    pub optimize: OptimizeOptions,
    /// Back-half options (the source is filled in from the bytes by [`compile`]).
    pub lower: LowerOptions,
}

/// A compiled model: the program, the graph at every phase boundary, and the reports.
pub struct Compiled {
    /// The placement program.
    pub program: Program,
    /// The optimized graph (`optimized`).
    pub optimized: Graph,
    /// The placed graph (`placed`).
    pub placed: Graph,
    /// Every pass's report, front and back half.
    pub passes: Vec<PassReport>,
    /// Quantization's per-layer report.
    pub quant: QuantReport,
}

/// Compiles ONNX bytes into a placement program ([`import_with`], then [`lower_with`]),
/// calling `after(pass, graph)` after every pass. The provenance records `options.lower.source`'s
/// name with the hash of `bytes`.
pub fn compile(
    bytes: &[u8],
    options: &CompileOptions,
    mut after: impl FnMut(&str, &Graph),
) -> Result<Compiled, CompileError> {
    let (optimized, mut passes) = import_with(bytes, &options.optimize, &mut after)?;
    let lower_options =
        LowerOptions { source: Source::of(options.lower.source.name.clone(), bytes), ..options.lower.clone() };
    let lowered = lower_with(&optimized, &lower_options, &mut after)?;
    passes.extend(lowered.passes);
    Ok(Compiled { program: lowered.program, optimized, placed: lowered.placed, passes, quant: lowered.quant })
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

fn quant_options_record(o: &LowerOptions) -> BTreeMap<String, String> {
    let q = &o.quant;
    let mut m = BTreeMap::new();
    m.insert("timesteps".into(), q.timesteps.to_string());
    m.insert("warmup".into(), q.warmup.map_or("auto".into(), |w| w.to_string()));
    m.insert("max_rate".into(), q.rate().to_string());
    m.insert("percentile".into(), q.percentile.to_string());
    m.insert("tau_syn".into(), q.tau_syn.map_or("none".into(), |t| t.to_string()));
    m.insert("input_encoding".into(), q.input_encoding.name().to_string());
    m.insert("calibration_inputs".into(), q.calibration.as_ref().map_or(0, Vec::len).to_string());
    m.insert("signed_inputs".into(), q.signed_inputs.map_or("auto".into(), |s| s.to_string()));
    m.insert("packing".into(), o.packing.to_string());
    // Recorded only when used, so programs that use neither keep their provenance.
    if !q.per_value_input_scale {
        m.insert("input_scale".into(), "global".into());
    }
    if q.lava_compatible {
        m.insert("lava_compatible".into(), "true".into());
    }
    if !q.corrections.is_empty() {
        m.insert("chip_calibration".into(), format!("per-neuron corrections on {} layers", q.corrections.len()));
    }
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pass_names_are_unique_kebab_case_and_one_name_is_one_pass() {
        let names = pass_names();
        for n in &names {
            assert!(n.chars().all(|c| c.is_ascii_lowercase() || c == '-'), "`{n}` is not kebab-case");
        }
        assert_eq!(names.first(), Some(&"fold-constants"));
        assert_eq!(names.last(), Some(&"place"));
        // Passes may repeat in a pipeline, but one name always means one phase contract.
        let mut by_name = std::collections::HashMap::new();
        let all = front_half(&OptimizeOptions::default()).into_iter().chain(back_half(&LowerOptions::default()));
        for p in all {
            let phases = by_name.entry(p.name()).or_insert(p.phases());
            assert_eq!(*phases, p.phases(), "two passes share the name `{}`", p.name());
        }
    }

    #[test]
    fn pass_by_name_finds_every_listed_pass_and_nothing_else() {
        let (front, back) = (OptimizeOptions::default(), LowerOptions::default());
        for n in pass_names() {
            assert_eq!(pass_by_name(n, &front, &back).map(|p| p.name()), Some(n));
        }
        assert!(pass_by_name("fold-batchnorm", &front, &back).is_none());
    }
}
