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
use s2act_compiler::onnx::{ModelBuilder, NodeAttr};
use s2act_ir::{DType, Dim};

/// A generated case: its file stem and its bytes.
pub struct OnnxCase {
    /// File stem (`tests/cases/onnx/<name>.onnx`).
    pub name: &'static str,
    /// The serialised model.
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

/// Parameters of one exported soft-ReLLIF activation.
#[derive(Clone, Copy)]
pub struct Act {
    /// Threshold.
    pub v_th: f32,
    /// Softening.
    pub gamma: f32,
    /// Membrane time constant.
    pub tau_m: f32,
    /// Refractory period (0 is dropped by the exporter).
    pub tau_ref: f32,
    /// Amplitude (1 is dropped).
    pub amplitude: f32,
    /// Whether the threshold shift is an explicit `Sub` (else it is folded into the bias).
    pub explicit_sub: bool,
}

impl Act {
    /// The paper's parameters with V_th = 1, shift folded into the bias.
    pub const PAPER: Act =
        Act { v_th: 1.0, gamma: 0.003, tau_m: 1.0, tau_ref: 0.0, amplitude: 1.0, explicit_sub: false };
}

/// `y = I − V_th` (a `Sub` or nothing), then the plain form; returns the output name. Scalar
/// initializers are shared through `consts` by value, as torch merges equal constants.
fn soft_rellif_plain(m: &mut ModelBuilder, p: &str, x: &str, a: Act, consts: &mut Vec<(f32, String)>) -> String {
    let mut scalar = |m: &mut ModelBuilder, v: f32| -> String {
        if let Some((_, n)) = consts.iter().find(|(c, _)| c.to_bits() == v.to_bits()) {
            return n.clone();
        }
        let n = format!("scalar_{}", consts.len());
        m.init_f32(&n, &[], &[v]);
        consts.push((v, n.clone()));
        n
    };
    let out = |s: &str| format!("/{p}/{s}_output_0");
    let y = if a.explicit_sub {
        let v = scalar(m, a.v_th);
        m.named_node(&format!("/{p}/Sub"), "Sub", &[x, &v], &[&out("Sub")], &[]);
        out("Sub")
    } else {
        x.to_string()
    };
    let g = scalar(m, a.gamma);
    m.named_node(&format!("/{p}/Div"), "Div", &[&y, &g], &[&out("Div")], &[]);
    let twenty = scalar(m, 20.0);
    m.named_node(&format!("/{p}/Greater"), "Greater", &[&out("Div"), &twenty], &[&out("Greater")], &[]);
    m.named_node(&format!("/{p}/Softplus"), "Softplus", &[&out("Div")], &[&out("Softplus")], &[]);
    m.named_node(
        &format!("/{p}/Where"),
        "Where",
        &[&out("Greater"), &out("Div"), &out("Softplus")],
        &[&out("Where")],
        &[],
    );
    m.named_node(&format!("/{p}/Mul"), "Mul", &[&g, &out("Where")], &[&out("Mul")], &[]);
    m.named_node(&format!("/{p}/Reciprocal"), "Reciprocal", &[&out("Mul")], &[&out("Reciprocal")], &[]);
    let frac = if a.v_th == 1.0 {
        out("Reciprocal")
    } else {
        let v = scalar(m, a.v_th);
        m.named_node(&format!("/{p}/Mul_vth"), "Mul", &[&out("Reciprocal"), &v], &[&out("Mul_vth")], &[]);
        out("Mul_vth")
    };
    let one = scalar(m, 1.0);
    m.named_node(&format!("/{p}/Add"), "Add", &[&frac, &one], &[&out("Add")], &[]);
    m.named_node(&format!("/{p}/Log"), "Log", &[&out("Add")], &[&out("Log")], &[]);
    let tm = scalar(m, a.tau_m);
    m.named_node(&format!("/{p}/Mul_1"), "Mul", &[&out("Log"), &tm], &[&out("Mul_1")], &[]);
    let den = if a.tau_ref == 0.0 {
        out("Mul_1")
    } else {
        let tr = scalar(m, a.tau_ref);
        m.named_node(&format!("/{p}/Add_1"), "Add", &[&tr, &out("Mul_1")], &[&out("Add_1")], &[]);
        out("Add_1")
    };
    m.named_node(&format!("/{p}/Reciprocal_1"), "Reciprocal", &[&den], &[&out("Reciprocal_1")], &[]);
    if a.amplitude == 1.0 {
        return out("Reciprocal_1");
    }
    let amp = scalar(m, a.amplitude);
    m.named_node(&format!("/{p}/Mul_2"), "Mul", &[&out("Reciprocal_1"), &amp], &[&out("Mul_2")], &[]);
    out("Mul_2")
}

/// The two-branch safe form (METHOD.md §2.3), as the dynamo exporter writes nengo-dl's
/// `SoftLIFRate`: `Where(s > −20, 1/(τ_m·log1p(V_th/(γ·sp))), 1/(τ_m·(ln V_th − ln γ − s)))`
/// with the constant branch broadcast through `Shape`/`Expand`.
fn soft_rellif_branch(m: &mut ModelBuilder, p: &str, x: &str, a: Act, consts: &mut Vec<(f32, String)>) -> String {
    let out = |s: &str| format!("/{p}/{s}_output_0");
    let plain = soft_rellif_plain(m, &format!("{p}/a"), x, Act { amplitude: 1.0, ..a }, consts);
    let s = format!("/{p}/a/Div_output_0");
    let minus20 = format!("{p}.minus20");
    m.init_f32(&minus20, &[], &[-20.0]);
    m.named_node(&format!("/{p}/Greater"), "Greater", &[&s, &minus20], &[&out("Greater")], &[]);
    let c0 = format!("{p}.log_vth_minus_log_gamma");
    m.init_f32(&c0, &[], &[(f64::from(a.v_th).ln() - f64::from(a.gamma).ln()) as f32]);
    m.named_node(&format!("/{p}/Shape"), "Shape", &[&s], &[&out("Shape")], &[]);
    m.named_node(&format!("/{p}/Expand"), "Expand", &[&c0, &out("Shape")], &[&out("Expand")], &[]);
    m.named_node(&format!("/{p}/Neg"), "Neg", &[&s], &[&out("Neg")], &[]);
    m.named_node(&format!("/{p}/Add"), "Add", &[&out("Expand"), &out("Neg")], &[&out("Add")], &[]);
    let tm = consts.iter().find(|(c, _)| c.to_bits() == a.tau_m.to_bits()).expect("τ_m is shared").1.clone();
    m.named_node(&format!("/{p}/Mul"), "Mul", &[&out("Add"), &tm], &[&out("Mul")], &[]);
    m.named_node(&format!("/{p}/Reciprocal"), "Reciprocal", &[&out("Mul")], &[&out("Reciprocal")], &[]);
    m.named_node(
        &format!("/{p}/Where"),
        "Where",
        &[&out("Greater"), &plain, &out("Reciprocal")],
        &[&out("Where")],
        &[],
    );
    out("Where")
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
    mut act: impl FnMut(&mut ModelBuilder, usize, &str, &mut Vec<(f32, String)>) -> String,
) -> OnnxCase {
    let rng = &mut ChaCha8Rng::seed_from_u64(seed);
    let mut m = ModelBuilder::new("main_graph", opset);
    m.producer("pytorch", "2.5.0");
    m.input("obs", DType::F32, &[batch(), Dim::Fixed(sizes[0])]);
    let mut consts = Vec::new();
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
            soft_rellif_plain(m, &format!("act{l}"), x, Act::PAPER, c)
        }),
        actor("soft-rellif-sub-tauref-amplitude", &[4, 8, 3], 3, 17, 0.25, |m, l, x, c| {
            // nengo's LIFRate-like constants: τ_rc = amplitude = 0.02 share one initializer.
            let a = Act { v_th: 1.5, gamma: 0.02, tau_m: 0.02, tau_ref: 0.002, amplitude: 0.02, explicit_sub: true };
            soft_rellif_plain(m, &format!("act{l}"), x, a, c)
        }),
        actor("soft-rellif-two-branch", &[6, 16, 16, 5], 4, 18, 1.0, |m, l, x, c| {
            soft_rellif_branch(m, &format!("act{l}"), x, Act::PAPER, c)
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
    // Observation normalisation written out: (obs − μ) / σ, then two linear layers with no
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
    OnnxCase { name: "scalar-and-normalisation-folding", bytes: m.to_bytes() }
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
    use s2act_compiler::onnx::node_proto;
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
        ("missing-initializer", simple(&|m| {
            m.named_node("/fc1/Gemm", "Gemm", &["obs", "fc1.weight"], &["y"], &[("transB", NodeAttr::Int(1))]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
        })),
        ("shape-mismatch", simple(&|m| {
            gemm(m, &[3, 5]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
        })),
        ("graph-output-mismatch", simple(&|m| {
            gemm(m, &[3, 4]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(7)]);
        })),
        ("bad-attribute", simple(&|m| {
            m.named_node("/Flatten", "Flatten", &["obs"], &["y"], &[("axis", NodeAttr::Int(7))]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(4)]);
        })),
        ("bad-initializer", simple(&|m| {
            let mut t = s2act_compiler::onnx::tensor_f32("w", &[3, 4], &[0.0; 12]);
            t.raw_data.truncate(20);
            m.init_raw(t);
            m.named_node("/fc/Gemm", "Gemm", &["obs", "w"], &["y"], &[("transB", NodeAttr::Int(1))]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(3)]);
        })),
        ("cycle", simple(&|m| {
            m.named_node("/a", "Add", &["obs", "c"], &["a"], &[]);
            m.named_node("/b", "Relu", &["a"], &["b"], &[]);
            m.named_node("/c", "Tanh", &["b"], &["c"], &[]);
            m.output("c", DType::F32, &[batch(), Dim::Fixed(4)]);
        })),
        ("duplicate-output", simple(&|m| {
            m.named_node("/a", "Relu", &["obs"], &["y"], &[]);
            m.named_node("/b", "Tanh", &["obs"], &["y"], &[]);
            m.output("y", DType::F32, &[batch(), Dim::Fixed(4)]);
        })),
        ("unsupported-operators", all_cases().into_iter().find(|c| c.name == "unsupported-operators").expect("case exists").bytes),
    ]
}
