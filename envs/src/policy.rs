//! Simple blue-side policies for `s2act env stats` and `s2act env render`: uniform random
//! actions, and a heuristic per environment (documented on [`Heuristic`]).
//!
//! They act on the environment's state, not on the observation, and draw from their own
//! seeded generator, so they never disturb the environment's stream.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::ctf::map::CtfMap;
use super::ctf::{Action, CtfEnv};
use super::parking::ParkingEnv;
use super::{Cell, Env};

/// Uniformly random actions: a uniform choice per discrete entry, `U[-1, 1]` per
/// continuous value.
#[derive(Clone, Debug)]
pub struct RandomPolicy {
    rng: ChaCha8Rng,
}

impl RandomPolicy {
    /// A random policy seeded with `seed`.
    pub fn new(seed: u64) -> Self {
        RandomPolicy { rng: ChaCha8Rng::seed_from_u64(seed) }
    }

    /// Writes one action for `env` into `out`.
    pub fn act(&mut self, env: &Env, out: &mut [f32]) {
        match env {
            Env::Ctf(_) => out.iter_mut().for_each(|a| *a = self.rng.random_range(0..5) as f32),
            Env::Parking(_) => out.iter_mut().for_each(|a| *a = self.rng.random_range(-1.0f32..=1.0)),
        }
    }
}

/// A hand-written blue policy.
///
/// * CtF: every live blue agent takes a step along a shortest obstacle-avoiding path to the
///   red flag (breadth-first distances on the static map); when that neighbor is held by
///   another agent it takes the next-best free neighbor, or stays.
/// * Parking: pure pursuit with a proportional speed controller. The car first drives to a
///   point 8 m out of the goal spot on the aisle, then into the spot; steering is
///   proportional to the heading error toward the current target point and the target speed
///   is proportional to the remaining distance (at most 4 m/s).
#[derive(Clone, Debug)]
pub struct Heuristic {
    flag_distance: Vec<u32>,
    staged: bool,
}

impl Heuristic {
    /// The heuristic for `env`.
    pub fn new(env: &Env) -> Self {
        let flag_distance = match env {
            Env::Ctf(e) => distances_to(e.map(), e.map().red_flag),
            Env::Parking(_) => Vec::new(),
        };
        Heuristic { flag_distance, staged: false }
    }

    /// Call at every reset (it forgets the parking approach stage).
    pub fn reset(&mut self) {
        self.staged = false;
    }

    /// Writes one action for `env` into `out`.
    pub fn act(&mut self, env: &Env, out: &mut [f32]) {
        match env {
            Env::Ctf(e) => self.ctf(e, out),
            Env::Parking(e) => self.parking(e, out),
        }
    }

    fn ctf(&self, env: &CtfEnv, out: &mut [f32]) {
        let map = env.map();
        let pos = env.positions();
        for (b, slot) in out.iter_mut().enumerate() {
            if env.dead()[b] {
                *slot = 0.0;
                continue;
            }
            let here = pos[b];
            let mut best = (self.flag_distance[map.index(here)], Action::Stay);
            for a in [Action::Left, Action::Down, Action::Right, Action::Up] {
                let (dx, dy) = a.delta();
                let next = Cell::new(here.x + dx, here.y + dy);
                if !map.contains(next) || pos.contains(&next) {
                    continue;
                }
                let d = self.flag_distance[map.index(next)];
                if d < best.0 {
                    best = (d, a);
                }
            }
            *slot = best.1.index() as f32;
        }
    }

    fn parking(&mut self, env: &ParkingEnv, out: &mut [f32]) {
        let ego = env.ego();
        let goal = env.goal();
        let (gc, gs) = (goal.heading.cos(), goal.heading.sin());
        // The aisle side of the spot is behind the goal heading (spots point away from y = 0).
        let stage = [goal.position[0] - 8.0 * gc, goal.position[1] - 8.0 * gs];
        let to = |p: [f64; 2]| [p[0] - ego.position[0], p[1] - ego.position[1]];
        if !self.staged && norm(to(stage)) < 1.5 {
            self.staged = true;
        }
        let target = if self.staged { goal.position } else { stage };
        let d = to(target);
        let dist = norm(d);
        let bearing = d[1].atan2(d[0]);
        let err = wrap(bearing - ego.heading);
        let steering = (2.0 * err / std::f64::consts::FRAC_PI_4).clamp(-1.0, 1.0);
        let v_target = if self.staged { (0.6 * dist).min(2.0) } else { (0.8 * dist).min(4.0) };
        let v_target = if err.abs() > 1.0 { v_target.min(1.5) } else { v_target };
        let accel = ((v_target - ego.speed) / 2.0).clamp(-1.0, 1.0);
        out[0] = accel as f32;
        out[1] = steering as f32;
    }
}

fn norm(v: [f64; 2]) -> f64 {
    (v[0] * v[0] + v[1] * v[1]).sqrt()
}

fn wrap(a: f64) -> f64 {
    use std::f64::consts::PI;
    (a + PI).rem_euclid(2.0 * PI) - PI
}

/// Breadth-first distances (in moves) from every cell to `target`, around obstacles;
/// unreachable cells get `u32::MAX`.
pub fn distances_to(map: &CtfMap, target: Cell) -> Vec<u32> {
    let mut dist = vec![u32::MAX; map.n_cells()];
    let mut queue = std::collections::VecDeque::new();
    dist[map.index(target)] = 0;
    queue.push_back(target);
    while let Some(c) = queue.pop_front() {
        for a in [Action::Left, Action::Down, Action::Right, Action::Up] {
            let (dx, dy) = a.delta();
            let n = Cell::new(c.x + dx, c.y + dy);
            if map.contains(n) && !map.obstacles.contains(&n) && dist[map.index(n)] == u32::MAX {
                dist[map.index(n)] = dist[map.index(c)] + 1;
                queue.push_back(n);
            }
        }
    }
    dist
}
