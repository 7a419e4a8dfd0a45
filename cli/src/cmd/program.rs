//! `s2act program`: show and compare placement programs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, Subcommand};
use s2act_ir::PlacementTable;
use s2act_ir::program::Program;
use serde::Serialize;

use crate::Status;
use crate::io::to_json_pretty;

/// The `program` subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Print the placement table: per layer and core, the compartments, synapse memory and
    /// input/output axons used, with utilization of each per-core limit, and totals.
    Show(ShowOptions),
    /// Compare two programs: board and window, layers and their placement, per-core
    /// resources, and weight mantissas. Exit status 0: no difference, 1: differences, 2: error.
    Diff(DiffOptions),
}

/// Options of `s2act program show`.
#[derive(Args)]
pub struct ShowOptions {
    /// The program (JSON, as written by `s2act-compile`).
    pub program: PathBuf,
    /// Print the table as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Options of `s2act program diff`.
#[derive(Args)]
pub struct DiffOptions {
    /// The old program.
    pub a: PathBuf,
    /// The new program.
    pub b: PathBuf,
    /// Print the differences as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs a `program` subcommand.
pub fn run(cmd: &Command) -> Result<Status> {
    match cmd {
        Command::Show(o) => show(o),
        Command::Diff(o) => diff(o),
    }
}

/// Reads and validates a program file.
pub fn load_program(path: &Path) -> Result<Program> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Program::from_json(&text).with_context(|| format!("{}", path.display()))
}

fn show(o: &ShowOptions) -> Result<Status> {
    let p = load_program(&o.program)?;
    let table = PlacementTable::of(&p);
    if o.json {
        print!("{}", to_json_pretty(&table)?);
    } else {
        println!(
            "{}: {} ({}), head {:?}, warm-up {}",
            o.program.display(),
            p.provenance.model_name,
            p.provenance.compiler,
            p.head,
            p.warmup
        );
        print!("{table}");
    }
    Ok(0)
}

/// The differences between two programs.
#[derive(Serialize, Default)]
pub struct ProgramDiff {
    /// One line per difference of the whole program (board, window, head, provenance).
    pub program: Vec<String>,
    /// One line per layer difference (added, removed, resized, moved).
    pub layers: Vec<String>,
    /// One line per core difference.
    pub cores: Vec<String>,
    /// Weight mantissas that differ, per core, where the core's synapse structure matches.
    pub weights_changed: u64,
}

impl ProgramDiff {
    fn is_empty(&self) -> bool {
        self.program.is_empty() && self.layers.is_empty() && self.cores.is_empty() && self.weights_changed == 0
    }
}

fn compare(a: &Program, b: &Program) -> ProgramDiff {
    let mut d = ProgramDiff::default();
    let mut field = |name: &str, x: String, y: String| {
        if x != y {
            d.program.push(format!("{name}: {x} -> {y}"));
        }
    };
    field("board", a.board.name.clone(), b.board.name.clone());
    field("timesteps", a.timesteps.to_string(), b.timesteps.to_string());
    field("warmup", a.warmup.to_string(), b.warmup.to_string());
    field("head", format!("{:?}", a.head), format!("{:?}", b.head));
    field("model", a.provenance.model_sha256.clone(), b.provenance.model_sha256.clone());
    field("compiler", a.provenance.compiler.clone(), b.provenance.compiler.clone());
    for (k, v) in &a.provenance.options {
        field(
            &format!("option {k}"),
            v.clone(),
            b.provenance.options.get(k).cloned().unwrap_or_else(|| "(none)".into()),
        );
    }
    for la in &a.layers {
        match b.layers.iter().find(|l| l.name == la.name) {
            None => d.layers.push(format!("- {} ({} neurons)", la.name, la.size)),
            Some(lb) if lb.size != la.size => {
                d.layers.push(format!("~ {}: {} -> {} neurons", la.name, la.size, lb.size))
            }
            Some(lb) if lb.parts != la.parts => {
                let cores = |l: &s2act_ir::program::Layer| {
                    l.parts.iter().map(|p| p.core.to_string()).collect::<Vec<_>>().join(",")
                };
                d.layers.push(format!("~ {}: on cores [{}] -> [{}]", la.name, cores(la), cores(lb)));
            }
            Some(_) => {}
        }
    }
    for lb in b.layers.iter().filter(|lb| !a.layers.iter().any(|la| la.name == lb.name)) {
        d.layers.push(format!("+ {} ({} neurons)", lb.name, lb.size));
    }
    let ids: std::collections::BTreeSet<u32> = a.cores.iter().chain(&b.cores).map(|c| c.id).collect();
    for id in ids {
        match (a.core(id), b.core(id)) {
            (Some(_), None) => d.cores.push(format!("- core {id}")),
            (None, Some(_)) => d.cores.push(format!("+ core {id}")),
            (Some(x), Some(y)) => {
                let shape =
                    |c: &s2act_ir::program::Core| (c.compartments.len(), c.input_axons.len(), c.output_axons.len());
                if shape(x) != shape(y) {
                    d.cores.push(format!("~ core {id}: (compartments, in, out) {:?} -> {:?}", shape(x), shape(y)));
                } else {
                    if x.vth_profiles != y.vth_profiles
                        || x.cx_profiles != y.cx_profiles
                        || x.synapse_formats != y.synapse_formats
                    {
                        d.cores.push(format!("~ core {id}: profiles changed"));
                    }
                    if x.compartments != y.compartments {
                        d.cores.push(format!("~ core {id}: compartment biases or profiles changed"));
                    }
                    for (ax, ay) in x.input_axons.iter().zip(&y.input_axons) {
                        let (mx, my) = (ax.synapses.mantissas(), ay.synapses.mantissas());
                        if mx.len() == my.len() {
                            d.weights_changed += mx.iter().zip(my).filter(|(p, q)| p != q).count() as u64;
                        } else {
                            d.cores.push(format!("~ core {id}: a synapse list changed length"));
                        }
                    }
                }
            }
            (None, None) => unreachable!("the id came from one of them"),
        }
    }
    d
}

fn diff(o: &DiffOptions) -> Result<Status> {
    let (a, b) = (load_program(&o.a)?, load_program(&o.b)?);
    let d = compare(&a, &b);
    if o.json {
        print!("{}", to_json_pretty(&d)?);
    } else {
        println!("--- {}\n+++ {}", o.a.display(), o.b.display());
        for line in d.program.iter().chain(&d.layers).chain(&d.cores) {
            println!("{line}");
        }
        if d.weights_changed > 0 {
            println!("~ {} weight mantissas changed", d.weights_changed);
        }
        if d.is_empty() {
            println!("no differences");
        }
    }
    Ok(if d.is_empty() { 0 } else { 1 })
}
