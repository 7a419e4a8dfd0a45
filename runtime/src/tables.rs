//! The immutable per-core tables the step loop reads, resolved once from a validated
//! [`Program`]: per-compartment parameters as flat arrays, synapse rows with their weights in
//! one contiguous array, output routes per compartment with their mesh costs precomputed, and
//! the compartment ranges that belong to each layer.

use s2act_ir::program::{Core, Program, SynapseList};

use crate::lif;

/// One input axon's synapse list: a row of the core's weight array.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Row {
    /// First entry in [`CoreTables::weights`] (and, for sparse rows, [`CoreTables::targets`]).
    pub start: u32,
    /// Number of synapses.
    pub len: u32,
    /// First target compartment of a dense row; `u32::MAX` marks a sparse row.
    pub base: u32,
    /// Left shift that turns a stored mantissa into the delivered weight.
    pub shift: u32,
}

impl Row {
    pub const SPARSE: u32 = u32::MAX;
}

/// Where one output axon delivers: a core (by index into the program's core list) and one of
/// its input axons.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct Dest {
    pub core: u32,
    pub axon: u32,
}

/// What one spike of a compartment costs on the mesh, summed over its output axons.
#[derive(Clone, Copy, Debug, Default)]
pub(crate) struct Fanout {
    pub msgs: u32,
    pub hops_ew: u32,
    pub hops_ns: u32,
    pub chip_crossings: u32,
    /// The slowest of its routes, by the hop latencies both profiles share (LOIHI.md §9.1,
    /// §9.2: 4.1 ns E-W, 6.5 ns N-S) and the chip crossing's (`energy::CHIP_CROSSING_NS`):
    /// `(hops_ew, hops_ns, chip_crossings)`.
    pub worst: (u16, u16, u16),
}

/// A run of consecutive compartments of one core that belong to one layer (or to none).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Segment {
    pub start: usize,
    pub end: usize,
    pub layer: Option<usize>,
}

/// Everything about one core that does not change while the simulator runs.
#[derive(Debug)]
pub(crate) struct CoreTables {
    pub id: u32,
    pub vmin: i32,
    pub vmax: i32,
    /// `4096 − (decay_u + 1)` per compartment (LOIHI.md §4.3).
    pub r_u: Vec<i32>,
    /// `4096 − decay_v` per compartment.
    pub r_v: Vec<i32>,
    /// `vth_mant << 6` per compartment.
    pub vth: Vec<i32>,
    pub refract: Vec<u8>,
    /// The bias configured in the program, restored by a reset.
    pub bias: Vec<i32>,
    pub rows: Vec<Row>,
    /// Stored weight mantissas of all rows, pre-halved for `wgt_exp = −7` (exact: such
    /// mantissas are multiples of 128, `SynapseFormat::mantissa_step`).
    pub weights: Vec<i16>,
    pub targets: Vec<u16>,
    /// Output axons of compartment `c` are `outs[out_start[c]..out_start[c + 1]]`.
    pub out_start: Vec<u32>,
    pub outs: Vec<Dest>,
    pub fanout: Vec<Fanout>,
    pub segments: Vec<Segment>,
    /// `(axon, layer, synapses)`: how many synapses of each input axon end in each layer, to
    /// attribute synaptic operations to layers after the fact.
    pub axon_layers: Vec<(u32, usize, u32)>,
    /// Per compartment: the largest magnitude one step's synaptic input can have (every
    /// synapse into it, times the deliveries its axon can get in one step: one per route
    /// into it plus one host spike).
    pub q_bound: Vec<i64>,
    /// Whether some compartment's input of one step can exceed `i32` (then `q` is kept in
    /// 64 bits so that every wrap of the 21-bit register is seen).
    pub wide_q: bool,
}

impl CoreTables {
    pub fn n_cx(&self) -> usize {
        self.r_u.len()
    }

    /// Builds the tables of `core`. `cx_layer` gives each compartment's layer.
    pub fn build(program: &Program, core: &Core, cx_layer: &[Option<usize>], fan_in: &[u32]) -> CoreTables {
        let n = core.compartments.len();
        let mut t = CoreTables {
            id: core.id,
            vmin: lif::vmin(core.neg_vm_limit),
            vmax: lif::vmax(core.pos_vm_limit),
            r_u: Vec::with_capacity(n),
            r_v: Vec::with_capacity(n),
            vth: Vec::with_capacity(n),
            refract: Vec::with_capacity(n),
            bias: Vec::with_capacity(n),
            rows: Vec::with_capacity(core.input_axons.len()),
            weights: Vec::new(),
            targets: Vec::new(),
            out_start: Vec::with_capacity(n + 1),
            outs: Vec::with_capacity(core.output_axons.len()),
            fanout: vec![Fanout::default(); n],
            segments: segments(cx_layer),
            axon_layers: Vec::new(),
            q_bound: Vec::new(),
            wide_q: false,
        };
        for cx in &core.compartments {
            let profile = core.cx_profiles[usize::from(cx.cx_profile)];
            t.r_u.push(lif::current_factor(profile.decay_u) as i32);
            t.r_v.push(lif::voltage_factor(profile.decay_v) as i32);
            t.vth.push(lif::threshold(core.vth_profiles[usize::from(cx.vth_profile)]));
            t.refract.push(profile.refract_delay);
            t.bias.push(lif::bias(cx.bias_mant, cx.bias_exp));
        }
        t.build_rows(core, cx_layer, fan_in);
        t.build_routes(program, core);
        t
    }

    fn build_rows(&mut self, core: &Core, cx_layer: &[Option<usize>], fan_in: &[u32]) {
        let mut bound = vec![0i64; self.n_cx()];
        for (axon_idx, axon) in core.input_axons.iter().enumerate() {
            let wgt_exp = core.synapse_formats[usize::from(axon.format)].wgt_exp;
            let shift = (6 + i32::from(wgt_exp)).max(0) as u32;
            let start = self.weights.len() as u32;
            let mantissas = axon.synapses.mantissas();
            // For wgt_exp = −7 the scale is 2^−1: store mant / 2 with shift 0.
            self.weights.extend(mantissas.iter().map(|&m| if wgt_exp < -6 { m / 2 } else { m }));
            let base = match &axon.synapses {
                SynapseList::Dense { base, .. } => u32::from(*base),
                SynapseList::Sparse { targets, .. } => match contiguous_base(targets) {
                    Some(base) => base,
                    None => {
                        self.targets.resize(start as usize, 0);
                        self.targets.extend_from_slice(targets);
                        Row::SPARSE
                    }
                },
            };
            self.rows.push(Row { start, len: mantissas.len() as u32, base, shift });
            // One step can deliver this axon once per route into it plus one host spike.
            let multiplicity = i64::from(fan_in[axon_idx]) + 1;
            let mut per_layer: Vec<(usize, u32)> = Vec::new();
            for (i, &m) in mantissas.iter().enumerate() {
                let target = usize::from(axon.synapses.target(i));
                bound[target] += multiplicity * i64::from(lif::effective_weight(m, wgt_exp)).abs();
                if let Some(layer) = cx_layer[target] {
                    match per_layer.iter_mut().find(|(l, _)| *l == layer) {
                        Some(entry) => entry.1 += 1,
                        None => per_layer.push((layer, 1)),
                    }
                }
            }
            self.axon_layers.extend(per_layer.into_iter().map(|(layer, n)| (axon_idx as u32, layer, n)));
        }
        self.wide_q = bound.iter().any(|&b| b > i64::from(i32::MAX));
        self.q_bound = bound;
    }

    fn build_routes(&mut self, program: &Program, core: &Core) {
        let mut by_source: Vec<Vec<Dest>> = vec![Vec::new(); self.n_cx()];
        for out in &core.output_axons {
            let dest_core = program.cores.binary_search_by_key(&out.dest_core, |c| c.id).expect("validated") as u32;
            by_source[usize::from(out.source)].push(Dest { core: dest_core, axon: out.dest_axon });
            let route = program.board.route(core.id, out.dest_core);
            let f = &mut self.fanout[usize::from(out.source)];
            f.msgs += 1;
            f.hops_ew += route.hops_ew;
            f.hops_ns += route.hops_ns;
            f.chip_crossings += route.chip_crossings;
            let worst = (route.hops_ew as u16, route.hops_ns as u16, route.chip_crossings as u16);
            if route_latency_key(worst) > route_latency_key(f.worst) {
                f.worst = worst;
            }
        }
        self.out_start.push(0);
        for mut dests in by_source {
            // Grouped by destination core, so a worker that owns some cores finds its own.
            dests.sort_by_key(|d| (d.core, d.axon));
            self.outs.extend(dests);
            self.out_start.push(self.outs.len() as u32);
        }
    }

    /// The output axons of compartment `cx`.
    #[inline(always)]
    pub fn outs_of(&self, cx: usize) -> &[Dest] {
        &self.outs[self.out_start[cx] as usize..self.out_start[cx + 1] as usize]
    }
}

/// Orders routes by their latency under the shared hop latencies (4.1 ns E-W, 6.5 ns N-S)
/// and the chip crossing's ([`crate::energy::CHIP_CROSSING_NS`]), in tenths of a nanosecond.
pub(crate) fn route_latency_key((ew, ns, chips): (u16, u16, u16)) -> u32 {
    const CROSSING: u32 = (crate::energy::CHIP_CROSSING_NS * 10.0) as u32;
    41 * u32::from(ew) + 65 * u32::from(ns) + CROSSING * u32::from(chips)
}

/// `Some(base)` if the targets are `base, base + 1, …` (then the row is delivered as dense).
fn contiguous_base(targets: &[u16]) -> Option<u32> {
    let first = *targets.first()?;
    targets.iter().enumerate().all(|(i, &t)| usize::from(t) == usize::from(first) + i).then_some(u32::from(first))
}

/// Maximal runs of compartments with the same layer.
fn segments(cx_layer: &[Option<usize>]) -> Vec<Segment> {
    let mut out: Vec<Segment> = Vec::new();
    for (i, &layer) in cx_layer.iter().enumerate() {
        match out.last_mut() {
            Some(s) if s.layer == layer => s.end = i + 1,
            _ => out.push(Segment { start: i, end: i + 1, layer }),
        }
    }
    out
}

/// Each compartment's layer, per core (the first layer that claims a compartment keeps it).
pub(crate) fn compartment_layers(program: &Program) -> Vec<Vec<Option<usize>>> {
    let mut map: Vec<Vec<Option<usize>>> = program.cores.iter().map(|c| vec![None; c.compartments.len()]).collect();
    for (layer_idx, layer) in program.layers.iter().enumerate() {
        for part in &layer.parts {
            let core_idx = program.cores.binary_search_by_key(&part.core, |c| c.id).expect("validated");
            let first = usize::from(part.first_compartment);
            for slot in map[core_idx].iter_mut().skip(first).take(usize::from(part.len)) {
                slot.get_or_insert(layer_idx);
            }
        }
    }
    map
}

/// How many output axons of the whole program end at each input axon, per core.
pub(crate) fn fan_in(program: &Program) -> Vec<Vec<u32>> {
    let mut counts: Vec<Vec<u32>> = program.cores.iter().map(|c| vec![0; c.input_axons.len()]).collect();
    for core in &program.cores {
        for out in &core.output_axons {
            let dest = program.cores.binary_search_by_key(&out.dest_core, |c| c.id).expect("validated");
            counts[dest][out.dest_axon as usize] += 1;
        }
    }
    counts
}
