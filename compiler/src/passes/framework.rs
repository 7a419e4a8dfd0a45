//! The pass framework: the [`Pass`] trait, the [`PassManager`] that runs a list of passes,
//! their [`PassContext`], [`PassReport`] and [`PassError`].
//!
//! The manager is the one place that runs passes: it refuses backward phase moves, verifies
//! the graph before the first pass and after every pass, times each one, offers the graph to
//! a dump hook after every pass, and collects a report per pass. Which passes run, in which
//! order, is `crate::pipeline`'s business alone.

use std::time::Instant;

use s2act_ir::{Diagnostic, Graph, Phase, verify};
use serde::Serialize;

use crate::partition::PartitionError;
use crate::place::PlaceError;
use crate::quantize::{QuantReport, QuantizeError};

/// Whether a pass changed the graph.
pub type Changed = bool;

/// A graph-to-graph transformation.
pub trait Pass {
    /// Kebab-case name used by `--dump-after`, in dumps and in reports.
    fn name(&self) -> &'static str;
    /// The phase the graph must be in, and the phase it is in afterwards.
    fn phases(&self) -> (Phase, Phase);
    /// Transforms `graph`; notes for the report go into `cx`.
    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError>;
}

/// What a pass can tell the report.
#[derive(Default, Debug)]
pub struct PassContext {
    /// Free-form notes (e.g. the e-graph's stop reason), in order.
    pub notes: Vec<String>,
    /// A stage's structured report, for the pipeline to hand to its caller.
    pub detail: Option<PassDetail>,
}

/// A stage's structured report, beyond the notes.
#[derive(Clone, Debug)]
pub enum PassDetail {
    /// The quantizer's per-layer scales, rounding errors and output error.
    Quantize(QuantReport),
}

/// One pass's entry in the report.
#[derive(Clone, Debug, Serialize)]
pub struct PassReport {
    /// The pass name.
    pub pass: &'static str,
    /// Whether it changed the graph.
    pub changed: bool,
    /// Wall time in microseconds.
    pub micros: u64,
    /// Nodes before and after.
    pub nodes_before: usize,
    /// Nodes after.
    pub nodes_after: usize,
    /// The pass's notes.
    pub notes: Vec<String>,
    /// The stage's structured report (serialized by its owner, not here).
    #[serde(skip)]
    pub detail: Option<PassDetail>,
}

/// Why a pass failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PassError {
    /// Bad input: the graph contains nodes the compiler cannot lower; every one is listed.
    #[error("{} node(s) cannot be compiled:\n{}", .0.len(), .0.iter().map(|d| format!("  {d}")).collect::<Vec<_>>().join("\n"))]
    Unsupported(Vec<Diagnostic>),
    /// Bad input: a node's values make the transformation impossible.
    #[error("{node}: {reason}")]
    Node {
        /// The node, as `%id (op `name`)`.
        node: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: quantization failed (the error names the layer and the register bound).
    #[error(transparent)]
    Quantize(#[from] QuantizeError),
    /// Bad input: a layer cannot be split over cores.
    #[error(transparent)]
    Partition(#[from] PartitionError),
    /// Bad input: the network does not fit the board.
    #[error(transparent)]
    Place(#[from] PlaceError),
    /// Internal bug: a pass left the graph in a state the verifier rejects.
    #[error("internal error: pass `{pass}` broke the graph (please report this):\n{}", s2act_ir::render_diagnostics(.diagnostics))]
    Broken {
        /// The pass.
        pass: &'static str,
        /// What the verifier found.
        diagnostics: Vec<Diagnostic>,
    },
    /// Bad input: the input graph does not verify before the first pass.
    #[error("the input graph is invalid:\n{}", s2act_ir::render_diagnostics(.0))]
    InvalidInput(Vec<Diagnostic>),
    /// Internal bug: the pipeline asks a pass to move the graph backwards or skip a phase.
    #[error("internal error: pass `{pass}` needs phase {needs} but the graph is {found}")]
    Phase {
        /// The pass.
        pass: &'static str,
        /// Its input phase.
        needs: Phase,
        /// The graph's phase.
        found: Phase,
    },
}

/// Runs a list of passes.
pub struct PassManager<'a> {
    passes: Vec<Box<dyn Pass + 'a>>,
}

impl<'a> PassManager<'a> {
    /// A manager for `passes`, run in order.
    pub fn new(passes: Vec<Box<dyn Pass + 'a>>) -> PassManager<'a> {
        PassManager { passes }
    }

    /// The pass names, in order.
    pub fn names(&self) -> Vec<&'static str> {
        self.passes.iter().map(|p| p.name()).collect()
    }

    /// Runs every pass on `graph`, calling `after(pass_name, graph)` after each one.
    pub fn run(
        &mut self,
        graph: &mut Graph,
        mut after: impl FnMut(&str, &Graph),
    ) -> Result<Vec<PassReport>, PassError> {
        verify(graph).map_err(PassError::InvalidInput)?;
        let mut reports = Vec::with_capacity(self.passes.len());
        for pass in &mut self.passes {
            let (needs, gives) = pass.phases();
            if graph.phase != needs {
                return Err(PassError::Phase { pass: pass.name(), needs, found: graph.phase });
            }
            let nodes_before = graph.len();
            let mut cx = PassContext::default();
            let start = Instant::now();
            let changed = pass.run(graph, &mut cx)?;
            graph.phase = gives;
            let micros = start.elapsed().as_micros() as u64;
            verify(graph).map_err(|diagnostics| PassError::Broken { pass: pass.name(), diagnostics })?;
            after(pass.name(), graph);
            reports.push(PassReport {
                pass: pass.name(),
                changed,
                micros,
                nodes_before,
                nodes_after: graph.len(),
                notes: cx.notes,
                detail: cx.detail,
            });
        }
        Ok(reports)
    }
}
