//! Fuzzes the ONNX importer and the optimization pipeline: no byte sequence may panic.
//! Run: `cargo fuzz run import_onnx -- -max_total_time=600` (seeds: `tests/cases/onnx/`).

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(mut graph) = s2act_compiler::onnx::import_onnx(data) {
        // A graph that imports must verify, print, and either optimize or say why not.
        assert!(s2act_ir::verify(&graph).is_ok(), "the importer produced a graph that does not verify");
        let _ = s2act_ir::print(&graph, s2act_ir::Form::Summary);
        let _ = s2act_compiler::optimize(&mut graph, &Default::default(), |_, _| {});
    }
});
