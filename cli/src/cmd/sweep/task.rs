//! The tasks a sweep expands into, and the hidden `s2act sweep-task` command that runs one.
//!
//! A task is one independent unit of work, written as `OUT/tasks/ID/task.json`: train one run
//! (`train-…`), evaluate its float policy (`float-…`), or compile, calibrate and evaluate it on
//! the chip at one T with one input encoding (`chip-…`). Evaluation tasks name the training
//! task they need in `after`; both backends start a task only when those are done. A task's
//! paths are relative to the sweep directory `OUT` (found from the task file's place, so a
//! moved sweep directory keeps its results), and every draw is seeded, so the same task gives
//! the same result on any machine and under any backend.
//!
//! A finished task writes `OUT/tasks/ID/result.json` atomically: `{"task": …, "result": …}`.
//! A result counts only when it parses and its `task` equals the task as planned now, so a
//! changed spec reruns what it changed, a half-written file never counts, and a task run
//! twice (a retry after a worker died) finds the first result and stops.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::ProgressBar;
use s2act_compiler::nir::{Discretization, NirImportOptions, import_nir};
use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{LowerOptions, Source};
use s2act_envs::Scenario;
use s2act_envs::eval::Policy;
use s2act_ir::Graph;
use s2act_ir::program::Board;
use s2act_trainer::config::{Method, TrainConfig};
use s2act_trainer::popsan::PopSanModel;
use s2act_trainer::run::{IterationMetrics, Progress, RunFiles, RunOptions, train};
use serde::{Deserialize, Serialize};
use serde_json::{Value, json};

use crate::Status;
use crate::calibrate::{Calibrated, calibrate};
use crate::cmd::eval::{EvalReport, episode_bar, evaluate_with_bar};
use crate::fidelity::measure_popsan;
use crate::interrupt;
use crate::io::{load_observations, to_json_pretty, write_atomic};
use crate::policy::{ChipProgram, FloatModel, load_model};

/// Environments evaluated side by side (as `s2act eval`'s default).
const PARALLEL: u64 = 16;

/// One task of a sweep.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Task {
    /// The task's name and directory under `OUT/tasks/`.
    pub id: String,
    /// Tasks whose results this one reads.
    pub after: Vec<String>,
    /// What it does.
    pub work: Work,
}

/// What a task does. Paths are relative to the sweep directory.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "kebab-case")]
pub enum Work {
    /// Train (or resume, or reload) one run in `runs/RUN`.
    Train {
        /// The run directory's name under `runs/`.
        run: String,
        /// The whole training configuration (boxed: the largest variant by far).
        config: Box<TrainConfig>,
    },
    /// Evaluate the run's float policy (for a baseline, its own float model: PopSAN's spiking
    /// float model, RSNN's and Hybrid SNN's software simulations).
    Float {
        /// The method whose actor the run holds (absent: S2Act).
        #[serde(default, skip_serializing_if = "is_s2act")]
        method: Method,
        /// The run directory's name under `runs/`.
        run: String,
        /// The scenario.
        scenario: Scenario,
        /// Evaluation episodes.
        episodes: u64,
        /// Seed of the evaluation environments.
        eval_seed: u64,
    },
    /// Compile the run's actor for `timesteps` with `encoding`, calibrate it in closed loop on
    /// the simulator, write the program to `runs/RUN/program-T…-….json` and evaluate it.
    Chip {
        /// The run directory's name under `runs/`.
        run: String,
        /// The scenario.
        scenario: Scenario,
        /// The training seed (for the plot's title).
        seed: u64,
        /// Time steps per inference.
        timesteps: u32,
        /// Input encoding.
        encoding: String,
        /// Evaluation episodes.
        episodes: u64,
        /// Seed of the evaluation environments.
        eval_seed: u64,
        /// Energy profile.
        profile: String,
        /// Board preset.
        board: String,
        /// Whether to draw the chip-on-float scatter (`fidelity.png` in the task directory).
        plot: bool,
    },
    /// Compile a spiking actor written as NIR (PopSAN) through the NIR import, measure the
    /// chip against its spiking float model on the run's calibration observations, write the
    /// program to `runs/RUN/program.json` and evaluate it.
    SpikingChip {
        /// The run directory's name under `runs/`.
        run: String,
        /// The scenario.
        scenario: Scenario,
        /// Evaluation episodes.
        episodes: u64,
        /// Seed of the evaluation environments.
        eval_seed: u64,
        /// Energy profile.
        profile: String,
        /// Board preset.
        board: String,
    },
}

fn is_s2act(m: &Method) -> bool {
    *m == Method::S2act
}

/// What a spiking chip task measured.
#[derive(Serialize, Deserialize)]
pub struct SpikingChipOutcome {
    /// The closed-loop evaluation on the simulator.
    pub eval: EvalReport,
    /// Calibration observations compared with the float model.
    pub observations: usize,
    /// Fraction of them where the chip's action equals the float model's (categorical heads).
    pub agreement: Option<f64>,
    /// The chip's mean output gain on the float model's outputs (1 is exact).
    pub gain: f64,
    /// RMSE of the chip's outputs over the RMS of the float model's.
    pub relative_rmse: f64,
}

/// What a training task found: the run's summary and its curve.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct TrainOutcome {
    /// Environment steps trained.
    pub env_steps: u64,
    /// Training wall time, seconds (summed over resumed parts).
    pub train_wall_s: f64,
    /// Iterations this task trained (0 when the run directory already held the whole run).
    pub iterations_trained_now: u64,
    /// Success rate of the last 100 training episodes.
    pub final_train_success: Option<f64>,
    /// Every iteration's metrics (the training curve).
    pub metrics: Vec<IterationMetrics>,
}

impl Task {
    /// The task's directory.
    pub fn dir(&self, root: &Path) -> PathBuf {
        root.join("tasks").join(&self.id)
    }

    /// The task file.
    pub fn file(&self, root: &Path) -> PathBuf {
        self.dir(root).join("task.json")
    }

    /// The result file.
    pub fn result_file(&self, root: &Path) -> PathBuf {
        self.dir(root).join("result.json")
    }

    /// The task's result, if it has one that counts (parses, and was made by this very task).
    pub fn result(&self, root: &Path) -> Option<Value> {
        let text = std::fs::read_to_string(self.result_file(root)).ok()?;
        let mut value: Value = serde_json::from_str(&text).ok()?;
        let task: Task = serde_json::from_value(value.get("task")?.clone()).ok()?;
        (task == *self).then(|| value.get_mut("result").map(Value::take)).flatten()
    }
}

/// The run directory `runs/RUN` of the sweep at `root`.
pub fn run_dir(root: &Path, run: &str) -> PathBuf {
    root.join("runs").join(run)
}

/// Options of the hidden `s2act sweep-task`.
#[derive(Args)]
pub struct Options {
    /// The task file, `OUT/tasks/ID/task.json`, as `s2act sweep` wrote it.
    pub task: PathBuf,
}

/// Runs `s2act sweep-task`: one task, its result written atomically beside the task file.
pub fn run(o: &Options) -> Result<Status> {
    let text = std::fs::read_to_string(&o.task).with_context(|| format!("reading {}", o.task.display()))?;
    let task: Task = serde_json::from_str(&text)
        .with_context(|| format!("{}: not a sweep task file (written by `s2act sweep`)", o.task.display()))?;
    let root = sweep_root(&o.task, &task.id)?;
    if task.result(&root).is_some() {
        eprintln!("{}: already done ({})", task.id, task.result_file(&root).display());
        return Ok(0);
    }
    eprintln!("{}: {}", task.id, serde_json::to_string(&task.work)?);
    let result = match &task.work {
        Work::Train { run, config } => serde_json::to_value(train_run(&root, run, config)?)?,
        Work::Float { method, run, scenario, episodes, eval_seed } => {
            serde_json::to_value(evaluate_float(&root, *method, run, *scenario, *episodes, *eval_seed)?)?
        }
        Work::Chip { .. } => evaluate_chip(&root, &task)?,
        Work::SpikingChip { .. } => serde_json::to_value(evaluate_spiking_chip(&root, &task)?)?,
    };
    let file = task.result_file(&root);
    write_atomic(&file, to_json_pretty(&json!({ "task": task, "result": result }))?.as_bytes())?;
    eprintln!("{}: done ({})", task.id, file.display());
    Ok(0)
}

/// `OUT` from `OUT/tasks/ID/task.json`, checking that the file sits where its id says.
fn sweep_root(file: &Path, id: &str) -> Result<PathBuf> {
    let dir = file.parent().filter(|d| d.file_name().is_some_and(|n| n == std::ffi::OsStr::new(id)));
    let tasks = dir.and_then(Path::parent).filter(|t| t.file_name().is_some_and(|n| n == "tasks"));
    match tasks.and_then(Path::parent) {
        Some(root) => Ok(root.to_path_buf()),
        None => {
            bail!("{}: a task file must be OUT/tasks/{id}/task.json (where `s2act sweep` wrote it)", file.display())
        }
    }
}

/// Trains (or resumes, or reloads) a run and draws its curve.
fn train_run(root: &Path, run: &str, config: &TrainConfig) -> Result<TrainOutcome> {
    let dir = run_dir(root, run);
    let files = RunFiles::new(&dir);
    let resume = files.checkpoint.exists();
    let total = config.num_iterations() * config.batch_size() as u64;
    eprintln!(
        "  {} seed {}: {} {total} steps in {}",
        config.env,
        config.seed,
        if resume { "resuming or reloading" } else { "training" },
        dir.display()
    );
    let bar = ProgressBar::new(total);
    let mut trained_now = 0u64;
    let mut on_progress = |p: &Progress| {
        trained_now += 1;
        bar.set_position(p.metrics.env_steps);
        if interrupt::requested() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    };
    let span = interrupt::TrainingSpan::enter();
    let summary = train(config, &dir, &RunOptions { resume }, &mut on_progress).with_context(|| {
        format!(
            "training in {} (a run there with other settings cannot be resumed: pass --fresh to retrain)",
            dir.display()
        )
    })?;
    drop(span);
    bar.finish_and_clear();
    if summary.stopped_early && interrupt::requested() {
        bail!(
            "interrupted: {} holds a checkpoint at iteration {}; run the same command again to continue",
            dir.display(),
            summary.iterations
        );
    }
    crate::cmd::train::write_curve(&dir.join("curve.png"), config, &summary.metrics)?;
    Ok(TrainOutcome {
        env_steps: summary.env_steps,
        train_wall_s: summary.wall_time_s,
        iterations_trained_now: trained_now,
        final_train_success: summary.metrics.last().and_then(|m| m.recent_success),
        metrics: summary.metrics,
    })
}

fn evaluate_float(
    root: &Path,
    method: Method,
    run: &str,
    scenario: Scenario,
    episodes: u64,
    eval_seed: u64,
) -> Result<EvalReport> {
    let files = RunFiles::for_method(&run_dir(root, run), method);
    let env_config = scenario.config();
    let probe = env_config.build(eval_seed)?;
    let mut policy: Box<dyn Policy> = if method == Method::S2act {
        let actor = Actor::load(&files, probe.obs_dim())?;
        Box::new(FloatModel::from_graph(actor.graph, &files.actor, scenario, &probe, None)?)
    } else {
        load_model(&files.actor, scenario, &probe, None)?
    };
    let bar = episode_bar(episodes);
    let stats = evaluate_with_bar(&env_config, policy.as_mut(), episodes, PARALLEL, eval_seed, &bar)?;
    bar.finish_and_clear();
    Ok(EvalReport { stats, chip: None })
}

/// A spiking chip task's work: PopSAN's actor.nir through the NIR import (encoder and decoder
/// on the host, biases through relay neurons), checked against its spiking float model on the
/// run's calibration observations, then evaluated in closed loop.
fn evaluate_spiking_chip(root: &Path, task: &Task) -> Result<SpikingChipOutcome> {
    let Work::SpikingChip { run, scenario, episodes, eval_seed, profile, board } = &task.work else {
        unreachable!("called for spiking chip tasks only")
    };
    let profile = s2act_runtime::Profile::parse(profile).with_context(|| format!("unknown profile `{profile}`"))?;
    let board = Board::preset(board).with_context(|| format!("unknown board `{board}`"))?;
    let dir = run_dir(root, run);
    let files = RunFiles::for_method(&dir, Method::Popsan);
    let path = &files.actor;
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    let source = Source::of(path.display().to_string(), &bytes);
    let graph = s2act_hdf5::nir::read(bytes).with_context(|| format!("reading NIR file {}", path.display()))?.graph;
    let model = PopSanModel::from_nir(&graph).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    let options = NirImportOptions {
        dt: s2act_trainer::popsan::NIR_DT,
        discretization: Discretization::Exact,
        timesteps: None,
        warmup: None,
        board,
        packing: true,
        head: None,
        fine_weights: true,
        source,
    };
    let program = import_nir(&graph, &options).with_context(|| format!("compiling {}", path.display()))?.program;
    let program_path = dir.join("program.json");
    write_atomic(&program_path, format!("{}\n", program.to_json()).as_bytes())?;
    let env_config = scenario.config();
    let probe = env_config.build(*eval_seed)?;
    let calibration = load_observations(&files.calibration, Some(probe.obs_dim()))?.rows;
    let fidelity = measure_popsan(&program, &model.net, &calibration)?;
    let mut chip = ChipProgram::new(&program, &program_path, &probe, profile, None)?;
    let bar = episode_bar(*episodes);
    let stats = evaluate_with_bar(&env_config, &mut chip, *episodes, PARALLEL, *eval_seed, &bar)?;
    bar.finish_and_clear();
    Ok(SpikingChipOutcome {
        eval: EvalReport { stats, chip: Some(chip.chip_stats()) },
        observations: fidelity.observations,
        agreement: fidelity.argmax_agreement,
        gain: fidelity.mean_gain,
        relative_rmse: fidelity.relative_rmse,
    })
}

/// A chip task's work; its result is `{"eval", "quant_error", "calibration"}`.
fn evaluate_chip(root: &Path, task: &Task) -> Result<Value> {
    let Work::Chip { run, scenario, seed, timesteps, encoding, episodes, eval_seed, profile, board, plot } = &task.work
    else {
        unreachable!("called for chip tasks only")
    };
    let encoding: InputEncoding = encoding.parse().map_err(anyhow::Error::msg)?;
    let profile = s2act_runtime::Profile::parse(profile).with_context(|| format!("unknown profile `{profile}`"))?;
    let board = Board::preset(board).with_context(|| format!("unknown board `{board}`"))?;
    let dir = run_dir(root, run);
    let files = RunFiles::new(&dir);
    let env_config = scenario.config();
    let probe = env_config.build(*eval_seed)?;
    let actor = Actor::load(&files, probe.obs_dim())?;
    let c = actor.lower(*timesteps, encoding, &board)?;
    let program = c.lowered.program;
    let path = dir.join(format!("program-T{timesteps}-{}.json", encoding.name()));
    write_atomic(&path, format!("{}\n", program.to_json()).as_bytes())?;
    if *plot {
        let what = format!("{scenario} seed {seed}, {} input, chip on float", encoding.name());
        crate::cmd::fidelity::scatter_plot(&task.dir(root).join("fidelity.png"), &what, &c.held_out)?;
    }
    let mut chip = ChipProgram::new(&program, &path, &probe, profile, None)?;
    let bar = episode_bar(*episodes);
    let stats = evaluate_with_bar(&env_config, &mut chip, *episodes, PARALLEL, *eval_seed, &bar)?;
    bar.finish_and_clear();
    let eval = EvalReport { stats, chip: Some(chip.chip_stats()) };
    Ok(json!({
        "eval": eval,
        "quant_error": c.lowered.quant.relative_output_error,
        "calibration": c.report,
    }))
}

/// A run's actor, imported and optimized, with its calibration observations.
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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_task_file_must_sit_under_its_id() {
        let root = sweep_root(Path::new("out/tasks/train-a/task.json"), "train-a").unwrap();
        assert_eq!(root, Path::new("out"));
        let e = sweep_root(Path::new("out/tasks/train-b/task.json"), "train-a").unwrap_err();
        assert!(e.to_string().contains("must be OUT/tasks/train-a/task.json"), "{e}");
        assert!(sweep_root(Path::new("out/elsewhere/train-a/task.json"), "train-a").is_err());
    }

    #[test]
    fn a_result_counts_only_for_the_same_task() {
        let root = std::env::temp_dir().join(format!("s2act-task-result-{}", std::process::id()));
        let task = Task {
            id: "float-x".into(),
            after: vec![],
            work: Work::Float {
                method: Method::S2act,
                run: "x".into(),
                scenario: Scenario::Parking,
                episodes: 3,
                eval_seed: 100,
            },
        };
        assert_eq!(task.result(&root), None, "no file");
        let write = |t: &Task, text: &str| {
            std::fs::create_dir_all(t.dir(&root)).unwrap();
            std::fs::write(t.result_file(&root), text).unwrap();
        };
        write(&task, &json!({ "task": task, "result": { "n": 1 } }).to_string());
        assert_eq!(task.result(&root), Some(json!({ "n": 1 })));
        let other = Task {
            work: Work::Float {
                method: Method::S2act,
                run: "x".into(),
                scenario: Scenario::Parking,
                episodes: 4,
                eval_seed: 100,
            },
            ..task.clone()
        };
        assert_eq!(other.result(&root), None, "planned with other settings");
        write(&task, "{\"task\": ");
        assert_eq!(task.result(&root), None, "half written");
        std::fs::remove_dir_all(&root).unwrap();
    }
}
