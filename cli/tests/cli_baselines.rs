//! The baselines end to end through the CLI (issue 15): `s2act train --method` writes each
//! method's run directory and actor file, `eval --model` reads every one of them, PopSAN's
//! NIR compiles with `s2act-compile` and `fidelity` compares it with its spiking float model,
//! and a sweep with `methods` puts their rows, targets and per-seed results in the report.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn run(bin: &str, args: &[&str]) -> Output {
    Command::new(bin).args(args).output().expect("running the binary")
}

fn ok(o: Output, what: &str) -> String {
    assert!(o.status.success(), "{what} failed:\n{}", String::from_utf8_lossy(&o.stderr));
    String::from_utf8_lossy(&o.stdout).into_owned()
}

fn s2act(args: &[&str]) -> String {
    ok(run(env!("CARGO_BIN_EXE_s2act"), args), &args.join(" "))
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-cli-baselines-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn train(dir: &Path, method: &str, env: &str) -> PathBuf {
    let out = dir.join(format!("{method}-{env}"));
    let o = out.to_str().unwrap();
    let summary: Value = serde_json::from_str(&s2act(&[
        "train", "--method", method, "--env", env, "--steps", "2048", "--out", o, "--json",
    ]))
    .unwrap();
    assert_eq!(summary["method"], method);
    assert_eq!(summary["env_steps"], 2048);
    for f in ["metrics.csv", "curve.png", "config.json", "calibration.json", "checkpoint.json"] {
        assert!(out.join(f).exists(), "{method}: {f} missing");
    }
    let config: Value = serde_json::from_str(&std::fs::read_to_string(out.join("config.json")).unwrap()).unwrap();
    assert_eq!(config["method"], method);
    out
}

fn eval(model: &Path, env: &str) -> Value {
    let m = model.to_str().unwrap();
    serde_json::from_str(&s2act(&["eval", "--model", m, "--env", env, "--episodes", "8", "--json"])).unwrap()
}

#[test]
fn every_method_trains_writes_its_actor_and_evaluates() {
    let dir = scratch("methods");
    for (method, file) in
        [("ann", "actor.onnx"), ("popsan", "actor.nir"), ("rsnn", "actor.json"), ("hybrid-snn", "actor.json")]
    {
        let out = train(&dir, method, "ctf-1v1");
        let report = eval(&out.join(file), "ctf-1v1");
        assert_eq!(report["episodes"], 8, "{method}");
        assert!(report["outcomes"]["flag_capture"].is_number(), "{method}: {report}");
    }
    let popsan = train(&dir, "popsan", "parking");
    assert_eq!(eval(&popsan.join("actor.nir"), "parking")["episodes"], 8);
    // A model of another scenario is refused by name.
    let wrong = run(
        env!("CARGO_BIN_EXE_s2act"),
        &["eval", "--model", popsan.join("actor.nir").to_str().unwrap(), "--env", "ctf-1v1", "--episodes", "1"],
    );
    assert!(!wrong.status.success());
    assert!(String::from_utf8_lossy(&wrong.stderr).contains("trained on parking"));
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn popsan_compiles_to_the_chip_and_fidelity_compares_it_with_its_float_model() {
    let dir = scratch("popsan-chip");
    let out = train(&dir, "popsan", "ctf-1v1");
    let (nir, program) = (out.join("actor.nir"), out.join("program.json"));
    ok(
        run(env!("CARGO_BIN_EXE_s2act-compile"), &[nir.to_str().unwrap(), "-o", program.to_str().unwrap()]),
        "s2act-compile actor.nir",
    );
    let p: Value = serde_json::from_str(&std::fs::read_to_string(&program).unwrap()).unwrap();
    assert_eq!(p["format_version"], 4);
    assert_eq!((p["timesteps"].as_u64(), p["warmup"].as_u64()), (Some(8), Some(3)));
    assert_eq!(p["inputs"][0]["encoding"]["kind"], "population");
    assert!(p["outputs"][0]["host_affine"].is_object());
    let calib = out.join("calibration.json");
    let f: Value = serde_json::from_str(&s2act(&[
        "fidelity",
        program.to_str().unwrap(),
        "--model",
        nir.to_str().unwrap(),
        "--observations",
        calib.to_str().unwrap(),
        "--json",
    ]))
    .unwrap();
    // A barely trained network: the chip must still take the float model's action almost
    // always (the trained ones reach 99 %; docs in the README).
    let agreement = f["argmax_agreement"].as_f64().unwrap();
    assert!(agreement > 0.9, "agreement {agreement}");
    let chip: Value = serde_json::from_str(&s2act(&[
        "eval",
        "--program",
        program.to_str().unwrap(),
        "--env",
        "ctf-1v1",
        "--episodes",
        "8",
        "--json",
    ]))
    .unwrap();
    assert!(chip["chip"]["energy_j"]["total"].as_f64().unwrap() > 0.0);
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn a_sweep_with_baselines_reports_their_rows_and_targets() {
    let dir = scratch("sweep");
    let spec = dir.join("spec.toml");
    std::fs::write(
        &spec,
        "scenarios = [\"ctf-1v1\"]\nseeds = [1]\nmethods = [\"s2act\", \"popsan\"]\ntimesteps = 16\n\
         encodings = [\"spike\"]\nepisodes = 4\n[train]\ntotal_timesteps = 2048\n",
    )
    .unwrap();
    let out = dir.join("out");
    s2act(&["sweep", spec.to_str().unwrap(), "--out", out.to_str().unwrap(), "--json"]);
    let report: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(report["settings"]["methods"], serde_json::json!(["s2act", "popsan"]));
    let scenario = &report["scenarios"][0];
    let popsan = &scenario["baselines"][0];
    assert_eq!(popsan["method"], "popsan");
    assert_eq!(popsan["rows"].as_array().unwrap().len(), 2, "float and chip rows");
    assert!(popsan["seeds"][0]["chip"]["agreement"].is_number());
    let targets: Vec<&str> =
        report["targets"].as_array().unwrap().iter().map(|t| t["target"].as_str().unwrap()).collect();
    for want in ["PopSAN reaches the paper's", "takes its spiking float model's action", "trains faster than PopSAN"] {
        assert!(targets.iter().any(|t| t.contains(want)), "no target `{want}` in {targets:?}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("PopSAN chip (simulated Loihi)") && md.contains("RSNN (paper)"), "{md}");
    assert!(out.join("training-success-ctf-1v1.png").exists());
    std::fs::remove_dir_all(&dir).unwrap();
}
