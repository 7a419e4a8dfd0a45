//! The rate code's shared numbers: how a compiled layer's values map to spike counts.
//!
//! The compiler maps each layer's scale point (a high percentile of its activations on the
//! calibration observations) to `max_rate` spikes per step, so over a window of `T` steps a
//! value `a` becomes about `a / scale · max_rate · T` spikes: the chip carries every value in
//! steps of `scale / (max_rate · T)`. The compiler (which chooses the scales) and the trainer's
//! chip-aware mode (which trains through that count quantization) take these definitions from
//! here, so the two cannot drift apart.

/// The percentile of a layer's calibration activations that becomes its scale point.
pub const DEFAULT_SCALE_PERCENTILE: f64 = 99.9;

/// The default spikes per step at a layer's scale point for a window of `timesteps` steps:
/// `2/√T` within 0.05..=0.5 (0.25 at T = 64: 16 spikes at the scale point).
pub fn default_max_rate(timesteps: u32) -> f64 {
    (2.0 / f64::from(timesteps).sqrt()).clamp(0.05, 0.5)
}

/// The `p`-th percentile (nearest rank) of `values`, ignoring non-finite ones; 0 for none.
pub fn percentile(values: impl Iterator<Item = f64>, p: f64) -> f64 {
    let mut v: Vec<f64> = values.filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return 0.0;
    }
    v.sort_by(f64::total_cmp);
    let rank = ((p / 100.0) * v.len() as f64).ceil() as usize;
    v[rank.clamp(1, v.len()) - 1]
}

/// Per observation value (`dim` of them), its largest magnitude over `rows`: the per-value
/// input scale. A value that never moves (at most 1e-9 in every row) gets 0, so it carries
/// nothing: a folded normalization of a constant input gives it huge weights, which say
/// nothing the calibration set exercised.
pub fn value_ranges<'a>(rows: impl Iterator<Item = &'a [f32]>, dim: usize) -> Vec<f64> {
    let mut top = vec![0.0f64; dim];
    for r in rows {
        for (t, &x) in top.iter_mut().zip(r) {
            *t = t.max(f64::from(x).abs());
        }
    }
    top.into_iter().map(|t| if t > 1e-9 { t } else { 0.0 }).collect()
}

/// A value as the chip's spike count carries it: `a` rounded to the nearest multiple of
/// `scale / levels` (the count at the scale point is `levels = max_rate · T`), with the count
/// at most `max_count` (a compartment fires at most once per step, so `max_count = T`), sign
/// kept. A scale of 0 (a value the calibration never saw move) carries nothing.
pub fn count_quantize(a: f32, scale: f32, levels: u32, max_count: u32) -> f32 {
    count_quantize_at(a, scale, levels, max_count, 0.5)
}

/// [`count_quantize`] with the rounding's phase given: the count is `⌊|a| / step + phase⌋`
/// (`phase` 0.5 rounds to the nearest level; a phase drawn uniformly from `[0, 1)` rounds
/// up or down at random, unbiased, as a spike train of unknown start does).
pub fn count_quantize_at(a: f32, scale: f32, levels: u32, max_count: u32, phase: f32) -> f32 {
    if scale.is_nan() || scale <= 0.0 || levels == 0 {
        return 0.0;
    }
    let step = scale / levels as f32;
    let count = (a.abs() / step + phase).floor().min(max_count as f32);
    (count * step).copysign(a)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_default_rate_gives_16_spikes_at_t_64() {
        assert_eq!(default_max_rate(64), 0.25);
        assert_eq!(default_max_rate(4), 0.5);
        assert_eq!(default_max_rate(4096), 0.05);
    }

    #[test]
    fn percentile_is_nearest_rank() {
        let v = (1..=1000).map(f64::from);
        // 0.999 · 1000 is a hair above 999 in f64, so the rank is 1000, as in the compiler.
        assert_eq!(percentile(v.clone(), 99.9), 1000.0);
        assert_eq!(percentile(v.clone(), 50.0), 500.0);
        assert_eq!(percentile(v, 100.0), 1000.0);
        assert_eq!(percentile([f64::NAN, 2.0].into_iter(), 50.0), 2.0);
        assert_eq!(percentile(std::iter::empty(), 50.0), 0.0);
    }

    #[test]
    fn value_ranges_are_the_largest_magnitudes_and_zero_for_still_values() {
        let rows = [vec![1.0f32, -3.0, 0.0], vec![-2.0, 1.0, 1e-12]];
        assert_eq!(value_ranges(rows.iter().map(Vec::as_slice), 3), vec![2.0, 3.0, 0.0]);
    }

    #[test]
    fn counts_round_to_the_nearest_level_and_saturate_at_one_spike_per_step() {
        // scale 2, 16 levels: steps of 0.125.
        assert_eq!(count_quantize(0.3, 2.0, 16, 64), 0.25);
        assert_eq!(count_quantize(0.32, 2.0, 16, 64), 0.375);
        assert_eq!(count_quantize(-0.3, 2.0, 16, 64), -0.25);
        assert_eq!(count_quantize(0.05, 2.0, 16, 64), 0.0);
        // Above the scale point the count keeps growing, up to one spike per step.
        assert_eq!(count_quantize(3.0, 2.0, 16, 64), 3.0);
        assert_eq!(count_quantize(100.0, 2.0, 16, 64), 8.0);
        assert_eq!(count_quantize(1.0, 0.0, 16, 64), 0.0);
        // With a phase: 0.3 is 2.4 steps, so phases below 0.6 give 2 counts, above 3.
        assert_eq!(count_quantize_at(0.3, 2.0, 16, 64, 0.59), 0.25);
        assert_eq!(count_quantize_at(0.3, 2.0, 16, 64, 0.61), 0.375);
    }
}
