//! Running the Python reference implementations (onnxruntime, nengo-loihi, gym-multigrid,
//! highway-env) from tests.
//!
//! Each suite names an environment with a `tests/interop/requirements-NAME.txt`; the first
//! test that needs it creates it through `tests/interop/setup.py` (idempotent and locked, the
//! same script `.ci/run` calls), so `cargo test --workspace` works on a fresh machine. A
//! missing Python or a failed install fails the test: interop checks never pass silently.

use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};

use crate::workspace_root;

/// The python interpreter of environment `name`, creating the environment if needed.
///
/// # Panics
/// If the environment cannot be created; the message says how to reproduce by hand.
pub fn python(name: &str) -> PathBuf {
    let setup = workspace_root().join("tests/interop/setup.py");
    let out = Command::new("python3")
        .arg(&setup)
        .arg(name)
        .stderr(Stdio::inherit())
        .output()
        .unwrap_or_else(|e| panic!("cannot run python3 for the interop environment `{name}`: {e}"));
    assert!(
        out.status.success(),
        "creating the interop environment `{name}` failed; run `python3 {} {name}` to see why",
        setup.display()
    );
    let path = String::from_utf8(out.stdout).expect("setup.py prints a UTF-8 path");
    PathBuf::from(path.trim())
}

/// Runs `tests/interop/SCRIPT` with environment `env`'s python, feeding `stdin`, and returns
/// its standard output. Fails the test (with the script's stderr) if the script fails.
pub fn run_script(env: &str, script: &str, args: &[&str], stdin: &str) -> String {
    let python = python(env);
    let path = workspace_root().join("tests/interop").join(script);
    let mut child = Command::new(&python)
        .arg(&path)
        .args(args)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap_or_else(|e| panic!("cannot start {}: {e}", python.display()));
    // Feed stdin from a thread so a script that exits early shows its error instead of
    // failing the test with a broken pipe.
    let mut pipe = child.stdin.take().expect("piped");
    let input = stdin.to_string();
    let feeder = std::thread::spawn(move || pipe.write_all(input.as_bytes()));
    let out = child.wait_with_output().expect("waiting for the script");
    let _ = feeder.join();
    assert!(out.status.success(), "{script} failed:\n{}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8(out.stdout).expect("the script prints UTF-8")
}
