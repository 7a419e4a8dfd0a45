//! # s2act-onnx
//!
//! The ONNX boundary: the only crate that touches `onnx-protobuf` and its pinned `protobuf`
//! runtime (CRATES.md: 0.2.3 builds only against protobuf 3.4). It reads models
//! ([`read_model`], with errors that say why bytes are not a model), decodes tensors by hand
//! ([`decode_tensor`], never the crate's panicking helpers), and writes models
//! ([`ModelBuilder`], and [`export`] for dense layers and soft-ReLLIF in the forms exporters
//! produce). The compiler imports through it; the trainer exports through it.
//!
//! Keeping the generated types behind this crate means they could be swapped (for example for
//! prost types generated from the upstream `onnx.proto`) without touching the compiler or the
//! trainer.

#![warn(clippy::print_stdout, clippy::print_stderr)]

mod build;
pub mod export;
mod tensor;

pub use build::{ModelBuilder, NodeAttr, node_proto, tensor_f32, tensor_i64};
pub use tensor::{TensorResult, decode as decode_tensor, dtype_for};

/// The generated ONNX protobuf types (`ModelProto`, `NodeProto`, ...), re-exported so that
/// users of this crate need no direct dependency on the binding.
pub use onnx_protobuf as proto;
/// The protobuf runtime the bindings were generated for (`Message`, `MessageField`,
/// `EnumOrUnknown`).
pub use protobuf;

use onnx_protobuf::{Message, ModelProto};

/// Why bytes could not be read as an ONNX model (always bad input).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("not an ONNX model: {0}")]
pub struct ReadError(pub String);

/// Parses serialized ONNX bytes into a `ModelProto`, refusing empty files, text files and
/// protobuf that holds no model, each with a message saying which.
pub fn read_model(bytes: &[u8]) -> Result<ModelProto, ReadError> {
    if bytes.is_empty() {
        return Err(ReadError("the file is empty".into()));
    }
    let model = ModelProto::parse_from_bytes(bytes).map_err(|e| {
        let text = std::str::from_utf8(bytes).is_ok_and(|t| t.chars().all(|c| !c.is_control() || c.is_whitespace()));
        ReadError(if text {
            "the file is text; an ONNX model is a binary protobuf file".to_string()
        } else {
            format!("protobuf decoding failed: {e} (is the file truncated?)")
        })
    })?;
    if model.ir_version == 0 && model.graph.is_none() {
        return Err(ReadError("the bytes decode as protobuf but hold no ONNX model (no IR version, no graph)".into()));
    }
    Ok(model)
}
