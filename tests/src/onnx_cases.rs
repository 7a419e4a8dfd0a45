//! ONNX test models generated in Rust, in the shapes real exporters produce.
//!
//! Each case is a function from a seed to model bytes; `cargo run -p s2act-tests --bin
//! make-onnx-cases` writes them to `tests/cases/onnx/`, and a test checks that the committed
//! files match this code. The soft-ReLLIF subgraphs follow METHOD.md §2.7: `Gemm` with
//! `transB = 1`, torch's `Where(x > 20, x, Softplus(x))`, `log1p` as `Log(Add(·, 1))`, scalar
//! division as `Mul(Reciprocal(b), a)`, shared scalar initializers, and the two-branch safe
//! form with its `Where` on `x/γ > −20`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_ir::SoftRellif;
use s2act_ir::{DType, Dim};
use s2act_onnx::export::{ScalarPool, SoftRellifExport, SoftRellifForm, write_soft_rellif};
use s2act_onnx::{ModelBuilder, NodeAttr};

/// A generated case: its file stem and its bytes.
pub struct OnnxCase {
    /// File stem (`tests/cases/onnx/<name>.onnx`).
    pub name: &'static str,
    /// The serialized model.
    pub bytes: Vec<u8>,
}

fn batch() -> Dim {
    Dim::Sym("batch".into())
}

/// Orthogonal-ish random weights: uniform in ±1/√fan_in, seeded.
fn weights(rng: &mut ChaCha8Rng, out: usize, inp: usize) -> Vec<f32> {
    let s = 1.0 / (inp as f32).sqrt();
    (0..out * inp).map(|_| rng.random_range(-s..s)).collect()
}

fn biases(rng: &mut ChaCha8Rng, out: usize, lo: f32, hi: f32) -> Vec<f32> {
    (0..out).map(|_| rng.random_range(lo..hi)).collect()
}

/// Adds `Gemm(x, W, b)` with `transB = 1` (PyTorch's `nn.Linear`).
fn linear(
    m: &mut ModelBuilder,
    rng: &mut ChaCha8Rng,
    prefix: &str,
    x: &str,
    out: usize,
    inp: usize,
    bias: (f32, f32),
) -> String {
    linear_scaled(m, rng, prefix, x, out, inp, bias, 1.0)
}

/// [`linear`] with the weights multiplied by `scale`.
#[allow(clippy::too_many_arguments)] // a test-model helper: every argument is one layer property
fn linear_scaled(
    m: &mut ModelBuilder,
    rng: &mut ChaCha8Rng,
    prefix: &str,
    x: &str,
    out: usize,
    inp: usize,
    bias: (f32, f32),
    scale: f32,
) -> String {
    let (w, b, y) = (format!("{prefix}.weight"), format!("{prefix}.bias"), format!("/{prefix}/Gemm_output_0"));
    let values: Vec<f32> = weights(rng, out, inp).into_iter().map(|v| v * scale).collect();
    m.init_f32(&w, &[out, inp], &values);
    m.init_f32(&b, &[out], &biases(rng, out, bias.0, bias.1));
    m.named_node(
        &format!("/{prefix}/Gemm"),
        "Gemm",
        &[x, &w, &b],
        &[&y],
        &[("alpha", NodeAttr::Float(1.0)), ("beta", NodeAttr::Float(1.0)), ("transB", NodeAttr::Int(1))],
    );
    y
}

/// An MLP actor. `scale` shrinks the weights: the plain soft-ReLLIF formula underflows in
/// float32 below `y ≈ −0.3` (METHOD.md §2.5), where onnxruntime returns 0 and the true curve
/// (which s2act computes) does not, so plain-form cases keep their pre-activations above it.
fn actor(
    name: &'static str,
    sizes: &[usize],
    seed: u64,
    opset: i64,
    scale: f32,
    mut act: impl FnMut(&mut ModelBuilder, usize, &str, &mut ScalarPool) -> String,
) -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(seed);
    let mut m = ModelBuilder::new("main_graph", opset);
    m.producer("pytorch", "2.5.0");
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(sizes[0])]);
    let mut consts = ScalarPool::default();
    let mut x = "obs".to_string();
    for l in 0..sizes.len() - 1 {
        let last = l == sizes.len() - 2;
        // Hidden biases sit above the threshold so the plain form stays in its accurate range.
        let bias = if last { (-0.1, 0.1) } else { (0.9, 1.3) };
        x = linear_scaled(&mut m, rng, &format!("fc{}", l + 1), &x, sizes[l + 1], sizes[l], bias, scale);
        if !last {
            x = act(&mut m, l + 1, &x, &mut consts);
        }
    }
    m.named_node("/head/Identity", "Identity", &[&x], &["logits"], &[]);
    m.output("logits", DType::F32, &[batch(), Dim::Fixed(*sizes.last().expect("sizes"))]);
    OnnxCase { name, bytes: m.to_bytes() }
}

/// Every case, in a fixed order.
pub fn all_cases() -> Vec<OnnxCase> {
    vec![
        actor("actor-relu-6-64-64-5", &[6, 64, 64, 5], 1, 17, 1.0, |m, l, x, _| {
            let y = format!("/act{l}/Relu_output_0");
            m.named_node(&format!("/act{l}/Relu"), "Relu", &[x], &[&y], &[]);
            y
        }),
        actor("actor-soft-rellif-plain-30-64-64-5", &[30, 64, 64, 5], 2, 18, 0.25, |m, l, x, c| {
            let a = SoftRellifExport { form: SoftRellifForm::Plain, ..SoftRellifExport::PAPER };
            write_soft_rellif(m, &format!("act{l}"), x, a, c)
        }),
        actor("soft-rellif-sub-tauref-amplitude", &[4, 8, 3], 3, 17, 0.25, |m, l, x, c| {
            // nengo's LIFRate-like constants: τ_rc = amplitude = 0.02 share one initializer.
            let a = SoftRellifExport {
                params: SoftRellif { v_th: 1.5, gamma: 0.02, tau_m: 0.02, tau_ref: 0.002, amplitude: 0.02 },
                explicit_sub: true,
                form: SoftRellifForm::Plain,
            };
            write_soft_rellif(m, &format!("act{l}"), x, a, c)
        }),
        actor("soft-rellif-two-branch", &[6, 16, 16, 5], 4, 18, 1.0, |m, l, x, c| {
            // The safe form with the branch `Where` on the denominators (the Python cases put it
            // on the rates), τ_ref and an amplitude.
            let a = SoftRellifExport {
                params: SoftRellif { tau_ref: 0.01, amplitude: 1.5, ..SoftRellif::PAPER },
                ..SoftRellifExport::PAPER
            };
            write_soft_rellif(m, &format!("act{l}"), x, a, c)
        }),
        matmul_add(),
        scalar_folding(),
        shape_ops(),
        model_function(),
        unsupported_ops(),
        constant_nodes(),
    ]
}

fn matmul_add() -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(5);
    let mut m = ModelBuilder::new("matmul_add", 13);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(4)]);
    m.init_f32("w1", &[4, 6], &weights(rng, 4, 6));
    m.init_f32("b1", &[6], &biases(rng, 6, -0.5, 0.5));
    m.init_f32("w2", &[6, 3], &weights(rng, 6, 3));
    m.init_f32("b2", &[1, 3], &biases(rng, 3, -0.5, 0.5));
    m.named_node("/l1/MatMul", "MatMul", &["obs", "w1"], &["h0"], &[]);
    m.named_node("/l1/Add", "Add", &["b1", "h0"], &["h1"], &[]);
    m.named_node("/l1/Relu", "Relu", &["h1"], &["h2"], &[]);
    m.named_node("/l2/MatMul", "MatMul", &["h2", "w2"], &["h3"], &[]);
    m.named_node("/l2/Add", "Add", &["h3", "b2"], &["out"], &[]);
    m.output("out", DType::F32, &[batch(), Dim::Fixed(3)]);
    OnnxCase { name: "matmul-add-relu", bytes: m.to_bytes() }
}

fn scalar_folding() -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(6);
    let mut m = ModelBuilder::new("scalars", 17);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(3)]);
    // Observation normalization written out: (obs − μ) / σ, then two linear layers with no
    // activation between them (fused), a scalar scale, a division and a negation.
    m.init_f32("mu", &[3], &[0.5, -0.25, 1.0]);
    m.init_f32("sigma", &[3], &[2.0, 0.5, 4.0]);
    m.named_node("/norm/Sub", "Sub", &["obs", "mu"], &["n0"], &[]);
    m.named_node("/norm/Div", "Div", &["n0", "sigma"], &["n1"], &[]);
    let y = linear(&mut m, rng, "fc1", "n1", 5, 3, (-0.2, 0.2));
    let z = linear(&mut m, rng, "fc2", &y, 4, 5, (-0.2, 0.2));
    m.init_f32("two", &[], &[2.0]);
    m.init_f32("four", &[], &[4.0]);
    m.named_node("/scale/Mul", "Mul", &["two", &z], &["s0"], &[]);
    m.named_node("/scale/Div", "Div", &["s0", "four"], &["s1"], &[]);
    m.named_node("/scale/Neg", "Neg", &["s1"], &["s2"], &[]);
    m.named_node("/act/Relu", "Relu", &["s2"], &["s3"], &[]);
    let out = linear(&mut m, rng, "fc3", "s3", 2, 4, (-0.2, 0.2));
    m.named_node("/out/Identity", "Identity", &[&out], &["action_mean"], &[]);
    m.output("action_mean", DType::F32, &[batch(), Dim::Fixed(2)]);
    OnnxCase { name: "scalar-and-normalization-folding", bytes: m.to_bytes() }
}

fn shape_ops() -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(7);
    let mut m = ModelBuilder::new("shapes", 13);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(2), Dim::Fixed(3)]);
    // x.view(x.size(0), -1) as the TorchScript exporter writes it.
    m.named_node("/Shape", "Shape", &["obs"], &["shape"], &[]);
    m.init_i64("zero", &[], &[0]);
    m.named_node("/Gather", "Gather", &["shape", "zero"], &["n"], &[("axis", NodeAttr::Int(0))]);
    m.init_i64("axes0", &[1], &[0]);
    m.named_node("/Unsqueeze", "Unsqueeze", &["n", "axes0"], &["n1"], &[]);
    m.init_i64("minus1", &[1], &[-1]);
    m.named_node("/Concat", "Concat", &["n1", "minus1"], &["target"], &[("axis", NodeAttr::Int(0))]);
    m.named_node("/Reshape", "Reshape", &["obs", "target"], &["flat"], &[]);
    m.named_node("/Cast", "Cast", &["flat"], &["flat32"], &[("to", NodeAttr::Int(1))]);
    let h = linear(&mut m, rng, "fc1", "flat32", 4, 6, (-0.2, 0.2));
    m.named_node("/Flatten", "Flatten", &[&h], &["h2"], &[("axis", NodeAttr::Int(1))]);
    // A constant built at compile time: ConstantOfShape of a constant shape, then Cast.
    m.init_i64("shape4", &[1], &[4]);
    m.named_node(
        "/ConstantOfShape",
        "ConstantOfShape",
        &["shape4"],
        &["ones_i"],
        &[("value", NodeAttr::TensorI64(vec![1], vec![1]))],
    );
    m.named_node("/Cast_1", "Cast", &["ones_i"], &["ones"], &[("to", NodeAttr::Int(1))]);
    m.named_node("/Add", "Add", &["h2", "ones"], &["h3"], &[]);
    m.named_node("/Relu", "Relu", &["h3"], &["h4"], &[]);
    let out = linear(&mut m, rng, "fc2", "h4", 2, 4, (-0.2, 0.2));
    m.named_node("/Identity", "Identity", &[&out], &["out"], &[]);
    m.output("out", DType::F32, &[batch(), Dim::Fixed(2)]);
    OnnxCase { name: "shape-arithmetic", bytes: m.to_bytes() }
}

fn model_function() -> OnnxCase {
    use s2act_onnx::node_proto;
    let rng = &mut ChaCha8Rng::seed_from_u64(8);
    let mut m = ModelBuilder::new("with_function", 18);
    m.opset("ai.s2act", 1);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(3)]);
    // SoftReLLIF as a model-local function with attributes gamma (default 0.003) and v_th.
    let body = vec![
        node_proto("c_gamma", "Constant", &[], &["gamma"], &[("value_float", NodeAttr::Ref("gamma".into(), 1))]),
        node_proto("c_vth", "Constant", &[], &["vth"], &[("value_float", NodeAttr::Ref("v_th".into(), 1))]),
        node_proto("c_one", "Constant", &[], &["one"], &[("value_float", NodeAttr::Float(1.0))]),
        node_proto("sub", "Sub", &["x", "vth"], &["y"], &[]),
        node_proto("div", "Div", &["y", "gamma"], &["s"], &[]),
        node_proto("sp", "Softplus", &["s"], &["sp"], &[]),
        node_proto("mul", "Mul", &["sp", "gamma"], &["z"], &[]),
        node_proto("div2", "Div", &["vth", "z"], &["q"], &[]),
        node_proto("add", "Add", &["q", "one"], &["q1"], &[]),
        node_proto("log", "Log", &["q1"], &["l"], &[]),
        node_proto("rec", "Reciprocal", &["l"], &["r"], &[]),
    ];
    m.function("ai.s2act", "SoftReLLIF", &["x"], &["r"], body, &["v_th"], &[("gamma", NodeAttr::Float(0.003))]);
    // Biases well above V_th = 0.5: the body is the plain formula, exact only above y ≈ −0.3.
    let h = linear(&mut m, rng, "fc1", "obs", 8, 3, (1.5, 2.5));
    m.domain_node("ai.s2act", "SoftReLLIF", &[&h], &["h1"], &[("v_th", NodeAttr::Float(0.5))]);
    let out = linear(&mut m, rng, "fc2", "h1", 2, 8, (-0.1, 0.1));
    m.named_node("/Identity", "Identity", &[&out], &["logits"], &[]);
    m.output("logits", DType::F32, &[batch(), Dim::Fixed(2)]);
    OnnxCase { name: "model-local-function", bytes: m.to_bytes() }
}

fn unsupported_ops() -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(9);
    let mut m = ModelBuilder::new("unsupported", 17);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(4)]);
    let h = linear(&mut m, rng, "fc1", "obs", 4, 4, (-0.2, 0.2));
    m.named_node("/LeakyRelu", "LeakyRelu", &[&h], &["h1"], &[("alpha", NodeAttr::Float(0.01))]);
    m.init_f32("ln_scale", &[4], &[1.0; 4]);
    m.named_node(
        "/LayerNorm",
        "LayerNormalization",
        &["h1", "ln_scale"],
        &["h2"],
        &[("epsilon", NodeAttr::Float(1e-5))],
    );
    let out = linear(&mut m, rng, "fc2", "h2", 2, 4, (-0.2, 0.2));
    m.named_node("/Identity", "Identity", &[&out], &["logits"], &[]);
    m.output("logits", DType::F32, &[batch(), Dim::Fixed(2)]);
    OnnxCase { name: "unsupported-operators", bytes: m.to_bytes() }
}

fn constant_nodes() -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(10);
    let mut m = ModelBuilder::new("constants", 21);
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(2)]);
    m.named_node("/w", "Constant", &[], &["w"], &[("value", NodeAttr::TensorF32(vec![3, 2], weights(rng, 3, 2)))]);
    m.named_node("/b", "Constant", &[], &["b"], &[("value_floats", NodeAttr::Floats(biases(rng, 3, -0.5, 0.5)))]);
    m.named_node(
        "/Gemm",
        "Gemm",
        &["obs", "w", "b"],
        &["h"],
        &[("transB", NodeAttr::Int(1)), ("alpha", NodeAttr::Float(0.5))],
    );
    m.named_node("/Relu", "Relu", &["h"], &["out"], &[]);
    m.output("out", DType::F32, &[batch(), Dim::Fixed(3)]);
    OnnxCase { name: "constant-nodes-opset-21", bytes: m.to_bytes() }
}

/// Malformed models for the error snapshots: `(name, bytes)`.
pub fn error_cases() -> Vec<(&'static str, Vec<u8>)> {
    let good = all_cases().remove(0).bytes;
    let simple = |f: &dyn Fn(&mut ModelBuilder)| {
        let mut m = ModelBuilder::new("bad", 17);
        m.input("obs", DType::F32, &[batch(), Dim::Fixed(4)]);
        f(&mut m);
        m.to_bytes()
    };
    let gemm = |m: &mut ModelBuilder, w: &[usize]| {
        let n: usize = w.iter().product();
        m.init_f32("w", w, &vec![0.5; n]);
        m.named_node("/fc/Gemm", "Gemm", &["obs", "w"], &["y"], &[("transB", NodeAttr::Int(1))]);
    };
    vec![
        ("not-onnx", b"this is a text file, not an ONNX model\n".to_vec()),
        ("empty-file", Vec::new()),
        ("truncated", good[..good.len() / 2].to_vec()),
        ("ir-version-too-old", {
            let mut m = ModelBuilder::new("old", 17);
            m.ir_version(3).input("obs", DType::F32, &[Dim::Fixed(4)]).output("obs", DType::F32, &[Dim::Fixed(4)]);
            m.to_bytes()
        }),
        ("opset-too-old", {
            let mut m = ModelBuilder::new("old", 11);
            m.input("obs", DType::F32, &[Dim::Fixed(4)]).output("obs", DType::F32, &[Dim::Fixed(4)]);
            m.to_bytes()
        }),
        (
            "missing-initializer",
            simple(&|m| {
                m.named_node("/fc1/Gemm", "Gemm", &["obs", "fc1.weight"], &["y"], &[("transB", NodeAttr::Int(1))]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
            }),
        ),
        (
            "shape-mismatch",
            simple(&|m| {
                gemm(m, &[3, 5]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
            }),
        ),
        (
            "graph-output-mismatch",
            simple(&|m| {
                gemm(m, &[3, 4]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(7)]);
            }),
        ),
        (
            "bad-attribute",
            simple(&|m| {
                m.named_node("/Flatten", "Flatten", &["obs"], &["y"], &[("axis", NodeAttr::Int(7))]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(4)]);
            }),
        ),
        (
            "bad-initializer",
            simple(&|m| {
                let mut t = s2act_onnx::tensor_f32("w", &[3, 4], &[0.0; 12]);
                t.raw_data.truncate(20);
                m.init_raw(t);
                m.named_node("/fc/Gemm", "Gemm", &["obs", "w"], &["y"], &[("transB", NodeAttr::Int(1))]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
            }),
        ),
        (
            "cycle",
            simple(&|m| {
                m.named_node("/a", "Add", &["obs", "c"], &["a"], &[]);
                m.named_node("/b", "Relu", &["a"], &["b"], &[]);
                m.named_node("/c", "Tanh", &["b"], &["c"], &[]);
                m.output("c", DType::F32, &[batch(), Dim::Fixed(4)]);
            }),
        ),
        (
            "duplicate-output",
            simple(&|m| {
                m.named_node("/a", "Relu", &["obs"], &["y"], &[]);
                m.named_node("/b", "Tanh", &["obs"], &["y"], &[]);
                m.output("y", DType::F32, &[batch(), Dim::Fixed(4)]);
            }),
        ),
        (
            "unsupported-operators",
            all_cases().into_iter().find(|c| c.name == "unsupported-operators").expect("case exists").bytes,
        ),
    ]
}
