//! ONNX import: the ONNX model (read by `s2act-onnx`, the only crate that touches
//! `onnx-protobuf`) into an IR graph.
//!
//! [`import_onnx`] reads a `ModelProto` (IR version 7 or newer, default-domain opset 13 to
//! 21), inlines model-local functions, orders the nodes topologically, evaluates at import
//! what is constant at compile time (initializers, `Constant`, and the shape arithmetic of
//! `Shape`, `Gather`, `Unsqueeze`, `Squeeze`, `Concat`, `Cast`, `ConstantOfShape`, `Expand`,
//! `Reshape`, including a symbolic batch dimension), and converts every other node into an IR
//! node with its inferred type. Operators s2act does not know become [`Op::Unsupported`] nodes
//! so the graph still loads and every one of them can be reported at once.
//!
//! [`Op::Unsupported`]: s2act_ir::Op::Unsupported

mod convert;
mod function;

use std::path::Path;

use s2act_ir::Graph;
use s2act_onnx::proto::ModelProto;

/// Supported default-domain opset versions.
pub const OPSETS: std::ops::RangeInclusive<i64> = 13..=21;

/// The oldest ONNX IR version accepted.
pub const MIN_IR_VERSION: i64 = 7;

/// Why an ONNX model could not be imported. Every variant is bad input unless its
/// documentation says otherwise.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImportError {
    /// Bad input: the bytes are not a protobuf `ModelProto` (or are truncated).
    #[error("not an ONNX model: {0}")]
    NotOnnx(String),
    /// Bad input: the model's IR version is too old.
    #[error("ONNX IR version {found} is not supported (s2act reads IR version {MIN_IR_VERSION} or newer)")]
    IrVersion {
        /// The model's IR version.
        found: i64,
    },
    /// Bad input: the default-domain opset is outside 13..=21 or missing.
    #[error("ONNX opset {found} is not supported (s2act reads default-domain opsets 13 to 21)")]
    Opset {
        /// The model's opset, or 0 when none is declared.
        found: i64,
    },
    /// Bad input: the model has no graph.
    #[error("the ONNX model has no graph")]
    NoGraph,
    /// Bad input: a graph input, output or initializer is malformed.
    #[error("{what} `{name}`: {reason}")]
    BadValue {
        /// What kind of value (graph input, initializer, ...).
        what: &'static str,
        /// Its name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: a node reads a value that nothing defines.
    #[error(
        "node `{node}` ({op_type}): input `{input}` is not defined by any node, graph input or initializer (missing initializer?)"
    )]
    MissingValue {
        /// Node name.
        node: String,
        /// Node op type.
        op_type: String,
        /// The undefined value.
        input: String,
    },
    /// Bad input: two nodes (or a node and an input) define the same value.
    #[error("node `{node}` ({op_type}): output `{output}` is already defined")]
    DuplicateValue {
        /// Node name.
        node: String,
        /// Node op type.
        op_type: String,
        /// The value defined twice.
        output: String,
    },
    /// Bad input: the nodes form a cycle.
    #[error("node `{node}` ({op_type}) is on a cycle: an ONNX graph must be acyclic")]
    Cycle {
        /// A node on the cycle.
        node: String,
        /// Its op type.
        op_type: String,
    },
    /// Bad input: an attribute is missing or has the wrong type or value.
    #[error("node `{node}` ({op_type}): attribute `{attr}`: {reason}")]
    BadAttribute {
        /// Node name.
        node: String,
        /// Node op type.
        op_type: String,
        /// Attribute name.
        attr: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: a node's operands have shapes or types the operator does not accept.
    #[error("node `{node}` ({op_type}): {reason}")]
    Node {
        /// Node name.
        node: String,
        /// Node op type.
        op_type: String,
        /// What is wrong.
        reason: String,
    },
    /// Bad input: a layer's weight or bias holds a NaN or an infinity (a corrupted or badly
    /// edited export); compiling it would silently drop or saturate the value.
    #[error(
        "initializer `{tensor}` read by node `{node}` ({op_type}): element {index} is {value}; weights and biases must be finite numbers"
    )]
    NonFinite {
        /// The initializer.
        tensor: String,
        /// The first node that reads it.
        node: String,
        /// That node's op type.
        op_type: String,
        /// The first bad element, as a row-major index with its coordinates (`17 [2, 1]`).
        index: String,
        /// The value (`NaN`, `inf`, `-inf`).
        value: String,
    },
    /// Bad input: model-local functions call each other too deeply (or recursively).
    #[error("model-local function `{function}` is nested more than {depth} levels deep (recursive?)")]
    FunctionDepth {
        /// The function being inlined.
        function: String,
        /// The limit.
        depth: usize,
    },
}

/// Imports an ONNX model from its serialized bytes.
pub fn import_onnx(bytes: &[u8]) -> Result<Graph, ImportError> {
    let model = s2act_onnx::read_model(bytes).map_err(|e| ImportError::NotOnnx(e.0))?;
    import_model(&model)
}

/// Imports an ONNX model file. File-system errors are reported as [`ImportError::NotOnnx`]
/// with the path.
pub fn import_onnx_file(path: &Path) -> Result<Graph, ImportError> {
    let bytes =
        std::fs::read(path).map_err(|e| ImportError::NotOnnx(format!("cannot read {}: {e}", path.display())))?;
    import_onnx(&bytes)
}

/// Imports a parsed `ModelProto`.
pub fn import_model(model: &ModelProto) -> Result<Graph, ImportError> {
    if model.ir_version < MIN_IR_VERSION {
        return Err(ImportError::IrVersion { found: model.ir_version });
    }
    let opset =
        model.opset_import.iter().find(|o| o.domain.is_empty() || o.domain == "ai.onnx").map_or(0, |o| o.version);
    if !OPSETS.contains(&opset) {
        return Err(ImportError::Opset { found: opset });
    }
    let graph = model.graph.as_ref().ok_or(ImportError::NoGraph)?;
    if graph.node.is_empty() && graph.output.is_empty() && graph.input.is_empty() {
        // An empty `ModelProto` (e.g. from bytes that happened to decode as protobuf) is not a model.
        return Err(ImportError::NotOnnx("the model's graph is empty".into()));
    }
    let nodes = function::inline_functions(&graph.node, &model.functions)?;
    let mut g = convert::convert_graph(graph, &nodes)?;
    g.metadata.insert("onnx.ir_version".into(), model.ir_version.to_string());
    g.metadata.insert("onnx.opset".into(), opset.to_string());
    if !model.producer_name.is_empty() {
        let producer = format!("{} {}", model.producer_name, model.producer_version);
        g.metadata.insert("onnx.producer".into(), producer.trim().to_string());
    }
    for p in &model.metadata_props {
        g.metadata.insert(p.key.clone(), p.value.clone());
    }
    Ok(g)
}
