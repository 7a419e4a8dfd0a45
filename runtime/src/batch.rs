//! The batched simulator: many independent inferences of one program advanced together,
//! each lane bit-exact against [`Simulator::infer`].
//!
//! [`BatchSimulator`] holds `lanes` copies of the chip's state. Every step updates core by
//! core, and within a core lane by lane, so a core's tables (parameters, synapse rows) are
//! read once per step for all lanes while they are in cache; that is what batching buys on
//! programs whose weights do not fit in L1 (the 1024-wide MLP's cores hold 130–260 KB each).
//!
//! **Layout.** The state is one array per register (`u`, `v`, `q`, refractory counter,
//! bias, spike count) holding the lanes one after another; within a lane's block each core
//! starts at a multiple of 64 compartments. Fire flags are bits, one `u64` per 64
//! compartments. SIMD runs across a lane's compartments, not across lanes: spikes are
//! sparse (about one compartment in ten fires per step), so delivery must stay a contiguous
//! vector add of a synapse row into one lane's `q`. Interleaving lanes (`q[cx][lane]`) would
//! make every delivered row a strided scalar scatter, or, with masks, an add over all lanes
//! where one fired: at the bench actor's activity that costs about six times the contiguous
//! add, and the compartment update is equally vectorizable either way.
//!
//! **Delivery.** At load, each core's routes are grouped into projections: runs of
//! consecutive compartments whose rows all go to the same dense span of one core (a layer,
//! or a part of one). A projection's rows are stored one after another, padded with zeros
//! to a multiple of 8, and delivered in chunks of up to 64 columns that stay in registers
//! while every fired row of the run is added: one load-add per 8 synapses, instead of a
//! load, add and store plus the row's bookkeeping per spike. Where the rows share one weight
//! exponent and no column can sum past 16 bits even if every row fires (the actors' layers
//! of 64: 8-bit mantissas), the rows are stored as mantissas and summed in `i16`, 16 per
//! vector, then shifted once into `q`. Sparse rows are scattered one by one.
//!
//! **Counts.** Per step, only each core's step record is kept, written in place in the
//! lane's log; the kernel counts the spikes from its fire masks. The counts that follow
//! from the spike counts (spikes, messages, hops, and synaptic operations per core and per
//! layer, through a table of what one spike of each compartment adds) are derived when a
//! lane's result is assembled; host spikes, which arrive per axon, are counted per axon.
//!
//! **Kernel.** The compartment update (`kernel.rs`) is the reference's
//! (`sim::update_range`, LOIHI.md §4.2) rewritten branch-free in 32-bit integers, in copies
//! specialized at load by what each segment can do: no synaptic input, no possible wrap or
//! clip, no refractory period. Weights are stored pre-shifted as `i32`. On x86-64 the step
//! loop is compiled three times, for the baseline target, AVX2 and AVX-512, each with its own
//! kernel: the portable one, vectorized by the compiler, and hand-written intrinsics kernels
//! of 8 and 16 compartments per vector (`kernel/avx2.rs`, `kernel/avx512.rs`). The widest
//! the CPU runs is chosen at load ([`BatchSimulator::set_kernel`] picks another). A program
//! whose synaptic input could exceed 32 bits in one step (the reference then keeps `q` in 64
//! bits) runs each lane on a reference [`Simulator`] instead, with the same results.
//!
//! **Scope.** Every inference starts from zero state (the default of [`SimOptions`]); state
//! carried from one inference to the next stays with [`Simulator`]. Results, counters and
//! step logs equal the reference's; the tests in `tests/tests/runtime_batch.rs` check that on
//! random, stress, rate-input, host-spike, compiled, sparse-row and multi-core programs, and
//! on cores whose compartments send differently.
//!
//! [`SimOptions`]: crate::SimOptions

use std::sync::Arc;

use s2act_ir::program::{CompartmentRef, Program};

use crate::counters::{CoreStep, Counts};
use crate::error::SimError;
use crate::infer::{Inference, Io, Probe, action};
use crate::sim::{Footprint, Simulator, assemble_counters_into, count_bias_saturation, layer_spike_counts, locate};
use crate::tables::{self, CoreTables, Row};

mod kernel;

use kernel::{Lanes, Params, Registers, Shape};

/// A core's block in a lane starts at a multiple of this many compartments, so that its fire
/// flags fill whole `u64` words and no two lanes share a cache line.
const ALIGN: usize = 64;

/// A batched simulator of one program: `lanes` independent chips stepped together.
///
/// Built from a validated [`Program`]; see the [module documentation](self) for the layout
/// and what is shared with [`Simulator`].
#[derive(Debug, Clone)]
pub struct BatchSimulator {
    program: Arc<Program>,
    tables: Arc<[CoreTables]>,
    lanes: usize,
    engine: Engine,
    footprint: Footprint,
}

#[derive(Debug, Clone)]
#[allow(clippy::large_enum_variant)] // one per simulator
enum Engine {
    /// The vectorized lanes.
    Fast(Fast),
    /// One reference simulator per lane (programs that need a 64-bit `q`).
    Reference(Vec<Simulator>),
}

/// One synapse row as delivery adds it into a lane's `q`: `len` weights from `weights[w..]`,
/// to the positions `q, q + 1, …` (dense) or `targets[w..w + len]` (sparse), of core `dest`.
#[derive(Clone, Copy, Debug)]
struct Delivery {
    q: u32,
    w: u32,
    len: u32,
    dest: u32,
    sparse: bool,
    /// The row's weights are its mantissas shifted left by this much.
    shift: u32,
}

/// The deliveries of a run of consecutive compartments `src` of one core whose `j`-th route
/// (for one `j`) each goes to the same dense span `q..q + len` of core `dest`: their rows
/// are stored one after another from `w` in `Plan::proj_weights`, each padded with zeros to
/// `width` (a multiple of 8), so that delivery adds them into that span in register-sized
/// chunks, and with zero rows before and after the run to whole fire words (64 rows each),
/// so that a fired row is found from its bit alone. A sparse row is a projection of one compartment (`sparse`; `w` then indexes
/// `Plan::weights` and `Plan::targets`).
///
/// A projection is `narrow` when its rows share one shift and no column's mantissas can sum
/// beyond `i16` even if every row fires: its rows are then stored as mantissas in
/// `Plan::proj_mantissas`, summed in 16 bits and shifted once into `q` (the same wrapped
/// sum: shifting is a ring homomorphism mod 2^32). That halves what delivery reads, and a
/// dense delivery's reads are most of its time.
#[derive(Clone, Copy, Debug)]
struct Projection {
    src_start: u32,
    src_end: u32,
    dest: u32,
    q: u32,
    len: u32,
    width: u32,
    w: u32,
    sparse: bool,
    narrow: bool,
    shift: u32,
}

/// What one spike of a compartment adds to its core's step record: its messages and its
/// slowest route (with that route's latency key, `tables::route_latency_key`).
#[derive(Clone, Copy, Debug, Default)]
struct Send {
    msgs: u32,
    key: u32,
    worst: (u16, u16, u16),
}

/// What the fast lanes read and never write: the lane layout, each segment's kernel shape,
/// and the synapse rows resolved into lane positions. Positions index a lane's block, in
/// which core `c`'s compartment `cx` is at `core_off[c] + cx`.
#[derive(Debug)]
struct Plan {
    /// `i32` per lane block.
    stride: usize,
    /// Fire-flag words per lane (`stride / 64`).
    words: usize,
    core_off: Vec<usize>,
    /// Per core, per segment: which copy of the kernel updates it.
    shapes: Vec<Vec<Shape>>,
    /// Per core: the index of its first segment among all cores' segments.
    seg_base: Vec<usize>,
    n_segs: usize,
    /// Per core: the compartment parameters as the kernel reads them, padded to the core's
    /// block and 8 past it with inert compartments (no decay, a threshold nothing reaches).
    params: Vec<CoreParams>,
    /// Per core, per segment: how many compartments the kernel updates, for the portable
    /// kernel and for the intrinsics ones. The last segment of a core runs on into the
    /// padding, up to a multiple of 32 (the portable kernel's vector loop) or 8 (one AVX2
    /// vector; the AVX-512 kernel masks its last vector to that length), so
    /// that a small core runs on vectors rather than on a scalar remainder; the padding's
    /// registers stay 0.
    kernel_len: Vec<Vec<[usize; 2]>>,
    /// Every core's synapse weights as delivered (mantissa shifted into place; exact in
    /// `i32`, since the tables keep a 32-bit `q` only when every step's input fits).
    weights: Vec<i32>,
    /// Sparse rows' targets as positions, indexed like `weights`.
    targets: Vec<u32>,
    /// Per core: its compartments' deliveries, grouped into projections.
    projections: Vec<Vec<Projection>>,
    /// The dense projections' rows, each padded with zeros to its projection's width: the
    /// weights of the wide ones, the mantissas of the narrow ones.
    proj_weights: Vec<i32>,
    proj_mantissas: Vec<i16>,
    /// Per position.
    send: Vec<Send>,
    /// Per core: what every compartment's spike sends, if all send the same.
    uniform_send: Vec<Option<Send>>,
    /// Per core: the index of its first input axon among all cores' axons.
    axon_base: Vec<usize>,
    n_axons: usize,
    /// Per axon of every core: its row.
    axon_row: Vec<Delivery>,
    /// Per segment of every core (`seg_base[c] + s`): what one spike of each of its
    /// compartments adds to the synaptic operations of a receiving core or layer, as
    /// `(index, column)`: cores at index `c`, layers at `n_cores + layer`, and the column
    /// (one entry per compartment of the segment, 0 for those that send nothing there) at
    /// `spike_synops[column..]`. The results take every core's and layer's synaptic
    /// operations from the spike counts through these, one dot product each, with no count
    /// per axon (and no sum that one compartment after another adds to in memory).
    seg_synops: Vec<Vec<(u32, u32)>>,
    spike_synops: Vec<u32>,
    /// Per axon of every core: the synapses of its row that end in each layer, as
    /// `(layer, synapses)` (for host spikes, which arrive per axon).
    axon_layers: Vec<Vec<(u32, u32)>>,
}

impl Plan {
    fn new(tables: &[CoreTables]) -> Plan {
        let mut core_off = Vec::with_capacity(tables.len());
        let mut stride = 0;
        for t in tables {
            core_off.push(stride);
            stride += block(t);
        }
        let mut axon_base = Vec::with_capacity(tables.len());
        let mut n_axons = 0;
        for t in tables {
            axon_base.push(n_axons);
            n_axons += t.rows.len();
        }
        let (mut weights, mut targets, mut axon_row) = (Vec::new(), Vec::new(), Vec::with_capacity(n_axons));
        for (c, t) in tables.iter().enumerate() {
            let first = weights.len() as u32;
            for row in &t.rows {
                let (start, len) = (row.start as usize, row.len as usize);
                weights.extend(t.weights[start..start + len].iter().map(|&m| i32::from(m) << row.shift));
                let sparse = row.base == Row::SPARSE;
                if sparse {
                    targets.resize(first as usize + start, 0);
                    targets
                        .extend(t.targets[start..start + len].iter().map(|&x| (core_off[c] + usize::from(x)) as u32));
                }
                let q = if sparse { 0 } else { (core_off[c] + row.base as usize) as u32 };
                axon_row.push(Delivery {
                    q,
                    w: first + row.start,
                    len: row.len,
                    dest: c as u32,
                    sparse,
                    shift: row.shift,
                });
            }
        }
        targets.resize(weights.len(), 0);
        let mut send = vec![Send::default(); stride];
        let (mut projections, mut uniform_send) = (Vec::new(), Vec::new());
        let (mut proj_weights, mut proj_mantissas) = (Vec::new(), Vec::new());
        for (c, t) in tables.iter().enumerate() {
            let outs: Vec<Vec<Delivery>> = (0..t.n_cx())
                .map(|cx| {
                    let pos = core_off[c] + cx;
                    let f = t.fanout[cx];
                    send[pos] = Send { msgs: f.msgs, key: tables::route_latency_key(f.worst), worst: f.worst };
                    t.outs_of(cx).iter().map(|d| axon_row[axon_base[d.core as usize] + d.axon as usize]).collect()
                })
                .collect();
            let first = send[core_off[c]];
            let same = |s: &Send| (s.msgs, s.worst) == (first.msgs, first.worst);
            uniform_send.push(send[core_off[c]..core_off[c] + t.n_cx()].iter().all(same).then_some(first));
            projections.push(project(&outs, &weights, &mut proj_weights, &mut proj_mantissas));
        }
        let mut axon_layers = vec![Vec::new(); n_axons];
        for (c, t) in tables.iter().enumerate() {
            for &(axon, layer, n) in &t.axon_layers {
                axon_layers[axon_base[c] + axon as usize].push((layer as u32, n));
            }
        }
        let (mut seg_synops, mut spike_synops) = (Vec::new(), Vec::new());
        for t in tables {
            for seg in &t.segments {
                // Per receiving core or layer, its column over the segment's compartments.
                let mut columns: Vec<(u32, Vec<u32>)> = Vec::new();
                for (i, cx) in (seg.start..seg.end).enumerate() {
                    let mut add = |index: u32, n: u32| {
                        let at = match columns.iter().position(|(x, _)| *x == index) {
                            Some(at) => at,
                            None => {
                                columns.push((index, vec![0; seg.end - seg.start]));
                                columns.len() - 1
                            }
                        };
                        columns[at].1[i] += n;
                    };
                    for d in t.outs_of(cx) {
                        let a = axon_base[d.core as usize] + d.axon as usize;
                        add(d.core, tables[d.core as usize].rows[d.axon as usize].len);
                        for &(layer, n) in &axon_layers[a] {
                            add(tables.len() as u32 + layer, n);
                        }
                    }
                }
                seg_synops.push(
                    columns
                        .into_iter()
                        .map(|(index, column)| {
                            let at = spike_synops.len() as u32;
                            spike_synops.extend(column);
                            (index, at)
                        })
                        .collect(),
                );
            }
        }
        let shapes: Vec<Vec<Shape>> =
            tables.iter().map(|t| t.segments.iter().map(|seg| Shape::of(t, seg)).collect()).collect();
        let mut seg_base = Vec::with_capacity(tables.len());
        let mut n_segs = 0;
        for s in &shapes {
            seg_base.push(n_segs);
            n_segs += s.len();
        }
        Plan {
            stride,
            words: stride / 64,
            core_off,
            shapes,
            seg_base,
            n_segs,
            params: tables
                .iter()
                .map(|t| {
                    // Padded past the block too, for the AVX2 kernel's masked vector at the end
                    // of a segment (whose lanes beyond it are thrown away).
                    let pad = |x: &[i32], fill: i32| {
                        let mut v = x.to_vec();
                        v.resize(block(t) + 8, fill);
                        v
                    };
                    let refract: Vec<i32> = t.refract.iter().map(|&r| i32::from(r)).collect();
                    CoreParams {
                        r_u: pad(&t.r_u, 0),
                        r_v: pad(&t.r_v, 0),
                        vth: pad(&t.vth, i32::MAX),
                        refract: pad(&refract, 0),
                    }
                })
                .collect(),
            kernel_len: tables
                .iter()
                .map(|t| {
                    let block = block(t);
                    t.segments
                        .iter()
                        .map(|seg| {
                            let end = |m: usize| {
                                if seg.end == t.n_cx() { seg.end.next_multiple_of(m).min(block) } else { seg.end }
                            };
                            [end(32) - seg.start, end(8) - seg.start]
                        })
                        .collect()
                })
                .collect(),
            weights,
            targets,
            projections,
            proj_weights,
            proj_mantissas,
            send,
            uniform_send,
            axon_base,
            n_axons,
            axon_row,
            seg_synops,
            spike_synops,
            axon_layers,
        }
    }
}

impl Plan {
    /// Lane `l`'s position of compartment `cx` of core `core_idx`.
    fn at(&self, l: usize, core_idx: usize, cx: usize) -> usize {
        l * self.stride + self.core_off[core_idx] + cx
    }
}

/// The compartments core `t`'s block takes in a lane: its own, rounded up to `ALIGN`.
fn block(t: &CoreTables) -> usize {
    t.n_cx().div_ceil(ALIGN).max(1) * ALIGN
}

/// One core's per-compartment parameters, padded (see `Plan::params`).
#[derive(Debug)]
struct CoreParams {
    r_u: Vec<i32>,
    r_v: Vec<i32>,
    vth: Vec<i32>,
    refract: Vec<i32>,
}

impl CoreParams {
    /// The whole block's parameters as the kernel reads them.
    fn all(&self) -> Params<'_> {
        Params { r_u: &self.r_u, r_v: &self.r_v, vth: &self.vth, refract: &self.refract }
    }
}

/// The state of every lane. Registers are lane-major: lane `l`'s position `p` is at
/// `l * plan.stride + p`. Counts that follow from the spike counts (spikes, messages, hops,
/// synaptic operations) are derived when a lane's result is assembled, not counted per
/// spike.
#[derive(Debug, Clone)]
struct Fast {
    plan: Arc<Plan>,
    u: Vec<i32>,
    v: Vec<i32>,
    q: Vec<i32>,
    refc: Vec<i32>,
    bias: Vec<i32>,
    spike_count: Vec<u32>,
    /// Fire flags of the last update phase, one bit per position (`l * plan.words + p / 64`).
    fired: Vec<u64>,
    /// Fire flags of one segment, one byte each (scratch; padded to whole `u64`s).
    flags: Vec<u8>,
    /// Per lane, per segment (`l * plan.n_segs + seg_base[c] + s`): the segment's activity
    /// and overflow counts so far (the rest of its counts follow from the spike counts).
    totals: Vec<Counts>,
    /// Per lane: the active updates and the spikes of the core being updated (scratch).
    active: Vec<u32>,
    spikes: Vec<u32>,
    /// Per lane: the rows the projection being delivered added (scratch).
    added: Vec<u32>,
    /// Per lane, per core: host spikes received.
    host_spikes: Vec<u64>,
    /// Per lane, per core, and per lane, core and layer: bias saturations of the writes.
    saturation: Vec<Counts>,
    saturation_layer: Vec<Counts>,
    n_layers: usize,
    /// Per lane: host spikes waiting for the delivery phase, as (core, axon).
    host: Vec<Vec<(u32, u32)>>,
    /// Per lane, per axon of every core (`l * plan.n_axons + axon_base[c] + axon`).
    host_flag: Vec<bool>,
    host_delivered: Vec<u32>,
    /// Per lane: the step log, step-major, sized for the whole inference; the running step's
    /// records are written in place.
    log: Vec<Vec<CoreStep>>,
    /// Records per inference (steps times cores).
    log_len: usize,
    /// The running step of the inference (its records are `log[l][t * n_cores..]`).
    t: usize,
    /// Per lane: input ports, host spike encoder, output probes.
    io: Vec<Io>,
    /// Which copy of the step loop runs (the best this CPU has, chosen at load).
    isa: Isa,
    scratch: Scratch,
}

/// Buffers for assembling one lane's result (kept so that it does not allocate).
#[derive(Debug, Clone, Default)]
struct Scratch {
    /// Synaptic operations per core, then per layer.
    synops: Vec<u64>,
    counts: Vec<Counts>,
    /// Per core, per layer.
    layer_counts: Vec<Counts>,
}

impl Fast {
    fn new(program: &Program, tables: &[CoreTables], template: &Simulator, lanes: usize) -> Fast {
        let plan = Plan::new(tables);
        let (stride, n_cores, n_layers) = (plan.stride, tables.len(), program.layers.len());
        let max_seg = plan.kernel_len.iter().flatten().flatten().copied().max().unwrap_or(0);
        let per_lane_log = program.timesteps as usize * n_cores;
        // Every lane is reset before its first inference (`infer_group`).
        Fast {
            // Past the last lane, room for what runs on past a block: the last chunk of a
            // dense projection (whole chunks of 8 columns), the AVX2 kernel's masked vector at
            // a segment's end (which writes those registers back unchanged).
            u: vec![0; lanes * stride + ALIGN],
            v: vec![0; lanes * stride + ALIGN],
            q: vec![0; lanes * stride + ALIGN],
            refc: vec![0; lanes * stride + ALIGN],
            bias: vec![0; lanes * stride + ALIGN],
            spike_count: vec![0; lanes * stride + ALIGN],
            fired: vec![0; lanes * plan.words],
            flags: vec![0; max_seg.div_ceil(8) * 8],
            totals: vec![Counts::default(); lanes * plan.n_segs],
            active: vec![0; lanes],
            spikes: vec![0; lanes],
            added: vec![0; lanes],
            host_spikes: vec![0; lanes * n_cores],
            saturation: vec![Counts::default(); lanes * n_cores],
            saturation_layer: vec![Counts::default(); lanes * n_cores * n_layers],
            n_layers,
            host: (0..lanes).map(|_| Vec::with_capacity(plan.n_axons)).collect(),
            host_flag: vec![false; lanes * plan.n_axons],
            host_delivered: vec![0; lanes * plan.n_axons],
            log: (0..lanes).map(|_| vec![CoreStep::default(); per_lane_log]).collect(),
            log_len: per_lane_log,
            t: 0,
            io: vec![template.io.clone(); lanes],
            isa: Isa::detect(),
            scratch: Scratch::default(),
            plan: Arc::new(plan),
        }
    }

    /// Lane `l`'s position of compartment `cx` of core `core_idx`.
    fn at(&self, l: usize, core_idx: usize, cx: usize) -> usize {
        self.plan.at(l, core_idx, cx)
    }

    /// Zero state, the program's biases and zeroed counters for lane `l`.
    fn reset_lane(&mut self, tables: &[CoreTables], l: usize) {
        let plan = &*self.plan;
        let r = l * plan.stride..(l + 1) * plan.stride;
        for a in [&mut self.u, &mut self.v, &mut self.q, &mut self.refc] {
            a[r.clone()].fill(0);
        }
        self.spike_count[r.clone()].fill(0);
        for (t, &off) in tables.iter().zip(&plan.core_off) {
            self.bias[r.start + off..r.start + off + t.n_cx()].copy_from_slice(&t.bias);
        }
        self.fired[l * plan.words..(l + 1) * plan.words].fill(0);
        self.totals[l * plan.n_segs..(l + 1) * plan.n_segs].fill(Counts::default());
        let n_cores = tables.len();
        self.host_spikes[l * n_cores..(l + 1) * n_cores].fill(0);
        self.saturation[l * n_cores..(l + 1) * n_cores].fill(Counts::default());
        let nl = n_cores * self.n_layers;
        self.saturation_layer[l * nl..(l + 1) * nl].fill(Counts::default());
        for &(c, axon) in &self.host[l] {
            self.host_flag[l * plan.n_axons + plan.axon_base[c as usize] + axon as usize] = false;
        }
        self.host[l].clear();
        self.host_delivered[l * plan.n_axons..(l + 1) * plan.n_axons].fill(0);
        // The log keeps its length (`finish`): the update phase of each step writes every
        // core's record whole.
        debug_assert_eq!(self.log[l].len(), self.log_len);
    }
}

impl BatchSimulator {
    /// Builds a batched simulator with `lanes` lanes (at least 1). The program is validated
    /// first (every problem is reported).
    pub fn new(program: &Program, lanes: usize) -> Result<BatchSimulator, SimError> {
        if lanes == 0 {
            return Err(SimError::Option("lanes must be at least 1".into()));
        }
        let template = Simulator::new(program)?;
        let tables = Arc::clone(&template.tables);
        let footprint = template.footprint();
        let engine = if tables.iter().any(|t| t.wide_q) {
            Engine::Reference(vec![template; lanes])
        } else {
            Engine::Fast(Fast::new(program, &tables, &template, lanes))
        };
        Ok(BatchSimulator { program: Arc::new(program.clone()), tables, lanes, engine, footprint })
    }

    /// The program being simulated.
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// Lanes advanced together.
    pub fn lanes(&self) -> usize {
        self.lanes
    }

    /// How the lanes run: `"avx2"`, `"avx512"` or `"portable"` for the vectorized kernel
    /// (the widest the CPU runs by default), `"reference"` when the program needs
    /// 64-bit synaptic input.
    pub fn kernel(&self) -> &'static str {
        match &self.engine {
            Engine::Fast(f) => f.isa.name(),
            Engine::Reference(_) => "reference",
        }
    }

    /// Every vectorized kernel this CPU can run, the default first (for tests and benchmarks
    /// that compare them).
    pub fn kernels() -> Vec<&'static str> {
        Isa::available().into_iter().map(Isa::name).collect()
    }

    /// Runs the vectorized lanes on kernel `name` (one of [`BatchSimulator::kernels`])
    /// instead of the best one. A program on reference lanes keeps them.
    pub fn set_kernel(&mut self, name: &str) -> Result<(), SimError> {
        let isa = Isa::available().into_iter().find(|i| i.name() == name).ok_or_else(|| {
            SimError::Option(format!(
                "kernel `{name}` does not run here (this CPU runs: {})",
                Self::kernels().join(", ")
            ))
        })?;
        if let Engine::Fast(f) = &mut self.engine {
            f.isa = isa;
        }
        Ok(())
    }

    /// How many of the program's segments (runs of one layer's compartments on one core) run
    /// on the copy of the kernel without overflow checks, out of how many (both 0 on
    /// reference lanes). A segment gets it when its registers provably cannot wrap or clip
    /// (the [module documentation](self)).
    pub fn unchecked_segments(&self) -> (usize, usize) {
        match &self.engine {
            Engine::Fast(f) => {
                let shapes = f.plan.shapes.iter().flatten();
                (shapes.clone().filter(|s| !s.checks).count(), shapes.count())
            }
            Engine::Reference(_) => (0, 0),
        }
    }

    /// How many of the program's dense projections (runs of compartments whose rows go to
    /// the same span of one core) are delivered in 16-bit sums, out of how many (both 0 on
    /// reference lanes). A projection is when its rows share one weight exponent and no
    /// column's mantissas can sum beyond `i16` (the [module documentation](self)).
    pub fn narrow_projections(&self) -> (usize, usize) {
        match &self.engine {
            Engine::Fast(f) => {
                let dense = f.plan.projections.iter().flatten().filter(|p| !p.sparse);
                (dense.clone().filter(|p| p.narrow).count(), dense.count())
            }
            Engine::Reference(_) => (0, 0),
        }
    }

    /// Runs one inference per observation, `lanes` at a time, each from zero state: the
    /// results equal [`Simulator::infer`]'s on each observation, in order. Every observation
    /// is checked before its group runs; the first bad one stops the batch with an error
    /// naming its position (the groups before it have run).
    pub fn infer_batch<O: AsRef<[f32]>>(&mut self, observations: &[O]) -> Result<Vec<Inference>, SimError> {
        let mut out = Vec::with_capacity(observations.len());
        self.infer_batch_into(observations, &mut out)?;
        Ok(out)
    }

    /// [`BatchSimulator::infer_batch`] into `out`, reusing the buffers of the inferences
    /// already there: `out` ends with one inference per observation. A loop that calls this
    /// with the same `out` allocates nothing per inference once `out` has grown (the results'
    /// step logs alone are kilobytes each). On an error, `out` holds the groups that ran.
    pub fn infer_batch_into<O: AsRef<[f32]>>(
        &mut self,
        observations: &[O],
        out: &mut Vec<Inference>,
    ) -> Result<(), SimError> {
        out.truncate(observations.len());
        for (g, group) in observations.chunks(self.lanes).enumerate() {
            let first = g * self.lanes;
            let fail = |i: usize, e: SimError, out: &mut Vec<Inference>| {
                out.truncate(first);
                SimError::InBatch { index: first + i, source: Box::new(e) }
            };
            match &mut self.engine {
                Engine::Reference(sims) => {
                    for (i, (sim, o)) in sims.iter_mut().zip(group).enumerate() {
                        let inf = sim.infer(o.as_ref()).map_err(|e| fail(i, e, out))?;
                        put(out, first + i, inf);
                    }
                }
                Engine::Fast(fast) => {
                    let isa = fast.isa;
                    for (i, (io, o)) in fast.io.iter_mut().zip(group).enumerate() {
                        plan(isa, io, o.as_ref()).map_err(|e| fail(i, e, out))?;
                    }
                    fast.infer_group(&self.program, &self.tables, group.len());
                    for l in 0..group.len() {
                        if out.len() <= first + l {
                            out.push(Inference::empty(self.footprint));
                        }
                        fast.finish(&self.program, &self.tables, self.footprint, l, &mut out[first + l]);
                    }
                }
            }
        }
        Ok(())
    }

    fn check_lane(&self, lane: usize) -> Result<(), SimError> {
        if lane >= self.lanes {
            return Err(SimError::Option(format!("lane {lane} does not exist (the batch has {})", self.lanes)));
        }
        Ok(())
    }

    /// One register of a compartment of lane `lane` after its last inference.
    fn read<T>(
        &self,
        lane: usize,
        r: CompartmentRef,
        fast: impl Fn(&Fast, usize) -> T,
        reference: impl Fn(&Simulator, CompartmentRef) -> Result<T, SimError>,
    ) -> Result<T, SimError> {
        self.check_lane(lane)?;
        let (core_idx, cx) = locate(&self.program, &self.tables, r)?;
        match &self.engine {
            Engine::Fast(f) => Ok(fast(f, f.at(lane, core_idx, cx))),
            Engine::Reference(sims) => reference(&sims[lane], r),
        }
    }

    /// The current `u` of a compartment of lane `lane` at the end of its last inference.
    pub fn current(&self, lane: usize, r: CompartmentRef) -> Result<i32, SimError> {
        self.read(lane, r, |f, i| f.u[i], Simulator::current)
    }

    /// The voltage `v` of a compartment of lane `lane` at the end of its last inference.
    pub fn voltage(&self, lane: usize, r: CompartmentRef) -> Result<i32, SimError> {
        self.read(lane, r, |f, i| f.v[i], Simulator::voltage)
    }

    /// Spikes per neuron of layer `layer` (an index into `program.layers`, in neuron order) in
    /// lane `lane`'s last inference: what [`Simulator::layer_spike_counts`] gives after the
    /// same inference.
    pub fn layer_spike_counts(&self, lane: usize, layer: usize) -> Result<Vec<u32>, SimError> {
        self.check_lane(lane)?;
        Ok(match &self.engine {
            Engine::Reference(sims) => sims[lane].layer_spike_counts(layer),
            Engine::Fast(f) => layer_spike_counts(&self.program, layer, |c| {
                let start = f.at(lane, c, 0);
                &f.spike_count[start..start + self.tables[c].n_cx()]
            }),
        })
    }

    /// Spikes of a compartment of lane `lane` in its last inference.
    pub fn spike_count(&self, lane: usize, r: CompartmentRef) -> Result<u32, SimError> {
        self.read(lane, r, |f, i| f.spike_count[i], Simulator::spike_count)
    }
}

/// The copies of the step loop: one source, compiled for these instruction sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    /// AVX-512 (F, BW, VL, DQ, with AVX2, POPCNT and BMI1/2): 16 compartments per vector.
    Avx512,
    /// AVX2 (with POPCNT and BMI1/2): 8 compartments per vector.
    Avx2,
    /// The build's baseline target (SSE2 on x86-64).
    Portable,
}

impl Isa {
    fn name(self) -> &'static str {
        match self {
            Isa::Avx512 => "avx512",
            Isa::Avx2 => "avx2",
            Isa::Portable => "portable",
        }
    }

    /// What this CPU runs, the default first.
    fn available() -> Vec<Isa> {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            // POPCNT and BMI1/2 come with every AVX2 CPU in practice; they are checked all the
            // same, since the copies are compiled with them (spike counts, bit scans).
            let scalar = has!("popcnt") && has!("bmi1") && has!("bmi2");
            // The widest first: on the one AVX-512 CPU measured (an AMD EPYC of the Zen 5
            // family, whose vector units are 512 bits wide) its kernel was 1.1-1.2x the AVX2
            // one on the actors (README, Runtime).
            if has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq") && has!("avx2") && scalar {
                out.push(Isa::Avx512);
            }
            if has!("avx2") && scalar {
                out.push(Isa::Avx2);
            }
        }
        out.push(Isa::Portable);
        out
    }

    fn detect() -> Isa {
        Isa::available()[0]
    }
}

impl Fast {
    /// One inference window for lanes `0..k`, whose observations are planned.
    fn infer_group(&mut self, program: &Program, tables: &[CoreTables], k: usize) {
        let n_cores = tables.len();
        for l in 0..k {
            self.reset_lane(tables, l);
            self.io[l].reset_host_encoder();
            for i in 0..self.io[l].writes().len() {
                let ((core_idx, cx), write) = self.io[l].writes()[i];
                let at = self.at(l, core_idx, cx);
                self.bias[at] = write.value();
                if write.saturated {
                    let lc = l * n_cores + core_idx;
                    count_bias_saturation(
                        &tables[core_idx],
                        cx,
                        &mut self.saturation[lc],
                        &mut self.saturation_layer[lc * self.n_layers..(lc + 1) * self.n_layers],
                    );
                }
            }
        }
        let (t_total, warmup) = (program.timesteps, program.warmup);
        self.t = 0;
        self.run(tables, k, warmup);
        self.snapshot(k);
        self.run(tables, k, t_total - warmup);
    }

    fn snapshot(&mut self, k: usize) {
        let Fast { io, v, spike_count, plan, .. } = self;
        for (l, io) in io.iter_mut().enumerate().take(k) {
            io.snapshot(|kind, core_idx, cx| probe(plan, v, spike_count, kind, l, core_idx, cx));
        }
    }

    /// Lane `l`'s result, written into `inf` (its buffers reused). The counts that follow
    /// from the spike counts are derived here: each spike of a compartment sent its
    /// fan-out's messages and delivered one spike to each of its routes' axons (host spikes
    /// were counted as they came).
    fn finish(
        &mut self,
        program: &Program,
        tables: &[CoreTables],
        footprint: Footprint,
        l: usize,
        inf: &mut Inference,
    ) {
        let plan = &*self.plan;
        let window = program.timesteps - program.warmup;
        let (v, spike_count) = (&self.v, &self.spike_count);
        self.io[l].decode_into(
            window,
            |kind, core_idx, cx| probe(plan, v, spike_count, kind, l, core_idx, cx),
            &mut inf.outputs,
        );
        let (n_cores, n_layers) = (tables.len(), self.n_layers);
        let steps = u64::from(program.timesteps);
        let Scratch { synops, counts, layer_counts } = &mut self.scratch;
        // Synaptic operations per core (`c`) and per layer (`n_cores + layer`): the host's
        // spikes per axon, then every compartment's spikes times what each sends.
        synops.clear();
        synops.resize(n_cores + n_layers, 0);
        if self.host_spikes[l * n_cores..(l + 1) * n_cores].iter().any(|&n| n > 0) {
            let host = &self.host_delivered[l * plan.n_axons..(l + 1) * plan.n_axons];
            for (c, t) in tables.iter().enumerate() {
                let base = plan.axon_base[c];
                for (a, (row, &n)) in t.rows.iter().zip(&host[base..base + t.rows.len()]).enumerate() {
                    synops[c] += u64::from(n) * u64::from(row.len);
                    for &(layer, syn) in &plan.axon_layers[base + a] {
                        synops[n_cores + layer as usize] += u64::from(n) * u64::from(syn);
                    }
                }
            }
        }
        counts.clear();
        counts.resize(n_cores, Counts::default());
        layer_counts.clear();
        layer_counts.resize(n_cores * n_layers, Counts::default());
        for (c, t) in tables.iter().enumerate() {
            let lc = l * n_cores + c;
            let core = &mut counts[c];
            for (s, seg) in t.segments.iter().enumerate() {
                let mut k = self.totals[l * plan.n_segs + plan.seg_base[c] + s];
                // The kernel counts active updates only: the rest of the segment's were inactive.
                k.cx_inactive = steps * (seg.end - seg.start) as u64 - k.cx_active;
                let base = l * plan.stride + plan.core_off[c];
                let counts = &spike_count[base + seg.start..base + seg.end];
                let cxs = counts.iter().zip(&t.fanout[seg.start..seg.end]);
                for &(index, column) in &plan.seg_synops[plan.seg_base[c] + s] {
                    let column = &plan.spike_synops[column as usize..column as usize + counts.len()];
                    let dot: u64 = counts.iter().zip(column).map(|(&n, &syn)| u64::from(n) * u64::from(syn)).sum();
                    synops[index as usize] += dot;
                }
                // (No branch on `n == 0`: it mispredicted, and adding 0 costs less.)
                for (&n, f) in cxs {
                    let n = u64::from(n);
                    k.spikes += n;
                    k.spike_msgs += n * u64::from(f.msgs);
                    k.hops_ew += n * u64::from(f.hops_ew);
                    k.hops_ns += n * u64::from(f.hops_ns);
                    k.chip_crossings += n * u64::from(f.chip_crossings);
                }
                core.add(&k);
                if let Some(layer) = seg.layer {
                    layer_counts[c * n_layers + layer].add(&k);
                }
            }
            core.add(&self.saturation[lc]);
            core.host_spikes = self.host_spikes[lc];
            for (layer, sat) in layer_counts[c * n_layers..(c + 1) * n_layers]
                .iter_mut()
                .zip(&self.saturation_layer[lc * n_layers..(lc + 1) * n_layers])
            {
                layer.add(sat);
            }
        }
        for (core, &n) in counts.iter_mut().zip(&synops[..n_cores]) {
            core.synops = n;
        }
        // A layer's synaptic operations go with the first core's counts of it (the results
        // sum every core's).
        for (layer, &n) in layer_counts[..n_layers].iter_mut().zip(&synops[n_cores..]) {
            layer.synops += n;
        }
        assemble_counters_into(
            program,
            tables,
            (0..n_cores).map(|c| (&counts[c], &layer_counts[c * n_layers..(c + 1) * n_layers], None)),
            steps,
            &mut inf.counters,
        );
        inf.action = action(&program.head, &inf.outputs);
        inf.step_log.n_cores = n_cores;
        // The lane's log becomes the result's, and the result's old buffer the lane's next
        // log (sized here, so that the step loop does not allocate): no copy. A buffer that
        // held this program's log keeps its stale records, which the next inference
        // overwrites whole.
        std::mem::swap(&mut inf.step_log.steps, &mut self.log[l]);
        let log = &mut self.log[l];
        if log.len() != self.log_len {
            log.clear();
            log.resize(self.log_len, CoreStep::default());
        }
        inf.step_log.truncated = false;
        inf.footprint = footprint;
    }

    /// `n` steps of lanes `0..k`, on the copy of the loop chosen at load.
    fn run(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        match self.isa {
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            // SAFETY: `Isa::Avx512` is chosen only when `is_x86_feature_detected!` said this CPU
            // has every feature `run_avx512` enables (`Isa::available`).
            Isa::Avx512 => unsafe { self.run_avx512(tables, k, n) },
            #[cfg(target_arch = "x86_64")]
            #[allow(unsafe_code)]
            // SAFETY: `Isa::Avx2` is chosen only when this CPU has AVX2, POPCNT, BMI1 and BMI2, all
            // `run_avx2` enables.
            Isa::Avx2 => unsafe { self.run_avx2(tables, k, n) },
            _ => self.run_portable(tables, k, n),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq,popcnt,bmi1,bmi2")]
    fn run_avx512(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        self.run_with::<16>(tables, k, n);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,popcnt,bmi1,bmi2")]
    fn run_avx2(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        self.run_with::<8>(tables, k, n);
    }

    fn run_portable(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        self.run_with::<0>(tables, k, n);
    }

    /// The step loop on the kernel of `VECTOR` compartments per vector (`kernel::Shape::update`):
    /// 16 (AVX-512) or 8 (AVX2), passed only by the copies compiled with those features, or 0
    /// for the portable kernel.
    #[inline(always)]
    fn run_with<const VECTOR: usize>(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        let host = self.io.first().is_some_and(Io::has_host_spikes);
        for _ in 0..n {
            if host {
                let Fast { io, plan, host, host_flag, .. } = self;
                for (l, io) in io.iter_mut().enumerate().take(k) {
                    for &(core_idx, axon) in io.host_step() {
                        let flag = &mut host_flag[l * plan.n_axons + plan.axon_base[core_idx] + axon as usize];
                        if !*flag {
                            *flag = true;
                            host[l].push((core_idx as u32, axon));
                        }
                    }
                }
            }
            self.update::<VECTOR>(tables, k);
            self.deliver(tables.len(), k);
            self.finish_step(tables.len(), k);
        }
    }

    /// The update phase of every core and lane `0..k`: each segment through its kernel, lane
    /// by lane inside one dispatch, its fire flags packed into bits, its counts into the
    /// lanes' totals and step records.
    #[inline(always)]
    fn update<const VECTOR: usize>(&mut self, tables: &[CoreTables], k: usize) {
        let plan = &*self.plan;
        let n_cores = tables.len();
        self.fired[..k * plan.words].fill(0);
        for (c, t) in tables.iter().enumerate() {
            let off = plan.core_off[c];
            // The core's fire words in a lane.
            let (w0, w1) = (off / 64, (off + t.n_cx()).div_ceil(64));
            let (active, spikes) = (&mut self.active[..k], &mut self.spikes[..k]);
            if t.segments.is_empty() {
                active.fill(0);
                spikes.fill(0);
            }
            for (s, (seg, shape)) in t.segments.iter().zip(&plan.shapes[c]).enumerate() {
                let n = plan.kernel_len[c][s][usize::from(VECTOR > 0)];
                // From the segment's first compartment on (the kernel reads its `n`, the AVX2
                // kernel's masked vector a few past).
                let p = plan.params[c].all();
                let p = p.range(seg.start..p.vth.len());
                let mut lanes = Lanes {
                    regs: Registers {
                        q: &mut self.q,
                        u: &mut self.u,
                        v: &mut self.v,
                        refc: &mut self.refc,
                        bias: &self.bias,
                        spike_count: &mut self.spike_count,
                    },
                    stride: plan.stride,
                    at: off + seg.start,
                    n,
                    fired: &mut self.fired,
                    word_stride: plan.words,
                    w0,
                    w1,
                    bit0: seg.start,
                    totals: &mut self.totals,
                    tot_stride: plan.n_segs,
                    tot_at: plan.seg_base[c] + s,
                    active,
                    spikes,
                    first: s == 0,
                };
                shape.update::<VECTOR>(t.vmin, t.vmax, p, &mut lanes, k, &mut self.flags);
            }
            // Each lane's record of the core, with its spikes (counted by the kernel); where
            // every compartment's spike sends the same, its messages and slowest route too
            // (the delivery phase records the other cores').
            let n_cx = t.n_cx() as u32;
            let (msgs, routes) = match plan.uniform_send[c] {
                Some(send) => (send.msgs, [None, (send.msgs > 0).then_some(send.worst)]),
                None => (0, [None, None]),
            };
            let at = self.t * n_cores + c;
            let lanes = self.log[..k].iter_mut().zip(&self.active[..k]).zip(&self.spikes[..k]);
            for ((log, &a), &spikes) in lanes {
                log[at] = CoreStep {
                    synops: 0,
                    cx_active: a,
                    cx_inactive: n_cx - a,
                    spikes,
                    msgs_out: spikes * msgs,
                    msgs_in: 0,
                    worst_route: routes[usize::from(spikes > 0)],
                };
            }
        }
    }

    /// The delivery phase: every fired compartment's rows added into its lane's `q`, source
    /// core by source core, projection by projection (the lanes inside each), and each core's
    /// spikes, messages and slowest route recorded.
    #[inline(always)]
    fn deliver(&mut self, n_cores: usize, k: usize) {
        let plan = &*self.plan;
        for c in 0..n_cores {
            let off = plan.core_off[c];
            let end = plan.core_off.get(c + 1).copied().unwrap_or(plan.stride);
            let (w0, w1) = (off / 64, end / 64);
            for p in &plan.projections[c] {
                let added = &mut self.added[..k];
                let words = Words { fired: &self.fired, stride: plan.words, w0, w1 };
                if p.sparse {
                    let d = Delivery { q: 0, w: p.w, len: p.len, dest: p.dest, sparse: true, shift: 0 };
                    for (l, n) in added.iter_mut().enumerate() {
                        let q = &mut self.q[l * plan.stride..];
                        *n = 0;
                        for _ in bits(words.lane(l), p.src_start as usize, p.src_end as usize) {
                            add_row(q, &plan.weights, &plan.targets, &d);
                            *n += 1;
                        }
                    }
                } else {
                    if p.narrow {
                        add_projection(&mut self.q, plan.stride, p, &plan.proj_mantissas, &words, added);
                    } else {
                        add_projection(&mut self.q, plan.stride, p, &plan.proj_weights, &words, added);
                    }
                }
                let at = self.t * n_cores + p.dest as usize;
                for (log, &n) in self.log.iter_mut().zip(added.iter()) {
                    let r = &mut log[at];
                    r.synops += n * p.len;
                    r.msgs_in += n;
                }
            }
            // The spikes, messages and slowest route of a core whose compartments send
            // differently (the update phase recorded the others').
            if plan.uniform_send[c].is_none() {
                let at = self.t * n_cores + c;
                for (log, fired) in self.log[..k].iter_mut().zip(self.fired.chunks_exact(plan.words)) {
                    let words = &fired[w0..w1];
                    let (mut spikes, mut msgs, mut worst) = (0u32, 0u32, None::<(u32, (u16, u16, u16))>);
                    for cx in bits(words, 0, words.len() * 64) {
                        let send = plan.send[off + cx];
                        spikes += 1;
                        msgs += send.msgs;
                        if send.msgs > 0 && worst.is_none_or(|(key, _)| send.key > key) {
                            worst = Some((send.key, send.worst));
                        }
                    }
                    let r = &mut log[at];
                    (r.spikes, r.msgs_out, r.worst_route) = (spikes, msgs, worst.map(|(_, route)| route));
                }
            }
        }
    }

    /// Host spikes delivered after the chip's own, then each core's step record logged.
    #[inline(always)]
    fn finish_step(&mut self, n_cores: usize, k: usize) {
        let plan = &*self.plan;
        for l in 0..k {
            let q = &mut self.q[l * plan.stride..(l + 1) * plan.stride];
            for &(c, axon) in &self.host[l] {
                let a = l * plan.n_axons + plan.axon_base[c as usize] + axon as usize;
                self.host_flag[a] = false;
                self.host_delivered[a] += 1;
                self.host_spikes[l * n_cores + c as usize] += 1;
                let d = &plan.axon_row[a - l * plan.n_axons];
                add_row(q, &plan.weights, &plan.targets, d);
                let r = &mut self.log[l][self.t * n_cores + c as usize];
                r.synops += d.len;
                r.msgs_in += 1;
            }
            self.host[l].clear();
        }
        self.t += 1;
    }
}

/// Groups one core's deliveries (`outs[cx]`, per compartment) into projections, appending
/// the dense ones' padded rows to `proj_weights` (wide) or `proj_mantissas` (narrow).
fn project(
    outs: &[Vec<Delivery>],
    weights: &[i32],
    proj_weights: &mut Vec<i32>,
    proj_mantissas: &mut Vec<i16>,
) -> Vec<Projection> {
    let mut out: Vec<Projection> = Vec::new();
    let most = outs.iter().map(Vec::len).max().unwrap_or(0);
    for j in 0..most {
        let mut open: Option<Projection> = None;
        let mut close = |p: Projection, out: &mut Vec<Projection>| {
            let mut p = p;
            if !p.sparse {
                let rows = || (p.src_start..p.src_end).map(|cx| outs[cx as usize][j]);
                let row = |d: Delivery| &weights[d.w as usize..(d.w + d.len) as usize];
                // Narrow: one shift, and every column's largest possible sum within `i16`
                // (the weights are exact multiples of 2^shift).
                let mut sums = vec![0i64; p.len as usize];
                for d in rows() {
                    for (sum, &x) in sums.iter_mut().zip(row(d)) {
                        *sum += i64::from(x >> p.shift).abs();
                    }
                }
                p.narrow = rows().all(|d| d.shift == p.shift) && sums.iter().all(|&s| s <= i64::from(i16::MAX));
                // Stored from the first compartment of the run's first fire word to the last of
                // its last, zero rows around the run, so that a fired row is found from its bit
                // in a word alone (`add_chunk`).
                let (pad_before, pad_after) =
                    ((p.src_start % 64) as usize, (p.src_end.next_multiple_of(64) - p.src_end) as usize);
                let width = p.width as usize;
                if p.narrow {
                    p.w = proj_mantissas.len() as u32;
                    proj_mantissas.resize(proj_mantissas.len() + pad_before * width, 0);
                    for d in rows() {
                        proj_mantissas.extend(row(d).iter().map(|&x| (x >> p.shift) as i16));
                        proj_mantissas.resize(proj_mantissas.len() + (p.width - p.len) as usize, 0);
                    }
                    proj_mantissas.resize(proj_mantissas.len() + pad_after * width, 0);
                } else {
                    p.w = proj_weights.len() as u32;
                    proj_weights.resize(proj_weights.len() + pad_before * width, 0);
                    for d in rows() {
                        proj_weights.extend_from_slice(row(d));
                        proj_weights.resize(proj_weights.len() + (p.width - p.len) as usize, 0);
                    }
                    proj_weights.resize(proj_weights.len() + pad_after * width, 0);
                }
            }
            out.push(p);
        };
        for (cx, ds) in outs.iter().enumerate() {
            let cx = cx as u32;
            let Some(d) = ds.get(j) else {
                if let Some(p) = open.take() {
                    close(p, &mut out);
                }
                continue;
            };
            if let Some(p) = &mut open
                && !d.sparse
                && !p.sparse
                && (p.dest, p.q, p.len, p.src_end) == (d.dest, d.q, d.len, cx)
            {
                p.src_end += 1;
                continue;
            }
            if let Some(p) = open.take() {
                close(p, &mut out);
            }
            let width = d.len.div_ceil(8) * 8;
            open = Some(Projection {
                src_start: cx,
                src_end: cx + 1,
                dest: d.dest,
                q: d.q,
                len: d.len,
                width,
                w: d.w,
                sparse: d.sparse,
                narrow: false,
                shift: d.shift,
            });
        }
        if let Some(p) = open.take() {
            close(p, &mut out);
        }
    }
    out
}

/// Word `w` of `words` with its bits outside `start..end` cleared (`start < end`).
#[inline(always)]
fn run_word(words: &[u64], w: usize, start: usize, end: usize) -> u64 {
    let mut m = words[w];
    if w == start / 64 {
        m &= u64::MAX << (start % 64);
    }
    if w == (end - 1) / 64 && !end.is_multiple_of(64) {
        m &= u64::MAX >> (64 - end % 64);
    }
    m
}

/// The set bits `start + i` of `words` with `start + i < end`, as `i`, in order.
struct Bits<'a> {
    words: &'a [u64],
    start: usize,
    end: usize,
    /// The word being scanned, its remaining bits, and the last word's index.
    w: usize,
    m: u64,
    last: usize,
}

#[inline(always)]
fn bits(words: &[u64], start: usize, end: usize) -> Bits<'_> {
    let (first, last) = (start / 64, end.saturating_sub(1) / 64);
    let (m, last) = if start < end { (run_word(words, first, start, end), last) } else { (0, first) };
    Bits { words, start, end, w: first, m, last }
}

impl Iterator for Bits<'_> {
    type Item = usize;

    #[inline(always)]
    fn next(&mut self) -> Option<usize> {
        while self.m == 0 {
            if self.w >= self.last {
                return None;
            }
            self.w += 1;
            self.m = run_word(self.words, self.w, self.start, self.end);
        }
        let bit = 64 * self.w + self.m.trailing_zeros() as usize;
        self.m &= self.m - 1;
        Some(bit - self.start)
    }
}

/// Every lane's fire words of one source core: lane `l`'s are
/// `fired[l * stride + w0..l * stride + w1]`.
struct Words<'a> {
    fired: &'a [u64],
    stride: usize,
    w0: usize,
    w1: usize,
}

impl Words<'_> {
    #[inline(always)]
    fn lane(&self, l: usize) -> &[u64] {
        &self.fired[l * self.stride + self.w0..l * self.stride + self.w1]
    }
}

/// Adds the rows of projection `p` whose source fired into `q` (lane `l`'s from
/// `l * stride`), for every lane of `added`, in chunks of at most 64 columns held in
/// registers across the rows; `added[l]` is how many rows lane `l` added.
#[inline(always)]
fn add_projection<T: Sum>(
    q: &mut [i32],
    stride: usize,
    p: &Projection,
    weights: &[T],
    words: &Words,
    added: &mut [u32],
) {
    let width = p.width as usize;
    let mut col = 0;
    while col < width {
        let rest = width - col;
        let step = if rest >= 64 {
            64
        } else if rest >= 32 {
            32
        } else if rest >= 16 {
            16
        } else {
            8
        };
        match step {
            64 => add_chunk::<T, 64>(q, stride, p, weights, words, col, added),
            32 => add_chunk::<T, 32>(q, stride, p, weights, words, col, added),
            16 => add_chunk::<T, 16>(q, stride, p, weights, words, col, added),
            _ => add_chunk::<T, 8>(q, stride, p, weights, words, col, added),
        }
        col += step;
    }
}

/// Columns `col..col + W` of [`add_projection`]. The run's rows are read as `W`-column
/// chunks (`as_chunks`), so that each fired row costs one bounds check: row `i`'s chunk is
/// `i * width / W` where `W` divides the width, and a slice of its own otherwise.
#[inline(always)]
fn add_chunk<T: Sum, const W: usize>(
    q: &mut [i32],
    stride: usize,
    p: &Projection,
    weights: &[T],
    words: &Words,
    col: usize,
    added: &mut [u32],
) {
    let width = p.width as usize;
    let base = p.w as usize + col;
    let (start, end) = (p.src_start as usize, p.src_end as usize);
    let (first, last) = (start / 64, (end - 1) / 64);
    // Rows from the run's first word on (`project` pads them): row `64 * (w - first) + b` is
    // the one of bit `b` of word `w`.
    let n_rows = 64 * (last - first + 1);
    let rows = &weights[base..base + (n_rows - 1) * width + W];
    let (chunks, _) = rows.as_chunks::<W>();
    let per_row = width / W;
    let aligned = width.is_multiple_of(W);
    // The run's bits in its first and last words (the same word, for a run within one).
    let (lo, hi) = (u64::MAX << (start % 64), u64::MAX >> ((64 - end % 64) % 64));
    for (l, n) in added.iter_mut().enumerate() {
        let q0 = l * stride + p.q as usize + col;
        let slot: &mut [i32; W] = (&mut q[q0..q0 + W]).try_into().expect("W columns");
        let mut acc = [T::default(); W];
        let fired = words.lane(l);
        // The run's fire bits, word by word (a plain loop rather than `bits`: the per-spike
        // work is a few instructions, so the iterator's own overhead showed).
        let mut count = 0;
        for (w, &word) in (first..).zip(&fired[first..=last]) {
            let mut m = word;
            if w == first {
                m &= lo;
            }
            if w == last {
                m &= hi;
            }
            count += m.count_ones();
            let from = 64 * (w - first);
            // A row of exactly one chunk is the common case: the word's 64 rows as an array,
            // indexed by the bit alone (no bounds check per row then). A row wider than one
            // chunk but narrower than two is not aligned to the chunks.
            let word_rows: Option<&[[T; W]; 64]> =
                if width == W { chunks[from..from + 64].try_into().ok() } else { None };
            while m != 0 {
                let bit = m.trailing_zeros() as usize;
                let i = from + bit;
                m &= m - 1;
                let row: &[T; W] = if let Some(word_rows) = word_rows {
                    &word_rows[bit & 63]
                } else if aligned {
                    &chunks[i * per_row]
                } else {
                    rows[i * width..i * width + W].try_into().expect("W weights")
                };
                for j in 0..W {
                    acc[j] = acc[j].add(row[j]);
                }
            }
        }
        for j in 0..W {
            slot[j] = slot[j].wrapping_add(acc[j].widen(p.shift));
        }
        // Every chunk of a projection adds the same rows: the count is the last chunk's.
        *n = count;
    }
}

/// What a dense projection's chunk sums in registers: the weights (`i32`, wrapping) or, for
/// a narrow projection, the mantissas (`i16`, whose sums cannot overflow there).
trait Sum: Copy + Default {
    fn add(self, other: Self) -> Self;
    /// The sum as it adds into `q`: a narrow projection's shifted by its `shift`, a wide
    /// one's as it is (its sums are of weights, shifted already).
    fn widen(self, shift: u32) -> i32;
}

impl Sum for i32 {
    #[inline(always)]
    fn add(self, other: i32) -> i32 {
        self.wrapping_add(other)
    }

    #[inline(always)]
    fn widen(self, _: u32) -> i32 {
        self
    }
}

impl Sum for i16 {
    #[inline(always)]
    fn add(self, other: i16) -> i16 {
        // (Cannot wrap: a projection is narrow only if no column's sum can leave `i16`.)
        self.wrapping_add(other)
    }

    #[inline(always)]
    fn widen(self, shift: u32) -> i32 {
        i32::from(self) << shift
    }
}

/// Plans one observation's input (`Io::plan`), compiled with AVX2 where the step loop runs
/// on it: the host affine input's sums then go four at a time (the same operations in the
/// same order, so the same biases).
fn plan(isa: Isa, io: &mut Io, observation: &[f32]) -> Result<(), SimError> {
    match isa {
        #[cfg(target_arch = "x86_64")]
        #[allow(unsafe_code)]
        // SAFETY: both ISAs are chosen only on CPUs with AVX2 (`Isa::available`).
        Isa::Avx2 | Isa::Avx512 => unsafe { plan_avx2(io, observation) },
        _ => io.plan(observation),
    }
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
fn plan_avx2(io: &mut Io, observation: &[f32]) -> Result<(), SimError> {
    io.plan(observation)
}

/// Stores `inf` as `out[i]` (`i` is at most `out.len()`).
fn put(out: &mut Vec<Inference>, i: usize, inf: Inference) {
    if i < out.len() {
        out[i] = inf;
    } else {
        out.push(inf);
    }
}

/// What output probe `kind` reads of lane `l`'s compartment `cx` of core `core_idx`.
fn probe(plan: &Plan, v: &[i32], spike_count: &[u32], kind: Probe, l: usize, core_idx: usize, cx: usize) -> i64 {
    let i = plan.at(l, core_idx, cx);
    match kind {
        Probe::Voltage => i64::from(v[i]),
        Probe::Spikes => i64::from(spike_count[i]),
    }
}

/// Adds one synapse row into a lane's `q` (wrapping, as the 32-bit register of the
/// reference's narrow `q` does; the order of adds does not change a wrapped sum).
#[inline(always)]
fn add_row(q: &mut [i32], weights: &[i32], targets: &[u32], d: &Delivery) {
    let (w, len) = (d.w as usize, d.len as usize);
    let ws = &weights[w..w + len];
    if d.sparse {
        for (&target, &x) in targets[w..w + len].iter().zip(ws) {
            let slot = &mut q[target as usize];
            *slot = slot.wrapping_add(x);
        }
    } else {
        // Equal-length slices indexed together: the add vectorizes (a zipped iterator
        // stayed scalar here).
        let q = &mut q[d.q as usize..d.q as usize + len];
        for i in 0..len {
            q[i] = q[i].wrapping_add(ws[i]);
        }
    }
}
