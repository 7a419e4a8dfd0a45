//! The learning side of s2act: the environments the policies are trained in ([`env`](mod@env):
//! capture-the-flag and parking, exact Rust ports of the Python originals described in
//! `shared/docs/ENVS.md`), the soft-ReLLIF [`activation`], the actor-critic [`model`] and its
//! action [`head`]s, [`ppo`] with CleanRL's semantics, training [`run`]s with exact resume,
//! and the ONNX [`export`] of the actor.
//!
//! The entry point is [`run::train`]: a [`config::TrainConfig`] and an output directory in,
//! `actor.onnx`, `metrics.csv`, `config.json`, `calibration.json` and `checkpoint.json` out.
//!
//! **Architecture invariant:** the trainer's only output is an ONNX file; the environments
//! never call Python (the Python originals are used only as checks in the interop suite).

pub mod env;

pub mod activation;
pub mod config;
pub mod export;
pub mod files;
pub mod head;
pub mod model;
pub mod normalize;
pub mod ppo;
pub mod run;
