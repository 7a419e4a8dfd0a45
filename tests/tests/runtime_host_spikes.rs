//! Host spike input (`--input-encoding spike`, program format version 2): the host's
//! error-diffusion encoder, spike trains given directly, what is counted, and the format
//! versions that carry it.

use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{CompileOptions, LowerOptions, compile};
use s2act_ir::ProgramError;
use s2act_ir::program::{FORMAT_VERSION, InputEncoding as PortEncoding, Program};
use s2act_runtime::{SimError, Simulator};
use s2act_tests::{random_rows, workspace_root};

fn program(encoding: InputEncoding) -> Program {
    program_with(encoding, true)
}

fn program_with(encoding: InputEncoding, per_value_input_scale: bool) -> Program {
    let bytes = std::fs::read(workspace_root().join("tests/cases/onnx/actor-relu-6-64-64-5.onnx")).unwrap();
    let quant = QuantOptions {
        timesteps: 32,
        input_encoding: encoding,
        calibration: Some(random_rows(64, 6, 1)),
        per_value_input_scale,
        ..QuantOptions::default()
    };
    let options = CompileOptions { lower: LowerOptions { quant, ..LowerOptions::default() }, ..Default::default() };
    compile(&bytes, &options, |_, _| {}).unwrap().program
}

/// The spike trains the host encoder makes for `observation`, computed here independently:
/// per channel, an accumulator from ½ adds `min(1, gain · max(0, ±x))` each step and spikes
/// on reaching 1, with `x` the value times the port's per-value factor.
fn trains(p: &Program, observation: &[f32]) -> (Vec<Vec<u32>>, u64) {
    let PortEncoding::HostSpikes { gain, targets } = &p.inputs[0].encoding else { panic!("a spike port") };
    let factor = |i: usize| p.inputs[0].scale.as_ref().map_or(1.0, |s| s[i]);
    let observation: Vec<f32> = observation.iter().enumerate().map(|(i, &x)| x * factor(i)).collect();
    let mut acc = vec![0.5f64; targets.len()];
    let mut injected = 0u64;
    let steps = (0..p.timesteps)
        .map(|_| {
            let mut spikes = Vec::new();
            for (c, t) in targets.iter().enumerate() {
                let x = f64::from(observation[t.index as usize]) * f64::from(t.sign);
                acc[c] += (gain * x.max(0.0)).min(1.0);
                if acc[c] >= 1.0 {
                    acc[c] -= 1.0;
                    spikes.push(c as u32);
                    injected += t.axons.len() as u64;
                }
            }
            spikes
        })
        .collect();
    (steps, injected)
}

#[test]
fn the_host_encoder_sends_error_diffusion_trains_and_counts_them() {
    let p = program(InputEncoding::Spike);
    assert_eq!(p.format_version, 2, "host spike input needs format version 2 (and nothing newer)");
    assert!(p.layers.iter().all(|l| l.role != "encoder"), "the channels are not a layer of the chip");
    let mut sim = Simulator::new(&p).unwrap();
    for obs in random_rows(5, 6, 7) {
        let from_observation = sim.infer(&obs).unwrap();
        let (steps, injected) = trains(&p, &obs);
        assert_eq!(from_observation.counters.total.host_spikes, injected);
        assert!(injected > 0, "a non-zero observation sends spikes");
        // The same trains given directly give the same inference, bit for bit.
        let from_trains = sim.infer_spike_trains(&steps).unwrap();
        assert_eq!(from_trains.outputs, from_observation.outputs);
        assert_eq!(from_trains.counters, from_observation.counters);
    }
    // Every channel's count is within one spike of T · gain · x (one scale for all values).
    let p = program_with(InputEncoding::Spike, false);
    assert!(p.inputs[0].scale.is_none());
    let obs = [0.9f32, -0.3, 0.0, 0.5, -1.0, 0.05];
    let (steps, _) = trains(&p, &obs);
    let PortEncoding::HostSpikes { gain, targets } = &p.inputs[0].encoding else { unreachable!() };
    for (c, t) in targets.iter().enumerate() {
        let count = steps.iter().filter(|s| s.contains(&(c as u32))).count() as f64;
        let want = f64::from(p.timesteps) * gain * (f64::from(obs[t.index as usize]) * f64::from(t.sign)).max(0.0);
        assert!((count - want).abs() <= 1.0, "channel {c}: {count} spikes for {want}");
    }
}

#[test]
fn spike_trains_are_checked_before_anything_runs() {
    let p = program(InputEncoding::Spike);
    let mut sim = Simulator::new(&p).unwrap();
    let short: Vec<Vec<u32>> = vec![vec![]; 3];
    assert_eq!(sim.infer_spike_trains(&short), Err(SimError::SpikeTrainLength { expected: 32, found: 3 }));
    let mut bad: Vec<Vec<u32>> = vec![vec![]; 32];
    bad[4] = vec![0, 99];
    assert_eq!(sim.infer_spike_trains(&bad), Err(SimError::NoSuchChannel { step: 4, channel: 99, count: 12 }));
    let mut rate = Simulator::new(&program(InputEncoding::Rate)).unwrap();
    assert_eq!(rate.infer_spike_trains(&vec![Vec::<u32>::new(); 32]), Err(SimError::NoSpikeInput));
}

#[test]
fn programs_without_host_spikes_stay_format_version_1_and_versions_are_checked() {
    for encoding in [InputEncoding::Rate, InputEncoding::Bias] {
        let p = program_with(encoding, false);
        assert_eq!(p.format_version, 1, "{encoding}: older readers keep running it");
        assert!(Program::from_json(&p.to_json()).is_ok());
    }
    // Bias input has no host scale; rate input with per-value factors needs version 2.
    assert_eq!(program(InputEncoding::Bias).format_version, 1);
    let scaled = program(InputEncoding::Rate);
    assert_eq!((scaled.format_version, scaled.inputs[0].scale.as_ref().map(Vec::len)), (2, Some(6)));
    let mut p = program(InputEncoding::Spike);
    assert!(Program::from_json(&p.to_json()).is_ok());
    p.format_version = 1;
    let Err(ProgramError::Invalid(problems)) = Program::from_json(&p.to_json()) else { panic!("a v1 spike port") };
    assert!(problems.iter().any(|m| m.contains("needs program format version 2")), "{problems:?}");
    p.format_version = FORMAT_VERSION + 1;
    assert_eq!(
        Program::from_json(&p.to_json()),
        Err(ProgramError::Version { found: FORMAT_VERSION + 1, supported: FORMAT_VERSION })
    );
}
