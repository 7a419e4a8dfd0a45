//! The fidelity report: how closely a placement program computes the function of the float
//! model it was compiled from, measured on the same observations (FIDELITY.md, "How to tell
//! whether a change helped").
//!
//! Per output: the least-squares gain and offset of the chip's value on the float value (a
//! gain below 1 is systematic loss, scatter without gain error is count noise), and the
//! relative RMSE; per categorical head, how often the chip picks the float model's action.
//! Per spiking layer: the chip's rate (spikes per step) against the float activation of the
//! same neuron (slope, offset, R²), spikes per neuron per inference, and the fractions of
//! neurons that never fire and of inferences in which a neuron fires on every step.

use anyhow::{Context, Result, bail};
use s2act_ir::program::{Head, Program};
use s2act_ir::{Graph, Op, Outlet, Tensor};
use serde::Serialize;

/// The whole report.
#[derive(Clone, Debug, Serialize)]
pub struct FidelityReport {
    /// Observations compared.
    pub observations: usize,
    /// Time steps per inference of the program.
    pub timesteps: u32,
    /// Per output value, in probe order.
    pub outputs: Vec<OutputFidelity>,
    /// The mean gain over outputs.
    pub mean_gain: f64,
    /// RMSE of all outputs over the RMS of the float outputs.
    pub relative_rmse: f64,
    /// Fraction of observations where the chip's action equals the float model's (categorical
    /// heads; `None` for a continuous head).
    pub argmax_agreement: Option<f64>,
    /// Per layer of the program, in program order.
    pub layers: Vec<LayerFidelity>,
    /// Per observation, the chip's and the float model's outputs (for the scatter plot; not
    /// serialized, the JSON stays a summary).
    #[serde(skip)]
    pub values: Vec<(Vec<f64>, Vec<f64>)>,
}

/// One output value.
#[derive(Clone, Debug, Serialize)]
pub struct OutputFidelity {
    /// Position among the outputs.
    pub index: usize,
    /// Least-squares slope of chip on float (`None` when the float value never varies).
    pub gain: Option<f64>,
    /// Least-squares intercept of chip on float.
    pub offset: Option<f64>,
    /// RMSE over the RMS of the float value.
    pub relative_rmse: f64,
}

/// One layer of the program.
#[derive(Clone, Debug, Serialize)]
pub struct LayerFidelity {
    /// The program's layer name.
    pub name: String,
    /// `encoder`, `hidden` or `readout`.
    pub role: String,
    /// Neurons.
    pub size: u32,
    /// Chip rate (spikes per step) on float activation: slope, offset and R² (hidden layers
    /// whose float activation was found; `None` otherwise).
    pub rate_fit: Option<Fit>,
    /// Spike statistics (spiking layers; the readout's accumulators never spike).
    pub spikes: Option<SpikeStats>,
}

/// How a spiking layer fired.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct SpikeStats {
    /// Mean spikes per neuron per inference.
    pub per_neuron: f64,
    /// Fraction of neurons that never fired over all observations.
    pub silent: f64,
    /// Fraction of (neuron, observation) pairs that fired on every step.
    pub saturated: f64,
}

/// A least-squares line `y = slope · x + offset` and its coefficient of determination.
#[derive(Clone, Copy, Debug, Serialize)]
pub struct Fit {
    /// Slope.
    pub slope: f64,
    /// Intercept.
    pub offset: f64,
    /// R² (`None` when `y` never varies).
    pub r2: Option<f64>,
}

/// Fits `y` on `x` by least squares; `None` when `x` never varies.
pub fn fit(x: &[f64], y: &[f64]) -> Option<Fit> {
    let n = x.len().min(y.len()) as f64;
    if n < 2.0 {
        return None;
    }
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|a| (a - mx).powi(2)).sum();
    let syy: f64 = y.iter().map(|b| (b - my).powi(2)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx <= 0.0 {
        return None;
    }
    let slope = sxy / sxx;
    let offset = my - slope * mx;
    let ss_res: f64 = x.iter().zip(y).map(|(a, b)| (b - slope * a - offset).powi(2)).sum();
    Some(Fit { slope, offset, r2: (syy > 0.0).then(|| 1.0 - ss_res / syy) })
}

/// RMS of `a − b` over the RMS of `b` (NaN when `b` is all zero).
fn relative_rmse(chip: &[f64], float: &[f64]) -> f64 {
    let err: f64 = chip.iter().zip(float).map(|(c, f)| (c - f).powi(2)).sum();
    let scale: f64 = float.iter().map(|f| f * f).sum();
    (err / scale).sqrt()
}

/// Runs `program` on the simulator and `graph` (the optimized float model) on the
/// interpreter for every row of `observations` (each clipped as the program's host clips it)
/// and compares them.
pub fn measure(program: &Program, graph: &Graph, observations: &[Vec<f32>]) -> Result<FidelityReport> {
    if observations.is_empty() {
        bail!("the fidelity report needs at least one observation");
    }
    let clip = program.observation_clip();
    let rows: Vec<Vec<f32>> =
        observations.iter().map(|o| o.iter().zip(&clip).map(|(v, (lo, hi))| v.clamp(*lo, *hi)).collect()).collect();
    let values = s2act_compiler::interp::eval_values(graph, &[input_batch(graph, &rows)?])
        .context("evaluating the float model")?;
    let float_out = graph_output(graph, &values, rows.len())?;
    let ChipRun { counts: spikes, outputs: chip_out } = simulate(program, observations)?;
    let n_out = chip_out[0].len();
    if float_out[0].len() != n_out {
        bail!("the program gives {n_out} outputs per observation, the model {}", float_out[0].len());
    }
    let layers = program
        .layers
        .iter()
        .zip(&spikes)
        .map(|(layer, counts)| layer_fidelity(layer, counts, program.timesteps, graph, &values))
        .collect();
    Ok(report_from(rows.len(), program, chip_out, float_out, layers))
}

/// [`measure`] for a PopSAN actor (`s2act train --method popsan`), against its own spiking
/// float model: the chip's decoded outputs against the float model's, and per layer the
/// chip's spike rate against the float model's for the same neuron (the relay neurons that
/// carry biases have no float counterpart and are left out of the fit).
pub fn measure_popsan(
    program: &Program,
    net: &s2act_trainer::popsan::PopSanNet,
    observations: &[Vec<f32>],
) -> Result<FidelityReport> {
    if observations.is_empty() {
        bail!("the fidelity report needs at least one observation");
    }
    let clip = program.observation_clip();
    let rows: Vec<Vec<f32>> =
        observations.iter().map(|o| o.iter().zip(&clip).map(|(v, (lo, hi))| v.clamp(*lo, *hi)).collect()).collect();
    let float: Vec<(Vec<f32>, Vec<Vec<u32>>)> = rows.iter().map(|r| net.run_spikes(&net.encode(r))).collect();
    let float_out: Vec<Vec<f64>> = float.iter().map(|(o, _)| o.iter().map(|&v| f64::from(v)).collect()).collect();
    let ChipRun { counts: spikes, outputs: chip_out } = simulate(program, observations)?;
    let n_out = chip_out[0].len();
    if float_out[0].len() != n_out {
        bail!("the program gives {n_out} outputs per observation, the model {}", float_out[0].len());
    }
    let window = f64::from(net.cfg.timesteps);
    let layers = program
        .layers
        .iter()
        .zip(&spikes)
        .enumerate()
        .map(|(l, (layer, counts))| {
            let mut report =
                layer_fidelity(layer, counts, program.timesteps, &Graph::new("popsan"), &Default::default());
            if let Some(width) = net.layers.get(l).map(|d| d.n_out()) {
                let (mut chip_rate, mut float_rate) = (Vec::new(), Vec::new());
                for (c, (_, f)) in counts.iter().zip(&float) {
                    chip_rate.extend(c.iter().take(width).map(|&n| f64::from(n) / window));
                    float_rate.extend(f[l].iter().map(|&n| f64::from(n) / window));
                }
                report.rate_fit = fit(&float_rate, &chip_rate);
            }
            report
        })
        .collect();
    Ok(report_from(rows.len(), program, chip_out, float_out, layers))
}

/// The report's output statistics of `chip` against `float` outputs.
fn report_from(
    observations: usize,
    program: &Program,
    chip_out: Vec<Vec<f64>>,
    float_out: Vec<Vec<f64>>,
    layers: Vec<LayerFidelity>,
) -> FidelityReport {
    let column = |rows: &[Vec<f64>], j: usize| -> Vec<f64> { rows.iter().map(|r| r[j]).collect() };
    let n_out = chip_out.first().map_or(0, Vec::len);
    let outputs: Vec<OutputFidelity> = (0..n_out)
        .map(|j| {
            let (c, f) = (column(&chip_out, j), column(&float_out, j));
            let line = fit(&f, &c);
            OutputFidelity {
                index: j,
                gain: line.map(|l| l.slope),
                offset: line.map(|l| l.offset),
                relative_rmse: relative_rmse(&c, &f),
            }
        })
        .collect();
    let gains: Vec<f64> = outputs.iter().filter_map(|o| o.gain).collect();
    let all_chip: Vec<f64> = chip_out.iter().flatten().copied().collect();
    let all_float: Vec<f64> = float_out.iter().flatten().copied().collect();
    FidelityReport {
        observations,
        timesteps: program.timesteps,
        outputs,
        mean_gain: gains.iter().sum::<f64>() / gains.len().max(1) as f64,
        relative_rmse: relative_rmse(&all_chip, &all_float),
        argmax_agreement: argmax_agreement(&program.head, &chip_out, &float_out),
        layers,
        values: chip_out.into_iter().zip(float_out).collect(),
    }
}

/// `rows` as one batch in the shape of the model's input (`[N, 2, 3]` for an input the
/// model flattens itself; each row is the flattened observation).
pub fn input_batch(graph: &Graph, rows: &[Vec<f32>]) -> Result<Tensor> {
    let input = *graph.inputs.first().context("the model has no input")?;
    let mut shape = vec![rows.len()];
    for d in graph[input].outputs[0].shape.iter().skip(1) {
        shape.push(d.fixed().context("the model's input has a symbolic dimension after the batch")?);
    }
    let width: usize = shape[1..].iter().product();
    if let Some((i, r)) = rows.iter().enumerate().find(|(_, r)| r.len() != width) {
        bail!("observation {i} has {} values, the model's input takes {width}", r.len());
    }
    Ok(Tensor::from_f32(shape, rows.concat()))
}

/// What the simulator produced for every observation: per program layer the spike counts
/// (`counts[layer][observation][neuron]`), and the outputs.
pub struct ChipRun {
    /// Spike counts per layer, observation and neuron.
    pub counts: Vec<Vec<Vec<u32>>>,
    /// Decoded outputs per observation.
    pub outputs: Vec<Vec<f64>>,
}

/// Runs `program` on every observation (each inference from reset, as the program says), on
/// the batched simulator ([`crate::policy::MAX_LANES`] observations at a time; the same
/// results as one at a time).
pub fn simulate(program: &Program, observations: &[Vec<f32>]) -> Result<ChipRun> {
    let lanes = observations.len().clamp(1, crate::policy::MAX_LANES);
    let mut sim = s2act_runtime::BatchSimulator::new(program, lanes).context("loading the program")?;
    let mut counts = vec![Vec::with_capacity(observations.len()); program.layers.len()];
    let mut outputs = Vec::with_capacity(observations.len());
    let mut inferences = Vec::with_capacity(lanes);
    for (g, group) in observations.chunks(lanes).enumerate() {
        sim.infer_batch_into(group, &mut inferences)
            .map_err(|e| crate::policy::batch_error(e, g * lanes).context("simulating the observations"))?;
        for (lane, inference) in inferences.iter().enumerate() {
            for (l, c) in counts.iter_mut().enumerate() {
                c.push(sim.layer_spike_counts(lane, l)?);
            }
            outputs.push(inference.outputs.clone());
        }
    }
    Ok(ChipRun { counts, outputs })
}

/// The model's (single) output per observation.
fn graph_output(graph: &Graph, values: &std::collections::HashMap<Outlet, Tensor>, n: usize) -> Result<Vec<Vec<f64>>> {
    let out = *graph.outputs.first().context("the model has no output")?;
    let operand = *graph.operands(out).first().context("the model's output node reads nothing")?;
    let tensor = values.get(&operand).context("the model's output was not evaluated")?;
    let v = tensor.to_f64_vec();
    Ok(v.chunks(v.len() / n.max(1)).map(<[f64]>::to_vec).collect())
}

fn argmax_agreement(head: &Head, chip: &[Vec<f64>], float: &[Vec<f64>]) -> Option<f64> {
    head.categorical_sizes()?;
    let mut a = vec![0.0f32; head.action_dim()];
    let mut b = a.clone();
    let agree = chip
        .iter()
        .zip(float)
        .filter(|(c, f)| {
            head.greedy(c, &mut a);
            head.greedy(f, &mut b);
            a == b
        })
        .count();
    Some(agree as f64 / chip.len().max(1) as f64)
}

fn layer_fidelity(
    layer: &s2act_ir::program::Layer,
    counts: &[Vec<u32>],
    timesteps: u32,
    graph: &Graph,
    values: &std::collections::HashMap<Outlet, Tensor>,
) -> LayerFidelity {
    let size = layer.size as usize;
    let n = counts.len().max(1) as f64;
    let total: u64 = counts.iter().flatten().map(|&c| u64::from(c)).sum();
    let fired: Vec<bool> = (0..size).map(|k| counts.iter().any(|c| c.get(k).is_some_and(|&s| s > 0))).collect();
    let saturated = counts.iter().flatten().filter(|&&c| c >= timesteps).count();
    let rate_fit = (layer.role == "hidden")
        .then(|| float_activation(graph, values, layer.onnx_name.as_deref()?))
        .flatten()
        .filter(|a| a.len() == counts.len() * size)
        .and_then(|activation| {
            let rates: Vec<f64> =
                counts.iter().flatten().map(|&c| f64::from(c) / f64::from(timesteps.max(1))).collect();
            fit(&activation, &rates)
        });
    LayerFidelity {
        name: layer.name.clone(),
        role: layer.role.clone(),
        size: layer.size,
        rate_fit,
        spikes: (layer.role != "readout").then(|| SpikeStats {
            per_neuron: total as f64 / (n * size.max(1) as f64),
            silent: fired.iter().filter(|f| !**f).count() as f64 / size.max(1) as f64,
            saturated: saturated as f64 / (n * size.max(1) as f64),
        }),
    }
}

/// The float activation of the layer whose dense node is called `name`: the output of the
/// activation that reads it, row-major over observations.
fn float_activation(graph: &Graph, values: &std::collections::HashMap<Outlet, Tensor>, name: &str) -> Option<Vec<f64>> {
    let dense = graph.node_ids().into_iter().find(|&n| graph[n].name.as_deref() == Some(name))?;
    let (activation, _) = graph
        .consumers(Outlet { node: dense, port: 0 })
        .into_iter()
        .find(|&(c, _)| matches!(graph[c].op, Op::Relu | Op::SoftRellif(_)))?;
    values.get(&Outlet { node: activation, port: 0 }).map(Tensor::to_f64_vec)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fit_recovers_a_line_and_its_r2() {
        let x = [0.0, 1.0, 2.0, 3.0];
        let y: Vec<f64> = x.iter().map(|v| 0.5 * v + 0.25).collect();
        let f = fit(&x, &y).unwrap();
        assert!((f.slope - 0.5).abs() < 1e-12 && (f.offset - 0.25).abs() < 1e-12, "{f:?}");
        assert!((f.r2.unwrap() - 1.0).abs() < 1e-12);
        assert!(fit(&[1.0, 1.0], &[0.0, 2.0]).is_none(), "no slope without variation in x");
    }

    #[test]
    fn relative_rmse_is_zero_for_equal_values_and_scales() {
        assert_eq!(relative_rmse(&[1.0, -2.0], &[1.0, -2.0]), 0.0);
        assert!((relative_rmse(&[0.5, -1.0], &[1.0, -2.0]) - 0.5).abs() < 1e-12);
    }
}
