//! The learning side of s2act: the environments the policies are trained in ([`env`](mod@env):
//! capture-the-flag and parking, exact Rust ports of the Python originals described in
//! `shared/docs/ENVS.md`), and later the soft-ReLLIF actor-critic, PPO and ONNX export.
//!
//! **Architecture invariant:** the trainer's only output is an ONNX file; the environments
//! never call Python (the Python originals are used only as checks in the interop suite).

pub mod env;
