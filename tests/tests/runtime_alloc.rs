//! The simulator's step loop never allocates, nor does a batch into used result buffers: a
//! counting global allocator sees no allocation while programs step (spikes, deliveries,
//! host spikes and the step log included) or while a second batch runs. Kept in its own test
//! binary, as one test, so that nothing else allocates meanwhile.

#![allow(unsafe_code)] // a counting allocator needs `unsafe impl GlobalAlloc`

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use s2act_runtime::Simulator;
use s2act_runtime::synth::{self, RandomOptions};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded unchanged to the system allocator.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on as is.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: the caller's contract is passed on as is.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: the caller's contract is passed on as is.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn stepping_and_batches_never_allocate() {
    let mut rate = RandomOptions::mlp(6, &[40, 30], 4);
    rate.rate_input = true;
    for opts in [RandomOptions::mlp(30, &[64, 64], 5), rate, RandomOptions::mlp(256, &[600, 300], 10)] {
        let program = synth::build(&synth::random_network(8, &opts)).unwrap();
        let mut sim = Simulator::new(&program).unwrap();
        let observation: Vec<f32> = (0..opts.n_inputs).map(|i| (i % 5) as f32 / 4.0).collect();
        sim.encode(&observation).unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        for t in 0..program.timesteps {
            // Host spikes into the first core's axons when it has any.
            if !program.cores[1].input_axons.is_empty() && t % 3 == 0 {
                sim.inject_spike(program.cores[1].id, t % 4).unwrap();
            }
            sim.step();
        }
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert!(sim.counters().total.spikes > 0);
        assert_eq!(after - before, 0, "{} allocations while stepping {:?}", after - before, opts.hidden);
    }
    // In the same test (a second one would allocate meanwhile): once the results' vector has
    // grown, `infer_batch_into` reuses every buffer: input planning, the step loop, the
    // counters, the step logs (swapped, not copied) and the outputs. A group that does not
    // fill the lanes is included (13 observations on 4 lanes).
    let mut rate = RandomOptions::mlp(6, &[40, 30], 4);
    rate.rate_input = true;
    for opts in [RandomOptions::mlp(30, &[64, 64], 5), rate] {
        let program = synth::build(&synth::random_network(8, &opts)).unwrap();
        let mut batch = s2act_runtime::BatchSimulator::new(&program, 4).unwrap();
        let observations: Vec<Vec<f32>> =
            (0..13).map(|k| (0..opts.n_inputs).map(|i| ((i + k) % 5) as f32 / 4.0).collect()).collect();
        let mut out = Vec::new();
        batch.infer_batch_into(&observations, &mut out).unwrap();
        let before = ALLOCATIONS.load(Ordering::Relaxed);
        batch.infer_batch_into(&observations, &mut out).unwrap();
        let after = ALLOCATIONS.load(Ordering::Relaxed);
        assert!(out.iter().all(|inf| inf.counters.total.spikes > 0));
        assert_eq!(after - before, 0, "{} allocations in a second batch of {:?}", after - before, opts.hidden);
    }
}
