//! `place`: assigns every part to a core of the board.
//!
//! Parts are packed, in layer order, onto as few cores as the combined per-core limits allow
//! (compartments, input and output axons, synapse memory, at most 7 thresholds, 31
//! compartment profiles and 8 synapse formats, and one pair of voltage limits per core,
//! LOIHI.md §3), so small consecutive layers share a core. Cores are then numbered along the
//! board's tiles in layer order, which keeps connected layers on the same or neighboring
//! tiles and crosses chips only when one chip is full.

use std::collections::BTreeSet;

use s2act_ir::program::{Board, SynapseFormat, limits};
use s2act_ir::{Graph, LifLayer, Op, Phase};

use crate::partition::{PartCost, layer_nodes, part_cost, synapse_groups};
use crate::passes::{Changed, Pass, PassContext, PassError};

/// Why placement failed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PlaceError {
    /// Bad input: the network needs more cores than the board has.
    #[error("the network needs {needed} cores but the board `{board}` has {available}; {}", advice(*.suggestion))]
    OutOfCores {
        /// Cores needed.
        needed: u32,
        /// Cores available.
        available: u32,
        /// The board.
        board: String,
        /// The smallest preset board that would fit, if any does.
        suggestion: Option<&'static str>,
    },
}

/// What to try when the network does not fit: the smallest preset that would, or smaller
/// layers when none would.
fn advice(suggestion: Option<&str>) -> String {
    match suggestion {
        Some(board) => format!("try a larger board (--board {board}) or smaller layers"),
        None => {
            let largest = s2act_ir::program::BOARD_NAMES
                .iter()
                .filter_map(|b| Board::preset(b))
                .max_by_key(Board::n_cores)
                .map_or_else(String::new, |b| format!(" (the largest, {}, has {} cores)", b.name, b.n_cores()));
            format!("no preset board is large enough{largest}: use smaller or fewer layers")
        }
    }
}

/// Options of placement.
#[derive(Clone, Debug)]
pub struct PlaceOptions {
    /// The target board.
    pub board: Board,
    /// Share cores between small parts (on by default); off gives one part per core.
    pub packing: bool,
}

#[derive(Default)]
struct Bin {
    vm: Option<(u8, u8)>,
    cost: PartCost,
    vth: BTreeSet<u32>,
    cx: BTreeSet<(u16, u16, u8)>,
    formats: Vec<SynapseFormat>,
}

impl Bin {
    fn fits(&self, l: &LifLayer, c: &PartCost) -> bool {
        let vm = (l.neg_vm_limit, l.pos_vm_limit);
        let mut vth = self.vth.clone();
        vth.insert(l.vth_mant);
        let mut cx = self.cx.clone();
        cx.insert((l.decay_u, l.decay_v, l.refract_delay));
        let mut formats = self.formats.clone();
        add_formats(&mut formats, l);
        self.vm.is_none_or(|v| v == vm)
            && self.cost.compartments + c.compartments <= limits::COMPARTMENTS as u64
            && self.cost.input_axons + c.input_axons <= limits::INPUT_AXONS as u64
            && self.cost.output_axons + c.output_axons <= limits::OUTPUT_AXONS as u64
            && self.cost.synapse_bits + c.synapse_bits <= limits::SYNAPSE_BITS
            && vth.len() <= limits::VTH_PROFILES
            && cx.len() <= limits::CX_PROFILES
            && formats.len() <= limits::SYNAPSE_FORMATS
    }

    fn add(&mut self, l: &LifLayer, c: &PartCost) {
        self.vm = Some((l.neg_vm_limit, l.pos_vm_limit));
        self.cost.compartments += c.compartments;
        self.cost.input_axons += c.input_axons;
        self.cost.output_axons += c.output_axons;
        self.cost.synapse_bits += c.synapse_bits;
        self.vth.insert(l.vth_mant);
        self.cx.insert((l.decay_u, l.decay_v, l.refract_delay));
        add_formats(&mut self.formats, l);
    }
}

/// Adds the synapse formats of `l`'s groups (a sign-split layer has two, or three with fine bits) to `formats`.
fn add_formats(formats: &mut Vec<SynapseFormat>, l: &LifLayer) {
    if let s2act_ir::LifInput::Synapses(s) = &l.input {
        for (f, _) in synapse_groups(s) {
            if !formats.contains(&f) {
                formats.push(f);
            }
        }
    }
}

/// Assigns cores; returns the number of cores used.
pub fn place(graph: &mut Graph, o: &PlaceOptions) -> Result<u32, PlaceError> {
    let nodes = layer_nodes(graph);
    let parts_of = |g: &Graph, i: usize| match &g[nodes[i]].op {
        Op::Lif(l) => l.parts.len() as u64,
        _ => 0,
    };
    let mut bins: Vec<Bin> = Vec::new();
    let mut assignment: Vec<Vec<u32>> = Vec::with_capacity(nodes.len());
    for (i, &n) in nodes.iter().enumerate() {
        let next_parts = if i + 1 < nodes.len() { parts_of(graph, i + 1) } else { 0 };
        let Op::Lif(l) = &graph[n].op else { unreachable!("a lif node") };
        let mut cores = Vec::with_capacity(l.parts.len());
        for part in &l.parts {
            let c = part_cost(l, u64::from(part.len), next_parts);
            let reuse = o.packing && bins.last().is_some_and(|b| b.fits(l, &c));
            if !reuse {
                bins.push(Bin::default());
            }
            bins.last_mut().expect("just pushed").add(l, &c);
            cores.push(bins.len() as u32 - 1);
        }
        assignment.push(cores);
    }
    let needed = bins.len() as u32;
    if needed > o.board.n_cores() {
        // The smallest preset that fits.
        let suggestion = s2act_ir::program::BOARD_NAMES
            .iter()
            .copied()
            .filter_map(|b| Board::preset(b).map(|p| (p.n_cores(), b)))
            .filter(|(n, _)| *n >= needed)
            .min()
            .map(|(_, b)| b);
        return Err(PlaceError::OutOfCores {
            needed,
            available: o.board.n_cores(),
            board: o.board.name.clone(),
            suggestion,
        });
    }
    for (&n, cores) in nodes.iter().zip(&assignment) {
        let Op::Lif(l) = &mut graph[n].op else { unreachable!("a lif node") };
        for (part, &core) in l.parts.iter_mut().zip(cores) {
            part.core = Some(core);
        }
    }
    graph.metadata.insert("s2act.board".into(), o.board.name.clone());
    Ok(needed)
}

/// The `place` pass (`partitioned` → `placed`).
pub struct Place {
    options: PlaceOptions,
}

impl Place {
    /// A pass with `options`.
    pub fn new(options: PlaceOptions) -> Place {
        Place { options }
    }
}

impl Pass for Place {
    fn name(&self) -> &'static str {
        "place"
    }

    fn phases(&self) -> (Phase, Phase) {
        (Phase::Partitioned, Phase::Placed)
    }

    fn run(&mut self, graph: &mut Graph, cx: &mut PassContext) -> Result<Changed, PassError> {
        let n = place(graph, &self.options).map_err(PassError::Place)?;
        cx.notes.push(format!("{n} core(s) on board `{}`", self.options.board.name));
        Ok(true)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_cores_names_the_smallest_board_that_fits_or_says_none_does() {
        let e = |suggestion| PlaceError::OutOfCores {
            needed: 5084,
            available: 256,
            board: "kapoho-bay".into(),
            suggestion,
        };
        assert_eq!(
            e(Some("nahuku-32")).to_string(),
            "the network needs 5084 cores but the board `kapoho-bay` has 256; try a larger board (--board nahuku-32) or smaller layers"
        );
        assert_eq!(
            e(None).to_string(),
            "the network needs 5084 cores but the board `kapoho-bay` has 256; no preset board is large enough (the largest, nahuku-32, has 4096 cores): use smaller or fewer layers"
        );
    }
}
