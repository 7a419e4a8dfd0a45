//! lava-dl netx networks (`lava.lib.dl.netx.hdf5.Network`, lava-dl 0.6.0), written.
//!
//! ```text
//! /layer/0/{type = "input", shape = [n_in]}
//! /layer/k/{type = "dense", shape = [N], weight (N, n_prev) int, bias (N) int,
//!           neuron/{type = "CUBA", iDecay, vDecay, vThMant, refDelay}}   k = 1 ..
//! /simulation/{Ts, tSample}
//! ```
//!
//! netx reads datasets only (no attributes), connects layer `k` to `k + 1`, and takes the
//! neuron parameters as integer scalars or per-neuron vectors (`hdf5.py` of lava-dl 0.6.0;
//! the field mapping from Loihi 1 registers is the compiler's, `compiler/src/netx.rs`).

use hdf5_pure::FileBuilder;

use crate::Error;
use crate::h5::{self, Array};

/// A CUBA layer in netx units.
#[derive(Clone, Debug, PartialEq)]
pub struct DenseLayer {
    /// `[size, fan_in]` row-major integer weights (netx's `weight`).
    pub weight: Vec<i64>,
    /// Neurons.
    pub size: usize,
    /// Inputs.
    pub fan_in: usize,
    /// Per-neuron bias (`bias`, which Lava shifts left by 6).
    pub bias: Vec<i64>,
    /// `iDecay` per neuron (netx passes `du = iDecay − 1`, which Lava offsets by 1).
    pub i_decay: Vec<i64>,
    /// `vDecay` per neuron.
    pub v_decay: Vec<i64>,
    /// `vThMant` per neuron (`vth = vThMant << 6`).
    pub vth_mant: Vec<i64>,
}

/// A netx network: the input width and the dense layers in order.
#[derive(Clone, Debug, PartialEq)]
pub struct Network {
    /// Input channels.
    pub inputs: usize,
    /// Layers, first to last.
    pub layers: Vec<DenseLayer>,
    /// Steps per sample (`/simulation/tSample`).
    pub steps: u32,
}

/// A per-neuron parameter: a scalar when every neuron has the same value (as lava-dl writes
/// it), else a vector.
fn per_neuron(values: &[i64]) -> Array {
    match values {
        [first, rest @ ..] if rest.iter().all(|v| v == first) => {
            Array { shape: vec![], data: h5::Data::I64(vec![*first]) }
        }
        _ => Array::i64(values.to_vec()),
    }
}

/// Writes the network and returns the file's bytes.
pub fn write(net: &Network) -> Result<Vec<u8>, Error> {
    let mut b = FileBuilder::new();
    let mut top = b.create_group("layer");
    let mut input = top.create_group("0");
    h5::write_text(&mut input, "type", "input");
    h5::write_array(&mut input, "shape", &Array::i64(vec![net.inputs as i64]));
    top.add_group(input.finish());
    for (k, l) in net.layers.iter().enumerate() {
        if l.weight.len() != l.size * l.fan_in {
            return Err(Error::Write(format!(
                "layer {}: {} weights for a {} x {} matrix",
                k + 1,
                l.weight.len(),
                l.size,
                l.fan_in
            )));
        }
        let mut g = top.create_group(&(k + 1).to_string());
        h5::write_text(&mut g, "type", "dense");
        h5::write_array(&mut g, "shape", &Array::i64(vec![l.size as i64]));
        h5::write_array(
            &mut g,
            "weight",
            &Array { shape: vec![l.size, l.fan_in], data: h5::Data::I64(l.weight.clone()) },
        );
        h5::write_array(&mut g, "bias", &Array::i64(l.bias.clone()));
        let mut n = g.create_group("neuron");
        h5::write_text(&mut n, "type", "CUBA");
        h5::write_array(&mut n, "iDecay", &per_neuron(&l.i_decay));
        h5::write_array(&mut n, "vDecay", &per_neuron(&l.v_decay));
        h5::write_array(&mut n, "vThMant", &per_neuron(&l.vth_mant));
        // netx does not read it (Lava's bit-accurate LIF has no refractory period); written
        // as 1, the only value an exported program has.
        h5::write_array(&mut n, "refDelay", &per_neuron(&[1]));
        g.add_group(n.finish());
        top.add_group(g.finish());
    }
    b.add_group(top.finish());
    let mut sim = b.create_group("simulation");
    h5::write_array(&mut sim, "Ts", &Array { shape: vec![], data: h5::Data::I64(vec![1]) });
    h5::write_array(&mut sim, "tSample", &Array { shape: vec![], data: h5::Data::I64(vec![i64::from(net.steps)]) });
    b.add_group(sim.finish());
    b.finish().map_err(|e| Error::Write(e.to_string()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_network_reads_back_with_netx_names_and_scalars_for_uniform_values() {
        let net = Network {
            inputs: 2,
            layers: vec![DenseLayer {
                weight: vec![1, -2, 3, 4, 5, 6],
                size: 3,
                fan_in: 2,
                bias: vec![0, 1, 0],
                i_decay: vec![4096; 3],
                v_decay: vec![0, 10, 20],
                vth_mant: vec![100; 3],
            }],
            steps: 8,
        };
        let f = hdf5_pure::File::from_bytes(write(&net).expect("writes")).expect("reads");
        let w = f.dataset("layer/1/weight").expect("weight");
        assert_eq!(w.shape().expect("shape"), [3, 2]);
        assert_eq!(w.read_i64().expect("ints"), net.layers[0].weight);
        assert_eq!(f.dataset("layer/1/neuron/iDecay").expect("iDecay").shape().expect("shape"), Vec::<u64>::new());
        assert_eq!(f.dataset("layer/1/neuron/vDecay").expect("vDecay").read_i64().expect("ints"), [0, 10, 20]);
        assert_eq!(f.dataset("layer/0/type").expect("type").read_string().expect("text"), ["input"]);
        let bad = Network { layers: vec![DenseLayer { size: 4, ..net.layers[0].clone() }], ..net };
        assert!(write(&bad).is_err());
    }
}
