//! `s2act reproduce`: the paper's Table I and Figure 5, end to end on this machine.
//!
//! For every scenario and seed: train with the reported configuration
//! (`trainer/configs/<scenario>.toml`), take the exported `actor.onnx` and its
//! `calibration.json`, compile it for the chip at the chosen T with each input encoding,
//! each calibrated in closed loop on the simulator (`crate::calibrate`; the held-out output
//! gain and relative RMSE go into the report, with a chip-on-float scatter), then evaluate the float policy (the compiler's reference interpreter) and the on-chip
//! policies (every decision one inference on the bit-accurate simulator) on the same
//! evaluation episodes. A sweep over T on the first seed's actor shows the trade-off between
//! success, latency and energy. Everything lands in `--out`: `report.md`, `report.json`, the
//! plots, and under `runs/` every run directory and compiled program.
//!
//! Runs are reused: a run directory that already holds a checkpoint is resumed (a finished
//! run is only reloaded), so an interrupted `reproduce` continues where it stopped and a
//! second one only re-evaluates. `--fresh` retrains.
//!
//! Three chip rows are reported because the input encoding is the one choice that moves the
//! success rate most (see README "Results"): host spike input (the compiler's default and
//! nengo-loihi's path: the host's error diffusion sends on/off spikes to the first layer's
//! axons, whose products stay on chip), bias input (LOIHI.md §7.1: the host computes the
//! first layer's input currents and writes them as biases, as the SNN toolbox and
//! NengoLoihi's off-chip first layers do) and on-chip rate-encoded input compartments (every
//! product on the chip, but their reset to zero makes each value's rate a staircase). The
//! headline row "S2Act chip (simulated Loihi)" and the target "chip within 2 points of
//! float" are the default (spike) one; the T sweep runs all three.

mod paper;
mod render;
mod report;

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{LowerOptions, Source};

use crate::calibrate::{Calibrated, calibrate};
use s2act_envs::Scenario;
use s2act_ir::Graph;
use s2act_ir::program::Board;
use s2act_trainer::config::{ConfigPatch, TrainConfig};
use s2act_trainer::run::{Progress, RunFiles, RunOptions, train};
use serde::Serialize;

use crate::Status;
use crate::args::{board_name, parse_profile, parse_scenario};
use crate::cmd::eval::{EvalReport, episode_bar, evaluate_with_bar};
use crate::interrupt;
use crate::io::{load_observations, to_json_pretty, write_atomic};
use crate::plot::{BarGroup, stacked_bars};
use crate::policy::{ChipProgram, FloatModel};
use render::{markdown, outcome_group, scenario_plots, tables};
use report::{ChipResult, Report, ScenarioReport, SeedResult, SweepPoint, summary_rows, targets};

/// Options of `s2act reproduce`.
#[derive(Args)]
pub struct Options {
    /// The short version (the README's first command): ctf-1v1 only, one seed, 500,000
    /// training steps, 500 episodes per sweep point; about three minutes on 2 cores.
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
    let targets = targets(&reports, settings.timesteps, settings.sweep_episodes);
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
    let outcome_names: Vec<&'static str> = env_config.possible_outcomes().into_iter().map(|x| x.name()).collect();
    let success = env_config.success_outcome().name();
    let mut seeds = Vec::new();
    let mut first_actor = None;
    let mut train_steps = 0;
    for &seed in &s.seeds {
        let patch = ConfigPatch { seed: Some(seed), total_timesteps: s.steps, ..ConfigPatch::default() };
        let config = TrainConfig::reported(scenario).merge(patch).resolve()?;
        train_steps = config.num_iterations() * config.batch_size() as u64;
        let dir = o.out.join("runs").join(format!("{scenario}-seed{seed}"));
        let (result, actor) = run_seed(o, s, &config, &dir, board)?;
        seeds.push(result);
        first_actor.get_or_insert(actor);
    }
    let rows = summary_rows(&seeds, &outcome_names, s.profile);
    let gap = |row: &report::Row| row.mean_pct(success) - rows.float.mean_pct(success);
    let (chip_minus_float_pp, chip_bias_minus_float_pp, chip_rate_minus_float_pp) =
        (gap(&rows.chip_spike), gap(&rows.chip_bias), gap(&rows.chip_rate));
    let sweep = match (&first_actor, seeds.first()) {
        (Some(actor), Some(first)) if !s.sweep.is_empty() => run_sweep(o, s, scenario, first, actor, board, success)?,
        _ => Vec::new(),
    };
    let mut report = ScenarioReport {
        scenario: scenario.name(),
        success,
        outcome_names,
        train_steps,
        seeds,
        rows,
        paper: paper::paper_rows(scenario),
        chip_minus_float_pp,
        chip_bias_minus_float_pp,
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

/// Trains (or resumes, or reloads) one seed and evaluates it in float and on the chip; the
/// imported actor comes back too, for the T sweep.
fn run_seed(o: &Options, s: &Settings, config: &TrainConfig, dir: &Path, board: &Board) -> Result<(SeedResult, Actor)> {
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
        if interrupt::requested() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    };
    let span = interrupt::TrainingSpan::enter();
    let summary = train(config, dir, &RunOptions { resume }, &mut on_progress).with_context(|| {
        format!(
            "training in {} (a run there with other settings cannot be resumed: pass --fresh to retrain)",
            dir.display()
        )
    })?;
    drop(span);
    bar.finish_and_clear();
    if summary.stopped_early && interrupt::requested() {
        bail!(
            "interrupted: {} holds a checkpoint at iteration {}; run the same `s2act reproduce` again to continue",
            dir.display(),
            summary.iterations
        );
    }
    crate::cmd::train::write_curve(&dir.join("curve.png"), config, &summary.metrics)?;

    let env_config = config.env_config();
    let probe = env_config.build(s.eval_seed)?;
    let actor = Actor::load(&files, probe.obs_dim())?;
    let eval_bar = |what: &str, n: u64| {
        let bar = episode_bar(n);
        bar_style(&bar, "episodes");
        bar.set_prefix(format!("{scenario} seed {} {what}", config.seed));
        bar
    };
    let bar = eval_bar("float", s.episodes);
    let mut float = FloatModel::from_graph(actor.graph.clone(), &files.actor, scenario, &probe, None)?;
    let float_stats = EvalReport {
        stats: evaluate_with_bar(&env_config, &mut float, s.episodes, 16, s.eval_seed, &bar)?,
        chip: None,
    };
    bar.finish_and_clear();
    let chip = |encoding: InputEncoding| -> Result<ChipResult> {
        let name = encoding.name();
        let path = dir.join(format!("program-T{}-{name}.json", s.timesteps));
        let c = actor.lower(s.timesteps, encoding, board)?;
        let program = c.lowered.program;
        write_atomic(&path, format!("{}\n", program.to_json()).as_bytes())?;
        let bar = eval_bar(&format!("chip {name} input"), s.episodes);
        let mut chip = ChipProgram::new(&program, &path, &probe, o.profile, None)?;
        let stats = evaluate_with_bar(&env_config, &mut chip, s.episodes, 16, s.eval_seed, &bar)?;
        bar.finish_and_clear();
        Ok(ChipResult {
            eval: EvalReport { stats, chip: Some(chip.chip_stats()) },
            quant_error: c.lowered.quant.relative_output_error,
            calibration: c.report,
            // The scatter of chip on float, on the observations the calibration held out.
            fidelity: c.held_out,
        })
    };
    let chip_spike = chip(InputEncoding::Spike)?;
    let chip_bias = chip(InputEncoding::Bias)?;
    let chip_rate = chip(InputEncoding::Rate)?;
    let success = env_config.success_outcome().name();
    eprintln!(
        "  seed {}: {success} float {:.1}%, chip (spike input) {:.1}%, (bias input) {:.1}%, (rate input) {:.1}%",
        config.seed,
        100.0 * float_stats.stats.outcomes[success],
        100.0 * chip_spike.eval.stats.outcomes[success],
        100.0 * chip_bias.eval.stats.outcomes[success],
        100.0 * chip_rate.eval.stats.outcomes[success]
    );
    let result = SeedResult {
        seed: config.seed,
        run_dir: dir.to_path_buf(),
        env_steps: summary.env_steps,
        train_wall_s: summary.wall_time_s,
        iterations_trained_now: trained_now,
        final_train_success: summary.metrics.last().and_then(|m| m.recent_success),
        float: float_stats,
        chip_spike,
        chip_bias,
        chip_rate,
        metrics: summary.metrics,
    };
    Ok((result, actor))
}

/// A run's actor, imported and optimized once, with its calibration observations: lowered
/// for every encoding and every T of the sweep without reading the model again.
struct Actor {
    graph: Graph,
    path: PathBuf,
    source: Source,
    calibration: Vec<Vec<f32>>,
}

impl Actor {
    fn load(files: &RunFiles, obs_dim: usize) -> Result<Actor> {
        let path = &files.actor;
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let graph = s2act_compiler::import(&bytes).with_context(|| format!("compiling {}", path.display()))?;
        let calibration = load_observations(&files.calibration, Some(obs_dim))?.rows;
        Ok(Actor { graph, path: path.clone(), source: Source::of(path.display().to_string(), &bytes), calibration })
    }

    /// The program for `timesteps` and `input_encoding`, closed-loop calibrated on the
    /// simulator, with its quantization report and the calibration's (the chip's error on
    /// held-out calibration observations).
    fn lower(&self, timesteps: u32, input_encoding: InputEncoding, board: &Board) -> Result<Calibrated> {
        let options = LowerOptions {
            quant: QuantOptions {
                timesteps,
                input_encoding,
                calibration: Some(self.calibration.clone()),
                ..QuantOptions::default()
            },
            board: board.clone(),
            source: self.source.clone(),
            ..LowerOptions::default()
        };
        calibrate(&self.graph, &options, &self.calibration)
            .with_context(|| format!("compiling {}", self.path.display()))
    }
}

fn run_sweep(
    o: &Options,
    s: &Settings,
    scenario: Scenario,
    first: &SeedResult,
    actor: &Actor,
    board: &Board,
    success: &str,
) -> Result<Vec<SweepPoint>> {
    let env_config = scenario.config();
    let probe = env_config.build(s.eval_seed)?;
    let bar = ProgressBar::new((s.sweep.len() * InputEncoding::ALL.len()) as u64 * s.sweep_episodes);
    bar_style(&bar, "episodes");
    bar.set_prefix(format!("{scenario} T sweep"));
    let mut points = Vec::new();
    for &t in &s.sweep {
        for encoding in InputEncoding::ALL {
            let name = encoding.name();
            bar.set_message(format!("T = {t}, {name} input"));
            let program = actor.lower(t, encoding, board)?.lowered.program;
            let label = first.run_dir.join(format!("program-T{t}-{name}.json"));
            let mut chip = ChipProgram::new(&program, &label, &probe, o.profile, None)?;
            let stats = evaluate_with_bar(&env_config, &mut chip, s.sweep_episodes, 16, s.eval_seed, &bar)?;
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
