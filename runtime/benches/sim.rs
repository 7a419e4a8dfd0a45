//! Speed of the simulator on the two networks of the runtime issue, and the same networks on
//! nengo-loihi 1.1.0's emulator measured in the same run.
//!
//! * `actor-30-64-64-5`: 30 observations into a host-driven 64-neuron layer, a second
//!   64-neuron layer and a 5-output accumulator readout, one layer per core, random integer
//!   weights (`synth::random_network`, seed 30), T = 64.
//! * `mlp-1024-1024-1024-10`: 1024 observations, two 1024-neuron layers, 10 outputs, split
//!   over 13 cores by synapse memory and output axons, T = 64.
//!
//! Observations are uniform in [0, 1] (seeded). Criterion reports time per inference and
//! simulated steps per second; afterwards a summary prints inferences/s, steps/s and
//! synaptic events/s from a timed batch, and, when Python 3 is available, the nengo-loihi
//! emulator's steps/s on the same program with the same biases
//! (`tests/interop/nengo/time_emulator.py`, in the `nengo` interop environment) and the
//! ratio. Set `S2ACT_BENCH_NENGO=0` to skip the emulator. The batched rows reuse their
//! results' buffers from call to call (`infer_batch_into`), as the evaluation loops do, and
//! are timed in slices taken in turn with the one-inference path's, so that each row's ratio
//! to it compares the same moments of a noisy machine.

#![allow(clippy::print_stdout, clippy::print_stderr)] // a benchmark reports on stdout

use std::hint::black_box;
use std::io::Write;
use std::path::PathBuf;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use criterion::{Criterion, Throughput};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::program::{CompartmentRef, Program};
use s2act_runtime::synth::{self, RandomOptions};
use s2act_runtime::{BatchSimulator, SimOptions, Simulator};

struct Net {
    name: &'static str,
    program: Program,
    observations: Vec<Vec<f32>>,
}

fn net(name: &'static str, n_inputs: usize, hidden: &[usize], n_outputs: usize, seed: u64) -> Net {
    let opts = RandomOptions::mlp(n_inputs, hidden, n_outputs);
    let program = synth::build(&synth::random_network(seed, &opts)).expect("a valid network");
    let mut rng = ChaCha8Rng::seed_from_u64(seed + 1);
    let observations = (0..64).map(|_| (0..n_inputs).map(|_| rng.random_range(0.0f32..1.0)).collect()).collect();
    Net { name, program, observations }
}

fn nets() -> Vec<Net> {
    vec![net("actor-30-64-64-5", 30, &[64, 64], 5, 30), net("mlp-1024-1024-1024-10", 1024, &[1024, 1024], 10, 1024)]
}

fn bench(c: &mut Criterion, nets: &[Net]) {
    let mut group = c.benchmark_group("infer");
    for net in nets {
        let mut sim = Simulator::new(&net.program).expect("loads");
        group.throughput(Throughput::Elements(u64::from(net.program.timesteps)));
        let mut i = 0;
        group.bench_function(format!("{}/T{}", net.name, net.program.timesteps), |b| {
            b.iter(|| {
                i = (i + 1) % net.observations.len();
                black_box(sim.infer(&net.observations[i]).expect("infers"))
            })
        });
    }
    group.finish();
    let mut group = c.benchmark_group("infer-batched");
    for net in nets {
        for lanes in [8, 64] {
            let mut sim = BatchSimulator::new(&net.program, lanes).expect("loads");
            let batch = &net.observations[..lanes.min(net.observations.len())];
            group.throughput(Throughput::Elements(batch.len() as u64));
            let mut out = Vec::new();
            group.bench_function(format!("{}/T{}/lanes{lanes}", net.name, net.program.timesteps), |b| {
                b.iter(|| {
                    sim.infer_batch_into(batch, &mut out).expect("infers");
                    black_box(&out);
                })
            });
        }
    }
    group.finish();
}

/// Inferences/s of the batched path with `lanes` lanes on `kernel`, and of the one-inference
/// path, each the best of [`SLICES`] timed slices of `slice` taken in turn (one of each, then
/// again): this machine's speed moves by tens of percent from one second to the next, and
/// slices in turn see the same moments, so their ratio moves far less than two separate
/// runs'. The batched slices reuse their results' buffers from call to call as an evaluation
/// loop does (`infer_batch_into`).
fn measure_batched(net: &Net, lanes: usize, kernel: &str, slice: Duration) -> (f64, f64) {
    let mut sim = BatchSimulator::new(&net.program, lanes).expect("loads");
    sim.set_kernel(kernel).expect("a kernel this CPU runs");
    // Many observations per call, so that a call fills every lane several times.
    let batch: Vec<&Vec<f32>> = net.observations.iter().cycle().take(lanes.max(64) * 4).collect();
    let mut out = Vec::new();
    let (mut best, mut best_reference) = (0f64, 0f64);
    for _ in 0..SLICES {
        best_reference = best_reference.max(measure(net, SimOptions::default(), slice).0);
        let (mut n, start) = (0u64, Instant::now());
        while start.elapsed() < slice {
            sim.infer_batch_into(&batch, &mut out).expect("infers");
            n += out.len() as u64;
        }
        best = best.max(n as f64 / start.elapsed().as_secs_f64());
    }
    (best, best_reference)
}

/// Timed slices per path in [`measure_batched`].
const SLICES: usize = 5;

/// Inferences/s, steps/s and synaptic events/s over a timed batch of at least `min_time`.
fn measure(net: &Net, options: SimOptions, min_time: Duration) -> (f64, f64, f64) {
    let mut sim = Simulator::with_options(&net.program, options).expect("loads");
    let (mut n, mut synops) = (0u64, 0u64);
    let start = Instant::now();
    while start.elapsed() < min_time {
        let inf = sim.infer(&net.observations[n as usize % net.observations.len()]).expect("infers");
        synops += inf.counters.total.synops;
        n += 1;
    }
    let seconds = start.elapsed().as_secs_f64();
    let steps = n as f64 * f64::from(net.program.timesteps);
    (n as f64 / seconds, steps / seconds, synops as f64 / seconds)
}

/// The program and the biases one observation writes, as `time_emulator.py` reads them.
fn emulator_request(net: &Net, steps: u32) -> String {
    let mut sim = Simulator::new(&net.program).expect("loads");
    sim.encode(&net.observations[0]).expect("encodes");
    let bias: Vec<Vec<i32>> = net
        .program
        .cores
        .iter()
        .map(|core| {
            (0..core.compartments.len())
                .map(|i| sim.bias(CompartmentRef { core: core.id, compartment: i as u16 }).expect("exists"))
                .collect()
        })
        .collect();
    serde_json::json!({ "program": net.program, "bias": bias, "steps": steps }).to_string()
}

fn nengo_python(root: &std::path::Path) -> Option<PathBuf> {
    let out = Command::new("python3").arg(root.join("tests/interop/setup.py")).arg("nengo").output().ok()?;
    out.status.success().then(|| PathBuf::from(String::from_utf8_lossy(&out.stdout).trim()))
}

/// nengo-loihi emulator steps/s on `net` (None if the environment is not available).
fn emulator_steps_per_s(net: &Net, python: &std::path::Path, root: &std::path::Path, steps: u32) -> Option<f64> {
    let mut child = Command::new(python)
        .arg(root.join("tests/interop/nengo/time_emulator.py"))
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .stderr(Stdio::inherit())
        .spawn()
        .ok()?;
    child.stdin.take()?.write_all(emulator_request(net, steps).as_bytes()).ok()?;
    let out = child.wait_with_output().ok()?;
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).ok()?;
    v["steps_per_s"].as_f64()
}

fn summary(nets: &[Net]) {
    let root = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("..");
    let python = if std::env::var("S2ACT_BENCH_NENGO").is_ok_and(|v| v == "0") { None } else { nengo_python(&root) };
    println!("\nsummary (release build, this machine; observations uniform in [0, 1])");
    println!(
        "{:<24} {:>8} {:>12} {:>14} {:>16} {:>16} {:>9}",
        "network", "threads", "inferences/s", "steps/s", "synaptic ev/s", "nengo steps/s", "ratio"
    );
    // The emulator once per network, for both tables.
    let emulator: Vec<Option<f64>> = nets
        .iter()
        .map(|net| {
            let steps = if net.program.cores.len() > 3 { 64 } else { 2000 };
            python.as_ref().and_then(|p| emulator_steps_per_s(net, p, &root, steps))
        })
        .collect();
    for (net, &emulator_steps) in nets.iter().zip(&emulator) {
        for threads in [1, 2] {
            if threads > 1 && net.program.cores.len() < 4 {
                continue;
            }
            let (inf_s, steps_s, synops_s) =
                measure(net, SimOptions { threads, ..SimOptions::default() }, Duration::from_secs(3));
            let (emu, ratio) = match emulator_steps {
                Some(e) => (format!("{e:.1}"), format!("{:.0}x", steps_s / e)),
                None => ("n/a".into(), "n/a".into()),
            };
            println!(
                "{:<24} {threads:>8} {inf_s:>12.1} {steps_s:>14.0} {synops_s:>16.3e} {emu:>16} {ratio:>9}",
                net.name
            );
        }
    }
    println!("\nbatched (BatchSimulator, one thread; the same networks and observations, measured in this run;");
    println!(
        "best of {SLICES} slices each, taken in turn with slices of the one-inference path, whose best is `one at a time`)"
    );
    println!(
        "{:<24} {:>8} {:>10} {:>12} {:>15} {:>9} {:>16}",
        "network", "lanes", "kernel", "inferences/s", "one at a time", "ratio", "vs nengo"
    );
    for (net, &emulator_steps) in nets.iter().zip(&emulator) {
        // Every lane count on the default kernel, then the other kernels at 8 lanes.
        let kernels = BatchSimulator::kernels();
        let runs = [1, 8, 64].map(|l| (l, kernels[0])).into_iter().chain(kernels[1..].iter().map(|&k| (8, k)));
        for (lanes, kernel) in runs {
            let (inf_s, reference) = measure_batched(net, lanes, kernel, Duration::from_millis(600));
            let nengo = match emulator_steps {
                Some(e) => format!("{:.0}x", inf_s * f64::from(net.program.timesteps) / e),
                None => "n/a".into(),
            };
            println!(
                "{:<24} {lanes:>8} {kernel:>10} {inf_s:>12.0} {reference:>15.0} {:>8.1}x {nengo:>16}",
                net.name,
                inf_s / reference
            );
        }
    }
    if python.is_none() {
        println!("(nengo-loihi emulator not measured: needs python3; see tests/interop/setup.py)");
    }
}

fn main() {
    let nets = nets();
    let mut c = Criterion::default().configure_from_args();
    bench(&mut c, &nets);
    c.final_summary();
    if !std::env::args().any(|a| matches!(a.as_str(), "--test" | "--list" | "--profile-time")) {
        summary(&nets);
    }
}
