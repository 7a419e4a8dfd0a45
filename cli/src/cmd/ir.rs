//! `s2act ir`: show, compare and verify IR graphs.

use std::collections::HashMap;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand};
use s2act_ir::{Form, Graph, NodeId, verify};

use crate::Status;
use crate::io::{load_graph, load_observations, to_json_pretty};

/// The `ir` subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Print a graph; large tensors are summarized unless `--full` is given.
    ///
    /// The graph is verified after loading; problems are printed under the node they concern
    /// and make the command fail with status 2.
    Show(ShowOptions),
    /// Compare two graphs structurally: nodes added, removed and changed, with a summary of
    /// changed weights. Exit status 0: no difference, 1: differences, 2: error.
    Diff(DiffOptions),
    /// Check a graph's structure, types and phase invariants, and report every problem.
    Verify(VerifyOptions),
    /// Evaluate a graph with the reference float interpreter.
    ///
    /// FILE is an `.s2ir`/`.json` graph of any phase (quantized populations are evaluated with
    /// their dequantized integers) or an ONNX model, which is imported and optimized first.
    Eval(EvalOptions),
}

/// Options of `s2act ir eval`.
#[derive(Args)]
pub struct EvalOptions {
    /// The graph or ONNX model.
    pub file: PathBuf,
    /// One observation (a JSON array of numbers) or a batch (an array of such arrays).
    #[arg(long, value_name = "OBS.json")]
    pub input: PathBuf,
    /// Print the outputs as JSON: an object of output name to values, or a list of them for a
    /// batch.
    #[arg(long)]
    pub json: bool,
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
        Command::Eval(o) => eval(o),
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

fn eval(o: &EvalOptions) -> Result<Status> {
    let mut graph = load_graph(&o.file)?;
    if graph.phase == s2act_ir::Phase::Imported {
        s2act_compiler::optimize(&mut graph, &Default::default(), |_, _| {})
            .with_context(|| format!("optimizing {}", o.file.display()))?;
    }
    let [input] = graph.inputs.as_slice() else {
        bail!("{}: `ir eval` needs a graph with exactly one input", o.file.display())
    };
    let ty = graph[*input].outputs[0].clone();
    let feature_shape: Vec<usize> =
        ty.shape.iter().skip(1).map(|d| d.fixed()).collect::<Option<_>>().with_context(|| {
            format!("{}: the input {ty} must be [batch, ...] with fixed sizes after the batch", o.file.display())
        })?;
    let width: usize = feature_shape.iter().product();
    let obs = load_observations(&o.input, Some(width))?;
    let mut shape = vec![obs.rows.len()];
    shape.extend(&feature_shape);
    let x = s2act_ir::Tensor::from_f32(shape, obs.rows.concat());
    let outs =
        s2act_compiler::interp::eval(&graph, &[x]).with_context(|| format!("evaluating {}", o.file.display()))?;
    let names: Vec<String> = graph
        .outputs
        .iter()
        .map(|&n| match &graph[n].op {
            s2act_ir::Op::Output { name } => name.clone(),
            _ => n.to_string(),
        })
        .collect();
    let n = obs.rows.len();
    let per_row = |i: usize| -> Vec<(String, Vec<f64>)> {
        names
            .iter()
            .zip(&outs)
            .map(|(name, t)| {
                let v = t.to_f64_vec();
                let w = v.len() / n;
                (name.clone(), v[i * w..(i + 1) * w].to_vec())
            })
            .collect()
    };
    if o.json {
        let rows: Vec<serde_json::Value> = (0..n)
            .map(|i| {
                serde_json::Value::Object(per_row(i).into_iter().map(|(k, v)| (k, serde_json::json!(v))).collect())
            })
            .collect();
        let value = if obs.batch { serde_json::Value::Array(rows) } else { rows.into_iter().next().expect("one row") };
        print!("{}", to_json_pretty(&value)?);
    } else {
        for i in 0..n {
            for (name, v) in per_row(i) {
                let shown: Vec<String> = v.iter().map(|x| format!("{x:.6}")).collect();
                if obs.batch {
                    println!("[{i}] {name} = [{}]", shown.join(", "))
                } else {
                    println!("{name} = [{}]", shown.join(", "))
                }
            }
        }
    }
    Ok(0)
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
