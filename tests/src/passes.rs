//! The one helper of the pass file tests (`tests/cases/passes/<pass>/<case>.s2ir`): reads a
//! case's header and graph, runs the named passes through the pass manager (which verifies the
//! graph after every pass), and renders what a reviewer reads.
//!
//! A case starts with comment lines: `// passes: a, b` (required) names the passes in order,
//! `// options: key=value ...` sets what the back half needs (see [`OPTION_NAMES`]), and any
//! other comment line describes the case. The graph follows in the text format.

use std::path::Path;

use s2act_compiler::passes::{Pass, PassError, PassManager};
use s2act_compiler::pipeline;
use s2act_compiler::quantize::InputEncoding;
use s2act_compiler::{LowerOptions, OptimizeOptions};
use s2act_ir::program::{BOARD_NAMES, Board};
use s2act_ir::{Form, Graph, parse, print};

/// The keys an `// options:` header line may set.
pub const OPTION_NAMES: &[&str] =
    &["timesteps", "warmup", "input-encoding", "input-scale", "signed-inputs", "board", "packing"];

/// A case file, read but not run.
struct Case {
    passes: Vec<String>,
    /// The back half's options: the compiler's defaults, changed by `// options:`.
    lower: LowerOptions,
    graph: Graph,
}

/// Runs the case at `path` and renders it, panicking with the file name if the case file
/// itself is malformed (a bad header, a graph that does not parse).
pub fn check(path: &Path) -> String {
    let src = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    run_case(path, &src).unwrap_or_else(|e| panic!("{e}"))
}

/// Runs the case `src` (read from `path`) and renders each pass's report, then the resulting
/// graph or the error; `Err` says what is wrong with the case file.
pub fn run_case(path: &Path, src: &str) -> Result<String, String> {
    let case = read_case(src).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut list = Vec::with_capacity(case.passes.len());
    for name in &case.passes {
        let pass = pipeline::pass_by_name(name, &OptimizeOptions::default(), &case.lower).ok_or_else(|| {
            format!(
                "{}: unknown pass `{name}` in the `// passes:` header (valid passes: {})",
                path.display(),
                compiler_pass_names().join(", ")
            )
        })?;
        list.push(pass);
    }
    Ok(render(case.graph, &case.passes, list))
}

/// Every pass name of the compiler's pipeline.
pub fn compiler_pass_names() -> Vec<&'static str> {
    pipeline::pass_names()
}

fn read_case(src: &str) -> Result<Case, String> {
    let mut passes = None;
    let mut lower = LowerOptions::default();
    // The case files were written for on-chip rate input, whose encoder is a chip layer that
    // quantization, partitioning and placement handle; a case names `input-encoding` for
    // another (the default, host spikes, has cases of its own).
    lower.quant.input_encoding = InputEncoding::Rate;
    for line in src.lines().map(str::trim).take_while(|l| l.starts_with("//")) {
        let line = line.trim_start_matches('/').trim();
        if let Some(list) = line.strip_prefix("passes:") {
            let names: Vec<String> = list.split([',', ' ']).filter(|s| !s.is_empty()).map(str::to_string).collect();
            passes = Some(names);
        } else if let Some(options) = line.strip_prefix("options:") {
            for option in options.split_whitespace() {
                set_option(option, &mut lower)?;
            }
        }
    }
    let passes = passes.filter(|p| !p.is_empty()).ok_or("the header names no passes (`// passes: a, b`)")?;
    let graph = parse(src).map_err(|e| format!("{e}"))?;
    Ok(Case { passes, lower, graph })
}

fn set_option(option: &str, lower: &mut LowerOptions) -> Result<(), String> {
    let (key, value) = option.split_once('=').ok_or_else(|| format!("option `{option}` is not `key=value`"))?;
    let bad = || format!("option `{key}` cannot be `{value}`");
    match key {
        "timesteps" => lower.quant.timesteps = value.parse().map_err(|_| bad())?,
        "warmup" => lower.quant.warmup = Some(value.parse().map_err(|_| bad())?),
        "input-encoding" => {
            lower.quant.input_encoding = value.parse::<InputEncoding>().map_err(|_| bad())?;
        }
        "input-scale" => {
            lower.quant.per_value_input_scale = match value {
                "per-value" => true,
                "global" => false,
                _ => return Err(bad()),
            }
        }
        "signed-inputs" => lower.quant.signed_inputs = Some(value.parse().map_err(|_| bad())?),
        "board" => {
            lower.board = Board::preset(value)
                .ok_or_else(|| format!("unknown board `{value}` (boards: {})", BOARD_NAMES.join(", ")))?
        }
        "packing" => lower.packing = value.parse().map_err(|_| bad())?,
        _ => return Err(format!("unknown option `{key}` (options: {})", OPTION_NAMES.join(", "))),
    }
    Ok(())
}

/// Each pass's name, changed flag and notes, whether the graph it left differs from the one
/// it was given, and then the final graph (summary form) or the error.
fn render(mut graph: Graph, names: &[String], list: Vec<Box<dyn Pass>>) -> String {
    let input = graph.clone();
    let mut previous = graph.clone();
    let mut identical = Vec::new();
    let result = PassManager::new(list).run(&mut graph, |_, after| {
        identical.push(*after == previous);
        previous = after.clone();
    });
    let effect = |same: bool| if same { "graph identical" } else { "graph differs" };
    let mut out = String::new();
    match result {
        Ok(reports) => {
            for (report, &same) in reports.iter().zip(&identical) {
                out.push_str(&format!("== {}: changed = {} ({})\n", report.pass, report.changed, effect(same)));
                for note in &report.notes {
                    out.push_str(&format!("   {note}\n"));
                }
            }
            let verdict = if graph == input { "identical to the input" } else { "differs from the input" };
            out.push_str(&format!("== result ({verdict})\n{}", print(&graph, Form::Summary)));
        }
        Err(e) => {
            // The manager reports nothing for a failed run: name the passes that ran.
            for (name, &same) in names.iter().zip(&identical) {
                out.push_str(&format!("== {name}: ran ({})\n", effect(same)));
            }
            let failed = match &e {
                PassError::InvalidInput(_) => "the input check",
                _ => names.get(identical.len()).map_or("?", String::as_str),
            };
            out.push_str(&format!("== error in {failed}\n{e}\n"));
        }
    }
    out
}
