//! # s2act-compiler
//!
//! Turns an ONNX policy into a Loihi placement program: [`import`] (ONNX through [`onnx`],
//! then the front-half [`passes`], with the e-graph activation recognition in [`optimize`]),
//! then [`lower`] ([`quantize`], [`partition`], [`place`], [`emit`]); [`pipeline`] is the whole
//! compiler on one screen, and the reference float [`interp`]reter measures every later
//! conversion error. [`nir`] is the second front end and a way out: NIR graphs of spiking
//! networks compile to the chip directly, and the optimized float graph exports to NIR;
//! [`netx`] writes a compiled program for Lava (lava-dl netx).

#![warn(clippy::print_stdout, clippy::print_stderr)]

pub use pipeline::{
    CompileError, CompileOptions, Compiled, LowerOptions, Lowered, OptimizeOptions, Source, compile, import,
    import_with, lower, lower_with, optimize,
};

pub mod emit;
pub mod interp;
pub mod netx;
pub mod nir;
pub mod onnx;
pub mod optimize;
pub mod partition;
pub mod passes;
pub mod pipeline;
pub mod place;
pub mod quantize;
pub mod tensor_ops;
