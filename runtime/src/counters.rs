//! What an inference cost: operation and event counts per core, per layer and in total, and
//! the per-step, per-core log that the latency models need (LOIHI.md §9.4).

use serde::Serialize;

/// Register overflows and saturations. On the chip these are silent; a well-quantized
/// program has none, so every one is worth seeing.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Overflows {
    /// The step's synaptic input left the 21-bit + sign `q` register and wrapped (§4.1).
    pub q_wrap: u64,
    /// `u` left its 24-bit register and wrapped.
    pub u_wrap: u64,
    /// `u + bias` left its 24-bit register and wrapped.
    pub u2_wrap: u64,
    /// `v` was clipped at the core's `vmax`.
    pub v_clip_max: u64,
    /// `v` was clipped at a negative `vmin` (clipping at `vmin = 0` is the normal
    /// rectification of spiking layers, §4.5, and is not counted).
    pub v_clip_min: u64,
    /// A host bias write exceeded the 13-bit mantissa at exponent 7 and was clamped (§4.4).
    pub bias_saturation: u64,
}

impl Overflows {
    /// All events together.
    pub fn total(&self) -> u64 {
        self.q_wrap + self.u_wrap + self.u2_wrap + self.v_clip_max + self.v_clip_min + self.bias_saturation
    }

    /// Adds `o`'s events into these.
    pub fn add(&mut self, o: &Overflows) {
        self.q_wrap += o.q_wrap;
        self.u_wrap += o.u_wrap;
        self.u2_wrap += o.u2_wrap;
        self.v_clip_max += o.v_clip_max;
        self.v_clip_min += o.v_clip_min;
        self.bias_saturation += o.bias_saturation;
    }
}

/// Counts of one core, one layer, or the whole chip.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counts {
    /// Synaptic operations: the synapse-list length summed over delivered spikes (§9.4).
    pub synops: u64,
    /// Compartment updates that were active: the compartment received input, had a non-zero
    /// `u`, `v` or refractory counter, or its voltage became non-zero (which includes every
    /// spike) — s2act's definition, LOIHI.md §9.1.
    pub cx_active: u64,
    /// Compartment updates that left an all-zero compartment at zero.
    pub cx_inactive: u64,
    /// Spikes fired.
    pub spikes: u64,
    /// Spike messages sent on the mesh: one per output axon of a fired compartment.
    pub spike_msgs: u64,
    /// Spikes injected by the host, one per receiving axon (costed by the energy models as a
    /// spike message without hops; counted per core only, since axons belong to no layer).
    pub host_spikes: u64,
    /// East-west tile hops summed over messages (dimension-order routes, `Board::route`).
    pub hops_ew: u64,
    /// North-south tile hops summed over messages.
    pub hops_ns: u64,
    /// Chip boundaries crossed, summed over messages.
    pub chip_crossings: u64,
    /// Overflow and saturation events.
    pub overflows: Overflows,
}

impl Counts {
    /// Adds `other` into `self`.
    pub fn add(&mut self, other: &Counts) {
        self.synops += other.synops;
        self.cx_active += other.cx_active;
        self.cx_inactive += other.cx_inactive;
        self.spikes += other.spikes;
        self.spike_msgs += other.spike_msgs;
        self.host_spikes += other.host_spikes;
        self.hops_ew += other.hops_ew;
        self.hops_ns += other.hops_ns;
        self.chip_crossings += other.chip_crossings;
        self.overflows.add(&other.overflows);
    }

    /// All compartment updates (every configured compartment is updated every step).
    pub fn cx_updates(&self) -> u64 {
        self.cx_active + self.cx_inactive
    }
}

/// Counts of one core.
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct CoreCounts {
    /// Global core id.
    pub core: u32,
    /// The counts.
    #[serde(flatten)]
    pub counts: Counts,
}

/// Counts of one layer (over all its parts; synaptic operations are those onto its
/// compartments, messages those sent by them).
#[derive(Clone, Debug, PartialEq, Eq, Serialize)]
pub struct LayerCounts {
    /// Layer name.
    pub layer: String,
    /// The counts.
    #[serde(flatten)]
    pub counts: Counts,
}

/// The counts of a run (an inference, or everything since the last counter reset).
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct Counters {
    /// Time steps simulated.
    pub steps: u64,
    /// Whole chip.
    pub total: Counts,
    /// Per core, in the program's core order.
    pub per_core: Vec<CoreCounts>,
    /// Per layer, in the program's layer order. Compartments outside every layer count only
    /// in `total` and `per_core`.
    pub per_layer: Vec<LayerCounts>,
}

/// What one core did in one step: the inputs of the latency models.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize)]
pub struct CoreStep {
    /// Synaptic operations (of the spikes that arrive for the next step).
    pub synops: u32,
    /// Active compartment updates.
    pub cx_active: u32,
    /// Inactive compartment updates.
    pub cx_inactive: u32,
    /// Spikes fired.
    pub spikes: u32,
    /// Spike messages sent.
    pub msgs_out: u32,
    /// Spike messages received (host spikes included).
    pub msgs_in: u32,
    /// The slowest route a message of this core took this step, `(hops_ew, hops_ns,
    /// chip_crossings)`; `None` if it sent nothing.
    pub worst_route: Option<(u16, u16, u16)>,
}

/// Per-step, per-core activity of a run, step-major: `steps[t * n_cores + c]`.
#[derive(Clone, Debug, Default, PartialEq, Eq, Serialize)]
pub struct StepLog {
    /// Cores per step.
    pub n_cores: usize,
    /// The records.
    pub steps: Vec<CoreStep>,
    /// Whether steps were run past the log's capacity and are missing from it (see
    /// `Simulator::reserve_step_log`); `infer` always fits.
    pub truncated: bool,
}

impl StepLog {
    /// Number of steps logged.
    pub fn n_steps(&self) -> usize {
        self.steps.len().checked_div(self.n_cores).unwrap_or(0)
    }

    /// The records of step `t`, one per core.
    pub fn step(&self, t: usize) -> &[CoreStep] {
        &self.steps[t * self.n_cores..(t + 1) * self.n_cores]
    }
}
