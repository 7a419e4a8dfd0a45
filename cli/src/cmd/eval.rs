//! `s2act eval`: runs a trained actor for many episodes and reports the outcome fractions (the
//! JSON keys of `s2act env stats`) and the mean inference time.
//!
//! Decisions come from a [`Policy`]: today the float ONNX model evaluated by the compiler's
//! reference interpreter ([`FloatModel`]), greedily (argmax per head, or the Gaussian mean) or
//! by sampling. A policy run on the chip simulator fits the same trait.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use s2act_trainer::env::vec::env_seed;
use s2act_trainer::env::{Env, EnvConfig, Outcome, Scenario};
use s2act_trainer::head::Head;
use s2act_trainer::run::possible_outcomes;
use serde::Serialize;

use crate::Status;
use crate::io::to_json_pretty;

/// Options of `s2act eval`.
#[derive(Args)]
pub struct Options {
    /// The actor: an ONNX file written by `s2act train` (input `[batch, obs_dim]`, output the
    /// logits or the action means).
    #[arg(long)]
    pub model: PathBuf,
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

fn parse_scenario(s: &str) -> Result<Scenario, String> {
    s.parse().map_err(|e: s2act_trainer::env::EnvError| e.to_string())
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
}

/// Runs `episodes` episodes of `config` with `policy`, `parallel` at a time.
pub fn evaluate(
    config: &EnvConfig,
    policy: &mut dyn Policy,
    episodes: u64,
    parallel: u64,
    seed: u64,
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
    })
}

/// Runs `s2act eval`.
pub fn run(o: &Options) -> Result<Status> {
    let config = o.env.config();
    let probe = config.build(o.seed)?;
    // Sampled actions draw from their own stream, separate from the environments'.
    let sample_seed = o.sample.then(|| env_seed(o.seed, usize::MAX));
    let mut policy = FloatModel::load(&o.model, o.env, &probe, sample_seed)?;
    let stats = evaluate(&config, &mut policy, o.episodes, o.parallel, o.seed)?;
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
    }
    Ok(0)
}
