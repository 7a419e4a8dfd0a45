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
//! plots, under `runs/` every run directory and compiled program, and under `tasks/` each
//! task's file, log and result.
//!
//! This is `s2act sweep` with a built-in spec made from the options (`crate::cmd::sweep`):
//! the work is split into tasks (train a run; evaluate its float policy; compile, calibrate
//! and evaluate one T and encoding), run as a pool of `--jobs` child processes, and the report
//! is aggregated from their results. Work is reused: a task whose result exists is skipped
//! and a run directory that holds a checkpoint is resumed, so an interrupted `reproduce`
//! continues where it stopped and a second one only rewrites the report. `--fresh` retrains.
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

pub mod paper;
pub mod render;
pub mod report;

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Result;
use clap::Args;
use s2act_compiler::quantize::InputEncoding;
use s2act_envs::Scenario;
use s2act_trainer::config::{ConfigPatch, Method};
use serde::Serialize;

use crate::Status;
use crate::args::{board_name, parse_method, parse_profile, parse_scenario};
use crate::cmd::sweep::spec::{Fields, Origin, Plan};
use crate::cmd::sweep::{self, Backend};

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
    /// Methods, comma-separated: s2act and the baselines ann, popsan, rsnn, hybrid-snn
    /// (default: all of them; s2act only with --quick).
    #[arg(long, value_delimiter = ',', value_parser = parse_method)]
    pub methods: Vec<Method>,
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
    /// Tasks (training runs, evaluations) run at once, each a child process (default: this
    /// machine's logical CPUs).
    #[arg(long, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub jobs: Option<u64>,
    /// Retrain every run from scratch (deletes its run directory under `--out/runs` and the
    /// task results under `--out/tasks` first).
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
    /// Methods, in table order.
    pub methods: Vec<&'static str>,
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
    /// The encodings of the chip rows, in table order.
    pub encodings: Vec<&'static str>,
    /// Training overrides besides `steps` (a sweep spec's `[train]`; none for `reproduce`).
    #[serde(skip_serializing_if = "is_empty_patch")]
    pub train: ConfigPatch,
    /// The sweep spec (none for `reproduce`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub spec: Option<PathBuf>,
}

fn is_empty_patch(p: &ConfigPatch) -> bool {
    *p == ConfigPatch::default()
}

/// The built-in sweep spec of `reproduce`: its options after `--quick` and the defaults.
fn plan(o: &Options) -> Result<Plan> {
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
    let methods = if !o.methods.is_empty() {
        o.methods.clone()
    } else if o.quick {
        vec![Method::S2act]
    } else {
        Method::ALL.to_vec()
    };
    let fields = Fields {
        scenarios,
        methods,
        seeds,
        encodings: InputEncoding::ALL.to_vec(),
        timesteps: o.timesteps,
        sweep: o.sweep.clone(),
        episodes: o.episodes,
        sweep_episodes: o.sweep_episodes.unwrap_or(if o.quick { 500 } else { o.episodes }),
        eval_seed: o.eval_seed,
        profile: o.profile,
        board: o.board.clone(),
        train: ConfigPatch { total_timesteps: o.steps.or(o.quick.then_some(500_000)), ..ConfigPatch::default() },
        quick: o.quick,
        spec: None,
    };
    fields.check(Origin::Options)
}

/// Runs `s2act reproduce`: the built-in spec, on the local backend.
pub fn run(o: &Options) -> Result<Status> {
    let start = Instant::now();
    let plan = plan(o)?;
    let jobs = o.jobs.map_or_else(sweep::cpus, |j| j as usize);
    let report = sweep::execute(&plan, &o.out, &Backend::Local { jobs }, o.fresh, start)?;
    sweep::print_report(&report, &o.out, o.json)
}
