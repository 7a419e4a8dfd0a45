//! The sweep spec (`SPEC.toml`) and the plan it resolves to: which scenarios, seeds, methods,
//! T values, input encodings and training overrides, checked once with errors that name the
//! file and the key. `s2act reproduce` builds the same [`Plan`] from its options (the
//! built-in spec), so both commands expand, run and report it the same way.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use s2act_compiler::quantize::InputEncoding;
use s2act_envs::Scenario;
use s2act_ir::program::BOARD_NAMES;
use s2act_runtime::Profile;
use s2act_trainer::config::{ConfigPatch, Method, TrainConfig};
use serde::Deserialize;

use crate::cmd::reproduce::Settings;

/// The chip rows' encodings in table order: the default (host spike input) first.
pub const TABLE_ORDER: [InputEncoding; 3] = [InputEncoding::Spike, InputEncoding::Bias, InputEncoding::Rate];

/// `SPEC.toml` as written; every key but `scenarios` and `seeds` has a default.
#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SpecFile {
    scenarios: Vec<String>,
    seeds: Vec<u64>,
    #[serde(default = "default_methods")]
    methods: Vec<String>,
    #[serde(default = "default_timesteps")]
    timesteps: u32,
    #[serde(default)]
    sweep: Vec<u32>,
    #[serde(default = "default_encodings")]
    encodings: Vec<String>,
    #[serde(default = "default_episodes")]
    episodes: u64,
    sweep_episodes: Option<u64>,
    #[serde(default = "default_eval_seed")]
    eval_seed: u64,
    #[serde(default = "default_profile")]
    profile: String,
    #[serde(default = "default_board")]
    board: String,
    #[serde(default)]
    train: ConfigPatch,
}

fn default_methods() -> Vec<String> {
    vec!["s2act".into()]
}
fn default_timesteps() -> u32 {
    64
}
fn default_encodings() -> Vec<String> {
    TABLE_ORDER.iter().map(|e| e.name().to_string()).collect()
}
fn default_episodes() -> u64 {
    1000
}
fn default_eval_seed() -> u64 {
    100
}
fn default_profile() -> String {
    "sana-fe".into()
}
fn default_board() -> String {
    "kapoho-bay".into()
}

/// Where the settings came from, so an error names the command-line option or the spec key.
#[derive(Clone, Copy)]
pub enum Origin<'a> {
    /// `s2act reproduce`'s options (`--seeds`).
    Options,
    /// A spec file (`smoke.toml: `seeds``).
    Spec(&'a Path),
}

impl Origin<'_> {
    /// How the setting `key` is named in an error.
    fn key(self, key: &str) -> String {
        match self {
            Origin::Options => format!("--{}", key.replace('_', "-")),
            Origin::Spec(path) => format!("{}: `{key}`", path.display()),
        }
    }
}

/// A resolved sweep: the report's settings, and what expanding it into tasks needs.
#[derive(Clone, Debug)]
pub struct Plan {
    /// The settings, as `report.json` records them.
    pub settings: Settings,
    /// The scenarios, in order.
    pub scenarios: Vec<Scenario>,
    /// The methods, in table order (S2Act first).
    pub methods: Vec<Method>,
    /// The encodings of the chip rows, in table order.
    pub encodings: Vec<InputEncoding>,
    /// Training overrides over each scenario's reported configuration (never `env` or `seed`:
    /// the grid sets those).
    pub train: ConfigPatch,
}

impl Plan {
    /// Reads and checks `SPEC.toml`.
    pub fn from_spec(path: &Path) -> Result<Plan> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading the sweep spec {}", path.display()))?;
        let spec: SpecFile = toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
        let origin = Origin::Spec(path);
        let methods = spec
            .methods
            .iter()
            .map(|m| {
                Method::from_name(m).with_context(|| {
                    let names: Vec<&str> = Method::ALL.iter().map(|m| m.name()).collect();
                    format!("{}: unknown method `{m}` (the methods are: {})", origin.key("methods"), names.join(", "))
                })
            })
            .collect::<Result<Vec<_>>>()?;
        let scenarios = spec
            .scenarios
            .iter()
            .map(|s| s.parse::<Scenario>().map_err(|e| anyhow::anyhow!("{}: {e}", origin.key("scenarios"))))
            .collect::<Result<Vec<_>>>()?;
        let encodings = spec
            .encodings
            .iter()
            .map(|s| s.parse::<InputEncoding>().map_err(|e| anyhow::anyhow!("{}: {e}", origin.key("encodings"))))
            .collect::<Result<Vec<_>>>()?;
        let profile = Profile::parse(&spec.profile).with_context(|| {
            format!("{}: unknown profile `{}` (expected davies2018 or sana-fe)", origin.key("profile"), spec.profile)
        })?;
        let fields = Fields {
            scenarios,
            methods,
            seeds: spec.seeds,
            encodings,
            timesteps: spec.timesteps,
            sweep: spec.sweep,
            episodes: spec.episodes,
            sweep_episodes: spec.sweep_episodes.unwrap_or(spec.episodes),
            eval_seed: spec.eval_seed,
            profile,
            board: spec.board,
            train: spec.train,
            quick: false,
            spec: Some(path.to_path_buf()),
        };
        fields.check(origin)
    }
}

/// Every setting of a plan before it is checked, from a spec or from `reproduce`'s options.
pub struct Fields {
    /// Scenarios.
    pub scenarios: Vec<Scenario>,
    /// Methods (S2Act, whose rows are the table's reference, and any baselines).
    pub methods: Vec<Method>,
    /// Training seeds.
    pub seeds: Vec<u64>,
    /// Chip-row encodings, in any order.
    pub encodings: Vec<InputEncoding>,
    /// T of the table's chip rows.
    pub timesteps: u32,
    /// T values of the sweep.
    pub sweep: Vec<u32>,
    /// Evaluation episodes per policy.
    pub episodes: u64,
    /// Episodes per sweep point.
    pub sweep_episodes: u64,
    /// Seed of the evaluation environments.
    pub eval_seed: u64,
    /// Energy profile.
    pub profile: Profile,
    /// Board name.
    pub board: String,
    /// Training overrides.
    pub train: ConfigPatch,
    /// Whether this is `reproduce --quick`.
    pub quick: bool,
    /// The spec file, if any.
    pub spec: Option<PathBuf>,
}

/// Fails, naming `key` and the first repeated value, when `values` lists one twice.
fn unique<T: PartialEq + std::fmt::Debug>(values: &[T], key: &str, what: &str) -> Result<()> {
    if let Some((_, v)) = values.iter().enumerate().find(|(i, v)| values[..*i].contains(v)) {
        bail!("{key} lists {what} twice: {v:?} (in {values:?})");
    }
    Ok(())
}

impl Fields {
    /// Checks every setting, naming the option or key at fault.
    pub fn check(self, origin: Origin<'_>) -> Result<Plan> {
        let key = |k: &str| origin.key(k);
        if self.scenarios.is_empty() {
            bail!("{} is empty: name at least one scenario (ctf-1v1, ctf-2v2, parking)", key("scenarios"));
        }
        unique(&self.scenarios, &key("scenarios"), "a scenario")?;
        if !self.methods.contains(&Method::S2act) {
            bail!(
                "{} must include s2act: its rows are the table's reference (give [\"s2act\", …] with the baselines)",
                key("methods")
            );
        }
        unique(&self.methods, &key("methods"), "a method")?;
        if self.seeds.is_empty() {
            bail!("{} is empty: name at least one training seed", key("seeds"));
        }
        unique(&self.seeds, &key("seeds"), "a seed")?;
        if self.encodings.is_empty() {
            bail!("{} is empty: name at least one input encoding (spike, bias, rate)", key("encodings"));
        }
        unique(&self.encodings, &key("encodings"), "an encoding")?;
        if !(1..=65536).contains(&self.timesteps) {
            bail!("{}: T = {} is not a window length (1 to 65536)", key("timesteps"), self.timesteps);
        }
        if let Some(t) = self.sweep.iter().find(|&&t| !(1..=65536).contains(&t)) {
            bail!("{}: T = {t} is not a window length (1 to 65536)", key("sweep"));
        }
        for (k, n) in [("episodes", self.episodes), ("sweep_episodes", self.sweep_episodes)] {
            if n == 0 {
                bail!("{}: 0 episodes evaluate nothing (at least 1)", key(k));
            }
        }
        if !BOARD_NAMES.contains(&self.board.as_str()) {
            bail!("{}: unknown board `{}` (expected one of {})", key("board"), self.board, BOARD_NAMES.join(", "));
        }
        if self.train.env.is_some() || self.train.seed.is_some() {
            bail!(
                "{}: `env` and `seed` are set by the grid (`scenarios`, `seeds`), not by the overrides",
                key("train")
            );
        }
        // Resolving every scenario's configuration now reports a bad override before any
        // task runs.
        for &scenario in &self.scenarios {
            for &method in &self.methods {
                let patch = ConfigPatch { seed: Some(self.seeds[0]), method: Some(method), ..self.train.clone() };
                TrainConfig::reported(scenario)
                    .merge(patch)
                    .resolve()
                    .with_context(|| format!("{} for {scenario}, method {}", key("train"), method.name()))?;
            }
        }
        // Table order: S2Act first, then the baselines as METHOD.md lists them.
        let methods: Vec<Method> = Method::ALL.into_iter().filter(|m| self.methods.contains(m)).collect();
        let encodings: Vec<InputEncoding> = TABLE_ORDER.into_iter().filter(|e| self.encodings.contains(e)).collect();
        let settings = Settings {
            scenarios: self.scenarios.iter().map(|s| s.name()).collect(),
            methods: methods.iter().map(|m| m.name()).collect(),
            seeds: self.seeds,
            steps: self.train.total_timesteps,
            episodes: self.episodes,
            eval_seed: self.eval_seed,
            timesteps: self.timesteps,
            sweep: self.sweep,
            sweep_episodes: self.sweep_episodes,
            profile: self.profile.name(),
            board: self.board,
            quick: self.quick,
            encodings: encodings.iter().map(|e| e.name()).collect(),
            train: ConfigPatch { total_timesteps: None, ..self.train.clone() },
            spec: self.spec,
        };
        Ok(Plan { settings, scenarios: self.scenarios, methods, encodings, train: self.train })
    }
}

impl Plan {
    /// The training configuration of one S2Act run of the grid.
    pub fn train_config(&self, scenario: Scenario, seed: u64) -> Result<TrainConfig> {
        self.method_config(Method::S2act, scenario, seed)
    }

    /// The training configuration of one run of `method`: the scenario's reported
    /// configuration (the same PPO settings for every method, METHOD.md §6) with the
    /// overrides.
    pub fn method_config(&self, method: Method, scenario: Scenario, seed: u64) -> Result<TrainConfig> {
        let patch = ConfigPatch { seed: Some(seed), method: Some(method), ..self.train.clone() };
        Ok(TrainConfig::reported(scenario).merge(patch).resolve()?)
    }

    /// The energy profile.
    pub fn profile(&self) -> Profile {
        Profile::parse(self.settings.profile).expect("checked when the plan was made")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec(text: &str) -> Result<Plan> {
        let dir = std::env::temp_dir().join(format!("s2act-spec-{}-{}", std::process::id(), text.len()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("grid.toml");
        std::fs::write(&path, text).unwrap();
        let plan = Plan::from_spec(&path);
        std::fs::remove_dir_all(&dir).unwrap();
        plan
    }

    fn error(text: &str) -> String {
        format!("{:#}", spec(text).expect_err("an invalid spec"))
    }

    #[test]
    fn a_spec_resolves_with_defaults_and_overrides() {
        let plan = spec(
            "scenarios = [\"parking\", \"ctf-1v1\"]\nseeds = [2, 1]\nsweep = [16, 64]\nencodings = [\"rate\", \"spike\"]\n\
             [train]\ntotal_timesteps = 4096\nlearning_rate = 0.001\n",
        )
        .unwrap();
        assert_eq!(plan.settings.scenarios, ["parking", "ctf-1v1"]);
        assert_eq!(plan.settings.seeds, [2, 1]);
        assert_eq!(plan.settings.steps, Some(4096));
        assert_eq!(plan.settings.episodes, 1000);
        assert_eq!(plan.settings.sweep_episodes, 1000);
        assert_eq!(plan.encodings, [InputEncoding::Spike, InputEncoding::Rate], "table order");
        let config = plan.train_config(Scenario::Parking, 2).unwrap();
        assert_eq!((config.seed, config.total_timesteps, config.learning_rate), (2, 4096, 0.001));
    }

    #[test]
    fn the_shipped_specs_resolve() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../sweeps");
        let smoke = Plan::from_spec(&dir.join("smoke.toml")).unwrap();
        assert_eq!((smoke.settings.scenarios.len(), smoke.settings.seeds.len()), (2, 2));
        let baselines = Plan::from_spec(&dir.join("baselines.toml")).unwrap();
        assert_eq!(baselines.settings.methods, ["s2act", "ann", "popsan", "rsnn", "hybrid-snn"]);
        assert_eq!((baselines.settings.scenarios.len(), baselines.settings.seeds), (3, vec![1, 2, 3]));
        // The reported configurations' step budgets, not an override.
        assert_eq!(baselines.settings.steps, None);
        assert!(baselines.settings.sweep.is_empty());
    }

    #[test]
    fn bad_specs_name_the_file_and_the_key() {
        let base = "scenarios = [\"ctf-1v1\"]\nseeds = [1]\n";
        let e = error(&format!("{base}methods = [\"s2act\", \"ann-ppo\"]\n"));
        assert!(e.contains("grid.toml: `methods`: unknown method `ann-ppo`"), "{e}");
        let e = error(&format!("{base}methods = [\"popsan\"]\n"));
        assert!(e.contains("must include s2act"), "{e}");
        let e = error(&format!("{base}encodings = [\"morse\"]\n"));
        assert!(e.contains("`encodings`: unknown input encoding `morse`"), "{e}");
        let e = error("scenarios = [\"ctf-1v1\"]\nseeds = [1, 1]\n");
        assert!(e.contains("`seeds` lists a seed twice"), "{e}");
        let e = error(&format!("{base}sweep = [8, 0]\n"));
        assert!(e.contains("`sweep`: T = 0"), "{e}");
        let e = error(&format!("{base}[train]\nseed = 3\n"));
        assert!(e.contains("`train`: `env` and `seed` are set by the grid"), "{e}");
        let e = error(&format!("{base}[train]\nlearning_rat = 3\n"));
        assert!(e.contains("grid.toml") && e.contains("learning_rat"), "{e}");
        let e = error(&format!("{base}episode = 3\n"));
        assert!(e.contains("grid.toml") && e.contains("episode"), "{e}");
        let e = error("seeds = [1]\n");
        assert!(e.contains("scenarios"), "{e}");
        let e = error(&format!("{base}board = \"loihi9\"\n"));
        assert!(e.contains("`board`: unknown board `loihi9`"), "{e}");
    }
}
