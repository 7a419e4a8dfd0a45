//! Steps per second of each scenario with uniformly random actions, on one core
//! (`cargo bench -p s2act-trainer --bench envs`); criterion reports "elements" = steps.
//!
//! The actions are drawn up front and cycled, so the measurement is the environment's
//! step (with its automatic resets and enemy policies), not the action generator.

use std::hint::black_box;

use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use s2act_envs::parking::ParkingConfig;
use s2act_envs::policy::RandomPolicy;
use s2act_envs::{Env, EnvConfig, Scenario};

const STEPS: usize = 10_000;

fn bench_config(c: &mut Criterion, name: &str, config: &EnvConfig) {
    let mut env: Env = config.build(1).expect("scenario builds");
    let dim = env.action_space().dim();
    let mut policy = RandomPolicy::new(2);
    let mut actions = vec![0.0f32; 4096 * dim];
    for chunk in actions.chunks_mut(dim) {
        policy.act(&env, chunk);
    }
    let mut obs = vec![0.0f32; env.obs_dim()];
    env.reset(&mut obs);
    let mut k = 0;
    let mut group = c.benchmark_group("envs");
    group.throughput(Throughput::Elements(STEPS as u64));
    group.bench_function(name, |b| {
        b.iter(|| {
            for _ in 0..STEPS {
                let a = &actions[k * dim..(k + 1) * dim];
                k = (k + 1) % 4096;
                let step = env.step(a, &mut obs).expect("valid action");
                if step.outcome.is_some() {
                    env.reset(&mut obs);
                }
                black_box(step.reward);
            }
            black_box(&obs);
        })
    });
    group.finish();
}

fn envs(c: &mut Criterion) {
    for scenario in Scenario::ALL {
        bench_config(c, scenario.name(), &scenario.config());
    }
    // Plain highway-env parking-v0 (no moving car), the like-for-like comparison with Python.
    bench_config(c, "parking-v0", &EnvConfig::Parking(ParkingConfig::parking_v0()));
}

criterion_group!(benches, envs);
criterion_main!(benches);
