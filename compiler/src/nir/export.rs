//! The optimized float graph as a NIR graph.
//!
//! The chain `input → (dense → activation)* → dense → output` becomes
//! `input → fc1 → lif1 → fc2 → … → fcN → output` (ARCHITECTURE.md, "NIR" has the table):
//!
//! * each dense layer is an `Affine` (`weight` f32 `[out, in]`, `bias` f32 `[out]`, zeros when
//!   the layer has none); a soft-ReLLIF's amplitude is folded into the next layer's weights;
//! * a soft-ReLLIF is the `LIF` neuron whose firing-rate curve it smooths: `tau = τ_m`,
//!   `r = 1`, `v_leak = 0`, `v_threshold = V_th`, `v_reset = 0`; NIR has no refractory period
//!   and no soft rate curve, so `τ_ref`, `γ` and the amplitude go into the node's metadata
//!   (`s2act.tau_ref`, `s2act.gamma`, `s2act.amplitude`) and into a warning when they matter;
//! * a ReLU is an `IF` neuron (`r = 1`, `v_threshold = 1`, `v_reset = 0`), whose rate is
//!   `max(I, 0)` up to the reset's lost overshoot;
//! * the readout stays a plain `Affine` into `Output`: the float network's outputs are currents.
//!
//! NIR is continuous-time and has no integers, so the chip's decays, thresholds and 8-bit
//! weights are not in the file (the placement program holds them); the graph's metadata says
//! so, and carries the model's `s2act.*` metadata (the action head, the observation clip).

use s2act_hdf5::nir::{Graph as NirGraph, Meta, Metadata, Node};
use s2act_hdf5::{Array, Data};
use s2act_ir::{Graph, RateModel};

use super::NirError;
use crate::quantize::chain::read_chain;

/// An exported graph and what NIR could not say about it.
#[derive(Clone, Debug)]
pub struct NirExport {
    /// The NIR graph (write it with `s2act_hdf5::nir::write`).
    pub graph: NirGraph,
    /// What the file cannot express, one sentence each (also in its metadata).
    pub warnings: Vec<String>,
}

fn text(s: impl Into<String>) -> Meta {
    Meta::Text(s.into())
}

fn scalar(x: f64) -> Meta {
    Meta::Array(Array { shape: vec![], data: Data::F64(vec![x]) })
}

/// Exports the optimized graph `g` (phase `optimized`) as NIR; `producer` names the tool and
/// `source` the model, for the metadata.
pub fn export_nir(g: &Graph, producer: &str, source: &str) -> Result<NirExport, NirError> {
    let chain = read_chain(g)?;
    let mut out = NirGraph::default();
    let mut warnings = Vec::new();
    out.nodes.insert("input".into(), Node::new("Input", [("shape", Array::i64(vec![chain.obs_dim as i64]))]));
    let mut prev = "input".to_string();
    // The previous activation's output scale, folded into this layer's weights.
    let mut amplitude = 1.0;
    let mut no_refractory = Vec::new();
    let mut if_layers = Vec::new();
    let n = chain.layers.len();
    for (k, layer) in chain.layers.iter().enumerate() {
        let (rows, cols) = (layer.dense.out_features(), layer.dense.in_features());
        let w = layer.dense.weight.as_f32().ok_or_else(|| NirError::Chain(not_f32(&layer.name)))?;
        let weight: Vec<f32> = w.iter().map(|&x| (f64::from(x) * amplitude) as f32).collect();
        let bias = match &layer.dense.bias {
            Some(b) => b.as_f32().ok_or_else(|| NirError::Chain(not_f32(&layer.name)))?.to_vec(),
            None => vec![0.0; rows],
        };
        let fc = format!("fc{}", k + 1);
        let mut affine =
            Node::new("Affine", [("weight", Array::f32_shaped(vec![rows, cols], weight)), ("bias", Array::f32(bias))]);
        affine.metadata.insert("s2act.source_name".into(), text(layer.name.clone()));
        out.nodes.insert(fc.clone(), affine);
        out.edges.push((prev, fc.clone()));
        prev = fc;
        amplitude = 1.0;
        let Some(act) = layer.act else {
            debug_assert_eq!(k + 1, n, "only the readout has no activation");
            continue;
        };
        let full = |x: f64| Array::f64(vec![x; rows]);
        let (name, node) = match act {
            RateModel::SoftRellif(s) => {
                let mut node = Node::new(
                    "LIF",
                    [
                        ("tau", full(s.tau_m)),
                        ("r", full(1.0)),
                        ("v_leak", full(0.0)),
                        ("v_threshold", full(s.v_th)),
                        ("v_reset", full(0.0)),
                    ],
                );
                let m = &mut node.metadata;
                m.insert("s2act.activation".into(), text("soft_rellif"));
                m.insert("s2act.tau_ref".into(), scalar(s.tau_ref));
                m.insert("s2act.gamma".into(), scalar(s.gamma));
                m.insert("s2act.amplitude".into(), scalar(s.amplitude));
                m.insert(
                    "s2act.not_expressed".into(),
                    text(format!(
                        "the soft-ReLLIF rate curve (gamma = {}) and the refractory period tau_ref = {}: a NIR LIF \
                         fires at the hard LIF rate 1/(tau ln(1 + v_threshold/(I - v_threshold))) without refractoriness",
                        s.gamma, s.tau_ref
                    )),
                );
                if s.tau_ref > 0.0 {
                    no_refractory.push(format!("lif{} (tau_ref = {})", k + 1, s.tau_ref));
                }
                amplitude = s.amplitude;
                (format!("lif{}", k + 1), node)
            }
            RateModel::Relu => {
                let mut node = Node::new("IF", [("r", full(1.0)), ("v_threshold", full(1.0)), ("v_reset", full(0.0))]);
                node.metadata.insert("s2act.activation".into(), text("relu"));
                if_layers.push(format!("if{}", k + 1));
                (format!("if{}", k + 1), node)
            }
            other => {
                return Err(NirError::Chain(crate::quantize::QuantizeError::Layer {
                    layer: layer.name.clone(),
                    reason: format!("activation {other:?} has no NIR neuron"),
                }));
            }
        };
        out.nodes.insert(name.clone(), node);
        out.edges.push((prev, name.clone()));
        prev = name;
    }
    let n_out = chain.layers.last().map_or(0, |l| l.dense.out_features());
    out.nodes.insert("output".into(), Node::new("Output", [("shape", Array::i64(vec![n_out as i64]))]));
    out.edges.push((prev, "output".into()));

    warnings.push(
        "NIR has no integers: this is the float graph, without the chip's rounding of decays, thresholds and \
         8-bit weights (the placement program, --emit program, has them)"
            .to_string(),
    );
    if !no_refractory.is_empty() {
        warnings.push(format!(
            "NIR has no refractory period: {} lose it (kept as metadata s2act.tau_ref, which other tools ignore)",
            no_refractory.join(", ")
        ));
    }
    if !if_layers.is_empty() {
        warnings.push(format!(
            "ReLU layers ({}) are exported as IF neurons, whose rate is max(I, 0) only with reset by subtraction; \
             NIR's IF resets to v_reset = 0",
            if_layers.join(", ")
        ));
    }
    let md: &mut Metadata = &mut out.metadata;
    md.insert("s2act.producer".into(), text(producer));
    md.insert("s2act.source".into(), text(source));
    md.insert(
        "s2act.graph".into(),
        text("the optimized float graph: Affine layers and the neurons of its activations"),
    );
    md.insert("s2act.not_expressed".into(), text(warnings.join("; ")));
    for (k, v) in &g.metadata {
        if k.starts_with("s2act.") {
            md.insert(k.clone(), text(v.clone()));
        }
    }
    Ok(NirExport { graph: out, warnings })
}

fn not_f32(layer: &str) -> crate::quantize::QuantizeError {
    crate::quantize::QuantizeError::Layer { layer: layer.into(), reason: "weights are not f32".into() }
}
