//! Fuzzes the `.s2ir` parser and verifier: no input may panic, and what parses must print
//! back to an equal graph.

#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data)
        && let Ok(graph) = s2act_ir::parse(text)
    {
        let _ = s2act_ir::verify(&graph);
        let printed = s2act_ir::print(&graph, s2act_ir::Form::Full);
        let back = s2act_ir::parse(&printed).expect("printed graphs parse");
        assert!(back == graph, "parse(print(g)) != g");
    }
});
