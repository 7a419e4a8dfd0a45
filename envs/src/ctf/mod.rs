//! Capture-the-flag (ENVS.md §1): M blue agents, controlled by the learner, against N red
//! agents driven by a scripted [`enemy`] policy, on a grid [`map`].
//!
//! The default behavior is gym-multigrid 1.0.0's (the wheel): `Ctf1v1Env` rules when there
//! is one agent per team, `CtFMvNEnv` rules otherwise, except that agent status is reset on
//! every reset (the wheel's 2v2 bug, §1.14). Every documented variant is a [`CtfConfig`]
//! field. One step follows §1.7 / §1.16 literally, including the order of the random draws,
//! so recorded traces of the original replay exactly through a
//! [`ReplayDraws`](crate::draw::ReplayDraws) source.
//!
//! Where the original crashes or is silent, this port decides, and says so:
//! * a map with a second flag, or with agent codes 2 and 3, is rejected (the original takes
//!   the first flag, and treats agent cells as no territory); non-square maps work, with
//!   bounds `x < columns`, `y < rows` (the original only works on square maps);
//! * in 1v1 a lost battle marks blue defeated (the original only ends the episode), so the
//!   compact observation's `blue0.alive` is 0 in that terminal observation;
//! * with `obstacle_penalty_ratio != 0` in 1v1, blue entering an obstacle is penalized and
//!   defeated (the original's check raises a numpy error once blue has moved);
//! * a patrol agent with no border or no target candidates targets its own cell, and the
//!   obstacle-aware A* stays put when no path exists (the original raises in both cases);
//! * `step` after the episode ended is an error (gymnasium leaves it undefined);
//! * `observation_scaling` is not a parameter: it only changes the original's declared
//!   bounds, never the values.

pub mod astar;
pub mod enemy;
pub mod map;

use std::path::PathBuf;

use crate::draw::{ChoiceItems, DrawSource, SeededDraws};
use crate::{ActionError, Cell, ObsLayout, Outcome};

use enemy::{AStarMode, Enemy, EnemyKind, EnemyView};
use map::{CellKind, CtfMap, MapError};

/// `CtfActions`: the index is the action number; the displacement is added to `(x, y)`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum Action {
    /// 0: `(0, 0)`.
    Stay,
    /// 1: `(0, -1)` (y decreases; "up" on the rendered image).
    Left,
    /// 2: `(-1, 0)` (x decreases).
    Down,
    /// 3: `(0, +1)` (y increases).
    Right,
    /// 4: `(+1, 0)` (x increases).
    Up,
}

impl Action {
    /// All actions in index order.
    pub const ALL: [Action; 5] = [Action::Stay, Action::Left, Action::Down, Action::Right, Action::Up];

    /// The action with number `i`, if `i < 5`.
    #[inline]
    pub fn from_index(i: usize) -> Option<Action> {
        Action::ALL.get(i).copied()
    }

    /// The action number.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The displacement `(dx, dy)`.
    #[inline]
    pub fn delta(self) -> (i32, i32) {
        match self {
            Action::Stay => (0, 0),
            Action::Left => (0, -1),
            Action::Down => (-1, 0),
            Action::Right => (0, 1),
            Action::Up => (1, 0),
        }
    }

    /// `dir_to_action`: the action that moves from `from` to the neighbor `to` (stay when
    /// `to` is not a neighbor).
    #[inline]
    pub fn toward(from: Cell, to: Cell) -> Action {
        match (to.x - from.x, to.y - from.y) {
            (0, -1) => Action::Left,
            (-1, 0) => Action::Down,
            (0, 1) => Action::Right,
            (1, 0) => Action::Up,
            _ => Action::Stay,
        }
    }
}

/// The order in which agents move within a step (one agent per team only).
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum MoveOrder {
    /// The wheel's 1v1: blue first, then red. With more agents the order is always shuffled.
    Wheel,
    /// Dev 7458ebc: a fresh shuffle of all agents every step.
    Shuffled,
}

/// The combat rule.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Combat {
    /// gym-multigrid: pairwise battles within `battle_range`, odds set by territory (§1.8).
    Territory,
    /// gym-cap's stochastic attack with nearby allies and enemies (§1.18).
    NearbyCount,
}

/// The observation the environment writes.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CtfObservation {
    /// Positions normalized to [0, 1] and alive flags: 3 (nb + nr) values (§1.11).
    Compact,
    /// gym-multigrid's exact integer layout (209 values in 1v1, 216 in 2v2).
    Flattened,
}

/// Every constructor parameter of the original and every documented variant (§1.14).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CtfConfig {
    /// A map file in the `board.txt` format; `None` is the embedded `board.txt`.
    pub map_path: Option<PathBuf>,
    /// Number of blue (learning) agents.
    pub num_blue: usize,
    /// Number of red (scripted) agents.
    pub num_red: usize,
    /// The red policy.
    pub enemy: EnemyKind,
    /// Probability that a destination policy takes its optimal step (wheel `randomness`).
    pub enemy_p_optimal: f64,
    /// The destination policies' A*.
    pub astar: AStarMode,
    /// Whether fight / patrol-fight also target defeated blue agents (wheel: yes).
    pub target_dead_agents: bool,
    /// Battle distance (Euclidean).
    pub battle_range: f64,
    /// Territory advantage in battles (wheel `randomness`, dev `territory_adv_rate`).
    pub randomness: f64,
    /// Reward for capturing the red flag (and penalty for losing the blue one).
    pub flag_reward: f64,
    /// Battle reward as a fraction of `flag_reward`.
    pub battle_reward_ratio: f64,
    /// Obstacle penalty as a fraction of `flag_reward`; non-zero makes obstacles enterable.
    pub obstacle_penalty_ratio: f64,
    /// Step penalty as a fraction of `flag_reward`.
    pub step_penalty_ratio: f64,
    /// Truncation step.
    pub max_steps: u32,
    /// Move order with one agent per team.
    pub move_order: MoveOrder,
    /// With several blue agents, multiply the step penalty by their number (wheel: yes).
    pub step_penalty_per_blue_agent: bool,
    /// Reset defeated agents on reset (wheel MvN: no, a bug; s2act: yes).
    pub reset_agent_status: bool,
    /// Combat rule.
    pub combat: Combat,
    /// `nearby_count` combat: attack range (gym-cap `UGV_A_RANGE`).
    pub attack_range: f64,
    /// `nearby_count` combat: home-territory bias (gym-cap `STOCH_ATTACK_BIAS`).
    pub attack_bias: f64,
    /// End the episode when every red agent is defeated (outcome `red_defeated`).
    pub end_on_all_red_defeated: bool,
    /// Observation layout.
    pub observation: CtfObservation,
    /// Append `step_count / max_steps` to the observation.
    pub include_time: bool,
}

impl Default for CtfConfig {
    fn default() -> Self {
        CtfConfig::one_vs_one()
    }
}

impl CtfConfig {
    /// Scenario `ctf-1v1`: one blue agent against a random-walk enemy, wheel rules.
    pub fn one_vs_one() -> Self {
        CtfConfig {
            map_path: None,
            num_blue: 1,
            num_red: 1,
            enemy: EnemyKind::RandomWalk,
            enemy_p_optimal: 0.75,
            astar: AStarMode::Wheel,
            target_dead_agents: true,
            battle_range: 1.0,
            randomness: 0.75,
            flag_reward: 1.0,
            battle_reward_ratio: 0.25,
            obstacle_penalty_ratio: 0.0,
            step_penalty_ratio: 0.01,
            max_steps: 100,
            move_order: MoveOrder::Wheel,
            step_penalty_per_blue_agent: true,
            reset_agent_status: true,
            combat: Combat::Territory,
            attack_range: 2.0,
            attack_bias: 1.0,
            end_on_all_red_defeated: false,
            observation: CtfObservation::Compact,
            include_time: false,
        }
    }

    /// Scenario `ctf-2v2`: two blue agents against two patrol enemies, wheel rules.
    pub fn two_vs_two() -> Self {
        CtfConfig { num_blue: 2, num_red: 2, enemy: EnemyKind::Patrol, ..CtfConfig::one_vs_one() }
    }

    /// The paper text's variant (§1.18): gym-cap combat, and defeating every red agent wins.
    pub fn paper_text(self) -> Self {
        CtfConfig { combat: Combat::NearbyCount, end_on_all_red_defeated: true, ..self }
    }

    /// Whether the wheel's `Ctf1v1Env` rules apply (one agent per team).
    pub fn is_one_vs_one(&self) -> bool {
        self.num_blue == 1 && self.num_red == 1
    }
}

/// Bad input: a configuration the environment cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
pub enum CtfConfigError {
    /// The map file is invalid.
    #[error(transparent)]
    Map(#[from] MapError),
    /// More agents than territory cells to spawn them on.
    #[error("{team} team: {agents} agents but only {cells} territory cells to spawn them on")]
    TooManyAgents {
        /// `blue` or `red`.
        team: &'static str,
        /// Requested agents.
        agents: usize,
        /// Available cells.
        cells: usize,
    },
    /// A parameter out of its range.
    #[error("configuration `{key}` = {value}: {reason}")]
    BadValue {
        /// The key.
        key: &'static str,
        /// The value, printed.
        value: String,
        /// What is allowed.
        reason: &'static str,
    },
}

/// What one step did, beyond the observation.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CtfEvents {
    /// Battles (or gym-cap deaths of red agents) blue won this step.
    pub battles_won: u32,
    /// Battles blue lost this step.
    pub battles_lost: u32,
    /// A blue agent stands on the red flag.
    pub flag_captured: bool,
    /// A red agent stands on the blue flag.
    pub flag_lost: bool,
}

/// The raw events of the current episode (ENVS.md §1.17), next to its outcome.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
pub struct EpisodeEvents {
    /// Battles blue won.
    pub battles_won: u32,
    /// Battles blue lost.
    pub battles_lost: u32,
    /// Red agents defeated now.
    pub red_defeated: u32,
    /// Blue agents defeated now.
    pub blue_defeated: u32,
}

/// The wheel's `_get_info` distances (ENVS.md §1.11), computed only on request. As in the
/// original, "ba" is agent 0 and "ra" is agent 1, which in MvN is the second *blue* agent.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct InfoDistances {
    /// Agent 0 to agent 1.
    pub d_ba_ra: f64,
    /// Agent 0 to the blue flag.
    pub d_ba_bf: f64,
    /// Agent 0 to the red flag.
    pub d_ba_rf: f64,
    /// Agent 1 to the blue flag.
    pub d_ra_bf: f64,
    /// Agent 1 to the red flag.
    pub d_ra_rf: f64,
    /// Between the flags.
    pub d_bf_rf: f64,
    /// Agent 0 to the nearest blue territory cell.
    pub d_ba_bb: f64,
    /// Agent 0 to the nearest red territory cell.
    pub d_ba_rb: f64,
    /// Agent 1 to the nearest blue territory cell.
    pub d_ra_bb: f64,
    /// Agent 1 to the nearest red territory cell.
    pub d_ra_rb: f64,
    /// Agent 0 to the nearest obstacle (infinite without obstacles; the original raises).
    pub d_ba_ob: f64,
}

/// The result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CtfStep {
    /// The team reward.
    pub reward: f64,
    /// The episode ended by a game event.
    pub terminated: bool,
    /// The episode reached `max_steps`.
    pub truncated: bool,
    /// Set when the episode ended (terminated or truncated), by the §1.17 precedence.
    pub outcome: Option<Outcome>,
    /// Raw events of the step.
    pub events: CtfEvents,
}

const NO_AGENT: u8 = u8::MAX;

/// The capture-the-flag environment, generic over its source of random draws.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct CtfEnv<D: DrawSource = SeededDraws> {
    config: CtfConfig,
    map: CtfMap,
    enemy: Enemy,
    draws: D,
    nb: usize,
    pos: Vec<Cell>,
    dead: Vec<bool>,
    collided: Vec<bool>,
    occupant: Vec<u8>,
    in_blue: Vec<bool>,
    in_red: Vec<bool>,
    obstacle: Vec<bool>,
    actions: Vec<Action>,
    order: Vec<usize>,
    spawn: Vec<usize>,
    flat_constant: Vec<f32>,
    step_count: u32,
    done: bool,
    episode: EpisodeEvents,
    battle_reward: f64,
    step_penalty: f64,
    obstacle_penalty: f64,
}

impl CtfEnv<SeededDraws> {
    /// An environment with a seeded generator.
    pub fn new(config: CtfConfig, seed: u64) -> Result<Self, CtfConfigError> {
        CtfEnv::with_draws(config, SeededDraws::new(seed))
    }
}

impl<D: DrawSource> CtfEnv<D> {
    /// An environment drawing from `draws`; call [`CtfEnv::reset`] before stepping.
    pub fn with_draws(config: CtfConfig, draws: D) -> Result<Self, CtfConfigError> {
        let map = match &config.map_path {
            Some(p) => CtfMap::load(p)?,
            None => CtfMap::board(),
        };
        CtfEnv::with_map(config, map, draws)
    }

    /// An environment on an already parsed map (`config.map_path` is not read).
    pub fn with_map(config: CtfConfig, map: CtfMap, draws: D) -> Result<Self, CtfConfigError> {
        validate(&config, &map)?;
        let n = config.num_blue + config.num_red;
        let enemy = Enemy::new(config.enemy, &map, config.enemy_p_optimal, config.astar, config.target_dead_agents);
        let mask = |cells: &[Cell]| {
            let mut m = vec![false; map.n_cells()];
            cells.iter().for_each(|c| m[map.index(*c)] = true);
            m
        };
        let flat_constant = flattened_constant(&map);
        CtfEnv {
            in_blue: mask(&map.blue_territory),
            in_red: mask(&map.red_territory),
            obstacle: mask(&map.obstacles),
            occupant: vec![NO_AGENT; map.n_cells()],
            battle_reward: config.battle_reward_ratio * config.flag_reward,
            step_penalty: config.step_penalty_ratio * config.flag_reward,
            obstacle_penalty: config.obstacle_penalty_ratio * config.flag_reward,
            nb: config.num_blue,
            pos: vec![Cell::new(0, 0); n],
            dead: vec![false; n],
            collided: vec![false; n],
            actions: vec![Action::Stay; n],
            order: (0..n).collect(),
            spawn: vec![0; config.num_blue.max(config.num_red)],
            flat_constant,
            step_count: 0,
            done: true,
            episode: EpisodeEvents::default(),
            config,
            map,
            enemy,
            draws,
        }
        .placed()
    }

    fn placed(mut self) -> Result<Self, CtfConfigError> {
        // A valid (if arbitrary) state before the first reset, so accessors never see garbage.
        for i in 0..self.pos.len() {
            let territory = if i < self.nb { &self.map.blue_territory } else { &self.map.red_territory };
            let k = if i < self.nb { i } else { i - self.nb };
            self.pos[i] = territory[k];
        }
        self.rebuild_occupancy();
        Ok(self)
    }

    /// The configuration.
    pub fn config(&self) -> &CtfConfig {
        &self.config
    }

    /// The map.
    pub fn map(&self) -> &CtfMap {
        &self.map
    }

    /// The red policy.
    pub fn enemy(&self) -> &Enemy {
        &self.enemy
    }

    /// The draw source (for a replay: to feed it and check it).
    pub fn draws_mut(&mut self) -> &mut D {
        &mut self.draws
    }

    /// Agent cells: blue agents first, then red agents.
    pub fn positions(&self) -> &[Cell] {
        &self.pos
    }

    /// Defeated flags, in the order of [`CtfEnv::positions`].
    pub fn dead(&self) -> &[bool] {
        &self.dead
    }

    /// Steps since the last reset.
    pub fn step_count(&self) -> u32 {
        self.step_count
    }

    /// Number of blue agents.
    pub fn num_blue(&self) -> usize {
        self.nb
    }

    /// Observation length.
    pub fn obs_dim(&self) -> usize {
        let n = self.pos.len();
        let base = match self.config.observation {
            CtfObservation::Compact => 3 * n,
            CtfObservation::Flattened => {
                let dead_flags = if self.config.is_one_vs_one() { 1 } else { n };
                2 * n + self.flat_constant.len() + dead_flags
            }
        };
        base + usize::from(self.config.include_time)
    }

    /// The raw events of the current episode so far.
    pub fn episode_events(&self) -> EpisodeEvents {
        let mut e = self.episode;
        e.blue_defeated = self.dead[..self.nb].iter().filter(|d| **d).count() as u32;
        e.red_defeated = self.dead[self.nb..].iter().filter(|d| **d).count() as u32;
        e
    }

    /// The `_get_info` distances of the current state.
    pub fn info(&self) -> InfoDistances {
        let d = |a: Cell, b: Cell| f64::from(a.dist2(b)).sqrt();
        let area = |a: Cell, cells: &[Cell]| cells.iter().map(|c| d(a, *c)).fold(f64::INFINITY, f64::min);
        let (ba, ra) = (self.pos[0], self.pos[1]);
        let m = &self.map;
        InfoDistances {
            d_ba_ra: d(ba, ra),
            d_ba_bf: d(ba, m.blue_flag),
            d_ba_rf: d(ba, m.red_flag),
            d_ra_bf: d(ra, m.blue_flag),
            d_ra_rf: d(ra, m.red_flag),
            d_bf_rf: d(m.blue_flag, m.red_flag),
            d_ba_bb: area(ba, &m.blue_territory),
            d_ba_rb: area(ba, &m.red_territory),
            d_ra_bb: area(ra, &m.blue_territory),
            d_ra_rb: area(ra, &m.red_territory),
            d_ba_ob: area(ba, &m.obstacles),
        }
    }

    /// Starts an episode: spawns the agents (§1.5) and writes the first observation.
    pub fn reset(&mut self, obs: &mut [f32]) {
        self.spawn_agents();
        if self.config.reset_agent_status || self.config.is_one_vs_one() {
            self.dead.iter_mut().for_each(|d| *d = false);
            self.collided.iter_mut().for_each(|c| *c = false);
        }
        self.step_count = 0;
        self.done = false;
        self.episode = EpisodeEvents::default();
        self.write_obs(obs);
    }

    /// Places the agents at given cells with given status, as if a reset had spawned them
    /// there (for the rule-by-rule checks against the original). No draw is made.
    pub fn reset_to(&mut self, positions: &[Cell], dead: &[bool], obs: &mut [f32]) -> Result<(), ActionError> {
        let n = self.pos.len();
        if positions.len() != n || dead.len() != n {
            return Err(ActionError::WrongLength { expected: n, found: positions.len().min(dead.len()) });
        }
        for (i, c) in positions.iter().enumerate() {
            if !self.map.contains(*c) || positions[..i].contains(c) {
                return Err(ActionError::BadState(format!("agent {i}: cell {c:?} is off the map or taken")));
            }
        }
        self.pos.copy_from_slice(positions);
        self.dead.copy_from_slice(dead);
        self.collided.iter_mut().for_each(|c| *c = false);
        self.rebuild_occupancy();
        self.step_count = 0;
        self.done = false;
        self.episode = EpisodeEvents::default();
        self.write_obs(obs);
        Ok(())
    }

    fn spawn_agents(&mut self) {
        let (nb, nr) = (self.nb, self.pos.len() - self.nb);
        if self.config.is_one_vs_one() {
            let b = self.draws.integers(0, self.map.blue_territory.len() as i64) as usize;
            let r = self.draws.integers(0, self.map.red_territory.len() as i64) as usize;
            self.pos[0] = self.map.blue_territory[b];
            self.pos[1] = self.map.red_territory[r];
        } else {
            self.draws.choice_distinct(self.map.blue_territory.len(), &mut self.spawn[..nb]);
            for i in 0..nb {
                self.pos[i] = self.map.blue_territory[self.spawn[i]];
            }
            self.draws.choice_distinct(self.map.red_territory.len(), &mut self.spawn[..nr]);
            for j in 0..nr {
                self.pos[nb + j] = self.map.red_territory[self.spawn[j]];
            }
        }
        self.rebuild_occupancy();
    }

    fn rebuild_occupancy(&mut self) {
        self.occupant.iter_mut().for_each(|o| *o = NO_AGENT);
        for (i, c) in self.pos.iter().enumerate() {
            self.occupant[self.map.index(*c)] = i as u8;
        }
    }

    /// Converts raw actions (one per blue agent) as the original does: 1v1 accepts an
    /// integral number, MvN rounds (half to even) first; the result must be in 0..5.
    pub fn parse_actions(&self, raw: &[f32], out: &mut [Action]) -> Result<(), ActionError> {
        if raw.len() != self.nb {
            return Err(ActionError::WrongLength { expected: self.nb, found: raw.len() });
        }
        for (i, (&a, o)) in raw.iter().zip(out.iter_mut()).enumerate() {
            let v = if self.config.is_one_vs_one() { a } else { a.round_ties_even() };
            let valid = v.fract() == 0.0 && (0.0..5.0).contains(&v);
            *o = if valid {
                Action::ALL[v as usize]
            } else {
                return Err(ActionError::OutOfRange { index: i, value: a });
            };
        }
        Ok(())
    }

    /// One step with one action per blue agent; writes the next observation.
    pub fn step(&mut self, blue_actions: &[Action], obs: &mut [f32]) -> Result<CtfStep, ActionError> {
        if blue_actions.len() != self.nb {
            return Err(ActionError::WrongLength { expected: self.nb, found: blue_actions.len() });
        }
        if self.done {
            return Err(ActionError::EpisodeOver);
        }
        let step = self.advance(blue_actions);
        self.done = step.terminated || step.truncated;
        self.episode.battles_won += step.events.battles_won;
        self.episode.battles_lost += step.events.battles_lost;
        self.write_obs(obs);
        Ok(step)
    }

    fn advance(&mut self, blue_actions: &[Action]) -> CtfStep {
        self.step_count += 1;
        self.red_act();
        self.actions[..self.nb].copy_from_slice(blue_actions);
        self.move_agents();
        let truncated = self.step_count >= self.config.max_steps;
        let mut events = CtfEvents::default();
        let mut reward = 0.0;
        let one_v_one = self.config.is_one_vs_one();
        if !one_v_one && self.obstacle_penalty != 0.0 {
            reward = self.collision_penalties(reward);
        }
        for b in 0..self.nb {
            if self.pos[b] == self.map.red_flag {
                reward += self.config.flag_reward;
                events.flag_captured = true;
            }
        }
        for q in self.nb..self.pos.len() {
            if self.pos[q] == self.map.blue_flag {
                reward -= self.config.flag_reward;
                events.flag_lost = true;
            }
        }
        reward = match self.config.combat {
            Combat::Territory => self.territory_battles(reward, &mut events),
            Combat::NearbyCount => self.nearby_count_battles(reward, &mut events),
        };
        if one_v_one && self.obstacle_penalty != 0.0 && self.obstacle[self.map.index(self.pos[0])] {
            reward -= self.obstacle_penalty;
            self.dead[0] = true;
        }
        let blue_defeated = self.dead[..self.nb].iter().all(|d| *d);
        let red_defeated = self.dead[self.nb..].iter().all(|d| *d);
        let terminated = events.flag_captured
            || events.flag_lost
            || blue_defeated
            || (self.config.end_on_all_red_defeated && red_defeated);
        let per_step = if !one_v_one && self.config.step_penalty_per_blue_agent {
            self.step_penalty * self.nb as f64
        } else {
            self.step_penalty
        };
        reward -= per_step;
        let outcome = (terminated || truncated).then_some({
            if events.flag_captured {
                Outcome::FlagCapture
            } else if events.flag_lost {
                Outcome::LostFlag
            } else if blue_defeated {
                Outcome::Defeated
            } else if self.config.end_on_all_red_defeated && red_defeated {
                Outcome::RedDefeated
            } else {
                Outcome::TimeUp
            }
        });
        CtfStep { reward, terminated, truncated, outcome, events }
    }

    fn red_act(&mut self) {
        let view = EnemyView { blue: &self.pos[..self.nb], blue_dead: &self.dead[..self.nb] };
        for q in self.nb..self.pos.len() {
            // Called for defeated agents too: the original's policies draw for them.
            self.actions[q] = self.enemy.act(&self.map, &view, self.pos[q], &mut self.draws);
        }
    }

    fn move_agents(&mut self) {
        if self.config.is_one_vs_one() && self.config.move_order == MoveOrder::Wheel {
            self.order[0] = 0;
            self.order[1] = 1;
        } else {
            self.order.iter_mut().enumerate().for_each(|(i, o)| *o = i);
            self.draws.shuffle(&mut self.order);
        }
        self.move_in_order();
    }

    /// The movement phase alone (§1.6): every live agent in `order` tries its action, for
    /// rule-by-rule checks against the original. All agents' actions are given (blue first).
    pub fn apply_moves(&mut self, actions: &[Action], order: &[usize]) -> Result<(), ActionError> {
        let n = self.pos.len();
        if actions.len() != n || order.len() != n {
            return Err(ActionError::WrongLength { expected: n, found: actions.len().min(order.len()) });
        }
        let mut seen = vec![false; n];
        for &i in order {
            if i >= n || std::mem::replace(&mut seen[i], true) {
                return Err(ActionError::BadState(format!("order {order:?} is not a permutation of 0..{n}")));
            }
        }
        self.actions.copy_from_slice(actions);
        self.order.copy_from_slice(order);
        self.move_in_order();
        Ok(())
    }

    fn move_in_order(&mut self) {
        let n = self.pos.len();
        for k in 0..n {
            let i = self.order[k];
            if !self.dead[i] {
                self.move_agent(i);
            }
        }
    }

    #[inline]
    fn move_agent(&mut self, i: usize) {
        let (dx, dy) = self.actions[i].delta();
        let next = Cell::new(self.pos[i].x + dx, self.pos[i].y + dy);
        if !self.map.contains(next) {
            return;
        }
        let idx = self.map.index(next);
        if self.occupant[idx] != NO_AGENT {
            // Agents block each other (and an agent "bumps" into itself when staying).
            if self.obstacle_penalty != 0.0 && !self.config.is_one_vs_one() {
                self.collided[i] = true;
            }
            return;
        }
        if self.obstacle[idx] && self.obstacle_penalty == 0.0 {
            return;
        }
        let old = self.map.index(self.pos[i]);
        self.occupant[old] = NO_AGENT;
        self.occupant[idx] = i as u8;
        self.pos[i] = next;
    }

    fn collision_penalties(&mut self, mut reward: f64) -> f64 {
        for i in 0..self.pos.len() {
            if self.collided[i] {
                if i < self.nb {
                    reward -= self.obstacle_penalty;
                }
                self.dead[i] = true;
            }
        }
        reward
    }

    fn territory_battles(&mut self, mut reward: f64, events: &mut CtfEvents) -> f64 {
        let n = self.pos.len();
        for b in 0..self.nb {
            for q in self.nb..n {
                let d = (self.pos[b].dist2(self.pos[q]) as f64).sqrt();
                if d > self.config.battle_range || self.dead[b] || self.dead[q] {
                    continue;
                }
                let b_home = self.in_blue[self.map.index(self.pos[b])];
                let r_home = self.in_red[self.map.index(self.pos[q])];
                let r = self.config.randomness;
                let pick = match (b_home, r_home) {
                    (true, false) => self.draws.choice_p(ChoiceItems::Bools, &[r, 1.0 - r]),
                    (false, true) => self.draws.choice_p(ChoiceItems::Bools, &[1.0 - r, r]),
                    _ => self.draws.choice(ChoiceItems::Bools),
                };
                if pick == 0 {
                    reward += self.battle_reward;
                    self.dead[q] = true;
                    events.battles_won += 1;
                } else {
                    reward -= self.battle_reward;
                    self.dead[b] = true;
                    events.battles_lost += 1;
                }
            }
        }
        reward
    }

    fn nearby_count_battles(&mut self, mut reward: f64, events: &mut CtfEvents) -> f64 {
        let n = self.pos.len();
        let r2 = self.config.attack_range * self.config.attack_range;
        let mut dies = [false; 64];
        for (i, die) in dies.iter_mut().enumerate().take(n) {
            if self.dead[i] {
                continue;
            }
            let blue = i < self.nb;
            let (mut friends, mut enemies) = (0.0, 0.0);
            for j in 0..n {
                if j == i || self.dead[j] || (self.pos[i].dist2(self.pos[j]) as f64) > r2 {
                    continue;
                }
                if (j < self.nb) == blue {
                    friends += 1.0;
                } else {
                    enemies += 1.0;
                }
            }
            if enemies == 0.0 {
                continue;
            }
            let cell = self.map.index(self.pos[i]);
            let home = if blue { self.in_blue[cell] } else { self.in_red[cell] };
            if home {
                friends += self.config.attack_bias;
            } else {
                enemies += self.config.attack_bias;
            }
            *die = self.draws.uniform(0.0, 1.0) > friends / (friends + enemies);
        }
        for (i, _) in dies.iter().enumerate().take(n).filter(|(_, d)| **d) {
            self.dead[i] = true;
            if i < self.nb {
                reward -= self.battle_reward;
                events.battles_lost += 1;
            } else {
                reward += self.battle_reward;
                events.battles_won += 1;
            }
        }
        reward
    }

    /// Writes the observation of the current state into `obs` (length [`CtfEnv::obs_dim`]).
    pub fn write_obs(&self, obs: &mut [f32]) {
        let n = self.pos.len();
        let mut k = 0;
        match self.config.observation {
            CtfObservation::Compact => {
                let sx = if self.map.width() > 1 { 1.0 / (self.map.width() - 1) as f32 } else { 0.0 };
                let sy = if self.map.height() > 1 { 1.0 / (self.map.height() - 1) as f32 } else { 0.0 };
                for c in &self.pos {
                    obs[k] = c.x as f32 * sx;
                    obs[k + 1] = c.y as f32 * sy;
                    k += 2;
                }
                for d in &self.dead {
                    obs[k] = if *d { 0.0 } else { 1.0 };
                    k += 1;
                }
            }
            CtfObservation::Flattened => {
                for c in &self.pos {
                    obs[k] = c.x as f32;
                    obs[k + 1] = c.y as f32;
                    k += 2;
                }
                obs[k..k + self.flat_constant.len()].copy_from_slice(&self.flat_constant);
                k += self.flat_constant.len();
                let flags = if self.config.is_one_vs_one() { &self.dead[1..] } else { &self.dead[..] };
                for d in flags {
                    obs[k] = f32::from(u8::from(*d));
                    k += 1;
                }
            }
        }
        debug_assert!(k + usize::from(self.config.include_time) == self.obs_dim() && n == self.pos.len());
        if self.config.include_time {
            obs[k] = self.step_count as f32 / self.config.max_steps as f32;
        }
    }

    /// The names of the observation's values, in order.
    pub fn obs_layout(&self) -> ObsLayout {
        let agent = |i: usize| if i < self.nb { format!("blue{i}") } else { format!("red{}", i - self.nb) };
        let n = self.pos.len();
        let mut names = Vec::with_capacity(self.obs_dim());
        let scale = match self.config.observation {
            CtfObservation::Compact => {
                (0..n).for_each(|i| names.extend([format!("{}.x", agent(i)), format!("{}.y", agent(i))]));
                (0..n).for_each(|i| names.push(format!("{}.alive", agent(i))));
                format!(
                    "compact: x / {} and y / {}, then 1 if alive else 0",
                    self.map.width() - 1,
                    self.map.height() - 1
                )
            }
            CtfObservation::Flattened => {
                (0..n).for_each(|i| names.extend([format!("{}.x", agent(i)), format!("{}.y", agent(i))]));
                names.extend(["blue_flag.x", "blue_flag.y", "red_flag.x", "red_flag.y"].map(String::from));
                for (list, cells) in [
                    ("blue_territory", &self.map.blue_territory),
                    ("red_territory", &self.map.red_territory),
                    ("obstacle", &self.map.obstacles),
                ] {
                    (0..cells.len()).for_each(|i| names.extend([format!("{list}[{i}].x"), format!("{list}[{i}].y")]));
                }
                if self.config.is_one_vs_one() {
                    names.push("red0.defeated".into());
                } else {
                    (0..n).for_each(|i| names.push(format!("{}.defeated", agent(i))));
                }
                "flattened: gym-multigrid's raw integer layout".to_string()
            }
        };
        if self.config.include_time {
            names.push("time".into());
        }
        ObsLayout { names, description: scale }
    }
}

fn validate(c: &CtfConfig, map: &CtfMap) -> Result<(), CtfConfigError> {
    let bad = |key, value: String, reason| Err(CtfConfigError::BadValue { key, value, reason });
    if c.num_blue == 0 || c.num_red == 0 || c.num_blue.saturating_add(c.num_red) > 64 {
        return bad("num_blue + num_red", format!("{} + {}", c.num_blue, c.num_red), "each team needs 1 to 63 agents");
    }
    if c.num_blue > map.blue_territory.len() {
        let cells = map.blue_territory.len();
        return Err(CtfConfigError::TooManyAgents { team: "blue", agents: c.num_blue, cells });
    }
    if c.num_red > map.red_territory.len() {
        let cells = map.red_territory.len();
        return Err(CtfConfigError::TooManyAgents { team: "red", agents: c.num_red, cells });
    }
    if !(0.0..=1.0).contains(&c.enemy_p_optimal) {
        return bad("enemy_p_optimal", c.enemy_p_optimal.to_string(), "a probability in [0, 1]");
    }
    if !(0.0..=1.0).contains(&c.randomness) {
        return bad("randomness", c.randomness.to_string(), "a probability in [0, 1]");
    }
    if c.max_steps == 0 {
        return bad("max_steps", "0".into(), "at least 1");
    }
    if !c.battle_range.is_finite() || c.battle_range < 0.0 {
        return bad("battle_range", c.battle_range.to_string(), "a finite distance >= 0");
    }
    if !c.attack_range.is_finite() || c.attack_range < 0.0 || !c.attack_bias.is_finite() || c.attack_bias < 0.0 {
        return bad("attack_range / attack_bias", format!("{} / {}", c.attack_range, c.attack_bias), "finite, >= 0");
    }
    Ok(())
}

fn flattened_constant(map: &CtfMap) -> Vec<f32> {
    let mut v = vec![map.blue_flag.x as f32, map.blue_flag.y as f32, map.red_flag.x as f32, map.red_flag.y as f32];
    for c in map.blue_territory.iter().chain(&map.red_territory).chain(&map.obstacles) {
        v.extend([c.x as f32, c.y as f32]);
    }
    v
}

/// Whether `cell` counts as blue territory (flag included).
pub fn is_blue_territory(map: &CtfMap, cell: Cell) -> bool {
    matches!(map.kind(cell), CellKind::BlueTerritory | CellKind::BlueFlag)
}
