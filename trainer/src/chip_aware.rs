//! Chip-aware training (`s2act train --chip-aware`): the actor is trained with the chip's count
//! quantization in the loop, so that it learns a policy that still works when every value it
//! computes is carried by a whole number of spikes.
//!
//! After the compiler's closed-loop calibration has removed the systematic errors (encoder
//! rounding, start-up transient, reset to zero), what is left between the chip's outputs and the
//! float network's is count noise: over a window of `T` steps, a hidden unit at its layer's
//! scale point fires `L = max_rate · T` spikes (16 at the default T = 64), so the next layer sees
//! its activation in steps of `scale / L`; with on-chip rate or host spike input the
//! observations are carried the same way. This mode puts exactly that rounding into the actor's
//! forward pass, during rollouts and in the PPO update alike, and passes gradients straight
//! through it (the straight-through estimator; the quantization-clip-floor-shift activation of
//! Bu et al., ICLR 2022, is the same idea for ANN-to-SNN conversion):
//!
//! - every actor hidden activation `a` becomes `round(a · L / s) · s / L`, with at most `T`
//!   counts (one spike per step), where `s` is the layer's scale point;
//! - with `inputs = true` (on-chip rate or host spike input), every raw observation value is
//!   rounded the same way against its own scale (per-value input scale), before the
//!   observation normalizer; the critic sees the same rounded observations, so the rollout's
//!   values and the update's agree;
//! - with `dither = true`, each value rounds at a random phase instead of to the nearest
//!   count (the hidden layers' phases are kept with the rollout for the update).
//!
//! The scales are the compiler's own (`s2act_ir::rate_code`): each layer's scale point is the
//! 99.9th percentile of its float activations, and each observation value's scale is its
//! largest magnitude, both over the run's calibration observations (what `calibration.json`
//! will hold) under the current parameters. They are measured after every update and used,
//! unchanged, by the next iteration's rollout and update, so the log-probabilities that PPO
//! compares come from one function; the first iteration runs unquantized, because there are
//! no scales yet (a fine-tune starts with its source run's calibration observations, so it
//! rounds from the first iteration). The exported `actor.onnx` is the float network: the chip
//! does the rounding.
//!
//! Measured on parking, none of these variants lowers the chip's error or raises its success
//! (README, "Results"), so the mode is off by default.

use serde::{Deserialize, Serialize};

use crate::model::NetSnapshot;
use s2act_ir::rate_code::{DEFAULT_SCALE_PERCENTILE, count_quantize_at, default_max_rate, percentile, value_ranges};

/// At most this many calibration observations are run through the actor to find the hidden
/// layers' scale points (evenly strided over the ring); the input scales use every one.
const MAX_SCALE_ROWS: usize = 1024;

/// What the chip the actor is trained for will do with it (the `[chip_aware]` table of a
/// training configuration).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ChipAware {
    /// Steps per inference of the program it will be compiled to (`s2act-compile --timesteps`).
    pub timesteps: u32,
    /// Spikes per step at a layer's scale point; absent: the compiler's default for
    /// `timesteps` (`2/√T` within 0.05..=0.5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub max_rate: Option<f64>,
    /// Round the observations too, as on-chip rate and host spike input carry them; `false`
    /// for bias input, which carries them exactly.
    #[serde(default = "yes")]
    pub inputs: bool,
    /// Round with a random phase per value and sample (`⌊a · L / s + u⌋`, `u` uniform in
    /// `[0, 1)` from the run's generator) instead of to the nearest level: each value is one
    /// count too high or too low at random, unbiased, so the policy must tolerate any such
    /// error rather than learn one rounding's quirks. The hidden layers' phases are kept with
    /// the rollout, so the update rounds each sample as the rollout did.
    #[serde(default, skip_serializing_if = "is_false")]
    pub dither: bool,
}

fn yes() -> bool {
    true
}

fn is_false(b: &bool) -> bool {
    !*b
}

impl Default for ChipAware {
    /// The compiler's defaults: T = 64, the default max rate, on-chip rate input.
    fn default() -> ChipAware {
        ChipAware { timesteps: 64, max_rate: None, inputs: true, dither: false }
    }
}

impl ChipAware {
    /// Spikes per step at the scale point.
    pub fn rate(&self) -> f64 {
        self.max_rate.unwrap_or_else(|| default_max_rate(self.timesteps))
    }

    /// Spike counts at the scale point, `max_rate · T` rounded (at least 1).
    pub fn levels(&self) -> u32 {
        ((self.rate() * f64::from(self.timesteps)).round() as u32).max(1)
    }

    /// Why the settings cannot be trained with, if they cannot.
    pub fn validate(&self) -> Result<(), String> {
        if self.timesteps == 0 {
            return Err("chip_aware.timesteps must be at least 1".into());
        }
        if let Some(r) = self.max_rate
            && !(r > 0.0 && r <= 1.0)
        {
            return Err(format!("chip_aware.max_rate {r} must be in (0, 1] spikes per step"));
        }
        Ok(())
    }
}

/// The scales the chip will use, measured from the calibration observations.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ChipScales {
    /// Per raw observation value, its largest magnitude (0 for a value that never moved, which
    /// the compiler drops); empty when the observations are not rounded.
    pub inputs: Vec<f32>,
    /// Per actor hidden layer, its scale point.
    pub hidden: Vec<f32>,
}

/// The rounding of one forward pass: the scales with the count levels.
#[derive(Clone, Debug, PartialEq)]
pub struct ChipQuant {
    /// The scales.
    pub scales: ChipScales,
    /// Counts at a scale point (`max_rate · T`).
    pub levels: u32,
    /// The most counts a value can have (`T`).
    pub max_count: u32,
    /// Whether the rounding's phase is drawn at random ([`ChipAware::dither`]).
    pub dither: bool,
}

impl ChipQuant {
    /// The rounding for `settings` with `scales`.
    pub fn new(settings: &ChipAware, scales: ChipScales) -> ChipQuant {
        ChipQuant { scales, levels: settings.levels(), max_count: settings.timesteps, dither: settings.dither }
    }

    /// Rounds hidden layer `layer`'s activations in place (a layer without a scale is left as
    /// it is), to the nearest level or, given `phases` (one per value), at those phases.
    pub fn hidden(&self, layer: usize, values: &mut [f32], phases: Option<&[f32]>) {
        if let Some(&s) = self.scales.hidden.get(layer) {
            self.round(values, std::iter::repeat(s), phases);
        }
    }

    /// Rounds one raw observation in place, value by value against its own scale (nothing
    /// when the observations are not rounded), to the nearest level or at `phases`.
    pub fn observation(&self, raw: &mut [f32], phases: Option<&[f32]>) {
        let n = self.scales.inputs.len().min(raw.len());
        self.round(&mut raw[..n], self.scales.inputs.iter().copied(), phases);
    }

    /// Without phases every value rounds to the nearest level (phase ½, [`s2act_ir::rate_code::count_quantize`]).
    fn round(&self, values: &mut [f32], scales: impl Iterator<Item = f32>, phases: Option<&[f32]>) {
        for (i, (v, s)) in values.iter_mut().zip(scales).enumerate() {
            let phase = phases.map_or(0.5, |p| p[i]);
            *v = count_quantize_at(*v, s, self.levels, self.max_count, phase);
        }
    }

    /// Whether observations are rounded.
    pub fn rounds_inputs(&self) -> bool {
        !self.scales.inputs.is_empty()
    }
}

/// Measures the scales as the compiler will: per raw value its largest magnitude over `raw`
/// (when `settings.inputs`), and per hidden layer the 99.9th percentile of the float actor's
/// activations on those observations after `normalize` (the normalizer the exported model
/// folds in).
pub fn measure_scales(
    settings: &ChipAware,
    actor: &NetSnapshot,
    raw: &[&[f32]],
    normalize: &dyn Fn(&[f32], &mut [f32]),
) -> ChipScales {
    let d = raw.first().map_or(0, |r| r.len());
    let inputs = if settings.inputs {
        value_ranges(raw.iter().copied(), d).into_iter().map(|t| t as f32).collect()
    } else {
        Vec::new()
    };
    let hidden_layers = actor.layers.len().saturating_sub(1);
    let mut samples: Vec<Vec<f64>> = vec![Vec::new(); hidden_layers];
    let stride = raw.len().div_ceil(MAX_SCALE_ROWS).max(1);
    let mut x = vec![0.0f32; d];
    for r in raw.iter().step_by(stride) {
        normalize(r, &mut x);
        actor.for_each_hidden(&x, |l, _, a| samples[l].extend(a.iter().map(|&v| f64::from(v.abs()))));
    }
    let hidden = samples.into_iter().map(|s| percentile(s.into_iter(), DEFAULT_SCALE_PERCENTILE) as f32).collect();
    ChipScales { inputs, hidden }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::activation::Activation;
    use crate::model::DenseLayer;

    #[test]
    fn the_defaults_are_the_compilers() {
        let c = ChipAware::default();
        assert_eq!((c.timesteps, c.rate(), c.levels()), (64, 0.25, 16));
        assert_eq!(ChipAware { timesteps: 256, ..c }.levels(), 32);
        assert!(ChipAware { max_rate: Some(1.5), ..c }.validate().is_err());
        assert!(ChipAware { timesteps: 0, ..c }.validate().is_err());
    }

    #[test]
    fn scales_are_the_percentile_of_activations_and_the_largest_input() {
        // One hidden unit computing relu(x0) from two inputs; the second never moves.
        let actor = NetSnapshot {
            layers: vec![
                DenseLayer { weight: vec![1.0, 0.0], bias: vec![0.0] },
                DenseLayer { weight: vec![1.0], bias: vec![0.0] },
            ],
            activation: Activation::Relu,
            quant: None,
        };
        let rows: Vec<Vec<f32>> = (0..=1000).map(|i| vec![i as f32 / 100.0 - 2.0, 0.0]).collect();
        let raw: Vec<&[f32]> = rows.iter().map(Vec::as_slice).collect();
        let identity = |r: &[f32], out: &mut [f32]| out.copy_from_slice(r);
        let s = measure_scales(&ChipAware::default(), &actor, &raw, &identity);
        assert_eq!(s.inputs, vec![8.0, 0.0]);
        // relu over -2..=8: the 99.9th percentile of 1001 values is the 1000th smallest.
        assert!((s.hidden[0] - 7.99).abs() < 1e-5, "{:?}", s.hidden);
        let q = ChipQuant::new(&ChipAware::default(), s);
        let mut obs = [1.3f32, 5.0];
        q.observation(&mut obs, None);
        assert_eq!(obs, [1.5, 0.0]); // steps of 8 / 16
        // 1.3 is 2.6 steps: a phase below 0.4 rounds it down.
        let mut obs = [1.3f32, 5.0];
        q.observation(&mut obs, Some(&[0.3, 0.9]));
        assert_eq!(obs, [1.0, 0.0]);
        let no_inputs = ChipAware { inputs: false, ..ChipAware::default() };
        assert!(measure_scales(&no_inputs, &actor, &raw, &identity).inputs.is_empty());
    }
}
