//! The learning side of s2act: the soft-ReLLIF [`activation`], the actor-critic [`model`] and
//! its action [`head`]s, [`ppo`] with CleanRL's semantics, training [`run`]s with exact resume
//! in the environments of `s2act-envs`, optionally with the chip's spike-count rounding in the
//! loop ([`chip_aware`]), and the ONNX [`export`] of the actor (written through `s2act-onnx`).
//! The paper's baselines (METHOD.md §6) train through the same entry point, chosen by
//! [`config::Method`]: a plain ANN (ReLU, the same loop), [`popsan`] (the population-coded
//! spiking actor, the same PPO loop through BPTT, written as NIR through `s2act-hdf5`),
//! [`rsnn`] (LIF/ALIF units, e-prop's gradient, PPO) and [`hybrid`] (binary features,
//! reward-modulated STDP), the last two with their own loops and an `actor.json`.
//!
//! The entry point is [`run::train`]: a [`config::TrainConfig`] and an output directory in,
//! the actor (`actor.onnx`, PopSAN's `actor.nir`, or `actor.json`), `metrics.csv`,
//! `config.json`, `calibration.json` and `checkpoint.json` out.
//!
//! **Architecture invariant:** the trainer's outputs are the actor file and the run's files,
//! and it depends on no compiler or runtime crate.

pub mod activation;
pub mod chip_aware;
pub mod config;
pub mod export;
pub mod files;
pub mod head;
pub mod hybrid;
pub mod model;
pub mod normalize;
pub mod popsan;
pub mod ppo;
pub mod rsnn;
pub mod run;
