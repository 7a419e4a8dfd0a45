//! The golden CUBA LIF traces of LOIHI.md §10 (`reference/loihi/golden-trace.json`,
//! reproduced by nengo-loihi 1.1.0, Lava 0.10.0 and Brian2Loihi 0.5.2), replayed through the
//! simulator: a one-compartment program, its input axon driven by host-injected spikes.
//! Every `u`, every `v` and every spike step must match exactly.

use s2act_ir::program::{CompartmentRef, CxProfile};
use s2act_runtime::synth::{Neurons, single_compartment};
use s2act_runtime::{Simulator, lif};
use serde_json::Value;

struct Vector {
    name: String,
    n_steps: usize,
    neurons: Neurons,
    weight: (i16, i8),
    bias: (i32, u8),
    input_spike_steps: Vec<usize>,
    expected: Value,
}

fn int(v: &Value, key: &str) -> i64 {
    v[key].as_i64().unwrap_or_else(|| panic!("golden trace: `{key}` is not an integer"))
}

fn ints(v: &Value, key: &str) -> Vec<i64> {
    v[key]
        .as_array()
        .unwrap_or_else(|| panic!("golden trace: `{key}` is not an array"))
        .iter()
        .map(|x| x.as_i64().unwrap())
        .collect()
}

/// The `neg_vm_limit` / `pos_vm_limit` whose limits are the trace's vmin / vmax.
fn vm_limits(vmin: i64, vmax: i64) -> (u8, u8) {
    let neg = (0..=23u8).find(|&n| i64::from(lif::vmin(n)) == vmin).expect("vmin has the §4.1 form");
    let pos = (0..=7u8).find(|&p| i64::from(lif::vmax(p)) == vmax).expect("vmax has the §4.1 form");
    (neg, pos)
}

fn vector(case: &Value, name: &str) -> Vector {
    let p = &case["parameters"];
    let (neg_vm_limit, pos_vm_limit) = vm_limits(int(p, "vmin"), int(p, "vmax"));
    Vector {
        name: name.into(),
        n_steps: int(case, "n_steps") as usize,
        neurons: Neurons {
            vth_mant: int(p, "vthMant") as u32,
            profile: CxProfile {
                decay_u: int(p, "decayU") as u16,
                decay_v: int(p, "decayV") as u16,
                refract_delay: int(p, "refractDelay") as u8,
            },
            neg_vm_limit,
            pos_vm_limit,
        },
        weight: (int(p, "weight_mantissa") as i16, int(p, "wgtExp") as i8),
        bias: (int(p, "biasMant") as i32, int(p, "biasExp") as u8),
        input_spike_steps: ints(case, "input_spike_steps").into_iter().map(|s| s as usize).collect(),
        expected: case["expected"].clone(),
    }
}

fn vectors() -> Vec<Vector> {
    let path = s2act_tests::reference_dir().join("loihi/golden-trace.json");
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("reading {}: {e}", path.display()));
    let golden: Value = serde_json::from_str(&text).expect("the golden trace is JSON");
    let mut out = vec![vector(&golden, "basic")];
    for case in golden["extra_cases"].as_array().expect("extra_cases") {
        out.push(vector(case, case["name"].as_str().expect("a name")));
    }
    out
}

/// Runs a vector; returns `(q, u, v, spike steps)` per step, `q` derived from `u`.
fn replay(vec: &Vector) -> (Vec<i64>, Vec<i64>, Vec<i64>, Vec<i64>) {
    let program = single_compartment(vec.neurons, vec.bias.0, vec.bias.1, &[vec.weight]);
    let mut sim = Simulator::new(&program).expect("the golden program is valid");
    let cx = CompartmentRef { core: 0, compartment: 0 };
    let r_u = lif::current_factor(vec.neurons.profile.decay_u);
    let (mut q, mut u, mut v, mut spikes) = (vec![], vec![], vec![], vec![]);
    let mut u_prev = 0i64;
    for t in 0..vec.n_steps {
        if vec.input_spike_steps.contains(&t) {
            sim.inject_spike(0, 0).unwrap();
        }
        sim.step();
        let u_now = i64::from(sim.current(cx).unwrap());
        q.push(u_now - lif::sdiv12(u_prev, r_u));
        u.push(u_now);
        v.push(i64::from(sim.voltage(cx).unwrap()));
        if sim.fired().next().is_some() {
            spikes.push(t as i64);
        }
        u_prev = u_now;
    }
    (q, u, v, spikes)
}

#[test]
fn lif_golden_traces_are_reproduced_exactly() {
    let vectors = vectors();
    assert_eq!(vectors.len(), 2, "the basic vector and refract-delay-3");
    for vec in &vectors {
        let (q, u, v, spikes) = replay(vec);
        assert_eq!(q, ints(&vec.expected, "q"), "{}: q", vec.name);
        assert_eq!(u, ints(&vec.expected, "u"), "{}: u", vec.name);
        assert_eq!(v, ints(&vec.expected, "v"), "{}: v", vec.name);
        assert_eq!(spikes, ints(&vec.expected, "spike_steps"), "{}: spike steps", vec.name);
    }
}

#[test]
fn lif_golden_trace_refract_delay_3_holds_v_at_zero_for_r_minus_1_steps() {
    let vec = vectors().into_iter().find(|v| v.name == "refract-delay-3").expect("the second vector");
    assert_eq!(vec.neurons.profile.refract_delay, 3);
    let (_, u, v, spikes) = replay(&vec);
    assert_eq!(spikes, vec![2, 5, 8, 11], "ISI = R");
    // u keeps integrating through the refractory steps; v is 0 in each of them.
    for t in ints(&vec.expected, "refractory_steps") {
        assert_eq!(v[t as usize], 0, "step {t}");
        assert!(u[t as usize] > u[t as usize - 1], "u integrates at step {t}");
    }
    // Spiking at t means refractory at t+1 .. t+R-1 and the earliest spike at t+R.
    for pair in spikes.windows(2) {
        assert_eq!(pair[1] - pair[0], 3);
    }
}

#[test]
fn golden_trace_counters_count_every_event() {
    let vec = vectors().into_iter().next().expect("the basic vector");
    let program = single_compartment(vec.neurons, vec.bias.0, vec.bias.1, &[vec.weight]);
    let mut sim = Simulator::new(&program).unwrap();
    for t in 0..vec.n_steps {
        if vec.input_spike_steps.contains(&t) {
            sim.inject_spike(0, 0).unwrap();
        }
        sim.step();
    }
    let c = sim.counters();
    assert_eq!(c.steps, 12);
    assert_eq!(c.total.spikes, 4);
    assert_eq!(c.total.host_spikes, 3);
    assert_eq!(c.total.synops, 3, "three deliveries of a one-synapse list");
    assert_eq!(c.total.spike_msgs, 0, "the compartment has no output axon");
    // Active: from step 1 on the compartment holds a non-zero u; step 0 is all zero.
    assert_eq!((c.total.cx_active, c.total.cx_inactive), (11, 1));
    assert_eq!(c.total.overflows.total(), 0);
    // Host spikes enter through axons, which belong to a core, not to a layer.
    let layer = s2act_runtime::Counts { host_spikes: 3, ..c.per_layer[0].counts };
    assert_eq!(layer, c.total);
    let log = sim.step_log();
    assert_eq!(log.n_steps(), 1, "the log holds one inference window (timesteps = 1) unless reserved");
    assert!(log.truncated);
}
