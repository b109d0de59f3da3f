//! `Policy::act` for the deployed architecture (LSTM 128 + MLP 256x256, observation 18,
//! action 4) on one core. `benches/compare_torch.py` runs this bench and torch at batch 1 in
//! the same run and prints the ratio (figures in the crate README).

#[path = "../tests/common/mod.rs"]
mod common;

use std::hint::black_box;
use std::time::Duration;

use criterion::{Criterion, criterion_group, criterion_main};
use policy_runtime::Policy;

fn act(c: &mut Criterion) {
    let meta = common::bench_metadata();
    let mut policy = Policy::from_bytes(&common::file(&meta, 7)).expect("valid bench policy");
    let observations = common::observations(meta.obs_size, 256, 8);
    let mut action = [0.0f32; 4];
    let mut t = 0usize;
    let mut group = c.benchmark_group("act");
    group
        .sample_size(30)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3));
    group.bench_function("lstm128_mlp256x256_obs18_act4", |b| {
        b.iter(|| {
            t = (t + 1) % observations.len();
            policy
                .act(black_box(&observations[t]), black_box(&mut action))
                .expect("valid observation");
        })
    });
    group.finish();
}

criterion_group!(benches, act);
criterion_main!(benches);
