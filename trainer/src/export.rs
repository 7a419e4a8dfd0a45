//! ONNX export of the trained actor (opset 18, standard operators only): input `obs`
//! `[batch, obs_dim]` in raw environment units, output `logits` (categorical heads) or
//! `action_mean` (Gaussian head), written with the compiler's ONNX helpers so that its
//! recognizer reads every hidden layer back as one `soft_rellif` op.
//!
//! Observation normalization is folded into the first layer (`W₁' = W₁·diag(1/σ)`,
//! `b₁' = b₁ − W₁(μ/σ)`, METHOD.md §3.5). The clip of normalized observations to ±`obs_clip`
//! cannot be folded into a linear layer; the raw-unit bounds it implies (`μ ± clip·σ`) are
//! recorded in the metadata (`s2act.obs_clip_low`, `s2act.obs_clip_high`) for the host to
//! apply. The threshold shift of soft-ReLLIF (`act(z) = ρ'(z + V_th)`) is not written: the
//! Gemm outputs `y = z` and the activation is written in its `y` form, which the compiler
//! reads as `ρ'(y + V_th)`.

use s2act_ir::{DType, Dim};
use s2act_onnx::ModelBuilder;
use s2act_onnx::NodeAttr;
use s2act_onnx::export::{ScalarPool, SoftRellifExport, SoftRellifForm, write_linear, write_soft_rellif};

use crate::activation::Activation;
use crate::head::Head;
use crate::model::{DenseLayer, NetSnapshot};
use crate::normalize::ObsNormalizer;
use s2act_envs::ObsLayout;

/// The ONNX opset written.
pub const OPSET: i64 = 18;

/// What the exported model records about itself.
#[derive(Clone, Debug)]
pub struct ExportInfo<'a> {
    /// Scenario name (`ctf-1v1`, ...).
    pub env: &'a str,
    /// The environment configuration, as JSON.
    pub env_config_json: String,
    /// Names of the observation values.
    pub obs_layout: &'a ObsLayout,
    /// The head.
    pub head: &'a Head,
    /// The training configuration, as JSON.
    pub train_config_json: String,
    /// The Gaussian head's log standard deviations (for sampled evaluation).
    pub log_std: Option<&'a [f32]>,
}

/// The name of the model's output for a head.
pub fn output_name(head: &Head) -> &'static str {
    match head {
        Head::Categorical { .. } | Head::MultiCategorical { .. } => "logits",
        Head::Continuous { .. } => "action_mean",
    }
}

/// The actor's dense layers with the observation normalization folded into the first one.
pub fn fold_normalization(actor: &NetSnapshot, norm: Option<&ObsNormalizer>) -> Vec<DenseLayer> {
    let mut layers = actor.layers.clone();
    if let (Some(norm), Some(first)) = (norm, layers.first_mut()) {
        let std = norm.std();
        let n_in = first.n_in();
        for (o, b) in first.bias.iter_mut().enumerate() {
            let row = &mut first.weight[o * n_in..(o + 1) * n_in];
            let mut shift = 0.0f64;
            for (i, w) in row.iter_mut().enumerate() {
                shift += f64::from(*w) * norm.rms.mean[i] / std[i];
                *w = (f64::from(*w) / std[i]) as f32;
            }
            *b = (f64::from(*b) - shift) as f32;
        }
    }
    layers
}

fn json_floats(v: impl Iterator<Item = f64>) -> String {
    let items: Vec<String> = v.map(|x| format!("{}", x as f32)).collect();
    format!("[{}]", items.join(","))
}

/// Writes the actor as an ONNX model and returns its bytes.
pub fn export_actor(actor: &NetSnapshot, norm: Option<&ObsNormalizer>, info: &ExportInfo) -> Vec<u8> {
    let layers = fold_normalization(actor, norm);
    let obs_dim = layers[0].n_in();
    let mut m = ModelBuilder::new("s2act_actor", OPSET);
    m.producer("s2act", env!("CARGO_PKG_VERSION"));
    m.input("obs", DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(obs_dim)]);
    let out_name = output_name(info.head);
    m.output(out_name, DType::F32, &[Dim::Sym("batch".into()), Dim::Fixed(layers.last().map_or(0, |l| l.n_out()))]);
    let mut pool = ScalarPool::default();
    let mut x = "obs".to_string();
    let last = layers.len() - 1;
    for (i, layer) in layers.iter().enumerate() {
        if i == last {
            write_head(&mut m, &x, layer, out_name);
            break;
        }
        let prefix = format!("actor/{i}");
        let z = write_linear(&mut m, &prefix, &x, &layer.weight, &layer.bias);
        x = match actor.activation {
            Activation::SoftRellif(p) => {
                let a = SoftRellifExport { params: p, explicit_sub: false, form: SoftRellifForm::TwoBranch };
                write_soft_rellif(&mut m, &format!("actor/{i}/act"), &z, a, &mut pool)
            }
            Activation::Relu => unary(&mut m, "Relu", &prefix, &z),
            Activation::Tanh => unary(&mut m, "Tanh", &prefix, &z),
        };
    }
    metadata(&mut m, actor, norm, info);
    m.to_bytes()
}

fn unary(m: &mut ModelBuilder, op: &str, prefix: &str, x: &str) -> String {
    let y = format!("/{prefix}/{op}_output_0");
    m.named_node(&format!("/{prefix}/{op}"), op, &[x], &[&y], &[]);
    y
}

/// The last layer, a `Gemm` writing the graph output directly.
fn write_head(m: &mut ModelBuilder, x: &str, layer: &DenseLayer, out: &str) {
    let (w, b) = ("actor.head.weight", "actor.head.bias");
    m.init_f32(w, &[layer.n_out(), layer.n_in()], &layer.weight);
    m.init_f32(b, &[layer.n_out()], &layer.bias);
    let attrs = [("alpha", NodeAttr::Float(1.0)), ("beta", NodeAttr::Float(1.0)), ("transB", NodeAttr::Int(1))];
    m.named_node("/actor/head/Gemm", "Gemm", &[x, w, b], &[out], &attrs);
}

fn metadata(m: &mut ModelBuilder, actor: &NetSnapshot, norm: Option<&ObsNormalizer>, info: &ExportInfo) {
    let names: Vec<String> = info.obs_layout.names.iter().map(|n| format!("{n:?}")).collect();
    m.metadata("s2act.version", env!("CARGO_PKG_VERSION"));
    m.metadata("s2act.env", info.env);
    m.metadata("s2act.env_config", &info.env_config_json);
    m.metadata("s2act.obs_layout", &format!("[{}]", names.join(",")));
    m.metadata("s2act.obs_description", &info.obs_layout.description);
    m.metadata("s2act.head", &info.head.to_string());
    m.metadata("s2act.output", output_name(info.head));
    let (kind, params) = match actor.activation {
        Activation::SoftRellif(p) => (
            "soft-rellif",
            format!(
                "{{\"v_th\":{},\"gamma\":{},\"tau_m\":{},\"tau_ref\":{},\"threshold_at\":\"z=0 (act(z) = rho'(z + v_th))\"}}",
                p.v_th, p.gamma, p.tau_m, p.tau_ref
            ),
        ),
        Activation::Relu => ("relu", "{}".to_string()),
        Activation::Tanh => ("tanh", "{}".to_string()),
    };
    m.metadata("s2act.activation", kind);
    m.metadata("s2act.activation_params", &params);
    m.metadata("s2act.train_config", &info.train_config_json);
    if let Some(ls) = info.log_std {
        m.metadata("s2act.log_std", &json_floats(ls.iter().map(|&v| f64::from(v))));
    }
    match norm {
        Some(n) => {
            let std = n.std();
            m.metadata("s2act.obs_normalization", "folded into the first Gemm; clip raw observations on the host");
            let lo = n.rms.mean.iter().zip(&std).map(|(mu, s)| mu - n.clip * s);
            let hi = n.rms.mean.iter().zip(&std).map(|(mu, s)| mu + n.clip * s);
            m.metadata("s2act.obs_clip_low", &json_floats(lo));
            m.metadata("s2act.obs_clip_high", &json_floats(hi));
        }
        None => {
            m.metadata("s2act.obs_normalization", "none");
        }
    }
}
