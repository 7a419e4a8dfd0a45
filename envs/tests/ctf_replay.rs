//! Replays the recorded traces of the gym-multigrid 1.0.0 wheel (`reference/ctf/`)
//! through [`ReplayDraws`] and checks every field of every record: positions and defeated
//! flags before and after, the draws (kind, arguments, order, count), the reward, the
//! termination and truncation flags and the full flattened observation.

use std::path::PathBuf;

use s2act_envs::Cell;
use s2act_envs::ctf::{Action, CtfConfig, CtfEnv, CtfObservation};
use s2act_envs::draw::{ReplayDraws, parse_draw};
use serde_json::Value;

fn reference(name: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("reference");
    dir.join(name)
}

fn cells(v: &Value) -> Vec<Cell> {
    v.as_array()
        .unwrap()
        .iter()
        .map(|c| Cell::new(c[0].as_i64().unwrap() as i32, c[1].as_i64().unwrap() as i32))
        .collect()
}

fn flags(v: &Value) -> Vec<bool> {
    v.as_array().unwrap().iter().map(|b| b.as_bool().unwrap()).collect()
}

struct Replay {
    env: CtfEnv<ReplayDraws>,
    obs: Vec<f32>,
    records: usize,
    draws: usize,
}

impl Replay {
    fn new(config: CtfConfig) -> Replay {
        let env = CtfEnv::with_draws(config, ReplayDraws::default()).unwrap();
        let obs = vec![0.0; env.obs_dim()];
        Replay { env, obs, records: 0, draws: 0 }
    }

    fn feed(&mut self, rec: &Value, at: &str) {
        let draws: Vec<_> = rec["rng"].as_array().unwrap().iter().map(|d| parse_draw(d).unwrap()).collect();
        self.draws += draws.len();
        self.env.draws_mut().extend(draws);
        let _ = at;
    }

    fn check_state(&self, state: &Value, at: &str, one_v_one_blue_lost: Option<bool>) {
        assert_eq!(self.env.positions(), cells(&state["pos"]).as_slice(), "{at}: positions");
        let mut expected = flags(&state["terminated"]);
        if let Some(lost) = one_v_one_blue_lost {
            // The wheel's 1v1 never sets blue's `terminated` attribute (a blue defeat only ends
            // the episode), so the trace always records false; this port marks blue defeated.
            assert!(!expected[0], "{at}: the 1v1 trace never marks blue");
            expected[0] = lost;
        }
        assert_eq!(self.env.dead(), expected.as_slice(), "{at}: defeated flags");
    }

    fn check_obs(&self, rec: &Value, at: &str) {
        let expect: Vec<f32> = rec["obs"].as_array().unwrap().iter().map(|v| v.as_i64().unwrap() as f32).collect();
        assert_eq!(self.obs, expect, "{at}: flattened observation");
    }

    fn record(&mut self, rec: &Value) {
        let at = format!("episode {} step {}", rec["episode"], rec.get("step").unwrap_or(&Value::from(0)));
        self.records += 1;
        self.feed(rec, &at);
        match rec["kind"].as_str().unwrap() {
            "reset" => {
                self.env.reset(&mut self.obs);
                self.check_state(&rec["after"], &at, self.env.config().is_one_vs_one().then_some(false));
            }
            "step" => {
                let before_lost = self.env.config().is_one_vs_one().then_some(false);
                self.check_state(&rec["before"], &format!("{at} (before)"), before_lost);
                let actions: Vec<Action> = match &rec["blue_action"] {
                    Value::Array(a) => {
                        a.iter().map(|v| Action::from_index(v.as_u64().unwrap() as usize).unwrap()).collect()
                    }
                    v => vec![Action::from_index(v.as_u64().unwrap() as usize).unwrap()],
                };
                let step = self.env.step(&actions, &mut self.obs).unwrap();
                let lost = self.env.config().is_one_vs_one().then_some(step.events.battles_lost > 0);
                self.check_state(&rec["after"], &at, lost);
                assert_eq!(step.reward, rec["reward"].as_f64().unwrap(), "{at}: reward");
                assert_eq!(step.terminated, rec["terminated"].as_bool().unwrap(), "{at}: terminated");
                assert_eq!(step.truncated, rec["truncated"].as_bool().unwrap(), "{at}: truncated");
                assert_eq!(step.outcome.is_some(), step.terminated || step.truncated, "{at}: outcome");
            }
            other => panic!("{at}: unknown record kind {other}"),
        }
        self.check_obs(rec, &at);
        if let Err(e) = self.env.draws_mut().check() {
            panic!("{at}: {e}");
        }
    }
}

fn replay(file: &str, config: CtfConfig) -> (usize, usize) {
    let text = std::fs::read_to_string(reference(file)).unwrap();
    let mut r = Replay::new(config);
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        r.record(&serde_json::from_str(line).unwrap());
    }
    (r.records, r.draws)
}

#[test]
fn replay_trace_1v1_random_walk() {
    let config = CtfConfig { observation: CtfObservation::Flattened, ..CtfConfig::one_vs_one() };
    let (records, draws) = replay("ctf/trace_1v1_rw.jsonl", config);
    assert_eq!((records, draws), (1466, 1498));
}

#[test]
fn replay_trace_2v2_patrol() {
    let config = CtfConfig { observation: CtfObservation::Flattened, ..CtfConfig::two_vs_two() };
    let (records, draws) = replay("ctf/trace_2v2_patrol.jsonl", config);
    assert_eq!((records, draws), (1741, 6985));
}
