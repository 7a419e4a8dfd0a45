//! `s2act eval`: runs a trained actor for many episodes and reports the outcome fractions (the
//! JSON keys of `s2act env stats`) and the mean inference time.
//!
//! Decisions come from a [`Policy`]: the float ONNX model evaluated by the compiler's reference
//! interpreter ([`FloatModel`]), greedily (argmax per head, or the Gaussian mean) or by
//! sampling; or a placement program run on the bit-accurate chip simulator ([`ChipProgram`]),
//! every decision one inference window, with its energy, chip time and simulator wall time.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use s2act_trainer::env::vec::env_seed;
use s2act_trainer::env::{Env, EnvConfig, Outcome, Scenario};
use s2act_trainer::head::Head;
use s2act_trainer::run::possible_outcomes;
use serde::Serialize;

use crate::Status;
use crate::args::{parse_period, parse_profile, parse_scenario};
use crate::io::to_json_pretty;

/// Options of `s2act eval`.
#[derive(Args)]
pub struct Options {
    /// The actor: an ONNX file written by `s2act train` (input `[batch, obs_dim]`, output the
    /// logits or the action means), evaluated in float.
    #[arg(long, required_unless_present = "program", conflicts_with = "program")]
    pub model: Option<PathBuf>,
    /// A placement program written by `s2act-compile`: every decision runs on the chip
    /// simulator (greedy actions).
    #[arg(long, value_name = "PROGRAM.json")]
    pub program: Option<PathBuf>,
    /// Energy profile of the chip report (with --program).
    #[arg(long, default_value = "sana-fe", value_parser = parse_profile)]
    pub profile: s2act_runtime::Profile,
    /// Throttle every chip step to this period in seconds (static energy is charged for the
    /// period); default: each step lasts its modelled chip time.
    #[arg(long, value_name = "SECONDS", value_parser = parse_period)]
    pub step_period: Option<f64>,
    /// The environment: ctf-1v1, ctf-2v2 or parking (must be the one the model was trained
    /// on, when the model records it).
    #[arg(long = "env", value_parser = parse_scenario)]
    pub env: Scenario,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Seed of the environments (environment `i` gets `env_seed(seed, i)`) and of sampled
    /// actions.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Sample actions from the policy's distribution instead of acting greedily.
    #[arg(long)]
    pub sample: bool,
    /// Episodes run side by side; their observations are evaluated as one batch. Each
    /// environment runs a fixed share of the episodes, so the result does not favour short
    /// episodes.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub parallel: u64,
    /// Print JSON: `episodes`, `outcomes`, `mean_return`, `mean_length`, `steps_per_s` (as
    /// `env stats`), plus `mean_inference_ms` (per observation) and `mean_batch_ms`.
    #[arg(long)]
    pub json: bool,
}

/// Chooses actions for a batch of observations.
pub trait Policy {
    /// Writes the action for `obs[i]` into `actions[i]`.
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()>;
    /// Seconds spent inside the model, and the number of observations and calls so far.
    fn inference_time(&self) -> (f64, u64, u64);
    /// How actions are chosen, for the report.
    fn describe(&self) -> String;
}

/// The float model, evaluated by `s2act_compiler::interp`.
pub struct FloatModel {
    graph: s2act_ir::Graph,
    path: PathBuf,
    head: Head,
    clip: Option<(Vec<f32>, Vec<f32>)>,
    sampling: Option<(ChaCha8Rng, Vec<f32>)>,
    seconds: f64,
    observations: u64,
    calls: u64,
}

fn metadata_floats(graph: &s2act_ir::Graph, key: &str, path: &Path) -> Result<Option<Vec<f32>>> {
    graph
        .metadata
        .get(key)
        .map(|v| {
            serde_json::from_str(v)
                .with_context(|| format!("{}: metadata {key} is not a list of numbers", path.display()))
        })
        .transpose()
}

impl FloatModel {
    /// Loads and optimises `path` for `env`; `sample_seed` switches to sampled actions.
    pub fn load(path: &Path, scenario: Scenario, env: &Env, sample_seed: Option<u64>) -> Result<FloatModel> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let (graph, _) = s2act_compiler::import_and_optimize(&bytes, &Default::default())
            .with_context(|| format!("importing {}", path.display()))?;
        if let Some(trained) = graph.metadata.get("s2act.env")
            && trained != scenario.name()
        {
            bail!("{}: the model was trained on {trained}, not {scenario}", path.display());
        }
        if graph.inputs.len() != 1 {
            bail!("{}: the actor must have exactly one input, it has {}", path.display(), graph.inputs.len());
        }
        let head = Head::for_space(&env.action_space());
        let clip = match (
            metadata_floats(&graph, "s2act.obs_clip_low", path)?,
            metadata_floats(&graph, "s2act.obs_clip_high", path)?,
        ) {
            (Some(lo), Some(hi)) => Some((lo, hi)),
            _ => None,
        };
        let sampling = match sample_seed {
            None => None,
            Some(seed) => {
                let log_std = match &head {
                    Head::Gaussian(_) => metadata_floats(&graph, "s2act.log_std", path)?.with_context(|| {
                        format!(
                            "{}: sampling needs the log standard deviation (metadata s2act.log_std)",
                            path.display()
                        )
                    })?,
                    Head::Categorical(_) => Vec::new(),
                };
                Some((ChaCha8Rng::seed_from_u64(seed), log_std))
            }
        };
        let mut model = FloatModel {
            graph,
            path: path.to_path_buf(),
            head,
            clip,
            sampling,
            seconds: 0.0,
            observations: 0,
            calls: 0,
        };
        // One evaluation up front, so a size mismatch is reported before any episode.
        let mut probe = vec![vec![0.0; model.head.action_dim()]];
        model.act(&[vec![0.0; env.obs_dim()]], &mut probe)?;
        (model.seconds, model.observations, model.calls) = (0.0, 0, 0);
        Ok(model)
    }
}

impl Policy for FloatModel {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        let p = self.path.display();
        let rows: Vec<Vec<f32>> = match &self.clip {
            // METHOD.md §3.5: the ±10 clip of normalised observations is applied on the host.
            Some((lo, hi)) => {
                obs.iter().map(|o| o.iter().zip(lo).zip(hi).map(|((v, l), h)| v.clamp(*l, *h)).collect()).collect()
            }
            None => obs.to_vec(),
        };
        let start = Instant::now();
        let outs = s2act_compiler::interp::eval_rows(&self.graph, &rows)
            .with_context(|| format!("{p}: evaluating the actor on {}-value observations", obs[0].len()))?;
        self.seconds += start.elapsed().as_secs_f64();
        self.observations += obs.len() as u64;
        self.calls += 1;
        let Some(out) = outs.first() else { bail!("{p}: the actor has no output") };
        for (row, action) in out.iter().zip(actions.iter_mut()) {
            if row.len() != self.head.n_outputs() {
                bail!(
                    "{p}: the actor gives {} values per observation, the environment needs {}",
                    row.len(),
                    self.head.n_outputs()
                );
            }
            match &mut self.sampling {
                None => self.head.greedy(row, action),
                Some((rng, log_std)) => {
                    self.head.sample(row, log_std, rng, action);
                }
            }
        }
        Ok(())
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.observations, self.calls)
    }

    fn describe(&self) -> String {
        let how = if self.sampling.is_some() { "sampled actions" } else { "greedy actions" };
        format!("float model {} (reference interpreter), {how}", self.path.display())
    }
}

/// Chip costs per inference, averaged over every decision of an evaluation.
#[derive(Clone, Debug, Default, Serialize)]
pub struct ChipStats {
    /// The energy profile.
    pub profile: String,
    /// The step duration assumption, in words.
    pub step_timing: String,
    /// Time steps per inference.
    pub timesteps: u32,
    /// Mean energy per inference, joules.
    pub energy_j: EnergyMean,
    /// Mean estimated chip time per inference, seconds.
    pub chip_time_s: f64,
    /// Mean simulator wall time per inference, seconds (this machine).
    pub wall_time_s: f64,
    /// Mean spikes per inference.
    pub spikes: f64,
    /// Mean synaptic operations per inference.
    pub synaptic_ops: f64,
    /// Overflow or saturation events over the whole evaluation.
    pub overflow_events: u64,
    /// Inferences run.
    pub inferences: u64,
}

/// Mean energy per inference.
#[derive(Clone, Debug, Default, Serialize)]
pub struct EnergyMean {
    /// Dynamic energy.
    pub dynamic: f64,
    /// Static energy over the inference's duration.
    pub r#static: f64,
    /// Their sum.
    pub total: f64,
}

/// A placement program on the chip simulator.
pub struct ChipProgram {
    sim: s2act_runtime::Simulator,
    energy: s2act_runtime::EnergyModel,
    head: Head,
    path: PathBuf,
    stats: ChipStats,
    sums: [f64; 6],
    seconds: f64,
    observations: u64,
    calls: u64,
}

impl ChipProgram {
    /// Loads `path` for `env`, checking the program's input and output sizes against it.
    pub fn load(
        path: &Path,
        env: &Env,
        profile: s2act_runtime::Profile,
        step_period: Option<f64>,
    ) -> Result<ChipProgram> {
        let program = crate::cmd::program::load_program(path)?;
        ChipProgram::new(&program, path, env, profile, step_period)
    }

    /// `program` (read from `path`, which names it in messages) for `env`, checking its input
    /// and output sizes against the environment.
    pub fn new(
        program: &s2act_ir::program::Program,
        path: &Path,
        env: &Env,
        profile: s2act_runtime::Profile,
        step_period: Option<f64>,
    ) -> Result<ChipProgram> {
        let head = Head::for_space(&env.action_space());
        if program.n_inputs() != env.obs_dim() {
            bail!(
                "{}: the program reads {} observation values, the environment gives {}",
                path.display(),
                program.n_inputs(),
                env.obs_dim()
            );
        }
        if program.n_outputs() != head.n_outputs() {
            bail!(
                "{}: the program gives {} outputs, the environment needs {}",
                path.display(),
                program.n_outputs(),
                head.n_outputs()
            );
        }
        let sim = s2act_runtime::Simulator::new(program).with_context(|| format!("loading {}", path.display()))?;
        let mut energy = s2act_runtime::EnergyModel::new(profile);
        if let Some(p) = step_period {
            if !(p > 0.0 && p.is_finite()) {
                bail!("--step-period {p} must be a positive number of seconds");
            }
            energy = energy.throttled(p);
        }
        let stats =
            ChipStats { profile: profile.name().to_string(), timesteps: program.timesteps, ..ChipStats::default() };
        Ok(ChipProgram {
            sim,
            energy,
            head,
            path: path.to_path_buf(),
            stats,
            sums: [0.0; 6],
            seconds: 0.0,
            observations: 0,
            calls: 0,
        })
    }

    /// The chip costs so far, averaged per inference.
    pub fn chip_stats(&self) -> ChipStats {
        let n = self.stats.inferences.max(1) as f64;
        let [dynamic, stat, chip, wall, spikes, synops] = self.sums.map(|x| x / n);
        ChipStats {
            energy_j: EnergyMean { dynamic, r#static: stat, total: dynamic + stat },
            chip_time_s: chip,
            wall_time_s: wall,
            spikes,
            synaptic_ops: synops,
            ..self.stats.clone()
        }
    }
}

impl Policy for ChipProgram {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        let start = Instant::now();
        for (o, action) in obs.iter().zip(actions.iter_mut()) {
            let t0 = Instant::now();
            let inference =
                self.sim.infer(o).with_context(|| format!("{}: simulating an inference", self.path.display()))?;
            let wall = t0.elapsed().as_secs_f64();
            let e = inference.energy(&self.energy);
            let out: Vec<f32> = inference.outputs.iter().map(|&v| v as f32).collect();
            self.head.greedy(&out, action);
            let c = &inference.counters.total;
            for (s, v) in self.sums.iter_mut().zip([
                e.energy_j.dynamic,
                e.energy_j.static_,
                e.chip_time_s,
                wall,
                c.spikes as f64,
                c.synops as f64,
            ]) {
                *s += v;
            }
            self.stats.overflow_events += c.overflows.total();
            self.stats.inferences += 1;
            self.stats.step_timing.clone_from(&e.step_timing_text);
        }
        self.seconds += start.elapsed().as_secs_f64();
        self.observations += obs.len() as u64;
        self.calls += 1;
        Ok(())
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.observations, self.calls)
    }

    fn describe(&self) -> String {
        format!("program {} on the chip simulator, greedy actions", self.path.display())
    }
}

/// The statistics `eval` prints.
#[derive(Serialize)]
pub struct EvalStats {
    /// Episodes run.
    pub episodes: u64,
    /// Outcome name to fraction.
    pub outcomes: BTreeMap<&'static str, f64>,
    /// Mean episodic return.
    pub mean_return: f64,
    /// Mean episode length.
    pub mean_length: f64,
    /// Environment steps per second, policy included.
    pub steps_per_s: f64,
    /// Mean model time per observation, milliseconds.
    pub mean_inference_ms: f64,
    /// Mean model time per batched call, milliseconds.
    pub mean_batch_ms: f64,
    /// How actions were chosen.
    pub policy: String,
    /// Chip costs per inference (with --program).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip: Option<ChipStats>,
}

/// Runs `episodes` episodes of `config` with `policy`, `parallel` at a time, advancing
/// `progress` by one per finished episode.
pub fn evaluate(
    config: &EnvConfig,
    policy: &mut dyn Policy,
    episodes: u64,
    parallel: u64,
    seed: u64,
    progress: &ProgressBar,
) -> Result<EvalStats> {
    let n = parallel.min(episodes) as usize;
    let mut envs: Vec<Env> = (0..n).map(|i| config.build(env_seed(seed, i))).collect::<Result<_, _>>()?;
    let d = envs[0].obs_dim();
    let ad = envs[0].action_space().dim();
    let mut quota: Vec<u64> = (0..n as u64).map(|i| episodes / n as u64 + u64::from(i < episodes % n as u64)).collect();
    let mut obs: Vec<Vec<f32>> = vec![vec![0.0; d]; n];
    for (env, o) in envs.iter_mut().zip(&mut obs) {
        env.reset(o);
    }
    let mut running = vec![(0.0f64, 0u64); n];
    let mut counts: BTreeMap<Outcome, u64> = BTreeMap::new();
    let (mut total_return, mut total_steps, mut done) = (0.0, 0u64, 0u64);
    let start = Instant::now();
    let mut actions = vec![vec![0.0f32; ad]; n];
    while done < episodes {
        let active: Vec<usize> = (0..n).filter(|&i| quota[i] > 0).collect();
        let batch: Vec<Vec<f32>> = active.iter().map(|&i| obs[i].clone()).collect();
        let mut acts: Vec<Vec<f32>> = active.iter().map(|&i| std::mem::take(&mut actions[i])).collect();
        policy.act(&batch, &mut acts)?;
        for (&i, a) in active.iter().zip(acts) {
            let step = envs[i].step(&a, &mut obs[i])?;
            actions[i] = a;
            running[i].0 += step.reward;
            running[i].1 += 1;
            if let Some(outcome) = step.outcome {
                *counts.entry(outcome).or_insert(0) += 1;
                total_return += running[i].0;
                total_steps += running[i].1;
                running[i] = (0.0, 0);
                done += 1;
                progress.inc(1);
                quota[i] -= 1;
                if quota[i] > 0 {
                    envs[i].reset(&mut obs[i]);
                }
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let e = episodes as f64;
    let outcomes =
        possible_outcomes(config).into_iter().map(|o| (o.name(), *counts.get(&o).unwrap_or(&0) as f64 / e)).collect();
    let (secs, n_obs, calls) = policy.inference_time();
    Ok(EvalStats {
        episodes,
        outcomes,
        mean_return: total_return / e,
        mean_length: total_steps as f64 / e,
        steps_per_s: total_steps as f64 / elapsed.max(1e-9),
        mean_inference_ms: 1e3 * secs / n_obs.max(1) as f64,
        mean_batch_ms: 1e3 * secs / calls.max(1) as f64,
        policy: policy.describe(),
        chip: None,
    })
}

/// A progress bar over `episodes` episodes (drawn only on a terminal).
pub fn episode_bar(episodes: u64) -> ProgressBar {
    let bar = ProgressBar::new(episodes);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} episodes  {per_sec}  ETA {eta}  {msg}")
            .expect("a valid template"),
    );
    bar
}

/// Runs `s2act eval`.
pub fn run(o: &Options) -> Result<Status> {
    let config = o.env.config();
    let probe = config.build(o.seed)?;
    let bar = episode_bar(o.episodes);
    let stats = match (&o.model, &o.program) {
        (_, Some(program)) => {
            let mut policy = ChipProgram::load(program, &probe, o.profile, o.step_period)?;
            let mut stats = evaluate(&config, &mut policy, o.episodes, o.parallel, o.seed, &bar)?;
            stats.chip = Some(policy.chip_stats());
            stats
        }
        (Some(model), None) => {
            // Sampled actions draw from their own stream, separate from the environments'.
            let sample_seed = o.sample.then(|| env_seed(o.seed, usize::MAX));
            let mut policy = FloatModel::load(model, o.env, &probe, sample_seed)?;
            evaluate(&config, &mut policy, o.episodes, o.parallel, o.seed, &bar)?
        }
        (None, None) => bail!("give --model or --program"),
    };
    bar.finish_and_clear();
    if o.json {
        print!("{}", to_json_pretty(&stats)?);
    } else {
        println!("{} ({}), {} episodes, seed {}", o.env, stats.policy, stats.episodes, o.seed);
        for (name, frac) in &stats.outcomes {
            println!("  {name:<13} {:6.2} %", 100.0 * frac);
        }
        println!("  mean return   {:.4}", stats.mean_return);
        println!("  mean length   {:.2} steps", stats.mean_length);
        println!("  speed         {:.0} steps/s", stats.steps_per_s);
        println!(
            "  inference     {:.4} ms per observation ({:.4} ms per batch)",
            stats.mean_inference_ms, stats.mean_batch_ms
        );
        if let Some(c) = &stats.chip {
            println!(
                "  chip ({}, {}): {:.3e} J dynamic + {:.3e} J static per inference; chip time {:.3} ms; simulator {:.4} ms; {:.0} spikes, {:.0} synaptic ops; {} overflow events",
                c.profile,
                c.step_timing,
                c.energy_j.dynamic,
                c.energy_j.r#static,
                1e3 * c.chip_time_s,
                1e3 * c.wall_time_s,
                c.spikes,
                c.synaptic_ops,
                c.overflow_events
            );
        }
    }
    Ok(0)
}
