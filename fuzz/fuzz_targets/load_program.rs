//! Fuzzes the placement-program loader `s2act_ir::program::Program::from_json` (JSON parsing,
//! the format-version gate and `Program::validate`): no input may panic; a program that loads
//! must write back with `Program::to_json`, reload to an equal program and write identically
//! again; and the promises validation makes (ids, indices and routes in range, so that the
//! runtime may index without checking) must hold for it.
//! Run: `cargo fuzz run -O load_program -- -max_total_time=600`
//! (seeds: `tests/cases/programs/*.program.json`).

#![no_main]

use libfuzzer_sys::fuzz_target;
use s2act_ir::program::{Program, SynapseList};

fuzz_target!(|data: &[u8]| {
    // The loader takes text; invalid UTF-8 still reaches it, lossily, so no input is wasted.
    let text = String::from_utf8_lossy(data);
    let Ok(program) = Program::from_json(&text) else { return };

    // The round trip through the program's own writer.
    let written = program.to_json();
    let back = match Program::from_json(&written) {
        Ok(back) => back,
        Err(e) => panic!("a loaded program does not reload after to_json: {e}\n--- written ---\n{written}"),
    };
    assert!(back == program, "from_json(to_json(p)) != p\n--- written ---\n{written}");
    assert!(back.to_json() == written, "to_json is not stable across a round trip");

    // What validation promises the runtime.
    let n_cores = program.board.n_cores();
    for core in &program.cores {
        assert!(core.id < n_cores, "validated core {} is off the board", core.id);
        assert!(program.core(core.id).is_some_and(|c| std::ptr::eq(c, core)), "core({}) lookup fails", core.id);
        let _ = Program::synapse_bits(core);
        let n_cx = core.compartments.len();
        for cx in &core.compartments {
            assert!(usize::from(cx.vth_profile) < core.vth_profiles.len());
            assert!(usize::from(cx.cx_profile) < core.cx_profiles.len());
        }
        for axon in &core.input_axons {
            let format = core.synapse_formats[usize::from(axon.format)];
            let step = format.mantissa_step();
            assert!(step > 0, "mantissa step {step} of a validated format is not positive");
            if let SynapseList::Sparse { targets, .. } = &axon.synapses {
                assert_eq!(targets.len(), axon.synapses.len());
            }
            for i in 0..axon.synapses.len() {
                assert!(
                    usize::from(axon.synapses.target(i)) < n_cx,
                    "a validated synapse targets a missing compartment"
                );
            }
        }
        for out in &core.output_axons {
            assert!(usize::from(out.source) < n_cx);
            let dest = program.core(out.dest_core).expect("validated output axons go to used cores");
            assert!((out.dest_axon as usize) < dest.input_axons.len());
            let _ = program.board.route(core.id, out.dest_core).to_string();
        }
    }
    let _ = (program.n_inputs(), program.n_outputs());
});
