//! From a plan to tasks and back: the expansion of the grid into independent tasks, and the
//! aggregation of their results into `reproduce`'s report. Both sides name tasks with the
//! same functions, so what is expanded is what is read back.
//!
//! Per scenario and seed: one training task, one float evaluation and one chip evaluation per
//! encoding at the table's T; on the first seed, one chip evaluation per sweep T and encoding
//! (with the sweep's episode count). A sweep point that is also a table cell is one task.

use std::collections::HashSet;
use std::path::Path;

use anyhow::{Context, Result};
use s2act_compiler::quantize::InputEncoding;
use s2act_envs::Scenario;
use serde_json::Value;

use super::spec::Plan;
use super::task::{Task, TrainOutcome, Work, run_dir};
use super::wire;
use crate::cmd::eval::EvalReport;
use crate::cmd::reproduce::paper::paper_rows;
use crate::cmd::reproduce::render::scenario_plots;
use crate::cmd::reproduce::report::{
    BaselineSeed, ChipResult, Row, ScenarioReport, SeedResult, SweepPoint, baseline_report, summary_rows,
};
use s2act_trainer::config::Method;

fn run_name(scenario: Scenario, seed: u64) -> String {
    format!("{scenario}-seed{seed}")
}

/// A baseline's run: `METHOD-SCENARIO-seedN` (S2Act's keep their names).
fn method_run(method: Method, scenario: Scenario, seed: u64) -> String {
    match method {
        Method::S2act => run_name(scenario, seed),
        m => format!("{}-{}", m.name(), run_name(scenario, seed)),
    }
}

fn method_train_id(method: Method, scenario: Scenario, seed: u64) -> String {
    format!("train-{}", method_run(method, scenario, seed))
}

fn method_float_id(method: Method, scenario: Scenario, seed: u64, episodes: u64) -> String {
    format!("float-{}-e{episodes}", method_run(method, scenario, seed))
}

fn spiking_chip_id(method: Method, scenario: Scenario, seed: u64, episodes: u64) -> String {
    format!("chip-{}-e{episodes}", method_run(method, scenario, seed))
}

fn train_id(scenario: Scenario, seed: u64) -> String {
    format!("train-{}", run_name(scenario, seed))
}

fn float_id(scenario: Scenario, seed: u64, episodes: u64) -> String {
    format!("float-{}-e{episodes}", run_name(scenario, seed))
}

fn chip_id(scenario: Scenario, seed: u64, t: u32, encoding: InputEncoding, episodes: u64) -> String {
    format!("chip-{}-T{t}-{}-e{episodes}", run_name(scenario, seed), encoding.name())
}

/// Every task of the plan: the training tasks first (the long ones, which the evaluations
/// wait for), then the evaluations, each task once.
pub fn tasks(plan: &Plan) -> Result<Vec<Task>> {
    let s = &plan.settings;
    let mut trains = Vec::new();
    let mut evals: Vec<Task> = Vec::new();
    let mut chip = |scenario, seed, t, encoding: InputEncoding, episodes, plot| {
        let id = chip_id(scenario, seed, t, encoding, episodes);
        if let Some(Task { work: Work::Chip { plot: p, .. }, .. }) = evals.iter_mut().find(|x| x.id == id) {
            *p |= plot;
            return;
        }
        let work = Work::Chip {
            run: run_name(scenario, seed),
            scenario,
            seed,
            timesteps: t,
            encoding: encoding.name().to_string(),
            episodes,
            eval_seed: s.eval_seed,
            profile: s.profile.to_string(),
            board: s.board.clone(),
            plot,
        };
        evals.push(Task { id, after: vec![train_id(scenario, seed)], work });
    };
    for &scenario in &plan.scenarios {
        for (k, &seed) in s.seeds.iter().enumerate() {
            for &encoding in &plan.encodings {
                chip(scenario, seed, s.timesteps, encoding, s.episodes, k == 0);
            }
            if k == 0 {
                for &t in &s.sweep {
                    for encoding in InputEncoding::ALL.into_iter().filter(|e| plan.encodings.contains(e)) {
                        chip(scenario, seed, t, encoding, s.sweep_episodes, false);
                    }
                }
            }
        }
    }
    for &scenario in &plan.scenarios {
        for &seed in &s.seeds {
            let config = plan.train_config(scenario, seed)?;
            trains.push(Task {
                id: train_id(scenario, seed),
                after: vec![],
                work: Work::Train { run: run_name(scenario, seed), config: Box::new(config) },
            });
            let work = Work::Float {
                method: Method::S2act,
                run: run_name(scenario, seed),
                scenario,
                episodes: s.episodes,
                eval_seed: s.eval_seed,
            };
            evals.push(Task { id: float_id(scenario, seed, s.episodes), after: vec![train_id(scenario, seed)], work });
        }
    }
    // The baselines: a training run each, its own float model's evaluation, and for PopSAN
    // (the one the chip can run) the chip's.
    for &method in plan.methods.iter().filter(|&&m| m != Method::S2act) {
        for &scenario in &plan.scenarios {
            for &seed in &s.seeds {
                let run = method_run(method, scenario, seed);
                let train = method_train_id(method, scenario, seed);
                let config = plan.method_config(method, scenario, seed)?;
                trains.push(Task {
                    id: train.clone(),
                    after: vec![],
                    work: Work::Train { run: run.clone(), config: Box::new(config) },
                });
                let work =
                    Work::Float { method, run: run.clone(), scenario, episodes: s.episodes, eval_seed: s.eval_seed };
                evals.push(Task {
                    id: method_float_id(method, scenario, seed, s.episodes),
                    after: vec![train.clone()],
                    work,
                });
                if method == Method::Popsan {
                    let work = Work::SpikingChip {
                        run,
                        scenario,
                        episodes: s.episodes,
                        eval_seed: s.eval_seed,
                        profile: s.profile.to_string(),
                        board: s.board.clone(),
                    };
                    evals.push(Task {
                        id: spiking_chip_id(method, scenario, seed, s.episodes),
                        after: vec![train],
                        work,
                    });
                }
            }
        }
    }
    trains.extend(evals);
    Ok(trains)
}

/// Reads the results of every task of the plan.
pub struct Results<'a> {
    root: &'a Path,
    tasks: &'a [Task],
    /// The tasks that ran in this invocation (the others were done before).
    ran_now: &'a HashSet<String>,
}

impl<'a> Results<'a> {
    /// The results of `tasks` under `root`.
    pub fn new(root: &'a Path, tasks: &'a [Task], ran_now: &'a HashSet<String>) -> Results<'a> {
        Results { root, tasks, ran_now }
    }

    fn task(&self, id: &str) -> &Task {
        self.tasks.iter().find(|t| t.id == id).expect("the plan's tasks include every id it names")
    }

    fn get(&self, id: &str) -> Result<Value> {
        let task = self.task(id);
        task.result(self.root).with_context(|| {
            format!(
                "task {id} has no result in {} (its log: {})",
                task.result_file(self.root).display(),
                task.dir(self.root).join("log.txt").display()
            )
        })
    }

    fn train(&self, scenario: Scenario, seed: u64) -> Result<TrainOutcome> {
        self.method_train(Method::S2act, scenario, seed)
    }

    fn method_train(&self, method: Method, scenario: Scenario, seed: u64) -> Result<TrainOutcome> {
        let id = method_train_id(method, scenario, seed);
        let mut outcome: TrainOutcome =
            serde_json::from_value(self.get(&id)?).with_context(|| format!("task {id}: reading its result"))?;
        if !self.ran_now.contains(&id) {
            // Trained by an earlier invocation: this one trained nothing.
            outcome.iterations_trained_now = 0;
        }
        Ok(outcome)
    }

    fn float(&self, scenario: Scenario, seed: u64, episodes: u64) -> Result<EvalReport> {
        self.method_float(Method::S2act, scenario, seed, episodes)
    }

    fn method_float(&self, method: Method, scenario: Scenario, seed: u64, episodes: u64) -> Result<EvalReport> {
        let id = method_float_id(method, scenario, seed, episodes);
        wire::eval_report(self.get(&id)?).with_context(|| format!("task {id}: reading its result"))
    }

    /// One baseline run of the plan, trained and evaluated.
    fn baseline(&self, plan: &Plan, method: Method, scenario: Scenario, seed: u64) -> Result<BaselineSeed> {
        let t = self.method_train(method, scenario, seed)?;
        let s = &plan.settings;
        let chip = if method == Method::Popsan {
            let id = spiking_chip_id(method, scenario, seed, s.episodes);
            let v = self.get(&id)?;
            Some(serde_json::from_value(v).with_context(|| format!("task {id}: reading its result"))?)
        } else {
            None
        };
        Ok(BaselineSeed {
            seed,
            run_dir: run_dir(self.root, &method_run(method, scenario, seed)),
            env_steps: t.env_steps,
            train_wall_s: t.train_wall_s,
            iterations_trained_now: t.iterations_trained_now,
            final_train_success: t.final_train_success,
            float: self.method_float(method, scenario, seed, s.episodes)?,
            chip,
            metrics: t.metrics,
        })
    }

    fn chip(
        &self,
        scenario: Scenario,
        seed: u64,
        t: u32,
        encoding: InputEncoding,
        episodes: u64,
    ) -> Result<ChipResult> {
        let id = chip_id(scenario, seed, t, encoding, episodes);
        let mut v = self.get(&id)?;
        let context = || format!("task {id}: reading its result");
        let eval = wire::eval_report(v["eval"].take()).with_context(context)?;
        let calibration = wire::calibration_report(v["calibration"].take()).with_context(context)?;
        let quant_error = v["quant_error"].as_f64().with_context(context)?;
        let task = self.task(&id);
        let plotted = matches!(task.work, Work::Chip { plot: true, .. });
        let fidelity_plot = plotted.then(|| task.dir(self.root).join("fidelity.png"));
        Ok(ChipResult { eval, quant_error, calibration, fidelity_plot })
    }
}

/// One scenario's part of the report, from its tasks' results; its plots go to `out`.
pub fn scenario_report(plan: &Plan, r: &Results<'_>, scenario: Scenario, out: &Path) -> Result<ScenarioReport> {
    let s = &plan.settings;
    let env_config = scenario.config();
    let outcome_names: Vec<&'static str> = env_config.possible_outcomes().into_iter().map(|x| x.name()).collect();
    let success = env_config.success_outcome().name();
    let mut seeds = Vec::new();
    let mut train_steps = 0;
    for &seed in &s.seeds {
        let config = plan.train_config(scenario, seed)?;
        train_steps = config.num_iterations() * config.batch_size() as u64;
        let t = r.train(scenario, seed)?;
        let chip = |e: InputEncoding| -> Result<Option<ChipResult>> {
            if !plan.encodings.contains(&e) {
                return Ok(None);
            }
            r.chip(scenario, seed, s.timesteps, e, s.episodes).map(Some)
        };
        seeds.push(SeedResult {
            seed,
            run_dir: run_dir(r.root, &run_name(scenario, seed)),
            env_steps: t.env_steps,
            train_wall_s: t.train_wall_s,
            iterations_trained_now: t.iterations_trained_now,
            final_train_success: t.final_train_success,
            float: r.float(scenario, seed, s.episodes)?,
            chip_spike: chip(InputEncoding::Spike)?,
            chip_bias: chip(InputEncoding::Bias)?,
            chip_rate: chip(InputEncoding::Rate)?,
            metrics: t.metrics,
        });
    }
    let rows = summary_rows(&seeds, &outcome_names, s.profile);
    let gap = |row: &Option<Row>| row.as_ref().map(|row| row.mean_pct(success) - rows.float.mean_pct(success));
    let mut sweep = Vec::new();
    if let Some(&first) = s.seeds.first() {
        for &t in &s.sweep {
            for encoding in InputEncoding::ALL.into_iter().filter(|e| plan.encodings.contains(e)) {
                let c = r.chip(scenario, first, t, encoding, s.sweep_episodes)?;
                let chip = c.eval.chip.as_ref().expect("chip evaluations carry chip stats");
                sweep.push(SweepPoint {
                    timesteps: t,
                    encoding: encoding.name(),
                    success_pct: 100.0 * c.eval.stats.outcomes[success],
                    chip_ms: 1e3 * chip.chip_time_s,
                    sim_wall_ms: 1e3 * chip.wall_time_s,
                    energy_j: chip.energy_j.total,
                });
            }
        }
    }
    let mut baselines = Vec::new();
    for &method in plan.methods.iter().filter(|&&m| m != Method::S2act) {
        let seeds = s.seeds.iter().map(|&seed| r.baseline(plan, method, scenario, seed)).collect::<Result<Vec<_>>>()?;
        baselines.push(baseline_report(method, seeds, &outcome_names, s.profile));
    }
    let mut report = ScenarioReport {
        scenario: scenario.name(),
        success,
        outcome_names,
        train_steps,
        seeds,
        chip_minus_float_pp: gap(&rows.chip_spike),
        chip_bias_minus_float_pp: gap(&rows.chip_bias),
        chip_rate_minus_float_pp: gap(&rows.chip_rate),
        rows,
        paper: paper_rows(scenario),
        baselines,
        sweep,
        plots: Vec::new(),
    };
    report.plots = scenario_plots(out, &report)?;
    Ok(report)
}
