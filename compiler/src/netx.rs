//! A placement program as a lava-dl netx network, for Lava's CPU fixed-point models and
//! Loihi 2 (`s2act-compile --emit lava-netx`).
//!
//! The registers map one to one (checked against lava-nc 0.10.0 and lava-dl 0.6.0 by
//! `tests/interop/lava/selfcheck.py` and `tests/tests/netx.rs`): `iDecay = decayU + 1` (netx
//! passes `du = iDecay − 1` and Lava adds its `ds_offset` of 1), `vDecay = decayV`,
//! `vThMant = vthMant`, `bias = (biasMant << biasExp) / 64` (netx fixes the bias exponent at
//! 6), and `weight[n][c] = W_eff / 64`, summed over the synapses from input `c` to neuron
//! `n`. Host spike channels are netx's input layer; every hop, the input's included, takes
//! one step in both, so spikes line up step for step.
//!
//! What netx or Lava's bit-accurate LIF cannot carry is refused, every reason at once, rather
//! than exported into something that computes differently: input written as biases (rate
//! and host-affine encodings), refractory delays (Lava has none), voltage limits other than
//! ±(2^23 − 1) that a negative input can reach (Lava always clips there; the ONNX path's
//! spiking layers clip at 0 unless quantized with `QuantOptions::lava_compatible`), weights or biases that are not multiples of 64 or outside
//! netx's 8-bit range, all-zero or all-negative weight matrices (netx divides by zero, or
//! loses bits), and layers whose synaptic input or current could reach the registers' edges,
//! where Loihi 1 wraps and Lava does not.

use std::collections::HashMap;

use s2act_hdf5::netx::{DenseLayer, Network};
use s2act_ir::program::{InputEncoding, Program, SynapseList};

/// Why a program cannot be exported to netx: every reason, each naming its layer.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the program cannot be exported to lava-dl netx without computing something else:\n{}", .0.iter().map(|p| format!("  - {p}")).collect::<Vec<_>>().join("\n"))]
pub struct NetxError(pub Vec<String>);

const V_LIMIT: i64 = (1 << 23) - 1;

/// The netx network of `program`, which must be valid (`Program::validate`, as every loaded
/// or emitted program is).
pub fn export_netx(program: &Program) -> Result<Network, NetxError> {
    let mut problems = Vec::new();
    let port = match program.inputs.as_slice() {
        [p] => p,
        ps => {
            return Err(NetxError(vec![format!("the program has {} input ports; netx has one input layer", ps.len())]));
        }
    };
    let InputEncoding::HostSpikes { targets: channels, .. } = &port.encoding else {
        return Err(NetxError(vec![format!(
            "input `{}` is written as biases ({}); netx networks take input spikes (compile with --input-encoding spike, or from NIR)",
            port.name,
            match port.encoding {
                InputEncoding::Rate { .. } => "rate encoding",
                _ => "host-affine encoding",
            }
        )]));
    };
    // (core, compartment) -> (layer, neuron)
    let mut at: HashMap<(u32, u16), (usize, usize)> = HashMap::new();
    for (li, layer) in program.layers.iter().enumerate() {
        for p in &layer.parts {
            for i in 0..p.len {
                at.insert((p.core, p.first_compartment + i), (li, p.offset as usize + usize::from(i)));
            }
        }
    }
    let n_layers = program.layers.len();
    let sizes: Vec<usize> = program.layers.iter().map(|l| l.size as usize).collect();
    let fan_in: Vec<usize> = (0..n_layers).map(|k| if k == 0 { channels.len() } else { sizes[k - 1] }).collect();
    let mut w_eff: Vec<Vec<i64>> = (0..n_layers).map(|k| vec![0; sizes[k] * fan_in[k]]).collect();
    // Adds the synapses of input axon `axon` of `core`, reached from input `src` of layer `k`.
    let mut add = |problems: &mut Vec<String>, core: u32, axon: u32, src: usize, from_layer: Option<usize>| {
        let Some(c) = program.core(core) else { return };
        let Some(a) = c.input_axons.get(axon as usize) else { return };
        let exp = c.synapse_formats[usize::from(a.format)].wgt_exp;
        let targets: Vec<(u16, i16)> = match &a.synapses {
            SynapseList::Dense { base, wgt_mant } => {
                wgt_mant.iter().enumerate().map(|(i, &m)| (base + i as u16, m)).collect()
            }
            SynapseList::Sparse { targets, wgt_mant } => {
                targets.iter().copied().zip(wgt_mant.iter().copied()).collect()
            }
        };
        for (cx, m) in targets {
            let Some(&(k, j)) = at.get(&(core, cx)) else { continue };
            if from_layer.map_or(k != 0, |f| k != f + 1) {
                problems.push(format!(
                    "layer `{}` receives from a layer other than the one before it; netx connects each layer to the next only",
                    program.layers[k].name
                ));
                continue;
            }
            let shift = 6 + i32::from(exp);
            let w = if shift >= 0 { i64::from(m) << shift } else { i64::from(m) / (1 << -shift) };
            w_eff[k][j * fan_in[k] + src] += w;
        }
    };
    for (ch, channel) in channels.iter().enumerate() {
        for a in &channel.axons {
            add(&mut problems, a.core, a.axon, ch, None);
        }
    }
    for c in &program.cores {
        for out in &c.output_axons {
            let Some(&(k, j)) = at.get(&(c.id, out.source)) else { continue };
            add(&mut problems, out.dest_core, out.dest_axon, j, Some(k));
        }
    }
    let mut layers = Vec::with_capacity(n_layers);
    for (k, layer) in program.layers.iter().enumerate() {
        let name = &layer.name;
        let n = sizes[k];
        let mut regs = vec![(0i64, 0i64, 0i64, 0i64, 1u8); n];
        let mut all_limits = std::collections::BTreeSet::new();
        for p in &layer.parts {
            let c = program.core(p.core).expect("a validated program");
            all_limits.insert((c.neg_vm_limit, c.pos_vm_limit));
            for i in 0..p.len {
                let cx = &c.compartments[usize::from(p.first_compartment + i)];
                let prof = &c.cx_profiles[usize::from(cx.cx_profile)];
                let bias = i64::from(cx.bias_mant) << cx.bias_exp;
                regs[p.offset as usize + usize::from(i)] = (
                    i64::from(prof.decay_u) + 1,
                    i64::from(prof.decay_v),
                    i64::from(c.vth_profiles[usize::from(cx.vth_profile)]),
                    bias,
                    prof.refract_delay,
                );
            }
        }
        let w = &w_eff[k];
        let fan = fan_in[k];
        if regs.iter().any(|r| r.4 > 1) {
            problems.push(format!("layer `{name}` has a refractory delay; Lava's bit-accurate LIF has none"));
        }
        if w.iter().any(|x| x % 64 != 0) {
            problems.push(format!(
                "layer `{name}`: a weight is not a multiple of 64 (netx stores W_eff / 64 as an integer)"
            ));
        }
        let w64: Vec<i64> = w.iter().map(|x| x / 64).collect();
        let (lo, hi) = (w64.iter().copied().min().unwrap_or(0), w64.iter().copied().max().unwrap_or(0));
        if lo == 0 && hi == 0 {
            problems.push(format!("layer `{name}` has no non-zero weight (netx cannot scale an all-zero matrix)"));
        } else if hi < 0 {
            problems
                .push(format!("layer `{name}`: every weight is negative (netx's inhibitory-only weights lose a bit)"));
        } else if lo < 0 && (hi > 254 || lo < -256) {
            problems.push(format!(
                "layer `{name}`: weights / 64 span {lo}..{hi}, outside netx's mixed-sign range -256..254"
            ));
        } else if lo >= 0 && hi > 255 {
            problems.push(format!("layer `{name}`: weights / 64 reach {hi}, above netx's excitatory range 0..255"));
        }
        if regs.iter().any(|r| r.3 % 64 != 0) {
            problems
                .push(format!("layer `{name}`: a bias is not a multiple of 64 (netx fixes the bias exponent at 6)"));
        }
        let negative = w.iter().any(|&x| x < 0) || regs.iter().any(|r| r.3 < 0);
        // Every core the layer has parts on.
        for &(neg, pos) in &all_limits {
            let vmin = if neg == 0 { 0 } else { -(((1i64 << neg.min(23)) - 1).min(V_LIMIT)) };
            let vmax = ((1i64 << (9 + 2 * u32::from(pos))) - 1).min(V_LIMIT);
            if vmax != V_LIMIT || (negative && vmin != -V_LIMIT) {
                problems.push(format!(
                    "layer `{name}` clips its voltage at [{vmin}, {vmax}] and its inputs can reach the limit; Lava clips at ±{V_LIMIT} only"
                ));
            }
        }
        for j in 0..n {
            let row = &w[j * fan..(j + 1) * fan];
            let (pos, neg): (i64, i64) = (row.iter().filter(|&&x| x > 0).sum(), row.iter().filter(|&&x| x < 0).sum());
            let q = pos.max(-neg);
            let u_max = q * 4096 / regs[j].0.max(1);
            if pos >= 1 << 21 || neg < -(1 << 21) || u_max + regs[j].3.abs() >= 1 << 23 {
                problems.push(format!(
                    "layer `{name}` neuron {j}: its synaptic input or current can reach the registers' edge, where Loihi 1 wraps and Lava does not"
                ));
                break;
            }
        }
        layers.push(DenseLayer {
            weight: w64,
            size: n,
            fan_in: fan,
            bias: regs.iter().map(|r| r.3 / 64).collect(),
            i_decay: regs.iter().map(|r| r.0).collect(),
            v_decay: regs.iter().map(|r| r.1).collect(),
            vth_mant: regs.iter().map(|r| r.2).collect(),
        });
    }
    let mut seen = std::collections::HashSet::new();
    problems.retain(|p| seen.insert(p.clone()));
    if problems.is_empty() {
        Ok(Network { inputs: channels.len(), layers, steps: program.timesteps })
    } else {
        Err(NetxError(problems))
    }
}
