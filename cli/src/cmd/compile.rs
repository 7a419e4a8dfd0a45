//! `s2act-compile`: ONNX to a Loihi placement program (or to IR).

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::builder::TypedValueParser;
use clap::{Parser, ValueEnum};
use s2act_compiler::netx::export_netx;
use s2act_compiler::nir::{Discretization, NirImportOptions, export_nir, import_nir};
use s2act_compiler::pipeline::pass_names;
use s2act_compiler::quantize::{InputEncoding, QuantOptions, box_rows};
use s2act_compiler::{LowerOptions, OptimizeOptions, Source, import_with, lower_with};
use s2act_ir::program::{Board, Program};
use s2act_ir::{Form, PlacementTable};

use crate::Status;
use crate::args::board_name;
use crate::calibrate::calibrate;
use crate::io::{load_observations, to_json_pretty, write_atomic};

/// What `s2act-compile` writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum Emit {
    /// The placement program (JSON), which `s2act run` executes.
    Program,
    /// The optimized graph as `.s2ir` text (full form: every weight bit).
    Ir,
    /// The placed graph (quantized populations with their cores) as `.s2ir` text.
    PlacedIr,
    /// The optimized float graph as a NIR graph (HDF5, `.nir`): `Affine` layers and the
    /// neurons of the activations (soft-ReLLIF as `LIF`, ReLU as `IF`); what NIR cannot
    /// express is in the file's metadata and printed as warnings. ONNX models only.
    Nir,
    /// The compiled program as a lava-dl netx network (HDF5, `.net`) for Lava's fixed-point
    /// CPU models or Loihi 2 (`lava.lib.dl.netx.hdf5.Network`), bit-exact. An ONNX policy is
    /// then quantized the way Lava computes like Loihi 1 (hidden voltages clip at ±(2^23 − 1)
    /// instead of 0, biases in multiples of 64, readout weights at exponent 0, currents inside
    /// 24 bits); what netx still cannot carry (bias-written input, refractory delays) is
    /// refused with every reason.
    LavaNetx,
}

/// Compile an ONNX policy (exported by `torch.onnx.export`, opset 13 to 21, or by `s2act
/// train`) or a NIR graph of a spiking network (`.nir`, written by snnTorch, Norse, Sinabs,
/// Rockpool, `s2act-compile --emit nir`, ...) into a program for Loihi 1.
///
/// A NIR graph is not rate-converted: its LIF, CubaLIF and IF neurons become chip
/// compartments with the same dynamics at the step `--dt`, and its output is the last
/// layer's spikes (or, after a trailing Affine, an accumulator's voltage). Nodes the chip path
/// cannot take (convolutions, pooling, delays, recurrence) are listed at once.
///
/// The model is imported and simplified by an explicit pipeline of passes (constant folding,
/// Gemm/MatMul canonicalization into dense layers, activation recognition with an e-graph,
/// folding of constants into weights, fusion of consecutive dense layers, dead-code
/// elimination), then converted to spiking LIF populations and quantized to the chip's fixed
/// point, split into parts that fit a core, and placed on the board's cores. The graph is
/// verified after every pass; unsupported operators are listed all at once.
#[derive(Parser)]
#[command(name = "s2act-compile", version, max_term_width = 100)]
pub struct Options {
    /// The model: ONNX (`.onnx`), or NIR (`.nir`, or any HDF5 file).
    pub model: PathBuf,
    /// Output file (default: the model's name with `.program.json` or `.s2ir`).
    #[arg(short, long)]
    pub output: Option<PathBuf>,
    /// What to emit.
    #[arg(long, value_enum, default_value = "program")]
    pub emit: Emit,
    /// Target board: kapoho-bay (2 chips), loihi-1chip, nahuku-32.
    #[arg(long, default_value = "kapoho-bay", value_parser = board_name)]
    pub board: String,
    /// Time steps per inference (the rate window; default 64, and for a NIR graph that gives
    /// its own window, as PopSAN actors do, that window plus one step per chip layer).
    #[arg(long)]
    pub timesteps: Option<u32>,
    /// Leading steps the readout ignores (default: the number of hops to the readout).
    #[arg(long)]
    pub warmup: Option<u32>,
    /// Calibration observations (a JSON array of observation vectors; `s2act train` writes
    /// one next to the model): layer scales come from a high percentile of their activations,
    /// and the closed-loop calibration fits the chip to the float model on them. Without it,
    /// 256 observations spread uniformly over ±--input-range stand in for them.
    #[arg(long, value_name = "FILE.json")]
    pub calibration: Option<PathBuf>,
    /// Largest |observation| the network is compiled for when there is no --calibration set;
    /// beyond it the chip's outputs stop tracking the float model's. It also bounds the range
    /// on which an activation that no rule recognizes is checked against ReLU and soft-ReLLIF.
    #[arg(long, value_name = "X", default_value_t = 1.0, value_parser = parse_input_range)]
    pub input_range: f64,
    /// How observations enter the chip: `spike` (the default, nengo-loihi's path: the host
    /// turns each value into on/off spike trains by error diffusion and sends them to the
    /// first layer's axons; the first layer's products stay on chip, and the injected spikes
    /// are counted), `rate` (input compartments whose spike rate follows the value, all on
    /// chip; their reset to zero makes the rate a staircase, which costs accuracy) or `bias`
    /// (the host computes the first layer's W x + b and writes it into its bias).
    #[arg(long, default_value = "spike", value_parser = clap::builder::PossibleValuesParser::new(["rate", "bias", "spike"]).map(|s| s.parse::<InputEncoding>().expect("a listed value")))]
    pub input_encoding: InputEncoding,
    /// Scale observation values on the host before encoding (rate and spike input):
    /// `per-value` divides each by its own largest |value| in the calibration set (small
    /// values then spike as often as large ones, values that never move are dropped, and the
    /// first layer's weights take the inverse; program format version 2 when a factor is not
    /// 1), `global` every value by the largest |value| of any.
    #[arg(long, value_name = "HOW", default_value = "per-value", value_parser = ["global", "per-value"])]
    pub input_scale: String,
    /// Spikes per step at each layer's scale point (default: 2/√timesteps, within 0.05–0.5).
    #[arg(long)]
    pub max_rate: Option<f64>,
    /// Spikes per step of an input compartment at the largest observation (rate encoding;
    /// default: --max-rate).
    #[arg(long)]
    pub input_rate: Option<f64>,
    /// Synaptic filter of the first hidden layer under rate encoding, in steps (default:
    /// --tau-syn).
    #[arg(long)]
    pub input_tau_syn: Option<f64>,
    /// Percentile of calibration activations that sets each layer's scale point.
    #[arg(long, default_value_t = s2act_ir::rate_code::DEFAULT_SCALE_PERCENTILE)]
    pub percentile: f64,
    /// Synaptic filter time constant of hidden layers, in steps, or `none`.
    #[arg(long, default_value = "5", value_parser = tau_syn)]
    pub tau_syn: TauSyn,
    /// Treat observations as unsigned (one input compartment per value instead of on/off pairs;
    /// default: decided from the calibration set).
    #[arg(long, conflicts_with = "signed_inputs")]
    pub unsigned_inputs: bool,
    /// Treat observations as signed (on/off pairs).
    #[arg(long)]
    pub signed_inputs: bool,
    /// Give every layer part a core of its own instead of sharing cores between small layers.
    #[arg(long)]
    pub no_packing: bool,
    /// The action head: categorical:N, multi_categorical:N,M,... or continuous:D (default:
    /// the model's `s2act.head` metadata, else from the output's name).
    #[arg(long)]
    pub head: Option<String>,
    /// Print the graph after this pass to standard error (repeatable; `import` and `all` too).
    #[arg(long = "dump-after", value_name = "PASS")]
    pub dump_after: Vec<String>,
    /// Write a JSON report (per-pass timings and notes, per-layer quantization, placement).
    #[arg(long, value_name = "FILE.json")]
    pub report: Option<PathBuf>,
    /// Print per-pass timings to standard error.
    #[arg(long)]
    pub timings: bool,
    /// Refuse (exit status 2, nothing written) a program whose quantized graph's output error,
    /// relative to the output scale, exceeds this bound: one outlier weight or a wrong scale
    /// gives errors near 1, a good conversion about 1e-2.
    #[arg(long, value_name = "RELATIVE", default_value_t = 0.1, value_parser = parse_max_error)]
    pub max_error: f64,
    /// Quantize so that Lava computes the program exactly as Loihi 1 does (implied by
    /// `--emit lava-netx`): hidden voltages clip at ±(2^23 − 1) instead of 0, biases are
    /// multiples of 64, readout weights stay at exponent 0 and currents inside 24 bits. With
    /// `--emit program`, the simulator runs what Lava would.
    #[arg(long)]
    pub lava_compatible: bool,
    /// NIR input with sign-split synapses (a PopSAN actor): one excitatory and one inhibitory
    /// 8-bit format per layer, as PopSAN's authors deployed it, without the third format that
    /// carries up to 7 more bits of every weight (as many as the registers leave room for).
    /// Implied by `--lava-compatible`: netx stores one 8-bit weight per synapse.
    #[arg(long)]
    pub no_fine_weights: bool,
    /// NIR input: the simulation step, in seconds, that the graph's time constants are
    /// discretized at (the NIR paper's graphs use 1e-4).
    #[arg(long, value_name = "SECONDS", default_value_t = 1e-4, value_parser = parse_dt)]
    pub dt: f64,
    /// NIR input: how time constants become retentions per step: `exact` (`e^(−dt/τ)`, the
    /// exact solution for an input held over a step) or `euler` (`1 − dt/τ`, how snnTorch
    /// defines the parameters it exports, so its networks keep their own dynamics).
    #[arg(long, value_name = "HOW", default_value = "exact", value_parser = ["exact", "euler"])]
    pub nir_discretization: String,
    /// Skip the closed-loop calibration: by default the program is run on the simulator on
    /// the calibration observations and every layer is corrected, neuron by neuron, until its
    /// spike rates track the float activations; every fifth observation is held out to
    /// measure the chip's error before and after.
    #[arg(long)]
    pub no_chip_calibration: bool,
}

/// A synaptic filter setting.
#[derive(Clone, Copy, Debug)]
pub struct TauSyn(pub Option<f64>);

fn tau_syn(s: &str) -> Result<TauSyn, String> {
    if s == "none" {
        return Ok(TauSyn(None));
    }
    match s.parse::<f64>() {
        Ok(t) if t > 0.0 && t.is_finite() => Ok(TauSyn(Some(t))),
        _ => Err(format!("`{s}` is not a positive number of steps or `none`")),
    }
}

/// Runs `s2act-compile`.
pub fn run(o: &Options) -> Result<Status> {
    let known = pass_names();
    for d in &o.dump_after {
        if !matches!(d.as_str(), "all" | "import") && !known.contains(&d.as_str()) {
            bail!("--dump-after: unknown pass `{d}`; the passes are: import, {}, or `all`", known.join(", "));
        }
    }
    let bytes = std::fs::read(&o.model).with_context(|| format!("reading {}", o.model.display()))?;
    if is_nir(&o.model, &bytes) {
        return run_nir(o, bytes);
    }
    let calibration = match &o.calibration {
        Some(path) => Some(load_observations(path, None)?.rows),
        None => None,
    };
    let signed_inputs = if o.unsigned_inputs {
        Some(false)
    } else if o.signed_inputs {
        Some(true)
    } else {
        None
    };
    let options = LowerOptions {
        quant: QuantOptions {
            timesteps: o.timesteps.unwrap_or(64),
            warmup: o.warmup,
            max_rate: o.max_rate,
            percentile: o.percentile,
            tau_syn: o.tau_syn.0,
            input_encoding: o.input_encoding,
            calibration,
            signed_inputs,
            input_rate: o.input_rate,
            input_tau_syn: o.input_tau_syn,
            per_value_input_scale: o.input_scale == "per-value",
            lava_compatible: o.lava_compatible || o.emit == Emit::LavaNetx,
            ..QuantOptions::default()
        },
        board: Board::preset(&o.board).expect("validated by clap"),
        packing: !o.no_packing,
        head: o.head.clone(),
        source: Source::of(
            o.model.file_name().map_or_else(|| "model.onnx".into(), |n| n.to_string_lossy().into_owned()),
            &bytes,
        ),
    };
    let wants = |pass: &str| o.dump_after.iter().any(|d| d == "all" || d == pass);
    if wants("import") {
        let graph =
            s2act_compiler::onnx::import_onnx(&bytes).with_context(|| format!("importing {}", o.model.display()))?;
        eprintln!("// after import\n{}", s2act_ir::print(&graph, Form::Summary));
    }
    let dump = |pass: &str, g: &s2act_ir::Graph| {
        if wants(pass) {
            eprintln!("// after {pass}\n{}", s2act_ir::print(g, Form::Summary));
        }
    };
    // The declared observation range also bounds activation recognition's numeric check.
    let signed = options.quant.signed_inputs.unwrap_or(true);
    let input_range = if signed { (-o.input_range, o.input_range) } else { (0.0, o.input_range) };
    let front = OptimizeOptions { input_range, ..OptimizeOptions::default() };
    let (optimized, mut passes) =
        import_with(&bytes, &front, dump).with_context(|| format!("compiling {}", o.model.display()))?;
    let mut options = options;
    if options.quant.calibration.is_none() && o.emit != Emit::Ir {
        // Scales from bounds propagated through the weights are so loose that the network is
        // silent; observations spread over the declared range give real activations.
        let width = optimized
            .inputs
            .first()
            .map_or(0, |&i| optimized[i].outputs[0].shape.iter().skip(1).filter_map(|d| d.fixed()).product::<usize>());
        eprintln!(
            "note: no --calibration: scales and the chip calibration come from 256 observations spread uniformly \
             over {} (--input-range); for observations beyond it the outputs are not calibrated",
            if signed { format!("[−{0}, {0}]", o.input_range) } else { format!("[0, {}]", o.input_range) }
        );
        options.quant.calibration = Some(box_rows(width, o.input_range, signed, 256));
    }
    let out = o.output.clone().unwrap_or_else(|| o.model.with_extension(default_extension(o.emit)));
    if o.emit == Emit::Nir {
        print_timings(o, &passes);
        let producer = format!("s2act-compile {}", env!("CARGO_PKG_VERSION"));
        let export = export_nir(&optimized, &producer, &options.source.name)
            .with_context(|| format!("exporting {} to NIR", o.model.display()))?;
        let bytes = s2act_hdf5::nir::write(&export.graph).with_context(|| format!("encoding {}", out.display()))?;
        write_atomic(&out, &bytes)?;
        for w in &export.warnings {
            eprintln!("warning: {w}");
        }
        eprintln!(
            "wrote {}: NIR {} graph, {} nodes, {} edges (the optimized float graph)",
            out.display(),
            s2act_hdf5::nir::NIR_VERSION,
            export.graph.nodes.len(),
            export.graph.edges.len()
        );
        return Ok(0);
    }
    if o.emit == Emit::Ir {
        // The optimized graph exists whether or not the back half would succeed on it.
        print_timings(o, &passes);
        write_atomic(&out, s2act_ir::print(&optimized, Form::Full).as_bytes())?;
        if let Some(path) = &o.report {
            let report = serde_json::json!({
                "model": o.model,
                "model_sha256": options.source.sha256,
                "output": out,
                "passes": passes,
                "total_micros": passes.iter().map(|r| r.micros).sum::<u64>(),
            });
            write_atomic(path, to_json_pretty(&report)?.as_bytes())?;
        }
        eprintln!("wrote {}: the optimized graph, {} nodes", out.display(), optimized.len());
        return Ok(0);
    }
    let mut lowered = lower_with(&optimized, &options, dump)
        .with_context(|| format!("compiling {}", o.model.display()))
        .map_err(|e| with_recognition_notes(e, &passes))?;
    let calibration = match (&options.quant.calibration, o.no_chip_calibration) {
        (Some(rows), false) => {
            let c = calibrate(&optimized, &options, rows).with_context(|| {
                format!("calibrating {} on the simulator (--no-chip-calibration skips it)", o.model.display())
            })?;
            let r = &c.report;
            eprintln!(
                "chip error on {} held-out calibration observations: {} (uncorrected: {}){}",
                r.held_out_observations,
                r.after,
                r.before,
                if r.applied { "" } else { "; the corrections did not help, so the program is uncorrected" }
            );
            // The lowering the calibration kept; the pass reports are the first lowering's.
            let passes = std::mem::take(&mut lowered.passes);
            lowered = c.lowered;
            lowered.passes = passes;
            Some(c.report)
        }
        _ => None,
    };
    passes.extend(lowered.passes);
    print_timings(o, &passes);
    for warning in &lowered.quant.warnings {
        eprintln!("warning: {warning}");
    }
    let error = lowered.quant.relative_output_error;
    // A NaN error (a broken conversion) is refused too.
    if error.is_nan() || error > o.max_error {
        bail!(
            "{}: the quantized graph's output error is {error:.2e} of the output scale, above --max-error {}; \
             see the per-layer scales with --report (an outlier weight or a calibration set unlike the inputs?)",
            o.model.display(),
            o.max_error
        );
    }
    let table = PlacementTable::of(&lowered.program);
    write_output(o, &out, &lowered.program, &lowered.placed)?;
    if let Some(path) = &o.report {
        let report = serde_json::json!({
            "model": o.model,
            "model_sha256": lowered.program.provenance.model_sha256,
            "output": out,
            "passes": passes,
            "total_micros": passes.iter().map(|r| r.micros).sum::<u64>(),
            "quantization": lowered.quant,
            "chip_calibration": calibration,
            "placement": table,
        });
        write_atomic(path, to_json_pretty(&report)?.as_bytes())?;
    }
    eprintln!(
        "wrote {}: {} layers on {} core(s), {} steps per inference, output error of the quantized graph {:.2e} (relative)",
        out.display(),
        lowered.program.layers.len(),
        table.n_cores,
        lowered.program.timesteps,
        lowered.quant.relative_output_error
    );
    Ok(0)
}

fn parse_input_range(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("`{s}` is not a positive number")),
    }
}

fn parse_dt(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(x) if x > 0.0 && x.is_finite() => Ok(x),
        _ => Err(format!("`{s}` is not a positive number of seconds (e.g. 1e-4)")),
    }
}

fn parse_max_error(s: &str) -> Result<f64, String> {
    match s.parse::<f64>() {
        Ok(e) if e > 0.0 => Ok(e),
        _ => Err(format!("`{s}` is not a positive relative error (e.g. 0.1)")),
    }
}

/// With `--timings`, one line per pass on standard error.
fn print_timings(o: &Options, passes: &[s2act_compiler::passes::PassReport]) {
    if !o.timings {
        return;
    }
    for r in passes {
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

fn default_extension(emit: Emit) -> &'static str {
    match emit {
        Emit::Program => "program.json",
        Emit::Ir | Emit::PlacedIr => "s2ir",
        Emit::Nir => "nir",
        Emit::LavaNetx => "net",
    }
}

/// Whether the model is a NIR file: by extension, else by the HDF5 signature.
fn is_nir(path: &std::path::Path, bytes: &[u8]) -> bool {
    path.extension().is_some_and(|e| e == "nir") || s2act_hdf5::nir::is_hdf5(bytes)
}

/// `s2act-compile MODEL.nir`: a spiking network compiled straight to the chip.
fn run_nir(o: &Options, bytes: Vec<u8>) -> Result<Status> {
    match o.emit {
        Emit::Program | Emit::PlacedIr | Emit::LavaNetx => {}
        Emit::Ir => bail!(
            "{}: --emit ir writes the optimized float graph, which a NIR import does not have (it is compiled \
             straight to the chip); use --emit placed-ir or --emit program",
            o.model.display()
        ),
        Emit::Nir => bail!("{}: the model is already NIR; --emit nir exports ONNX models", o.model.display()),
    }
    let source = Source::of(
        o.model.file_name().map_or_else(|| "model.nir".into(), |n| n.to_string_lossy().into_owned()),
        &bytes,
    );
    let file = s2act_hdf5::nir::read(bytes).with_context(|| format!("reading NIR file {}", o.model.display()))?;
    // The ONNX path's conversion options have no meaning for a spiking network given by its
    // own parameters; say so rather than ignore them quietly.
    let ignored: Vec<&str> = [
        (o.calibration.is_some(), "--calibration"),
        (o.no_chip_calibration, "--no-chip-calibration"),
        (o.max_rate.is_some(), "--max-rate"),
    ]
    .into_iter()
    .filter_map(|(given, name)| given.then_some(name))
    .collect();
    if !ignored.is_empty() {
        eprintln!("warning: {} do not apply to NIR input and are ignored", ignored.join(", "));
    }
    let options = NirImportOptions {
        dt: o.dt,
        discretization: if o.nir_discretization == "euler" { Discretization::Euler } else { Discretization::Exact },
        timesteps: o.timesteps,
        warmup: o.warmup,
        board: Board::preset(&o.board).expect("validated by clap"),
        packing: !o.no_packing,
        head: o.head.clone(),
        fine_weights: !(o.no_fine_weights || o.lava_compatible || o.emit == Emit::LavaNetx),
        source,
    };
    let started = std::time::Instant::now();
    let imported =
        import_nir(&file.graph, &options).with_context(|| format!("compiling NIR file {}", o.model.display()))?;
    let micros = started.elapsed().as_micros();
    print_timings(o, &imported.passes);
    let out = o.output.clone().unwrap_or_else(|| o.model.with_extension(default_extension(o.emit)));
    let table = PlacementTable::of(&imported.program);
    write_output(o, &out, &imported.program, &imported.placed)?;
    if let Some(path) = &o.report {
        let report = serde_json::json!({
            "model": o.model,
            "model_sha256": imported.program.provenance.model_sha256,
            "nir_version": file.version,
            "output": out,
            "dt": o.dt,
            "layers": imported.layers,
            "passes": imported.passes,
            "total_micros": micros,
            "placement": table,
        });
        write_atomic(path, to_json_pretty(&report)?.as_bytes())?;
    }
    for l in &imported.layers {
        for w in &l.warnings {
            eprintln!("warning: layer `{}`: {w}", l.name);
        }
        eprintln!(
            "  {:<16} {:<8} {:>5} neurons  decay_u {:>4}  decay_v {:>4}  vth_mant {:>6}  wgt_exp {:>2}{}  weight error {:.1e}, bias error {:.1e} of threshold (scale limited by {})",
            l.name,
            l.neuron,
            l.size,
            l.decay_u,
            l.decay_v,
            l.vth_mant,
            l.wgt_exp,
            if l.fine_bits > 0 { format!(" (+{} fine bits)", l.fine_bits) } else { String::new() },
            l.max_weight_error,
            l.max_bias_error,
            l.limited_by
        );
    }
    eprintln!(
        "wrote {}: NIR {} graph at dt = {} s, {} layers on {} core(s), {} steps per inference",
        out.display(),
        file.version,
        o.dt,
        imported.program.layers.len(),
        table.n_cores,
        imported.program.timesteps
    );
    Ok(0)
}

/// Writes the compiled program in the form `--emit` asks for (program JSON, placed IR, or a
/// lava-dl netx network).
fn write_output(o: &Options, out: &std::path::Path, program: &Program, placed: &s2act_ir::Graph) -> Result<()> {
    match o.emit {
        Emit::PlacedIr => write_atomic(out, s2act_ir::print(placed, Form::Full).as_bytes()),
        Emit::LavaNetx => {
            let net =
                export_netx(program).with_context(|| format!("exporting {} to lava-dl netx", o.model.display()))?;
            let bytes = s2act_hdf5::netx::write(&net).with_context(|| format!("encoding {}", out.display()))?;
            write_atomic(out, &bytes)
        }
        _ => write_atomic(out, format!("{}\n", program.to_json()).as_bytes()),
    }
}

/// `e`, followed by what activation recognition said about the subgraphs it did not
/// recognize: a lowering that fails on an element-wise node is most often an activation
/// written in a form neither the rules nor the numeric fit accept, and the fit's note says
/// how far from the family it is and where.
fn with_recognition_notes(e: anyhow::Error, passes: &[s2act_compiler::passes::PassReport]) -> anyhow::Error {
    let refused: Vec<&String> = passes
        .iter()
        .filter(|r| r.pass == "recognize-activations")
        .flat_map(|r| &r.notes)
        .filter(|n| n.contains("not recognized"))
        .collect();
    if refused.is_empty() {
        return e;
    }
    let notes: Vec<String> = refused.iter().map(|n| format!("  {n}")).collect();
    anyhow::anyhow!("{e:#}\nnote: activation recognition left these subgraphs as written:\n{}", notes.join("\n"))
}
