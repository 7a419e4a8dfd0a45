//! The S2Act environments: capture-the-flag ([`ctf`]) and parking ([`parking`]), exact ports
//! of gym-multigrid 1.0.0 and highway-env 1.12.1 (`shared/docs/ENVS.md`), behind one
//! interface ([`Env`], [`Scenario`]) and a vectorized runner for the trainer ([`vec`](mod@vec)).
//!
//! Every random draw comes from a [`draw::DrawSource`]: seeded for training, or a recorded
//! Python trace for the replay tests.

pub mod ctf;
pub mod draw;
pub mod eval;
pub mod parking;
pub mod policy;
pub mod render;
pub mod vec;

use std::fmt;
use std::str::FromStr;

use ctf::{CtfConfig, CtfConfigError, CtfEnv};
use draw::DrawSource;
use parking::{ParkingConfig, ParkingConfigError, ParkingEnv};

/// A grid cell `(x, y)`: x is the column of the map file, y its row (ENVS.md §1.2).
#[derive(Clone, Copy, PartialEq, Eq, Hash, Default, serde::Serialize, serde::Deserialize)]
pub struct Cell {
    /// Column.
    pub x: i32,
    /// Row.
    pub y: i32,
}

impl Cell {
    /// The cell `(x, y)`.
    #[inline]
    pub const fn new(x: i32, y: i32) -> Cell {
        Cell { x, y }
    }

    /// Squared Euclidean distance.
    #[inline]
    pub fn dist2(self, other: Cell) -> i32 {
        let (dx, dy) = (self.x - other.x, self.y - other.y);
        dx * dx + dy * dy
    }
}

impl fmt::Debug for Cell {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "({}, {})", self.x, self.y)
    }
}

/// How an episode ended; exactly one per episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Outcome {
    /// CtF: a blue agent reached the red flag (wins over everything else in the same step).
    FlagCapture,
    /// CtF: a red agent reached the blue flag.
    LostFlag,
    /// CtF: every blue agent is defeated.
    Defeated,
    /// CtF with `end_on_all_red_defeated`: every red agent is defeated.
    RedDefeated,
    /// Parking: the ego vehicle reached the goal.
    Success,
    /// Parking: the ego vehicle collided with the moving vehicle.
    Crash,
    /// Parking: the ego vehicle hit a wall.
    Wall,
    /// The step limit was reached first.
    TimeUp,
}

impl Outcome {
    /// Every outcome.
    pub const ALL: [Outcome; 8] = [
        Outcome::FlagCapture,
        Outcome::LostFlag,
        Outcome::Defeated,
        Outcome::RedDefeated,
        Outcome::Success,
        Outcome::Crash,
        Outcome::Wall,
        Outcome::TimeUp,
    ];

    /// The snake_case name used in JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Outcome::FlagCapture => "flag_capture",
            Outcome::LostFlag => "lost_flag",
            Outcome::Defeated => "defeated",
            Outcome::RedDefeated => "red_defeated",
            Outcome::Success => "success",
            Outcome::Crash => "crash",
            Outcome::Wall => "wall",
            Outcome::TimeUp => "time_up",
        }
    }
}

impl fmt::Display for Outcome {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// The shape of an environment's action.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ActionSpace {
    /// Independent categorical choices, one per entry, with that many options
    /// (`[5]` for ctf-1v1, `[5, 5]` for ctf-2v2: blue 0 first). The action slice holds the
    /// chosen indices as floats.
    Discrete(Vec<usize>),
    /// `n` floats in [-1, 1] (parking: acceleration, steering); values outside are clipped.
    Continuous(usize),
}

impl ActionSpace {
    /// Number of floats in one action.
    pub fn dim(&self) -> usize {
        match self {
            ActionSpace::Discrete(v) => v.len(),
            ActionSpace::Continuous(n) => *n,
        }
    }

    /// Number of policy outputs: logits for discrete spaces, means for continuous ones.
    pub fn n_outputs(&self) -> usize {
        match self {
            ActionSpace::Discrete(v) => v.iter().sum(),
            ActionSpace::Continuous(n) => *n,
        }
    }
}

/// The names of an observation's values, for model metadata.
#[derive(Clone, Debug, PartialEq, Eq, serde::Serialize)]
pub struct ObsLayout {
    /// One name per value, e.g. `blue0.x`, `ego.cos_h`.
    pub names: Vec<String>,
    /// How the values are scaled, in words.
    pub description: String,
}

/// Bad input to `step` (or `reset_to`): an action the environment cannot take.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// Wrong number of values.
    #[error("expected {expected} action values, got {found}")]
    WrongLength {
        /// Values the environment takes.
        expected: usize,
        /// Values given.
        found: usize,
    },
    /// A discrete action out of its range.
    #[error(
        "action {index}: {value} is out of range; expected an integer in 0..5 (0 stay, 1 left, 2 down, 3 right, 4 up)"
    )]
    OutOfRange {
        /// Which action value.
        index: usize,
        /// The value given.
        value: f32,
    },
    /// A continuous action that is NaN or infinite.
    #[error("action {index}: {value} is not a finite number")]
    NotFinite {
        /// Which action value.
        index: usize,
        /// The value given.
        value: f32,
    },
    /// `step` after the episode ended, without a reset.
    #[error("the episode is over; call reset before stepping again")]
    EpisodeOver,
    /// An impossible state given to `reset_to`.
    #[error("invalid state: {0}")]
    BadState(String),
}

/// Bad input: an environment that cannot be built.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum EnvError {
    /// Capture-the-flag configuration or map problem.
    #[error(transparent)]
    Ctf(#[from] CtfConfigError),
    /// Parking configuration problem.
    #[error(transparent)]
    Parking(#[from] ParkingConfigError),
    /// An unknown scenario name.
    #[error("unknown environment `{0}`; valid names: ctf-1v1, ctf-2v2, parking")]
    UnknownScenario(String),
}

/// The result of one step of any environment.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Step {
    /// Reward of the step.
    pub reward: f64,
    /// The episode ended by a game event (gymnasium `terminated`).
    pub terminated: bool,
    /// The episode hit its step limit (gymnasium `truncated`; both can be true).
    pub truncated: bool,
    /// How the episode ended, when it did.
    pub outcome: Option<Outcome>,
}

/// The scenarios by name.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Scenario {
    /// `ctf-1v1`: one blue agent against a random-walk enemy.
    #[serde(rename = "ctf-1v1")]
    Ctf1v1,
    /// `ctf-2v2`: two blue agents (centralized control) against two patrol enemies.
    #[serde(rename = "ctf-2v2")]
    Ctf2v2,
    /// `parking`: highway-env `parking-v0` plus the moving second vehicle.
    #[serde(rename = "parking")]
    Parking,
}

impl Scenario {
    /// Every scenario.
    pub const ALL: [Scenario; 3] = [Scenario::Ctf1v1, Scenario::Ctf2v2, Scenario::Parking];

    /// The kebab-case name.
    pub fn name(self) -> &'static str {
        match self {
            Scenario::Ctf1v1 => "ctf-1v1",
            Scenario::Ctf2v2 => "ctf-2v2",
            Scenario::Parking => "parking",
        }
    }

    /// The scenario's default configuration.
    pub fn config(self) -> EnvConfig {
        match self {
            Scenario::Ctf1v1 => EnvConfig::Ctf(CtfConfig::one_vs_one()),
            Scenario::Ctf2v2 => EnvConfig::Ctf(CtfConfig::two_vs_two()),
            Scenario::Parking => EnvConfig::Parking(ParkingConfig::default()),
        }
    }
}

impl fmt::Display for Scenario {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Scenario {
    type Err = EnvError;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Scenario::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| EnvError::UnknownScenario(s.to_string()))
    }
}

/// A configuration of either environment.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EnvConfig {
    /// Capture-the-flag.
    Ctf(CtfConfig),
    /// Parking.
    Parking(ParkingConfig),
}

impl EnvConfig {
    /// Every outcome an episode of this configuration can end in, in report order.
    pub fn possible_outcomes(&self) -> Vec<Outcome> {
        match self {
            EnvConfig::Ctf(c) => {
                let mut v = vec![Outcome::FlagCapture, Outcome::LostFlag, Outcome::Defeated, Outcome::TimeUp];
                if c.end_on_all_red_defeated {
                    v.push(Outcome::RedDefeated);
                }
                v
            }
            EnvConfig::Parking(_) => vec![Outcome::Success, Outcome::Crash, Outcome::Wall, Outcome::TimeUp],
        }
    }

    /// The outcome that counts as success.
    pub fn success_outcome(&self) -> Outcome {
        match self {
            EnvConfig::Ctf(_) => Outcome::FlagCapture,
            EnvConfig::Parking(_) => Outcome::Success,
        }
    }

    /// Builds the environment with a seeded generator.
    pub fn build(&self, seed: u64) -> Result<Env, EnvError> {
        Ok(match self {
            EnvConfig::Ctf(c) => Env::Ctf(Box::new(CtfEnv::new(c.clone(), seed)?)),
            EnvConfig::Parking(c) => Env::Parking(Box::new(ParkingEnv::new(c.clone(), seed)?)),
        })
    }
}

/// Any environment, with seeded draws: the common interface the trainer and the CLI use.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub enum Env<D: DrawSource = draw::SeededDraws> {
    /// Capture-the-flag.
    Ctf(Box<CtfEnv<D>>),
    /// Parking.
    Parking(Box<ParkingEnv<D>>),
}

impl<D: DrawSource> Env<D> {
    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        match self {
            Env::Ctf(e) => e.obs_dim(),
            Env::Parking(e) => e.obs_dim(),
        }
    }

    /// The action space.
    pub fn action_space(&self) -> ActionSpace {
        match self {
            Env::Ctf(e) => ActionSpace::Discrete(vec![5; e.num_blue()]),
            Env::Parking(_) => ActionSpace::Continuous(2),
        }
    }

    /// The names of the observation values.
    pub fn obs_layout(&self) -> ObsLayout {
        match self {
            Env::Ctf(e) => e.obs_layout(),
            Env::Parking(e) => e.obs_layout(),
        }
    }

    /// Starts an episode and writes its first observation into `obs` (length `obs_dim`).
    pub fn reset(&mut self, obs: &mut [f32]) {
        match self {
            Env::Ctf(e) => e.reset(obs),
            Env::Parking(e) => e.reset(obs),
        }
    }

    /// Checks an action without stepping.
    pub fn check_action(&self, action: &[f32]) -> Result<(), ActionError> {
        match self {
            Env::Ctf(e) => {
                let mut parsed = [ctf::Action::Stay; 64];
                e.parse_actions(action, &mut parsed[..e.num_blue()])
            }
            Env::Parking(_) => match action {
                [a, b] => match [*a, *b].iter().position(|v| !v.is_finite()) {
                    Some(index) => Err(ActionError::NotFinite { index, value: action[index] }),
                    None => Ok(()),
                },
                _ => Err(ActionError::WrongLength { expected: 2, found: action.len() }),
            },
        }
    }

    /// One step; `action` has `action_space().dim()` values (discrete choices as floats).
    pub fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<Step, ActionError> {
        match self {
            Env::Ctf(e) => {
                let mut parsed = [ctf::Action::Stay; 64];
                let n = e.num_blue();
                e.parse_actions(action, &mut parsed[..n])?;
                let s = e.step(&parsed[..n], obs)?;
                Ok(Step { reward: s.reward, terminated: s.terminated, truncated: s.truncated, outcome: s.outcome })
            }
            Env::Parking(e) => {
                let s = e.step(action, obs)?;
                Ok(Step { reward: s.reward, terminated: s.terminated, truncated: s.truncated, outcome: s.outcome })
            }
        }
    }
}
