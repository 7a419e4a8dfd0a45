//! Tidy checks over the whole workspace: every module starts with a `//!` doc comment, no test
//! is ignored or expected to panic (assert the current behavior instead, with a FIXME), the
//! crate graph is the one ARCHITECTURE.md's crate map draws (checked against `cargo metadata`),
//! and no file in `cli/`, `compiler/` or `trainer/` grows past 600 lines without saying why.

use std::path::{Path, PathBuf};

fn rust_files(dir: &Path, out: &mut Vec<PathBuf>) {
    for entry in std::fs::read_dir(dir).unwrap_or_else(|e| panic!("{}: {e}", dir.display())) {
        let path = entry.unwrap().path();
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        if path.is_dir() {
            if !matches!(name.as_str(), "target" | ".git" | "snapshots" | "corpus" | "artifacts")
                && !name.starts_with('.')
            {
                rust_files(&path, out);
            }
        } else if name.ends_with(".rs") {
            out.push(path);
        }
    }
}

fn sources() -> Vec<PathBuf> {
    let root = s2act_tests::workspace_root();
    let mut files = Vec::new();
    for crate_dir in ["ir", "onnx", "envs", "compiler", "runtime", "trainer", "tests", "cli", "fuzz"] {
        let dir = root.join(crate_dir);
        if dir.exists() {
            rust_files(&dir, &mut files);
        }
    }
    assert!(files.len() > 10, "found only {} Rust files; is the workspace root right?", files.len());
    files
}

#[test]
fn every_module_starts_with_a_module_doc() {
    let missing: Vec<String> = sources()
        .into_iter()
        .filter(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            !first.starts_with("//!")
        })
        .map(|p| p.display().to_string())
        .collect();
    assert!(missing.is_empty(), "files without a `//!` module doc:\n{}", missing.join("\n"));
}

#[test]
fn no_test_is_ignored_or_expected_to_panic() {
    // Built from pieces so this file does not match itself.
    let banned = [format!("#[{}", "ignore"), format!("#[{}", "should_panic")];
    let offenders: Vec<String> = sources()
        .into_iter()
        .filter(|p| {
            let text = std::fs::read_to_string(p).unwrap();
            banned.iter().any(|b| text.contains(b.as_str()))
        })
        .map(|p| p.display().to_string())
        .collect();
    assert!(offenders.is_empty(), "ignored or should_panic tests in:\n{}", offenders.join("\n"));
}

/// The crate map of ARCHITECTURE.md: `| crate | directory | depends on | ... |` rows, the
/// dependencies as a comma-separated list of package names in backticks (or `–`).
fn architecture_crate_map() -> std::collections::BTreeMap<String, Vec<String>> {
    let path = s2act_tests::workspace_root().join("ARCHITECTURE.md");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut map = std::collections::BTreeMap::new();
    for line in text.lines().filter(|l| l.starts_with("| `s2act-")) {
        let cells: Vec<&str> = line.split('|').map(str::trim).collect();
        let name = cells[1].trim_matches('`').to_string();
        let mut deps: Vec<String> = cells[3]
            .split(',')
            .map(|d| d.trim().trim_matches('`').to_string())
            .filter(|d| d.starts_with("s2act-"))
            .collect();
        deps.sort();
        map.insert(name, deps);
    }
    assert!(map.len() >= 8, "ARCHITECTURE.md's crate map lists only {} crates", map.len());
    map
}

#[test]
fn crate_graph_is_the_architecture_crate_map() {
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let out = std::process::Command::new(cargo)
        .args(["metadata", "--format-version", "1", "--no-deps", "--offline"])
        .current_dir(s2act_tests::workspace_root())
        .output()
        .expect("running cargo metadata");
    assert!(out.status.success(), "cargo metadata failed: {}", String::from_utf8_lossy(&out.stderr));
    let meta: serde_json::Value = serde_json::from_slice(&out.stdout).expect("cargo metadata prints JSON");
    let mut actual = std::collections::BTreeMap::new();
    for package in meta["packages"].as_array().expect("packages") {
        let name = package["name"].as_str().expect("a name").to_string();
        // Every kind counts (normal, dev, build): a dev-dependency on the compiler would still
        // put it upstream of the trainer's tests.
        let mut deps: Vec<String> = package["dependencies"]
            .as_array()
            .expect("dependencies")
            .iter()
            .filter_map(|d| d["name"].as_str())
            .filter(|d| d.starts_with("s2act-"))
            .map(str::to_string)
            .collect();
        deps.sort();
        deps.dedup();
        actual.insert(name, deps);
    }
    assert_eq!(actual, architecture_crate_map(), "the crate graph (left, cargo metadata) differs from ARCHITECTURE.md");
}

#[test]
fn long_files_say_why_at_their_top() {
    let root = s2act_tests::workspace_root();
    let mut files = Vec::new();
    for dir in ["cli", "compiler", "trainer"] {
        rust_files(&root.join(dir), &mut files);
    }
    let unexplained: Vec<String> = files
        .iter()
        .filter_map(|p| {
            let text = std::fs::read_to_string(p).ok()?;
            let long = text.lines().count() > 600;
            let head: String = text.lines().take(15).collect::<Vec<_>>().join("\n");
            (long && !head.contains("Over 600 lines"))
                .then(|| format!("{} ({} lines)", p.display(), text.lines().count()))
        })
        .collect();
    assert!(
        unexplained.is_empty(),
        "files over 600 lines need a reason in their module doc (\"Over 600 lines because ...\"):\n{}",
        unexplained.join("\n")
    );
}
