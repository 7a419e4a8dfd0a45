//! The documented capture-the-flag variants (ENVS.md §1.14, §1.18) and the error paths, each
//! on a hand-built state with replayed draws, so every case checks one rule.

use s2act_envs::ctf::enemy::{AStarMode, Enemy, EnemyKind, EnemyView};
use s2act_envs::ctf::map::CtfMap;
use s2act_envs::ctf::{Action, CtfConfig, CtfConfigError, CtfEnv, CtfObservation, MoveOrder};
use s2act_envs::draw::{Draw, ReplayDraws};
use s2act_envs::{ActionError, Cell, Outcome};

fn c(x: i32, y: i32) -> Cell {
    Cell::new(x, y)
}

fn rw(action: i64) -> Draw {
    Draw::Integers { lo: 0, hi: 5, value: action }
}

fn bool_p(p: [f64; 2], value: bool) -> Draw {
    Draw::ChoiceBool { p: Some(p.to_vec()), value }
}

/// An environment in state `pos`/`dead` that will see exactly `draws`.
fn env_at(config: CtfConfig, pos: &[Cell], dead: &[bool], draws: Vec<Draw>) -> (CtfEnv<ReplayDraws>, Vec<f32>) {
    let mut env = CtfEnv::with_draws(config, ReplayDraws::new(draws)).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset_to(pos, dead, &mut obs).unwrap();
    (env, obs)
}

#[test]
fn compact_observation_values_and_names() {
    let (env, obs) = env_at(CtfConfig::one_vs_one(), &[c(9, 0), c(0, 3)], &[false, true], vec![]);
    assert_eq!(obs, [1.0, 0.0, 0.0, 3.0 / 9.0, 1.0, 0.0]);
    assert_eq!(env.obs_layout().names, ["blue0.x", "blue0.y", "red0.x", "red0.y", "blue0.alive", "red0.alive"]);
    let two = CtfEnv::new(CtfConfig::two_vs_two(), 0).unwrap();
    assert_eq!(two.obs_dim(), 12);
    let flat =
        |config: CtfConfig| CtfEnv::new(CtfConfig { observation: CtfObservation::Flattened, ..config }, 0).unwrap();
    assert_eq!(flat(CtfConfig::one_vs_one()).obs_dim(), 209);
    assert_eq!(flat(CtfConfig::two_vs_two()).obs_dim(), 216);
    assert_eq!(flat(CtfConfig::two_vs_two()).obs_layout().names.len(), 216);
    let timed = CtfEnv::new(CtfConfig { include_time: true, ..CtfConfig::one_vs_one() }, 0).unwrap();
    assert_eq!(timed.obs_dim(), 7);
    assert_eq!(timed.obs_layout().names.last().unwrap(), "time");
}

#[test]
fn nearby_count_combat_applies_deaths_together() {
    // Blue alone in red territory next to a red agent at home: blue's survival odds are
    // 0 / (0 + 1 + bias) and red's (0 + bias) / (bias + 1) = 0.5 (gym-cap, ENVS.md §1.18).
    let config = CtfConfig::one_vs_one().paper_text();
    let draws =
        vec![rw(0), Draw::Uniform { lo: 0.0, hi: 1.0, value: 0.3 }, Draw::Uniform { lo: 0.0, hi: 1.0, value: 0.7 }];
    let (mut env, mut obs) = env_at(config, &[c(3, 3), c(3, 4)], &[false, false], draws);
    let step = env.step(&[Action::Stay], &mut obs).unwrap();
    env.draws_mut().check().unwrap();
    assert_eq!(env.dead(), [true, true]);
    assert_eq!(step.reward, -0.25 + 0.25 - 0.01);
    assert_eq!(step.outcome, Some(Outcome::Defeated), "blue defeat outranks red defeat");
}

#[test]
fn red_defeat_ends_the_episode_only_when_asked() {
    // Blue at home beats red away with probability 0.75: the draw is choice(p=[0.75, 0.25]).
    for end in [false, true] {
        let config = CtfConfig { end_on_all_red_defeated: end, ..CtfConfig::one_vs_one() };
        let (mut env, mut obs) =
            env_at(config, &[c(5, 3), c(6, 3)], &[false, false], vec![rw(0), bool_p([0.75, 0.25], true)]);
        let step = env.step(&[Action::Stay], &mut obs).unwrap();
        env.draws_mut().check().unwrap();
        assert_eq!(env.dead(), [false, true]);
        assert_eq!(step.reward, 0.25 - 0.01);
        assert_eq!(step.terminated, end);
        assert_eq!(step.outcome, end.then_some(Outcome::RedDefeated));
    }
}

#[test]
fn obstacles_are_enterable_with_a_penalty() {
    let config = CtfConfig { obstacle_penalty_ratio: 0.5, ..CtfConfig::one_vs_one() };
    let (mut env, mut obs) = env_at(config, &[c(3, 4), c(0, 0)], &[false, false], vec![rw(0)]);
    let step = env.step(&[Action::Up], &mut obs).unwrap();
    assert_eq!(env.positions()[0], c(4, 4));
    assert_eq!(step.reward, -0.5 - 0.01);
    assert_eq!(step.outcome, Some(Outcome::Defeated));
    // Without the penalty the obstacle blocks.
    let (mut env, mut obs) = env_at(CtfConfig::one_vs_one(), &[c(3, 4), c(0, 0)], &[false, false], vec![rw(0)]);
    env.step(&[Action::Up], &mut obs).unwrap();
    assert_eq!(env.positions()[0], c(3, 4));
}

#[test]
fn step_penalty_per_blue_agent_and_move_order_switches() {
    let patrol_free = |per_blue| CtfConfig {
        enemy: EnemyKind::RandomWalk,
        step_penalty_per_blue_agent: per_blue,
        ..CtfConfig::two_vs_two()
    };
    let pos = [c(9, 0), c(9, 9), c(0, 0), c(0, 9)];
    for (per_blue, penalty) in [(true, -0.02), (false, -0.01)] {
        let draws = vec![rw(0), rw(0), Draw::Shuffle { value: vec![3, 2, 1, 0] }];
        let (mut env, mut obs) = env_at(patrol_free(per_blue), &pos, &[false; 4], draws);
        assert_eq!(env.step(&[Action::Stay, Action::Stay], &mut obs).unwrap().reward, penalty);
        env.draws_mut().check().unwrap();
    }
    // The dev 1v1 shuffles its two agents every step: red moves first into the cell blue wanted.
    let config = CtfConfig { move_order: MoveOrder::Shuffled, ..CtfConfig::one_vs_one() };
    // Then they are neighbors across the border, both at home: an even `choice([True, False])`.
    let even = Draw::ChoiceBool { p: None, value: false };
    let draws = vec![rw(Action::Up.index() as i64), Draw::Shuffle { value: vec![1, 0] }, even];
    let (mut env, mut obs) = env_at(config, &[c(5, 0), c(3, 0)], &[false, false], draws);
    env.step(&[Action::Down], &mut obs).unwrap();
    env.draws_mut().check().unwrap();
    assert_eq!(env.positions(), [c(5, 0), c(4, 0)], "red took (4, 0) first; blue is blocked");
    assert_eq!(env.dead(), [true, false], "the draw says red won");
}

#[test]
fn defeated_agents_stay_defeated_without_status_reset() {
    let config = CtfConfig { reset_agent_status: false, ..CtfConfig::two_vs_two() };
    let draws =
        vec![Draw::ChoiceDistinct { n: 48, value: vec![0, 1] }, Draw::ChoiceDistinct { n: 48, value: vec![0, 1] }];
    let (mut env, mut obs) = env_at(config, &[c(9, 0), c(9, 9), c(0, 0), c(0, 9)], &[false, true, false, false], draws);
    env.reset(&mut obs);
    assert_eq!(env.dead(), [false, true, false, false], "the wheel's 2v2 bug, as an option");
    let draws =
        vec![Draw::ChoiceDistinct { n: 48, value: vec![0, 1] }, Draw::ChoiceDistinct { n: 48, value: vec![0, 1] }];
    let (mut env, mut obs) =
        env_at(CtfConfig::two_vs_two(), &[c(9, 0), c(9, 9), c(0, 0), c(0, 9)], &[false, true, false, false], draws);
    env.reset(&mut obs);
    assert_eq!(env.dead(), [false; 4], "the default resets agent status");
}

#[test]
fn obstacle_aware_a_star_walks_around_the_block() {
    let map = CtfMap::board();
    let view = EnemyView { blue: &[c(9, 9)], blue_dead: &[false] };
    for (mode, expect) in [(AStarMode::Wheel, Action::Up), (AStarMode::ObstacleAware, Action::Left)] {
        let mut enemy = Enemy::new(EnemyKind::Capture, &map, 0.75, mode, true);
        let mut draws = ReplayDraws::new(vec![bool_p([0.75, 0.25], true)]);
        // From (3, 4) toward the blue flag (9, 4): the wheel heads into the obstacle at (4, 4).
        assert_eq!(enemy.act(&map, &view, c(3, 4), &mut draws), expect, "{mode:?}");
        draws.check().unwrap();
    }
}

#[test]
fn fight_can_ignore_defeated_blue_agents() {
    let map = CtfMap::board();
    let view = EnemyView { blue: &[c(2, 2), c(8, 8)], blue_dead: &[true, false] };
    let wheel = Enemy::new(EnemyKind::Fight, &map, 0.75, AStarMode::Wheel, true);
    let dev = Enemy::new(EnemyKind::Fight, &map, 0.75, AStarMode::Wheel, false);
    let mut none = ReplayDraws::default();
    assert_eq!(wheel.target(&map, &view, c(1, 1), &mut none), c(2, 2));
    assert_eq!(dev.target(&map, &view, c(1, 1), &mut none), c(8, 8));
}

#[test]
fn bad_actions_and_configurations_are_errors() {
    let env = CtfEnv::new(CtfConfig::one_vs_one(), 0).unwrap();
    let mut out = [Action::Stay];
    assert_eq!(env.parse_actions(&[2.5], &mut out), Err(ActionError::OutOfRange { index: 0, value: 2.5 }));
    assert_eq!(env.parse_actions(&[5.0], &mut out), Err(ActionError::OutOfRange { index: 0, value: 5.0 }));
    assert_eq!(env.parse_actions(&[1.0, 2.0], &mut out), Err(ActionError::WrongLength { expected: 1, found: 2 }));
    let two = CtfEnv::new(CtfConfig::two_vs_two(), 0).unwrap();
    let mut out2 = [Action::Stay; 2];
    two.parse_actions(&[2.4, 3.5], &mut out2).unwrap();
    assert_eq!(out2, [Action::Down, Action::Up], "MvN rounds half to even, like numpy");
    assert_eq!(two.parse_actions(&[4.6, 0.0], &mut out2), Err(ActionError::OutOfRange { index: 0, value: 4.6 }));

    let e = CtfEnv::new(CtfConfig { num_blue: 49, ..CtfConfig::two_vs_two() }, 0).unwrap_err();
    assert_eq!(e, CtfConfigError::TooManyAgents { team: "blue", agents: 49, cells: 48 });
    let e = CtfEnv::new(CtfConfig { randomness: 1.5, ..CtfConfig::one_vs_one() }, 0).unwrap_err();
    assert_eq!(e.to_string(), "configuration `randomness` = 1.5: a probability in [0, 1]");

    let mut env = CtfEnv::new(CtfConfig { max_steps: 1, ..CtfConfig::one_vs_one() }, 0).unwrap();
    let mut obs = vec![0.0; env.obs_dim()];
    env.reset(&mut obs);
    let step = env.step(&[Action::Stay], &mut obs).unwrap();
    assert!(step.truncated && step.outcome.is_some());
    assert_eq!(env.step(&[Action::Stay], &mut obs), Err(ActionError::EpisodeOver));
}
