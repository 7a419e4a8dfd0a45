//! The environments against their Python originals (ENVS.md §3): gym-multigrid 1.0.0 for
//! capture-the-flag (venv `ctf`) and highway-env 1.12.1 for parking (venv `parking`).
//!
//! * CtF 1v1, uniformly random blue against random walk: the outcome fractions of 1000 of our
//!   episodes and 2000 of the wheel's agree under a two-proportion z-test at the 1 % level
//!   (both runs are seeded, so the test is deterministic).
//! * CtF rule by rule: territory lists and the flattened observation, movement and blocking
//!   for given positions, actions and move orders, the patrol border and targets, the fight
//!   and patrol-fight targets, and the A* first step for every pair of cells.
//! * Parking: from the same start state with the same actions, our trajectory equals
//!   highway-env's to 1e-9, including wall crashes and a collision with a second vehicle.

#![allow(clippy::print_stderr)] // the statistics are reported for the record

use std::collections::BTreeMap;

use s2act_envs::Cell;
use s2act_envs::ctf::astar::wheel_first_step;
use s2act_envs::ctf::enemy::{AStarMode, Enemy, EnemyKind, EnemyView};
use s2act_envs::ctf::map::CtfMap;
use s2act_envs::ctf::{Action, CtfConfig, CtfEnv, CtfObservation};
use s2act_envs::draw::{Draw, DrawSource, ReplayDraws, SeededDraws};
use s2act_envs::parking::{ParkingConfig, ParkingEnv, Pose, VehicleState};
use s2act_envs::policy::RandomPolicy;
use s2act_envs::{Env, Outcome};
use s2act_tests::interop::run_script;
use s2act_tests::workspace_root;
use serde_json::{Value, json};

fn board() -> String {
    workspace_root().join("envs/assets/board.txt").display().to_string()
}

fn cell(v: &Value) -> Cell {
    Cell::new(v[0].as_i64().unwrap() as i32, v[1].as_i64().unwrap() as i32)
}

fn cells(v: &Value) -> Vec<Cell> {
    v.as_array().unwrap().iter().map(cell).collect()
}

fn cell_json(c: Cell) -> Value {
    json!([c.x, c.y])
}

/// Two-sided two-proportion z statistic of k1/n1 against k2/n2.
fn z_score(k1: u64, n1: u64, k2: u64, n2: u64) -> f64 {
    let (p1, p2) = (k1 as f64 / n1 as f64, k2 as f64 / n2 as f64);
    let p = (k1 + k2) as f64 / (n1 + n2) as f64;
    let se = (p * (1.0 - p) * (1.0 / n1 as f64 + 1.0 / n2 as f64)).sqrt();
    if se == 0.0 { 0.0 } else { (p1 - p2) / se }
}

/// Two-sided p-value of a standard normal statistic (Abramowitz-Stegun 7.1.26 erfc).
fn p_value(z: f64) -> f64 {
    let x = z.abs() / std::f64::consts::SQRT_2;
    let t = 1.0 / (1.0 + 0.327_591_1 * x);
    let poly =
        t * (0.254_829_592 + t * (-0.284_496_736 + t * (1.421_413_741 + t * (-1.453_152_027 + t * 1.061_405_429))));
    poly * (-x * x).exp()
}

#[test]
fn ctf_1v1_outcome_fractions_match_the_wheel() {
    const OURS: u64 = 1000;
    const THEIRS: u64 = 2000;
    let out = run_script("ctf", "envs/ctf.py", &[&board(), "stats", &THEIRS.to_string(), "11"], "");
    let theirs: Value = serde_json::from_str(&out).unwrap();

    let mut env = Env::Ctf(Box::new(CtfEnv::new(CtfConfig::one_vs_one(), 11).unwrap()));
    let mut blue = RandomPolicy::new(12);
    let (mut obs, mut action) = (vec![0.0; env.obs_dim()], [0.0f32]);
    let mut ours: BTreeMap<&str, u64> = BTreeMap::new();
    for _ in 0..OURS {
        env.reset(&mut obs);
        let outcome = loop {
            blue.act(&env, &mut action);
            if let Some(o) = env.step(&action, &mut obs).unwrap().outcome {
                break o;
            }
        };
        *ours.entry(outcome.name()).or_default() += 1;
    }
    for name in ["flag_capture", "lost_flag", "defeated", "time_up"] {
        let k1 = ours.get(name).copied().unwrap_or(0);
        let k2 = theirs["counts"][name].as_u64().unwrap_or(0);
        let z = z_score(k1, OURS, k2, THEIRS);
        let p = p_value(z);
        eprintln!(
            "{name:<13} ours {:5.1} % ({k1}/{OURS})  wheel {:5.1} % ({k2}/{THEIRS})  z = {z:+.3}  p = {p:.3}",
            100.0 * k1 as f64 / OURS as f64,
            100.0 * k2 as f64 / THEIRS as f64
        );
        assert!(p > 0.01, "{name}: the fractions differ at the 1 % level (z = {z:.3}, p = {p:.4})");
    }
}

fn random_cells(d: &mut SeededDraws, pool: &[Cell], k: usize) -> Vec<Cell> {
    let mut idx = vec![0; k];
    d.choice_distinct(pool.len(), &mut idx);
    idx.iter().map(|&i| pool[i]).collect()
}

struct MoveCase {
    pos: Vec<Cell>,
    dead: Vec<bool>,
    actions: Vec<Action>,
    order: Vec<usize>,
}

fn move_cases(map: &CtfMap, d: &mut SeededDraws) -> Vec<MoveCase> {
    let free: Vec<Cell> = map.blue_territory.iter().chain(&map.red_territory).copied().collect();
    // Crowded corners and the obstacle block make blocking frequent.
    let near: Vec<Cell> = free.iter().copied().filter(|c| (3..=6).contains(&c.x) && (2..=7).contains(&c.y)).collect();
    let mut cases = Vec::new();
    for k in 0..600 {
        let n = if k < 300 { 2 } else { 4 };
        let pool = if k % 2 == 0 { &near } else { &free };
        let pos = random_cells(d, pool, n);
        let dead =
            (0..n).map(|i| n == 4 && d.integers(0, 4) == 0 || (n == 2 && i == 1 && d.integers(0, 4) == 0)).collect();
        let actions = (0..n).map(|_| Action::ALL[d.integers(0, 5) as usize]).collect();
        let mut order: Vec<usize> = (0..n).collect();
        if n == 4 {
            d.shuffle(&mut order);
        }
        cases.push(MoveCase { pos, dead, actions, order });
    }
    cases
}

#[test]
fn ctf_rules_match_the_wheel() {
    let map = CtfMap::board();
    let mut d = SeededDraws::new(2024);
    let moves = move_cases(&map, &mut d);
    let all: Vec<Cell> = (0..map.n_cells()).map(|i| map.cell(i)).collect();
    let fights: Vec<(Cell, Vec<Cell>)> =
        (0..300).map(|_| (random_cells(&mut d, &all, 1)[0], random_cells(&mut d, &all, 2))).collect();
    let input = json!({
        "moves": moves.iter().map(|m| json!({
            "pos": m.pos.iter().map(|c| cell_json(*c)).collect::<Vec<_>>(),
            "dead": m.dead,
            "actions": m.actions.iter().map(|a| a.index()).collect::<Vec<_>>(),
            "order": m.order,
        })).collect::<Vec<_>>(),
        "fight": fights.iter().map(|(p, b)| json!({"pos": cell_json(*p), "blue": b.iter().map(|c| cell_json(*c)).collect::<Vec<_>>()})).collect::<Vec<_>>(),
    });
    let out = run_script("ctf", "envs/ctf.py", &[&board(), "rules"], &input.to_string());
    let wheel: Value = serde_json::from_str(&out).unwrap();

    check_lists_and_observations(&map, &wheel["lists"]);
    check_moves(&moves, &wheel["moves"]);
    check_patrol(&map, &wheel["patrol"]);
    check_fight_targets(&map, &fights, &wheel["fight"]);
    let mut pairs = 0;
    for (key, step) in wheel["astar"].as_object().unwrap() {
        let (a, b) = key.split_once("->").unwrap();
        let parse = |s: &str| {
            let (x, y) = s.split_once(',').unwrap();
            Cell::new(x.parse().unwrap(), y.parse().unwrap())
        };
        assert_eq!(wheel_first_step(parse(a), parse(b)), cell(step), "A* first step {key}");
        pairs += 1;
    }
    assert_eq!(pairs, 10_000);
}

fn check_lists_and_observations(map: &CtfMap, lists: &Value) {
    assert_eq!(map.blue_territory, cells(&lists["blue_territory"]), "blue territory");
    assert_eq!(map.red_territory, cells(&lists["red_territory"]), "red territory");
    assert_eq!(map.obstacles, cells(&lists["obstacle"]), "obstacles");
    for (config, pos, obs, info) in [
        (CtfConfig::one_vs_one(), &lists["pos_1v1"], &lists["obs_1v1"], &lists["info_1v1"]),
        (CtfConfig::two_vs_two(), &lists["pos_2v2"], &lists["obs_2v2"], &lists["info_2v2"]),
    ] {
        let config = CtfConfig { observation: CtfObservation::Flattened, ..config };
        let mut env = CtfEnv::new(config, 0).unwrap();
        let mut ours = vec![0.0; env.obs_dim()];
        let pos = cells(pos);
        env.reset_to(&pos, &vec![false; pos.len()], &mut ours).unwrap();
        let theirs: Vec<f32> = obs.as_array().unwrap().iter().map(|v| v.as_i64().unwrap() as f32).collect();
        assert_eq!(ours, theirs, "flattened observation with {} agents", pos.len());
        let ours_info = serde_json::to_value(env.info()).unwrap();
        for (key, value) in info.as_object().unwrap() {
            let (a, b) = (ours_info[key].as_f64().unwrap(), value.as_f64().unwrap());
            assert!((a - b).abs() < 1e-12, "info {key} with {} agents: ours {a}, wheel {b}", pos.len());
        }
    }
}

fn check_moves(cases: &[MoveCase], wheel: &Value) {
    let mut env1 = CtfEnv::new(CtfConfig::one_vs_one(), 0).unwrap();
    let mut env2 = CtfEnv::new(CtfConfig::two_vs_two(), 0).unwrap();
    let (mut moved, mut blocked) = (0, 0);
    for (k, case) in cases.iter().enumerate() {
        let env = if case.pos.len() == 2 { &mut env1 } else { &mut env2 };
        let mut obs = vec![0.0; env.obs_dim()];
        env.reset_to(&case.pos, &case.dead, &mut obs).unwrap();
        env.apply_moves(&case.actions, &case.order).unwrap();
        assert_eq!(env.positions(), cells(&wheel[k]).as_slice(), "move case {k}");
        for (i, a) in case.actions.iter().enumerate() {
            if *a != Action::Stay && !case.dead[i] {
                if env.positions()[i] == case.pos[i] { blocked += 1 } else { moved += 1 }
            }
        }
    }
    eprintln!("movement: {} cases, {moved} moves made and {blocked} blocked, as in the wheel", cases.len());
    assert!(blocked > 100 && moved > 100);
}

fn check_patrol(map: &CtfMap, wheel: &Value) {
    let enemy = Enemy::new(EnemyKind::Patrol, map, 0.75, AStarMode::Wheel, true);
    assert_eq!(enemy.border(), cells(&wheel["border"]).as_slice(), "patrol border");
    let view = EnemyView { blue: &[], blue_dead: &[] };
    for (key, target) in wheel["targets"].as_object().unwrap() {
        let (x, y) = key.split_once(',').unwrap();
        let pos = Cell::new(x.parse().unwrap(), y.parse().unwrap());
        let expect_draw = target.get("candidates").map(|c| Draw::ChoiceCell { items: cells(c), value: cells(c)[0] });
        let mut draws = ReplayDraws::new(expect_draw.clone().into_iter().collect());
        let ours = enemy.target(map, &view, pos, &mut draws);
        draws.check().unwrap_or_else(|e| panic!("patrol target at {key}: {e}"));
        let expect = match &expect_draw {
            Some(Draw::ChoiceCell { value, .. }) => *value,
            _ => cell(target),
        };
        assert_eq!(ours, expect, "patrol target at {key}");
    }
}

fn check_fight_targets(map: &CtfMap, cases: &[(Cell, Vec<Cell>)], wheel: &Value) {
    let fight = Enemy::new(EnemyKind::Fight, map, 0.75, AStarMode::Wheel, true);
    let patrol_fight = Enemy::new(EnemyKind::PatrolFight, map, 0.75, AStarMode::Wheel, true);
    for (k, (pos, blue)) in cases.iter().enumerate() {
        let view = EnemyView { blue, blue_dead: &[false, false] };
        let mut none = ReplayDraws::default();
        assert_eq!(fight.target(map, &view, *pos, &mut none), cell(&wheel[k]["fight"]), "fight case {k}");
        let pf = &wheel[k]["patrol_fight"];
        let expect_draw = pf.get("candidates").map(|c| Draw::ChoiceCell { items: cells(c), value: cells(c)[0] });
        let mut draws = ReplayDraws::new(expect_draw.clone().into_iter().collect());
        let ours = patrol_fight.target(map, &view, *pos, &mut draws);
        draws.check().unwrap_or_else(|e| panic!("patrol-fight case {k}: {e}"));
        let expect = match &expect_draw {
            Some(Draw::ChoiceCell { value, .. }) => *value,
            _ => cell(pf),
        };
        assert_eq!(ours, expect, "patrol-fight case {k}");
    }
}

const TOL: f64 = 1e-9;

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn vehicle(v: &Value) -> VehicleState {
    let s = floats(v);
    VehicleState { position: [s[0], s[1]], heading: s[2], speed: s[3] }
}

fn close(ours: &[f64], theirs: &[f64], what: &str, max_diff: &mut f64) {
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        let diff = (a - b).abs();
        *max_diff = max_diff.max(diff);
        assert!(diff <= TOL, "{what}[{i}]: ours {a}, highway-env {b} (diff {diff:e})");
    }
}

fn state_vec(s: VehicleState) -> [f64; 4] {
    [s.position[0], s.position[1], s.heading, s.speed]
}

/// The mover's clipped accelerations for a replayed run (ENVS.md §2.12), computed from the
/// draws and the mover's speed before each step.
fn mover_run(start: &Value, goal: Pose, ego_actions: &[[f32; 2]], uniforms: &[f64]) -> (Vec<f64>, Vec<VehicleState>) {
    let draws = uniforms.iter().map(|&v| Draw::Uniform { lo: -1.0, hi: 2.0, value: v }).collect();
    let mut env = ParkingEnv::with_draws(ParkingConfig::default(), ReplayDraws::new(draws)).unwrap();
    let mut obs = [0.0f32; 18];
    env.reset_to(vehicle(&start["ego"]), goal, Some(vehicle(&start["second"])), &mut obs);
    let mut accels = Vec::new();
    let mut states = Vec::new();
    for (a, u) in ego_actions.iter().zip(uniforms) {
        let speed = env.mover().unwrap().speed;
        let mut acc = *u;
        if speed + acc / 5.0 > 5.0 {
            acc = (5.0 - speed) * 5.0;
        }
        if speed + acc / 5.0 < 0.0 {
            acc = -speed * 5.0;
        }
        accels.push(acc);
        let s = env.step(a, &mut obs).unwrap();
        states.push(env.mover().unwrap());
        if s.outcome.is_some() {
            break;
        }
    }
    (accels, states)
}

#[test]
fn parking_trajectories_match_highway_env() {
    let mut d = SeededDraws::new(99);
    let straight = |a: f32, s: f32, n: usize| vec![[a, s]; n];
    let mut cases = vec![
        // Open-loop random actions from the seeded reset state.
        json!({"seed": 0, "steps": 150, "actions": "random", "ego": null, "second": null}),
        json!({"seed": 1, "steps": 150, "actions": "random", "ego": null, "second": null}),
        json!({"seed": 2, "steps": 150, "actions": "random", "ego": null, "second": null}),
        // Full throttle into the east wall, and reversing into the west wall (the signed
        // speed shrinks the bounding-circle margin when reversing).
        json!({"seed": 3, "steps": 80, "actions": straight(1.0, 0.0, 80), "ego": [0.0, 0.0, 0.0, 0.0], "second": null}),
        json!({"seed": 4, "steps": 80, "actions": straight(-1.0, 0.0, 80), "ego": [0.0, 0.0, 0.0, 0.0], "second": null}),
        // A curve into the north wall at an angle.
        json!({"seed": 5, "steps": 80, "actions": straight(0.7, 0.25, 80), "ego": [-5.0, 0.0, 1.2, 0.0], "second": null}),
    ];
    // A second vehicle on the aisle driving at a waiting ego (the project's mover, §2.12).
    let uniforms: Vec<f64> = (0..120).map(|_| d.uniform(-1.0, 2.0)).collect();
    let mover_start =
        json!({"ego": [0.0, 0.0, std::f64::consts::FRAC_PI_2, 0.0], "second": [30.0, 0.0, std::f64::consts::PI, 2.0]});
    let first_goal = Pose { position: [-26.0, 14.0], heading: std::f64::consts::FRAC_PI_2 };
    let waiting = vec![[0.0f32, 0.0]; 120];
    let (accels, _) = mover_run(&mover_start, first_goal, &waiting, &uniforms);
    cases.push(json!({"seed": 6, "steps": accels.len(), "actions": waiting[..accels.len()], "ego": mover_start["ego"],
        "second": {"state": mover_start["second"], "accel": accels}}));

    let out = run_script("parking", "envs/parking.py", &["cases"], &Value::from(cases.clone()).to_string());
    let results: Vec<Value> = serde_json::from_str(&out).unwrap();
    let (mut steps, mut walls, mut crashes, mut max_diff) = (0, 0, 0, 0.0f64);
    for (k, (case, theirs)) in cases.iter().zip(&results).enumerate() {
        let g = floats(&theirs["goal"]);
        let goal = Pose { position: [g[0], g[1]], heading: g[2] };
        let with_second = !case["second"].is_null();
        let actions: Vec<[f32; 2]> = theirs["steps"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| {
                let a = floats(&s["action"]);
                [a[0] as f32, a[1] as f32]
            })
            .collect();
        let draws: Vec<Draw> = if with_second {
            uniforms[..actions.len()].iter().map(|&v| Draw::Uniform { lo: -1.0, hi: 2.0, value: v }).collect()
        } else {
            Vec::new()
        };
        let config = if with_second { ParkingConfig::default() } else { ParkingConfig::parking_v0() };
        let mut env = ParkingEnv::with_draws(config, ReplayDraws::new(draws)).unwrap();
        let mut obs = [0.0f32; 18];
        let second = with_second.then(|| vehicle(&theirs["second"]));
        env.reset_to(vehicle(&theirs["ego"]), goal, second, &mut obs);
        let mut last = None;
        for (t, (a, s)) in actions.iter().zip(theirs["steps"].as_array().unwrap()).enumerate() {
            let at = format!("case {k} step {t}");
            let step = env.step(a, &mut obs).unwrap();
            close(&state_vec(env.ego()), &floats(&s["ego"]), &format!("{at}: ego"), &mut max_diff);
            close(
                &env.observation_f64()[..6],
                &floats(&s["observation"]),
                &format!("{at}: observation"),
                &mut max_diff,
            );
            close(&[step.reward], &[s["reward"].as_f64().unwrap()], &format!("{at}: reward"), &mut max_diff);
            if with_second {
                close(
                    &state_vec(env.mover().unwrap()),
                    &floats(&s["second"]),
                    &format!("{at}: second vehicle"),
                    &mut max_diff,
                );
            }
            assert_eq!(step.crashed, s["crashed"].as_bool().unwrap(), "{at}: crashed");
            assert_eq!(step.terminated, s["terminated"].as_bool().unwrap(), "{at}: terminated");
            assert_eq!(step.truncated, s["truncated"].as_bool().unwrap(), "{at}: truncated");
            assert_eq!(step.is_success, s["is_success"].as_bool().unwrap(), "{at}: is_success");
            steps += 1;
            last = step.outcome;
        }
        walls += usize::from(last == Some(Outcome::Wall));
        crashes += usize::from(last == Some(Outcome::Crash));
    }
    eprintln!(
        "parking: {steps} steps in {} cases equal to highway-env within {max_diff:e} ({walls} wall crashes, {crashes} vehicle crashes)",
        cases.len()
    );
    assert!(walls >= 3, "the wall-crash cases end at a wall");
    assert_eq!(crashes, 1, "the second vehicle hits the waiting ego");
}
