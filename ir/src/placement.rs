//! The placement table of a program: per layer and core, what it uses of the core's budget
//! (compartments, synapse memory, input and output axons), with utilization and totals.

use std::fmt::{self, Write};

use serde::Serialize;

use crate::program::{Program, SynapseList, limits};

/// One layer's share of one core.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlacementRow {
    /// Layer name.
    pub layer: String,
    /// Layer role.
    pub role: String,
    /// Core id.
    pub core: u32,
    /// Chip of the core.
    pub chip: u32,
    /// Tile `(x, y)` of the core on the board's mesh.
    pub tile: (u32, u32),
    /// Compartments.
    pub compartments: u32,
    /// Synapse memory bits of the axons that feed these compartments.
    pub synapse_bits: u64,
    /// Input axons that feed these compartments.
    pub input_axons: u32,
    /// Output axons leaving these compartments.
    pub output_axons: u32,
}

/// Per-core totals.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct CoreUse {
    /// Core id.
    pub core: u32,
    /// Compartments.
    pub compartments: u32,
    /// Synapse memory bits.
    pub synapse_bits: u64,
    /// Input axons.
    pub input_axons: u32,
    /// Output axons.
    pub output_axons: u32,
    /// Largest utilization among the four limits, in percent.
    pub max_utilization: f64,
}

/// The placement table.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct PlacementTable {
    /// Board name.
    pub board: String,
    /// Time steps per inference.
    pub timesteps: u32,
    /// One row per (layer, core).
    pub rows: Vec<PlacementRow>,
    /// One entry per core.
    pub cores: Vec<CoreUse>,
    /// Cores used.
    pub n_cores: u32,
    /// Chips used.
    pub n_chips: u32,
    /// Total synapses.
    pub synapses: u64,
    /// Output axons that cross a tile, and a chip.
    pub links_between_tiles: u32,
    /// Output axons that cross a chip boundary.
    pub links_between_chips: u32,
}

fn pct(used: f64, limit: f64) -> f64 {
    100.0 * used / limit
}

impl PlacementTable {
    /// The table of `p`.
    pub fn of(p: &Program) -> PlacementTable {
        let mut rows = Vec::new();
        for layer in &p.layers {
            for part in &layer.parts {
                let Some(core) = p.core(part.core) else { continue };
                let range = u32::from(part.first_compartment)..u32::from(part.first_compartment) + u32::from(part.len);
                let feeds = |a: &crate::program::InputAxon| match &a.synapses {
                    SynapseList::Dense { base, .. } => range.contains(&u32::from(*base)),
                    SynapseList::Sparse { targets, .. } => {
                        targets.first().is_some_and(|t| range.contains(&u32::from(*t)))
                    }
                };
                let mut bits = 0;
                let mut inputs = 0;
                for a in core.input_axons.iter().filter(|a| feeds(a)) {
                    inputs += 1;
                    bits += core
                        .synapse_formats
                        .get(usize::from(a.format))
                        .map_or(0, |f| f.bits_per_axon(a.synapses.len()));
                }
                let outputs = core.output_axons.iter().filter(|o| range.contains(&u32::from(o.source))).count() as u32;
                let loc = p.board.locate(part.core);
                rows.push(PlacementRow {
                    layer: layer.name.clone(),
                    role: layer.role.clone(),
                    core: part.core,
                    chip: loc.chip,
                    tile: (loc.tile_x, loc.tile_y),
                    compartments: u32::from(part.len),
                    synapse_bits: bits,
                    input_axons: inputs,
                    output_axons: outputs,
                });
            }
        }
        let cores: Vec<CoreUse> = p
            .cores
            .iter()
            .map(|c| {
                let (cx, bits, i, o) = (
                    c.compartments.len() as u32,
                    Program::synapse_bits(c),
                    c.input_axons.len() as u32,
                    c.output_axons.len() as u32,
                );
                let max_utilization = [
                    pct(f64::from(cx), limits::COMPARTMENTS as f64),
                    pct(bits as f64, limits::SYNAPSE_BITS as f64),
                    pct(f64::from(i), limits::INPUT_AXONS as f64),
                    pct(f64::from(o), limits::OUTPUT_AXONS as f64),
                ]
                .into_iter()
                .fold(0.0, f64::max);
                CoreUse {
                    core: c.id,
                    compartments: cx,
                    synapse_bits: bits,
                    input_axons: i,
                    output_axons: o,
                    max_utilization,
                }
            })
            .collect();
        let mut chips: Vec<u32> = p.cores.iter().map(|c| c.location.chip).collect();
        chips.dedup();
        let (mut tiles, mut chip_links) = (0, 0);
        for c in &p.cores {
            for o in &c.output_axons {
                let r = p.board.route(c.id, o.dest_core);
                tiles += u32::from(!r.same_tile);
                chip_links += u32::from(r.chip_crossings > 0);
            }
        }
        PlacementTable {
            board: p.board.name.clone(),
            timesteps: p.timesteps,
            rows,
            n_cores: cores.len() as u32,
            cores,
            n_chips: chips.len() as u32,
            synapses: p.cores.iter().flat_map(|c| &c.input_axons).map(|a| a.synapses.len() as u64).sum(),
            links_between_tiles: tiles,
            links_between_chips: chip_links,
        }
    }
}

impl fmt::Display for PlacementTable {
    /// The table as aligned text, one row per (layer, core), then per-core totals.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut out = String::new();
        writeln!(
            out,
            "board {}, {} core(s) on {} chip(s), {} time steps per inference",
            self.board, self.n_cores, self.n_chips, self.timesteps
        )?;
        writeln!(
            out,
            "{:<24} {:<8} {:>5} {:>4} {:>7} {:>6} {:>6} {:>11} {:>6} {:>8} {:>6} {:>8} {:>6}",
            "layer",
            "role",
            "core",
            "chip",
            "tile",
            "cx",
            "cx%",
            "syn bits",
            "syn%",
            "in axons",
            "in%",
            "out axons",
            "out%"
        )?;
        for r in &self.rows {
            writeln!(
                out,
                "{:<24} {:<8} {:>5} {:>4} {:>7} {:>6} {:>5.1}% {:>11} {:>5.1}% {:>8} {:>5.1}% {:>8} {:>5.1}%",
                truncate(&r.layer, 24),
                r.role,
                r.core,
                r.chip,
                format!("({},{})", r.tile.0, r.tile.1),
                r.compartments,
                pct(f64::from(r.compartments), limits::COMPARTMENTS as f64),
                r.synapse_bits,
                pct(r.synapse_bits as f64, limits::SYNAPSE_BITS as f64),
                r.input_axons,
                pct(f64::from(r.input_axons), limits::INPUT_AXONS as f64),
                r.output_axons,
                pct(f64::from(r.output_axons), limits::OUTPUT_AXONS as f64),
            )?;
        }
        let (cx, bits, i, o) = self.cores.iter().fold((0u64, 0u64, 0u64, 0u64), |a, c| {
            (
                a.0 + u64::from(c.compartments),
                a.1 + c.synapse_bits,
                a.2 + u64::from(c.input_axons),
                a.3 + u64::from(c.output_axons),
            )
        });
        writeln!(
            out,
            "total: {cx} compartments, {} synapses ({bits} bits), {i} input axons, {o} output axons",
            self.synapses
        )?;
        writeln!(
            out,
            "links: {} output axons cross tiles, {} cross chips",
            self.links_between_tiles, self.links_between_chips
        )?;
        for c in &self.cores {
            writeln!(
                out,
                "core {:>4}: {:>4} cx, {:>8} bits, {:>4} in, {:>4} out, busiest limit {:.1}%",
                c.core, c.compartments, c.synapse_bits, c.input_axons, c.output_axons, c.max_utilization
            )?;
        }
        f.write_str(&out)
    }
}

fn truncate(s: &str, n: usize) -> String {
    if s.chars().count() <= n { s.to_string() } else { format!("{}…", s.chars().take(n - 1).collect::<String>()) }
}
