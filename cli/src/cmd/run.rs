//! `s2act run`: simulate a placement program on the bit-accurate Loihi 1 simulator, for
//! given observations or random ones, and report outputs, actions, counts, energy and time.

use std::collections::HashMap;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Args;
use s2act_ir::Program;
use s2act_runtime::energy::{format_joules, format_seconds};
use s2act_runtime::{BatchSimulator, EnergyModel, EnergyReport, Inference, Profile, SimOptions, Simulator, synth};
use serde_json::{Value, json};

use crate::Status;
use crate::args::{parse_period, parse_profile};
use crate::io::{to_json_pretty, write_atomic};
use crate::plot::{RasterLayer, spike_raster};

/// Options of `s2act run`.
///
/// Every inference resets the chip state first (unless `--carry-state`), writes the
/// observation as biases through the program's input ports, runs the program's time steps,
/// decodes the voltage probes and picks the head's action. Energy and chip time come from
/// the counted events under a named profile (LOIHI.md §9.4); every report names the profile
/// and the step-duration assumption.
#[derive(Args)]
pub struct Options {
    /// The placement program (JSON, as `s2act-compile` writes it). A program that fails
    /// validation is rejected with the full list of problems (exit status 2).
    pub program: PathBuf,
    /// Observations: one JSON array of numbers, or a batch (an array of such arrays).
    #[arg(
        long,
        value_name = "OBS.json",
        required_unless_present_any = ["random", "input_spikes"],
        conflicts_with_all = ["random", "input_spikes"]
    )]
    pub input: Option<PathBuf>,
    /// Drive one inference with these host spike trains instead of an observation (a program
    /// compiled with `--input-encoding spike`): a JSON array with one entry per time step,
    /// each the list of channels that spike at that step. Channel `2i` carries value `i`'s
    /// positive part and `2i + 1` its negative part (on/off pairs; unsigned inputs have one
    /// channel per value).
    #[arg(long, value_name = "SPIKES.json", conflicts_with = "random")]
    pub input_spikes: Option<PathBuf>,
    /// Run N random observations instead, every value uniform in [0, 1) from `--seed`, and
    /// print a summary with inferences/s, simulated steps/s and synaptic events/s.
    #[arg(long, value_name = "N")]
    pub random: Option<usize>,
    /// Seed of `--random`.
    #[arg(long, default_value_t = 0, requires = "random")]
    pub seed: u64,
    /// Print JSON: per observation `outputs`, `action`, `counters`, `energy_j` (`dynamic`,
    /// `static`, `total`), `chip_time_s`, `wall_time_s` and the energy report (a list for a
    /// batch; the summary for `--random`).
    #[arg(long)]
    pub json: bool,
    /// Energy and latency profile: `davies2018` (Davies et al. 2018, Table 2) or `sana-fe`
    /// (SANA-FE 2.2.9's calibrated Loihi model).
    #[arg(long, default_value = "sana-fe", value_parser = parse_profile)]
    pub profile: Profile,
    /// Throttle every time step to this period, in seconds (1 ms is common on Loihi): sets
    /// the static energy and the chip time. Default: unthrottled, each step lasts its
    /// modeled chip time.
    #[arg(long, value_name = "SECONDS", value_parser = parse_period)]
    pub step_period: Option<f64>,
    /// Worker threads that step cores in parallel (results are bit-identical; pays off only
    /// for large programs).
    #[arg(long, default_value_t = 1, value_parser = clap::value_parser!(u16).range(1..))]
    pub threads: u16,
    /// Keep the chip state from one observation to the next instead of resetting it.
    #[arg(long)]
    pub carry_state: bool,
    /// Advance this many observations together on the batched simulator (lanes laid out for
    /// SIMD; every lane's outputs, counts and energy equal a one-at-a-time run). 1 is the
    /// one-inference path. Each inference's wall time is its group's divided by the group's
    /// size. Not with --carry-state, --threads, --probe, --plot or --input-spikes.
    #[arg(
        long,
        default_value_t = 1,
        value_parser = clap::value_parser!(u16).range(1..=4096),
        conflicts_with_all = ["carry_state", "probe", "plot", "input_spikes"]
    )]
    pub lanes: u16,
    /// Write per-step spikes and voltages of the `--probe` layer as CSV (`observation, step,
    /// neuron, core, compartment, spike, v, u`).
    #[arg(long, value_name = "FILE.csv", requires = "probe")]
    pub trace: Option<PathBuf>,
    /// The layer `--trace` records (a layer name of the program).
    #[arg(long, value_name = "LAYER", requires = "trace")]
    pub probe: Option<String>,
    /// Draw a spike raster of all layers for the first observation (PNG).
    #[arg(long, value_name = "raster.png")]
    pub plot: Option<PathBuf>,
    /// With `--random`: also time nengo-loihi 1.1.0's emulator on the same program with the
    /// first observation's biases, and print both speeds (needs python3 and an s2act checkout:
    /// it runs `tests/interop/nengo/time_emulator.py` in the `nengo` interop environment).
    #[arg(long, requires = "random")]
    pub compare_nengo: bool,
}

/// Runs `s2act run`.
pub fn run(o: &Options) -> Result<Status> {
    let program = load_program(&o.program)?;
    let options = SimOptions { threads: usize::from(o.threads), carry_state: o.carry_state };
    let mut sim = Simulator::with_options(&program, options)?;
    let mut model = EnergyModel::new(o.profile);
    if let Some(period) = o.step_period {
        model = model.throttled(period);
    }
    if let Some(path) = &o.input_spikes {
        let trains = read_spike_trains(path)?;
        let probe = o.probe.as_deref().map(|name| Probe::new(&sim, name)).transpose()?;
        let mut trace = String::from("observation,step,neuron,core,compartment,spike,v,u\n");
        let mut raster = o.plot.as_ref().map(|_| Raster::new(&program));
        let start = Instant::now();
        let inference = sim
            .infer_spike_trains_observed(&trains, |t, sim| {
                if let Some(p) = &probe {
                    p.record(&mut trace, 0, t, sim);
                }
                if let Some(r) = &mut raster {
                    r.record(t, sim);
                }
            })
            .with_context(|| format!("{}", path.display()))?;
        let wall = start.elapsed().as_secs_f64();
        if let (Some(path), Some(_)) = (&o.trace, &probe) {
            write_atomic(path, trace.as_bytes())?;
        }
        if let (Some(path), Some(r)) = (&o.plot, raster) {
            r.draw(path, &o.program, program.timesteps)?;
        }
        let report = inference.energy(&model);
        print_results(o, &[Outcome { inference, report, wall }], false)?;
        return Ok(0);
    }
    let (observations, batch_input) = match (&o.input, o.random) {
        (Some(path), _) => read_observations(path)?,
        (None, Some(n)) => (synth::random_observations(o.seed, n, program.n_inputs()), true),
        (None, None) => bail!("give --input OBS.json, --input-spikes SPIKES.json or --random N"),
    };
    if o.lanes > 1 {
        if o.threads > 1 {
            bail!("--lanes {} runs on one thread: leave out --threads {}", o.lanes, o.threads);
        }
        let mut batch = BatchSimulator::new(&program, usize::from(o.lanes))?;
        let mut results = Vec::with_capacity(observations.len());
        // Each group into the same buffers, as the evaluation loops run it; the timed part
        // is the simulation, and the report's copies of the results are made after it.
        let mut inferences = Vec::new();
        for (g, group) in observations.chunks(usize::from(o.lanes)).enumerate() {
            let start = Instant::now();
            batch
                .infer_batch_into(group, &mut inferences)
                .map_err(|e| crate::policy::batch_error(e, g * usize::from(o.lanes)))?;
            let wall = start.elapsed().as_secs_f64() / group.len() as f64;
            results.extend(inferences.iter().map(|inference| {
                let report = inference.energy(&model);
                Outcome { inference: inference.clone(), report, wall }
            }));
        }
        let engine = Engine { lanes: o.lanes, kernel: batch.kernel() };
        return finish(o, &program, &mut sim, &observations, &results, batch_input, engine);
    }
    let probe = match &o.probe {
        Some(name) => Some(Probe::new(&sim, name)?),
        None => None,
    };
    let mut trace = String::new();
    if probe.is_some() {
        trace.push_str("observation,step,neuron,core,compartment,spike,v,u\n");
    }
    let mut raster = o.plot.as_ref().map(|_| Raster::new(&program));
    let mut results = Vec::with_capacity(observations.len());
    for (index, obs) in observations.iter().enumerate() {
        let observe = probe.is_some() || (index == 0 && raster.is_some());
        let start = Instant::now();
        let inference = if observe {
            sim.infer_observed(obs, |t, sim| {
                if let Some(p) = &probe {
                    p.record(&mut trace, index, t, sim);
                }
                if index == 0
                    && let Some(r) = &mut raster
                {
                    r.record(t, sim);
                }
            })
        } else {
            sim.infer(obs)
        }
        .with_context(|| format!("observation {index}"))?;
        let wall = start.elapsed().as_secs_f64();
        let report = inference.energy(&model);
        results.push(Outcome { inference, report, wall });
    }
    if let (Some(path), Some(_)) = (&o.trace, &probe) {
        write_atomic(path, trace.as_bytes())?;
    }
    if let (Some(path), Some(r)) = (&o.plot, raster) {
        r.draw(path, &o.program, program.timesteps)?;
    }
    finish(o, &program, &mut sim, &observations, &results, batch_input, Engine { lanes: 1, kernel: "reference" })
}

/// Which simulator path ran the observations.
#[derive(Clone, Copy)]
struct Engine {
    lanes: u16,
    /// `BatchSimulator::kernel`, or `reference` for the one-inference path.
    kernel: &'static str,
}

/// Prints the summary (`--random`) or the results.
fn finish(
    o: &Options,
    program: &Program,
    sim: &mut Simulator,
    observations: &[Vec<f32>],
    results: &[Outcome],
    batch_input: bool,
    engine: Engine,
) -> Result<Status> {
    if o.random.is_some() {
        let nengo = if o.compare_nengo { Some(time_nengo(program, sim, &observations[0])?) } else { None };
        print_summary(o, program, results, nengo, engine)?;
    } else {
        print_results(o, results, batch_input)?;
    }
    Ok(0)
}

fn load_program(path: &Path) -> Result<Program> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    Program::from_json(&text).with_context(|| format!("{}", path.display()))
}

/// One observation or a batch, and whether it was a batch.
fn read_observations(path: &Path) -> Result<(Vec<Vec<f32>>, bool)> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    let value: Value = serde_json::from_str(&text).with_context(|| format!("{}: not JSON", path.display()))?;
    let numbers = |v: &Value, what: &str| -> Result<Vec<f32>> {
        let Some(items) = v.as_array() else { bail!("{}: {what} is not an array of numbers", path.display()) };
        items
            .iter()
            .enumerate()
            .map(|(i, x)| match x.as_f64() {
                // Values beyond f32 become infinite and are then rejected by the simulator.
                Some(x) => Ok(x as f32),
                None => bail!("{}: {what}, value {i} is `{x}`, not a number", path.display()),
            })
            .collect()
    };
    match value.as_array() {
        Some(items) if !items.is_empty() && items.iter().all(Value::is_array) => Ok((
            items.iter().enumerate().map(|(i, v)| numbers(v, &format!("observation {i}"))).collect::<Result<_>>()?,
            true,
        )),
        Some(_) => Ok((vec![numbers(&value, "the observation")?], false)),
        None => bail!("{}: expected an array of numbers or an array of such arrays", path.display()),
    }
}

/// Spike trains: per step, the channels that spike.
fn read_spike_trains(path: &Path) -> Result<Vec<Vec<u32>>> {
    let text = std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
    serde_json::from_str::<Vec<Vec<u32>>>(&text).with_context(|| {
        format!("{}: expected an array with one array of channel numbers per time step", path.display())
    })
}

struct Outcome {
    inference: Inference,
    report: EnergyReport,
    wall: f64,
}

fn outcome_json(r: &Outcome) -> Value {
    json!({
        "outputs": r.inference.outputs,
        "action": r.inference.action,
        "counters": r.inference.counters,
        "energy_j": r.report.energy_j,
        "chip_time_s": r.report.duration_s,
        "chip_time_per_step_s": r.report.chip_time_per_step_s,
        "wall_time_s": r.wall,
        "profile": r.report.profile,
        "energy": r.report,
    })
}

fn print_results(o: &Options, results: &[Outcome], batch: bool) -> Result<()> {
    if o.json {
        let values: Vec<Value> = results.iter().map(outcome_json).collect();
        let out = if batch { Value::Array(values) } else { values.into_iter().next().unwrap_or(Value::Null) };
        print!("{}", to_json_pretty(&out)?);
        return Ok(());
    }
    for (i, r) in results.iter().enumerate() {
        let (inf, rep) = (&r.inference, &r.report);
        let c = &inf.counters.total;
        println!("observation {i}: action {}", serde_json::to_string(&inf.action)?);
        println!("  outputs {}", serde_json::to_string(&inf.outputs)?);
        println!(
            "  {} steps: {} spikes, {} synaptic ops, {} spike messages ({} E-W + {} N-S hops){}, {} of {} compartment updates active, {} overflow events",
            inf.counters.steps,
            c.spikes,
            c.synops,
            c.spike_msgs,
            c.hops_ew,
            c.hops_ns,
            if c.host_spikes > 0 { format!(", {} host spikes in", c.host_spikes) } else { String::new() },
            c.cx_active,
            c.cx_updates(),
            c.overflows.total()
        );
        println!(
            "  energy ({}, {}): dynamic {} + static {} = {}",
            rep.profile,
            rep.step_timing_text,
            format_joules(rep.energy_j.dynamic),
            format_joules(rep.energy_j.static_),
            format_joules(rep.energy_j.total)
        );
        println!(
            "  chip time {} ({} per step unthrottled), wall time {}",
            format_seconds(rep.duration_s),
            format_seconds(rep.chip_time_per_step_s),
            format_seconds(r.wall)
        );
    }
    Ok(())
}

/// The nengo-loihi emulator's speed on the same program: `(steps per second, steps run)`.
fn time_nengo(program: &Program, sim: &mut Simulator, obs: &[f32]) -> Result<(f64, u32)> {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let setup = root.join("tests/interop/setup.py");
    if !setup.exists() {
        bail!("--compare-nengo needs an s2act checkout ({} is missing)", setup.display());
    }
    let out = std::process::Command::new("python3").arg(&setup).arg("nengo").output().context("running python3")?;
    if !out.status.success() {
        bail!("creating the nengo interop environment failed:\n{}", String::from_utf8_lossy(&out.stderr));
    }
    let python = PathBuf::from(String::from_utf8_lossy(&out.stdout).trim());
    sim.reset();
    sim.encode(obs)?;
    let bias: Vec<Vec<i32>> = program
        .cores
        .iter()
        .map(|core| {
            (0..core.compartments.len())
                .map(|i| sim.bias(s2act_ir::program::CompartmentRef { core: core.id, compartment: i as u16 }))
                .collect::<Result<_, _>>()
        })
        .collect::<Result<_, _>>()?;
    let steps = (program.timesteps * 16).clamp(64, 2000);
    let request = json!({ "program": program, "bias": bias, "steps": steps }).to_string();
    let mut child = std::process::Command::new(&python)
        .arg(root.join("tests/interop/nengo/time_emulator.py"))
        .stdin(std::process::Stdio::piped())
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .with_context(|| format!("starting {}", python.display()))?;
    std::io::Write::write_all(&mut child.stdin.take().context("stdin")?, request.as_bytes())?;
    let out = child.wait_with_output()?;
    if !out.status.success() {
        bail!("time_emulator.py failed:\n{}", String::from_utf8_lossy(&out.stderr));
    }
    let v: Value = serde_json::from_slice(&out.stdout).context("time_emulator.py output")?;
    Ok((v["steps_per_s"].as_f64().context("steps_per_s")?, steps))
}

fn print_summary(
    o: &Options,
    program: &Program,
    results: &[Outcome],
    nengo: Option<(f64, u32)>,
    engine: Engine,
) -> Result<()> {
    let n = results.len().max(1) as f64;
    let wall: f64 = results.iter().map(|r| r.wall).sum();
    let steps: u64 = results.iter().map(|r| r.inference.counters.steps).sum();
    let synops: u64 = results.iter().map(|r| r.inference.counters.total.synops).sum();
    let spikes: u64 = results.iter().map(|r| r.inference.counters.total.spikes).sum();
    let overflows: u64 = results.iter().map(|r| r.inference.counters.total.overflows.total()).sum();
    let mean = |f: &dyn Fn(&Outcome) -> f64| results.iter().map(f).sum::<f64>() / n;
    let (dynamic, static_, chip) =
        (mean(&|r| r.report.energy_j.dynamic), mean(&|r| r.report.energy_j.static_), mean(&|r| r.report.duration_s));
    let steps_per_s = steps as f64 / wall.max(1e-12);
    let mut actions: HashMap<String, usize> = HashMap::new();
    for r in results {
        *actions.entry(serde_json::to_string(&r.inference.action)?).or_default() += 1;
    }
    let mut actions: Vec<(String, usize)> = actions.into_iter().collect();
    actions.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
    let report = &results.first().context("no observations")?.report;
    if o.json {
        let summary = json!({
            "program": o.program,
            "observations": results.len(),
            "seed": o.seed,
            "observation_distribution": "uniform in [0, 1) per value",
            "timesteps": program.timesteps,
            "threads": o.threads,
            "lanes": engine.lanes,
            "kernel": engine.kernel,
            "wall_time_s": wall,
            "inferences_per_s": results.len() as f64 / wall.max(1e-12),
            "steps_per_s": steps_per_s,
            "synaptic_events_per_s": synops as f64 / wall.max(1e-12),
            "mean_spikes": spikes as f64 / n,
            "mean_synops": synops as f64 / n,
            "overflow_events": overflows,
            "profile": report.profile,
            "step_timing": report.step_timing,
            "mean_energy_j": { "dynamic": dynamic, "static": static_, "total": dynamic + static_ },
            "mean_chip_time_s": chip,
            "actions": actions.iter().map(|(a, k)| json!({ "action": serde_json::from_str::<Value>(a).unwrap_or(Value::Null), "count": k })).collect::<Vec<_>>(),
            "nengo_loihi_emulator": nengo.map(|(s, steps)| json!({ "steps_per_s": s, "steps": steps, "speedup": steps_per_s / s })),
        });
        print!("{}", to_json_pretty(&summary)?);
        return Ok(());
    }
    let mut out = String::new();
    writeln!(
        out,
        "{}: {} random observations (seed {}, uniform in [0, 1)), T = {}, {}",
        o.program.display(),
        results.len(),
        o.seed,
        program.timesteps,
        if engine.lanes > 1 {
            format!("{} lanes on the batched simulator ({} kernel)", engine.lanes, engine.kernel)
        } else {
            format!("{} thread(s)", o.threads)
        }
    )?;
    writeln!(
        out,
        "  wall time {} ({} per inference): {:.0} inferences/s",
        format_seconds(wall),
        format_seconds(wall / n),
        results.len() as f64 / wall.max(1e-12)
    )?;
    writeln!(out, "  simulated {:.0} steps/s, {:.3e} synaptic events/s", steps_per_s, synops as f64 / wall.max(1e-12))?;
    writeln!(
        out,
        "  per inference: {:.1} spikes, {:.1} synaptic ops; {overflows} overflow events in all",
        spikes as f64 / n,
        synops as f64 / n
    )?;
    writeln!(
        out,
        "  energy ({}, {}): dynamic {} + static {} per inference; chip time {}",
        report.profile,
        report.step_timing_text,
        format_joules(dynamic),
        format_joules(static_),
        format_seconds(chip)
    )?;
    let top: Vec<String> = actions.iter().take(8).map(|(a, k)| format!("{a} ×{k}")).collect();
    writeln!(out, "  actions: {}", top.join(", "))?;
    if let Some((s, emu_steps)) = nengo {
        writeln!(
            out,
            "  nengo-loihi 1.1.0 emulator on the same program: {s:.1} steps/s ({emu_steps} steps); s2act is {:.0}x faster",
            steps_per_s / s
        )?;
    }
    print!("{out}");
    Ok(())
}

/// Records the probed layer of `--trace`.
struct Probe {
    /// `(neuron, core id, compartment)` of the layer, in neuron order.
    cells: Vec<(usize, u32, u16)>,
}

impl Probe {
    fn new(sim: &Simulator, name: &str) -> Result<Probe> {
        let layer = &sim.program().layers[sim.layer_index(name)?];
        let cells = layer
            .parts
            .iter()
            .flat_map(|p| {
                (0..p.len).map(move |i| (p.offset as usize + usize::from(i), p.core, p.first_compartment + i))
            })
            .collect();
        Ok(Probe { cells })
    }

    fn record(&self, out: &mut String, obs: usize, step: u32, sim: &Simulator) {
        let fired: std::collections::HashSet<(u32, u16)> = sim.fired().map(|c| (c.core, c.compartment)).collect();
        for &(neuron, core, cx) in &self.cells {
            let r = s2act_ir::program::CompartmentRef { core, compartment: cx };
            let (v, u) = (sim.voltage(r).unwrap_or_default(), sim.current(r).unwrap_or_default());
            let spike = u8::from(fired.contains(&(core, cx)));
            // Writing to a String cannot fail.
            let _ = writeln!(out, "{obs},{step},{neuron},{core},{cx},{spike},{v},{u}");
        }
    }
}

/// Records every layer's spikes for `--plot`.
struct Raster {
    /// `(core, compartment) → (layer, neuron)`.
    cells: HashMap<(u32, u16), (usize, usize)>,
    layers: Vec<RasterLayer>,
}

impl Raster {
    fn new(program: &Program) -> Raster {
        let mut cells = HashMap::new();
        for (li, layer) in program.layers.iter().enumerate() {
            for p in &layer.parts {
                for i in 0..p.len {
                    cells.entry((p.core, p.first_compartment + i)).or_insert((li, p.offset as usize + usize::from(i)));
                }
            }
        }
        let layers = program
            .layers
            .iter()
            .map(|l| RasterLayer { name: l.name.clone(), size: l.size as usize, spikes: Vec::new() })
            .collect();
        Raster { cells, layers }
    }

    fn record(&mut self, step: u32, sim: &Simulator) {
        for c in sim.fired() {
            if let Some(&(layer, neuron)) = self.cells.get(&(c.core, c.compartment)) {
                self.layers[layer].spikes.push((step, neuron));
            }
        }
    }

    fn draw(self, path: &Path, program_path: &Path, n_steps: u32) -> Result<()> {
        let name = program_path.file_name().map(|n| n.to_string_lossy().into_owned()).unwrap_or_default();
        spike_raster(path, &format!("spikes of {name}, observation 0"), n_steps, &self.layers)
    }
}
