//! Parking (ENVS.md §2): highway-env 1.12.1 `parking-v0` (28-spot lot, walls, kinematic
//! bicycle model, separating-axis collisions, goal reward) plus the project's moving second
//! vehicle (§2.12), whose every parameter is a [`ParkingConfig`] field.
//!
//! Arithmetic follows the original operation by operation, in float64, including the one
//! place where highway-env computes in float32: the linear map of the float32 action to
//! acceleration and steering (numpy keeps a float32 scalar float32 against a Python float).

pub mod geometry;

use std::f64::consts::PI;

use crate::draw::{DrawSource, SeededDraws};
use crate::{ActionError, ObsLayout, Outcome};

use geometry::{Rect, Vec2, polygons_intersecting};

/// Vehicle length (`Vehicle.LENGTH`), meters.
pub const VEHICLE_LENGTH: f64 = 5.0;
/// Vehicle width (`Vehicle.WIDTH`), meters.
pub const VEHICLE_WIDTH: f64 = 2.0;
const MAX_SPEED: f64 = 40.0;
const MIN_SPEED: f64 = -40.0;
/// Number of parking spots (two rows of 14).
pub const N_SPOTS: usize = 28;

/// Every parameter of `parking-v0` that matters, and the moving vehicle's (§2.2, §2.12).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ParkingConfig {
    /// Add the moving second vehicle (`false`: plain `parking-v0`, 12 observation values).
    pub mover: bool,
    /// |x| of the mover's spawn point on the aisle (y = 0), meters.
    pub mover_spawn_x: f64,
    /// Range of the mover's uniform initial speed, m/s.
    pub mover_init_speed: [f64; 2],
    /// Range of the mover's uniform acceleration, re-sampled every policy step, m/s².
    pub mover_accel: [f64; 2],
    /// The mover's speed cap, m/s.
    pub mover_max_speed: f64,
    /// Reward weights on the scaled features `[x, y, vx, vy, cos h, sin h]`.
    pub reward_weights: [f64; 6],
    /// Success when the goal reward exceeds `-success_goal_reward`.
    pub success_goal_reward: f64,
    /// Reward added when the ego vehicle crashes.
    pub collision_reward: f64,
    /// Kinematics frequency, Hz.
    pub simulation_frequency: u32,
    /// Action frequency, Hz.
    pub policy_frequency: u32,
    /// Episode duration, seconds (truncation).
    pub duration: f64,
    /// Surround the lot with walls.
    pub add_walls: bool,
}

impl Default for ParkingConfig {
    fn default() -> Self {
        ParkingConfig {
            mover: true,
            mover_spawn_x: 30.0,
            mover_init_speed: [0.0, 2.0],
            mover_accel: [-1.0, 2.0],
            mover_max_speed: 5.0,
            reward_weights: [1.0, 0.3, 0.0, 0.0, 0.02, 0.02],
            success_goal_reward: 0.12,
            collision_reward: -5.0,
            simulation_frequency: 15,
            policy_frequency: 5,
            duration: 100.0,
            add_walls: true,
        }
    }
}

impl ParkingConfig {
    /// Plain highway-env `parking-v0`, without the moving vehicle.
    pub fn parking_v0() -> Self {
        ParkingConfig { mover: false, ..ParkingConfig::default() }
    }
}

/// Bad input: a parking configuration that cannot run.
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("parking configuration `{key}` = {value}: {reason}")]
pub struct ParkingConfigError {
    /// The key.
    pub key: &'static str,
    /// The value, printed.
    pub value: String,
    /// What is allowed.
    pub reason: &'static str,
}

/// The dynamic state of a vehicle: position, heading (not wrapped) and signed speed.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct VehicleState {
    /// Center, meters.
    pub position: Vec2,
    /// Heading, radians.
    pub heading: f64,
    /// Speed along the heading, m/s.
    pub speed: f64,
}

/// A goal pose (a `Landmark` at a spot's center).
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Pose {
    /// Center, meters.
    pub position: Vec2,
    /// Heading, radians.
    pub heading: f64,
}

/// What hit the ego vehicle first.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
enum Hit {
    Vehicle,
    Wall,
}

#[derive(Clone, Copy, Debug, serde::Serialize, serde::Deserialize)]
struct Vehicle {
    state: VehicleState,
    steering: f64,
    acceleration: f64,
    crashed: bool,
    impact: Option<(Vec2, Hit)>,
    crash_cause: Option<Hit>,
    // The slip angle and its sine for `beta_steering`: the steering is held for a whole
    // policy step, so the same (bit-identical) values are reused across its frames.
    beta_steering: f64,
    beta: f64,
    sin_beta: f64,
}

impl Vehicle {
    fn new(state: VehicleState) -> Self {
        Vehicle {
            state,
            steering: 0.0,
            acceleration: 0.0,
            crashed: false,
            impact: None,
            crash_cause: None,
            beta_steering: 0.0,
            beta: 0.0,
            sin_beta: 0.0,
        }
    }

    fn rect(&self) -> Rect {
        Rect {
            position: self.state.position,
            heading: self.state.heading,
            length: VEHICLE_LENGTH,
            width: VEHICLE_WIDTH,
        }
    }

    fn velocity(&self) -> Vec2 {
        [self.state.speed * self.state.heading.cos(), self.state.speed * self.state.heading.sin()]
    }

    fn crash(&mut self, cause: Hit) {
        if !self.crashed {
            self.crash_cause = Some(cause);
        }
        self.crashed = true;
    }

    /// `Vehicle.step(dt)` with `clip_actions`.
    fn step(&mut self, dt: f64) {
        let s = &mut self.state;
        if self.crashed {
            self.steering = 0.0;
            self.acceleration = -s.speed;
        }
        if s.speed > MAX_SPEED {
            self.acceleration = self.acceleration.min(1.0 * (MAX_SPEED - s.speed));
        } else if s.speed < MIN_SPEED {
            self.acceleration = self.acceleration.max(1.0 * (MIN_SPEED - s.speed));
        }
        if self.steering.to_bits() != self.beta_steering.to_bits() {
            self.beta_steering = self.steering;
            self.beta = (0.5 * self.steering.tan()).atan();
            self.sin_beta = self.beta.sin();
        }
        let (beta, sin_beta) = (self.beta, self.sin_beta);
        let (sin_hb, cos_hb) = (s.heading + beta).sin_cos();
        let v = [s.speed * cos_hb, s.speed * sin_hb];
        s.position[0] += v[0] * dt;
        s.position[1] += v[1] * dt;
        if let Some((impact, cause)) = self.impact.take() {
            self.state.position[0] += impact[0];
            self.state.position[1] += impact[1];
            self.crash(cause);
        }
        let s = &mut self.state;
        s.heading += s.speed * sin_beta / (VEHICLE_LENGTH / 2.0) * dt;
        s.speed += self.acceleration * dt;
    }
}

/// The result of one step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ParkingStep {
    /// Goal reward plus the collision penalty.
    pub reward: f64,
    /// Crashed or succeeded.
    pub terminated: bool,
    /// The episode time reached `duration`.
    pub truncated: bool,
    /// Set when the episode ended.
    pub outcome: Option<Outcome>,
    /// `info["is_success"]`.
    pub is_success: bool,
    /// `info["crashed"]`.
    pub crashed: bool,
}

/// The parking environment, generic over its source of random draws.
#[derive(Clone, Debug, serde::Serialize, serde::Deserialize)]
pub struct ParkingEnv<D: DrawSource = SeededDraws> {
    config: ParkingConfig,
    draws: D,
    spots: [Pose; N_SPOTS],
    walls: Vec<Rect>,
    ego: Vehicle,
    mover: Option<Vehicle>,
    goal: Pose,
    time: f64,
    step_count: u32,
    done: bool,
}

impl ParkingEnv<SeededDraws> {
    /// An environment with a seeded generator.
    pub fn new(config: ParkingConfig, seed: u64) -> Result<Self, ParkingConfigError> {
        ParkingEnv::with_draws(config, SeededDraws::new(seed))
    }
}

impl<D: DrawSource> ParkingEnv<D> {
    /// An environment drawing from `draws`; call [`ParkingEnv::reset`] before stepping.
    pub fn with_draws(config: ParkingConfig, draws: D) -> Result<Self, ParkingConfigError> {
        validate(&config)?;
        let spots = spots();
        let walls = if config.add_walls { walls() } else { Vec::new() };
        let ego = Vehicle::new(VehicleState { position: [0.0, 0.0], heading: 0.0, speed: 0.0 });
        let goal = spots[0];
        Ok(ParkingEnv { config, draws, spots, walls, ego, mover: None, goal, time: 0.0, step_count: 0, done: true })
    }

    /// The configuration.
    pub fn config(&self) -> &ParkingConfig {
        &self.config
    }

    /// Observation length: 18 with the mover, 12 without.
    pub fn obs_dim(&self) -> usize {
        if self.config.mover { 18 } else { 12 }
    }

    /// The ego vehicle's state.
    pub fn ego(&self) -> VehicleState {
        self.ego.state
    }

    /// Whether the ego vehicle has crashed.
    pub fn ego_crashed(&self) -> bool {
        self.ego.crashed
    }

    /// The mover's state, if there is one.
    pub fn mover(&self) -> Option<VehicleState> {
        self.mover.map(|m| m.state)
    }

    /// The goal.
    pub fn goal(&self) -> Pose {
        self.goal
    }

    /// The walls (solid rectangles).
    pub fn walls(&self) -> &[Rect] {
        &self.walls
    }

    /// The 28 spot centers, a→b lanes 0..13 (y = +14) then b→c lanes 0..13 (y = -14).
    pub fn spots(&self) -> &[Pose; N_SPOTS] {
        &self.spots
    }

    /// Steps since the last reset.
    pub fn step_count(&self) -> u32 {
        self.step_count
    }

    /// Starts an episode (§2.4, §2.12): ego heading, goal spot, mover side and speed.
    pub fn reset(&mut self, obs: &mut [f32]) {
        let heading = 2.0 * PI * self.draws.uniform(0.0, 1.0);
        let ego_spot = closest_spot(heading);
        let empty: Vec<usize> = (0..N_SPOTS).filter(|&k| k != ego_spot).collect();
        let goal = empty[self.draws.choice(crate::draw::ChoiceItems::Indices(empty.len()))];
        let mover = self.config.mover.then(|| {
            let side = if self.draws.uniform(0.0, 1.0) < 0.5 { 1.0 } else { -1.0 };
            let [lo, hi] = self.config.mover_init_speed;
            let speed = self.draws.uniform(lo, hi);
            let heading = if side > 0.0 { PI } else { 0.0 };
            VehicleState { position: [self.config.mover_spawn_x * side, 0.0], heading, speed }
        });
        let ego = VehicleState { position: [0.0, 0.0], heading, speed: 0.0 };
        self.start(ego, self.spots[goal], mover);
        self.write_obs(obs);
    }

    /// Starts an episode from a given state, without drawing (for replays and interop).
    pub fn reset_to(&mut self, ego: VehicleState, goal: Pose, mover: Option<VehicleState>, obs: &mut [f32]) {
        self.start(ego, goal, if self.config.mover { mover } else { None });
        self.write_obs(obs);
    }

    fn start(&mut self, ego: VehicleState, goal: Pose, mover: Option<VehicleState>) {
        self.ego = Vehicle::new(ego);
        self.mover = mover.map(Vehicle::new);
        self.goal = goal;
        self.time = 0.0;
        self.step_count = 0;
        self.done = false;
    }

    /// One policy step with `action = [acceleration, steering]` in [-1, 1] (clipped).
    pub fn step(&mut self, action: &[f32], obs: &mut [f32]) -> Result<ParkingStep, ActionError> {
        let [u0, u1] = action else {
            return Err(ActionError::WrongLength { expected: 2, found: action.len() });
        };
        for (index, &value) in [*u0, *u1].iter().enumerate() {
            if !value.is_finite() {
                return Err(ActionError::NotFinite { index, value });
            }
        }
        if self.done {
            return Err(ActionError::EpisodeOver);
        }
        let (step, full) = self.advance(*u0, *u1);
        self.done = step.terminated || step.truncated;
        for (o, v) in obs[..self.obs_dim()].iter_mut().zip(full) {
            *o = v as f32;
        }
        Ok(step)
    }

    fn advance(&mut self, u0: f32, u1: f32) -> (ParkingStep, [f64; 18]) {
        self.time += 1.0 / self.config.policy_frequency as f64;
        let (acceleration, steering) = map_action(u0, u1);
        self.ego.acceleration = acceleration;
        self.ego.steering = steering;
        if self.mover.is_some() {
            let a = self.mover_acceleration();
            let m = self.mover.as_mut().expect("checked above");
            m.steering = 0.0;
            m.acceleration = a;
        }
        let frames = self.config.simulation_frequency / self.config.policy_frequency;
        let dt = 1.0 / self.config.simulation_frequency as f64;
        for _ in 0..frames {
            self.simulate_frame(dt);
        }
        self.step_count += 1;
        let full = self.observation_f64();
        let goal_reward = self.goal_reward(&full);
        let crashed = self.ego.crashed;
        let reward = goal_reward + self.config.collision_reward * f64::from(u8::from(crashed));
        let is_success = goal_reward > -self.config.success_goal_reward;
        let terminated = crashed || is_success;
        let truncated = self.time >= self.config.duration;
        let outcome = (terminated || truncated).then_some(match (crashed, self.ego.crash_cause) {
            (true, Some(Hit::Vehicle)) => Outcome::Crash,
            (true, _) => Outcome::Wall,
            (false, _) if is_success => Outcome::Success,
            _ => Outcome::TimeUp,
        });
        (ParkingStep { reward, terminated, truncated, outcome, is_success, crashed }, full)
    }

    /// §2.12: a uniform acceleration, clipped so the end-of-step speed stays in [0, v_max].
    fn mover_acceleration(&mut self) -> f64 {
        let [lo, hi] = self.config.mover_accel;
        let mut a = self.draws.uniform(lo, hi);
        let speed = self.mover.as_ref().map_or(0.0, |m| m.state.speed);
        let f = self.config.policy_frequency as f64;
        let v_max = self.config.mover_max_speed;
        if speed + a / f > v_max {
            a = (v_max - speed) * f;
        }
        if speed + a / f < 0.0 {
            a = -speed * f;
        }
        a
    }

    /// `road.step(dt)`: every vehicle moves, then each checks the later vehicles and the
    /// objects (the goal landmark, which never crashes anything, then the walls).
    fn simulate_frame(&mut self, dt: f64) {
        self.ego.step(dt);
        if let Some(m) = self.mover.as_mut() {
            m.step(dt);
        }
        if let Some(m) = self.mover.as_mut() {
            vehicle_vs_vehicle(&mut self.ego, m, dt);
        }
        for wall in &self.walls {
            vehicle_vs_wall(&mut self.ego, wall, dt);
        }
        if let Some(m) = self.mover.as_mut() {
            for wall in &self.walls {
                vehicle_vs_wall(m, wall, dt);
            }
        }
    }

    /// `compute_reward` without the crash term: `-(w · |achieved - desired|)^0.5`.
    fn goal_reward(&self, obs: &[f64; 18]) -> f64 {
        let (achieved, desired) = (&obs[..6], &obs[6..12]);
        let mut acc = 0.0;
        for i in 0..6 {
            acc += (achieved[i] - desired[i]).abs() * self.config.reward_weights[i];
        }
        -acc.powf(0.5)
    }

    /// The actor observation in float64: ego (6), desired goal (6), mover (6) if present.
    pub fn observation_f64(&self) -> [f64; 18] {
        let mut out = [0.0; 18];
        out[..6].copy_from_slice(&features(&self.ego.state));
        out[6..12].copy_from_slice(&goal_features(&self.goal));
        if let Some(m) = &self.mover {
            out[12..].copy_from_slice(&features(&m.state));
        }
        out
    }

    /// Writes the observation (length [`ParkingEnv::obs_dim`]).
    pub fn write_obs(&self, obs: &mut [f32]) {
        let full = self.observation_f64();
        for (o, v) in obs[..self.obs_dim()].iter_mut().zip(full) {
            *o = v as f32;
        }
    }

    /// The names of the observation values.
    pub fn obs_layout(&self) -> ObsLayout {
        let mut names = Vec::new();
        for who in ["ego", "goal", "mover"].iter().take(self.obs_dim() / 6) {
            names.extend(["x", "y", "vx", "vy", "cos_h", "sin_h"].map(|f| format!("{who}.{f}")));
        }
        let description = "x/100, y/100 (m), vx/5, vy/5 (m/s), cos h, sin h; goal vx = vy = 0".to_string();
        ObsLayout { names, description }
    }
}

/// `ContinuousAction.get_action`: clip to [-1, 1] and `lmap` to the ranges, in float32
/// because the action array is float32 and numpy keeps float32 against Python floats.
pub fn map_action(u0: f32, u1: f32) -> (f64, f64) {
    (f64::from(lmap32(u0, -5.0, 5.0)), f64::from(lmap32(u1, -PI / 4.0, PI / 4.0)))
}

/// `utils.lmap(v, [-1, 1], [lo, hi])` on a float32 `v`: `y0 + (v - x0) * (y1 - y0) / (x1 - x0)`,
/// where the Python floats `lo` and `y1 - y0` are rounded to float32 first (NEP 50).
fn lmap32(v: f32, lo: f64, hi: f64) -> f32 {
    let v = v.clamp(-1.0, 1.0);
    (lo as f32) + (v - -1.0) * ((hi - lo) as f32) / 2.0
}

/// `[x/100, y/100, vx/5, vy/5, cos h, sin h]` with `(vx, vy) = speed · (cos h, sin h)`.
fn features(s: &VehicleState) -> [f64; 6] {
    let (sn, c) = s.heading.sin_cos();
    [s.position[0] / 100.0, s.position[1] / 100.0, s.speed * c / 5.0, s.speed * sn / 5.0, c / 1.0, sn / 1.0]
}

fn goal_features(g: &Pose) -> [f64; 6] {
    [g.position[0] / 100.0, g.position[1] / 100.0, 0.0, 0.0, g.heading.cos(), g.heading.sin()]
}

/// `handle_collisions(ego, mover)`: both solid vehicles, each gets half the translation.
fn vehicle_vs_vehicle(a: &mut Vehicle, b: &mut Vehicle, dt: f64) {
    let Some(contact) = contact(a, &b.rect(), b.velocity(), dt) else { return };
    if contact.will_intersect {
        let t = contact.translation;
        a.impact = Some(([t[0] / 2.0, t[1] / 2.0], Hit::Vehicle));
        b.impact = Some(([-t[0] / 2.0, -t[1] / 2.0], Hit::Vehicle));
    }
    if contact.intersecting {
        a.crash(Hit::Vehicle);
        b.crash(Hit::Vehicle);
    }
}

/// `handle_collisions(vehicle, wall)`: only the vehicle gets the translation.
fn vehicle_vs_wall(v: &mut Vehicle, wall: &Rect, dt: f64) {
    let Some(contact) = contact(v, wall, [0.0, 0.0], dt) else { return };
    if contact.will_intersect {
        v.impact = Some((contact.translation, Hit::Wall));
    }
    if contact.intersecting {
        v.crash(Hit::Wall);
    }
}

/// `_is_colliding`: the bounding-circle pre-check (with the signed speed, as the original),
/// then the swept separating-axis test.
fn contact(v: &Vehicle, other: &Rect, other_velocity: Vec2, dt: f64) -> Option<geometry::Contact> {
    let me = v.rect();
    let d = [other.position[0] - me.position[0], other.position[1] - me.position[1]];
    let dist = (d[0] * d[0] + d[1] * d[1]).sqrt();
    if dist > (me.diagonal() + other.diagonal()) / 2.0 + v.state.speed * dt {
        return None;
    }
    let vel = v.velocity();
    let disp_a = [vel[0] * dt, vel[1] * dt];
    let disp_b = [other_velocity[0] * dt, other_velocity[1] * dt];
    Some(polygons_intersecting(&me.polygon(), &other.polygon(), disp_a, disp_b))
}

/// `_create_road`: spot k of row a→b at `(4k - 26, 14)` heading +π/2, of row b→c at
/// `(4k - 26, -14)` heading -π/2.
fn spots() -> [Pose; N_SPOTS] {
    let mut out = [Pose { position: [0.0, 0.0], heading: 0.0 }; N_SPOTS];
    for k in 0..14 {
        let x = (k as f64 + 1.0 - 7.0) * (4.0 + 0.0) - 4.0 / 2.0;
        out[k] = Pose { position: [x, 10.0 + 4.0], heading: (8.0f64).atan2(0.0) };
        out[14 + k] = Pose { position: [x, -10.0 - 4.0], heading: (-8.0f64).atan2(0.0) };
    }
    out
}

/// The lane the ego is assigned at (0, 0) with `heading` (`get_closest_lane_index`), which
/// `_create_vehicles` removes from the goal candidates.
fn closest_spot(heading: f64) -> usize {
    let mut best = (f64::INFINITY, 0);
    for k in 0..N_SPOTS {
        let x = (k % 14) as f64 * 4.0 - 26.0;
        let (start_y, dir_y): (f64, f64) = if k < 14 { (10.0, 1.0) } else { (-10.0, -1.0) };
        let lane_heading = (8.0 * dir_y).atan2(0.0);
        // local_coordinates of (0, 0): delta = -start; s = delta · direction; r = delta · lateral.
        let delta = [0.0 - x, 0.0 - start_y];
        let s = delta[0] * 0.0 + delta[1] * dir_y;
        let r = delta[0] * -dir_y + delta[1] * 0.0;
        let angle = wrap_to_pi(heading - lane_heading).abs();
        let d = r.abs() + (s - 8.0).max(0.0) + (0.0 - s).max(0.0) + 1.0 * angle;
        if d < best.0 {
            best = (d, k);
        }
    }
    best.1
}

/// `((x + π) % 2π) - π` with Python's floored modulo.
fn wrap_to_pi(x: f64) -> f64 {
    (x + PI).rem_euclid(2.0 * PI) - PI
}

/// The four walls of `_create_vehicles`: 70 × 1 at y = ±21, 42 × 1 at x = ±35.
fn walls() -> Vec<Rect> {
    let (width, height) = (70.0, 42.0);
    let mut out = Vec::new();
    for y in [-height / 2.0, height / 2.0] {
        out.push(Rect { position: [0.0, y], heading: 0.0, length: width, width: 1.0 });
    }
    for x in [-width / 2.0, width / 2.0] {
        out.push(Rect { position: [x, 0.0], heading: PI / 2.0, length: height, width: 1.0 });
    }
    out
}

fn validate(c: &ParkingConfig) -> Result<(), ParkingConfigError> {
    let bad = |key, value: String, reason| Err(ParkingConfigError { key, value, reason });
    if c.policy_frequency == 0 || c.simulation_frequency < c.policy_frequency {
        let v = format!("{} / {}", c.simulation_frequency, c.policy_frequency);
        return bad("simulation_frequency / policy_frequency", v, "policy_frequency >= 1 and <= simulation_frequency");
    }
    if !(c.duration > 0.0 && c.duration.is_finite()) {
        return bad("duration", c.duration.to_string(), "a positive number of seconds");
    }
    let [lo, hi] = c.mover_init_speed;
    if !(lo <= hi && lo.is_finite() && hi.is_finite()) {
        return bad("mover_init_speed", format!("[{lo}, {hi}]"), "a finite range [lo, hi] with lo <= hi");
    }
    let [lo, hi] = c.mover_accel;
    if !(lo <= hi && lo.is_finite() && hi.is_finite()) {
        return bad("mover_accel", format!("[{lo}, {hi}]"), "a finite range [lo, hi] with lo <= hi");
    }
    if !(c.mover_max_speed >= 0.0 && c.mover_max_speed.is_finite()) {
        return bad("mover_max_speed", c.mover_max_speed.to_string(), "a finite speed >= 0");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_step_from_rest_matches_the_check_value() {
        // ENVS.md §2.7: from rest at heading 0 with u = (1, 1).
        let mut env = ParkingEnv::new(ParkingConfig::parking_v0(), 0).unwrap();
        let mut obs = [0.0f32; 12];
        let ego = VehicleState { position: [0.0, 0.0], heading: 0.0, speed: 0.0 };
        env.reset_to(ego, env.spots()[0], None, &mut obs);
        env.step(&[1.0, 1.0], &mut obs).unwrap();
        let s = env.ego();
        assert!((s.position[0] - 0.0595492).abs() < 1e-7, "{s:?}");
        assert!((s.position[1] - 0.0299721).abs() < 1e-7, "{s:?}");
        assert!((s.heading - 0.0119257).abs() < 1e-7, "{s:?}");
        assert!((s.speed - 1.0).abs() < 1e-12, "{s:?}");
    }

    #[test]
    fn spots_and_ego_lane_follow_the_road() {
        let s = spots();
        assert_eq!(s[0].position, [-26.0, 14.0]);
        assert_eq!(s[13].position, [26.0, 14.0]);
        assert_eq!(s[14].position, [-26.0, -14.0]);
        assert_eq!(s[14].heading, -PI / 2.0);
        assert_eq!(closest_spot(PI / 2.0), 6);
        assert_eq!(closest_spot(-PI / 2.0), 20);
        assert_eq!(closest_spot(0.0), 6);
    }

    #[test]
    fn truncation_after_500_steps() {
        let mut env = ParkingEnv::new(ParkingConfig::parking_v0(), 3).unwrap();
        let mut obs = [0.0f32; 12];
        let ego = VehicleState { position: [0.0, 0.0], heading: 0.0, speed: 0.0 };
        env.reset_to(ego, env.spots()[0], None, &mut obs);
        for i in 1..=500 {
            let s = env.step(&[0.0, 0.0], &mut obs).unwrap();
            assert_eq!(s.truncated, i == 500, "step {i}");
        }
        assert_eq!(env.step(&[0.0, 0.0], &mut obs), Err(ActionError::EpisodeOver));
    }

    #[test]
    fn nan_action_is_an_error_naming_the_value() {
        let mut env = ParkingEnv::new(ParkingConfig::default(), 3).unwrap();
        let mut obs = [0.0f32; 18];
        env.reset(&mut obs);
        let e = env.step(&[0.0, f32::NAN], &mut obs).unwrap_err();
        assert_eq!(e.to_string(), "action 1: NaN is not a finite number");
    }
}
