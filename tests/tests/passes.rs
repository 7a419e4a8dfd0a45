//! Pass file tests in the Cranelift filetest style: every case in
//! `tests/cases/passes/<pass>/<case>.s2ir` names the passes to run in its header, and its
//! snapshot shows each pass's report and the resulting graph or the error.

use s2act_tests::passes::{check, compiler_pass_names, run_case};
use s2act_tests::workspace_root;

#[test]
fn passes_cases() {
    insta::glob!("../cases/passes", "*/*.s2ir", |path| {
        // Timings never reach the snapshot (the e-graph's time-limit stop reason is the only
        // note that could carry one).
        insta::with_settings!({filters => vec![(r"time limit \([0-9.]+ s\)", "time limit ([time] s)")]}, {
            insta::assert_snapshot!(check(path));
        });
    });
}

#[test]
fn passes_every_compiler_pass_has_three_cases() {
    let dir = workspace_root().join("tests/cases/passes");
    for name in compiler_pass_names() {
        let cases = std::fs::read_dir(dir.join(name))
            .map(|entries| {
                entries.filter(|e| e.as_ref().is_ok_and(|e| e.path().extension() == Some("s2ir".as_ref()))).count()
            })
            .unwrap_or(0);
        assert!(cases >= 3, "tests/cases/passes/{name}/ has {cases} case(s); every pass needs at least three");
    }
}

#[test]
fn passes_header_with_an_unknown_pass_names_the_file_and_the_valid_passes() {
    let src = "// passes: fold-constants, frobnicate\ngraph @g {\n  %0 = input {name=\"x\"} : f32[N,2]\n  %1 = output(%0) {name=\"y\"} : f32[N,2]\n}\n";
    let err = run_case("cases/passes/x/typo.s2ir".as_ref(), src).unwrap_err();
    assert!(err.starts_with("cases/passes/x/typo.s2ir: unknown pass `frobnicate`"), "{err}");
    for name in compiler_pass_names() {
        assert!(err.contains(name), "the error does not list `{name}`: {err}");
    }
}

#[test]
fn passes_header_without_passes_is_an_error() {
    let src = "// just a graph\ngraph @g {\n  %0 = input {name=\"x\"} : f32[N,2]\n  %1 = output(%0) {name=\"y\"} : f32[N,2]\n}\n";
    let err = run_case("bare.s2ir".as_ref(), src).unwrap_err();
    assert!(err.contains("bare.s2ir") && err.contains("names no passes"), "{err}");
}
