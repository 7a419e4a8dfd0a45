//! The chip simulator: per-core state as flat arrays, one time step as LOIHI.md §8 models
//! it, and the optional worker threads that step cores in parallel.
//!
//! A step has two phases. **Update:** every core updates all its compartments (LOIHI.md §4.2)
//! reading the synaptic input `q` accumulated for this step, and lists the compartments that
//! fired. **Delivery:** every fired compartment's output axons carry one spike message each to
//! an input axon, whose synapse list is added into the destination's `q` for the *next* step
//! (one step per hop, §4.6); host-injected spikes are delivered in the same phase, so they too
//! arrive one step after the step they were injected for. Only axons that carried a spike walk
//! their synapse lists, and dense rows are a contiguous vector add. Because `q` is an integer
//! sum, delivery order does not matter and threaded runs give bit-identical results.

use std::ops::Range;
use std::sync::{Arc, Barrier, RwLock};

use s2act_ir::program::{CompartmentRef, Program};

use crate::counters::{CoreCounts, CoreStep, Counters, Counts, LayerCounts, Overflows, StepLog};
use crate::error::SimError;
use crate::lif::{self, Q_BITS, U_BITS};
use crate::tables::{self, CoreTables, Row};

/// How the simulator runs.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct SimOptions {
    /// Worker threads that step cores in parallel; 1 (the default) runs on the calling
    /// thread. Results are bit-identical for every value. Threads pay off only for programs
    /// whose steps take tens of microseconds (hundreds of thousands of synaptic operations).
    pub threads: usize,
    /// Keep `u`, `v`, refractory counters and spikes in flight of the spiking layers (and the
    /// host spike encoder's accumulators) from one inference to the next instead of resetting
    /// them to zero (LOIHI.md §7.5); the readout restarts at every inference, so each window
    /// accumulates one decision. Off by default: every inference then starts from the same
    /// state, as one management write per compartment does on the chip.
    pub carry_state: bool,
}

impl Default for SimOptions {
    fn default() -> Self {
        SimOptions { threads: 1, carry_state: false }
    }
}

/// The synaptic input accumulators of one core. `i32` suffices unless one step's input to
/// some compartment can exceed it (decided at load from the weights and fan-in), and then
/// `i64` keeps every wrap of the 21-bit `q` register visible to the overflow counter.
#[derive(Debug, Clone)]
enum QBuf {
    Narrow(Vec<i32>),
    Wide(Vec<i64>),
}

/// An accumulator type for `q`.
trait Acc: Copy + Default {
    fn add_weight(self, mant: i16, shift: u32) -> Self;
    fn get(self) -> i64;
}

impl Acc for i32 {
    #[inline(always)]
    fn add_weight(self, mant: i16, shift: u32) -> i32 {
        // Exact: the load-time bound guarantees the true sum fits in i32.
        self.wrapping_add(i32::from(mant) << shift)
    }
    #[inline(always)]
    fn get(self) -> i64 {
        i64::from(self)
    }
}

impl Acc for i64 {
    #[inline(always)]
    fn add_weight(self, mant: i16, shift: u32) -> i64 {
        self + (i64::from(mant) << shift)
    }
    #[inline(always)]
    fn get(self) -> i64 {
        self
    }
}

/// The mutable state of one core.
#[derive(Debug, Clone)]
pub(crate) struct CoreState {
    pub u: Vec<i32>,
    pub v: Vec<i32>,
    q: QBuf,
    pub refc: Vec<u8>,
    pub bias: Vec<i32>,
    /// Spikes per compartment since the counters were reset.
    pub spike_count: Vec<u32>,
    /// Deliveries per input axon since the counters were reset.
    delivered: Vec<u32>,
    /// Host spikes waiting for the next delivery phase, and which axons already have one.
    host: Vec<u32>,
    host_flag: Vec<bool>,
    pub counts: Counts,
    /// Counts of this core's compartments per layer of the program (all layers, most zero).
    pub layer_counts: Vec<Counts>,
    /// The record of the step in progress.
    step: CoreStep,
    log: Vec<CoreStep>,
    log_truncated: bool,
}

impl CoreState {
    fn new(t: &CoreTables, n_layers: usize, log_capacity: usize) -> CoreState {
        let n = t.n_cx();
        CoreState {
            u: vec![0; n],
            v: vec![0; n],
            q: if t.wide_q { QBuf::Wide(vec![0; n]) } else { QBuf::Narrow(vec![0; n]) },
            refc: vec![0; n],
            bias: t.bias.clone(),
            spike_count: vec![0; n],
            delivered: vec![0; t.rows.len()],
            host: Vec::with_capacity(t.rows.len()),
            host_flag: vec![false; t.rows.len()],
            counts: Counts::default(),
            layer_counts: vec![Counts::default(); n_layers],
            step: CoreStep::default(),
            log: Vec::with_capacity(log_capacity),
            log_truncated: false,
        }
    }

    /// Zeroes `u`, `v`, `q` and the refractory counters of compartments `range` (a readout
    /// restarting while the layers feeding it keep their state).
    fn restart(&mut self, range: std::ops::Range<usize>) {
        self.u[range.clone()].fill(0);
        self.v[range.clone()].fill(0);
        match &mut self.q {
            QBuf::Narrow(q) => q[range.clone()].fill(0),
            QBuf::Wide(q) => q[range.clone()].fill(0),
        }
        self.refc[range].fill(0);
    }

    fn reset_state(&mut self, t: &CoreTables) {
        self.u.fill(0);
        self.v.fill(0);
        match &mut self.q {
            QBuf::Narrow(q) => q.fill(0),
            QBuf::Wide(q) => q.fill(0),
        }
        self.refc.fill(0);
        self.bias.copy_from_slice(&t.bias);
        for &axon in &self.host {
            self.host_flag[axon as usize] = false;
        }
        self.host.clear();
    }

    fn reset_counters(&mut self) {
        self.spike_count.fill(0);
        self.delivered.fill(0);
        self.counts = Counts::default();
        self.layer_counts.fill(Counts::default());
        self.log.clear();
        self.log_truncated = false;
    }
}

/// Counts of one run of compartments within one update phase.
#[derive(Default)]
pub(crate) struct SegmentStats {
    pub active: u32,
    /// Spikes fired (the batched kernels count them from their fire masks; the reference,
    /// spike by spike in `record_spike`).
    pub spikes: u32,
    msgs: u32,
    hops_ew: u32,
    hops_ns: u32,
    chip_crossings: u32,
    worst: Option<(u16, u16, u16)>,
    pub q_wrap: u32,
    pub u_wrap: u32,
    pub u2_wrap: u32,
    pub v_clip_max: u32,
    pub v_clip_min: u32,
}

impl SegmentStats {
    /// Adds `other`'s activity and overflow counts (a segment updated in two parts).
    pub fn add_activity(&mut self, other: &SegmentStats) {
        self.active += other.active;
        self.q_wrap += other.q_wrap;
        self.u_wrap += other.u_wrap;
        self.u2_wrap += other.u2_wrap;
        self.v_clip_max += other.v_clip_max;
        self.v_clip_min += other.v_clip_min;
    }

    /// Adds one spike of a compartment with fan-out `f`.
    #[inline(always)]
    pub fn record_spike(&mut self, f: &tables::Fanout) {
        self.spikes += 1;
        self.msgs += f.msgs;
        self.hops_ew += f.hops_ew;
        self.hops_ns += f.hops_ns;
        self.chip_crossings += f.chip_crossings;
        if f.msgs > 0 && self.worst.is_none_or(|w| tables::route_latency_key(f.worst) > tables::route_latency_key(w)) {
            self.worst = Some(f.worst);
        }
    }

    /// Closes the segment `seg`: its counts go into the core's and its layer's counts and
    /// into the step's record.
    pub fn close(
        &self,
        seg: &tables::Segment,
        counts: &mut Counts,
        layer_counts: &mut [Counts],
        record: &mut CoreStep,
    ) {
        let n = seg.end - seg.start;
        self.add_to(counts, n);
        if let Some(layer) = seg.layer {
            self.add_to(&mut layer_counts[layer], n);
        }
        record.cx_active += self.active;
        record.cx_inactive += n as u32 - self.active;
        record.spikes += self.spikes;
        record.msgs_out += self.msgs;
        if let Some(w) = self.worst
            && record.worst_route.is_none_or(|r| tables::route_latency_key(w) > tables::route_latency_key(r))
        {
            record.worst_route = Some(w);
        }
    }

    /// Adds the overflow counts into `o`.
    #[inline(always)]
    pub fn add_overflows_to(&self, o: &mut Overflows) {
        o.q_wrap += u64::from(self.q_wrap);
        o.u_wrap += u64::from(self.u_wrap);
        o.u2_wrap += u64::from(self.u2_wrap);
        o.v_clip_max += u64::from(self.v_clip_max);
        o.v_clip_min += u64::from(self.v_clip_min);
    }

    /// Adds these counts of a segment of `n_cx` compartments into `c` (its inactive updates
    /// are the rest of the segment).
    fn add_to(&self, c: &mut Counts, n_cx: usize) {
        c.cx_active += u64::from(self.active);
        c.cx_inactive += n_cx as u64 - u64::from(self.active);
        c.spikes += u64::from(self.spikes);
        c.spike_msgs += u64::from(self.msgs);
        c.hops_ew += u64::from(self.hops_ew);
        c.hops_ns += u64::from(self.hops_ns);
        c.chip_crossings += u64::from(self.chip_crossings);
        self.add_overflows_to(&mut c.overflows);
    }
}

/// The update phase of one core: LOIHI.md §4.2 for every compartment, in segment order.
fn update_core(t: &CoreTables, s: &mut CoreState, fired: &mut Vec<u16>) {
    fired.clear();
    let mut record = CoreStep::default();
    for seg in &t.segments {
        let mut st = SegmentStats::default();
        match &mut s.q {
            QBuf::Narrow(q) => update_range(
                t,
                seg.start..seg.end,
                q,
                &mut s.u,
                &mut s.v,
                &mut s.refc,
                &s.bias,
                &mut s.spike_count,
                &mut st,
                fired,
            ),
            QBuf::Wide(q) => update_range(
                t,
                seg.start..seg.end,
                q,
                &mut s.u,
                &mut s.v,
                &mut s.refc,
                &s.bias,
                &mut s.spike_count,
                &mut st,
                fired,
            ),
        }
        st.close(seg, &mut s.counts, &mut s.layer_counts, &mut record);
    }
    s.step = record;
}

/// The compartment update of LOIHI.md §4.2 over compartments `range` of one core.
#[allow(clippy::too_many_arguments)] // the state arrays are separate on purpose (struct of arrays)
#[inline(always)]
fn update_range<Q: Acc>(
    t: &CoreTables,
    range: Range<usize>,
    q: &mut [Q],
    u: &mut [i32],
    v: &mut [i32],
    refc: &mut [u8],
    bias: &[i32],
    spike_count: &mut [u32],
    st: &mut SegmentStats,
    fired: &mut Vec<u16>,
) {
    let (vmin, vmax) = (i64::from(t.vmin), i64::from(t.vmax));
    let start = range.start;
    let (q, u, v, refc, bias) = (
        &mut q[range.clone()],
        &mut u[range.clone()],
        &mut v[range.clone()],
        &mut refc[range.clone()],
        &bias[range.clone()],
    );
    let (r_u, r_v, vth, refract) =
        (&t.r_u[range.clone()], &t.r_v[range.clone()], &t.vth[range.clone()], &t.refract[range.clone()]);
    let n = q.len();
    let (u, v, refc, bias, r_u, r_v, vth, refract) =
        (&mut u[..n], &mut v[..n], &mut refc[..n], &bias[..n], &r_u[..n], &r_v[..n], &vth[..n], &refract[..n]);
    for i in 0..n {
        let q_raw = q[i].get();
        q[i] = Q::default();
        let q_in = lif::wrap_signed(q_raw, Q_BITS);
        st.q_wrap += u32::from(q_in != q_raw);
        let (u0, v0) = (i64::from(u[i]), i64::from(v[i]));
        let u_sum = lif::sdiv12(u0, i64::from(r_u[i])) + q_in;
        let u1 = lif::wrap_signed(u_sum, U_BITS);
        st.u_wrap += u32::from(u1 != u_sum);
        let u2_sum = u1 + i64::from(bias[i]);
        let u2 = lif::wrap_signed(u2_sum, U_BITS);
        st.u2_wrap += u32::from(u2 != u2_sum);
        let mut v1 = lif::sdiv12(v0, i64::from(r_v[i])) + u2;
        if v1 > vmax {
            v1 = vmax;
            st.v_clip_max += 1;
        } else if v1 < vmin {
            v1 = vmin;
            st.v_clip_min += u32::from(vmin < 0);
        }
        st.active += u32::from(q_raw != 0 || u0 != 0 || v0 != 0 || v1 != 0 || refc[i] != 0);
        if refc[i] > 0 {
            v1 = 0;
        }
        if v1 > i64::from(vth[i]) {
            v1 = 0;
            refc[i] = refract[i];
            fire(t, start + i, spike_count, st, fired);
        }
        refc[i] = refc[i].saturating_sub(1);
        u[i] = u1 as i32;
        v[i] = v1 as i32;
    }
}

/// Records a spike of compartment `cx`.
#[inline(always)]
fn fire(t: &CoreTables, cx: usize, spike_count: &mut [u32], st: &mut SegmentStats, fired: &mut Vec<u16>) {
    spike_count[cx] += 1;
    fired.push(cx as u16);
    st.record_spike(&t.fanout[cx]);
}

/// Delivers one spike to input axon `axon` of a core: its synapse row is added into `q`.
#[inline(always)]
fn deliver(t: &CoreTables, s: &mut CoreState, axon: u32) {
    let row = t.rows[axon as usize];
    s.delivered[axon as usize] += 1;
    s.counts.synops += u64::from(row.len);
    s.step.synops += row.len;
    s.step.msgs_in += 1;
    match &mut s.q {
        QBuf::Narrow(q) => add_row(q, row, &t.weights, &t.targets),
        QBuf::Wide(q) => add_row(q, row, &t.weights, &t.targets),
    }
}

#[inline(always)]
fn add_row<Q: Acc>(q: &mut [Q], row: Row, weights: &[i16], targets: &[u16]) {
    let (start, len) = (row.start as usize, row.len as usize);
    let w = &weights[start..start + len];
    if row.base == Row::SPARSE {
        for (&target, &m) in targets[start..start + len].iter().zip(w) {
            let slot = &mut q[usize::from(target)];
            *slot = slot.add_weight(m, row.shift);
        }
    } else {
        // The dense kernel: a contiguous add the compiler vectorizes.
        let base = row.base as usize;
        for (slot, &m) in q[base..base + len].iter_mut().zip(w) {
            *slot = slot.add_weight(m, row.shift);
        }
    }
}

/// The end of a core's delivery phase: host spikes, then the step's record.
fn finish_step(t: &CoreTables, s: &mut CoreState) {
    for i in 0..s.host.len() {
        let axon = s.host[i];
        s.host_flag[axon as usize] = false;
        deliver(t, s, axon);
    }
    s.counts.host_spikes += s.host.len() as u64;
    s.host.clear();
    if s.log.len() < s.log.capacity() {
        s.log.push(s.step);
    } else {
        s.log_truncated = true;
    }
}

/// Number of tiles and chips a program occupies.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize)]
pub struct Footprint {
    /// Chips on the board (all are powered, so static power counts them all).
    pub n_chips: u32,
    /// Chips holding at least one of the program's cores (more than one: every step ends
    /// with a barrier across chips).
    pub n_chips_used: u32,
    /// Tiles holding at least one of the program's cores.
    pub n_tiles: u32,
    /// Cores the program uses.
    pub n_cores: u32,
}

/// A bit-accurate simulator of one program on a Loihi 1 board.
///
/// Built from a validated [`Program`]; every index the program contains is then known to be
/// in range, so stepping never fails. See the [crate documentation](crate) for the model.
#[derive(Debug, Clone)]
pub struct Simulator {
    pub(crate) program: Program,
    pub(crate) options: SimOptions,
    /// Shared between clones (a clone is a second independent chip running the same program).
    pub(crate) tables: Arc<[CoreTables]>,
    pub(crate) states: Vec<CoreState>,
    /// Compartments that fired in the last update phase, per core.
    fired: Vec<Vec<u16>>,
    steps: u64,
    pub(crate) io: crate::infer::Io,
    footprint: Footprint,
}

impl Simulator {
    /// Builds a simulator with default options (single thread, state reset per inference).
    pub fn new(program: &Program) -> Result<Simulator, SimError> {
        Simulator::with_options(program, SimOptions::default())
    }

    /// Parses, validates and loads a program file's text.
    pub fn from_json(text: &str, options: SimOptions) -> Result<Simulator, SimError> {
        Simulator::with_options(&Program::from_json(text)?, options)
    }

    /// Builds a simulator. The program is validated first (every problem is reported).
    pub fn with_options(program: &Program, options: SimOptions) -> Result<Simulator, SimError> {
        program.validate()?;
        if options.threads == 0 {
            return Err(SimError::Option("threads must be at least 1".into()));
        }
        let cx_layers = tables::compartment_layers(program);
        let fan_in = tables::fan_in(program);
        let tables: Arc<[CoreTables]> = program
            .cores
            .iter()
            .enumerate()
            .map(|(i, core)| CoreTables::build(program, core, &cx_layers[i], &fan_in[i]))
            .collect();
        let log_capacity = program.timesteps as usize;
        let states = tables.iter().map(|t| CoreState::new(t, program.layers.len(), log_capacity)).collect();
        let fired = tables.iter().map(|t| Vec::with_capacity(t.n_cx())).collect();
        let mut tiles: Vec<(u32, u32)> = program.cores.iter().map(|c| (c.location.tile_x, c.location.tile_y)).collect();
        tiles.sort_unstable();
        tiles.dedup();
        let mut chips: Vec<u32> = program.cores.iter().map(|c| c.location.chip).collect();
        chips.sort_unstable();
        chips.dedup();
        let footprint = Footprint {
            n_chips: program.board.n_chips(),
            n_chips_used: chips.len() as u32,
            n_tiles: tiles.len() as u32,
            n_cores: program.cores.len() as u32,
        };
        Ok(Simulator {
            io: crate::infer::Io::resolve(program),
            program: program.clone(),
            options,
            tables,
            states,
            fired,
            steps: 0,
            footprint,
        })
    }

    /// The program being simulated.
    pub fn program(&self) -> &Program {
        &self.program
    }

    /// The options in force.
    pub fn options(&self) -> SimOptions {
        self.options
    }

    /// Changes the options (threads, state carry-over) without reloading.
    pub fn set_options(&mut self, options: SimOptions) -> Result<(), SimError> {
        if options.threads == 0 {
            return Err(SimError::Option("threads must be at least 1".into()));
        }
        self.options = options;
        Ok(())
    }

    /// Chips, tiles and cores the program occupies.
    pub fn footprint(&self) -> Footprint {
        self.footprint
    }

    /// Resets `u`, `v`, `q`, refractory counters and spikes in flight to zero, restores
    /// every bias to the program's value (the management writes of LOIHI.md §7.5) and
    /// restarts the host spike encoder. Counters are kept; see [`Simulator::reset_counters`].
    pub fn reset(&mut self) {
        for (s, t) in self.states.iter_mut().zip(self.tables.iter()) {
            s.reset_state(t);
        }
        self.io.reset_host_encoder();
        for f in &mut self.fired {
            f.clear();
        }
    }

    /// Restarts the readout layers' compartments (`u`, `v`, `q`, refractory counters) and
    /// nothing else: with [`SimOptions::carry_state`] each decision's window then accumulates
    /// from zero while the hidden layers keep their state.
    pub fn restart_readouts(&mut self) {
        for l in 0..self.program.layers.len() {
            if self.program.layers[l].role != "readout" {
                continue;
            }
            for p in 0..self.program.layers[l].parts.len() {
                let part = &self.program.layers[l].parts[p];
                let (first, len) = (usize::from(part.first_compartment), usize::from(part.len));
                let core_idx = self.core_index(part.core).expect("a validated program's part names a used core");
                self.states[core_idx].restart(first..first + len);
            }
        }
    }

    /// Zeroes every counter, spike count and the step log.
    pub fn reset_counters(&mut self) {
        for s in &mut self.states {
            s.reset_counters();
        }
        self.steps = 0;
    }

    /// Makes room in the step log for `n_steps` steps (an allocation, so call it before
    /// stepping). The log holds one inference's `timesteps` by default; steps beyond its
    /// capacity are counted but not logged, and the log is marked truncated.
    pub fn reserve_step_log(&mut self, n_steps: usize) {
        for s in &mut self.states {
            let len = s.log.len();
            s.log.reserve(n_steps.saturating_sub(len));
        }
    }

    /// Steps simulated since the counters were reset.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Queues a host spike into input axon `axon` of core `core` for the step about to run:
    /// like a spike fired in that step, it reaches the axon's synapses one step later (LOIHI.md
    /// §4.6). Injecting the same axon twice before one step delivers it once.
    pub fn inject_spike(&mut self, core: u32, axon: u32) -> Result<(), SimError> {
        let core_idx = self.core_index(core)?;
        let s = &mut self.states[core_idx];
        let n_axons = s.host_flag.len();
        let flag = s.host_flag.get_mut(axon as usize).ok_or(SimError::NoSuchTarget {
            what: "input axon",
            core,
            index: axon as usize,
            count: n_axons,
        })?;
        if !*flag {
            *flag = true;
            s.host.push(axon);
        }
        Ok(())
    }

    /// Queues a host spike by core index (into the program's core list) and axon, both
    /// already validated (the input ports' resolved targets).
    pub(crate) fn inject_at(&mut self, core_idx: usize, axon: u32) {
        let s = &mut self.states[core_idx];
        let flag = &mut s.host_flag[axon as usize];
        if !*flag {
            *flag = true;
            s.host.push(axon);
        }
    }

    /// Runs one time step on the calling thread.
    pub fn step(&mut self) {
        for ((t, s), f) in self.tables.iter().zip(&mut self.states).zip(&mut self.fired) {
            update_core(t, s, f);
        }
        for (src, fired) in self.fired.iter().enumerate() {
            let t = &self.tables[src];
            for &cx in fired {
                for d in t.outs_of(usize::from(cx)) {
                    deliver(&self.tables[d.core as usize], &mut self.states[d.core as usize], d.axon);
                }
            }
        }
        for (t, s) in self.tables.iter().zip(&mut self.states) {
            finish_step(t, s);
        }
        self.steps += 1;
    }

    /// Runs `n_steps` steps, on worker threads if [`SimOptions::threads`] asks for them.
    pub fn run(&mut self, n_steps: u32) {
        let workers = self.options.threads.min(self.tables.len());
        if workers <= 1 || n_steps == 0 {
            for _ in 0..n_steps {
                self.step();
            }
        } else {
            self.run_threaded(n_steps, workers);
        }
    }

    fn run_threaded(&mut self, n_steps: u32, workers: usize) {
        let ranges = balance(&self.tables, workers);
        let fired: Vec<RwLock<Vec<u16>>> = self.fired.drain(..).map(RwLock::new).collect();
        let barrier = Barrier::new(ranges.len());
        let tables = &self.tables[..];
        let mut chunks = Vec::with_capacity(ranges.len());
        let mut rest: &mut [CoreState] = &mut self.states;
        for range in ranges {
            let (head, tail) = rest.split_at_mut(range.len());
            chunks.push((range, head));
            rest = tail;
        }
        std::thread::scope(|scope| {
            let (fired, barrier) = (&fired, &barrier);
            let mut chunks = chunks.into_iter();
            let (first_range, first_states) = chunks.next().expect("at least one worker");
            for (range, states) in chunks {
                scope.spawn(move || worker(tables, range, states, fired, barrier, n_steps));
            }
            worker(tables, first_range, first_states, fired, barrier, n_steps);
        });
        self.fired = fired.into_iter().map(|f| f.into_inner().unwrap_or_else(|e| e.into_inner())).collect();
        self.steps += u64::from(n_steps);
    }

    /// Index of core `id` in the program's core list.
    pub(crate) fn core_index(&self, id: u32) -> Result<usize, SimError> {
        self.program.cores.binary_search_by_key(&id, |c| c.id).map_err(|_| SimError::NoSuchCore(id))
    }

    fn locate(&self, r: CompartmentRef) -> Result<(usize, usize), SimError> {
        locate(&self.program, &self.tables, r)
    }

    /// The current `u` of a compartment after the last step.
    pub fn current(&self, r: CompartmentRef) -> Result<i32, SimError> {
        let (c, i) = self.locate(r)?;
        Ok(self.states[c].u[i])
    }

    /// The voltage `v` of a compartment after the last step (0 while refractory and right
    /// after a spike, as emulators report it; the chip's register holds the refractory
    /// counter then, LOIHI.md §4.6).
    pub fn voltage(&self, r: CompartmentRef) -> Result<i32, SimError> {
        let (c, i) = self.locate(r)?;
        Ok(self.states[c].v[i])
    }

    /// The bias a compartment currently has (after any host writes).
    pub fn bias(&self, r: CompartmentRef) -> Result<i32, SimError> {
        let (c, i) = self.locate(r)?;
        Ok(self.states[c].bias[i])
    }

    /// Writes a compartment's bias as `mant << exp`, a management write between steps.
    pub fn set_bias(&mut self, r: CompartmentRef, mant: i32, exp: u8) -> Result<(), SimError> {
        if !(-4096..=4095).contains(&mant) || exp > lif::BIAS_EXP_MAX {
            return Err(SimError::Option(format!(
                "bias {mant} << {exp} is outside the 13-bit mantissa / 0..=7 exponent"
            )));
        }
        let (c, i) = self.locate(r)?;
        self.states[c].bias[i] = lif::bias(mant, exp);
        Ok(())
    }

    /// Spikes of a compartment since the counters were reset.
    pub fn spike_count(&self, r: CompartmentRef) -> Result<u32, SimError> {
        let (c, i) = self.locate(r)?;
        Ok(self.states[c].spike_count[i])
    }

    /// The compartments that fired in the last step, core by core.
    pub fn fired(&self) -> impl Iterator<Item = CompartmentRef> + '_ {
        self.fired
            .iter()
            .zip(self.tables.iter())
            .flat_map(|(f, t)| f.iter().map(|&cx| CompartmentRef { core: t.id, compartment: cx }))
    }

    /// Spikes per neuron of layer `layer` (an index into `program.layers`), in neuron order,
    /// since the counters were reset.
    pub fn layer_spike_counts(&self, layer: usize) -> Vec<u32> {
        layer_spike_counts(&self.program, layer, |c| &self.states[c].spike_count)
    }

    /// The index of the layer called `name`.
    pub fn layer_index(&self, name: &str) -> Result<usize, SimError> {
        self.program.layers.iter().position(|l| l.name == name).ok_or_else(|| SimError::NoSuchLayer {
            name: name.into(),
            known: self.program.layers.iter().map(|l| l.name.as_str()).collect::<Vec<_>>().join(", "),
        })
    }

    /// The counts since the last counter reset.
    pub fn counters(&self) -> Counters {
        assemble_counters(
            &self.program,
            &self.tables,
            self.states.iter().map(|s| (&s.counts, &s.layer_counts[..], Some(&s.delivered[..]))),
            self.steps,
        )
    }

    /// The per-step, per-core log since the counters were reset.
    pub fn step_log(&self) -> StepLog {
        let n_cores = self.states.len();
        let n_steps = self.states.iter().map(|s| s.log.len()).min().unwrap_or(0);
        let mut steps = Vec::with_capacity(n_steps * n_cores);
        for t in 0..n_steps {
            steps.extend(self.states.iter().map(|s| s.log[t]));
        }
        StepLog { n_cores, steps, truncated: self.states.iter().any(|s| s.log_truncated) }
    }

    /// Adds host bias saturation events to the counts of the compartment's core and layer.
    pub(crate) fn count_bias_saturation(&mut self, core_idx: usize, cx: usize) {
        let s = &mut self.states[core_idx];
        count_bias_saturation(&self.tables[core_idx], cx, &mut s.counts, &mut s.layer_counts);
    }

    /// Writes a bias directly by core index (no checks: callers resolved the target).
    pub(crate) fn write_bias(&mut self, core_idx: usize, cx: usize, value: i32) {
        self.states[core_idx].bias[cx] = value;
    }

    /// `v` by core index.
    pub(crate) fn v_at(&self, core_idx: usize, cx: usize) -> i32 {
        self.states[core_idx].v[cx]
    }
}

/// Where compartment `r` is: its core's index in the program's core list and its index
/// there, checked against the core's size.
pub(crate) fn locate(program: &Program, tables: &[CoreTables], r: CompartmentRef) -> Result<(usize, usize), SimError> {
    let core_idx = program.cores.binary_search_by_key(&r.core, |c| c.id).map_err(|_| SimError::NoSuchCore(r.core))?;
    let n = tables[core_idx].n_cx();
    let cx = usize::from(r.compartment);
    if cx >= n {
        return Err(SimError::NoSuchTarget { what: "compartment", core: r.core, index: cx, count: n });
    }
    Ok((core_idx, cx))
}

/// Spikes per neuron of layer `layer` (an index into `program.layers`), in neuron order, from
/// each core's spike counts as `counts_of(core index)` gives them.
pub(crate) fn layer_spike_counts<'a>(
    program: &Program,
    layer: usize,
    counts_of: impl Fn(usize) -> &'a [u32],
) -> Vec<u32> {
    let mut out = Vec::new();
    if let Some(l) = program.layers.get(layer) {
        for part in &l.parts {
            let Ok(c) = program.cores.binary_search_by_key(&part.core, |c| c.id) else { continue };
            let first = usize::from(part.first_compartment);
            out.extend_from_slice(&counts_of(c)[first..first + usize::from(part.len)]);
        }
    }
    out
}

/// Adds one host bias saturation event of compartment `cx` to its core's and its layer's
/// counts.
pub(crate) fn count_bias_saturation(t: &CoreTables, cx: usize, counts: &mut Counts, layer_counts: &mut [Counts]) {
    counts.overflows.bias_saturation += 1;
    if let Some(seg) = t.segments.iter().find(|seg| seg.start <= cx && cx < seg.end)
        && let Some(layer) = seg.layer
    {
        layer_counts[layer].overflows.bias_saturation += 1;
    }
}

/// The counters of a run from each core's counts, per-layer counts and deliveries per input
/// axon (synaptic operations are attributed to layers from the deliveries; without them, the
/// per-layer counts must hold their synaptic operations already).
pub(crate) fn assemble_counters<'a>(
    program: &Program,
    tables: &[CoreTables],
    cores: impl Iterator<Item = (&'a Counts, &'a [Counts], Option<&'a [u32]>)>,
    steps: u64,
) -> Counters {
    let mut out = Counters::default();
    assemble_counters_into(program, tables, cores, steps, &mut out);
    out
}

/// [`assemble_counters`] into `out`, reusing its vectors (and its layer names where they
/// already match).
pub(crate) fn assemble_counters_into<'a>(
    program: &Program,
    tables: &[CoreTables],
    cores: impl Iterator<Item = (&'a Counts, &'a [Counts], Option<&'a [u32]>)>,
    steps: u64,
    out: &mut Counters,
) {
    out.steps = steps;
    out.total = Counts::default();
    out.per_core.clear();
    let named = out.per_layer.len() == program.layers.len()
        && out.per_layer.iter().zip(&program.layers).all(|(l, p)| l.layer == p.name);
    if !named {
        out.per_layer.clear();
        out.per_layer
            .extend(program.layers.iter().map(|l| LayerCounts { layer: l.name.clone(), counts: Counts::default() }));
    }
    out.per_layer.iter_mut().for_each(|l| l.counts = Counts::default());
    for ((counts, layer_counts, delivered), t) in cores.zip(tables) {
        out.total.add(counts);
        out.per_core.push(CoreCounts { core: t.id, counts: *counts });
        for (layer, c) in out.per_layer.iter_mut().zip(layer_counts) {
            layer.counts.add(c);
        }
        // Without the deliveries per axon, the layers' counts hold their synaptic
        // operations already.
        if let Some(delivered) = delivered {
            for &(axon, layer, n) in &t.axon_layers {
                out.per_layer[layer].counts.synops += u64::from(delivered[axon as usize]) * u64::from(n);
            }
        }
    }
}

/// One worker of a threaded run: it owns the cores `range` (their state is `states`).
fn worker(
    tables: &[CoreTables],
    range: Range<usize>,
    states: &mut [CoreState],
    fired: &[RwLock<Vec<u16>>],
    barrier: &Barrier,
    n_steps: u32,
) {
    for _ in 0..n_steps {
        for (i, s) in states.iter_mut().enumerate() {
            let c = range.start + i;
            let mut f = fired[c].write().unwrap_or_else(|e| e.into_inner());
            update_core(&tables[c], s, &mut f);
        }
        barrier.wait();
        // Pull: scan every core's spikes, deliver those bound for the cores this worker owns.
        for (src, lock) in fired.iter().enumerate() {
            let f = lock.read().unwrap_or_else(|e| e.into_inner());
            let t = &tables[src];
            for &cx in f.iter() {
                for d in t.outs_of(usize::from(cx)) {
                    let dest = d.core as usize;
                    if range.contains(&dest) {
                        deliver(&tables[dest], &mut states[dest - range.start], d.axon);
                    }
                }
            }
        }
        for (i, s) in states.iter_mut().enumerate() {
            finish_step(&tables[range.start + i], s);
        }
        barrier.wait();
    }
}

/// Splits the cores into `workers` contiguous ranges of about equal work (compartments plus
/// synapses).
fn balance(tables: &[CoreTables], workers: usize) -> Vec<Range<usize>> {
    let work: Vec<u64> = tables.iter().map(|t| t.n_cx() as u64 + t.weights.len() as u64 / 8 + 1).collect();
    let total: u64 = work.iter().sum();
    let mut ranges = Vec::with_capacity(workers);
    let (mut start, mut acc) = (0, 0u64);
    for (i, w) in work.iter().enumerate() {
        acc += w;
        let remaining_cores = tables.len() - i - 1;
        let remaining_workers = workers - ranges.len() - 1;
        let due = acc * workers as u64 >= total * (ranges.len() as u64 + 1);
        if remaining_workers > 0 && (due || remaining_cores == remaining_workers) {
            ranges.push(start..i + 1);
            start = i + 1;
        }
    }
    ranges.push(start..tables.len());
    ranges.retain(|r| !r.is_empty());
    ranges
}
