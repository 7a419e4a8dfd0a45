//! Inference: observations in through the program's input ports (host bias writes, or host
//! spike trains injected every step), the program's `timesteps` steps, outputs decoded from
//! voltage probes (readouts) or spike counts (spiking outputs), and the action the program's
//! head picks.
//!
//! **Reset semantics.** By default every inference starts from zero state: `u`, `v`, `q`,
//! refractory counters and spikes in flight are cleared and every bias is restored to the
//! program's value before the input writes (LOIHI.md §7.5; on the chip, one management write
//! per compartment). With [`SimOptions::carry_state`](crate::SimOptions::carry_state) the
//! spiking layers' state of the previous inference carries over, the readout restarts, and
//! only the biases the input ports target are rewritten. Counters always cover exactly one inference.

use serde::Serialize;

use s2act_ir::program::{Decode, Head, InputEncoding, Program};

use crate::counters::{Counters, StepLog};
use crate::energy::{EnergyModel, EnergyReport};
use crate::error::SimError;
use crate::lif::{self, BiasWrite};
use crate::sim::{Footprint, Simulator};

/// The action a head picked.
#[derive(Clone, Debug, PartialEq, Serialize)]
#[serde(untagged)]
pub enum Action {
    /// One categorical choice (argmax, ties to the lowest index).
    Discrete(u32),
    /// One choice per group, each relative to its group (argmax per group).
    MultiDiscrete(Vec<u32>),
    /// The outputs themselves (a Gaussian mean).
    Continuous(Vec<f64>),
}

impl Action {
    /// The action as the environments take it: one value per choice (the choice's index) or
    /// per continuous dimension, written into `out` (which has the action's length).
    pub fn write_values(&self, out: &mut [f32]) {
        match self {
            Action::Discrete(i) => out[0] = *i as f32,
            Action::MultiDiscrete(v) => out.iter_mut().zip(v).for_each(|(o, &i)| *o = i as f32),
            Action::Continuous(v) => out.iter_mut().zip(v).for_each(|(o, &x)| *o = x as f32),
        }
    }
}

/// The result of one inference.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Inference {
    /// Decoded outputs, in probe order then target order.
    pub outputs: Vec<f64>,
    /// The head's action.
    pub action: Action,
    /// What the inference cost, in counts.
    pub counters: Counters,
    /// Per-step, per-core activity (the latency models' input).
    #[serde(skip)]
    pub step_log: StepLog,
    /// Chips, tiles and cores occupied.
    pub footprint: Footprint,
}

impl Inference {
    /// A result with nothing in it yet, for a batch to fill in place.
    pub(crate) fn empty(footprint: Footprint) -> Inference {
        Inference {
            outputs: Vec::new(),
            action: Action::Discrete(0),
            counters: Counters::default(),
            step_log: StepLog::default(),
            footprint,
        }
    }

    /// Energy and chip time of this inference under `model`.
    pub fn energy(&self, model: &EnergyModel) -> EnergyReport {
        model.estimate(&self.counters.total, &self.step_log, self.footprint)
    }
}

/// A compartment by core index (into the program's core list) and compartment index.
pub(crate) type Slot = (usize, usize);

/// What an output probe reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Probe {
    /// The compartment's voltage (non-spiking readouts).
    Voltage,
    /// The compartment's spike count (spiking outputs).
    Spikes,
}

/// One input port, resolved against the core list.
#[derive(Clone, Debug)]
enum Port {
    Rate {
        name: String,
        offset: usize,
        scale: f64,
        targets: Vec<(usize, i8, Slot)>,
    },
    Affine {
        name: String,
        offset: usize,
        size: usize,
        scale: f64,
        /// Input-major (`weight[k * targets.len() + i]`: input `k` to target `i`), so that
        /// the products are summed for all targets at once, each in input order.
        weight: Vec<f64>,
        bias: Vec<f64>,
        targets: Vec<Slot>,
    },
    /// Host spike channels: per channel the value it reads, its sign and its axons by core
    /// index.
    Spikes {
        offset: usize,
        gain: f64,
        channels: Vec<Channel>,
    },
    /// PopSAN's population encoder: per channel the value it reads, its receptive field and
    /// its axons; `always` gets a spike every step.
    Population {
        offset: usize,
        vth: f64,
        /// Steps of each inference the port spikes in (`u32::MAX`: all).
        steps: u32,
        channels: Vec<PopulationChannel>,
        always: Vec<(usize, u32)>,
    },
}

/// One encoder neuron of a population port: the observation value it reads, its receptive
/// field's center and width, and its axons as (core index, input axon).
type PopulationChannel = (usize, f64, f64, Vec<(usize, u32)>);

/// One host spike channel: the observation value it reads, its sign, and its axons as
/// (core index, input axon).
type Channel = (usize, i8, Vec<(usize, u32)>);

/// The host's spike encoder state: per channel of every spike port (in port order), the
/// drive (spikes per step) of the current observation and the error-diffusion accumulator
/// (for population ports, the encoder neuron's drive and voltage).
#[derive(Clone, Debug, Default)]
pub(crate) struct HostEncoder {
    drive: Vec<f64>,
    acc: Vec<f64>,
    /// Where each accumulator starts an inference.
    start: Vec<f64>,
    /// Host steps of the current inference so far.
    step: u32,
    /// Whether a port has axons that spike every step (then the host acts every step even
    /// without encoder channels).
    always: bool,
    /// The axons of this step's spikes (scratch).
    pending: Vec<(usize, u32)>,
}

/// Where each accumulator starts an inference: halfway, so counts round to nearest.
const ACC_START: f64 = 0.5;

/// The program's inputs and outputs, resolved once at load, with scratch space so that an
/// inference allocates only its result.
#[derive(Clone, Debug)]
pub(crate) struct Io {
    ports: Vec<Port>,
    /// The host spike encoder (empty without spike ports).
    encoder: HostEncoder,
    n_inputs: usize,
    outputs: Vec<(Probe, f64, Slot)>,
    /// Per output probe, its number of targets and its host decoder, if any.
    decoders: Vec<(usize, Option<s2act_ir::program::HostLinear>)>,
    writes: Vec<(Slot, BiasWrite)>,
    baseline: Vec<i64>,
    /// Per observation value, the host's clamp bounds (±∞ when the port has no clip).
    clip: Vec<(f32, f32)>,
    /// Per observation value, the host's factor after the clamp (1 when the port has none).
    scale: Vec<f32>,
    /// The clamped observation (scratch, so encoding does not allocate).
    clamped: Vec<f32>,
    /// The host affine ports' sums, then their rounded biases (scratch).
    affine: Vec<f64>,
    rounded: Vec<i64>,
}

impl Io {
    pub fn resolve(program: &Program) -> Io {
        let slot = |core: u32, cx: u16| -> Slot {
            (program.cores.binary_search_by_key(&core, |c| c.id).expect("validated"), usize::from(cx))
        };
        let mut offset = 0;
        let mut ports = Vec::new();
        let clip = program.observation_clip();
        for port in &program.inputs {
            ports.push(match &port.encoding {
                InputEncoding::Rate { scale, targets } => Port::Rate {
                    name: port.name.clone(),
                    offset,
                    scale: *scale,
                    targets: targets
                        .iter()
                        .map(|t| (t.index as usize, t.sign, slot(t.target.core, t.target.compartment)))
                        .collect(),
                },
                InputEncoding::HostSpikes { gain, targets } => Port::Spikes {
                    offset,
                    gain: *gain,
                    channels: targets
                        .iter()
                        .map(|t| {
                            let axons = t.axons.iter().map(|a| (slot(a.core, 0).0, a.axon)).collect();
                            (t.index as usize, t.sign, axons)
                        })
                        .collect(),
                },
                InputEncoding::Population { vth, steps, channels, always } => Port::Population {
                    offset,
                    vth: *vth,
                    steps: steps.unwrap_or(u32::MAX),
                    channels: channels
                        .iter()
                        .map(|c| {
                            let axons = c.axons.iter().map(|a| (slot(a.core, 0).0, a.axon)).collect();
                            (c.index as usize, c.mu, c.sigma, axons)
                        })
                        .collect(),
                    always: always.iter().map(|a| (slot(a.core, 0).0, a.axon)).collect(),
                },
                InputEncoding::HostAffine { scale, weight, bias, targets } => Port::Affine {
                    name: port.name.clone(),
                    offset,
                    size: port.size as usize,
                    scale: *scale,
                    weight: {
                        let (n, size) = (targets.len(), port.size as usize);
                        (0..size * n).map(|j| f64::from(weight[(j % n) * size + j / n])).collect()
                    },
                    bias: bias.iter().map(|&b| f64::from(b)).collect(),
                    targets: targets.iter().map(|t| slot(t.core, t.compartment)).collect(),
                },
            });
            offset += port.size as usize;
        }
        let outputs: Vec<(Probe, f64, Slot)> = program
            .outputs
            .iter()
            .flat_map(|probe| {
                let (kind, scale) = match probe.decode {
                    Decode::Voltage { scale } => (Probe::Voltage, scale),
                    Decode::Spikes { scale } => (Probe::Spikes, scale),
                };
                probe.targets.iter().map(move |t| (kind, scale, slot(t.core, t.compartment)))
            })
            .collect();
        let n_writes = ports
            .iter()
            .map(|p| match p {
                Port::Rate { targets, .. } => targets.len(),
                Port::Affine { targets, .. } => targets.len(),
                Port::Spikes { .. } | Port::Population { .. } => 0,
            })
            .sum();
        // Error diffusion starts halfway; PopSAN's encoder neurons start at rest.
        let start: Vec<f64> = ports
            .iter()
            .flat_map(|p| match p {
                Port::Spikes { channels, .. } => vec![ACC_START; channels.len()],
                Port::Population { channels, .. } => vec![0.0; channels.len()],
                Port::Rate { .. } | Port::Affine { .. } => Vec::new(),
            })
            .collect();
        let has_always = ports.iter().any(|p| matches!(p, Port::Population { always, .. } if !always.is_empty()));
        Io {
            encoder: HostEncoder {
                drive: vec![0.0; start.len()],
                acc: start.clone(),
                start,
                step: 0,
                always: has_always,
                pending: Vec::new(),
            },
            decoders: program.outputs.iter().map(|o| (o.targets.len(), o.host_affine.clone())).collect(),
            ports,
            n_inputs: offset,
            baseline: vec![0; outputs.len()],
            outputs,
            writes: Vec::with_capacity(n_writes),
            clamped: Vec::with_capacity(clip.len()),
            affine: Vec::new(),
            rounded: Vec::new(),
            scale: program
                .inputs
                .iter()
                .flat_map(|p| match &p.scale {
                    Some(s) => s.clone(),
                    None => vec![1.0; p.size as usize],
                })
                .collect(),
            clip,
        }
    }

    /// Computes every bias write for `observation` into the scratch list, checking everything
    /// before anything is written.
    #[inline(always)] // so that the batch's AVX2 wrapper compiles it with AVX2 (`batch::plan_avx2`)
    pub(crate) fn plan(&mut self, observation: &[f32]) -> Result<(), SimError> {
        if observation.len() != self.n_inputs {
            return Err(SimError::ObservationLength { expected: self.n_inputs, found: observation.len() });
        }
        if let Some((index, &value)) = observation.iter().enumerate().find(|(_, x)| !x.is_finite()) {
            return Err(SimError::NonFiniteObservation { index, value });
        }
        // The trained policy's observation clip is applied on the host (METHOD.md §3.5).
        self.clamped.clear();
        self.clamped.extend(
            observation.iter().zip(&self.clip).zip(&self.scale).map(|((x, (lo, hi)), s)| x.clamp(*lo, *hi) * s),
        );
        let observation = &self.clamped;
        self.writes.clear();
        // A population port's window counts from each inference's start, carried state or not.
        self.encoder.step = 0;
        let mut channel = 0;
        for port in &self.ports {
            match port {
                Port::Spikes { offset, gain, channels } => {
                    // At most one spike per step: values beyond 1 / gain saturate.
                    for &(index, sign, _) in channels {
                        let x = f64::from(observation[offset + index]) * f64::from(sign);
                        self.encoder.drive[channel] = (gain * x.max(0.0)).min(1.0);
                        channel += 1;
                    }
                }
                Port::Population { offset, channels, .. } => {
                    for &(index, mu, sigma, _) in channels {
                        let x = f64::from(observation[offset + index]);
                        self.encoder.drive[channel] = s2act_ir::population::drive(x, mu, sigma);
                        channel += 1;
                    }
                }
                Port::Rate { name, offset, scale, targets } => {
                    for (i, &(index, sign, slot)) in targets.iter().enumerate() {
                        let x = f64::from(observation[offset + index]) * f64::from(sign);
                        let value = scale * x.max(0.0);
                        self.writes.push((slot, host_bias(name, i, value)?));
                    }
                }
                Port::Affine { name, offset, size, scale, weight, bias, targets } => {
                    // `bias + Σ_k w[i][k] · x[k]`, summed in input order from -0.0 as a
                    // sequential sum would, with the targets side by side: independent
                    // accumulators instead of one chain of dependent adds per target.
                    let x = &observation[*offset..offset + size];
                    let n = targets.len();
                    self.affine.clear();
                    self.affine.resize(n, -0.0);
                    // (Blocks of targets summed in registers over every input were 1.4× slower
                    // on the 1024-wide MLP, whose 8 MB of weights they read with a stride of a
                    // row: this loop streams them.)
                    for (k, &xk) in x.iter().enumerate() {
                        let xk = f64::from(xk);
                        for (acc, &w) in self.affine.iter_mut().zip(&weight[k * n..(k + 1) * n]) {
                            *acc += w * xk;
                        }
                    }
                    // Each step over every target before the next (each target's chain of
                    // dependent operations is long; side by side they overlap).
                    for (acc, &b) in self.affine.iter_mut().zip(bias) {
                        *acc = scale * (b + *acc);
                    }
                    if let Some((i, &value)) = self.affine.iter().enumerate().find(|(_, v)| !v.is_finite()) {
                        return Err(SimError::NonFiniteBias { port: name.clone(), target: i, value });
                    }
                    self.rounded.clear();
                    self.rounded.extend(self.affine.iter().map(|&v| round_to_i64(v)));
                    self.writes
                        .extend(targets.iter().zip(&self.rounded).map(|(&slot, &b)| (slot, lif::bias_to_manexp(b))));
                }
            }
        }
        Ok(())
    }
}

/// `round(value)` (ties away from zero), split into mantissa and exponent (LOIHI.md §4.4).
#[inline(always)] // into `Io::plan`, and so into its AVX2 copy
fn host_bias(port: &str, target: usize, value: f64) -> Result<BiasWrite, SimError> {
    if !value.is_finite() {
        return Err(SimError::NonFiniteBias { port: port.into(), target, value });
    }
    Ok(lif::bias_to_manexp(round_to_i64(value)))
}

/// `round(value)` (ties away from zero) as an integer, for a finite `value`. Beyond ±2^62
/// the write saturates anyway; clamping first keeps the cast exact.
#[inline(always)]
fn round_to_i64(value: f64) -> i64 {
    round_half_away(value).clamp(-(2f64.powi(62)), 2f64.powi(62)) as i64
}

/// `x.round()` without the call into libm that it compiles to on x86-64 (no instruction rounds
/// ties away from zero): `x − trunc(x)` is exact for every finite `x`, and where `|x| ≥ 2^52`
/// it is 0.
#[inline(always)]
fn round_half_away(x: f64) -> f64 {
    let t = x.trunc();
    if (x - t).abs() >= 0.5 { t + 1f64.copysign(x) } else { t }
}

impl Io {
    /// Restarts the host spike encoder's accumulators.
    pub(crate) fn reset_host_encoder(&mut self) {
        self.encoder.acc.copy_from_slice(&self.encoder.start);
        self.encoder.step = 0;
    }

    /// Whether any port sends host spikes (then every step needs the host).
    pub(crate) fn has_host_spikes(&self) -> bool {
        !self.encoder.acc.is_empty() || self.encoder.always
    }

    /// The bias writes of the last [`Io::plan`].
    pub(crate) fn writes(&self) -> &[(Slot, BiasWrite)] {
        &self.writes
    }

    /// The host's part of one step of spike input: every channel adds its drive to its
    /// accumulator and, on reaching 1, sends a spike to each of its axons. Returns those
    /// axons as (core index, input axon).
    pub(crate) fn host_step(&mut self) -> &[(usize, u32)] {
        let Io { ports, encoder, .. } = self;
        encoder.pending.clear();
        let mut channel = 0;
        for port in ports.iter() {
            match port {
                Port::Spikes { channels, .. } => {
                    for (_, _, axons) in channels {
                        let acc = &mut encoder.acc[channel];
                        *acc += encoder.drive[channel];
                        channel += 1;
                        if *acc >= 1.0 {
                            *acc -= 1.0;
                            encoder.pending.extend_from_slice(axons);
                        }
                    }
                }
                Port::Population { vth, steps, channels, always, .. } => {
                    if encoder.step >= *steps {
                        channel += channels.len();
                        continue;
                    }
                    for (_, _, _, axons) in channels {
                        let spike = s2act_ir::population::step(&mut encoder.acc[channel], encoder.drive[channel], *vth);
                        channel += 1;
                        if spike {
                            encoder.pending.extend_from_slice(axons);
                        }
                    }
                    encoder.pending.extend_from_slice(always);
                }
                Port::Rate { .. } | Port::Affine { .. } => {}
            }
        }
        encoder.step = encoder.step.saturating_add(1);
        &encoder.pending
    }

    /// Records the probed values that decoding subtracts, reading them through `read`
    /// (`read(probe, core index, compartment)`: the voltage, or the spike count).
    pub(crate) fn snapshot(&mut self, read: impl Fn(Probe, usize, usize) -> i64) {
        for (&(kind, _, (core_idx, cx)), base) in self.outputs.iter().zip(&mut self.baseline) {
            *base = read(kind, core_idx, cx);
        }
    }

    /// The decoded outputs: each probe's change since the snapshot (voltage, or spikes) over
    /// its scale and the `window` steps.
    /// Probes with a host decoder give its outputs instead.
    pub(crate) fn decode(&self, window: u32, read: impl Fn(Probe, usize, usize) -> i64) -> Vec<f64> {
        let mut out = Vec::with_capacity(self.outputs.len());
        self.decode_into(window, read, &mut out);
        out
    }

    /// [`Io::decode`] into `out` (cleared first).
    pub(crate) fn decode_into(&self, window: u32, read: impl Fn(Probe, usize, usize) -> i64, out: &mut Vec<f64>) {
        let window = f64::from(window);
        out.clear();
        out.extend(self.outputs.iter().zip(&self.baseline).map(|(&(kind, scale, (core_idx, cx)), &base)| {
            (read(kind, core_idx, cx) - base) as f64 / (scale * window)
        }));
        if self.decoders.iter().all(|(_, d)| d.is_none()) {
            return;
        }
        let values = std::mem::take(out);
        let mut at = 0;
        for (n, decoder) in &self.decoders {
            let y = &values[at..at + n];
            at += n;
            match decoder {
                Some(d) => out.extend(d.apply(y)),
                None => out.extend_from_slice(y),
            }
        }
    }
}

impl Simulator {
    /// The host's part of one step of spike input (see [`Io::host_step`]), queued for the
    /// step about to run.
    fn host_spike_step(&mut self) {
        self.io.host_step();
        for i in 0..self.io.encoder.pending.len() {
            let (core_idx, axon) = self.io.encoder.pending[i];
            self.inject_at(core_idx, axon);
        }
    }

    /// Runs `n_steps` steps, with the host's spike input before each when the program has
    /// spike ports (stepping on the calling thread then, since the host acts every step).
    fn advance(&mut self, n_steps: u32) {
        if self.io.has_host_spikes() {
            for _ in 0..n_steps {
                self.host_spike_step();
                self.step();
            }
        } else {
            self.run(n_steps);
        }
    }

    /// Writes the biases that encode `observation` (the host's management writes before an
    /// inference window). Nothing is written if the observation is rejected.
    pub fn encode(&mut self, observation: &[f32]) -> Result<(), SimError> {
        self.io.plan(observation)?;
        self.apply_writes();
        Ok(())
    }

    /// Writes the planned biases, counting saturated writes.
    fn apply_writes(&mut self) {
        for i in 0..self.io.writes.len() {
            let ((core_idx, cx), write) = self.io.writes[i];
            self.write_bias(core_idx, cx, write.value());
            if write.saturated {
                self.count_bias_saturation(core_idx, cx);
            }
        }
    }

    /// Runs one inference: reset (unless state carries over), encode, `timesteps` steps,
    /// decode, head. Uses worker threads when the options ask for them.
    pub fn infer(&mut self, observation: &[f32]) -> Result<Inference, SimError> {
        self.begin(observation)?;
        let (t_total, warmup) = (self.program.timesteps, self.program.warmup);
        self.advance(warmup);
        self.snapshot_baseline(warmup);
        self.advance(t_total - warmup);
        Ok(self.finish())
    }

    /// Like [`Simulator::infer`], calling `observer(step, sim)` after every step (for traces
    /// and rasters). Runs on the calling thread.
    pub fn infer_observed(
        &mut self,
        observation: &[f32],
        mut observer: impl FnMut(u32, &Simulator),
    ) -> Result<Inference, SimError> {
        self.begin(observation)?;
        let (t_total, warmup) = (self.program.timesteps, self.program.warmup);
        self.snapshot_baseline(0);
        let host_spikes = self.io.has_host_spikes();
        for t in 0..t_total {
            if host_spikes {
                self.host_spike_step();
            }
            self.step();
            observer(t, self);
            if t + 1 == warmup {
                self.snapshot_baseline(warmup);
            }
        }
        Ok(self.finish())
    }

    /// Runs one inference driven by given host spike trains instead of an observation:
    /// `trains[t]` lists the channels (numbered across the program's spike ports, in port
    /// order; a population port's encoder neurons, then its every-step bias channel) that spike at step `t`, one entry per time step. Everything else is as in
    /// [`Simulator::infer`]: state reset (unless carried), the window, decoding, the head;
    /// the injected spikes are counted and costed.
    pub fn infer_spike_trains<S: AsRef<[u32]>>(&mut self, trains: &[S]) -> Result<Inference, SimError> {
        self.infer_spike_trains_observed(trains, |_, _| {})
    }

    /// [`Simulator::infer_spike_trains`], calling `observer(t, sim)` after every step `t`
    /// (for traces and rasters), like [`Simulator::infer_observed`].
    pub fn infer_spike_trains_observed<S: AsRef<[u32]>>(
        &mut self,
        trains: &[S],
        mut observer: impl FnMut(u32, &Simulator),
    ) -> Result<Inference, SimError> {
        let axons: Vec<&[(usize, u32)]> = self
            .io
            .ports
            .iter()
            .flat_map(|p| match p {
                Port::Spikes { channels, .. } => channels.iter().map(|(_, _, a)| a.as_slice()).collect(),
                // The encoder neurons, then (when there is one) the every-step bias channel.
                Port::Population { channels, always, .. } => channels
                    .iter()
                    .map(|(_, _, _, a)| a.as_slice())
                    .chain((!always.is_empty()).then_some(always.as_slice()))
                    .collect(),
                _ => Vec::new(),
            })
            .collect();
        if axons.is_empty() {
            return Err(SimError::NoSpikeInput);
        }
        let t_total = self.program.timesteps as usize;
        if trains.len() != t_total {
            return Err(SimError::SpikeTrainLength { expected: t_total, found: trains.len() });
        }
        for (step, spikes) in trains.iter().enumerate() {
            if let Some(&channel) = spikes.as_ref().iter().find(|&&c| c as usize >= axons.len()) {
                return Err(SimError::NoSuchChannel { step, channel, count: axons.len() });
            }
        }
        let plan: Vec<Vec<(usize, u32)>> = trains
            .iter()
            .map(|spikes| spikes.as_ref().iter().flat_map(|&c| axons[c as usize].iter().copied()).collect())
            .collect();
        self.start_state();
        let warmup = self.program.warmup as usize;
        self.snapshot_baseline(0);
        for (t, step) in plan.iter().enumerate() {
            for &(core_idx, axon) in step {
                self.inject_at(core_idx, axon);
            }
            self.step();
            observer(t as u32, self);
            if t + 1 == warmup {
                self.snapshot_baseline(self.program.warmup);
            }
        }
        Ok(self.finish())
    }

    /// Runs [`Simulator::infer`] on each observation in turn. The first bad observation stops
    /// the batch with an error naming its position.
    pub fn infer_batch<O: AsRef<[f32]>>(&mut self, observations: &[O]) -> Result<Vec<Inference>, SimError> {
        observations
            .iter()
            .enumerate()
            .map(|(index, o)| self.infer(o.as_ref()).map_err(|e| SimError::InBatch { index, source: Box::new(e) }))
            .collect()
    }

    fn begin(&mut self, observation: &[f32]) -> Result<(), SimError> {
        // Check first, so that a rejected observation leaves the simulator untouched.
        self.io.plan(observation)?;
        self.start_state();
        self.apply_writes();
        Ok(())
    }

    /// The state an inference starts from: zero (or, with carried state, the last
    /// inference's with the readout restarted), and zeroed counters.
    fn start_state(&mut self) {
        if self.options.carry_state {
            self.restart_readouts();
        } else {
            self.reset();
        }
        self.reset_counters();
        // A clone's log has no spare capacity (`Vec::clone` copies only the contents), and
        // without room the window's steps would go unlogged and uncosted.
        self.reserve_step_log(self.program.timesteps as usize);
    }

    /// Records the probed voltages that decoding subtracts: `v` at the start of the window
    /// when `warmup = 0`, else after step `warmup − 1`. Called with the warmup it is for.
    fn snapshot_baseline(&mut self, warmup: u32) {
        if warmup != self.program.warmup {
            return;
        }
        let states = &self.states;
        self.io.snapshot(|kind, core_idx, cx| match kind {
            Probe::Voltage => i64::from(states[core_idx].v[cx]),
            Probe::Spikes => i64::from(states[core_idx].spike_count[cx]),
        });
    }

    fn finish(&mut self) -> Inference {
        let window = self.program.timesteps - self.program.warmup;
        let outputs = self.io.decode(window, |kind, core_idx, cx| match kind {
            Probe::Voltage => i64::from(self.v_at(core_idx, cx)),
            Probe::Spikes => i64::from(self.states[core_idx].spike_count[cx]),
        });
        Inference {
            action: action(&self.program.head, &outputs),
            outputs,
            counters: self.counters(),
            step_log: self.step_log(),
            footprint: self.footprint(),
        }
    }
}

/// The head's action for `outputs` (validation guarantees the sizes agree).
pub fn action(head: &Head, outputs: &[f64]) -> Action {
    match head {
        Head::Categorical { .. } => Action::Discrete(argmax(outputs)),
        Head::MultiCategorical { sizes } => {
            let mut start = 0;
            Action::MultiDiscrete(
                sizes
                    .iter()
                    .map(|&n| {
                        let group = &outputs[start..start + n as usize];
                        start += n as usize;
                        argmax(group)
                    })
                    .collect(),
            )
        }
        Head::Continuous { .. } => Action::Continuous(outputs.to_vec()),
    }
}

/// Index of the largest value, the lowest index on ties (0 for an empty slice).
fn argmax(values: &[f64]) -> u32 {
    s2act_ir::program::argmax(values) as u32
}

#[cfg(test)]
mod tests {
    use super::round_half_away;

    #[test]
    fn rounding_without_libm_equals_f64_round() {
        let edges =
            [0.5, 1.5, 2.5, 0.499_999_999_999_999_94, 4_503_599_627_370_495.5, 2f64.powi(52), 2f64.powi(60) + 4096.0];
        let steps = (-200_000..200_000).map(|i| f64::from(i) * 0.25 + 1e-3 * f64::from(i % 7));
        for x in steps.chain(edges).chain(edges.map(|x| -x)).chain([0.0, -0.0, f64::MAX, f64::MIN, 1e-300]) {
            let (ours, std) = (round_half_away(x), x.round());
            assert!(ours == std && ours.is_sign_negative() == std.is_sign_negative(), "{x}: {ours} against {std}");
        }
    }
}
