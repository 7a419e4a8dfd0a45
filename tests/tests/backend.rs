//! Back-half suites: for every case, the quantized IR, the quantization report and the
//! placement table are snapshotted; the dequantized graph stays within tolerance of the
//! optimized one; committed golden programs load, validate and run; hand-checkable partitions;
//! networks that do not fit fail with errors that say why and what to try.

use s2act_compiler::quantize::{InputEncoding, QuantOptions};
use s2act_compiler::{CompileOptions, LowerOptions, compile};
use s2act_ir::program::{Board, Program};
use s2act_ir::{DType, Dim, Form, PlacementTable, print};
use s2act_onnx::ModelBuilder;
use s2act_onnx::export::write_linear;
use s2act_tests::{random_rows, workspace_root};

/// The options these cases compile with: the defaults, but on-chip rate input. The cases cover
/// the on-chip encoder's quantization, partitioning and placement as well as the hidden
/// layers', and the default host spike input puts no encoder on the chip (its own cases are in
/// `runtime_host_spikes.rs` and `cases/passes/`).
fn rate_input() -> QuantOptions {
    QuantOptions { input_encoding: InputEncoding::Rate, ..QuantOptions::default() }
}

fn compile_case(bytes: &[u8], calibration: bool) -> Result<s2act_compiler::Compiled, s2act_compiler::CompileError> {
    let probe = s2act_compiler::import(bytes)?;
    let ty = &probe[probe.inputs[0]].outputs[0];
    let width: usize = ty.shape.iter().skip(1).map(|d| d.fixed().unwrap()).product();
    let quant = QuantOptions { calibration: calibration.then(|| random_rows(300, width, 99)), ..rate_input() };
    compile(
        bytes,
        &CompileOptions { lower: LowerOptions { quant, ..LowerOptions::default() }, ..CompileOptions::default() },
        |_, _| {},
    )
}

/// What a reviewer reads for one case: the quantized IR, the per-layer choices and errors,
/// and the placement table.
fn render(c: &s2act_compiler::Compiled) -> String {
    let mut out = String::from("== quantized and placed IR\n");
    out.push_str(&print(&c.placed, Form::Summary));
    out.push_str("== quantization\n");
    out.push_str(&format!(
        "scales from {} ({} inputs), rate {:.4} spikes/step at the scale point, T = {}, warm-up {}, signed inputs: {}\n",
        c.quant.scale_source, c.quant.calibration_inputs, c.quant.max_rate, c.quant.timesteps, c.quant.warmup, c.quant.signed_inputs
    ));
    for l in &c.quant.layers {
        out.push_str(&format!(
            "{:<22} {:<7} size {:>3} fan-in {:>3} | point {:.4} gain {:.4e} tau {:>7.3} | decay_u {:>4} decay_v {:>4} vth {:>6} R {} exp {:>4} ({}) | max |dw| {:.2e} |db| {:.2e}, {} of {} weights zeroed, {} sign changes | above {:.3} saturated {:.3} | overflow q/u/v {}/{}/{}\n",
            l.name, l.role, l.size, l.fan_in, l.scale_point, l.gain, l.tau_steps, l.decay_u, l.decay_v, l.vth_mant, l.refract_delay,
            l.wgt_exp.map_or("-".into(), |e| e.to_string()), l.limited_by, l.max_weight_error, l.max_bias_error, l.weights_zeroed,
            l.n_weights, l.weights_sign_changed, l.above_scale, l.saturated, l.bounds.q_overflow_possible, l.bounds.u_overflow_possible,
            l.bounds.v_overflow_possible
        ));
    }
    out.push_str(&format!(
        "dequantized vs optimized: max |Δ| {:.3e} ({:.3e} relative) over {} inputs\n",
        c.quant.max_output_error, c.quant.relative_output_error, c.quant.check_inputs
    ));
    out.push_str("== placement\n");
    out.push_str(&PlacementTable::of(&c.program).to_string());
    out
}

#[test]
fn backend_every_onnx_case() {
    insta::glob!("../cases/onnx", "*.onnx", |path| {
        let bytes = std::fs::read(path).unwrap();
        let rendered = match compile_case(&bytes, true) {
            Ok(c) => {
                c.program.validate().unwrap();
                // The dequantized graph tracks the optimized one: 3 % of the output scale.
                assert!(c.quant.relative_output_error < 0.03, "{}: {}", path.display(), c.quant.relative_output_error);
                render(&c)
            }
            Err(e) => format!("compile error: {e}\n"),
        };
        insta::assert_snapshot!(rendered);
    });
}

#[test]
fn backend_optimized_ir_cases() {
    insta::glob!("../cases/ir", "mlp-relu.s2ir", |path| {
        let graph = s2act_ir::parse(&std::fs::read_to_string(path).unwrap()).unwrap();
        let (q, report) = s2act_compiler::quantize::quantize(&graph, &rate_input()).unwrap();
        s2act_ir::verify(&q).unwrap();
        insta::assert_snapshot!(format!(
            "{}relative error {:.3e}\n",
            print(&q, Form::Summary),
            report.relative_output_error
        ));
    });
}

#[test]
fn golden_programs_load_validate_and_run() {
    let dir = workspace_root().join("tests/cases/programs");
    let mut n = 0;
    for entry in std::fs::read_dir(&dir).unwrap() {
        let path = entry.unwrap().path();
        let text = std::fs::read_to_string(&path).unwrap();
        let program = Program::from_json(&text).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let back: Program = serde_json::from_str(&program.to_json()).unwrap();
        assert_eq!(back, program, "{}: JSON round trip", path.display());
        let mut sim = s2act_runtime::Simulator::new(&program).unwrap();
        let rows = random_rows(4, program.n_inputs(), 5);
        for row in rows {
            let out = sim.infer(&row).unwrap();
            assert_eq!(out.outputs.len(), program.n_outputs());
            assert!(out.outputs.iter().all(|v| v.is_finite()));
        }
        n += 1;
    }
    assert!(n >= 3, "expected golden programs in {}", dir.display());
}

/// An MLP of the given sizes with ReLU, as ONNX bytes.
fn mlp(sizes: &[usize]) -> Vec<u8> {
    mlp_with_outlier(sizes, None)
}

/// [`mlp`] with the first weight of layer `fc1` replaced by the given value.
fn mlp_with_outlier(sizes: &[usize], outlier: Option<f32>) -> Vec<u8> {
    let mut m = ModelBuilder::new("mlp", 17);
    m.input("obs", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(sizes[0])]);
    let mut x = "obs".to_string();
    for l in 0..sizes.len() - 1 {
        let (i, o) = (sizes[l], sizes[l + 1]);
        let mut w: Vec<f32> =
            (0..i * o).map(|k| ((k * 7919 % 1000) as f32 / 1000.0 - 0.5) / (i as f32).sqrt()).collect();
        if let (0, Some(v)) = (l, outlier) {
            w[0] = v;
        }
        x = write_linear(&mut m, &format!("fc{}", l + 1), &x, &w, &vec![0.1; o]);
        if l + 2 < sizes.len() {
            let y = format!("/act{l}/Relu_output_0");
            m.named_node(&format!("/act{l}/Relu"), "Relu", &[&x], &[&y], &[]);
            x = y;
        }
    }
    m.named_node("/out", "Identity", &[&x], &["logits"], &[]);
    m.output("logits", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(*sizes.last().unwrap())]);
    m.to_bytes()
}

/// [`CompileOptions::default`] with on-chip rate input (see [`rate_input`]).
fn rate_options() -> CompileOptions {
    CompileOptions {
        lower: LowerOptions { quant: rate_input(), ..LowerOptions::default() },
        ..CompileOptions::default()
    }
}

fn parts_per_layer(c: &s2act_compiler::Compiled) -> Vec<usize> {
    c.program.layers.iter().map(|l| l.parts.len()).collect()
}

#[test]
fn partition_a_1025_neuron_layer_needs_two_cores() {
    let c = compile(&mlp(&[4, 1025, 2]), &rate_options(), |_, _| {}).unwrap();
    // encoder (8: on/off pairs), the 1025 layer in two parts of 513 and 512, the readout.
    assert_eq!(parts_per_layer(&c), vec![1, 2, 1]);
    let hidden = &c.program.layers[1];
    assert_eq!(hidden.parts.iter().map(|p| p.len).collect::<Vec<_>>(), vec![513, 512]);
}

#[test]
fn partition_splits_fan_in_by_synapse_memory_as_the_formula_says() {
    // 1024 inputs into 1024 neurons: one axon with 1024 targets costs 16 × 576 = 9,216 bits,
    // so 1024 axons need 9,437,184 bits: 9 parts (LOIHI.md §3.5: ceil(9.4 Mbit / 1 Mbit)),
    // each of ceil(1024 / 9) = 114 neurons, whose axons cost 576 + 448 = 1,024 bits:
    // 1024 × 1024 bits = exactly one core's 1,048,576 bits.
    // The second hidden layer reads the first (1024 neurons); the first reads 4 inputs.
    let c = compile(&mlp(&[4, 1024, 1024, 10]), &rate_options(), |_, _| {}).unwrap();
    let hidden = &c.program.layers[2];
    assert_eq!(hidden.parts.len(), 9);
    assert_eq!(hidden.parts[0].len, 114);
    let table = PlacementTable::of(&c.program);
    let first = table.rows.iter().find(|r| r.layer == hidden.name).unwrap();
    assert_eq!(first.synapse_bits, 1_048_576);
    assert_eq!(first.input_axons, 1024);
}

#[test]
fn networks_that_do_not_fit_say_why_and_what_to_try() {
    let fail = |bytes: &[u8], board: Board| -> String {
        let options = CompileOptions {
            lower: LowerOptions { board, packing: false, quant: rate_input(), ..LowerOptions::default() },
            ..CompileOptions::default()
        };
        match compile(bytes, &options, |_, _| {}) {
            Ok(_) => "no error".into(),
            Err(e) => e.to_string(),
        }
    };
    // A fan-in beyond the 4096 input axons of a core (on/off pairs double the 2100 inputs).
    insta::assert_snapshot!("does_not_fit_fan_in", fail(&mlp(&[2100, 8, 2]), Board::preset("kapoho-bay").unwrap()));
    // More cores than the board has: a one-tile board of 4 cores, six parts without packing.
    let tiny = Board { name: "one-tile".into(), chips_x: 1, chips_y: 1, tiles_x: 1, tiles_y: 1, cores_per_tile: 4 };
    insta::assert_snapshot!("does_not_fit_cores", fail(&mlp(&[4, 1025, 1025, 2]), tiny));
}

#[test]
fn quantize_warns_when_outliers_set_a_layers_weight_scale() {
    let clean = compile(&mlp(&[8, 64, 4]), &CompileOptions::default(), |_, _| {}).unwrap();
    assert_eq!(clean.quant.warnings, Vec::<String>::new());
    assert!(clean.quant.layers.iter().all(|l| l.weight_outlier_ratio < 16.0), "{:?}", clean.quant.layers);
    let bad = compile(&mlp_with_outlier(&[8, 64, 4], Some(-1e6)), &CompileOptions::default(), |_, _| {}).unwrap();
    assert_eq!(bad.quant.warnings.len(), 1, "{:?}", bad.quant.warnings);
    let w = &bad.quant.warnings[0];
    assert!(w.starts_with("layer `/fc1/Gemm`: its largest |weight| is"), "{w}");
    assert!(w.contains("round to zero"), "{w}");
}
