//! Scale selection: calibration statistics, bounds propagated through the weights when there
//! is no calibration set, and saturation counts.

use super::QuantizeError;
use super::chain::{Chain, FloatLayer};

/// The nearest-rank percentile: the one definition, shared with the trainer's chip-aware mode.
pub use s2act_ir::rate_code::percentile;

/// Checks calibration rows: the right width, finite values. Errors name the row.
pub fn check_rows(rows: &[Vec<f32>], width: usize) -> Result<Vec<Vec<f32>>, QuantizeError> {
    if rows.is_empty() {
        return Err(QuantizeError::Options("the calibration set is empty".into()));
    }
    for (i, r) in rows.iter().enumerate() {
        if r.len() != width {
            return Err(QuantizeError::Options(format!(
                "calibration observation {i} has {} values, the model expects {width}",
                r.len()
            )));
        }
        if let Some(j) = r.iter().position(|x| !x.is_finite()) {
            return Err(QuantizeError::Options(format!("calibration observation {i}, value {j} is {}", r[j])));
        }
    }
    Ok(rows.to_vec())
}

/// Scale points without calibration: interval bounds propagated from inputs in
/// `[−x_max, x_max]` through each layer (loose, so rates stay well below saturation).
pub fn bound_points(chain: &Chain, x_max: f64) -> Vec<f64> {
    let mut reach = vec![x_max; chain.obs_dim];
    let mut points = Vec::with_capacity(chain.layers.len());
    for layer in &chain.layers {
        let (hi, lo) = interval(layer, &reach);
        let point = match &layer.act {
            Some(act) => {
                let a: Vec<f64> = hi.iter().map(|&h| act.eval(h).max(0.0)).collect();
                reach = a.clone();
                a.iter().fold(0.0f64, |m, &x| m.max(x))
            }
            None => hi.iter().chain(lo.iter()).fold(0.0f64, |m, x| m.max(x.abs())),
        };
        points.push(point);
    }
    points
}

/// Upper and lower bounds of `W x + b` for |x_i| ≤ reach_i.
fn interval(layer: &FloatLayer, reach: &[f64]) -> (Vec<f64>, Vec<f64>) {
    let (out, inp) = (layer.dense.out_features(), layer.dense.in_features());
    let w = layer.dense.weight.to_f64_vec();
    let b = layer.dense.bias.as_ref().map_or_else(|| vec![0.0; out], s2act_ir::Tensor::to_f64_vec);
    let spread: Vec<f64> = (0..out).map(|j| (0..inp).map(|i| w[j * inp + i].abs() * reach[i]).sum()).collect();
    (b.iter().zip(&spread).map(|(b, s)| b + s).collect(), b.iter().zip(&spread).map(|(b, s)| b - s).collect())
}

/// The largest |W x + b| of the first layer: over the calibration rows, or bounded.
pub fn host_current_bound(layer: &FloatLayer, rows: Option<&[Vec<f32>]>, obs_dim: usize, x_max: f64) -> f64 {
    match rows {
        None => {
            let (hi, lo) = interval(layer, &vec![x_max; obs_dim]);
            hi.iter().chain(lo.iter()).fold(0.0f64, |m, x| m.max(x.abs()))
        }
        Some(rows) => {
            let (out, inp) = (layer.dense.out_features(), layer.dense.in_features());
            let w = layer.dense.weight.to_f64_vec();
            let b = layer.dense.bias.as_ref().map_or_else(|| vec![0.0; out], s2act_ir::Tensor::to_f64_vec);
            let mut m = 0.0f64;
            for r in rows {
                for j in 0..out {
                    let v: f64 = (0..inp).map(|i| w[j * inp + i] * f64::from(r[i])).sum::<f64>() + b[j];
                    m = m.max(v.abs());
                }
            }
            m
        }
    }
}

/// Fractions of samples with some unit above the scale point, and with some unit beyond one
/// spike per step.
pub fn saturation(samples: &[Vec<f64>], a_max: f64, gain: f64) -> (f64, f64) {
    if samples.is_empty() {
        return (0.0, 0.0);
    }
    let above = samples.iter().filter(|s| s.iter().any(|&a| a > a_max)).count();
    let lost = samples.iter().filter(|s| s.iter().any(|&a| a * gain >= 1.0)).count();
    (above as f64 / samples.len() as f64, lost as f64 / samples.len() as f64)
}

/// Deterministic rows spread over the input box, for error checks without calibration.
pub fn box_rows(width: usize, x_max: f64, signed: bool, n: usize) -> Vec<Vec<f32>> {
    let mut state = 0x2545_f491_4f6c_dd1du64;
    let mut next = || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    (0..n)
        .map(|_| {
            (0..width)
                .map(|_| {
                    let u = next();
                    (if signed { (2.0 * u - 1.0) * x_max } else { u * x_max }) as f32
                })
                .collect()
        })
        .collect()
}
