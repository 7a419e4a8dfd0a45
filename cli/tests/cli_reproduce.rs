//! Runs `s2act reproduce` end to end on a tiny budget (two seeds of 2048 training steps,
//! a few episodes), then checks the report against itself and against `s2act eval`, run
//! separately on the files the report wrote: the float and chip evaluations agree with it
//! exactly, a second `reproduce` reuses the runs and gives the same numbers, and bad
//! options and mismatched programs are clear errors.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use serde_json::Value;

fn s2act(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2act")).args(args).output().expect("running s2act")
}

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-cli-reproduce-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

fn reproduce(out: &Path) -> Value {
    let o = s2act(&[
        "reproduce",
        "--out",
        out.to_str().unwrap(),
        "--scenarios",
        "ctf-1v1",
        "--seeds",
        "1,2",
        "--steps",
        "2048",
        "--episodes",
        "40",
        "--timesteps",
        "32",
        "--sweep",
        "8,32",
        "--sweep-episodes",
        "12",
        "--json",
    ]);
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

fn eval_json(args: &[&str]) -> Value {
    let o = s2act(&[&["eval", "--env", "ctf-1v1", "--episodes", "40", "--seed", "100", "--json"], args].concat());
    assert!(o.status.success(), "{}", stderr(&o));
    serde_json::from_slice(&o.stdout).unwrap()
}

#[test]
fn reproduce_writes_a_consistent_report_and_reuses_its_runs() {
    let out = scratch("tiny");
    let report = reproduce(&out);
    let on_disk: Value = serde_json::from_str(&std::fs::read_to_string(out.join("report.json")).unwrap()).unwrap();
    assert_eq!(on_disk["scenarios"], report["scenarios"]);
    let sc = &report["scenarios"][0];
    assert_eq!(sc["scenario"], "ctf-1v1");
    assert_eq!(sc["train_steps"], 2048);
    let rows: Vec<&Value> = ["float", "chip_spike", "chip_bias", "chip_rate"].iter().map(|k| &sc["rows"][k]).collect();
    let methods: Vec<&str> = rows.iter().map(|r| r["method"].as_str().unwrap()).collect();
    assert_eq!(
        methods,
        ["S2Act float", "S2Act chip (simulated Loihi)", "S2Act chip, bias input", "S2Act chip, on-chip rate input"]
    );
    for row in &rows {
        let total: f64 = row["outcomes"].as_array().unwrap().iter().map(|o| o[1]["mean"].as_f64().unwrap()).sum();
        assert!((total - 100.0).abs() < 1e-9, "{row}");
        assert!(row["mint_ms"]["mean"].as_f64().unwrap() > 0.0, "{row}");
    }
    for chip in &rows[1..] {
        assert!(chip["epi_j"]["mean"].as_f64().unwrap() > 0.0, "{chip}");
        assert!(chip["sim_wall_ms"]["mean"].as_f64().unwrap() > 0.0, "{chip}");
    }
    assert!(rows[0]["epi_j"].is_null() && rows[0]["mtrt_h"]["mean"].as_f64().unwrap() > 0.0);
    let sweep = sc["sweep"].as_array().unwrap();
    assert_eq!(sweep.len(), 6, "two T values × three encodings (bias, rate, host spikes)");
    // Every chip program was calibrated on the simulator, and its held-out error is reported.
    for k in ["chip_spike", "chip_bias", "chip_rate"] {
        let c = &sc["seeds"][0][k]["calibration"];
        assert!(c["held_out_observations"].as_u64().unwrap() > 0, "{c}");
        for when in ["before", "after"] {
            assert!(c[when]["gain"].as_f64().unwrap().is_finite(), "{c}");
            assert!(c[when]["relative_rmse"].as_f64().unwrap() >= 0.0, "{c}");
        }
    }
    let plots: Vec<&str> = sc["plots"].as_array().unwrap().iter().map(|p| p.as_str().unwrap()).collect();
    for enc in ["spike", "bias", "rate"] {
        assert!(plots.contains(&format!("fidelity-ctf-1v1-{enc}.png").as_str()), "{plots:?}");
    }
    // The headline gap is the default (spike) row's.
    let success_pct = |row: &str| {
        let outcomes = sc["rows"][row]["outcomes"].as_array().unwrap();
        outcomes.iter().find(|o| o[0] == sc["success"]).unwrap()[1]["mean"].as_f64().unwrap()
    };
    let gap = success_pct("chip_spike") - success_pct("float");
    assert!((sc["chip_minus_float_pp"].as_f64().unwrap() - gap).abs() < 1e-9, "{sc}");
    let chip_ms =
        |t: u64| sweep.iter().find(|p| p["timesteps"] == t && p["encoding"] == "bias").unwrap()["chip_ms"].as_f64();
    assert!(chip_ms(32).unwrap() > chip_ms(8).unwrap(), "a longer window takes longer");
    for plot in sc["plots"].as_array().unwrap().iter().chain(report["plots"].as_array().unwrap()) {
        let bytes = std::fs::read(out.join(plot.as_str().unwrap())).unwrap();
        assert_eq!(&bytes[..8], b"\x89PNG\r\n\x1a\n", "{plot}");
    }
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(md.contains("| S2Act (paper) | Loihi | 0.033 | 27 |"), "{md}");
    assert!(md.contains("| S2Act chip (simulated Loihi) |"), "{md}");
    assert!(md.contains("![outcomes.png](outcomes.png)"), "{md}");

    // `s2act eval` on the files the report wrote gives the report's numbers.
    let seed1 = &sc["seeds"][0];
    let run = PathBuf::from(seed1["run_dir"].as_str().unwrap());
    let float = eval_json(&["--model", run.join("actor.onnx").to_str().unwrap()]);
    assert_eq!(float["outcomes"], seed1["float"]["outcomes"]);
    let chip = eval_json(&["--program", run.join("program-T32-bias.json").to_str().unwrap()]);
    assert_eq!(chip["outcomes"], seed1["chip_bias"]["outcomes"]);
    assert_eq!(chip["chip"]["energy_j"], seed1["chip_bias"]["chip"]["energy_j"]);
    assert_eq!(chip["chip"]["profile"], "sana-fe");
    assert_eq!(chip["chip"]["timesteps"], 32);

    // A second run reuses the trained runs (same training time) and reproduces every number.
    let again = reproduce(&out);
    for (a, b) in sc["seeds"].as_array().unwrap().iter().zip(again["scenarios"][0]["seeds"].as_array().unwrap()) {
        assert_eq!(a["train_wall_s"], b["train_wall_s"]);
        for k in ["float", "chip_spike", "chip_bias", "chip_rate"] {
            assert_eq!(a[k]["outcomes"], b[k]["outcomes"], "{k}");
            assert_eq!(a[k]["mean_return"], b[k]["mean_return"], "{k}");
        }
    }
    std::fs::remove_dir_all(&out).unwrap();
}

#[test]
fn bad_reproduce_options_and_mismatched_programs_are_clear_errors() {
    let out = scratch("bad");
    let o = s2act(&["reproduce", "--out", out.to_str().unwrap(), "--seeds", "1,1"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("--seeds lists a seed twice"), "{}", stderr(&o));
    let o = s2act(&["reproduce", "--out", out.to_str().unwrap(), "--sweep", "8,0"]);
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("T = 0"), "{}", stderr(&o));
    let o = s2act(&["reproduce", "--scenarios", "ctf-3v3"]);
    assert_eq!(o.status.code(), Some(2));

    // A ctf-1v1 program (30 observation values) run against parking.
    let program =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/cases/programs/actor-soft-rellif-plain-30-64-64-5.program.json");
    let o = s2act(&["eval", "--program", program, "--env", "parking", "--episodes", "2"]);
    assert_eq!(o.status.code(), Some(2));
    let e = stderr(&o);
    assert!(e.contains("the program reads 30 observation values, the environment gives"), "{e}");
}
