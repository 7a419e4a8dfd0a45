//! `s2act-compile`: ONNX to optimised IR (and, with the back half, to a placement program).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, ValueEnum};
use s2act_compiler::passes::{PassManager, PassReport, all_pass_names, optimize_pipeline};
use s2act_ir::{Form, Graph};

use crate::Status;
use crate::io::{to_json_pretty, write_atomic};

/// What `s2act-compile` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Emit {
    /// The optimised graph as `.s2ir` text (full form: every weight bit).
    Ir,
}

/// Compile an ONNX policy (exported by `torch.onnx.export`, opset 13 to 21, or by `s2act
/// train`) for the Loihi chip.
///
/// The model is imported, simplified by an explicit pipeline of passes (constant folding,
/// Gemm/MatMul canonicalisation into dense layers, activation recognition with an e-graph,
/// folding of constants into weights, fusion of consecutive dense layers, dead-code
/// elimination), and verified after every pass. Unsupported operators are listed all at once.
#[derive(Parser)]
#[command(name = "s2act-compile", version, max_term_width = 100)]
pub struct Options {
    /// The ONNX model.
    pub model: PathBuf,
    /// Output file (default: the model's name with `.s2ir`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// What to emit.
    #[arg(long, value_enum, default_value = "ir")]
    pub emit: Emit,
    /// Print the graph after this pass to standard error (repeatable; `all` for every pass).
    #[arg(long = "dump-after", value_name = "PASS")]
    pub dump_after: Vec<String>,
    /// Write a JSON report (per-pass timing, node counts, notes such as the e-graph's stop
    /// reason) to this file.
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Print per-pass timings to standard error.
    #[arg(long)]
    pub timings: bool,
}

/// Runs `s2act-compile`.
pub fn run(o: &Options) -> Result<Status> {
    let known = all_pass_names();
    for d in &o.dump_after {
        if d != "all" && !known.contains(&d.as_str()) {
            bail!("--dump-after: unknown pass `{d}`; the passes are: {}, or `all`", known.join(", "));
        }
    }
    let bytes = std::fs::read(&o.model).with_context(|| format!("reading {}", o.model.display()))?;
    let mut graph =
        s2act_compiler::onnx::import_onnx(&bytes).with_context(|| format!("importing {}", o.model.display()))?;
    let wants = |pass: &str| o.dump_after.iter().any(|d| d == "all" || d == pass);
    if wants("import") {
        eprintln!("// after import\n{}", s2act_ir::print(&graph, Form::Summary));
    }
    let reports = run_pipeline(&mut graph, |pass, g| {
        if wants(pass) {
            eprintln!("// after {pass}\n{}", s2act_ir::print(g, Form::Summary));
        }
    })
    .with_context(|| format!("compiling {}", o.model.display()))?;
    if o.timings {
        for r in &reports {
            eprintln!(
                "{:>24} {:>8} µs  {:>4} -> {:<4} nodes  {}",
                r.pass,
                r.micros,
                r.nodes_before,
                r.nodes_after,
                r.notes.join("; ")
            );
        }
    }
    let out = o.output.clone().unwrap_or_else(|| o.model.with_extension("s2ir"));
    match o.emit {
        Emit::Ir => write_atomic(&out, s2act_ir::print(&graph, Form::Full).as_bytes())?,
    }
    if let Some(path) = &o.report {
        let report = serde_json::json!({
            "model": o.model,
            "output": out,
            "passes": reports,
            "total_micros": reports.iter().map(|r| r.micros).sum::<u64>(),
        });
        write_atomic(path, to_json_pretty(&report)?.as_bytes())?;
    }
    eprintln!("wrote {} ({} nodes, phase {})", out.display(), graph.len(), graph.phase);
    Ok(0)
}

fn run_pipeline(graph: &mut Graph, after: impl FnMut(&str, &Graph)) -> Result<Vec<PassReport>> {
    let mut pm = PassManager::new(optimize_pipeline(Default::default()));
    Ok(pm.run(graph, after)?)
}
