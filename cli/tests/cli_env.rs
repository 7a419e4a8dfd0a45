//! Runs `s2act env stats` and `s2act env render`: JSON keys, GIF output, and the errors for
//! bad arguments (unknown environment or enemy, enemy on parking, a bad map file).

use std::process::{Command, Output};

fn s2act(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2act")).args(args).output().expect("running s2act")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

#[test]
fn env_stats_json_has_the_documented_keys() {
    for env in ["ctf-1v1", "ctf-2v2", "parking"] {
        for policy in ["random", "heuristic"] {
            let o =
                s2act(&["env", "stats", "--env", env, "--policy", policy, "--episodes", "20", "--seed", "3", "--json"]);
            assert!(o.status.success(), "{env} {policy}: {}", stderr(&o));
            let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
            let keys: Vec<&str> = v.as_object().unwrap().keys().map(String::as_str).collect();
            assert_eq!(keys, ["episodes", "mean_length", "mean_return", "outcomes", "steps_per_s"], "{env}");
            assert_eq!(v["episodes"], 20);
            let total: f64 = v["outcomes"].as_object().unwrap().values().map(|f| f.as_f64().unwrap()).sum();
            assert!((total - 1.0).abs() < 1e-12, "{env}: outcome fractions sum to {total}");
            assert!(v["steps_per_s"].as_f64().unwrap() > 0.0);
        }
    }
}

#[test]
fn env_stats_is_reproducible_from_the_seed() {
    let run = || {
        s2act(&["env", "stats", "--env", "ctf-2v2", "--enemy", "fight", "--episodes", "50", "--seed", "9", "--json"])
    };
    let strip = |o: Output| {
        let mut v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
        v.as_object_mut().unwrap().remove("steps_per_s");
        v
    };
    assert_eq!(strip(run()), strip(run()));
}

#[test]
fn env_render_writes_a_gif() {
    let dir = std::env::temp_dir().join(format!("s2act-cli-env-{}", std::process::id()));
    for env in ["ctf-1v1", "parking"] {
        let out = dir.join(format!("{env}.gif"));
        let o = s2act(&[
            "env",
            "render",
            "--env",
            env,
            "--seed",
            "1",
            "--policy",
            "heuristic",
            "--out",
            out.to_str().unwrap(),
        ]);
        assert!(o.status.success(), "{env}: {}", stderr(&o));
        let bytes = std::fs::read(&out).unwrap();
        assert_eq!(&bytes[..6], b"GIF89a", "{env}");
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn env_errors_name_the_argument() {
    let o = s2act(&["env", "stats", "--env", "ctf-3v3"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(
        stderr(&o).contains("unknown environment `ctf-3v3`; valid names: ctf-1v1, ctf-2v2, parking"),
        "{}",
        stderr(&o)
    );
    let o = s2act(&["env", "stats", "--env", "ctf-1v1", "--enemy", "roomba"]);
    assert!(stderr(&o).contains("valid names: random-walk, patrol, patrol-fight, fight, capture"), "{}", stderr(&o));
    let o = s2act(&["env", "stats", "--env", "parking", "--enemy", "patrol"]);
    assert!(stderr(&o).contains("--enemy applies to the capture-the-flag environments only"), "{}", stderr(&o));
    let map = std::env::temp_dir().join(format!("s2act-bad-map-{}.txt", std::process::id()));
    std::fs::write(&map, "0 1 4\n0 9 5\n").unwrap();
    let o = s2act(&["env", "stats", "--env", "ctf-1v1", "--map", map.to_str().unwrap(), "--episodes", "1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains(&format!("{}:2:3: `9` is not a map code", map.display())), "{}", stderr(&o));
    let _ = std::fs::remove_file(&map);
}

#[test]
fn env_render_runs_an_onnx_actor() {
    let root = std::path::PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().unwrap().to_path_buf();
    let model = root.join("tests/cases/onnx/actor-relu-6-64-64-5.onnx");
    let out = std::env::temp_dir().join(format!("s2act-cli-model-{}.gif", std::process::id()));
    let (model, out_s) = (model.to_str().unwrap(), out.to_str().unwrap());
    let o = s2act(&["env", "render", "--env", "ctf-1v1", "--seed", "2", "--model", model, "--out", out_s]);
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(&std::fs::read(&out).unwrap()[..6], b"GIF89a");
    let _ = std::fs::remove_file(&out);
    // A 6-input actor cannot drive the 18-value parking observation: the error says so.
    let o = s2act(&["env", "render", "--env", "parking", "--model", model, "--out", out_s]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("expected shape f32[batch,6], found [1, 18]"), "{}", stderr(&o));
}
