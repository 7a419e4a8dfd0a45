//! NIR, the Neuromorphic Intermediate Representation, in both directions (ARCHITECTURE.md,
//! "NIR"; LOIHI.md §11).
//!
//! * [`export`]: the optimized float graph (`dense → activation` chain) as a NIR graph of
//!   `Input`, `Affine`, neuron nodes and `Output`, for snnTorch, Norse, Sinabs, Lava-DL and
//!   the other frameworks that read NIR. What NIR cannot express (the refractory period, the
//!   soft rate curve, the chip's integer rounding) is said in the file's metadata and returned
//!   as warnings.
//! * [`import`]: a NIR graph of a feed-forward spiking network (`Affine`, `Linear`, `Scale`,
//!   `Flatten`, `LIF`, `CubaLIF`, `IF`, nested `NIRGraph`s) compiled straight to the chip's
//!   integers, partitioned, placed and emitted as a program. Nodes and structures the chip path
//!   cannot take are all listed in one error.
//!
//! The file format itself is `s2act_hdf5::nir`'s; this module gives the nodes their meaning.

pub mod export;
pub mod import;

pub use export::{NirExport, export_nir};
pub use import::{Discretization, NirImportOptions, NirImported, NirLayerReport, import_nir};

use crate::emit::EmitError;
use crate::passes::PassError;
use crate::quantize::QuantizeError;

/// Why a NIR graph could not be exported or imported.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum NirError {
    /// Export: the optimized graph is not a chain NIR can hold.
    #[error(transparent)]
    Chain(#[from] QuantizeError),
    /// Import: nodes or structures the chip path cannot take, every one of them.
    #[error("{} in the NIR graph cannot be compiled to the chip:\n{}\n(s2act compiles feed-forward chains of Affine, Linear, Scale and Flatten nodes into LIF, CubaLIF or IF neurons, with nested NIRGraphs)", count(.0.len()), .0.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
    Unsupported(Vec<String>),
    /// Import: one node's parameters are outside what the chip can represent.
    #[error("NIR node `{node}`: {what}")]
    Node {
        /// The node (nested names joined with `.`).
        node: String,
        /// What is wrong, and what was expected.
        what: String,
    },
    /// Import: the options are inconsistent.
    #[error("{0}")]
    Options(String),
    /// Import: partitioning or placement failed (the network does not fit the board).
    #[error(transparent)]
    Pass(#[from] PassError),
    /// Import: the program could not be emitted.
    #[error(transparent)]
    Emit(#[from] EmitError),
}

fn count(n: usize) -> String {
    if n == 1 { "1 problem".into() } else { format!("{n} problems") }
}
