//! The learning side of s2act: the soft-ReLLIF [`activation`], the actor-critic [`model`] and
//! its action [`head`]s, [`ppo`] with CleanRL's semantics, training [`run`]s with exact resume
//! in the environments of `s2act-envs`, optionally with the chip's spike-count rounding in the
//! loop ([`chip_aware`]), and the ONNX [`export`] of the actor (written through `s2act-onnx`);
//! and the Hybrid SNN baseline ([`hybrid`]: binary features and reward-modulated STDP, learned
//! online without gradients, its actor written as `actor.json`).
//!
//! The entry point is [`run::train`]: a [`config::TrainConfig`] and an output directory in,
//! `actor.onnx`, `metrics.csv`, `config.json`, `calibration.json` and `checkpoint.json` out.
//!
//! **Architecture invariant:** the trainer's only output is an ONNX file, and it depends on
//! no compiler or runtime crate.

pub mod activation;
pub mod chip_aware;
pub mod config;
pub mod export;
pub mod files;
pub mod head;
pub mod hybrid;
pub mod model;
pub mod normalize;
pub mod ppo;
pub mod run;
