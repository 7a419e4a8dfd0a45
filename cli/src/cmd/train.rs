//! `s2act train`: trains a soft-ReLLIF (or ReLU / tanh) actor-critic with PPO and writes the
//! run directory (`actor.onnx`, `metrics.csv`, `curve.png`, `config.json`, `calibration.json`,
//! `checkpoint.json`), showing a progress bar on a terminal.

use std::ops::ControlFlow;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result};
use clap::{Args, ValueEnum};
use indicatif::{ProgressBar, ProgressStyle};
use plotters::prelude::*;
use s2act_envs::Scenario;
use s2act_trainer::activation::SoftRellif;
use s2act_trainer::config::{ActivationKind, ConfigPatch, Method, TrainConfig, Truncation};
use s2act_trainer::run::{IterationMetrics, Progress, RunOptions, TrainSummary, train};
use serde::Serialize;

use crate::Status;
use crate::args::{parse_method, parse_scenario};
use crate::interrupt;
use crate::io::to_json_pretty;
use crate::plot::{draw_legend, ensure_font, finish_png, palette, plot_err, png_temp_path};

/// Options of `s2act train`. Every hyperparameter defaults to METHOD.md §5.2's table for the
/// scenario (CleanRL `ppo.py` for capture-the-flag, `ppo_continuous_action.py` for parking);
/// a `--config` file sets any of them (TOML, keys as in `config.json`), and options given
/// here override the file.
#[derive(Args)]
pub struct Options {
    /// The learning method: s2act (soft-ReLLIF, the default), ann (a ReLU MLP of the same
    /// size: the float reference), popsan (population-coded spiking actor, written as
    /// actor.nir), rsnn (recurrent LIF/ALIF network trained with e-prop's gradient) or
    /// hybrid-snn (binary features and R-STDP); the last two write actor.json (or `method`
    /// in the config file).
    #[arg(long, value_parser = parse_method)]
    pub method: Option<Method>,
    /// The environment: ctf-1v1, ctf-2v2 or parking (or `env` in the config file).
    #[arg(long = "env", value_parser = parse_scenario)]
    pub env: Option<Scenario>,
    /// Environment steps to train for (`total_timesteps`; default 500000 for
    /// capture-the-flag, 1000000 for parking).
    #[arg(long)]
    pub steps: Option<u64>,
    /// Seed of every random draw of the run (default 1).
    #[arg(long)]
    pub seed: Option<u64>,
    /// The run directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Hidden-layer activation of actor and critic (default soft-rellif).
    #[arg(long, value_enum)]
    pub activation: Option<ActivationArg>,
    /// A TOML file with hyperparameters (unknown keys are errors).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Continue the run in `--out` from its checkpoint (give the same options as the first
    /// time); the result is the same as an uninterrupted run.
    #[arg(long)]
    pub resume: bool,
    /// Print the summary as JSON.
    #[arg(long)]
    pub json: bool,
    /// The hyperparameters.
    #[command(flatten)]
    pub hyper: Hyper,
}

/// Every other hyperparameter, by its `config.json` name.
#[derive(Args)]
#[allow(missing_docs)]
pub struct Hyper {
    /// Adam learning rate (initial value when annealed).
    #[arg(long)]
    pub learning_rate: Option<f64>,
    /// Parallel environments.
    #[arg(long)]
    pub num_envs: Option<usize>,
    /// Steps per environment per rollout.
    #[arg(long)]
    pub num_steps: Option<usize>,
    /// Anneal the learning rate linearly to 0 (true/false).
    #[arg(long)]
    pub anneal_lr: Option<bool>,
    /// Discount γ.
    #[arg(long)]
    pub gamma: Option<f64>,
    /// GAE λ.
    #[arg(long)]
    pub gae_lambda: Option<f64>,
    /// Minibatches per epoch.
    #[arg(long)]
    pub num_minibatches: Option<usize>,
    /// Epochs per rollout.
    #[arg(long)]
    pub update_epochs: Option<usize>,
    /// Normalize advantages per minibatch (true/false).
    #[arg(long)]
    pub norm_adv: Option<bool>,
    /// Surrogate clipping ε.
    #[arg(long)]
    pub clip_coef: Option<f64>,
    /// Clip the value loss (true/false).
    #[arg(long)]
    pub clip_vloss: Option<bool>,
    /// Entropy coefficient.
    #[arg(long)]
    pub ent_coef: Option<f64>,
    /// Value loss coefficient.
    #[arg(long)]
    pub vf_coef: Option<f64>,
    /// Global gradient-norm clip.
    #[arg(long)]
    pub max_grad_norm: Option<f64>,
    /// Early stop of an iteration's epochs at this approximate KL.
    #[arg(long)]
    pub target_kl: Option<f64>,
    /// Adam ε.
    #[arg(long)]
    pub adam_eps: Option<f64>,
    /// Truncation handling: bootstrap (SB3) or terminate (CleanRL).
    #[arg(long, value_enum)]
    pub truncation: Option<TruncationArg>,
    /// Running observation normalization (true/false).
    #[arg(long)]
    pub norm_obs: Option<bool>,
    /// Clip of normalized observations.
    #[arg(long)]
    pub obs_clip: Option<f64>,
    /// Reward scaling by the discounted return's deviation (true/false).
    #[arg(long)]
    pub norm_reward: Option<bool>,
    /// Clip of normalized rewards.
    #[arg(long)]
    pub reward_clip: Option<f64>,
    /// Hidden layer widths, comma-separated (default 64,64).
    #[arg(long, value_delimiter = ',')]
    pub hidden: Option<Vec<usize>>,
    /// Soft-ReLLIF threshold V_th.
    #[arg(long)]
    pub rellif_v_th: Option<f64>,
    /// Soft-ReLLIF softening γ.
    #[arg(long)]
    pub rellif_gamma: Option<f64>,
    /// Soft-ReLLIF membrane time constant τ_m.
    #[arg(long)]
    pub rellif_tau_m: Option<f64>,
    /// Soft-ReLLIF refractory period τ_ref.
    #[arg(long)]
    pub rellif_tau_ref: Option<f64>,
    /// Observations kept for calibration.json.
    #[arg(long)]
    pub calibration_size: Option<usize>,
    /// Checkpoint every this many iterations.
    #[arg(long)]
    pub checkpoint_every: Option<u64>,
    /// Chip-aware training: round the actor's hidden activations (and, unless
    /// --chip-bias-input, its observations) to the spike counts the compiled program will
    /// carry, in rollouts and updates alike, with straight-through gradients. The scales are
    /// the compiler's, measured on the calibration observations after every update; the
    /// exported actor.onnx is the float network. Compile the result with the same
    /// --timesteps (and --input-encoding bias with --chip-bias-input).
    #[arg(long)]
    pub chip_aware: bool,
    /// Chip-aware training for programs of this many steps per inference (default 64;
    /// implies --chip-aware).
    #[arg(long)]
    pub chip_timesteps: Option<u32>,
    /// Chip-aware training with this many spikes per step at a layer's scale point (default:
    /// the compiler's, 2/√T within 0.05..=0.5; implies --chip-aware).
    #[arg(long)]
    pub chip_max_rate: Option<f64>,
    /// Chip-aware training for bias input: the observations are not rounded (implies
    /// --chip-aware).
    #[arg(long)]
    pub chip_bias_input: bool,
    /// Chip-aware training with dithered rounding: each value rounds up or down at a random
    /// phase (drawn from the run's seeded generator) instead of to the nearest count, so the
    /// policy learns to tolerate one count of error anywhere (implies --chip-aware).
    #[arg(long)]
    pub chip_dither: bool,
    /// Start from the parameters and normalizers of the run in this directory instead of a
    /// fresh initialization (a fresh optimizer, this run's seed for everything else):
    /// fine-tuning, e.g. `--chip-aware --fine-tune-from runs/p1 --steps 300000`.
    #[arg(long, value_name = "RUN_DIR")]
    pub fine_tune_from: Option<PathBuf>,
}

/// `--activation` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum ActivationArg {
    /// Soft-ReLLIF (S2Act).
    SoftRellif,
    /// ReLU.
    Relu,
    /// tanh.
    Tanh,
}

/// `--truncation` values.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum TruncationArg {
    /// Add γ·V(final observation) to a truncated step's reward (Stable-Baselines3).
    Bootstrap,
    /// Treat a truncation as a termination (CleanRL).
    Terminate,
}

/// The configuration from the file (if any) and the options.
pub fn resolve_config(o: &Options) -> Result<TrainConfig> {
    let file = match &o.config {
        Some(path) => {
            let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
            ConfigPatch::from_toml(&text, &path.display().to_string())?
        }
        None => ConfigPatch::default(),
    };
    let h = &o.hyper;
    let mut rellif = file.soft_rellif.unwrap_or(SoftRellif::PAPER);
    let rellif_given = [h.rellif_v_th, h.rellif_gamma, h.rellif_tau_m, h.rellif_tau_ref].iter().any(Option::is_some);
    rellif.v_th = h.rellif_v_th.unwrap_or(rellif.v_th);
    rellif.gamma = h.rellif_gamma.unwrap_or(rellif.gamma);
    rellif.tau_m = h.rellif_tau_m.unwrap_or(rellif.tau_m);
    rellif.tau_ref = h.rellif_tau_ref.unwrap_or(rellif.tau_ref);
    let chip_given =
        h.chip_aware || h.chip_timesteps.is_some() || h.chip_max_rate.is_some() || h.chip_bias_input || h.chip_dither;
    let chip_aware = chip_given.then(|| {
        let mut c = file.chip_aware.unwrap_or_default();
        c.timesteps = h.chip_timesteps.unwrap_or(c.timesteps);
        c.max_rate = h.chip_max_rate.or(c.max_rate);
        c.inputs &= !h.chip_bias_input;
        c.dither |= h.chip_dither;
        c
    });
    let cli = ConfigPatch {
        method: o.method,
        env: o.env,
        seed: o.seed,
        total_timesteps: o.steps,
        learning_rate: h.learning_rate,
        num_envs: h.num_envs,
        num_steps: h.num_steps,
        anneal_lr: h.anneal_lr,
        gamma: h.gamma,
        gae_lambda: h.gae_lambda,
        num_minibatches: h.num_minibatches,
        update_epochs: h.update_epochs,
        norm_adv: h.norm_adv,
        clip_coef: h.clip_coef,
        clip_vloss: h.clip_vloss,
        ent_coef: h.ent_coef,
        vf_coef: h.vf_coef,
        max_grad_norm: h.max_grad_norm,
        target_kl: h.target_kl,
        adam_eps: h.adam_eps,
        truncation: h.truncation.map(|t| match t {
            TruncationArg::Bootstrap => Truncation::Bootstrap,
            TruncationArg::Terminate => Truncation::Terminate,
        }),
        norm_obs: h.norm_obs,
        obs_clip: h.obs_clip,
        norm_reward: h.norm_reward,
        reward_clip: h.reward_clip,
        activation: o.activation.map(|a| match a {
            ActivationArg::SoftRellif => ActivationKind::SoftRellif,
            ActivationArg::Relu => ActivationKind::Relu,
            ActivationArg::Tanh => ActivationKind::Tanh,
        }),
        soft_rellif: rellif_given.then_some(rellif),
        hidden: h.hidden.clone(),
        calibration_size: h.calibration_size,
        checkpoint_every: h.checkpoint_every,
        chip_aware,
        fine_tune_from: h.fine_tune_from.clone(),
        ..ConfigPatch::default()
    };
    Ok(file.merge(cli).resolve()?)
}

/// The summary `train` prints.
#[derive(Serialize)]
struct Summary<'a> {
    out: &'a Path,
    method: &'a str,
    env: &'a str,
    seed: u64,
    iterations: u64,
    env_steps: u64,
    wall_time_s: f64,
    stopped_early: bool,
    final_recent_success: Option<f64>,
    final_mean_return: Option<f64>,
}

/// Runs `s2act train`.
pub fn run(o: &Options) -> Result<Status> {
    let config = resolve_config(o)?;
    let total = config.num_iterations() * config.batch_size() as u64;
    let bar = ProgressBar::new(total);
    bar.set_style(
        ProgressStyle::with_template("{bar:30} {pos}/{len} steps  {per_sec}  ETA {eta}  {msg}")
            .expect("a valid template"),
    );
    let mut on_progress = |p: &Progress| {
        bar.set_position(p.metrics.env_steps);
        bar.set_message(status_line(p.metrics));
        if interrupt::requested() { ControlFlow::Break(()) } else { ControlFlow::Continue(()) }
    };
    let span = interrupt::TrainingSpan::enter();
    let summary = train(&config, &o.out, &RunOptions { resume: o.resume }, &mut on_progress)
        .with_context(|| format!("training in {}", o.out.display()))?;
    drop(span);
    bar.finish_and_clear();
    if summary.stopped_early && interrupt::requested() {
        eprintln!(
            "interrupted after iteration {} ({} steps): checkpoint written to {}; continue with the same command and --resume",
            summary.iterations,
            summary.env_steps,
            o.out.join("checkpoint.json").display()
        );
        return Ok(interrupt::EXIT_INTERRUPTED);
    }
    let curve = o.out.join("curve.png");
    write_curve(&curve, &config, &summary.metrics)?;
    print_summary(o, &config, &summary)?;
    Ok(0)
}

fn status_line(m: &IterationMetrics) -> String {
    let pct = |v: Option<f64>| v.map_or("-".to_string(), |v| format!("{:.0}%", 100.0 * v));
    let ret = m.mean_return.map_or("-".to_string(), |v| format!("{v:.3}"));
    format!("success {} (last 100)  return {ret}", pct(m.recent_success))
}

fn print_summary(o: &Options, config: &TrainConfig, s: &TrainSummary) -> Result<()> {
    let last = s.metrics.last();
    let summary = Summary {
        out: &s.out_dir,
        method: config.method.name(),
        env: config.env.name(),
        seed: config.seed,
        iterations: s.iterations,
        env_steps: s.env_steps,
        wall_time_s: s.wall_time_s,
        stopped_early: s.stopped_early,
        final_recent_success: last.and_then(|m| m.recent_success),
        final_mean_return: last.and_then(|m| m.mean_return),
    };
    if o.json {
        print!("{}", to_json_pretty(&summary)?);
    } else {
        println!(
            "{}: {} seed {}, {} iterations, {} environment steps in {:.1} s ({:.0} steps/s)",
            s.out_dir.display(),
            config.env,
            config.seed,
            s.iterations,
            s.env_steps,
            s.wall_time_s,
            s.env_steps as f64 / s.wall_time_s.max(1e-9)
        );
        if let Some(m) = last {
            println!("  last iteration: {}", status_line(m));
        }
        println!(
            "  wrote {}, metrics.csv, curve.png, config.json, calibration.json, checkpoint.json",
            config.method.actor_file()
        );
    }
    Ok(())
}

/// `curve.png`: the mean episodic return (top) and the success rate over the last 100
/// episodes (bottom) against environment steps.
pub fn write_curve(path: &Path, config: &TrainConfig, metrics: &[IterationMetrics]) -> Result<()> {
    ensure_font();
    let success_name = match config.env {
        Scenario::Parking => "parking success",
        _ => "flag capture",
    };
    let returns: Vec<(f64, f64)> =
        metrics.iter().filter_map(|m| m.mean_return.map(|r| (m.env_steps as f64, r))).collect();
    let success: Vec<(f64, f64)> =
        metrics.iter().filter_map(|m| m.recent_success.map(|r| (m.env_steps as f64, 100.0 * r))).collect();
    let tmp = png_temp_path(path)?;
    {
        let root = BitMapBackend::new(&tmp, (900, 760)).into_drawing_area();
        root.fill(&WHITE).map_err(plot_err)?;
        let title = match config.method {
            Method::S2act | Method::Ann => {
                format!(
                    "{} {} seed {} ({} activation)",
                    config.method.name(),
                    config.env,
                    config.seed,
                    config.activation.name()
                )
            }
            m => format!("{} {} seed {}", m.name(), config.env, config.seed),
        };
        let root = root.titled(&title, ("sans-serif", 22)).map_err(plot_err)?;
        let panels = root.split_evenly((2, 1));
        let x_max = metrics.last().map_or(1.0, |m| m.env_steps as f64).max(1.0);
        let (lo, hi) = returns.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), p| (a.min(p.1), b.max(p.1)));
        let pad = ((hi - lo) * 0.05).max(1e-6);
        let return_range = if lo.is_finite() { (lo - pad)..(hi + pad) } else { 0.0..1.0 };
        let specs =
            [("mean episodic return", returns, return_range), ("success % (last 100 episodes)", success, 0.0..100.0)];
        for (i, (panel, (label, pts, range))) in panels.iter().zip(specs).enumerate() {
            let mut chart = ChartBuilder::on(panel)
                .margin(12)
                .x_label_area_size(40)
                .y_label_area_size(64)
                .build_cartesian_2d(0.0..x_max, range)
                .map_err(plot_err)?;
            chart
                .configure_mesh()
                .x_desc("environment steps")
                .y_desc(label)
                .label_style(("sans-serif", 14))
                .draw()
                .map_err(plot_err)?;
            let color = palette(i);
            let name = if i == 0 { "return".to_string() } else { success_name.to_string() };
            chart
                .draw_series(LineSeries::new(pts, color.stroke_width(2)))
                .map_err(plot_err)?
                .label(name)
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 18, y)], color.stroke_width(2)));
            draw_legend(&mut chart, SeriesLabelPosition::LowerRight, 14)?;
        }
        root.present().map_err(plot_err)?;
    }
    finish_png(&tmp, path)
}

#[cfg(test)]
mod tests {
    use clap::Parser;

    use super::*;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        options: Options,
    }

    fn options(args: &[&str]) -> Options {
        Cli::try_parse_from(std::iter::once("train").chain(args.iter().copied())).unwrap().options
    }

    #[test]
    fn command_line_overrides_the_file_and_the_file_the_defaults() {
        let dir = std::env::temp_dir().join(format!("s2act-train-cli-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let file = dir.join("c.toml");
        std::fs::write(&file, "env = \"ctf-2v2\"\nlearning_rate = 1e-3\nnum_envs = 8\n[soft_rellif]\ngamma = 0.01\n")
            .unwrap();
        let f = file.to_str().unwrap();
        let c =
            resolve_config(&options(&["--out", "x", "--config", f, "--num-envs", "2", "--rellif-v-th", "2"])).unwrap();
        assert_eq!((c.env, c.learning_rate, c.num_envs), (Scenario::Ctf2v2, 1e-3, 2));
        assert_eq!((c.soft_rellif.v_th, c.soft_rellif.gamma, c.num_steps), (2.0, 0.01, 128));
        let c = resolve_config(&options(&["--out", "x", "--env", "parking", "--activation", "tanh"])).unwrap();
        assert_eq!((c.activation, c.total_timesteps, c.norm_obs), (ActivationKind::Tanh, 1_000_000, true));
        std::fs::write(&file, "env = \"ctf-1v1\"\nlearnin_rate = 1e-3\n").unwrap();
        let e = resolve_config(&options(&["--out", "x", "--config", f])).unwrap_err().to_string();
        assert!(e.contains("unknown field `learnin_rate`"), "{e}");
        let e = resolve_config(&options(&["--out", "x"])).unwrap_err().to_string();
        assert!(e.starts_with("no environment given"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
