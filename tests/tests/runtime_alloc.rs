//! The simulator's step loop never allocates: a counting global allocator sees no
//! allocation while programs step (spikes, deliveries, host spikes and the step log
//! included). Kept in its own test binary so that no other test allocates meanwhile.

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
fn stepping_never_allocates() {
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
}
