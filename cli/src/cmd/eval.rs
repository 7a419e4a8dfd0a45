//! `s2act eval`: runs a trained actor for many episodes and reports the outcome fractions (the
//! JSON keys of `s2act env stats`) and the mean inference time.
//!
//! Decisions come from a [`Policy`]: the float ONNX model evaluated by the compiler's reference
//! interpreter, or a baseline's own float model ([`load_model`](crate::policy::load_model)), greedily (argmax per head, or the Gaussian mean) or by
//! sampling; or a placement program run on the bit-accurate chip simulator ([`ChipProgram`]),
//! every decision one inference window, with its energy, chip time and simulator wall time.

use std::path::PathBuf;

use anyhow::{Result, bail};
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};
use s2act_envs::eval::{EvalError, EvalStats, Policy, evaluate};
use s2act_envs::vec::env_seed;
use s2act_envs::{EnvConfig, Scenario};
use serde::{Deserialize, Serialize};

use crate::Status;
use crate::args::{parse_period, parse_profile, parse_scenario};
use crate::io::to_json_pretty;
use crate::policy::{ChipProgram, ChipStats, load_model};

/// Options of `s2act eval`.
#[derive(Args)]
pub struct Options {
    /// The actor written by `s2act train`, evaluated by its float model: `actor.onnx` (S2Act,
    /// the ANN; input `[batch, obs_dim]`, output the logits or the action means), PopSAN's
    /// `actor.nir` (its spiking float model), or RSNN's and Hybrid SNN's `actor.json` (their
    /// software simulations).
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
    /// period); default: each step lasts its modeled chip time.
    #[arg(long, value_name = "SECONDS", value_parser = parse_period)]
    pub step_period: Option<f64>,
    /// With --program: keep the spiking layers' state from one decision to the next within
    /// an episode (one simulated chip per parallel environment, never shared; reset at each
    /// episode's start), while the readout restarts every decision. Without it every decision
    /// starts from zero state.
    #[arg(long, requires = "program")]
    pub carry_state: bool,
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
    /// environment runs a fixed share of the episodes, so the result does not favor short
    /// episodes.
    #[arg(long, default_value_t = 16, value_parser = clap::value_parser!(u64).range(1..=4096))]
    pub parallel: u64,
    /// Print JSON: `episodes`, `outcomes`, `mean_return`, `mean_length`, `steps_per_s` (as
    /// `env stats`), plus `mean_inference_ms` (per observation) and `mean_batch_ms`.
    #[arg(long)]
    pub json: bool,
}

/// The statistics `eval` prints: the harness's, plus the chip's costs with `--program`
/// (read back from its JSON by `s2act sweep`).
#[derive(Serialize, Deserialize)]
pub struct EvalReport {
    /// What the harness measured.
    #[serde(flatten)]
    pub stats: EvalStats,
    /// Chip costs per inference (with --program).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub chip: Option<ChipStats>,
}

/// Runs the harness with a progress bar over the episodes.
pub fn evaluate_with_bar(
    config: &EnvConfig,
    policy: &mut dyn Policy,
    episodes: u64,
    parallel: u64,
    seed: u64,
    bar: &ProgressBar,
) -> Result<EvalStats> {
    evaluate(config, policy, episodes, parallel, seed, &mut || bar.inc(1)).map_err(|e| match e {
        // The policy's own error keeps its chain of context (file, layer).
        EvalError::Policy(boxed) => anyhow::Error::from_boxed(boxed),
        other => other.into(),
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
    let report = match (&o.model, &o.program) {
        (_, Some(program)) => {
            let mut policy = ChipProgram::load(program, &probe, o.profile, o.step_period)?;
            if o.carry_state {
                policy = policy.with_carry_state()?;
            }
            let stats = evaluate_with_bar(&config, &mut policy, o.episodes, o.parallel, o.seed, &bar)?;
            EvalReport { stats, chip: Some(policy.chip_stats()) }
        }
        (Some(model), None) => {
            // Sampled actions draw from their own stream, separate from the environments'.
            let sample_seed = o.sample.then(|| env_seed(o.seed, usize::MAX));
            let mut policy = load_model(model, o.env, &probe, sample_seed)?;
            EvalReport {
                stats: evaluate_with_bar(&config, policy.as_mut(), o.episodes, o.parallel, o.seed, &bar)?,
                chip: None,
            }
        }
        (None, None) => bail!("give --model or --program"),
    };
    bar.finish_and_clear();
    let stats = &report.stats;
    if o.json {
        print!("{}", to_json_pretty(&report)?);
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
        if let Some(c) = &report.chip {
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
