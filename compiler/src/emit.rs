//! Emitting the placement program from a placed graph.
//!
//! Every core gets its parts' compartments in layer order, deduplicated profile tables, one
//! dense synapse list per (presynaptic neuron, destination part), and one output axon per
//! (neuron, destination part) — the discrete axons of LOIHI.md §3.4. The input port and the
//! output probes say how the host writes observations and reads outputs.

use std::collections::BTreeMap;

use s2act_ir::program::{
    AxonRef, Board, Compartment, CompartmentRef, Core, CxProfile, Decode, Head, InputAxon, InputEncoding, InputPort,
    Layer, LayerPart, ObsClip, OutputAxon, OutputProbe, Program, Provenance, RateTarget, SpikeChannel, SynapseFormat,
    SynapseList,
};
use s2act_ir::{Graph, LifInput, LifLayer, LifRole, NodeId, Op};

use crate::partition::{is_on_host, is_sign_split, layer_nodes, synapse_groups};

/// Why a program could not be emitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EmitError {
    /// Internal bug: the graph is not placed or lacks what emission needs.
    #[error("internal error: cannot emit a program: {0}")]
    NotPlaced(String),
    /// Bad input: the head or another s2act entry of the model's metadata is malformed.
    #[error("{0}")]
    Head(String),
}

/// Where each neuron of a layer lives.
struct Placed {
    node: NodeId,
    /// Per neuron: core and compartment.
    at: Vec<CompartmentRef>,
    /// Per part: core, first compartment, start and length in the layer.
    parts: Vec<(u32, u16, u32, u32)>,
}

/// Parses a head description (`s2act_ir::program::Head`'s `FromStr`: the command line's
/// `categorical:5` or the trainer's metadata form `categorical[5]`).
pub fn parse_head(s: &str) -> Result<Head, EmitError> {
    s.parse().map_err(EmitError::Head)
}

/// The head: from `override_head`, else the model's `s2act.head` metadata, else the output's
/// name (`action_mean` is continuous, anything else one categorical).
fn head(graph: &Graph, n_out: u32, output_name: &str, override_head: Option<&str>) -> Result<Head, EmitError> {
    if let Some(h) = override_head.or(graph.metadata.get("s2act.head").map(String::as_str)) {
        return parse_head(h);
    }
    Ok(if output_name == "action_mean" { Head::Continuous { dim: n_out } } else { Head::Categorical { n: n_out } })
}

/// Emits the program for a placed graph.
pub fn emit_program(
    graph: &Graph,
    board: &Board,
    provenance: Provenance,
    override_head: Option<&str>,
) -> Result<Program, EmitError> {
    let nodes = layer_nodes(graph);
    let lifs: Vec<&LifLayer> = nodes
        .iter()
        .map(|&n| match &graph[n].op {
            Op::Lif(l) => Ok(&**l),
            _ => Err(EmitError::NotPlaced("a population is missing".into())),
        })
        .collect::<Result<_, _>>()?;
    let meta = |k: &str| graph.metadata.get(k).and_then(|v| v.parse::<u32>().ok());
    let timesteps =
        meta("s2act.timesteps").ok_or_else(|| EmitError::NotPlaced("the graph has no s2act.timesteps".into()))?;
    let warmup = meta("s2act.warmup").unwrap_or(0);
    // Compartment offsets per core, in layer order.
    let mut next_cx: BTreeMap<u32, u16> = BTreeMap::new();
    let mut placed = Vec::with_capacity(lifs.len());
    for (&n, l) in nodes.iter().zip(&lifs) {
        let mut at = vec![CompartmentRef { core: 0, compartment: 0 }; l.size];
        let mut parts = Vec::new();
        for p in &l.parts {
            let core =
                p.core.ok_or_else(|| EmitError::NotPlaced(format!("a part of {} has no core", graph.describe(n))))?;
            let first = *next_cx.entry(core).or_insert(0);
            next_cx.insert(core, first + p.len as u16);
            for k in 0..p.len {
                at[(p.start + k) as usize] = CompartmentRef { core, compartment: first + k as u16 };
            }
            parts.push((core, first, p.start, p.len));
        }
        placed.push(Placed { node: n, at, parts });
    }
    let mut cores: BTreeMap<u32, Core> = next_cx
        .keys()
        .map(|&id| {
            let core = Core {
                id,
                location: board.locate(id),
                neg_vm_limit: 0,
                pos_vm_limit: 7,
                vth_profiles: vec![],
                cx_profiles: vec![],
                synapse_formats: vec![],
                compartments: vec![],
                input_axons: vec![],
                output_axons: vec![],
            };
            (id, core)
        })
        .collect();
    for (l, p) in lifs.iter().zip(&placed) {
        add_compartments(&mut cores, l, p);
    }
    // Synapses: the axons into layer i + 1 from every neuron of layer i. Host spike channels
    // have no compartment and so no output axon: the host sends to the axons directly.
    let mut outgoing: Vec<(u32, OutputAxon)> = Vec::new();
    let mut channels: Vec<Vec<AxonRef>> = vec![Vec::new(); lifs.first().map_or(0, |l| l.size)];
    for i in 1..lifs.len() {
        let LifInput::Synapses(syn) = &lifs[i].input else { continue };
        let mant = syn.weight_mant.as_i32().ok_or_else(|| EmitError::NotPlaced("weights are not i32".into()))?;
        let fan_in = lifs[i].fan_in();
        // One mixed-sign axon per source, or for a sign-split layer an excitatory one and (when
        // the source has such weights) an inhibitory one and the fine bits' format.
        let formats = synapse_groups(syn);
        for &(core, first, start, len) in &placed[i].parts {
            let c = cores.get_mut(&core).expect("core exists");
            let f: Vec<u8> = formats.iter().map(|(fmt, _)| format_index(c, *fmt)).collect();
            for src in 0..fan_in {
                for (k, (_, share)) in formats.iter().enumerate() {
                    let wgt_mant: Vec<i16> = (start..start + len)
                        .map(|j| share.of(mant[j as usize * fan_in + src], syn.fine_bits) as i16)
                        .collect();
                    if k > 0 && wgt_mant.iter().all(|&m| m == 0) {
                        continue;
                    }
                    let axon = c.input_axons.len() as u32;
                    c.input_axons
                        .push(InputAxon { format: f[k], synapses: SynapseList::Dense { base: first, wgt_mant } });
                    if i == 1 && is_on_host(lifs[0]) {
                        channels[src].push(AxonRef { core, axon });
                        continue;
                    }
                    let from = placed[i - 1].at[src];
                    outgoing
                        .push((from.core, OutputAxon { source: from.compartment, dest_core: core, dest_axon: axon }));
                }
            }
        }
    }
    for (core, axon) in outgoing {
        cores.get_mut(&core).expect("core exists").output_axons.push(axon);
    }
    // Host spike channels are not a layer of the chip: the port describes them.
    let layers =
        lifs.iter().zip(&placed).filter(|(l, _)| !is_on_host(l)).map(|(l, p)| layer_entry(graph, l, p)).collect();
    let inputs = vec![input_port(graph, &lifs, &placed, channels)?];
    // The oldest format that holds the program (version 2: host spikes, per-value input
    // scales; version 3: spike-count outputs), so older readers keep running what they can.
    let needs_version_2 =
        inputs.iter().any(|p| matches!(p.encoding, InputEncoding::HostSpikes { .. }) || p.scale.is_some());
    let last = lifs.last().ok_or_else(|| EmitError::NotPlaced("no populations".into()))?;
    // A readout accumulates and is read by voltage; a spiking last layer (a network imported
    // from NIR) is read by its spike counts.
    let decode = match last.role {
        LifRole::Readout => Decode::Voltage { scale: last.gain },
        LifRole::Hidden if last.rate == s2act_ir::RateModel::Spiking => Decode::Spikes { scale: last.gain },
        _ => return Err(EmitError::NotPlaced("the last population is neither a readout nor spiking".into())),
    };
    let needs_version_3 = matches!(decode, Decode::Spikes { .. });
    let out_node = graph.outputs.first().ok_or_else(|| EmitError::NotPlaced("no output".into()))?;
    let Op::Output { name: out_name } = &graph[*out_node].op else { unreachable!("an output node") };
    let outputs = vec![OutputProbe {
        name: out_name.clone(),
        targets: placed.last().expect("non-empty").at.clone(),
        decode,
        host_affine: None,
    }];
    let head = head(graph, last.size as u32, out_name, override_head)?;
    Ok(Program {
        format_version: if lifs.iter().any(|l| is_sign_split(l)) {
            4
        } else if needs_version_3 {
            3
        } else if needs_version_2 {
            2
        } else {
            1
        },
        provenance,
        board: board.clone(),
        timesteps,
        warmup,
        cores: cores.into_values().collect(),
        layers,
        inputs,
        outputs,
        head,
    })
}

fn add_compartments(cores: &mut BTreeMap<u32, Core>, l: &LifLayer, p: &Placed) {
    let bias_mant = l.bias_mant.as_i32().unwrap_or(&[]);
    let bias_exp = l.bias_exp.as_i32().unwrap_or(&[]);
    // Encoders and host-written layers get their bias per inference from the input port.
    let static_bias = matches!(l.input, LifInput::Synapses(_));
    for &(core, _, start, len) in &p.parts {
        let c = cores.get_mut(&core).expect("core exists");
        c.neg_vm_limit = l.neg_vm_limit;
        c.pos_vm_limit = l.pos_vm_limit;
        let vth = index_of(&mut c.vth_profiles, l.vth_mant);
        let cx = index_of(
            &mut c.cx_profiles,
            CxProfile { decay_u: l.decay_u, decay_v: l.decay_v, refract_delay: l.refract_delay },
        );
        for j in start..start + len {
            let (m, e) = if static_bias { (bias_mant[j as usize], bias_exp[j as usize] as u8) } else { (0, 0) };
            c.compartments.push(Compartment { bias_mant: m, bias_exp: e, vth_profile: vth, cx_profile: cx });
        }
    }
}

fn index_of<T: PartialEq>(table: &mut Vec<T>, v: T) -> u8 {
    match table.iter().position(|x| *x == v) {
        Some(i) => i as u8,
        None => {
            table.push(v);
            (table.len() - 1) as u8
        }
    }
}

fn format_index(c: &mut Core, f: SynapseFormat) -> u8 {
    index_of(&mut c.synapse_formats, f)
}

fn layer_entry(graph: &Graph, l: &LifLayer, p: &Placed) -> Layer {
    let name = match l.role {
        LifRole::Encoder => "encoder".to_string(),
        _ => graph[p.node].name.clone().unwrap_or_else(|| p.node.to_string()),
    };
    Layer {
        onnx_name: (l.role != LifRole::Encoder).then(|| graph[p.node].name.clone()).flatten(),
        name,
        role: l.role.name().to_string(),
        size: l.size as u32,
        parts: p
            .parts
            .iter()
            .map(|&(core, first, start, len)| LayerPart {
                core,
                first_compartment: first,
                len: len as u16,
                offset: start,
            })
            .collect(),
    }
}

fn input_port(
    graph: &Graph,
    lifs: &[&LifLayer],
    placed: &[Placed],
    channels: Vec<Vec<AxonRef>>,
) -> Result<InputPort, EmitError> {
    let input = graph.inputs.first().ok_or_else(|| EmitError::NotPlaced("no input".into()))?;
    let Op::Input { name } = &graph[*input].op else { unreachable!("an input node") };
    let first = lifs.first().ok_or_else(|| EmitError::NotPlaced("no populations".into()))?;
    let encoding = match &first.input {
        LifInput::Observation { on_off } => {
            let per = if *on_off { 2 } else { 1 };
            let targets = (0..first.size)
                .map(|j| RateTarget {
                    index: (j / per) as u32,
                    sign: if j % per == 0 { 1 } else { -1 },
                    target: placed[0].at[j],
                })
                .collect();
            InputEncoding::Rate { scale: first.b_scale, targets }
        }
        LifInput::HostSpikes { on_off } => {
            let per = if *on_off { 2 } else { 1 };
            let targets = channels
                .into_iter()
                .enumerate()
                .map(|(j, axons)| SpikeChannel {
                    index: (j / per) as u32,
                    sign: if j % per == 0 { 1 } else { -1 },
                    axons,
                })
                .collect();
            InputEncoding::HostSpikes { gain: first.gain, targets }
        }
        LifInput::HostAffine(h) => InputEncoding::HostAffine {
            scale: first.b_scale,
            weight: h.weight.as_f32().ok_or_else(|| EmitError::NotPlaced("host weights are not f32".into()))?.to_vec(),
            bias: h.bias.as_f32().ok_or_else(|| EmitError::NotPlaced("host bias is not f32".into()))?.to_vec(),
            targets: placed[0].at.clone(),
        },
        LifInput::Synapses(_) => return Err(EmitError::NotPlaced("the first population reads synapses".into())),
    };
    let size = match &first.input {
        LifInput::HostAffine(h) => h.weight.shape()[1] as u32,
        _ => first.fan_in() as u32,
    };
    let scale = crate::quantize::obs_scale(graph).map_err(EmitError::NotPlaced)?;
    Ok(InputPort { name: name.clone(), size, encoding, clip: observation_clip(graph, size)?, scale })
}

/// The observation clip the trainer recorded (`s2act.obs_clip_low`/`_high`, JSON arrays).
fn observation_clip(graph: &Graph, size: u32) -> Result<Option<ObsClip>, EmitError> {
    let read = |key: &str| -> Result<Option<Vec<f32>>, EmitError> {
        graph
            .metadata
            .get(key)
            .map(|v| {
                serde_json::from_str::<Vec<f32>>(v).map_err(|e| EmitError::Head(format!("model metadata {key}: {e}")))
            })
            .transpose()
    };
    match (read("s2act.obs_clip_low")?, read("s2act.obs_clip_high")?) {
        (Some(low), Some(high)) if low.len() == size as usize && high.len() == size as usize => {
            Ok(Some(ObsClip { low, high }))
        }
        (Some(_), Some(_)) => {
            Err(EmitError::Head(format!("model metadata: the observation clip does not have {size} values")))
        }
        _ => Ok(None),
    }
}
