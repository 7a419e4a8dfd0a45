//! `s2act reproduce`: the paper's Table I and Figure 5, end to end on this machine.
//!
//! For every scenario and seed: train with the reported configuration
//! (`trainer/configs/<scenario>.toml`), take the exported `actor.onnx` and its
//! `calibration.json`, compile it for the chip at the chosen T with both input encodings,
//! then evaluate the float policy (the compiler's reference interpreter) and the on-chip
//! policies (every decision one inference on the bit-accurate simulator) on the same
//! evaluation episodes. A sweep over T on the first seed's actor shows the trade-off between
//! success, latency and energy. Everything lands in `--out`: `report.md`, `report.json`, the
//! plots, and under `runs/` every run directory and compiled program.
//!
//! Runs are reused: a run directory that already holds a checkpoint is resumed (a finished
//! run is only reloaded), so an interrupted `reproduce` continues where it stopped and a
//! second one only re-evaluates. `--fresh` retrains.
//!
//! Two chip rows are reported because the input encoding is the one choice that moves the
//! success rate (see README "Results"): on-chip rate-encoded input compartments (the
//! compiler's default; every product on the chip) and bias input (LOIHI.md §7.1's
//! recommendation: the host computes the first layer's input currents and writes them as
//! biases, as the SNN toolbox and NengoLoihi's off-chip first layers do). The headline row
//! "S2Act chip (simulated Loihi)" is the bias-input one; the other is reported beside it.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{CompileOptions, compile};
use s2act_ir::program::Board;
use s2act_trainer::config::{ConfigPatch, TrainConfig};
use s2act_trainer::env::Scenario;
use s2act_trainer::run::{IterationMetrics, Progress, RunOptions, possible_outcomes, success_outcome, train};
use serde::Serialize;

use crate::Status;
use crate::args::{board_name, parse_profile, parse_scenario};
use crate::cmd::eval::{ChipProgram, ChipStats, EvalStats, FloatModel, episode_bar, evaluate};
use crate::io::{load_observations, to_json_pretty, write_atomic};
use crate::plot::{BarGroup, LineChart, Series, StackedBar, line_chart, stacked_bars};

/// Options of `s2act reproduce`.
#[derive(Args)]
pub struct Options {
    /// The short version (the README's first command): ctf-1v1 only, one seed, 500,000
    /// training steps, 500 episodes per sweep point; about a minute and a half on 2 cores.
    /// Options given explicitly still override it.
    #[arg(long)]
    pub quick: bool,
    /// Where to write report.md, report.json, the plots and `runs/`.
    #[arg(long, default_value = "report")]
    pub out: PathBuf,
    /// Scenarios, comma-separated (default: ctf-1v1,ctf-2v2,parking; ctf-1v1 with --quick).
    #[arg(long, value_delimiter = ',', value_parser = parse_scenario)]
    pub scenarios: Vec<Scenario>,
    /// Training seeds, comma-separated (default: 1,2,3; 1 with --quick).
    #[arg(long, value_delimiter = ',')]
    pub seeds: Vec<u64>,
    /// Environment steps per training run (default: the reported configuration's, 1,000,000
    /// for ctf-1v1 and parking, 500,000 for ctf-2v2; 500,000 with --quick).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Evaluation episodes of every policy (float and chip).
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the evaluation environments: every policy meets the same episodes.
    #[arg(long, default_value_t = 100)]
    pub eval_seed: u64,
    /// Time steps per inference of the reported chip rows.
    #[arg(long, default_value_t = 64, value_parser = clap::value_parser!(u32).range(1..=65536))]
    pub timesteps: u32,
    /// T values of the sweep, comma-separated (an empty value skips the sweep).
    #[arg(long, value_delimiter = ',', default_value = "8,16,32,64,128,256")]
    pub sweep: Vec<u32>,
    /// Episodes per sweep point (default: --episodes; 500 with --quick).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..))]
    pub sweep_episodes: Option<u64>,
    /// Energy profile of the chip rows: sana-fe or davies2018 (LOIHI.md §9).
    #[arg(long, default_value = "sana-fe", value_parser = parse_profile)]
    pub profile: s2act_runtime::Profile,
    /// The board to compile for.
    #[arg(long, default_value = "kapoho-bay", value_parser = board_name)]
    pub board: String,
    /// Retrain every run from scratch (deletes its run directory under `--out/runs` first).
    #[arg(long)]
    pub fresh: bool,
    /// Print report.json on stdout instead of the tables.
    #[arg(long)]
    pub json: bool,
}

/// The settings after `--quick` and the defaults are applied.
#[derive(Clone, Debug, Serialize)]
pub struct Settings {
    /// Scenarios, in order.
    pub scenarios: Vec<&'static str>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Training steps override (`None`: each scenario's reported configuration).
    pub steps: Option<u64>,
    /// Evaluation episodes per policy.
    pub episodes: u64,
    /// Seed of the evaluation environments.
    pub eval_seed: u64,
    /// T of the reported chip rows.
    pub timesteps: u32,
    /// T values of the sweep.
    pub sweep: Vec<u32>,
    /// Episodes per sweep point.
    pub sweep_episodes: u64,
    /// Energy profile.
    pub profile: &'static str,
    /// Board.
    pub board: String,
    /// Whether this was `--quick`.
    pub quick: bool,
}

impl Settings {
    fn of(o: &Options) -> Result<(Settings, Vec<Scenario>)> {
        let scenarios = if !o.scenarios.is_empty() {
            o.scenarios.clone()
        } else if o.quick {
            vec![Scenario::Ctf1v1]
        } else {
            Scenario::ALL.to_vec()
        };
        let seeds = if !o.seeds.is_empty() {
            o.seeds.clone()
        } else if o.quick {
            vec![1]
        } else {
            vec![1, 2, 3]
        };
        let mut unique = seeds.clone();
        unique.sort_unstable();
        unique.dedup();
        if unique.len() != seeds.len() {
            bail!("--seeds lists a seed twice: {seeds:?}");
        }
        if o.sweep.contains(&0) {
            bail!("--sweep: T = 0 is not a window length");
        }
        let settings = Settings {
            scenarios: scenarios.iter().map(|s| s.name()).collect(),
            seeds,
            steps: o.steps.or(o.quick.then_some(500_000)),
            episodes: o.episodes,
            eval_seed: o.eval_seed,
            timesteps: o.timesteps,
            sweep: o.sweep.clone(),
            sweep_episodes: o.sweep_episodes.unwrap_or(if o.quick { 500 } else { o.episodes }),
            profile: o.profile.name(),
            board: o.board.clone(),
            quick: o.quick,
        };
        Ok((settings, scenarios))
    }
}

/// The two ways an observation reaches the chip (module documentation).
const ENCODINGS: [(InputEncoding, &str); 2] = [(InputEncoding::Bias, "bias"), (InputEncoding::Rate, "rate")];

/// One training seed of one scenario, trained and evaluated.
#[derive(Serialize)]
pub struct SeedResult {
    /// The training seed.
    pub seed: u64,
    /// The run directory.
    pub run_dir: PathBuf,
    /// Environment steps trained.
    pub env_steps: u64,
    /// Training wall time, seconds (summed over resumed parts).
    pub train_wall_s: f64,
    /// Iterations this invocation trained (0 when the run directory already held the whole run).
    pub iterations_trained_now: u64,
    /// Success rate of the training episodes over the last 100 (sampled actions).
    pub final_train_success: Option<f64>,
    /// The float policy.
    pub float: EvalStats,
    /// The chip policy with bias input.
    pub chip_bias: EvalStats,
    /// The chip policy with on-chip rate-encoded input.
    pub chip_rate: EvalStats,
    /// Relative output error of the quantised graphs (compiler's check), bias then rate.
    pub quant_error: [f64; 2],
    #[serde(skip)]
    metrics: Vec<IterationMetrics>,
}

/// A mean and standard deviation over seeds (population std; 0 for one seed).
#[derive(Clone, Copy, Debug, Serialize)]
pub struct MeanStd {
    /// Mean.
    pub mean: f64,
    /// Standard deviation over seeds.
    pub std: f64,
}

impl MeanStd {
    fn of(values: impl IntoIterator<Item = f64>) -> MeanStd {
        let v: Vec<f64> = values.into_iter().collect();
        let n = v.len().max(1) as f64;
        let mean = v.iter().sum::<f64>() / n;
        let var = v.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n;
        MeanStd { mean, std: var.sqrt() }
    }
}

/// One row of the table (ours).
#[derive(Serialize)]
pub struct Row {
    /// Row label.
    pub method: String,
    /// Where it ran.
    pub hardware: String,
    /// Energy per inference, joules (chip rows only).
    pub epi_j: Option<MeanStd>,
    /// Mean inference time, ms: the chip's estimated time for chip rows, the interpreter's
    /// wall time for the float row.
    pub mint_ms: MeanStd,
    /// The simulator's wall time per inference on this machine, ms (chip rows).
    pub sim_wall_ms: Option<MeanStd>,
    /// Mean training time, hours (float row).
    pub mtrt_h: Option<MeanStd>,
    /// Outcome name to percentage of episodes.
    pub outcomes: Vec<(&'static str, MeanStd)>,
}

/// One point of the T sweep.
#[derive(Serialize)]
pub struct SweepPoint {
    /// Time steps per inference.
    pub timesteps: u32,
    /// Input encoding.
    pub encoding: &'static str,
    /// Success percentage.
    pub success_pct: f64,
    /// Mean estimated chip time per inference, ms.
    pub chip_ms: f64,
    /// Mean simulator wall time per inference, ms.
    pub sim_wall_ms: f64,
    /// Mean energy per inference, joules.
    pub energy_j: f64,
}

/// A row of the paper's Table I (METHOD.md §7), for comparison.
#[derive(Serialize)]
pub struct PaperRow {
    /// Row label.
    pub method: &'static str,
    /// Where it ran.
    pub hardware: &'static str,
    /// EpI, J per inference.
    pub epi_j: f64,
    /// MInT, ms.
    pub mint_ms: f64,
    /// MTrT, hours.
    pub mtrt_h: Option<f64>,
    /// Outcome percentages by our outcome names; the paper does not break parking's rest down.
    pub outcomes: Vec<(&'static str, f64)>,
}

/// Everything measured for one scenario.
#[derive(Serialize)]
pub struct ScenarioReport {
    /// The scenario.
    pub scenario: &'static str,
    /// The name of the success outcome.
    pub success: &'static str,
    /// Every outcome, in table order.
    pub outcome_names: Vec<&'static str>,
    /// Training steps per run.
    pub train_steps: u64,
    /// Per seed.
    pub seeds: Vec<SeedResult>,
    /// Our rows: float, chip (bias input), chip (rate input).
    pub rows: Vec<Row>,
    /// The paper's S2Act rows.
    pub paper: Vec<PaperRow>,
    /// Success of the headline chip row minus the float row, percentage points (mean over seeds).
    pub chip_minus_float_pp: f64,
    /// The same for the rate-input chip row.
    pub chip_rate_minus_float_pp: f64,
    /// The T sweep (first seed's actor).
    pub sweep: Vec<SweepPoint>,
    /// Plots written, relative to the report directory.
    pub plots: Vec<String>,
}

/// `report.json`.
#[derive(Serialize)]
pub struct Report {
    /// s2act version.
    pub version: &'static str,
    /// The settings.
    pub settings: Settings,
    /// Logical CPUs of this machine.
    pub cpus: usize,
    /// Per scenario.
    pub scenarios: Vec<ScenarioReport>,
    /// Wall time of the whole command, seconds.
    pub wall_time_s: f64,
    /// The targets of issue 8, checked.
    pub targets: Vec<Target>,
    /// Plots not per scenario.
    pub plots: Vec<String>,
}

/// A target and whether it was met.
#[derive(Serialize)]
pub struct Target {
    /// What is asked.
    pub target: String,
    /// What was measured.
    pub measured: String,
    /// Met or not.
    pub met: bool,
}

/// Runs `s2act reproduce`.
pub fn run(o: &Options) -> Result<Status> {
    let start = Instant::now();
    let (settings, scenarios) = Settings::of(o)?;
    std::fs::create_dir_all(&o.out).with_context(|| format!("creating {}", o.out.display()))?;
    let board = Board::preset(&o.board).expect("validated by clap");
    let mut reports = Vec::new();
    for (k, &scenario) in scenarios.iter().enumerate() {
        eprintln!("== {scenario} ({} of {})", k + 1, scenarios.len());
        reports.push(run_scenario(o, &settings, scenario, &board)?);
    }
    let mut plots = Vec::new();
    let groups: Vec<BarGroup> = reports.iter().map(outcome_group).collect();
    stacked_bars(&o.out.join("outcomes.png"), "Outcomes of the evaluation episodes", &groups)?;
    plots.push("outcomes.png".to_string());
    let targets = targets(&reports, settings.timesteps);
    let report = Report {
        version: env!("CARGO_PKG_VERSION"),
        settings,
        cpus: std::thread::available_parallelism().map_or(1, usize::from),
        scenarios: reports,
        wall_time_s: start.elapsed().as_secs_f64(),
        targets,
        plots,
    };
    write_atomic(&o.out.join("report.json"), to_json_pretty(&report)?.as_bytes())?;
    let md = markdown(&report);
    write_atomic(&o.out.join("report.md"), md.as_bytes())?;
    if o.json {
        print!("{}", to_json_pretty(&report)?);
    } else {
        print!("{}", tables(&report));
        println!("wrote {} (report.md, report.json, plots) in {:.0} s", o.out.display(), report.wall_time_s);
    }
    Ok(0)
}

fn run_scenario(o: &Options, s: &Settings, scenario: Scenario, board: &Board) -> Result<ScenarioReport> {
    let env_config = scenario.config();
    let outcome_names: Vec<&'static str> = possible_outcomes(&env_config).into_iter().map(|x| x.name()).collect();
    let success = success_outcome(&env_config).name();
    let mut seeds = Vec::new();
    let mut train_steps = 0;
    for &seed in &s.seeds {
        let patch = ConfigPatch { seed: Some(seed), total_timesteps: s.steps, ..ConfigPatch::default() };
        let config = TrainConfig::reported(scenario).merge(patch).resolve()?;
        train_steps = config.num_iterations() * config.batch_size() as u64;
        let dir = o.out.join("runs").join(format!("{scenario}-seed{seed}"));
        seeds.push(run_seed(o, s, &config, &dir, board)?);
    }
    let rows = summary_rows(&seeds, &outcome_names, s.profile);
    let success_of = |r: &Row| r.outcomes.iter().find(|(n, _)| *n == success).map_or(0.0, |(_, m)| m.mean);
    let chip_minus_float_pp = success_of(&rows[1]) - success_of(&rows[0]);
    let chip_rate_minus_float_pp = success_of(&rows[2]) - success_of(&rows[0]);
    let sweep = if s.sweep.is_empty() { Vec::new() } else { run_sweep(o, s, scenario, &seeds[0], board, success)? };
    let mut report = ScenarioReport {
        scenario: scenario.name(),
        success,
        outcome_names,
        train_steps,
        seeds,
        rows,
        paper: paper_rows(scenario),
        chip_minus_float_pp,
        chip_rate_minus_float_pp,
        sweep,
        plots: Vec::new(),
    };
    report.plots = scenario_plots(&o.out, &report)?;
    Ok(report)
}

fn bar_style(bar: &ProgressBar, unit: &str) {
    let template = format!("{{prefix}} {{bar:30}} {{pos}}/{{len}} {unit}  {{per_sec}}  ETA {{eta}}  {{msg}}");
    bar.set_style(ProgressStyle::with_template(&template).expect("a valid template"));
}

fn run_seed(o: &Options, s: &Settings, config: &TrainConfig, dir: &Path, board: &Board) -> Result<SeedResult> {
    let scenario = config.env;
    if o.fresh && dir.exists() {
        std::fs::remove_dir_all(dir).with_context(|| format!("removing {} (--fresh)", dir.display()))?;
    }
    let files = s2act_trainer::run::RunFiles::new(dir);
    let resume = files.checkpoint.exists();
    let total = config.num_iterations() * config.batch_size() as u64;
    eprintln!(
        "  seed {}: {} {} steps in {}",
        config.seed,
        if resume { "resuming or reloading" } else { "training" },
        total,
        dir.display()
    );
    let bar = ProgressBar::new(total);
    bar_style(&bar, "steps");
    bar.set_prefix(format!("{scenario} seed {}", config.seed));
    let mut trained_now = 0u64;
    let mut on_progress = |p: &Progress| {
        trained_now += 1;
        bar.set_position(p.metrics.env_steps);
        bar.set_message(p.metrics.recent_success.map_or(String::new(), |v| format!("success {:.0}%", 100.0 * v)));
        ControlFlow::Continue(())
    };
    let summary = train(config, dir, &RunOptions { resume }, &mut on_progress).with_context(|| {
        format!(
            "training in {} (a run there with other settings cannot be resumed: pass --fresh to retrain)",
            dir.display()
        )
    })?;
    bar.finish_and_clear();
    crate::cmd::train::write_curve(&dir.join("curve.png"), config, &summary.metrics)?;

    let env_config = config.env_config();
    let probe = env_config.build(s.eval_seed)?;
    let calibration = load_observations(&files.calibration, Some(probe.obs_dim()))?.rows;
    let model_bytes = std::fs::read(&files.actor).with_context(|| format!("reading {}", files.actor.display()))?;

    let eval_bar = |what: &str, n: u64| {
        let bar = episode_bar(n);
        bar_style(&bar, "episodes");
        bar.set_prefix(format!("{scenario} seed {} {what}", config.seed));
        bar
    };
    let bar = eval_bar("float", s.episodes);
    let mut float = FloatModel::load(&files.actor, scenario, &probe, None)?;
    let float_stats = evaluate(&env_config, &mut float, s.episodes, 16, s.eval_seed, &bar)?;
    bar.finish_and_clear();

    let mut chips = Vec::new();
    let mut quant_error = [0.0; 2];
    for (i, (encoding, name)) in ENCODINGS.into_iter().enumerate() {
        let path = dir.join(format!("program-T{}-{name}.json", s.timesteps));
        let (program, err) = compile_for(&model_bytes, &files.actor, &calibration, s.timesteps, encoding, board)?;
        write_atomic(&path, format!("{}\n", program.to_json()).as_bytes())?;
        quant_error[i] = err;
        let bar = eval_bar(&format!("chip {name} input"), s.episodes);
        let mut chip = ChipProgram::new(&program, &path, &probe, o.profile, None)?;
        let mut stats = evaluate(&env_config, &mut chip, s.episodes, 16, s.eval_seed, &bar)?;
        bar.finish_and_clear();
        stats.chip = Some(chip.chip_stats());
        chips.push(stats);
    }
    let chip_rate = chips.pop().expect("two encodings");
    let chip_bias = chips.pop().expect("two encodings");
    let success = success_outcome(&env_config).name();
    eprintln!(
        "  seed {}: {success} float {:.1}%, chip (bias input) {:.1}%, chip (rate input) {:.1}%",
        config.seed,
        100.0 * float_stats.outcomes[success],
        100.0 * chip_bias.outcomes[success],
        100.0 * chip_rate.outcomes[success]
    );
    Ok(SeedResult {
        seed: config.seed,
        run_dir: dir.to_path_buf(),
        env_steps: summary.env_steps,
        train_wall_s: summary.wall_time_s,
        iterations_trained_now: trained_now,
        final_train_success: summary.metrics.last().and_then(|m| m.recent_success),
        float: float_stats,
        chip_bias,
        chip_rate,
        quant_error,
        metrics: summary.metrics,
    })
}

/// Compiles the actor for the chip; returns the program and the quantiser's relative output
/// error.
fn compile_for(
    bytes: &[u8],
    path: &Path,
    calibration: &[Vec<f32>],
    timesteps: u32,
    input_encoding: InputEncoding,
    board: &Board,
) -> Result<(s2act_ir::program::Program, f64)> {
    let options = CompileOptions {
        quant: QuantOptions {
            timesteps,
            input_encoding,
            calibration: Some(calibration.to_vec()),
            ..QuantOptions::default()
        },
        board: board.clone(),
        model_name: path.display().to_string(),
        ..CompileOptions::default()
    };
    let compiled = compile(bytes, &options, |_, _| {}).with_context(|| format!("compiling {}", path.display()))?;
    Ok((compiled.program, compiled.quant.relative_output_error))
}

fn run_sweep(
    o: &Options,
    s: &Settings,
    scenario: Scenario,
    first: &SeedResult,
    board: &Board,
    success: &str,
) -> Result<Vec<SweepPoint>> {
    let env_config = scenario.config();
    let probe = env_config.build(s.eval_seed)?;
    let files = s2act_trainer::run::RunFiles::new(&first.run_dir);
    let calibration = load_observations(&files.calibration, Some(probe.obs_dim()))?.rows;
    let bytes = std::fs::read(&files.actor).with_context(|| format!("reading {}", files.actor.display()))?;
    let bar = ProgressBar::new(s.sweep.len() as u64 * 2 * s.sweep_episodes);
    bar_style(&bar, "episodes");
    bar.set_prefix(format!("{scenario} T sweep"));
    let mut points = Vec::new();
    for &t in &s.sweep {
        for (encoding, name) in ENCODINGS {
            bar.set_message(format!("T = {t}, {name} input"));
            let (program, _) = compile_for(&bytes, &files.actor, &calibration, t, encoding, board)?;
            let label = first.run_dir.join(format!("program-T{t}-{name}.json"));
            let mut chip = ChipProgram::new(&program, &label, &probe, o.profile, None)?;
            let stats = evaluate(&env_config, &mut chip, s.sweep_episodes, 16, s.eval_seed, &bar)?;
            let c = chip.chip_stats();
            points.push(SweepPoint {
                timesteps: t,
                encoding: name,
                success_pct: 100.0 * stats.outcomes[success],
                chip_ms: 1e3 * c.chip_time_s,
                sim_wall_ms: 1e3 * c.wall_time_s,
                energy_j: c.energy_j.total,
            });
        }
    }
    bar.finish_and_clear();
    Ok(points)
}

fn summary_rows(seeds: &[SeedResult], names: &[&'static str], profile: &str) -> Vec<Row> {
    let pct = |f: &dyn Fn(&SeedResult) -> &EvalStats| -> Vec<(&'static str, MeanStd)> {
        names.iter().map(|&n| (n, MeanStd::of(seeds.iter().map(|r| 100.0 * f(r).outcomes[n])))).collect()
    };
    let chip_row = |method: &str, f: &dyn Fn(&SeedResult) -> &EvalStats| {
        let c = |g: &dyn Fn(&ChipStats) -> f64| {
            MeanStd::of(seeds.iter().map(|r| g(f(r).chip.as_ref().expect("chip evaluations carry chip stats"))))
        };
        Row {
            method: method.to_string(),
            hardware: format!("simulated Loihi 1, {profile} energy"),
            epi_j: Some(c(&|c| c.energy_j.total)),
            mint_ms: c(&|c| 1e3 * c.chip_time_s),
            sim_wall_ms: Some(c(&|c| 1e3 * c.wall_time_s)),
            mtrt_h: None,
            outcomes: pct(f),
        }
    };
    vec![
        Row {
            method: "S2Act float".into(),
            hardware: "CPU (reference interpreter)".into(),
            epi_j: None,
            mint_ms: MeanStd::of(seeds.iter().map(|r| r.float.mean_inference_ms)),
            sim_wall_ms: None,
            mtrt_h: Some(MeanStd::of(seeds.iter().map(|r| r.train_wall_s / 3600.0))),
            outcomes: pct(&|r| &r.float),
        },
        chip_row("S2Act chip (simulated Loihi)", &|r| &r.chip_bias),
        chip_row("S2Act chip, on-chip rate input", &|r| &r.chip_rate),
    ]
}

/// METHOD.md §7 (the paper's Table I), S2Act rows.
fn paper_rows(scenario: Scenario) -> Vec<PaperRow> {
    let ctf = |v: [f64; 4]| vec![("flag_capture", v[0]), ("defeated", v[1]), ("lost_flag", v[2]), ("time_up", v[3])];
    let row = |method, hardware, epi_j, mint_ms, mtrt_h, outcomes| PaperRow {
        method,
        hardware,
        epi_j,
        mint_ms,
        mtrt_h,
        outcomes,
    };
    match scenario {
        Scenario::Ctf1v1 => vec![
            row("Simulated S2Act (paper)", "GPU", 0.079, 6.7, Some(2.4), ctf([78.1, 20.8, 0.4, 0.7])),
            row("S2Act (paper)", "Loihi", 0.033, 27.0, None, ctf([72.6, 26.4, 0.4, 0.6])),
        ],
        Scenario::Ctf2v2 => vec![
            row("Simulated S2Act (paper)", "GPU", 0.093, 7.2, Some(5.0), ctf([34.0, 65.0, 0.0, 1.0])),
            row("S2Act (paper)", "Loihi", 0.037, 29.0, None, ctf([29.4, 61.6, 0.0, 9.0])),
        ],
        Scenario::Parking => vec![
            row("Simulated S2Act (paper)", "GPU", 0.012, 1.4, Some(4.9), vec![("success", 43.0), ("crash", 11.0)]),
            row("S2Act (paper)", "Loihi", 0.033, 26.0, None, vec![("success", 39.1), ("crash", 14.4)]),
        ],
    }
}

fn outcome_group(r: &ScenarioReport) -> BarGroup {
    let mut bars: Vec<StackedBar> = r
        .rows
        .iter()
        .zip(["float", "chip bias-in", "chip rate-in"])
        .map(|(row, label)| StackedBar {
            label: label.to_string(),
            parts: r
                .outcome_names
                .iter()
                .map(|n| row.outcomes.iter().find(|(m, _)| m == n).map(|(_, v)| v.mean))
                .collect(),
        })
        .collect();
    for (p, label) in r.paper.iter().zip(["paper GPU", "paper Loihi"]) {
        let parts = r.outcome_names.iter().map(|n| p.outcomes.iter().find(|(m, _)| m == n).map(|(_, v)| *v)).collect();
        bars.push(StackedBar { label: label.to_string(), parts });
    }
    BarGroup {
        title: r.scenario.to_string(),
        categories: r.outcome_names.iter().map(|n| n.replace('_', " ")).collect(),
        bars,
    }
}

/// Training curves (mean ± one std over seeds, as the paper's Figure 5) and the sweep plots.
fn scenario_plots(out: &Path, r: &ScenarioReport) -> Result<Vec<String>> {
    let mut written = Vec::new();
    let n_iter = r.seeds.iter().map(|s| s.metrics.len()).min().unwrap_or(0);
    let band = |f: &dyn Fn(&IterationMetrics) -> Option<f64>| -> Series {
        let mut points = Vec::new();
        let mut band = Vec::new();
        for i in 0..n_iter {
            let vals: Vec<f64> = r.seeds.iter().filter_map(|s| f(&s.metrics[i])).collect();
            if vals.len() == r.seeds.len() {
                let x = r.seeds[0].metrics[i].env_steps as f64;
                let m = MeanStd::of(vals);
                points.push((x, m.mean));
                band.push((x, m.mean - m.std, m.mean + m.std));
            }
        }
        let name = format!("mean over {} seed(s), ± 1 std", r.seeds.len());
        Series { name, points, band: Some(band) }
    };
    let curves: [(&str, &str, Series); 2] = [
        ("return", "mean episodic return", band(&|m| m.mean_return)),
        ("success", "success % (last 100 training episodes)", band(&|m| m.recent_success.map(|v| 100.0 * v))),
    ];
    for (key, y_label, series) in curves {
        let file = format!("training-{key}-{}.png", r.scenario);
        let title = format!("{}: training, {y_label}", r.scenario);
        let chart = LineChart { title: &title, x_label: "environment steps", y_label, log_x: false };
        line_chart(&out.join(&file), &chart, &[series])?;
        written.push(file);
    }
    if !r.sweep.is_empty() {
        let float_success = r.seeds[0].float.outcomes[r.success] * 100.0;
        let series_of = |f: &dyn Fn(&SweepPoint) -> f64, what: &str| -> Vec<Series> {
            ENCODINGS
                .iter()
                .map(|(_, enc)| Series {
                    name: format!("{what}, {enc} input"),
                    points: r
                        .sweep
                        .iter()
                        .filter(|p| p.encoding == *enc)
                        .map(|p| (f64::from(p.timesteps), f(p)))
                        .collect(),
                    band: None,
                })
                .collect()
        };
        let mut success = series_of(&|p| p.success_pct, "chip");
        let ts: Vec<f64> = r.sweep.iter().map(|p| f64::from(p.timesteps)).collect();
        let (t0, t1) = ts.iter().fold((f64::INFINITY, 0.0f64), |(a, b), &t| (a.min(t), b.max(t)));
        success.push(Series {
            name: "float policy".into(),
            points: vec![(t0, float_success), (t1, float_success)],
            band: None,
        });
        let file = format!("sweep-success-{}.png", r.scenario);
        let title = format!("{}: {} vs T (seed {} actor)", r.scenario, r.success.replace('_', " "), r.seeds[0].seed);
        let chart =
            LineChart { title: &title, x_label: "time steps per inference T", y_label: "success %", log_x: true };
        line_chart(&out.join(&file), &chart, &success)?;
        written.push(file);
        let mut latency = series_of(&|p| p.chip_ms, "chip time (estimated)");
        latency.extend(series_of(&|p| p.sim_wall_ms, "simulator wall time"));
        let file = format!("sweep-latency-{}.png", r.scenario);
        let title = format!("{}: time per inference vs T", r.scenario);
        let chart = LineChart {
            title: &title,
            x_label: "time steps per inference T",
            y_label: "ms per inference",
            log_x: true,
        };
        line_chart(&out.join(&file), &chart, &latency)?;
        written.push(file);
    }
    Ok(written)
}

fn targets(reports: &[ScenarioReport], t: u32) -> Vec<Target> {
    let mut v = Vec::new();
    for r in reports {
        let gap = r.chip_minus_float_pp;
        v.push(Target {
            target: format!("{}: chip within 2 points of float ({}, T = {t})", r.scenario, r.success),
            measured: format!(
                "{gap:+.1} points with bias input, {:+.1} with on-chip rate input",
                r.chip_rate_minus_float_pp
            ),
            met: gap >= -2.0,
        });
        let wall = r.rows[1].sim_wall_ms.map_or(f64::NAN, |m| m.mean);
        let wall_rate = r.rows[2].sim_wall_ms.map_or(f64::NAN, |m| m.mean);
        v.push(Target {
            target: format!("{}: simulator wall time under 0.1 ms per inference (T = {t})", r.scenario),
            measured: format!("{wall:.4} ms with bias input, {wall_rate:.4} ms with on-chip rate input"),
            met: wall < 0.1,
        });
    }
    v
}

fn fmt_ms(m: &MeanStd, digits: usize) -> String {
    if m.std > 0.0 { format!("{:.digits$} ± {:.digits$}", m.mean, m.std) } else { format!("{:.digits$}", m.mean) }
}

fn fmt_energy(m: &MeanStd) -> String {
    if m.std > 0.0 { format!("{:.2e} ± {:.1e}", m.mean, m.std) } else { format!("{:.2e}", m.mean) }
}

/// The table of one scenario, as Markdown.
fn scenario_table(r: &ScenarioReport) -> String {
    let mut s = String::new();
    let heads: Vec<String> = r.outcome_names.iter().map(|n| format!("{} %", n.replace('_', " "))).collect();
    s.push_str(&format!(
        "| Method | Hardware | EpI [J/inf] | MInT [ms] | simulator wall [ms/inf] | MTrT [h] | {} |\n",
        heads.join(" | ")
    ));
    s.push_str(&format!("|---|---|---|---|---|---|{}\n", "---|".repeat(heads.len())));
    for row in &r.rows {
        let outs: Vec<String> = row.outcomes.iter().map(|(_, m)| fmt_ms(m, 1)).collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | {} | {} | {} |\n",
            row.method,
            row.hardware,
            row.epi_j.as_ref().map_or("–".into(), fmt_energy),
            fmt_ms(&row.mint_ms, 4),
            row.sim_wall_ms.as_ref().map_or("–".into(), |m| fmt_ms(m, 4)),
            row.mtrt_h.as_ref().map_or("–".into(), |m| fmt_ms(m, 3)),
            outs.join(" | ")
        ));
    }
    for p in &r.paper {
        let outs: Vec<String> = r
            .outcome_names
            .iter()
            .map(|n| p.outcomes.iter().find(|(m, _)| m == n).map_or("–".into(), |(_, v)| format!("{v:.1}")))
            .collect();
        s.push_str(&format!(
            "| {} | {} | {} | {} | – | {} | {} |\n",
            p.method,
            p.hardware,
            p.epi_j,
            p.mint_ms,
            p.mtrt_h.map_or("–".into(), |h| h.to_string()),
            outs.join(" | ")
        ));
    }
    s
}

/// Says how many runs this invocation found already trained, since its wall time then
/// covers evaluation only (each run's own training time is the MTrT column).
fn reused_note(rep: &Report) -> String {
    let seeds = rep.scenarios.iter().flat_map(|r| &r.seeds);
    let (total, reused) = seeds.fold((0, 0), |(t, r), s| (t + 1, r + usize::from(s.iterations_trained_now == 0)));
    match reused {
        0 => String::new(),
        r if r == total => format!(" (all {total} runs were already trained in `runs/` and reused)"),
        r => format!(" ({r} of {total} runs were already trained in `runs/` and reused)"),
    }
}

fn markdown(rep: &Report) -> String {
    let st = &rep.settings;
    let mut s = String::new();
    s.push_str("# s2act reproduce: the S2Act paper's Table I on this machine\n\n");
    s.push_str(&format!(
        "s2act {}, {} CPU(s), {:.0} s for this invocation{}. Training: the reported configurations (`trainer/configs/`){}, seeds {:?}. \
         Evaluation: {} episodes per policy, environment seed {} (every policy meets the same episodes), greedy actions. \
         Chip: board {}, T = {} time steps per inference, energy profile {}, programs compiled with each run's \
         `calibration.json`.{}\n\n",
        rep.version,
        rep.cpus,
        rep.wall_time_s,
        reused_note(rep),
        st.steps.map_or(String::new(), |n| format!(" with {n} training steps per run")),
        st.seeds,
        st.episodes,
        st.eval_seed,
        st.board,
        st.timesteps,
        st.profile,
        if st.quick { " **This is the quick run** (`--quick`): short training, one seed, ctf-1v1." } else { "" }
    ));
    s.push_str(
        "Columns: **EpI** energy per inference on the simulated chip (dynamic + static over the inference's \
         modelled duration; not measured for the float row, where the paper used pyJoules on a GPU); **MInT** \
         mean inference time: the chip's estimated time per inference (LOIHI.md §9) for chip rows, the reference \
         interpreter's wall time per observation (batches of 16) for the float row; **simulator wall** the \
         bit-accurate simulator's wall time per inference here; **MTrT** training wall time. ± is one standard \
         deviation over seeds. Paper rows are METHOD.md §7 (Table I) for comparison; their EpI is a USB power \
         meter on the whole Kapoho Bay and their MInT includes host I/O, so they are not like for like.\n\n\
         Chip rows: **S2Act chip (simulated Loihi)** uses bias input (LOIHI.md §7.1: the host computes the first \
         layer's input currents and writes them as biases, so those products are not on the chip or in EpI); \
         **on-chip rate input** drives the first layer from rate-encoded input compartments, every product on the \
         chip (the compiler's default).\n\n",
    );
    for r in &rep.scenarios {
        s.push_str(&format!("## {}\n\n", r.scenario));
        s.push_str(&scenario_table(r));
        s.push_str(&format!(
            "\nChip minus float ({}): {:+.1} points (bias input), {:+.1} points (on-chip rate input). \
             {} training steps per run.\n\n",
            r.success, r.chip_minus_float_pp, r.chip_rate_minus_float_pp, r.train_steps
        ));
        s.push_str("| seed | train [s] | train success (last 100) | float | chip, bias input | chip, rate input | quantised output error (bias / rate) |\n|---|---|---|---|---|---|---|\n");
        for x in &r.seeds {
            s.push_str(&format!(
                "| {} | {:.0} | {} | {:.1} % | {:.1} % | {:.1} % | {:.2e} / {:.2e} |\n",
                x.seed,
                x.train_wall_s,
                x.final_train_success.map_or("–".into(), |v| format!("{:.0} %", 100.0 * v)),
                100.0 * x.float.outcomes[r.success],
                100.0 * x.chip_bias.outcomes[r.success],
                100.0 * x.chip_rate.outcomes[r.success],
                x.quant_error[0],
                x.quant_error[1]
            ));
        }
        if !r.sweep.is_empty() {
            s.push_str(&format!(
                "\nT sweep (seed {} actor, {} episodes per point):\n\n| T | input | {} % | chip time [ms/inf] | simulator wall [ms/inf] | EpI [J/inf] |\n|---|---|---|---|---|---|\n",
                r.seeds[0].seed, st.sweep_episodes, r.success
            ));
            for p in &r.sweep {
                s.push_str(&format!(
                    "| {} | {} | {:.1} | {:.4} | {:.4} | {:.2e} |\n",
                    p.timesteps, p.encoding, p.success_pct, p.chip_ms, p.sim_wall_ms, p.energy_j
                ));
            }
        }
        s.push('\n');
        for p in &r.plots {
            s.push_str(&format!("![{p}]({p})\n"));
        }
        s.push('\n');
    }
    s.push_str("## Targets\n\n| target | measured | met |\n|---|---|---|\n");
    for t in &rep.targets {
        s.push_str(&format!("| {} | {} | {} |\n", t.target, t.measured, if t.met { "yes" } else { "**no**" }));
    }
    s.push('\n');
    for p in &rep.plots {
        s.push_str(&format!("![{p}]({p})\n"));
    }
    s
}

/// The tables for the terminal: the Markdown tables without the prose.
fn tables(rep: &Report) -> String {
    let mut s = String::new();
    for r in &rep.scenarios {
        s.push_str(&format!("\n{} ({} training steps, {} seed(s))\n", r.scenario, r.train_steps, r.seeds.len()));
        s.push_str(&scenario_table(r));
    }
    s.push('\n');
    for t in &rep.targets {
        s.push_str(&format!("[{}] {}: {}\n", if t.met { "met" } else { "NOT MET" }, t.target, t.measured));
    }
    s
}
