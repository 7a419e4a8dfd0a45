//! The batched simulator: many independent inferences of one program advanced together,
//! each lane bit-exact against [`Simulator::infer`].
//!
//! [`BatchSimulator`] holds `lanes` copies of the chip's state. Every step updates core by
//! core, and within a core lane by lane, so a core's tables (parameters, synapse rows) are
//! read once per step for all lanes while they are in cache; that is what batching buys on
//! programs whose weights do not fit in L1 (the 1024-wide MLP's cores hold 130–260 KB each).
//!
//! **Layout.** Each core's state is one array per register (`u`, `v`, `q`, refractory
//! counter, bias) holding the lanes one after another, each lane's block padded to a
//! 64-byte multiple. SIMD runs across a lane's compartments, not across lanes: spikes are
//! sparse (about one compartment in ten fires per step), so delivery must stay one
//! contiguous vector add of a synapse row into one lane's `q`. Interleaving lanes (`q[cx][lane]`)
//! would make every delivered row a strided scalar scatter, or, with masks, an add over all
//! lanes where one fired: at the bench actor's activity that costs about six times the
//! contiguous add, and the compartment update is equally vectorizable either way.
//!
//! **Kernel.** The compartment update is the reference's (`sim::update_range`, LOIHI.md
//! §4.2) rewritten branch-free in 32-bit integers so that it vectorizes: the decay multiply
//! `sign(x) · ((|x| · r) >> 12)` splits `|x|` at bit 12 (`(hi · r) + ((lo · r) >> 12)`, both
//! products below 2^24), which is exact for the 24-bit registers; wraps are shifts; every
//! overflow counter is a vector sum. Weights are stored pre-shifted as `i32`. On x86-64 the
//! step loop is compiled three times, for the baseline target, AVX2 and AVX-512, and the best
//! copy the CPU runs is chosen at load ([`BatchSimulator::set_kernel`] picks another). A program whose synaptic input could exceed 32 bits
//! in one step (the reference then keeps `q` in 64 bits) runs each lane on a reference
//! [`Simulator`] instead, with the same results.
//!
//! **Scope.** Every inference starts from zero state (the default of [`SimOptions`]); state
//! carried from one inference to the next stays with [`Simulator`]. Results, counters and
//! step logs equal the reference's; the tests in `tests/tests/runtime_batch.rs` check that on
//! random, stress, rate-input and host-spike programs.
//!
//! [`SimOptions`]: crate::SimOptions

use std::sync::Arc;

use s2act_ir::program::{CompartmentRef, Program};

use crate::counters::{CoreStep, Counts, StepLog};
use crate::error::SimError;
use crate::infer::{Inference, Io, Probe, action};
use crate::sim::{
    Footprint, SegmentStats, Simulator, assemble_counters, count_bias_saturation, layer_spike_counts, locate,
};
use crate::tables::{CoreTables, Row};

/// Lane blocks are padded to this many `i32` (64 bytes: no two lanes share a cache line).
const PAD: usize = 16;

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

/// One core's tables widened for the kernel (narrow integer types keep LLVM from
/// vectorizing the loop).
#[derive(Debug)]
struct Wide {
    /// Synapse weights as delivered (mantissa shifted into place).
    weights: Vec<i32>,
    /// Refractory delays.
    refract: Vec<i32>,
    /// Per segment of the core's tables: how its current and voltage decay, so that the
    /// kernel can skip the multiplies of a decay that keeps or drops everything.
    decays: Vec<(DecayKind, DecayKind)>,
}

#[derive(Debug, Clone)]
struct Fast {
    /// Per core: what the 32-bit kernel reads beyond the reference's tables.
    wide: Arc<[Wide]>,
    cores: Vec<CoreLanes>,
    /// Per core, per lane: compartments fired in the last update phase.
    fired: Vec<Vec<Vec<u16>>>,
    /// Per lane: input ports, host spike encoder, output probes.
    io: Vec<Io>,
    /// Which copy of the step loop runs (the best this CPU has, chosen at load).
    isa: Isa,
}

/// The state of one core for every lane: lane `l`'s compartment `i` is at `l * stride + i`.
#[derive(Debug, Clone)]
struct CoreLanes {
    stride: usize,
    n_axons: usize,
    u: Vec<i32>,
    v: Vec<i32>,
    q: Vec<i32>,
    refc: Vec<i32>,
    bias: Vec<i32>,
    spike_count: Vec<u32>,
    /// Deliveries per input axon, lane-major (`l * n_axons + axon`).
    delivered: Vec<u32>,
    /// Per lane: host spikes waiting for the delivery phase; flags lane-major like `delivered`.
    host: Vec<Vec<u32>>,
    host_flag: Vec<bool>,
    counts: Vec<Counts>,
    /// Lane-major: `l * n_layers + layer`.
    layer_counts: Vec<Counts>,
    n_layers: usize,
    step: Vec<CoreStep>,
    log: Vec<Vec<CoreStep>>,
    /// Fire flags of one segment (scratch; `i32` so the kernel vectorizes).
    spiked: Vec<i32>,
}

impl CoreLanes {
    fn new(t: &CoreTables, lanes: usize, n_layers: usize, timesteps: usize) -> CoreLanes {
        let stride = t.n_cx().div_ceil(PAD) * PAD;
        let n_axons = t.rows.len();
        let mut bias = vec![0; lanes * stride];
        for l in 0..lanes {
            bias[l * stride..l * stride + t.n_cx()].copy_from_slice(&t.bias);
        }
        CoreLanes {
            stride,
            n_axons,
            u: vec![0; lanes * stride],
            v: vec![0; lanes * stride],
            q: vec![0; lanes * stride],
            refc: vec![0; lanes * stride],
            bias,
            spike_count: vec![0; lanes * stride],
            delivered: vec![0; lanes * n_axons],
            host: (0..lanes).map(|_| Vec::with_capacity(n_axons)).collect(),
            host_flag: vec![false; lanes * n_axons],
            counts: vec![Counts::default(); lanes],
            layer_counts: vec![Counts::default(); lanes * n_layers],
            n_layers,
            step: vec![CoreStep::default(); lanes],
            log: (0..lanes).map(|_| Vec::with_capacity(timesteps)).collect(),
            spiked: vec![0; t.n_cx()],
        }
    }

    /// What output probe `kind` reads of lane `l`'s compartment `cx`.
    fn probe(&self, kind: Probe, l: usize, cx: usize) -> i64 {
        match kind {
            Probe::Voltage => i64::from(self.v[l * self.stride + cx]),
            Probe::Spikes => i64::from(self.spike_count[l * self.stride + cx]),
        }
    }

    /// Lane `l`'s compartments.
    fn lane(&self, l: usize) -> std::ops::Range<usize> {
        l * self.stride..(l + 1) * self.stride
    }

    /// Zero state, the program's biases and zeroed counters for lane `l`.
    fn reset_lane(&mut self, t: &CoreTables, l: usize) {
        let r = self.lane(l);
        self.u[r.clone()].fill(0);
        self.v[r.clone()].fill(0);
        self.q[r.clone()].fill(0);
        self.refc[r.clone()].fill(0);
        self.spike_count[r.clone()].fill(0);
        self.bias[r.start..r.start + t.n_cx()].copy_from_slice(&t.bias);
        self.delivered[l * self.n_axons..(l + 1) * self.n_axons].fill(0);
        for &axon in &self.host[l] {
            self.host_flag[l * self.n_axons + axon as usize] = false;
        }
        self.host[l].clear();
        self.counts[l] = Counts::default();
        self.layer_counts[l * self.n_layers..(l + 1) * self.n_layers].fill(Counts::default());
        self.log[l].clear();
    }

    fn inject(&mut self, l: usize, axon: u32) {
        let flag = &mut self.host_flag[l * self.n_axons + axon as usize];
        if !*flag {
            *flag = true;
            self.host[l].push(axon);
        }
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
            let wide: Arc<[Wide]> = tables
                .iter()
                .map(|t| Wide {
                    weights: shifted_weights(t),
                    refract: t.refract.iter().map(|&r| i32::from(r)).collect(),
                    decays: t
                        .segments
                        .iter()
                        .map(|s| (DecayKind::of(&t.r_u[s.start..s.end]), DecayKind::of(&t.r_v[s.start..s.end])))
                        .collect(),
                })
                .collect();
            let n_layers = program.layers.len();
            let timesteps = program.timesteps as usize;
            Engine::Fast(Fast {
                wide,
                cores: tables.iter().map(|t| CoreLanes::new(t, lanes, n_layers, timesteps)).collect(),
                fired: tables.iter().map(|t| (0..lanes).map(|_| Vec::with_capacity(t.n_cx())).collect()).collect(),
                io: vec![template.io.clone(); lanes],
                isa: Isa::detect(),
            })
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

    /// How the lanes run: `"avx512"`, `"avx2"` or `"portable"` for the vectorized kernel (the
    /// best copy this CPU runs), `"reference"` when the program needs 64-bit synaptic input.
    pub fn kernel(&self) -> &'static str {
        match &self.engine {
            Engine::Fast(f) => f.isa.name(),
            Engine::Reference(_) => "reference",
        }
    }

    /// Every vectorized kernel this CPU can run, best first (for tests and benchmarks that
    /// compare them; the same source compiled for different instruction sets).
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

    /// Runs one inference per observation, `lanes` at a time, each from zero state: the
    /// results equal [`Simulator::infer`]'s on each observation, in order. Every observation
    /// is checked before its group runs; the first bad one stops the batch with an error
    /// naming its position (the groups before it have run).
    pub fn infer_batch<O: AsRef<[f32]>>(&mut self, observations: &[O]) -> Result<Vec<Inference>, SimError> {
        let mut out = Vec::with_capacity(observations.len());
        for (g, group) in observations.chunks(self.lanes).enumerate() {
            let first = g * self.lanes;
            match &mut self.engine {
                Engine::Reference(sims) => {
                    for (i, (sim, o)) in sims.iter_mut().zip(group).enumerate() {
                        out.push(
                            sim.infer(o.as_ref())
                                .map_err(|e| SimError::InBatch { index: first + i, source: Box::new(e) })?,
                        );
                    }
                }
                Engine::Fast(fast) => {
                    for (i, (io, o)) in fast.io.iter_mut().zip(group).enumerate() {
                        io.plan(o.as_ref()).map_err(|e| SimError::InBatch { index: first + i, source: Box::new(e) })?;
                    }
                    fast.infer_group(&self.program, &self.tables, group.len());
                    out.extend((0..group.len()).map(|l| fast.finish(&self.program, &self.tables, self.footprint, l)));
                }
            }
        }
        Ok(out)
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
        fast: impl Fn(&CoreLanes, usize) -> T,
        reference: impl Fn(&Simulator, CompartmentRef) -> Result<T, SimError>,
    ) -> Result<T, SimError> {
        self.check_lane(lane)?;
        let (core_idx, cx) = locate(&self.program, &self.tables, r)?;
        match &self.engine {
            Engine::Fast(f) => {
                let c = &f.cores[core_idx];
                Ok(fast(c, lane * c.stride + cx))
            }
            Engine::Reference(sims) => reference(&sims[lane], r),
        }
    }

    /// The current `u` of a compartment of lane `lane` at the end of its last inference.
    pub fn current(&self, lane: usize, r: CompartmentRef) -> Result<i32, SimError> {
        self.read(lane, r, |c, i| c.u[i], Simulator::current)
    }

    /// The voltage `v` of a compartment of lane `lane` at the end of its last inference.
    pub fn voltage(&self, lane: usize, r: CompartmentRef) -> Result<i32, SimError> {
        self.read(lane, r, |c, i| c.v[i], Simulator::voltage)
    }

    /// Spikes per neuron of layer `layer` (an index into `program.layers`, in neuron order) in
    /// lane `lane`'s last inference: what [`Simulator::layer_spike_counts`] gives after the
    /// same inference.
    pub fn layer_spike_counts(&self, lane: usize, layer: usize) -> Result<Vec<u32>, SimError> {
        self.check_lane(lane)?;
        Ok(match &self.engine {
            Engine::Reference(sims) => sims[lane].layer_spike_counts(layer),
            Engine::Fast(f) => layer_spike_counts(&self.program, layer, |c| {
                let core = &f.cores[c];
                &core.spike_count[core.lane(lane)]
            }),
        })
    }

    /// Spikes of a compartment of lane `lane` in its last inference.
    pub fn spike_count(&self, lane: usize, r: CompartmentRef) -> Result<u32, SimError> {
        self.read(lane, r, |c, i| c.spike_count[i], Simulator::spike_count)
    }
}

/// A core's weights as delivered: `mantissa << shift`, exact in `i32` (the tables keep a
/// 32-bit `q` only when every step's input sum fits).
fn shifted_weights(t: &CoreTables) -> Vec<i32> {
    let mut w = vec![0i32; t.weights.len()];
    for row in &t.rows {
        let (start, len) = (row.start as usize, row.len as usize);
        for (d, &m) in w[start..start + len].iter_mut().zip(&t.weights[start..start + len]) {
            *d = i32::from(m) << row.shift;
        }
    }
    w
}

/// The copies of the step loop: one source, compiled for these instruction sets.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Isa {
    /// AVX-512 (F, BW, VL, DQ): 16 compartments per vector.
    Avx512,
    /// AVX2: 8 compartments per vector.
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

    /// What this CPU runs, best first.
    fn available() -> Vec<Isa> {
        let mut out = Vec::new();
        #[cfg(target_arch = "x86_64")]
        {
            use std::arch::is_x86_feature_detected as has;
            if has!("avx512f") && has!("avx512bw") && has!("avx512vl") && has!("avx512dq") && has!("avx2") {
                out.push(Isa::Avx512);
            }
            if has!("avx2") {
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
        for l in 0..k {
            for (c, t) in self.cores.iter_mut().zip(tables) {
                c.reset_lane(t, l);
            }
            for f in &mut self.fired {
                f[l].clear();
            }
            self.io[l].reset_host_encoder();
            for &((core_idx, cx), write) in self.io[l].writes() {
                let c = &mut self.cores[core_idx];
                c.bias[l * c.stride + cx] = write.value();
                if write.saturated {
                    let n_layers = c.n_layers;
                    count_bias_saturation(
                        &tables[core_idx],
                        cx,
                        &mut c.counts[l],
                        &mut c.layer_counts[l * n_layers..(l + 1) * n_layers],
                    );
                }
            }
        }
        let (t_total, warmup) = (program.timesteps, program.warmup);
        self.run(tables, k, warmup);
        self.snapshot(k);
        self.run(tables, k, t_total - warmup);
    }

    fn snapshot(&mut self, k: usize) {
        let cores = &self.cores;
        for (l, io) in self.io.iter_mut().enumerate().take(k) {
            io.snapshot(|kind, core_idx, cx| cores[core_idx].probe(kind, l, cx));
        }
    }

    /// Lane `l`'s result.
    fn finish(&self, program: &Program, tables: &[CoreTables], footprint: Footprint, l: usize) -> Inference {
        let window = program.timesteps - program.warmup;
        let outputs = self.io[l].decode(window, |kind, core_idx, cx| self.cores[core_idx].probe(kind, l, cx));
        let counters = assemble_counters(
            program,
            tables,
            self.cores.iter().map(|c| {
                (
                    &c.counts[l],
                    &c.layer_counts[l * c.n_layers..(l + 1) * c.n_layers],
                    &c.delivered[l * c.n_axons..(l + 1) * c.n_axons],
                )
            }),
            u64::from(program.timesteps),
        );
        let n_cores = self.cores.len();
        let n_steps = self.cores.iter().map(|c| c.log[l].len()).min().unwrap_or(0);
        let mut steps = Vec::with_capacity(n_steps * n_cores);
        for t in 0..n_steps {
            steps.extend(self.cores.iter().map(|c| c.log[l][t]));
        }
        Inference {
            action: action(&program.head, &outputs),
            outputs,
            counters,
            step_log: StepLog { n_cores, steps, truncated: false },
            footprint,
        }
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
            // SAFETY: `Isa::Avx2` is chosen only when this CPU has AVX2, all `run_avx2` enables.
            Isa::Avx2 => unsafe { self.run_avx2(tables, k, n) },
            _ => self.run_portable(tables, k, n),
        }
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,avx512f,avx512bw,avx512vl,avx512dq")]
    fn run_avx512(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        self.run_portable(tables, k, n);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn run_avx2(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        self.run_portable(tables, k, n);
    }

    #[inline(always)]
    fn run_portable(&mut self, tables: &[CoreTables], k: usize, n: u32) {
        let host = self.io.first().is_some_and(Io::has_host_spikes);
        for _ in 0..n {
            if host {
                for l in 0..k {
                    for &(core_idx, axon) in self.io[l].host_step() {
                        self.cores[core_idx].inject(l, axon);
                    }
                }
            }
            self.step(tables, k);
        }
    }

    /// One time step of lanes `0..k`: the update phase of every core and lane, then delivery,
    /// then host spikes and the step records, as `Simulator::step` orders them.
    #[inline(always)]
    fn step(&mut self, tables: &[CoreTables], k: usize) {
        for (((t, w), c), fired) in tables.iter().zip(self.wide.iter()).zip(&mut self.cores).zip(&mut self.fired) {
            for (l, f) in fired.iter_mut().enumerate().take(k) {
                update_lane(t, w, c, l, f);
            }
        }
        for (src, fired) in self.fired.iter().enumerate() {
            let t = &tables[src];
            for (l, f) in fired.iter().enumerate().take(k) {
                for &cx in f {
                    for d in t.outs_of(usize::from(cx)) {
                        let dest = d.core as usize;
                        deliver(&tables[dest], &self.wide[dest].weights, &mut self.cores[dest], l, d.axon);
                    }
                }
            }
        }
        for ((t, c), w) in tables.iter().zip(&mut self.cores).zip(self.wide.iter()) {
            for l in 0..k {
                for i in 0..c.host[l].len() {
                    let axon = c.host[l][i];
                    c.host_flag[l * c.n_axons + axon as usize] = false;
                    deliver(t, &w.weights, c, l, axon);
                }
                c.counts[l].host_spikes += c.host[l].len() as u64;
                c.host[l].clear();
                let record = c.step[l];
                c.log[l].push(record);
            }
        }
    }
}

/// The update phase of one core for lane `l`: every segment through the kernel, then its
/// spikes recorded in compartment order, as `sim::update_core` does.
#[inline(always)]
fn update_lane(t: &CoreTables, w: &Wide, c: &mut CoreLanes, l: usize, fired: &mut Vec<u16>) {
    fired.clear();
    let mut record = CoreStep::default();
    let off = l * c.stride;
    let n_layers = c.n_layers;
    for (seg, &(du, dv)) in t.segments.iter().zip(&w.decays) {
        let r = seg.start..seg.end;
        let lr = off + seg.start..off + seg.end;
        let spiked = &mut c.spiked[r.clone()];
        let p =
            Params { r_u: &t.r_u[r.clone()], r_v: &t.r_v[r.clone()], vth: &t.vth[r.clone()], refract: &w.refract[r] };
        let s = Registers {
            q: &mut c.q[lr.clone()],
            u: &mut c.u[lr.clone()],
            v: &mut c.v[lr.clone()],
            refc: &mut c.refc[lr.clone()],
            bias: &c.bias[lr],
        };
        let (vmin, vmax) = (t.vmin, t.vmax);
        // One copy of the kernel per pair of decay kinds (LOIHI.md §4.3: decay_u = 4095 drops
        // the current, decay_v = 0 keeps the voltage; those are the compiler's rate neurons).
        let mut st = match (du, dv) {
            (DecayKind::Zero, DecayKind::Keep) => kernel(Zero, Keep, vmin, vmax, p, s, spiked),
            (DecayKind::Zero, DecayKind::Uniform(b)) => kernel(Zero, Uniform(b), vmin, vmax, p, s, spiked),
            (DecayKind::Zero, _) => kernel(Zero, PerCx, vmin, vmax, p, s, spiked),
            (DecayKind::Uniform(a), DecayKind::Keep) => kernel(Uniform(a), Keep, vmin, vmax, p, s, spiked),
            (DecayKind::Uniform(a), DecayKind::Uniform(b)) => kernel(Uniform(a), Uniform(b), vmin, vmax, p, s, spiked),
            _ => kernel(PerCx, PerCx, vmin, vmax, p, s, spiked),
        };
        // Spikes are sparse: eight flags become one mask, and only its set bits are visited.
        for (j, chunk) in spiked.chunks(8).enumerate() {
            let mut mask = chunk.iter().enumerate().fold(0u32, |m, (i, &f)| m | ((f as u32) << i));
            while mask != 0 {
                let cx = seg.start + 8 * j + mask.trailing_zeros() as usize;
                mask &= mask - 1;
                c.spike_count[off + cx] += 1;
                fired.push(cx as u16);
                st.record_spike(&t.fanout[cx]);
            }
        }
        st.close(seg, &mut c.counts[l], &mut c.layer_counts[l * n_layers..(l + 1) * n_layers], &mut record);
    }
    c.step[l] = record;
}

/// Delivers one spike to input axon `axon` of a core in lane `l`: its synapse row is added
/// into that lane's `q`, and the delivery is counted as `sim::deliver` counts it.
#[inline(always)]
fn deliver(t: &CoreTables, weights: &[i32], c: &mut CoreLanes, l: usize, axon: u32) {
    let row = t.rows[axon as usize];
    c.delivered[l * c.n_axons + axon as usize] += 1;
    c.counts[l].synops += u64::from(row.len);
    c.step[l].synops += row.len;
    c.step[l].msgs_in += 1;
    let (start, len) = (row.start as usize, row.len as usize);
    let w = &weights[start..start + len];
    let q = &mut c.q[l * c.stride..(l + 1) * c.stride];
    if row.base == Row::SPARSE {
        for (&target, &w) in t.targets[start..start + len].iter().zip(w) {
            let slot = &mut q[usize::from(target)];
            *slot = slot.wrapping_add(w);
        }
    } else {
        // Equal-length slices indexed together: the add vectorizes (a zipped iterator
        // stayed scalar here).
        let base = row.base as usize;
        let q = &mut q[base..base + len];
        for i in 0..len {
            q[i] = q[i].wrapping_add(w[i]);
        }
    }
}

/// The per-compartment parameters of one segment.
struct Params<'a> {
    r_u: &'a [i32],
    r_v: &'a [i32],
    vth: &'a [i32],
    refract: &'a [i32],
}

/// The registers of one segment of one lane.
struct Registers<'a> {
    q: &'a mut [i32],
    u: &'a mut [i32],
    v: &'a mut [i32],
    refc: &'a mut [i32],
    bias: &'a [i32],
}

/// `sign(x) · ((|x| · r) >> 12)` in 32 bits, exact for `|x| ≤ 2^23` and `0 ≤ r ≤ 4096`:
/// with `|x| = hi · 4096 + lo`, `(|x| · r) >> 12 = hi · r + ((lo · r) >> 12)`, and both
/// products stay below 2^24 (`lif::sdiv12` computes the same in 64 bits).
#[inline(always)]
fn sdiv12(x: i32, r: i32) -> i32 {
    let a = x.wrapping_abs();
    let m = (a >> 12) * r + (((a & 4095) * r) >> 12);
    let sign = x >> 31;
    (m ^ sign) - sign
}

/// Two's-complement wrap into `bits` bits plus sign (`lif::wrap_signed` in 32 bits).
#[inline(always)]
fn wrap(x: i32, bits: u32) -> i32 {
    let shift = 31 - bits;
    (x << shift) >> shift
}

/// LOIHI.md §4.2 over one segment of one lane, branch-free so that it vectorizes; writes
/// each compartment's fire flag into `spiked` and returns the segment's counts (spikes are
/// added by the caller).
#[inline(always)]
fn kernel<DU: Decay, DV: Decay>(
    du: DU,
    dv: DV,
    vmin: i32,
    vmax: i32,
    p: Params<'_>,
    s: Registers<'_>,
    spiked: &mut [i32],
) -> SegmentStats {
    let n = s.q.len();
    let (r_u, r_v, vth, refract) = (&p.r_u[..n], &p.r_v[..n], &p.vth[..n], &p.refract[..n]);
    let (u, v, refc, bias, spiked) = (&mut s.u[..n], &mut s.v[..n], &mut s.refc[..n], &s.bias[..n], &mut spiked[..n]);
    let q = s.q;
    let neg_vmin = u32::from(vmin < 0);
    let (mut active, mut q_wrap, mut u_wrap, mut u2_wrap, mut clip_max, mut clip_min) = (0u32, 0u32, 0, 0, 0, 0);
    for i in 0..n {
        let q_raw = q[i];
        q[i] = 0;
        let q_in = wrap(q_raw, lif_bits::Q);
        q_wrap += u32::from(q_in != q_raw);
        let (u0, v0, r0) = (u[i], v[i], refc[i]);
        let u_sum = du.apply(u0, r_u[i]) + q_in;
        let u1 = wrap(u_sum, lif_bits::U);
        u_wrap += u32::from(u1 != u_sum);
        let u2_sum = u1 + bias[i];
        let u2 = wrap(u2_sum, lif_bits::U);
        u2_wrap += u32::from(u2 != u2_sum);
        let v_sum = dv.apply(v0, r_v[i]) + u2;
        clip_max += u32::from(v_sum > vmax);
        clip_min += u32::from(v_sum < vmin) & neg_vmin;
        let v1 = v_sum.min(vmax).max(vmin);
        active += u32::from((q_raw | u0 | v0 | v1 | r0) != 0);
        let v2 = if r0 > 0 { 0 } else { v1 };
        let fire = v2 > vth[i];
        v[i] = if fire { 0 } else { v2 };
        refc[i] = (if fire { refract[i] } else { r0 } - 1).max(0);
        u[i] = u1;
        spiked[i] = i32::from(fire);
    }
    let mut st = SegmentStats::default();
    (st.active, st.q_wrap, st.u_wrap, st.u2_wrap, st.v_clip_max, st.v_clip_min) =
        (active, q_wrap, u_wrap, u2_wrap, clip_max, clip_min);
    st
}

/// How a segment's compartments decay one register: the factor `r` of `sdiv12(x, r)`.
#[derive(Clone, Copy, Debug, PartialEq)]
enum DecayKind {
    /// `r = 0` for every compartment: nothing is kept (`decay_u = 4095`).
    Zero,
    /// `r = 4096` for every compartment: everything is kept (`decay_v = 0`).
    Keep,
    /// One `r` for every compartment.
    Uniform(i32),
    /// Compartments differ.
    PerCx,
}

impl DecayKind {
    fn of(r: &[i32]) -> DecayKind {
        match r.first() {
            Some(&first) if r.iter().all(|&x| x == first) => match first {
                0 => DecayKind::Zero,
                4096 => DecayKind::Keep,
                r => DecayKind::Uniform(r),
            },
            _ => DecayKind::PerCx,
        }
    }
}

/// A decay as the kernel applies it: `apply(x, r)` equals `sdiv12(x, r)` for the `r` of the
/// compartment, whose kind the implementation was chosen by.
trait Decay: Copy {
    fn apply(self, x: i32, r: i32) -> i32;
}

#[derive(Clone, Copy)]
struct Zero;
#[derive(Clone, Copy)]
struct Keep;
#[derive(Clone, Copy)]
struct Uniform(i32);
#[derive(Clone, Copy)]
struct PerCx;

impl Decay for Zero {
    #[inline(always)]
    fn apply(self, _: i32, _: i32) -> i32 {
        0
    }
}

impl Decay for Keep {
    #[inline(always)]
    fn apply(self, x: i32, _: i32) -> i32 {
        x
    }
}

impl Decay for Uniform {
    #[inline(always)]
    fn apply(self, x: i32, _: i32) -> i32 {
        sdiv12(x, self.0)
    }
}

impl Decay for PerCx {
    #[inline(always)]
    fn apply(self, x: i32, r: i32) -> i32 {
        sdiv12(x, r)
    }
}

/// The register widths of `lif`, as the 32-bit kernel's shifts take them.
mod lif_bits {
    pub const Q: u32 = crate::lif::Q_BITS;
    pub const U: u32 = crate::lif::U_BITS;
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_32_bit_decay_equals_the_64_bit_one_at_every_corner() {
        let xs = [0, 1, -1, 4095, -4095, 4096, -4096, 4097, (1 << 23) - 1, -(1 << 23), 12_800, -12_800, 777_777];
        for &x in &xs {
            for r in [0, 1, 2, 1024, 3072, 3686, 4094, 4095, 4096] {
                assert_eq!(i64::from(sdiv12(x, r)), crate::lif::sdiv12(i64::from(x), i64::from(r)), "x {x} r {r}");
            }
        }
    }

    #[test]
    fn each_decay_kind_equals_the_64_bit_decay() {
        for x in [0, 1, -1, 4095, -4096, (1 << 23) - 1, -(1 << 23), 12_800, -777_777] {
            let exact = |r: i32| crate::lif::sdiv12(i64::from(x), i64::from(r));
            assert_eq!(i64::from(Zero.apply(x, 0)), exact(0), "x {x}");
            assert_eq!(i64::from(Keep.apply(x, 4096)), exact(4096), "x {x}");
            assert_eq!(i64::from(Uniform(3686).apply(x, 3686)), exact(3686), "x {x}");
            assert_eq!(i64::from(PerCx.apply(x, 1024)), exact(1024), "x {x}");
        }
        assert_eq!(DecayKind::of(&[0, 0]), DecayKind::Zero);
        assert_eq!(DecayKind::of(&[4096]), DecayKind::Keep);
        assert_eq!(DecayKind::of(&[3072, 3072]), DecayKind::Uniform(3072));
        assert_eq!(DecayKind::of(&[0, 4096]), DecayKind::PerCx);
    }

    #[test]
    fn the_32_bit_wrap_equals_the_64_bit_one() {
        for x in [0, 1, -1, (1 << 21) - 1, 1 << 21, -(1 << 21), -(1 << 21) - 1, 1 << 23, -(1 << 23) - 1, 3 << 22] {
            for bits in [21, 23] {
                assert_eq!(i64::from(wrap(x, bits)), crate::lif::wrap_signed(i64::from(x), bits), "x {x} bits {bits}");
            }
        }
    }
}
