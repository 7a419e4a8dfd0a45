//! Graph passes and the pass manager.
//!
//! A pass is a named graph-to-graph transformation with a phase contract. The
//! [`PassManager`] is the one place that runs passes: it refuses backward phase moves,
//! verifies the graph after every pass, times each one, offers the graph to a dump hook after
//! every pass, and collects a [`PassReport`] per pass.

mod canonicalize_dense;
mod dead_code;
mod fold_constants;
mod fold_into_dense;
mod fuse_dense;
mod require_canonical;
mod simplify;

use std::time::Instant;

use s2act_ir::{Diagnostic, Graph, Phase, verify};
use serde::Serialize;

pub use canonicalize_dense::CanonicalizeDense;
pub use dead_code::{DeadCode, remove_dead};
pub use fold_constants::FoldConstants;
pub use fold_into_dense::FoldIntoDense;
pub use fuse_dense::FuseDense;
pub use require_canonical::RequireCanonical;
pub use simplify::Simplify;

use crate::optimize::{EgraphLimits, RecognizeActivations};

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
    /// Bad input: a lowering stage (quantisation, partitioning, placement) failed; the message
    /// names the layer or limit.
    #[error("{0}")]
    Stage(String),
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
            });
        }
        Ok(reports)
    }
}

/// The optimisation pipeline, `imported` to `optimized`: the whole front half on one screen.
pub fn optimize_pipeline(limits: EgraphLimits) -> Vec<Box<dyn Pass>> {
    vec![
        Box::new(FoldConstants),
        Box::new(Simplify),
        Box::new(CanonicalizeDense),
        Box::new(DeadCode),
        Box::new(RecognizeActivations::new(limits)),
        Box::new(DeadCode),
        Box::new(FoldConstants),
        Box::new(FoldIntoDense),
        Box::new(FuseDense),
        Box::new(DeadCode),
        Box::new(RequireCanonical),
    ]
}

/// Every pass name the compiler knows, for `--dump-after` validation.
pub fn all_pass_names() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = optimize_pipeline(EgraphLimits::default()).iter().map(|p| p.name()).collect();
    names.extend(crate::pipeline::BACK_HALF_PASSES);
    let mut seen = std::collections::BTreeSet::new();
    names.retain(|n| seen.insert(*n));
    names
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn pass_names_are_unique_kebab_case() {
        let names = all_pass_names();
        for n in &names {
            assert!(n.chars().all(|c| c.is_ascii_lowercase() || c == '-'), "`{n}` is not kebab-case");
        }
        let pipeline = optimize_pipeline(EgraphLimits::default());
        // Passes may repeat in a pipeline, but one name always means one pass.
        let mut by_name = std::collections::HashMap::new();
        for p in &pipeline {
            let phases = by_name.entry(p.name()).or_insert(p.phases());
            assert_eq!(*phases, p.phases(), "two passes share the name `{}`", p.name());
        }
    }
}
