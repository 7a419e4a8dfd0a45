//! Reproduces `reference/parking/parking_trace.jsonl` (highway-env 1.12.1
//! `parking-v0`, 5 seeds, an open-loop action sequence) to 1e-9: ego pose and speed, crash
//! flag, observation, desired goal, reward, termination, truncation and success, per step.

#![allow(clippy::print_stderr)] // the largest difference is reported for the record

use std::cell::Cell;
use std::path::PathBuf;

use s2act_envs::parking::{ParkingConfig, ParkingEnv, Pose, VehicleState};
use serde_json::Value;

const TOL: f64 = 1e-9;

thread_local! {
    static MAX_DIFF: Cell<f64> = const { Cell::new(0.0) };
}

fn reference(name: &str) -> PathBuf {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let dir = root.join("reference");
    dir.join(name)
}

fn floats(v: &Value) -> Vec<f64> {
    v.as_array().unwrap().iter().map(|x| x.as_f64().unwrap()).collect()
}

fn close(ours: &[f64], theirs: &[f64], what: &str, at: &str) {
    assert_eq!(ours.len(), theirs.len(), "{at}: {what} length");
    for (i, (a, b)) in ours.iter().zip(theirs).enumerate() {
        MAX_DIFF.with(|m| m.set(m.get().max((a - b).abs())));
        assert!((a - b).abs() <= TOL, "{at}: {what}[{i}]: ours {a}, highway-env {b} (diff {:e})", (a - b).abs());
    }
}

fn ego_vec(s: VehicleState) -> [f64; 4] {
    [s.position[0], s.position[1], s.heading, s.speed]
}

#[test]
fn parking_trace_matches_highway_env_to_1e9() {
    let text = std::fs::read_to_string(reference("parking/parking_trace.jsonl")).unwrap();
    let mut env = ParkingEnv::new(ParkingConfig::parking_v0(), 0).unwrap();
    let mut obs = [0.0f32; 12];
    let (mut steps, mut crashes, mut resets) = (0, 0, 0);
    for line in text.lines().filter(|l| !l.trim().is_empty()) {
        let rec: Value = serde_json::from_str(line).unwrap();
        let at = format!("seed {} t {}", rec["seed"], rec.get("t").unwrap_or(&Value::from("reset")));
        match rec["kind"].as_str().unwrap() {
            "reset" => {
                resets += 1;
                let e = floats(&rec["ego"]);
                let g = floats(&rec["goal"]);
                let ego = VehicleState { position: [e[0], e[1]], heading: e[2], speed: e[3] };
                env.reset_to(ego, Pose { position: [g[0], g[1]], heading: g[2] }, None, &mut obs);
                let o = env.observation_f64();
                close(&o[..6], &floats(&rec["observation"]), "observation", &at);
                close(&o[6..12], &floats(&rec["desired_goal"]), "desired_goal", &at);
            }
            "step" => {
                steps += 1;
                let a = floats(&rec["action"]);
                let step = env.step(&[a[0] as f32, a[1] as f32], &mut obs).unwrap();
                close(&ego_vec(env.ego()), &floats(&rec["ego"]), "ego [x, y, heading, speed]", &at);
                close(&env.observation_f64()[..6], &floats(&rec["observation"]), "observation", &at);
                close(&[step.reward], &[rec["reward"].as_f64().unwrap()], "reward", &at);
                assert_eq!(step.crashed, rec["crashed"].as_bool().unwrap(), "{at}: crashed");
                assert_eq!(step.terminated, rec["terminated"].as_bool().unwrap(), "{at}: terminated");
                assert_eq!(step.truncated, rec["truncated"].as_bool().unwrap(), "{at}: truncated");
                assert_eq!(step.is_success, rec["is_success"].as_bool().unwrap(), "{at}: is_success");
                crashes += usize::from(step.crashed);
            }
            other => panic!("{at}: unknown record kind {other}"),
        }
    }
    eprintln!("parking trace: {steps} steps of {resets} seeds, largest difference {:e}", MAX_DIFF.with(Cell::get));
    assert_eq!((resets, steps), (5, 145));
    assert!(crashes >= 1, "the trace includes a wall crash");
}
