//! `s2act ir`: show, compare and verify IR graphs.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::{Args, Subcommand};
use s2act_ir::{Form, Graph, NodeId, verify};

use crate::Status;
use crate::io::{load_graph, to_json_pretty};

/// The `ir` subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Print a graph; large tensors are summarised unless `--full` is given.
    ///
    /// The graph is verified after loading; problems are printed under the node they concern
    /// and make the command fail with status 2.
    Show(ShowOptions),
    /// Compare two graphs structurally: nodes added, removed and changed, with a summary of
    /// changed weights. Exit status 0: no difference, 1: differences, 2: error.
    Diff(DiffOptions),
    /// Check a graph's structure, types and phase invariants, and report every problem.
    Verify(VerifyOptions),
}

/// Options of `s2act ir show`.
#[derive(Args)]
pub struct ShowOptions {
    /// The graph: `.s2ir` text or `.json`.
    pub file: PathBuf,
    /// Print every tensor element (the form that parses back exactly).
    #[arg(long)]
    pub full: bool,
    /// Print the graph as JSON instead of text.
    #[arg(long, conflicts_with = "full")]
    pub json: bool,
}

/// Options of `s2act ir diff`.
#[derive(Args)]
pub struct DiffOptions {
    /// The old graph.
    pub a: PathBuf,
    /// The new graph.
    pub b: PathBuf,
    /// Print the differences as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of `s2act ir verify`.
#[derive(Args)]
pub struct VerifyOptions {
    /// The graph: `.s2ir` text or `.json`.
    pub file: PathBuf,
    /// Print the result as JSON (`{"ok": ..., "diagnostics": [...]}`).
    #[arg(long)]
    pub json: bool,
}

/// Runs an `ir` subcommand.
pub fn run(cmd: &Command) -> Result<Status> {
    match cmd {
        Command::Show(o) => show(o),
        Command::Diff(o) => diff(o),
        Command::Verify(o) => verify_cmd(o),
    }
}

fn show(o: &ShowOptions) -> Result<Status> {
    let mut graph = load_graph(&o.file)?;
    let check = verify(&graph);
    if o.json {
        graph.compact();
        print!("{}", to_json_pretty(&graph)?);
    } else if let Err(diags) = &check {
        print!("{}", annotated(&graph, diags));
    } else {
        print!("{}", s2act_ir::print(&graph, if o.full { Form::Full } else { Form::Summary }));
    }
    fail_on_diagnostics(&o.file, &graph, check)
}

fn diff(o: &DiffOptions) -> Result<Status> {
    let a = load_graph(&o.a)?;
    let b = load_graph(&o.b)?;
    let d = s2act_ir::diff(&a, &b);
    if o.json {
        print!("{}", to_json_pretty(&d)?);
    } else {
        println!("--- {}\n+++ {}", o.a.display(), o.b.display());
        print!("{d}");
    }
    Ok(if d.is_empty() { 0 } else { 1 })
}

fn verify_cmd(o: &VerifyOptions) -> Result<Status> {
    let graph = load_graph(&o.file)?;
    let check = verify(&graph);
    if o.json {
        let diags: Vec<serde_json::Value> = match &check {
            Ok(()) => vec![],
            Err(d) => d
                .iter()
                .map(|d| {
                    serde_json::json!({
                        "node": d.node.map(|n| n.to_string()),
                        "onnx_name": d.onnx_name,
                        "message": d.message,
                    })
                })
                .collect(),
        };
        let report = serde_json::json!({ "file": o.file, "ok": check.is_ok(), "phase": graph.phase.name(), "nodes": graph.len(), "diagnostics": diags });
        print!("{}", to_json_pretty(&report)?);
        return Ok(if check.is_ok() { 0 } else { 2 });
    }
    if let Err(diags) = &check {
        print!("{}", annotated(&graph, diags));
    } else {
        println!("ok: {}: {} nodes, phase {}", o.file.display(), graph.len(), graph.phase);
    }
    fail_on_diagnostics(&o.file, &graph, check)
}

/// The graph with each diagnostic printed under its node, as the user will look for it.
fn annotated(graph: &Graph, diags: &[s2act_ir::Diagnostic]) -> String {
    let mut notes: HashMap<NodeId, Vec<String>> = HashMap::new();
    let mut global = String::new();
    for d in diags {
        match d.node {
            Some(n) if graph.contains(n) => notes.entry(n).or_default().push(format!("error: {}", d.message)),
            _ => global.push_str(&format!("// error: {}\n", d.message)),
        }
    }
    global + &s2act_ir::text::print_annotated(graph, &notes)
}

fn fail_on_diagnostics(
    file: &std::path::Path,
    graph: &Graph,
    check: Result<(), Vec<s2act_ir::Diagnostic>>,
) -> Result<Status> {
    match check {
        Ok(()) => Ok(0),
        Err(diags) => {
            // Diagnostics name the file's own node numbers, which printing may renumber; the
            // canonical number is given too when they differ.
            let numbers = s2act_ir::text::canonical_numbers(graph);
            let lines: Vec<String> = diags
                .iter()
                .map(|d| match d.node.and_then(|n| numbers.get(&n).map(|c| (n, *c))) {
                    Some((n, c)) if n.0 != c => format!("  {d} (printed as %{c})"),
                    _ => format!("  {d}"),
                })
                .collect();
            bail!("{}: {} problem(s) found:\n{}", file.display(), diags.len(), lines.join("\n"))
        }
    }
}
