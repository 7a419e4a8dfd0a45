//! Throughput of the trainer's two halves: the learner's PPO update (forward, backward, global
//! gradient clipping and Adam on burn's flex backend; reported as minibatch samples per second)
//! and the rollout (vectorized environments plus the plain-Rust actor and critic and the action
//! draw; reported as environment steps per second), for the scenarios' default sizes.
//!
//! `cargo bench -p s2act-trainer --bench ppo`

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use s2act_envs::Scenario;
use s2act_envs::vec::VecEnv;
use s2act_trainer::config::{ActivationKind, TrainConfig};
use s2act_trainer::head::{Head, PolicyHead};
use s2act_trainer::model::{NetShape, NetSnapshot};
use s2act_trainer::ppo::{Learner, Rollout, gae};
use s2act_trainer::run::shapes;

/// A rollout of `config`'s size collected with the initial policy.
fn rollout(
    envs: &mut VecEnv,
    config: &TrainConfig,
    head: &Head,
    actor: &NetSnapshot,
    critic: &NetSnapshot,
    log_std: &[f32],
) -> Rollout {
    let (d, ad) = (envs.obs_dim(), head.action_dim());
    let mut obs = envs.obs().to_vec();
    let mut rng = ChaCha8Rng::seed_from_u64(0);
    let mut r = Rollout::default();
    let mut actions = vec![0.0; config.num_envs * ad];
    for _ in 0..config.num_steps {
        r.obs.extend_from_slice(&obs);
        for i in 0..config.num_envs {
            let row = &obs[i * d..(i + 1) * d];
            r.values.push(critic.forward(row)[0]);
            r.logp.push(head.sample(&actor.forward(row), log_std, &mut rng, &mut actions[i * ad..(i + 1) * ad]));
            r.dones.push(false);
        }
        r.actions.extend_from_slice(&actions);
        let s = envs.step(&actions).unwrap();
        r.rewards.extend_from_slice(s.rewards);
        obs.copy_from_slice(s.obs);
    }
    r
}

fn bench(c: &mut Criterion) {
    for (env, activation) in [
        (Scenario::Ctf1v1, ActivationKind::SoftRellif),
        (Scenario::Ctf1v1, ActivationKind::Relu),
        (Scenario::Ctf2v2, ActivationKind::SoftRellif),
        (Scenario::Parking, ActivationKind::SoftRellif),
    ] {
        let mut config = TrainConfig::defaults(env);
        config.activation = activation;
        let mut envs = VecEnv::new(&config.env_config(), config.num_envs, 0).unwrap();
        envs.reset();
        let (shape, head): (NetShape, Head) = shapes(&config, &envs);
        let params = shape.init_params(&mut ChaCha8Rng::seed_from_u64(1));
        let act = config.activation();
        let actor = NetSnapshot::from_params(&params, "actor", act);
        let critic = NetSnapshot::from_params(&params, "critic", act);
        let log_std = vec![0.0; if shape.gaussian { shape.n_outputs } else { 0 }];
        let r = rollout(&mut envs, &config, &head, &actor, &critic, &log_std);
        let n = config.num_envs;
        let (adv, ret) = gae(&r, n, &vec![0.0; n], &vec![false; n], config.gamma, config.gae_lambda);
        let name = format!("{env}/{}", activation.name());

        let mut group = c.benchmark_group("update");
        group.sample_size(10);
        let samples = (config.batch_size() * config.update_epochs) as u64;
        group.throughput(Throughput::Elements(samples));
        let mut learner = Learner::new(&config, shape.clone(), head.clone(), &params);
        let mut rng = ChaCha8Rng::seed_from_u64(2);
        group.bench_function(&name, |b| {
            b.iter(|| learner.update(&r, &adv, &ret, &config, 1e-5, None, &mut rng).unwrap());
        });
        group.finish();

        let mut group = c.benchmark_group("rollout");
        group.sample_size(10);
        group.throughput(Throughput::Elements(config.batch_size() as u64));
        group.bench_function(&name, |b| b.iter(|| rollout(&mut envs, &config, &head, &actor, &critic, &log_std)));
        group.finish();
    }
}

criterion_group!(benches, bench);
criterion_main!(benches);
