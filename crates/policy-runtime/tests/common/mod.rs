//! Builders of valid (and deliberately broken) policy files for the tests and the bench.
#![allow(dead_code)]

use policy_runtime::{
    Activation, ObsNormalization, PolicyMetadata, Provenance, Squash, TensorData, encode,
};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// Metadata for an architecture with a tanh squash, unit scaling and no normalisation.
pub fn metadata(
    obs_size: usize,
    action_size: usize,
    lstm_hidden_size: usize,
    mlp_layers: &[usize],
    activation: Activation,
) -> PolicyMetadata {
    PolicyMetadata {
        obs_size,
        action_size,
        lstm_hidden_size,
        mlp_layers: mlp_layers.to_vec(),
        activation,
        action_squash: Squash::Tanh,
        action_scale: vec![1.0; action_size],
        action_offset: vec![0.0; action_size],
        obs_normalization: ObsNormalization::None,
        provenance: Provenance {
            task: "A1".to_owned(),
            anatomies: vec!["patient_01".to_owned()],
            exploration_steps: 750_000,
            commit: "test".to_owned(),
        },
    }
}

/// The state-dict tensors of `meta` with uniform random weights in ±0.3 (seeded).
pub fn tensors(meta: &PolicyMetadata, seed: u64) -> Vec<TensorData> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut random = |name: &str, shape: &[usize]| TensorData {
        name: name.to_owned(),
        shape: shape.to_vec(),
        values: (0..shape.iter().product::<usize>())
            .map(|_| rng.random_range(-0.3f32..0.3))
            .collect(),
    };
    let mut out = Vec::new();
    let h = meta.lstm_hidden_size;
    if meta.obs_normalization == ObsNormalization::MeanStd {
        out.push(random("obs_mean", &[meta.obs_size]));
        let mut std = random("obs_std", &[meta.obs_size]);
        std.values.iter_mut().for_each(|v| *v = v.abs() + 0.5);
        out.push(std);
    }
    if h > 0 {
        out.push(random("lstm.weight_ih_l0", &[4 * h, meta.obs_size]));
        out.push(random("lstm.weight_hh_l0", &[4 * h, h]));
        out.push(random("lstm.bias_ih_l0", &[4 * h]));
        out.push(random("lstm.bias_hh_l0", &[4 * h]));
    }
    let mut width = meta.features_size();
    for (index, &n) in meta.mlp_layers.iter().enumerate() {
        out.push(random(&format!("mlp.{index}.weight"), &[n, width]));
        out.push(random(&format!("mlp.{index}.bias"), &[n]));
        width = n;
    }
    for head in ["mean", "log_std"] {
        out.push(random(
            &format!("{head}.weight"),
            &[meta.action_size, width],
        ));
        out.push(random(&format!("{head}.bias"), &[meta.action_size]));
    }
    out
}

/// A valid file for `meta` with seeded random weights.
pub fn file(meta: &PolicyMetadata, seed: u64) -> Vec<u8> {
    encode(&meta.to_map(), &tensors(meta, seed))
}

/// The architecture of the benchmark: LSTM 128 + MLP 256x256, obs 18, action 4.
pub fn bench_metadata() -> PolicyMetadata {
    metadata(18, 4, 128, &[256, 256], Activation::Relu)
}

/// Seeded observations in ±1.
pub fn observations(obs_size: usize, steps: usize, seed: u64) -> Vec<Vec<f32>> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..steps)
        .map(|_| {
            (0..obs_size)
                .map(|_| rng.random_range(-1.0f32..1.0))
                .collect()
        })
        .collect()
}
