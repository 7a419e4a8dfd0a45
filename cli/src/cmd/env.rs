//! `s2act env`: run the environments with a simple blue policy and report outcome
//! statistics and speed (`stats`), or draw one episode as an animated GIF (`render`).

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::{Args, Subcommand, ValueEnum};
use s2act_envs::ctf::enemy::EnemyKind;
use s2act_envs::policy::{Heuristic, RandomPolicy};
use s2act_envs::render::{Frame, GifWriter, ctf_frame, parking_frame};
use s2act_envs::vec::env_seed;
use s2act_envs::{ActionSpace, Env, EnvConfig, Scenario};
use serde::Serialize;

use crate::Status;
use crate::args::parse_scenario;
use crate::io::{load_graph, to_json_pretty, write_atomic};

/// The `env` subcommands.
#[derive(Subcommand)]
pub enum Command {
    /// Run episodes with a blue policy and print the outcome fractions, the mean return, the
    /// mean episode length and the speed in steps per second (environment plus policy,
    /// one core).
    Stats(StatsOptions),
    /// Run one episode and draw it as an animated GIF: the capture-the-flag grid
    /// (territories, obstacles, flags, agents, defeated ones grey; x to the right, y down)
    /// or the parking lot (walls, spots, goal in green, ego in blue, moving car in orange).
    Render(RenderOptions),
}

/// Which environment and which blue policy.
#[derive(Args)]
pub struct EnvArgs {
    /// The environment: `ctf-1v1` (random-walk enemy), `ctf-2v2` (patrol enemies) or
    /// `parking` (highway-env parking-v0 plus a moving car).
    #[arg(long = "env", value_parser = parse_scenario)]
    pub scenario: Scenario,
    /// The red policy (capture-the-flag only): random-walk, patrol, patrol-fight, fight or
    /// capture. Default: the scenario's.
    #[arg(long, value_parser = parse_enemy)]
    pub enemy: Option<EnemyKind>,
    /// A capture-the-flag map file in the `board.txt` format. Default: the embedded board.txt.
    #[arg(long)]
    pub map: Option<PathBuf>,
    /// The blue policy: `random` (uniform actions) or `heuristic` (capture-the-flag: a
    /// shortest path to the red flag; parking: steer to a point in front of the goal spot,
    /// then into it).
    #[arg(long, value_enum, default_value_t = PolicyKind::Random)]
    pub policy: PolicyKind,
    /// Seed of the environment's generator (the policy's is derived from it).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

/// A built-in blue policy.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum)]
pub enum PolicyKind {
    /// Uniformly random actions.
    Random,
    /// The hand-written policy of `s2act_envs::policy::Heuristic`.
    Heuristic,
}

/// Options of `s2act env stats`.
#[derive(Args)]
pub struct StatsOptions {
    /// The environment and the blue policy.
    #[command(flatten)]
    pub env: EnvArgs,
    /// Number of episodes.
    #[arg(long, default_value_t = 1000, value_parser = clap::value_parser!(u64).range(1..))]
    pub episodes: u64,
    /// Print JSON: `episodes`, `outcomes` (outcome name to fraction), `mean_return`,
    /// `mean_length`, `steps_per_s`.
    #[arg(long)]
    pub json: bool,
}

/// Options of `s2act env render`.
#[derive(Args)]
pub struct RenderOptions {
    /// The environment and the blue policy.
    #[command(flatten)]
    pub env: EnvArgs,
    /// Drive the blue side with a trained actor instead of `--policy`: an ONNX file (or an
    /// s2act graph) with one input `[batch, obs_dim]` whose first output has one value per
    /// action logit (capture-the-flag: 5 per blue agent, the most likely action is taken) or
    /// per action value (parking: the 2 means, clipped to [-1, 1]). It is run by the
    /// compiler's reference interpreter.
    #[arg(long, conflicts_with = "policy")]
    pub model: Option<PathBuf>,
    /// The GIF to write.
    #[arg(long)]
    pub out: PathBuf,
    /// Time per frame in milliseconds.
    #[arg(long, default_value_t = 200, value_parser = clap::value_parser!(u16).range(10..=60000))]
    pub frame_ms: u16,
}

fn parse_enemy(s: &str) -> Result<EnemyKind, String> {
    s.parse().map_err(|e: s2act_envs::ctf::enemy::UnknownEnemy| e.to_string())
}

/// Runs an `env` subcommand.
pub fn run(cmd: &Command) -> Result<Status> {
    match cmd {
        Command::Stats(o) => stats(o),
        Command::Render(o) => render(o),
    }
}

fn build_config(a: &EnvArgs) -> Result<EnvConfig> {
    let mut config = a.scenario.config();
    match &mut config {
        EnvConfig::Ctf(c) => {
            if let Some(enemy) = a.enemy {
                c.enemy = enemy;
            }
            c.map_path = a.map.clone();
        }
        EnvConfig::Parking(_) => {
            if a.enemy.is_some() {
                bail!("--enemy applies to the capture-the-flag environments only, not to `parking`");
            }
            if a.map.is_some() {
                bail!("--map applies to the capture-the-flag environments only, not to `parking`");
            }
        }
    }
    Ok(config)
}

enum Blue {
    Random(Box<RandomPolicy>),
    Heuristic(Heuristic),
    Model(Box<ModelPolicy>),
}

/// A trained actor evaluated by `s2act_compiler::interp`, acting greedily on observations.
struct ModelPolicy {
    graph: s2act_ir::Graph,
    path: PathBuf,
    space: ActionSpace,
}

impl ModelPolicy {
    fn load(path: &Path, env: &Env) -> Result<ModelPolicy> {
        let mut graph = load_graph(path)?;
        if graph.phase == s2act_ir::Phase::Imported {
            s2act_compiler::optimize(&mut graph, &Default::default(), |_, _| {})
                .with_context(|| format!("optimizing {}", path.display()))?;
        }
        if graph.inputs.len() != 1 {
            bail!("--model {}: the actor must have exactly one input, it has {}", path.display(), graph.inputs.len());
        }
        let policy = ModelPolicy { graph, path: path.to_path_buf(), space: env.action_space() };
        // One evaluation up front, so a size mismatch is reported before the episode starts.
        let mut probe = vec![0.0; policy.space.dim()];
        policy.act(&vec![0.0; env.obs_dim()], &mut probe)?;
        Ok(policy)
    }

    fn act(&self, obs: &[f32], out: &mut [f32]) -> Result<()> {
        let p = self.path.display();
        let outs = s2act_compiler::interp::eval_rows(&self.graph, &[obs.to_vec()])
            .with_context(|| format!("--model {p}: evaluating the actor on a {}-value observation", obs.len()))?;
        let Some(row) = outs.first().and_then(|rows| rows.first()) else {
            bail!("--model {p}: the actor has no output");
        };
        if row.len() != self.space.n_outputs() {
            bail!(
                "--model {p}: the actor's first output has {} values, the environment needs {}",
                row.len(),
                self.space.n_outputs()
            );
        }
        s2act_trainer::head::head_for_space(&self.space).greedy(row, out);
        Ok(())
    }
}

impl Blue {
    fn new(kind: PolicyKind, env: &Env, seed: u64) -> Blue {
        match kind {
            PolicyKind::Random => Blue::Random(Box::new(RandomPolicy::new(env_seed(seed, usize::MAX)))),
            PolicyKind::Heuristic => Blue::Heuristic(Heuristic::new(env)),
        }
    }

    fn reset(&mut self) {
        if let Blue::Heuristic(h) = self {
            h.reset();
        }
    }

    fn act(&mut self, env: &Env, obs: &[f32], out: &mut [f32]) -> Result<()> {
        match self {
            Blue::Random(p) => p.act(env, out),
            Blue::Heuristic(p) => p.act(env, out),
            Blue::Model(p) => p.act(obs, out)?,
        }
        Ok(())
    }
}

/// The statistics `env stats` prints.
#[derive(Serialize)]
struct Stats {
    episodes: u64,
    outcomes: std::collections::BTreeMap<&'static str, f64>,
    mean_return: f64,
    mean_length: f64,
    steps_per_s: f64,
}

fn stats(o: &StatsOptions) -> Result<Status> {
    let config = build_config(&o.env)?;
    let mut env = config.build(o.env.seed)?;
    let mut blue = Blue::new(o.env.policy, &env, o.env.seed);
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut action = vec![0.0f32; env.action_space().dim()];
    let mut counts = std::collections::BTreeMap::new();
    let (mut total_return, mut total_steps) = (0.0, 0u64);
    let start = Instant::now();
    for _ in 0..o.episodes {
        env.reset(&mut obs);
        blue.reset();
        loop {
            blue.act(&env, &obs, &mut action)?;
            let step = env.step(&action, &mut obs)?;
            total_return += step.reward;
            total_steps += 1;
            if let Some(outcome) = step.outcome {
                *counts.entry(outcome).or_insert(0u64) += 1;
                break;
            }
        }
    }
    let elapsed = start.elapsed().as_secs_f64();
    let n = o.episodes as f64;
    let mut outcomes = std::collections::BTreeMap::new();
    for outcome in config.possible_outcomes() {
        outcomes.insert(outcome.name(), *counts.get(&outcome).unwrap_or(&0) as f64 / n);
    }
    let stats = Stats {
        episodes: o.episodes,
        outcomes,
        mean_return: total_return / n,
        mean_length: total_steps as f64 / n,
        steps_per_s: total_steps as f64 / elapsed.max(1e-9),
    };
    if o.json {
        print!("{}", to_json_pretty(&stats)?);
    } else {
        print_stats(o, &stats);
    }
    Ok(0)
}

fn print_stats(o: &StatsOptions, s: &Stats) {
    let policy = match o.env.policy {
        PolicyKind::Random => "random",
        PolicyKind::Heuristic => "heuristic",
    };
    let enemy = o.env.enemy.map(|e| format!(", enemy {e}")).unwrap_or_default();
    println!("{} ({policy} blue policy{enemy}), {} episodes, seed {}", o.env.scenario, s.episodes, o.env.seed);
    for (name, frac) in &s.outcomes {
        println!("  {name:<13} {:6.2} %", 100.0 * frac);
    }
    println!("  mean return   {:.4}", s.mean_return);
    println!("  mean length   {:.2} steps", s.mean_length);
    println!("  speed         {:.0} steps/s", s.steps_per_s);
}

fn frame(env: &Env) -> Frame {
    match env {
        Env::Ctf(e) => ctf_frame(e),
        Env::Parking(e) => parking_frame(e),
    }
}

fn render(o: &RenderOptions) -> Result<Status> {
    let config = build_config(&o.env)?;
    let mut env = config.build(o.env.seed)?;
    let mut blue = match &o.model {
        Some(path) => Blue::Model(Box::new(ModelPolicy::load(path, &env)?)),
        None => Blue::new(o.env.policy, &env, o.env.seed),
    };
    let mut obs = vec![0.0f32; env.obs_dim()];
    let mut action = vec![0.0f32; env.action_space().dim()];
    env.reset(&mut obs);
    let mut frames = vec![frame(&env)];
    let outcome = loop {
        blue.act(&env, &obs, &mut action)?;
        let step = env.step(&action, &mut obs)?;
        frames.push(frame(&env));
        if let Some(outcome) = step.outcome {
            break outcome;
        }
    };
    let (w, h) = (frames[0].width, frames[0].height);
    let mut bytes = Vec::new();
    let mut gif = GifWriter::new(&mut bytes, w, h, (o.frame_ms / 10).max(1))?;
    for f in &frames {
        gif.frame(f)?;
    }
    drop(gif);
    write_atomic(&o.out, &bytes).with_context(|| format!("writing {}", o.out.display()))?;
    println!(
        "{}: {} frames, episode ended in {} after {} steps",
        o.out.display(),
        frames.len(),
        outcome,
        frames.len() - 1
    );
    Ok(0)
}
