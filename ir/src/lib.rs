//! # The s2act graph IR
//!
//! `s2act-ir` holds the one data structure every stage of s2act shares: a typed dataflow
//! [`Graph`] of [`Node`]s, its text format (`.s2ir`), its [`verify`]er, a structural [`diff`],
//! and the on-disk placement [`program`] that the chip simulator runs. It depends on no other
//! workspace crate.
//!
//! ## Graphs, nodes and ports
//!
//! A node has an [`Op`], one [`TensorType`] per result port, and optionally the name it had in
//! the source ONNX model. Edges go from an [`Outlet`] (a node and one of its result ports,
//! written `%3` or `%3.1`) to an operand slot of a consumer; slots are numbered from 0 in the
//! order the op reads them. Storage is a `petgraph::StableDiGraph` behind [`NodeId`]s: ids stay
//! valid while other nodes are removed, and are renumbered only by [`Graph::compact`] and by
//! printing. Source names survive every transformation, so they are how users and diffs refer
//! to nodes.
//!
//! Graph inputs and outputs are nodes too ([`Op::Input`], [`Op::Output`]), listed in order in
//! [`Graph::inputs`] and [`Graph::outputs`]. Dimensions are fixed sizes or symbolic names
//! ([`Dim::Sym`], normally the batch `N`).
//!
//! ## Phases
//!
//! A graph records how far it has been lowered ([`Phase`]):
//!
//! | phase | what it contains | invariant checked by [`verify`] |
//! |---|---|---|
//! | `imported` | anything an ONNX file contained, unknown operators as [`Op::Unsupported`] | structure and types only |
//! | `optimized` | canonical layers: [`Op::Dense`], [`Op::Relu`], [`Op::SoftRellif`] | no `unsupported`, `gemm`, `matmul`, `identity`, `cast`, `expand`; no dead nodes |
//! | `quantized` | chip populations ([`Op::Lif`]) with integer parameters | only `input`, `lif`, `output`; every integer within its register (LOIHI.md §4.1, §5) |
//! | `partitioned` | populations split into per-core parts | parts tile each population, at most 1024 compartments each |
//! | `placed` | parts assigned to cores | every part has a core, no core is shared |
//!
//! Passes move a graph forward only. The verifier collects every problem at once, each
//! located at a node ([`Diagnostic`]).
//!
//! ## Text format
//!
//! See [`text`]: `print(g, Form::Full)` writes every tensor element so that
//! `parse(&print(g, Form::Full)) == g` bit for bit; the summary form elides large tensors to
//! their shape, hash and min/max/mean. Printing numbers nodes canonically (inputs, then
//! depth-first from the outputs), so snapshots do not churn when unrelated nodes change.
//! Graph equality (`==`) is structural and ignores ids.
//!
//! ## Quantized populations
//!
//! A [`LifLayer`] stores chip integers as the chip stores them (decays, `vth_mant`, bias
//! mantissa and exponent, weight mantissas with one exponent per synapse group), never
//! pre-multiplied, plus the float scales that relate them to the trained network so that the
//! reference interpreter can evaluate a quantized graph.

#![warn(clippy::print_stdout, clippy::print_stderr)]

mod attr;
pub mod diff;
pub mod fixed;
mod graph;
mod id;
mod infer;
mod lif;
mod op;
mod phase;
pub mod placement;
pub mod population;
pub mod program;
pub mod rate_code;
mod serde_graph;
mod tensor;
pub mod text;
mod types;
mod verify;

pub use attr::{Attr, AttrReader, AttrValue};
pub use diff::{GraphDiff, diff};
pub use graph::{Graph, Node, canonical_order};
pub use id::{NodeId, Outlet};
pub use infer::infer_types;
pub use lif::{HostAffine, LifInput, LifLayer, LifRole, Part, RateModel, Synapses};
pub use op::{Dense, Gemm, OP_NAMES, Op, ReshapeDim, SoftRellif, Unsupported, dims_attr, parse_dims};
pub use phase::Phase;
pub use placement::PlacementTable;
pub use program::{FORMAT_VERSION, Program, ProgramError};
pub use serde_graph::GRAPH_JSON_VERSION;
pub use tensor::{Tensor, TensorData, TensorDelta, TensorStats, element_count};
pub use text::{Form, ParseError, parse, print};
pub use types::{DType, Dim, TensorType, broadcast_shapes};
pub use verify::{Diagnostic, lif_problems, render_diagnostics, verify};
