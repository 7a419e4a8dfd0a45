//! Shared helpers for the workspace-level test suites: locating case files and running the
//! Python reference implementations of the interop suites.

pub mod interop;

use std::path::PathBuf;

/// The workspace root.
pub fn workspace_root() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).parent().expect("tests/ is inside the workspace").to_path_buf()
}

/// The shared reference folder (`../shared/reference` next to the checkout), where the
/// golden traces and maps live.
pub fn shared_reference() -> PathBuf {
    let candidates = [workspace_root().join("../shared/reference"), workspace_root().join("shared/reference")];
    candidates.iter().find(|p| p.exists()).cloned().unwrap_or_else(|| candidates[0].clone())
}
