//! `s2act train` interrupted by Ctrl-C: the run finishes its iteration, writes a checkpoint
//! and exits with status 130 and a message saying how to continue; `--resume` then gives the
//! same actor, byte for byte, as a run that was never interrupted.

#![cfg(unix)]

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

fn scratch(name: &str) -> PathBuf {
    let dir = std::env::temp_dir().join(format!("s2act-cli-train-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    dir
}

/// 40 iterations of 512 steps, a checkpoint after every one (so the interrupt can land early).
fn train_args(out: &Path) -> Vec<String> {
    ["train", "--env", "ctf-1v1", "--seed", "5", "--steps", "20480", "--checkpoint-every", "1", "--out"]
        .iter()
        .map(|s| s.to_string())
        .chain([out.display().to_string()])
        .collect()
}

fn train(args: &[String]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_s2act")).args(args).output().expect("running s2act")
}

#[test]
fn train_interrupted_by_ctrl_c_checkpoints_and_resumes_bit_identically() {
    let interrupted = scratch("interrupted");
    let child = Command::new(env!("CARGO_BIN_EXE_s2act"))
        .args(train_args(&interrupted))
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("starting s2act train");
    // The first checkpoint means training is under way and the handler is installed.
    let start = Instant::now();
    while !interrupted.join("checkpoint.json").exists() {
        assert!(start.elapsed() < Duration::from_secs(120), "no checkpoint after two minutes");
        std::thread::sleep(Duration::from_millis(20));
    }
    let kill = Command::new("kill").args(["-INT", &child.id().to_string()]).status().expect("running kill");
    assert!(kill.success());
    let out = child.wait_with_output().expect("waiting for s2act train");
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(130), "{stderr}");
    assert!(stderr.contains("interrupted after iteration"), "{stderr}");
    assert!(stderr.contains("--resume"), "{stderr}");
    let checkpoint = std::fs::read_to_string(interrupted.join("checkpoint.json")).unwrap();
    assert!(!checkpoint.is_empty());

    let mut resume = train_args(&interrupted);
    resume.push("--resume".into());
    let resumed = train(&resume);
    assert!(resumed.status.success(), "{}", String::from_utf8_lossy(&resumed.stderr));

    let straight = scratch("straight");
    let whole = train(&train_args(&straight));
    assert!(whole.status.success(), "{}", String::from_utf8_lossy(&whole.stderr));
    let actor = |dir: &Path| std::fs::read(dir.join("actor.onnx")).unwrap();
    assert!(actor(&interrupted) == actor(&straight), "the resumed run's actor differs from the uninterrupted one");
    let _ = std::fs::remove_dir_all(&interrupted);
    let _ = std::fs::remove_dir_all(&straight);
}
