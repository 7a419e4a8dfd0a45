//! The exported actor: the compiler recognizes every hidden soft-ReLLIF layer with the run's
//! parameters, its reference interpreter gives the trainer's burn forward within 1e-5, the
//! observation normalization is folded correctly, and the baselines export as `Relu` / `Tanh`.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use s2act_envs::ObsLayout;
use s2act_ir::Op;
use s2act_trainer::activation::{Activation, SoftRellif};
use s2act_trainer::export::{ExportInfo, export_actor};
use s2act_trainer::head::Head;
use s2act_trainer::model::{NamedParam, NetShape, NetSnapshot, actor_forward};
use s2act_trainer::normalize::ObsNormalizer;

/// Initialized parameters with non-zero biases (trained layers have them).
fn params(shape: &NetShape, seed: u64) -> Vec<NamedParam> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut p = shape.init_params(&mut rng);
    for q in &mut p {
        if q.name.ends_with("bias") {
            q.values.iter_mut().for_each(|v| *v = rng.random_range(-0.5..0.5));
        }
        if q.name.contains("head.weight") {
            q.values.iter_mut().for_each(|v| *v *= 50.0);
        }
    }
    p
}

fn rows(n: usize, d: usize, seed: u64, scale: f32) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..n).map(|_| (0..d).map(|_| scale * rng.random_range(-1.0f32..1.0)).collect()).collect()
}

fn info<'a>(layout: &'a ObsLayout, head: &'a Head) -> ExportInfo<'a> {
    ExportInfo {
        env: "ctf-1v1",
        env_config_json: "{}".into(),
        obs_layout: layout,
        head,
        train_config_json: "{}".into(),
        log_std: None,
    }
}

/// The trainer's own forward (burn).
fn burn_forward(shape: &NetShape, p: &[NamedParam], act: Activation, x: &[Vec<f32>]) -> Vec<Vec<f32>> {
    actor_forward(shape, p, act, x)
}

fn max_rel_err(a: &[Vec<f32>], b: &[Vec<f32>]) -> f64 {
    let scale = b.iter().flatten().fold(1.0f64, |m, &v| m.max(f64::from(v).abs()));
    a.iter().flatten().zip(b.iter().flatten()).map(|(&x, &y)| f64::from(x - y).abs()).fold(0.0, f64::max) / scale
}

fn layout(d: usize) -> ObsLayout {
    ObsLayout { names: (0..d).map(|i| format!("x{i}")).collect(), description: "test".into() }
}

#[test]
fn compiler_recognizes_every_soft_rellif_layer_and_matches_the_trainer() {
    let shape = NetShape { obs_dim: 6, hidden: vec![64, 64], n_outputs: 5, gaussian: false, popsan: None };
    for rellif in [SoftRellif::PAPER, SoftRellif { v_th: 1.5, gamma: 0.01, tau_m: 0.5, tau_ref: 0.0, amplitude: 1.0 }] {
        let act = Activation::SoftRellif(rellif);
        let p = params(&shape, 7);
        let actor = NetSnapshot::from_params(&p, "actor", act);
        let (layout, head) = (layout(6), Head::Categorical { n: 5 });
        let bytes = export_actor(&actor, None, &info(&layout, &head));
        let graph = s2act_compiler::import(&bytes).unwrap();
        let found: Vec<_> = graph
            .node_ids()
            .into_iter()
            .filter_map(|id| match &graph[id].op {
                Op::SoftRellif(s) => Some(*s),
                _ => None,
            })
            .collect();
        assert_eq!(found.len(), 2, "expected two soft_rellif ops:\n{graph}");
        for s in found {
            let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
            assert!(close(s.v_th, rellif.v_th) && close(s.gamma, rellif.gamma), "{s:?} vs {rellif:?}");
            assert!(close(s.tau_m, rellif.tau_m) && s.tau_ref == 0.0 && s.amplitude == 1.0, "{s:?}");
        }
        assert_eq!(graph.metadata.get("s2act.activation").map(String::as_str), Some("soft-rellif"));
        assert_eq!(graph.metadata.get("s2act.head").map(String::as_str), Some("categorical[5]"));
        // Inputs far beyond the training range exercise both branches of the activation.
        let x = rows(64, 6, 1, 30.0);
        let ours = s2act_compiler::interp::eval_rows(&graph, &x).unwrap().remove(0);
        let trainer = burn_forward(&shape, &p, act, &x);
        assert!(max_rel_err(&ours, &trainer) < 1e-5, "interpreter vs burn: {}", max_rel_err(&ours, &trainer));
        let snapshot: Vec<Vec<f32>> = x.iter().map(|r| actor.forward(r)).collect();
        assert!(max_rel_err(&snapshot, &trainer) < 1e-5, "snapshot vs burn: {}", max_rel_err(&snapshot, &trainer));
    }
}

#[test]
fn normalization_is_folded_into_the_first_layer() {
    let shape = NetShape { obs_dim: 18, hidden: vec![64, 64], n_outputs: 2, gaussian: true, popsan: None };
    let p = params(&shape, 9);
    let act = Activation::SoftRellif(SoftRellif::PAPER);
    let actor = NetSnapshot::from_params(&p, "actor", act);
    let mut norm = ObsNormalizer::new(18, 10.0);
    for r in rows(500, 18, 4, 3.0) {
        let shifted: Vec<f32> = r.iter().enumerate().map(|(i, v)| v * (1.0 + i as f32) + i as f32).collect();
        norm.rms.update_one(&shifted);
    }
    let (layout, head) = (layout(18), Head::Continuous { dim: 2 });
    let mut i = info(&layout, &head);
    i.log_std = Some(&[0.0, -0.5]);
    let bytes = export_actor(&actor, Some(&norm), &i);
    let graph = s2act_compiler::import(&bytes).unwrap();
    assert_eq!(graph.outputs.len(), 1);
    assert!(graph.metadata.contains_key("s2act.obs_clip_low") && graph.metadata.contains_key("s2act.log_std"));
    let raw: Vec<Vec<f32>> = rows(64, 18, 5, 3.0)
        .into_iter()
        .map(|r| r.iter().enumerate().map(|(i, v)| v * (1.0 + i as f32) + i as f32).collect())
        .collect();
    let normalized: Vec<Vec<f32>> = raw
        .iter()
        .map(|r| {
            let mut o = vec![0.0; 18];
            norm.normalize(r, &mut o);
            o
        })
        .collect();
    let ours = s2act_compiler::interp::eval_rows(&graph, &raw).unwrap().remove(0);
    let trainer = burn_forward(&shape, &p, act, &normalized);
    assert!(max_rel_err(&ours, &trainer) < 1e-5, "folded model vs trainer: {}", max_rel_err(&ours, &trainer));
}

#[test]
fn baselines_export_as_relu_and_tanh() {
    let shape = NetShape { obs_dim: 12, hidden: vec![64, 64], n_outputs: 10, gaussian: false, popsan: None };
    for (act, want) in [(Activation::Relu, "relu"), (Activation::Tanh, "tanh")] {
        let p = params(&shape, 3);
        let actor = NetSnapshot::from_params(&p, "actor", act);
        let (layout, head) = (layout(12), Head::MultiCategorical { sizes: vec![5, 5] });
        let bytes = export_actor(&actor, None, &info(&layout, &head));
        let graph = s2act_compiler::import(&bytes).unwrap();
        let ops: Vec<&str> = graph.node_ids().into_iter().map(|id| graph[id].op.name()).collect();
        assert_eq!(ops.iter().filter(|&&o| o == want).count(), 2, "{want}: {ops:?}");
        let x = rows(32, 12, 2, 2.0);
        let ours = s2act_compiler::interp::eval_rows(&graph, &x).unwrap().remove(0);
        assert!(max_rel_err(&ours, &burn_forward(&shape, &p, act, &x)) < 1e-5, "{want}");
    }
}
