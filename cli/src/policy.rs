//! The float model and the chip program as [`Policy`]s of the evaluation harness
//! (`s2act_envs::eval`), so `eval`, `reproduce` and tests run both through the same loop on the
//! same episodes.
//!
//! [`FloatModel`] is the ONNX actor evaluated by the compiler's reference interpreter,
//! greedily (argmax per head, or the Gaussian mean) or by sampling; [`ChipProgram`] is a
//! placement program on the bit-accurate chip simulator, every decision one inference
//! window, with its energy, chip time and simulator wall time, acting on the action the
//! runtime decodes. [`load_model`] gives every method's actor file its own float model (ONNX,
//! PopSAN's NIR, the RSNN and Hybrid SNN `actor.json`).
//!
//! Over 600 lines because each kind of actor is checked against the environment here in the
//! same way (scenario, observation length, head, sampling), and one file keeps those checks
//! alike.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use s2act_envs::eval::{Policy, PolicyError};
use s2act_envs::{Env, Scenario};
use s2act_trainer::head::{Head, PolicyHead, head_for_space};
use s2act_trainer::popsan::{PopSanModel, PopSanNet};
use serde::{Deserialize, Serialize};

/// The actor at `path` for `eval --model` and the sweep's float tasks, whatever the method
/// that trained it: an ONNX actor (S2Act, the ANN), a PopSAN actor's NIR file, or the
/// `actor.json` of RSNN or Hybrid SNN, each run by its own float (software) model; the format
/// is told by the file's content. `sample_seed` switches to sampled actions.
pub fn load_model(path: &Path, scenario: Scenario, env: &Env, sample_seed: Option<u64>) -> Result<Box<dyn Policy>> {
    let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if bytes.first() == Some(&b'{') {
        let head: serde_json::Value =
            serde_json::from_slice(&bytes).with_context(|| format!("{}: not a JSON actor file", path.display()))?;
        let format = head.get("format").and_then(|f| f.as_str()).unwrap_or("");
        if let Some(trained) = head.get("env").and_then(|e| e.as_str())
            && trained != scenario.name()
        {
            bail!("{}: the model was trained on {trained}, not {scenario}", path.display());
        }
        if format == s2act_trainer::rsnn::policy::ACTOR_FORMAT {
            let policy = s2act_trainer::rsnn::RsnnPolicy::load(path, sample_seed).map_err(anyhow::Error::msg)?;
            if policy.net().obs_dim != env.obs_dim() {
                bail!(
                    "{}: the actor reads {} values, {scenario} observations have {}",
                    path.display(),
                    policy.net().obs_dim,
                    env.obs_dim()
                );
            }
            return Ok(Box::new(policy));
        }
        if format == s2act_trainer::hybrid::actor::ACTOR_FORMAT {
            if sample_seed.is_some() {
                bail!("{}: a Hybrid SNN acts by winner-take-all; it has no distribution to sample", path.display());
            }
            let policy = s2act_trainer::hybrid::actor::HybridPolicy::load(path).map_err(anyhow::Error::msg)?;
            if policy.file().features.ranges.len() != env.obs_dim() {
                bail!(
                    "{}: the actor reads {} values, {scenario} observations have {}",
                    path.display(),
                    policy.file().features.ranges.len(),
                    env.obs_dim()
                );
            }
            return Ok(Box::new(policy));
        }
        bail!(
            "{}: actor format `{format}` is not one this build evaluates (expected an ONNX model, a PopSAN NIR file, \
             or an actor.json of RSNN or Hybrid SNN)",
            path.display()
        );
    }
    Ok(Box::new(FloatModel::load(path, scenario, env, sample_seed)?))
}

/// The float network behind a [`FloatModel`].
enum FloatNet {
    /// An ONNX actor's optimized graph, evaluated by `s2act_compiler::interp`.
    Graph(s2act_ir::Graph),
    /// A PopSAN actor read from its NIR file: its own spiking float model.
    PopSan(PopSanNet),
}

/// The float model: an ONNX actor evaluated by `s2act_compiler::interp`, or a PopSAN actor
/// (NIR) run by its spiking float model.
pub struct FloatModel {
    net: FloatNet,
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
    /// Loads and optimizes `path` for `env`; `sample_seed` switches to sampled actions.
    pub fn load(path: &Path, scenario: Scenario, env: &Env, sample_seed: Option<u64>) -> Result<FloatModel> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        if s2act_hdf5::nir::is_hdf5(&bytes) {
            return FloatModel::popsan(bytes, path, scenario, env, sample_seed);
        }
        let graph = s2act_compiler::import(&bytes).with_context(|| format!("importing {}", path.display()))?;
        FloatModel::from_graph(graph, path, scenario, env, sample_seed)
    }

    /// A PopSAN actor from its NIR file's `bytes`.
    fn popsan(
        bytes: Vec<u8>,
        path: &Path,
        scenario: Scenario,
        env: &Env,
        sample_seed: Option<u64>,
    ) -> Result<FloatModel> {
        let p = path.display();
        let file = s2act_hdf5::nir::read(bytes).with_context(|| format!("reading NIR file {p}"))?;
        let model = PopSanModel::from_nir(&file.graph).map_err(|e| anyhow::anyhow!("{p}: {e}"))?;
        if let Some(trained) = &model.env
            && trained != scenario.name()
        {
            bail!("{p}: the model was trained on {trained}, not {scenario}");
        }
        if model.net.obs_dim != env.obs_dim() {
            bail!("{p}: the actor reads {} values, {scenario} observations have {}", model.net.obs_dim, env.obs_dim());
        }
        let head = head_for_space(&env.action_space());
        let sampling = match sample_seed {
            None => None,
            Some(seed) => {
                let log_std = match &head {
                    Head::Continuous { .. } => model.log_std.clone().with_context(|| {
                        format!("{p}: sampling needs the log standard deviation (metadata s2act.log_std)")
                    })?,
                    Head::Categorical { .. } | Head::MultiCategorical { .. } => Vec::new(),
                };
                Some((ChaCha8Rng::seed_from_u64(seed), log_std))
            }
        };
        Ok(FloatModel {
            net: FloatNet::PopSan(model.net),
            path: path.to_path_buf(),
            head,
            clip: model.obs_clip,
            sampling,
            seconds: 0.0,
            observations: 0,
            calls: 0,
        })
    }

    /// The model of an already imported (optimized) `graph`, read from `path`, which names
    /// it in messages.
    pub fn from_graph(
        graph: s2act_ir::Graph,
        path: &Path,
        scenario: Scenario,
        env: &Env,
        sample_seed: Option<u64>,
    ) -> Result<FloatModel> {
        if let Some(trained) = graph.metadata.get("s2act.env")
            && trained != scenario.name()
        {
            bail!("{}: the model was trained on {trained}, not {scenario}", path.display());
        }
        if graph.inputs.len() != 1 {
            bail!("{}: the actor must have exactly one input, it has {}", path.display(), graph.inputs.len());
        }
        let head = head_for_space(&env.action_space());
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
                    Head::Continuous { .. } => metadata_floats(&graph, "s2act.log_std", path)?.with_context(|| {
                        format!(
                            "{}: sampling needs the log standard deviation (metadata s2act.log_std)",
                            path.display()
                        )
                    })?,
                    Head::Categorical { .. } | Head::MultiCategorical { .. } => Vec::new(),
                };
                Some((ChaCha8Rng::seed_from_u64(seed), log_std))
            }
        };
        let mut model = FloatModel {
            net: FloatNet::Graph(graph),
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
        model.act_batch(&[vec![0.0; env.obs_dim()]], &mut probe)?;
        (model.seconds, model.observations, model.calls) = (0.0, 0, 0);
        Ok(model)
    }

    /// Acts on a batch of observations (the [`Policy`] method, with this crate's errors).
    pub fn act_batch(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        let p = self.path.display();
        let rows: Vec<Vec<f32>> = match &self.clip {
            // METHOD.md §3.5: the ±10 clip of normalized observations is applied on the host.
            Some((lo, hi)) => {
                obs.iter().map(|o| o.iter().zip(lo).zip(hi).map(|((v, l), h)| v.clamp(*l, *h)).collect()).collect()
            }
            None => obs.to_vec(),
        };
        let start = Instant::now();
        let outs = match &self.net {
            FloatNet::Graph(graph) => s2act_compiler::interp::eval_rows(graph, &rows)
                .with_context(|| format!("{p}: evaluating the actor on {}-value observations", obs[0].len()))?,
            FloatNet::PopSan(net) => vec![rows.iter().map(|r| net.forward(r)).collect()],
        };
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
}

impl Policy for FloatModel {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        self.act_batch(obs, actions).map_err(PolicyError::from)
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.observations, self.calls)
    }

    fn describe(&self) -> String {
        let how = if self.sampling.is_some() { "sampled actions" } else { "greedy actions" };
        match self.net {
            FloatNet::Graph(_) => format!("float model {} (reference interpreter), {how}", self.path.display()),
            FloatNet::PopSan(_) => format!("PopSAN spiking float model {}, {how}", self.path.display()),
        }
    }
}

/// Chip costs per inference, averaged over every decision of an evaluation.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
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
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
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
    /// Without carried state: the batched simulator every call's observations run on
    /// together (built at the first call, with as many lanes as it brought, at most
    /// [`MAX_LANES`]).
    batch: Option<s2act_runtime::BatchSimulator>,
    /// The batch's last results, whose buffers the next batch reuses.
    results: Vec<s2act_runtime::Inference>,
    /// With carried state: one chip per environment, by the environment's index.
    per_env: Option<Vec<s2act_runtime::Simulator>>,
    energy: s2act_runtime::EnergyModel,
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
        let head = head_for_space(&env.action_space());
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
            batch: None,
            results: Vec::new(),
            per_env: None,
            energy,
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

    /// Keeps the spiking layers' state through each episode, one simulated chip per
    /// environment (never shared between parallel environments), reset when its
    /// environment starts an episode; the readout restarts every decision. Without it every
    /// decision starts from zero state.
    pub fn with_carry_state(mut self) -> Result<ChipProgram> {
        let options = s2act_runtime::SimOptions { carry_state: true, ..self.sim.options() };
        self.sim.set_options(options).with_context(|| format!("{}: carrying state", self.path.display()))?;
        self.per_env = Some(Vec::new());
        Ok(self)
    }

    /// Acts on a batch of observations (the [`Policy`] method, with this crate's errors).
    pub fn act_batch(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        self.act_on(None, obs, actions)
    }

    /// Acts on a batch, observation `i` on environment `envs[i]`'s chip when given (carried
    /// state), else on the shared one.
    fn act_on(&mut self, envs: Option<&[usize]>, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        let start = Instant::now();
        if envs.is_some() || obs.len() < 2 {
            let n = envs.map_or(obs.len(), |e| e.len().min(obs.len()));
            for (i, (o, action)) in obs.iter().zip(actions.iter_mut()).take(n).enumerate() {
                self.infer_for(envs.map(|e| e[i]), o, action)?;
            }
        } else {
            self.infer_batched(obs, actions)?;
        }
        self.seconds += start.elapsed().as_secs_f64();
        self.observations += obs.len() as u64;
        self.calls += 1;
        Ok(())
    }

    /// One decision, on environment `env`'s chip when state is carried (else the shared,
    /// reset one), with its costs added up.
    fn infer_for(&mut self, env: Option<usize>, o: &[f32], action: &mut [f32]) -> Result<()> {
        let t0 = Instant::now();
        let sim = match (env, &mut self.per_env) {
            (Some(i), Some(chips)) => {
                while chips.len() <= i {
                    // A fresh chip per environment: a clone starts from the template's
                    // state, which is never stepped in this mode.
                    chips.push(self.sim.clone());
                }
                &mut chips[i]
            }
            _ => &mut self.sim,
        };
        let inference = sim.infer(o).with_context(|| format!("{}: simulating an inference", self.path.display()))?;
        self.add(&inference, t0.elapsed().as_secs_f64(), action);
        Ok(())
    }

    /// A batch of decisions from zero state on the batched simulator (the same results as
    /// one at a time); each inference is charged its share of the batch's wall time.
    fn infer_batched(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<()> {
        let t0 = Instant::now();
        if self.batch.is_none() {
            let lanes = obs.len().min(MAX_LANES);
            let batch = s2act_runtime::BatchSimulator::new(self.sim.program(), lanes)
                .with_context(|| format!("loading {}", self.path.display()))?;
            self.batch = Some(batch);
        }
        let batch = self.batch.as_mut().expect("built above");
        let mut results = std::mem::take(&mut self.results);
        batch
            .infer_batch_into(obs, &mut results)
            .with_context(|| format!("{}: simulating a batch of inferences", self.path.display()))?;
        let wall = t0.elapsed().as_secs_f64() / obs.len() as f64;
        for (inference, action) in results.iter().zip(actions.iter_mut()) {
            self.add(inference, wall, action);
        }
        self.results = results;
        Ok(())
    }

    /// Writes `inference`'s action and adds its costs.
    fn add(&mut self, inference: &s2act_runtime::Inference, wall: f64, action: &mut [f32]) {
        let e = inference.energy(&self.energy);
        inference.action.write_values(action);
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
}

/// An error of [`s2act_runtime::BatchSimulator::infer_batch`] on a group of observations that
/// starts at observation `first`: a rejected observation is named by its overall position.
pub fn batch_error(e: s2act_runtime::SimError, first: usize) -> anyhow::Error {
    match e {
        s2act_runtime::SimError::InBatch { index, source } => {
            anyhow::Error::new(*source).context(format!("observation {}", first + index))
        }
        e => anyhow::Error::new(e),
    }
}

/// The most lanes a [`ChipProgram`] advances together: beyond this the lanes' state stops
/// fitting in the core's caches and throughput no longer rises.
pub const MAX_LANES: usize = 64;

impl Policy for ChipProgram {
    fn act(&mut self, obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        self.act_batch(obs, actions).map_err(PolicyError::from)
    }

    fn act_envs(&mut self, envs: &[usize], obs: &[Vec<f32>], actions: &mut [Vec<f32>]) -> Result<(), PolicyError> {
        let envs = self.per_env.is_some().then_some(envs);
        self.act_on(envs, obs, actions).map_err(PolicyError::from)
    }

    fn episode_start(&mut self, env: usize) {
        if let Some(chips) = &mut self.per_env
            && let Some(chip) = chips.get_mut(env)
        {
            chip.reset();
        }
    }

    fn inference_time(&self) -> (f64, u64, u64) {
        (self.seconds, self.observations, self.calls)
    }

    fn describe(&self) -> String {
        format!("program {} on the chip simulator, greedy actions", self.path.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use s2act_envs::Scenario;
    use s2act_runtime::synth::{self, RandomOptions};

    /// A random chip program for the 1v1 capture-the-flag environment, and the environment.
    fn chip(carry: bool) -> ChipProgram {
        let env = Scenario::Ctf1v1.config().build(0).unwrap();
        let head = head_for_space(&env.action_space());
        let opts = RandomOptions::mlp(env.obs_dim(), &[24, 24], head.n_outputs());
        let program = synth::build(&synth::random_network(3, &opts)).unwrap();
        let c =
            ChipProgram::new(&program, Path::new("random.json"), &env, s2act_runtime::Profile::SanaFe, None).unwrap();
        if carry { c.with_carry_state().unwrap() } else { c }
    }

    fn observations(n: usize, seed: u64) -> Vec<Vec<f32>> {
        let width = Scenario::Ctf1v1.config().build(0).unwrap().obs_dim();
        synth::random_observations(seed, n, width)
    }

    fn act(c: &mut ChipProgram, env: usize, o: &[f32]) -> Vec<f32> {
        let mut a = vec![vec![0.0f32; 1]];
        c.act_envs(&[env], std::slice::from_ref(&o.to_vec()), &mut a).unwrap();
        a.remove(0)
    }

    /// A batch of decisions (the batched simulator) gives the actions and chip costs of the
    /// same decisions taken one at a time (the reference simulator).
    #[test]
    fn a_batch_of_decisions_equals_the_same_decisions_one_at_a_time() {
        let xs = observations(70, 3);
        let (mut batched, mut single) = (chip(false), chip(false));
        let mut actions = vec![vec![0.0f32; 1]; xs.len()];
        batched.act(&xs, &mut actions).unwrap();
        assert!(batched.batch.as_ref().is_some_and(|b| b.lanes() == MAX_LANES), "70 observations use 64 lanes");
        for (x, a) in xs.iter().zip(&actions) {
            let mut one = vec![vec![0.0f32; 1]];
            single.act(std::slice::from_ref(x), &mut one).unwrap();
            assert_eq!(&one[0], a);
        }
        assert!(single.batch.is_none(), "one observation at a time stays on the reference path");
        let (b, s) = (batched.chip_stats(), single.chip_stats());
        assert_eq!((b.inferences, b.overflow_events), (s.inferences, s.overflow_events));
        assert_eq!((b.spikes, b.synaptic_ops, b.chip_time_s), (s.spikes, s.synaptic_ops, s.chip_time_s));
        assert_eq!((b.energy_j.dynamic, b.energy_j.r#static), (s.energy_j.dynamic, s.energy_j.r#static));
        assert!(b.spikes > 0.0, "a comparison without spikes proves little");
    }

    /// Two environments interleaved on one policy act as each would on a policy of its own:
    /// carried state is kept per environment, never shared; an episode start clears it.
    #[test]
    fn carried_state_is_kept_per_environment_and_cleared_at_episode_start() {
        let (xs, ys) = (observations(30, 1), observations(30, 2));
        let mut both = chip(true);
        let (mut alone_x, mut alone_y) = (chip(true), chip(true));
        let mut reset_each = chip(false);
        let (mut differs_from_reset, mut n) = (0, 0);
        for (x, y) in xs.iter().zip(&ys) {
            let (ax, ay) = (act(&mut both, 0, x), act(&mut both, 1, y));
            assert_eq!(ax, act(&mut alone_x, 0, x));
            assert_eq!(ay, act(&mut alone_y, 0, y));
            differs_from_reset += usize::from(ax != act(&mut reset_each, 0, x));
            n += 1;
        }
        assert!(differs_from_reset > 0, "carried state changes some of {n} decisions");
        both.episode_start(0);
        let mut fresh = chip(true);
        for x in &xs[..5] {
            assert_eq!(act(&mut both, 0, x), act(&mut fresh, 0, x), "an episode start clears the state");
        }
    }
}
