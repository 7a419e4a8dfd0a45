//! Fuzzes the environment configurations of `s2act-envs` (capture-the-flag and parking): the
//! configuration text (a scenario name with an optional enemy policy as the CLI takes them,
//! or an `EnvConfig` as JSON or TOML), the CtF map text format (`CtfMap::parse`), building the
//! environment with a seed, and a few hundred steps with actions derived from the input
//! (valid, invalid and heuristic ones, with resets). No input may panic, and the interface's
//! promises must hold: a JSON-serialized configuration reloads equal, `obs_layout` names
//! `obs_dim` values, `check_action` agrees with `step`, an outcome is reported exactly when an
//! episode ends and is one of `possible_outcomes`, and a finished episode refuses to step.
//!
//! Input: `CONFIG \n%%\n MAP \n%%\n TAIL`, each part optional; the first 8 bytes of TAIL are
//! the seed, the rest drive the actions. A configuration's `map_path` is never read (the
//! fuzzer must not open files): the MAP part replaces it, or the embedded `board_wall.txt`
//! when MAP is empty and a path was given.
//! Run: `cargo fuzz run -O env_config -- -max_total_time=600`.

#![no_main]

use libfuzzer_sys::fuzz_target;
use s2act_envs::ctf::CtfEnv;
use s2act_envs::ctf::enemy::EnemyKind;
use s2act_envs::ctf::map::{BOARD_WALL_TXT, CtfMap};
use s2act_envs::draw::SeededDraws;
use s2act_envs::policy::Heuristic;
use s2act_envs::{ActionError, ActionSpace, Env, EnvConfig, Scenario};

/// Steps per input, over as many episodes as they take.
const STEPS: usize = 300;
/// Parking physics frames per policy step above which stepping is skipped: validation has no
/// upper bound on `simulation_frequency / policy_frequency`, and 4e9 frames per step would
/// stall the fuzzer without telling anything about panics.
const MAX_FRAMES_PER_STEP: u32 = 1000;

fn split3(data: &[u8]) -> (&[u8], &[u8], &[u8]) {
    const SEP: &[u8] = b"\n%%\n";
    let find = |d: &[u8]| d.windows(SEP.len()).position(|w| w == SEP);
    let Some(i) = find(data) else { return (data, &[], &[]) };
    let (config, rest) = (&data[..i], &data[i + SEP.len()..]);
    let Some(j) = find(rest) else { return (config, rest, &[]) };
    (config, &rest[..j], &rest[j + SEP.len()..])
}

/// The configuration the text names: `scenario [enemy]`, or an `EnvConfig` in JSON or TOML.
fn parse_config(text: &str) -> Option<EnvConfig> {
    let words: Vec<&str> = text.split_whitespace().collect();
    if let [name, rest @ ..] = words.as_slice()
        && rest.len() <= 1
        && let Ok(scenario) = name.parse::<Scenario>()
    {
        let mut config = scenario.config();
        if let Some(enemy) = rest.first() {
            let enemy = enemy.parse::<EnemyKind>().ok()?;
            match &mut config {
                EnvConfig::Ctf(c) => c.enemy = enemy,
                EnvConfig::Parking(_) => return None,
            }
        }
        return Some(config);
    }
    serde_json::from_str::<EnvConfig>(text).ok().or_else(|| toml::from_str::<EnvConfig>(text).ok())
}

/// A cursor over the action bytes (cycling; never empty).
struct Bytes<'a> {
    data: &'a [u8],
    at: usize,
}

impl Bytes<'_> {
    fn next(&mut self) -> u8 {
        let b = self.data[self.at % self.data.len()];
        self.at += 1;
        b
    }
}

fuzz_target!(|data: &[u8]| {
    let (config_bytes, map_bytes, tail) = split3(data);
    let config_text = String::from_utf8_lossy(config_bytes);
    let map_text = String::from_utf8_lossy(map_bytes);

    // The map parser on its own: errors must format.
    let parsed_map = if map_text.trim().is_empty() {
        None
    } else {
        match CtfMap::parse(&map_text, "<fuzz>") {
            Ok(map) => {
                assert_eq!(map.n_cells(), (map.width() * map.height()) as usize);
                assert!(map.contains(map.blue_flag) && map.contains(map.red_flag));
                Some(map)
            }
            Err(e) => {
                assert!(!e.to_string().is_empty());
                return;
            }
        }
    };

    let Some(mut config) = parse_config(&config_text) else { return };

    // A configuration that serializes to JSON and parses back must be the same configuration
    // (non-finite floats, only reachable from TOML, serialize as `null` and do not parse back).
    let json = serde_json::to_string(&config).expect("configurations serialize");
    if let Ok(back) = serde_json::from_str::<EnvConfig>(&json) {
        assert!(back == config, "EnvConfig JSON round trip changed the configuration: {json}");
    }

    let mut seed = [0u8; 8];
    let (seed_bytes, action_bytes) = tail.split_at(tail.len().min(8));
    seed[..seed_bytes.len()].copy_from_slice(seed_bytes);
    let seed = u64::from_le_bytes(seed);

    let built = match &mut config {
        EnvConfig::Ctf(c) => {
            let path_given = c.map_path.take().is_some();
            let map = match parsed_map {
                Some(map) => Some(map),
                None if path_given => Some(CtfMap::parse(BOARD_WALL_TXT, "board_wall.txt").expect("embedded map")),
                None => None,
            };
            match map {
                Some(map) => CtfEnv::with_map(c.clone(), map, SeededDraws::new(seed))
                    .map(|e| Env::Ctf(Box::new(e)))
                    .map_err(|e| e.to_string()),
                None => config.build(seed).map_err(|e| e.to_string()),
            }
        }
        EnvConfig::Parking(_) => config.build(seed).map_err(|e| e.to_string()),
    };
    let mut env = match built {
        Ok(env) => env,
        Err(message) => {
            assert!(!message.is_empty());
            return;
        }
    };

    let obs_dim = env.obs_dim();
    let layout = env.obs_layout();
    assert_eq!(layout.names.len(), obs_dim, "obs_layout names {} values, obs_dim is {obs_dim}", layout.names.len());
    let space = env.action_space();
    match (&space, &env, &config) {
        (ActionSpace::Discrete(heads), Env::Ctf(e), EnvConfig::Ctf(c)) => {
            assert!(heads.len() == c.num_blue && heads.len() == e.num_blue() && heads.iter().all(|&n| n == 5));
        }
        (ActionSpace::Continuous(2), Env::Parking(_), EnvConfig::Parking(_)) => {}
        other => panic!("action space {:?} does not fit the environment", other.0),
    }
    if let (Env::Parking(_), EnvConfig::Parking(c)) = (&env, &config)
        && c.simulation_frequency / c.policy_frequency > MAX_FRAMES_PER_STEP
    {
        let mut obs = vec![0.0f32; obs_dim];
        env.reset(&mut obs);
        return;
    }
    let possible = config.possible_outcomes();

    let mut bytes = Bytes { data: if action_bytes.is_empty() { &[0] } else { action_bytes }, at: 0 };
    let mut heuristic = Heuristic::new(&env);
    let mut obs = vec![0.0f32; obs_dim];
    let mut action = vec![0.0f32; space.dim()];
    env.reset(&mut obs);
    let mut checked_over = false;
    for _ in 0..STEPS {
        let mode = bytes.next();
        if mode < 64 {
            heuristic.act(&env, &mut action);
        } else {
            for a in action.iter_mut() {
                let b = bytes.next();
                *a = match (&space, b) {
                    (ActionSpace::Discrete(_), 0..=249) => f32::from(b % 5),
                    (ActionSpace::Discrete(_), 250) => 5.0,
                    (ActionSpace::Discrete(_), 251) => -1.0,
                    (ActionSpace::Discrete(_), 252) => 2.5,
                    (ActionSpace::Discrete(_), 253) => 0.5,
                    (_, 254) => f32::NAN,
                    (_, 255) => f32::INFINITY,
                    (ActionSpace::Continuous(_), _) => (f32::from(b) - 127.0) / 100.0,
                };
            }
        }
        let checked = env.check_action(&action);
        match env.step(&action, &mut obs) {
            Ok(step) => {
                assert!(checked.is_ok(), "check_action refused {action:?} ({checked:?}) but step took it");
                let ended = step.terminated || step.truncated;
                assert_eq!(step.outcome.is_some(), ended, "outcome {:?} for {step:?}", step.outcome);
                if let Some(outcome) = step.outcome {
                    assert!(possible.contains(&outcome), "outcome {outcome} is not among {possible:?}");
                }
                if ended {
                    if let Env::Ctf(e) = &env {
                        let _ = (e.info(), e.episode_events());
                    }
                    if !checked_over {
                        checked_over = true;
                        let again = env.step(&action, &mut obs);
                        assert!(
                            matches!(again, Err(ActionError::EpisodeOver)),
                            "a finished episode stepped: {again:?}"
                        );
                    }
                    env.reset(&mut obs);
                    heuristic.reset();
                }
            }
            Err(e) => {
                assert!(checked.is_err(), "check_action accepted {action:?} but step refused it: {e}");
                assert!(!e.to_string().is_empty());
            }
        }
    }
});
