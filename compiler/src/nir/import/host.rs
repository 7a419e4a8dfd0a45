//! The host's share of an imported network, for graphs whose metadata asks for it: the PopSAN
//! actors that `s2act train --method popsan` writes (METHOD.md §6.1), deployed as their
//! authors deployed them on Loihi, with the encoder and the decoder on the host and biases
//! carried by spikes.
//!
//! * `s2act.encoder` (JSON `{"kind": "population", "obs_dim", "pop", "vth", "mu", "sigma"}`):
//!   the graph's input is the spikes of PopSAN's population encoder, which the host computes
//!   from the observation (program format 4, `InputEncoding::Population`); the port then takes
//!   the observation itself, clamped to `s2act.obs_clip_low`/`_high` when given.
//! * `s2act.bias_timing = synaptic`: an `Affine` bias before a neuron enters its synaptic
//!   current through a synapse from a source that spikes every step, as NIR defines it for a
//!   `CubaLIF` (the bias is part of the input `W s + b`) and as PopSAN's bias neurons do,
//!   instead of the compartment's bias register, which adds to `v` at once from the first step.
//!   The sources are host channels for the first layer and relay neurons appended to each
//!   earlier layer (they spike every step), so every layer's bias starts in the step its first
//!   input spikes arrive: the chip computes the float network's steps exactly, one step later
//!   per layer. There are [`RELAYS`] of each, so that the relays' own synapses stay below the
//!   layer's real weights and leave the 8-bit weight range to them.
//! * `s2act.decoder = host`: the trailing `Affine` runs on the host over the last layer's
//!   spike rates (`OutputProbe::host_affine`) instead of as a chip readout, so the decoder's
//!   weights are not rounded to 8 bits.
//! * `s2act.synapses = sign-split`: each layer's synapses are split into an excitatory and an
//!   inhibitory 8-bit format (as PopSAN's authors deployed them, `numWeightBits = 8`), whose
//!   mantissas are every integer in ±255 instead of mixed sign's even ones: twice as fine.
//!   Unless `NirImportOptions::fine_weights` is off, a third, excitatory format three to seven
//!   exponents lower carries each weight's low bits (`Synapses::fine_bits`), as many as the
//!   21-bit synaptic input leaves room for: 8-bit weights alone cost ctf-2v2's actor 1.4 % of
//!   its actions.
//! * `s2act.timesteps`: the network's own window; without `--timesteps` the program runs it
//!   plus one step per chip layer (the pipeline's fill), and decodes the last window.

use s2act_hdf5::nir::{Graph as NirGraph, Meta};
use s2act_ir::program::{HostLinear, InputEncoding, ObsClip, PopulationChannel, Program};
use serde::Deserialize;

use super::{Dynamics, Linear};
use crate::nir::NirError;

/// The encoder the metadata describes.
#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct PopulationSpec {
    kind: String,
    obs_dim: usize,
    pop: usize,
    vth: f64,
    mu: Vec<f64>,
    sigma: Vec<f64>,
}

/// What the graph's metadata asks the host to do.
#[derive(Clone, Debug, Default)]
pub(super) struct HostParts {
    pub encoder: Option<PopulationSpec>,
    pub synaptic_bias: bool,
    pub host_decoder: bool,
    /// `s2act.synapses = sign-split`: excitatory and inhibitory 8-bit synapses.
    pub sign_split: bool,
    /// The network's own window (`s2act.timesteps`).
    pub window: Option<u32>,
    pub obs_clip: Option<(Vec<f32>, Vec<f32>)>,
}

fn bad(key: &str, what: String) -> NirError {
    NirError::Options(format!("graph metadata `{key}`: {what}"))
}

fn text<'a>(graph: &'a NirGraph, key: &str) -> Result<Option<&'a str>, NirError> {
    match graph.metadata.get(key) {
        None => Ok(None),
        Some(Meta::Text(t)) => Ok(Some(t.as_str())),
        Some(_) => Err(bad(key, "expected a string".into())),
    }
}

fn floats(graph: &NirGraph, key: &str) -> Result<Option<Vec<f32>>, NirError> {
    text(graph, key)?
        .map(|t| serde_json::from_str::<Vec<f32>>(t).map_err(|e| bad(key, format!("not a list of numbers: {e}"))))
        .transpose()
}

/// Reads the host's parts from `graph`'s metadata; `n_in` is the input node's size.
pub(super) fn read(graph: &NirGraph, n_in: usize) -> Result<HostParts, NirError> {
    let mut parts = HostParts::default();
    if let Some(t) = text(graph, "s2act.encoder")? {
        let spec: PopulationSpec =
            serde_json::from_str(t).map_err(|e| bad("s2act.encoder", format!("not an encoder description: {e}")))?;
        if spec.kind != "population" {
            return Err(bad("s2act.encoder", format!("kind `{}`: only `population` encoders are known", spec.kind)));
        }
        if spec.obs_dim * spec.pop != n_in || spec.mu.len() != n_in || spec.sigma.len() != n_in {
            return Err(bad(
                "s2act.encoder",
                format!(
                    "{} values × {} neurons with {} centers and {} widths do not match the input's {n_in} spikes",
                    spec.obs_dim,
                    spec.pop,
                    spec.mu.len(),
                    spec.sigma.len()
                ),
            ));
        }
        if !(spec.vth.is_finite() && spec.vth > 0.0) {
            return Err(bad("s2act.encoder", format!("threshold {} must be positive", spec.vth)));
        }
        if let Some(j) =
            (0..n_in).find(|&j| !(spec.mu[j].is_finite() && spec.sigma[j].is_finite() && spec.sigma[j] > 0.0))
        {
            return Err(bad(
                "s2act.encoder",
                format!(
                    "neuron {j}: center {} and width {} must be finite, the width positive",
                    spec.mu[j], spec.sigma[j]
                ),
            ));
        }
        parts.obs_clip = match (floats(graph, "s2act.obs_clip_low")?, floats(graph, "s2act.obs_clip_high")?) {
            (Some(lo), Some(hi)) if lo.len() == spec.obs_dim && hi.len() == spec.obs_dim => Some((lo, hi)),
            (None, None) => None,
            _ => {
                return Err(bad(
                    "s2act.obs_clip_low",
                    format!("the clip bounds need {} values each, as the encoder's observation", spec.obs_dim),
                ));
            }
        };
        parts.encoder = Some(spec);
    }
    parts.synaptic_bias = match text(graph, "s2act.bias_timing")? {
        None | Some("register") => false,
        Some("synaptic") => true,
        Some(other) => return Err(bad("s2act.bias_timing", format!("`{other}`: expected `register` or `synaptic`"))),
    };
    if parts.synaptic_bias && parts.encoder.is_none() {
        return Err(bad("s2act.bias_timing", "`synaptic` needs the host encoder (s2act.encoder) to drive it".into()));
    }
    parts.host_decoder = match text(graph, "s2act.decoder")? {
        None | Some("chip") => false,
        Some("host") => true,
        Some(other) => return Err(bad("s2act.decoder", format!("`{other}`: expected `chip` or `host`"))),
    };
    parts.sign_split = match text(graph, "s2act.synapses")? {
        None | Some("mixed") => false,
        Some("sign-split") => true,
        Some(other) => return Err(bad("s2act.synapses", format!("`{other}`: expected `mixed` or `sign-split`"))),
    };
    parts.window = match graph.metadata.get("s2act.timesteps") {
        None => None,
        Some(Meta::Array(a)) => match a.to_f64()[..] {
            [t] if t >= 1.0 && t.fract() == 0.0 && t <= f64::from(u16::MAX) => Some(t as u32),
            _ => return Err(bad("s2act.timesteps", "expected one whole number of steps".into())),
        },
        Some(Meta::Text(t)) => Some(t.parse().map_err(|_| bad("s2act.timesteps", format!("`{t}` is not a number")))?),
        Some(_) => return Err(bad("s2act.timesteps", "expected a number".into())),
    };
    Ok(parts)
}

/// Relays per layer (and every-step host channels): each relay's drive is split over this
/// many sources, so that its synapses (9/8 of the threshold in all, enough to spike from the
/// first step whatever the decays and the 8-bit rounding) are 9/32 of the threshold each and
/// do not set the layer's weight range, which its real weights should (the range is 8 bits).
pub(super) const RELAYS: usize = 4;

/// `lin` with the bias moved onto a synapse from the first of `sources` every-step sources
/// (new inputs after the others) and, with `relays`, [`RELAYS`] more neurons that the sources
/// drive to spike every step (the next layer's sources). `d` gets the relays' dynamics: the
/// first neuron's, without leak.
pub(super) fn with_bias_synapse(
    lin: &Linear,
    node: &str,
    d: &mut Dynamics,
    sources: usize,
    relays: bool,
) -> Result<Linear, NirError> {
    let m = lin.dense(node)?;
    let (rows, cols) = (lin.rows, lin.cols);
    let n_relays = if relays { RELAYS } else { 0 };
    let (rows2, cols2) = (rows + n_relays, cols + sources);
    let mut m2 = vec![0.0; rows2 * cols2];
    for r in 0..rows {
        m2[r * cols2..r * cols2 + cols].copy_from_slice(&m[r * cols..(r + 1) * cols]);
        m2[r * cols2 + cols] = lin.b[r];
    }
    let (th, gain) = (d.threshold[0], d.gain[0]);
    for r in rows..rows2 {
        d.threshold.push(th);
        d.gain.push(gain);
        d.bias_gain.push(d.bias_gain[0]);
        d.leak.push(0.0);
        for c in cols..cols2 {
            m2[r * cols2 + c] = 1.125 * th / gain / sources as f64;
        }
    }
    Ok(Linear { rows: rows2, cols: cols2, m: Some(m2), diag: Vec::new(), b: vec![0.0; rows2], from: lin.from.clone() })
}

/// Rewrites the emitted program's input port and outputs for the host's parts: the population
/// encoder (and the every-step channel, the port's last, when biases are synaptic), the host
/// decoder `decoder` (`[outputs, probes]` weights and biases), and the real `head`; the
/// provenance records the most fine weight bits of any layer. Validates the result.
pub(super) fn patch(
    program: &mut Program,
    parts: &HostParts,
    decoder: Option<(Vec<f64>, Vec<f64>)>,
    head: &str,
    fine_bits: u8,
) -> Result<(), NirError> {
    let emitted = |what: String| NirError::Options(format!("internal: the emitted program {what}"));
    if let Some(spec) = &parts.encoder {
        let [port] = program.inputs.as_mut_slice() else {
            return Err(emitted(format!("has {} input ports, expected 1", program.inputs.len())));
        };
        let InputEncoding::HostSpikes { targets, .. } = &port.encoding else {
            return Err(emitted("has no host spike input".into()));
        };
        let n_enc = spec.mu.len();
        let sources = if parts.synaptic_bias { RELAYS } else { 0 };
        if targets.len() != n_enc + sources {
            return Err(emitted(format!("has {} spike channels for {n_enc} encoder neurons", targets.len())));
        }
        let channels = targets[..n_enc]
            .iter()
            .enumerate()
            .map(|(j, t)| PopulationChannel {
                index: (j / spec.pop) as u32,
                mu: spec.mu[j],
                sigma: spec.sigma[j],
                axons: t.axons.clone(),
            })
            .collect();
        let always = targets[n_enc..].iter().flat_map(|t| t.axons.iter().copied()).collect();
        port.encoding = InputEncoding::Population { vth: spec.vth, steps: parts.window, channels, always };
        port.size = spec.obs_dim as u32;
        port.clip = parts.obs_clip.clone().map(|(low, high)| ObsClip { low, high });
        port.scale = None;
    }
    if let Some((weight, bias)) = decoder {
        let [probe] = program.outputs.as_mut_slice() else {
            return Err(emitted(format!("has {} output probes, expected 1", program.outputs.len())));
        };
        probe.host_affine = Some(HostLinear {
            weight: weight.iter().map(|&w| w as f32).collect(),
            bias: bias.iter().map(|&b| b as f32).collect(),
        });
    }
    program.head = head.parse().map_err(NirError::Options)?;
    program.format_version = 4;
    let o = &mut program.provenance.options;
    if parts.encoder.is_some() {
        o.insert("encoder".into(), "population (host)".into());
    }
    if parts.synaptic_bias {
        o.insert("bias_timing".into(), "synaptic (relay neurons)".into());
    }
    if parts.host_decoder {
        o.insert("decoder".into(), "host".into());
    }
    if parts.sign_split {
        let synapses = if fine_bits > 0 {
            format!(
                "sign-split (excitatory and inhibitory 8-bit, up to {fine_bits} fine weight bits on a third format)"
            )
        } else {
            "sign-split (excitatory and inhibitory 8-bit)".into()
        };
        o.insert("synapses".into(), synapses);
    }
    program.validate().map_err(|e| emitted(format!("does not validate: {e}")))
}
