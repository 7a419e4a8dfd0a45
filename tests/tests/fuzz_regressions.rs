//! Inputs the fuzzers (`fuzz/`) or a reading of the code under them found to panic the
//! libraries, kept in `fuzz/regressions/<target>/` (each described in its README): every one
//! must now load or be refused with an error. The test profile has overflow checks on, so an
//! arithmetic overflow on the way fails here as it did under `cargo fuzz run -a`.

use std::path::PathBuf;

fn regressions(target: &str) -> Vec<PathBuf> {
    let dir = s2act_tests::workspace_root().join("fuzz/regressions").join(target);
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .map(|e| e.unwrap().path())
        .filter(|p| p.extension().is_some_and(|e| e == "json"))
        .collect();
    files.sort();
    assert!(!files.is_empty(), "no regression inputs in {}", dir.display());
    files
}

#[test]
fn fuzz_program_loader_regressions_are_refused_without_panicking() {
    for path in regressions("load_program") {
        let text = std::fs::read_to_string(&path).unwrap();
        let result = s2act_ir::program::Program::from_json(&text);
        assert!(result.is_err(), "{}: loaded, but the input is invalid", path.display());
    }
}

#[test]
fn fuzz_env_config_regressions_are_refused_without_panicking() {
    for path in regressions("env_config") {
        let text = std::fs::read_to_string(&path).unwrap();
        let config: s2act_envs::EnvConfig =
            serde_json::from_str(&text).unwrap_or_else(|e| panic!("{}: not a configuration: {e}", path.display()));
        assert!(config.build(0).is_err(), "{}: built, but the configuration is invalid", path.display());
    }
}
