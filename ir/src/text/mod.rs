//! The `.s2ir` text format: a printer with a full and a summary form, and a parser.
//!
//! ```text
//! graph @actor phase=optimized {
//!   meta "producer" = "s2act"
//!   %0 = input {name="obs"} : f32[N,6]
//!   %1 = dense(%0) {weight=tensor<f32[64,6]>{#9a1c... min=-0.7 max=0.69 mean=0.01}, bias=...} : f32[N,64] @"/l1/Gemm"
//!   %2 = soft_rellif(%1) {tau_m=1.0, tau_ref=0.0, v_th=1.0, gamma=0.003, amplitude=1.0} : f32[N,64]
//!   %3 = output(%2) {name="logits"} : f32[N,64]
//! }
//! ```
//!
//! A node is `%id = op(operands) {attributes} : result types @"source name"`; operands are
//! `%id` (port 0) or `%id.port`; `//` starts a comment. The full form writes every tensor
//! element so that `parse(print(g)) == g`, bit for bit.

mod lex;
pub mod num;
mod parse;
mod print;

pub use lex::Pos;
pub use parse::{ParseError, parse};
pub(crate) use print::write_value;
pub use print::{Form, SUMMARY_MAX_ELEMENTS, canonical_numbers, print, print_annotated};
