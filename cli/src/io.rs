//! File input and output shared by the commands: loading graphs by file type, and writing
//! results atomically (a temporary file, then a rename), so nothing is left half-written.

use std::fs;
use std::path::Path;

use anyhow::{Context, Result, bail};
use s2act_ir::Graph;

/// Reads a graph from a `.s2ir` text file, a `.json` graph dump, or an ONNX model (imported,
/// not optimized), verifying nothing.
pub fn load_graph(path: &Path) -> Result<Graph> {
    let bytes = fs::read(path).with_context(|| format!("reading {}", path.display()))?;
    if s2act_compiler::pipeline::is_onnx_file(path, &bytes) {
        return s2act_compiler::onnx::import_onnx(&bytes).with_context(|| format!("importing {}", path.display()));
    }
    if path.extension().is_some_and(|e| e == "json") {
        return serde_json::from_slice(&bytes)
            .with_context(|| format!("{}: not a valid s2act graph JSON file", path.display()));
    }
    let Ok(text) = std::str::from_utf8(&bytes) else {
        bail!("{}: not a text IR file (it is not UTF-8); expected `.s2ir` text, `.json` or `.onnx`", path.display());
    };
    s2act_ir::parse(text).map_err(|e| anyhow::anyhow!("{}:{e}", path.display()))
}

/// Writes `contents` to `path` atomically: into a temporary file in the same directory, then
/// renamed over the target, so a crash never leaves a half-written file behind (the trainer's
/// [`s2act_trainer::files::write_atomic`], with the path in the error).
pub fn write_atomic(path: &Path, contents: &[u8]) -> Result<()> {
    s2act_trainer::files::write_atomic(path, contents)
        .with_context(|| format!("writing {} (through a temporary file beside it, then a rename)", path.display()))
}

/// Serializes `value` as pretty JSON followed by a newline.
pub fn to_json_pretty<T: serde::Serialize>(value: &T) -> Result<String> {
    let mut s = serde_json::to_string_pretty(value).context("serializing JSON")?;
    s.push('\n');
    Ok(s)
}

/// Observations read from a JSON file: one observation (an array of numbers) or a batch (an
/// array of such arrays).
pub struct Observations {
    /// The rows.
    pub rows: Vec<Vec<f32>>,
    /// Whether the file held a batch (so results are printed as a list).
    pub batch: bool,
}

/// Reads `OBS.json`, checking that every value is a finite number and every row has `width`
/// values (when given); errors name the file, the row and the value.
pub fn load_observations(path: &Path, width: Option<usize>) -> Result<Observations> {
    let text = fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{}: not valid JSON", path.display()))?;
    let row = |v: &serde_json::Value, which: &str| -> Result<Vec<f32>> {
        let items = v.as_array().with_context(|| format!("{}: {which} must be an array of numbers", path.display()))?;
        items
            .iter()
            .enumerate()
            .map(|(i, x)| match x.as_f64() {
                Some(f) if f.is_finite() && f.abs() <= f64::from(f32::MAX) => Ok(f as f32),
                _ => bail!("{}: {which}, value {i}: expected a finite number, found {x}", path.display()),
            })
            .collect()
    };
    let items = value
        .as_array()
        .with_context(|| format!("{}: expected an array of numbers or an array of arrays", path.display()))?;
    let batch = items.first().is_some_and(serde_json::Value::is_array);
    let rows = if batch {
        items.iter().enumerate().map(|(i, r)| row(r, &format!("observation {i}"))).collect::<Result<Vec<_>>>()?
    } else {
        vec![row(&value, "the observation")?]
    };
    if rows.is_empty() {
        bail!("{}: the batch is empty", path.display());
    }
    if let Some(w) = width
        && let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != w)
    {
        bail!("{}: observation {i} has {} values, the model expects {w}", path.display(), r.len());
    }
    Ok(Observations { rows, batch })
}
