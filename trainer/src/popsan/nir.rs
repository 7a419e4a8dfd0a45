//! PopSAN's NIR file: the export (`Affine → CubaLIF` layers whose exact discretization is
//! PopSAN's update, with the encoder, decoder and window in the metadata) and the reading
//! back into a [`PopSanNet`] for `eval --model` and `fidelity --model`.

use std::collections::BTreeMap;

use s2act_hdf5::nir::{Graph as NirGraph, Meta, Node};
use s2act_hdf5::{Array, Data};

use super::{NIR_DT, PopSanNet};
use crate::config::PopSanConfig;
use crate::model::DenseLayer;

/// What the exported graph records about the run (mirrors `export::ExportInfo`).
#[derive(Clone, Debug)]
pub struct NirInfo<'a> {
    /// Scenario name.
    pub env: &'a str,
    /// The action head (`s2act_ir::program::Head`'s text form).
    pub head: String,
    /// The training configuration, as JSON.
    pub train_config_json: String,
    /// The Gaussian head's log standard deviations.
    pub log_std: Option<&'a [f32]>,
    /// Raw-unit observation bounds the host clamps to (the normalized clip), if any.
    pub obs_clip: Option<(Vec<f64>, Vec<f64>)>,
}

fn json_floats(v: impl Iterator<Item = f64>) -> String {
    let items: Vec<String> = v.map(|x| serde_json::Number::from_f64(x).map_or("0".into(), |n| n.to_string())).collect();
    format!("[{}]", items.join(","))
}

/// The actor as a NIR graph: `input` (the encoder's spikes, `obs_dim · encoder_pop` of them)
/// `→ fc1 → lif1 → … → fc_out → lif_out → dec → output`, every neuron a `CubaLIF` whose exact
/// discretization at [`NIR_DT`] is PopSAN's update (`τ_syn = dt / ln 2` for the current's ½,
/// `τ_mem = dt / ln (4/3)` for the voltage's ¾, `w_in = 1/(1 − ½)` and `r = 1/(1 − ¾)` so
/// that a step's input adds exactly `W s + b` to the current and the current exactly to the
/// voltage). `dec` is the grouped decoder as a block-diagonal `Affine` on the output spikes;
/// the metadata marks it to run on the host (`s2act.decoder = host`, over spike rates) and
/// describes the encoder (`s2act.encoder`, JSON, in raw observation units) and the window
/// (`s2act.timesteps`). `net` must be [`PopSanNet::fold_normalization`]'s raw-unit network.
pub fn export_nir(net: &PopSanNet, info: &NirInfo) -> NirGraph {
    let c = &net.cfg;
    let mut g = NirGraph::default();
    let n_enc = net.mu.len();
    g.nodes.insert("input".into(), Node::new("Input", [("shape", Array::i64(vec![n_enc as i64]))]));
    let mut prev = "input".to_string();
    let tau_syn = NIR_DT / (1.0 / c.current_decay).ln();
    let tau_mem = NIR_DT / (1.0 / c.voltage_decay).ln();
    let n_layers = net.layers.len();
    for (k, layer) in net.layers.iter().enumerate() {
        let (rows, cols) = (layer.n_out(), layer.n_in());
        let name = if k + 1 == n_layers { "out".to_string() } else { format!("{}", k + 1) };
        let fc = format!("fc_{name}");
        g.nodes.insert(
            fc.clone(),
            Node::new(
                "Affine",
                [
                    ("weight", Array::f32_shaped(vec![rows, cols], layer.weight.clone())),
                    ("bias", Array::f32(layer.bias.clone())),
                ],
            ),
        );
        g.edges.push((prev, fc.clone()));
        let full = |x: f64| Array::f64(vec![x; rows]);
        let lif = format!("lif_{name}");
        g.nodes.insert(
            lif.clone(),
            Node::new(
                "CubaLIF",
                [
                    ("tau_syn", full(tau_syn)),
                    ("tau_mem", full(tau_mem)),
                    ("r", full(1.0 / (1.0 - c.voltage_decay))),
                    ("w_in", full(1.0 / (1.0 - c.current_decay))),
                    ("v_leak", full(0.0)),
                    ("v_threshold", full(c.vth)),
                    ("v_reset", full(0.0)),
                ],
            ),
        );
        g.edges.push((fc, lif.clone()));
        prev = lif;
    }
    let (n_act, pd) = (net.n_out(), c.decoder_pop);
    let mut dec = vec![0.0f32; n_act * n_act * pd];
    for a in 0..n_act {
        for k in 0..pd {
            dec[a * n_act * pd + a * pd + k] = net.dec_w[a * pd + k];
        }
    }
    g.nodes.insert(
        "dec".into(),
        Node::new(
            "Affine",
            [("weight", Array::f32_shaped(vec![n_act, n_act * pd], dec)), ("bias", Array::f32(net.dec_b.clone()))],
        ),
    );
    g.edges.push((prev, "dec".into()));
    g.nodes.insert("output".into(), Node::new("Output", [("shape", Array::i64(vec![n_act as i64]))]));
    g.edges.push(("dec".into(), "output".into()));

    let text = |s: &str| Meta::Text(s.to_string());
    let md: &mut BTreeMap<String, Meta> = &mut g.metadata;
    md.insert("s2act.producer".into(), text(concat!("s2act-trainer ", env!("CARGO_PKG_VERSION"))));
    md.insert("s2act.method".into(), text("popsan"));
    md.insert("s2act.env".into(), text(info.env));
    md.insert("s2act.head".into(), text(&info.head));
    md.insert("s2act.train_config".into(), text(&info.train_config_json));
    md.insert(
        "s2act.timesteps".into(),
        Meta::Array(Array { shape: vec![], data: Data::I64(vec![i64::from(c.timesteps)]) }),
    );
    md.insert("s2act.dt".into(), Meta::Array(Array { shape: vec![], data: Data::F64(vec![NIR_DT]) }));
    md.insert("s2act.decoder".into(), text("host"));
    md.insert("s2act.bias_timing".into(), text("synaptic"));
    md.insert("s2act.synapses".into(), text("sign-split"));
    md.insert(
        "s2act.encoder".into(),
        text(&format!(
            "{{\"kind\":\"population\",\"obs_dim\":{},\"pop\":{},\"vth\":{},\"mu\":{},\"sigma\":{}}}",
            net.obs_dim,
            c.encoder_pop,
            c.encoder_vth,
            json_floats(net.mu.iter().copied()),
            json_floats(net.sigma.iter().copied())
        )),
    );
    if let Some(ls) = info.log_std {
        md.insert("s2act.log_std".into(), text(&json_floats(ls.iter().map(|&v| f64::from(v)))));
    }
    if let Some((lo, hi)) = &info.obs_clip {
        md.insert("s2act.obs_clip_low".into(), text(&json_floats(lo.iter().copied())));
        md.insert("s2act.obs_clip_high".into(), text(&json_floats(hi.iter().copied())));
    }
    md.insert(
        "s2act.graph".into(),
        text(
            "PopSAN actor: the input is the host encoder's spikes (s2act.encoder), every layer a CubaLIF whose \
             exact discretization at s2act.dt is PopSAN's update; dec runs on the host over the output spike rates \
             of s2act.timesteps steps",
        ),
    );
    g
}

/// A PopSAN actor read back from its NIR file ([`PopSanModel::from_nir`]), with what the file
/// records about it.
#[derive(Clone, Debug)]
pub struct PopSanModel {
    /// The network, fed raw observations.
    pub net: PopSanNet,
    /// The scenario it was trained on (`s2act.env`).
    pub env: Option<String>,
    /// The action head (`s2act.head`, text form).
    pub head: Option<String>,
    /// Raw-unit bounds the host clamps observations to.
    pub obs_clip: Option<(Vec<f32>, Vec<f32>)>,
    /// The Gaussian head's log standard deviations.
    pub log_std: Option<Vec<f32>>,
}

fn meta_text<'a>(g: &'a NirGraph, key: &str) -> Option<&'a str> {
    match g.metadata.get(key) {
        Some(Meta::Text(t)) => Some(t),
        _ => None,
    }
}

fn meta_floats(g: &NirGraph, key: &str) -> Result<Option<Vec<f32>>, String> {
    meta_text(g, key)
        .map(|t| serde_json::from_str(t).map_err(|e| format!("metadata {key} is not a list of numbers: {e}")))
        .transpose()
}

/// The encoder description in `s2act.encoder`.
#[derive(serde::Deserialize)]
struct EncoderMeta {
    kind: String,
    obs_dim: usize,
    pop: usize,
    vth: f64,
    mu: Vec<f64>,
    sigma: Vec<f64>,
}

impl PopSanModel {
    /// Reads a graph written by [`export_nir`]: the chain `input → (Affine → CubaLIF)+ →
    /// Affine → output` with PopSAN's decays, and the encoder, window and decoder in the
    /// metadata. Anything else is refused with the node or key that differs.
    pub fn from_nir(g: &NirGraph) -> Result<PopSanModel, String> {
        if meta_text(g, "s2act.method") != Some("popsan") {
            return Err("not a PopSAN actor (its metadata has no s2act.method = popsan); compile other NIR graphs \
                        with s2act-compile and evaluate the program"
                .into());
        }
        let enc: EncoderMeta =
            serde_json::from_str(meta_text(g, "s2act.encoder").ok_or("metadata s2act.encoder is missing")?)
                .map_err(|e| format!("metadata s2act.encoder: {e}"))?;
        if enc.kind != "population" || enc.mu.len() != enc.obs_dim * enc.pop || enc.sigma.len() != enc.mu.len() {
            return Err(format!(
                "metadata s2act.encoder: a population encoder of {} values × {} neurons needs as many centers and widths",
                enc.obs_dim, enc.pop
            ));
        }
        let timesteps = match g.metadata.get("s2act.timesteps") {
            Some(Meta::Array(a)) => match a.to_f64()[..] {
                [t] if t >= 1.0 && t.fract() == 0.0 => t as u32,
                _ => return Err("metadata s2act.timesteps is not a whole number of steps".into()),
            },
            _ => return Err("metadata s2act.timesteps is missing".into()),
        };
        let dt = match g.metadata.get("s2act.dt") {
            Some(Meta::Array(a)) => a.to_f64().first().copied().unwrap_or(NIR_DT),
            _ => NIR_DT,
        };
        // Walk the chain from the input along the edges.
        let next = |from: &str| -> Result<String, String> {
            let outs: Vec<&String> = g.edges.iter().filter(|(a, _)| a == from).map(|(_, b)| b).collect();
            match outs[..] {
                [one] => Ok(one.clone()),
                _ => Err(format!("node `{from}` feeds {} nodes, a PopSAN actor is a chain", outs.len())),
            }
        };
        let node =
            |name: &str| g.nodes.get(name).ok_or_else(|| format!("an edge names node `{name}`, which is missing"));
        let f32s = |name: &str, key: &str| -> Result<Vec<f32>, String> {
            let a = node(name)?.param(key).ok_or_else(|| format!("node `{name}` has no `{key}`"))?;
            Ok(a.to_f64().iter().map(|&x| x as f32).collect())
        };
        let mut cur = next("input")?;
        let mut layers = Vec::new();
        let mut decays: Option<(f64, f64, f64)> = None;
        let dec_name = loop {
            let fc = cur.clone();
            if node(&fc)?.kind != "Affine" {
                return Err(format!("node `{fc}` is a {}, expected an Affine", node(&fc)?.kind));
            }
            let after = next(&fc)?;
            if after == "output" {
                break fc;
            }
            let lif = node(&after)?;
            if lif.kind != "CubaLIF" {
                return Err(format!("node `{after}` is a {}, expected a CubaLIF", lif.kind));
            }
            let scalar = |key: &str| -> Result<f64, String> {
                let v = lif.param(key).ok_or_else(|| format!("node `{after}` has no `{key}`"))?.to_f64();
                match v.first() {
                    Some(&x) if v.iter().all(|&y| y == x) => Ok(x),
                    _ => Err(format!("node `{after}`: `{key}` differs between neurons, PopSAN's layers share it")),
                }
            };
            // exp(−dt/τ) of the written τ returns the retention up to float rounding (½ comes
            // back as 0.49999999999999994): snapped to 12 digits, as written.
            let snap = |x: f64| (x * 1e12).round() / 1e12;
            let cd = snap((-dt / scalar("tau_syn")?).exp());
            let vd = snap((-dt / scalar("tau_mem")?).exp());
            let vth = scalar("v_threshold")?;
            let unit_gain =
                (scalar("w_in")? * (1.0 - cd) - 1.0).abs() < 1e-9 && (scalar("r")? * (1.0 - vd) - 1.0).abs() < 1e-9;
            if !unit_gain || scalar("v_leak")? != 0.0 || scalar("v_reset")? != 0.0 {
                return Err(format!("node `{after}` is not a PopSAN neuron (unit input gains, no leak, reset to 0)"));
            }
            if let Some((c0, v0, t0)) = decays
                && ((c0 - cd).abs() > 1e-9 || (v0 - vd).abs() > 1e-9 || t0 != vth)
            {
                return Err(format!("node `{after}`: its decays or threshold differ from the first layer's"));
            }
            decays = Some((cd, vd, vth));
            layers.push(DenseLayer { weight: f32s(&fc, "weight")?, bias: f32s(&fc, "bias")? });
            cur = next(&after)?;
        };
        let (current_decay, voltage_decay, vth) = decays.ok_or("the actor has no CubaLIF layer")?;
        let dec = f32s(&dec_name, "weight")?;
        let dec_b = f32s(&dec_name, "bias")?;
        let n_act = dec_b.len();
        let pops = layers.last().map_or(0, DenseLayer::n_out);
        if n_act == 0 || pops % n_act != 0 || dec.len() != n_act * pops {
            return Err(format!(
                "node `{dec_name}`: a grouped decoder of {n_act} outputs over {pops} neurons is expected"
            ));
        }
        let pd = pops / n_act;
        let mut dec_w = vec![0.0f32; n_act * pd];
        for a in 0..n_act {
            for j in 0..pops {
                let w = dec[a * pops + j];
                if j / pd == a {
                    dec_w[a * pd + j % pd] = w;
                } else if w != 0.0 {
                    return Err(format!(
                        "node `{dec_name}`: output {a} reads neuron {j} of another action's population"
                    ));
                }
            }
        }
        let cfg = PopSanConfig {
            encoder_pop: enc.pop,
            decoder_pop: pd,
            timesteps,
            encoder_vth: enc.vth,
            vth,
            current_decay,
            voltage_decay,
            ..PopSanConfig::default()
        };
        let clip = match (meta_floats(g, "s2act.obs_clip_low")?, meta_floats(g, "s2act.obs_clip_high")?) {
            (Some(lo), Some(hi)) => Some((lo, hi)),
            _ => None,
        };
        Ok(PopSanModel {
            net: PopSanNet { cfg, obs_dim: enc.obs_dim, mu: enc.mu, sigma: enc.sigma, layers, dec_w, dec_b },
            env: meta_text(g, "s2act.env").map(String::from),
            head: meta_text(g, "s2act.head").map(String::from),
            obs_clip: clip,
            log_std: meta_floats(g, "s2act.log_std")?,
        })
    }
}
