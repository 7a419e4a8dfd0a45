//! # s2act-compiler
//!
//! Turns an ONNX policy into a Loihi placement program: [`onnx`] import, optimisation passes
//! ([`passes`], with the e-graph activation recognition in [`optimize`]), and the reference
//! float [`interp`]reter used to measure every later conversion error.

#![warn(clippy::print_stdout, clippy::print_stderr)]

pub use pipeline::{CompileError, CompileOptions, Compiled, OptimizeOptions, compile, import_and_optimize, optimize};

pub mod emit;
pub mod interp;
pub mod onnx;
pub mod optimize;
pub mod partition;
pub mod passes;
pub mod pipeline;
pub mod place;
pub mod quantize;
pub mod tensor_ops;
