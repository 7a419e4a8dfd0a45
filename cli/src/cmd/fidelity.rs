//! `s2act fidelity`: how closely a placement program computes its float model's function, on
//! the same observations ([`crate::fidelity`]).

use std::path::PathBuf;

use anyhow::{Context, Result};
use clap::Args;

use crate::Status;
use crate::cmd::program::load_program;
use crate::fidelity::{FidelityReport, measure, measure_popsan};
use crate::io::{load_observations, to_json_pretty};
use crate::plot::{Scatter, scatter_identity};

/// Options of `s2act fidelity`.
#[derive(Args)]
pub struct Options {
    /// The placement program (written by `s2act-compile`).
    #[arg(value_name = "PROGRAM.json")]
    pub program: PathBuf,
    /// The float model the program was compiled from: ONNX, evaluated by the reference
    /// interpreter, or a PopSAN actor's NIR file, run by its spiking float model.
    #[arg(long, value_name = "MODEL.onnx|MODEL.nir")]
    pub model: PathBuf,
    /// Observations: one JSON array of numbers, or an array of them (e.g. a run's
    /// calibration.json; use observations the calibration did not see for an honest figure).
    #[arg(long, value_name = "OBS.json")]
    pub observations: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also draw the chip's outputs against the float model's (one color per output, with
    /// the identity line) into this PNG.
    #[arg(long, value_name = "FILE.png")]
    pub plot: Option<PathBuf>,
}

/// Runs `s2act fidelity`.
pub fn run(o: &Options) -> Result<Status> {
    let program = load_program(&o.program)?;
    let bytes = std::fs::read(&o.model).with_context(|| format!("reading {}", o.model.display()))?;
    let rows = load_observations(&o.observations, Some(program.n_inputs()))?.rows;
    let report = if s2act_hdf5::nir::is_hdf5(&bytes) {
        // A PopSAN actor: against its own spiking float model.
        let file = s2act_hdf5::nir::read(bytes).with_context(|| format!("reading NIR file {}", o.model.display()))?;
        let model = s2act_trainer::popsan::PopSanModel::from_nir(&file.graph)
            .map_err(|e| anyhow::anyhow!("{}: {e}", o.model.display()))?;
        measure_popsan(&program, &model.net, &rows)
    } else {
        let graph = s2act_compiler::import(&bytes).with_context(|| format!("importing {}", o.model.display()))?;
        measure(&program, &graph, &rows)
    }
    .with_context(|| format!("measuring {}", o.program.display()))?;
    if let Some(path) = &o.plot {
        let what = o.program.file_name().map_or_else(|| "program".into(), |n| n.to_string_lossy().into_owned());
        scatter_plot(path, &what, &report)?;
    }
    if o.json {
        print!("{}", to_json_pretty(&report)?);
    } else {
        print!("{}", text(&report));
    }
    Ok(0)
}

/// Chip against float, per output, into `path`; `what` names the program in the title.
pub fn scatter_plot(path: &std::path::Path, what: &str, r: &FidelityReport) -> Result<()> {
    let sets: Vec<Scatter> = r
        .outputs
        .iter()
        .map(|out| Scatter {
            name: format!("output {} (gain {})", out.index, opt(out.gain, 3)),
            points: r.values.iter().map(|(chip, float)| (float[out.index], chip[out.index])).collect(),
        })
        .collect();
    let title = format!(
        "{what}, T = {}: gain {:.3}, relative RMSE {:.3} ({} observations)",
        r.timesteps, r.mean_gain, r.relative_rmse, r.observations
    );
    scatter_identity(path, &title, "float output", "chip output", &sets)
}

fn opt(v: Option<f64>, digits: usize) -> String {
    v.map_or("–".into(), |x| format!("{x:.digits$}"))
}

/// The report as a table for the terminal.
pub fn text(r: &FidelityReport) -> String {
    let mut s = format!(
        "{} observations, T = {}: mean output gain {:.3}, relative RMSE {:.3}{}\n\noutputs (chip on float):\n  {:>5} {:>7} {:>9} {:>9}\n",
        r.observations,
        r.timesteps,
        r.mean_gain,
        r.relative_rmse,
        r.argmax_agreement.map_or(String::new(), |a| format!(", argmax agreement {:.1} %", 100.0 * a)),
        "out",
        "gain",
        "offset",
        "rel RMSE"
    );
    for out in &r.outputs {
        s.push_str(&format!(
            "  {:>5} {:>7} {:>9} {:>9.3}\n",
            out.index,
            opt(out.gain, 3),
            opt(out.offset, 4),
            out.relative_rmse
        ));
    }
    s.push_str(&format!(
        "\nlayers (rate in spikes per step on float activation):\n  {:<28} {:<8} {:>5} {:>8} {:>8} {:>6} {:>13} {:>7} {:>9}\n",
        "layer", "role", "size", "slope", "offset", "R²", "spikes/neuron", "silent", "saturated"
    ));
    for l in &r.layers {
        let (f, sp) = (l.rate_fit, l.spikes);
        let pct = |v: Option<f64>| v.map_or("–".into(), |x| format!("{:.1}%", 100.0 * x));
        s.push_str(&format!(
            "  {:<28} {:<8} {:>5} {:>8} {:>8} {:>6} {:>13} {:>7} {:>9}\n",
            l.name,
            l.role,
            l.size,
            opt(f.map(|f| f.slope), 4),
            opt(f.map(|f| f.offset), 4),
            opt(f.and_then(|f| f.r2), 3),
            opt(sp.map(|s| s.per_neuron), 2),
            pct(sp.map(|s| s.silent)),
            pct(sp.map(|s| s.saturated))
        ));
    }
    s
}
