//! The actor network: weights checked against the metadata, and the allocation-free forward
//! step shared by [`crate::Policy`] and batched callers.
//!
//! Arithmetic is plain f32 in a fixed order (dot products with eight interleaved partial sums,
//! reduced in a fixed tree; no fused multiply-add), so the same inputs give the same bits on
//! every x86_64 or aarch64 machine and in every build profile.

use crate::container::{self, RawTensor};
use crate::error::{ActError, StateError, WeightsError};
use crate::metadata::{Activation, ObsNormalization, PolicyMetadata, Squash};

/// A dense layer `y = W x + b` with `W` row-major `[rows, cols]`.
#[derive(Debug, Clone)]
pub(crate) struct Dense {
    rows: usize,
    cols: usize,
    weight: Vec<f32>,
    bias: Vec<f32>,
}

impl Dense {
    /// `out[r] = dot(W[r], x) + b[r]`.
    #[inline]
    fn forward(&self, x: &[f32], out: &mut [f32]) {
        debug_assert_eq!(x.len(), self.cols);
        debug_assert_eq!(out.len(), self.rows);
        for ((out, row), bias) in out
            .iter_mut()
            .zip(self.weight.chunks_exact(self.cols))
            .zip(&self.bias)
        {
            *out = dot(row, x) + bias;
        }
    }
}

/// Dot product with eight interleaved partial sums (vectorises to SIMD lanes; fixed order).
#[inline(always)]
fn dot(w: &[f32], x: &[f32]) -> f32 {
    let w_chunks = w.chunks_exact(8);
    let x_chunks = x.chunks_exact(8);
    let (w_tail, x_tail) = (w_chunks.remainder(), x_chunks.remainder());
    let mut acc = [0.0f32; 8];
    for (w8, x8) in w_chunks.zip(x_chunks) {
        for ((acc, w), x) in acc.iter_mut().zip(w8).zip(x8) {
            *acc += w * x;
        }
    }
    let mut sum = ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]));
    for (w, x) in w_tail.iter().zip(x_tail) {
        sum += w * x;
    }
    sum
}

/// Applies the MLP activation in place.
#[inline]
fn activate(values: &mut [f32], activation: Activation) {
    match activation {
        Activation::Relu => values.iter_mut().for_each(|v| *v = v.max(0.0)),
        Activation::Tanh => values.iter_mut().for_each(|v| *v = v.tanh()),
        // PyTorch computes expm1 on the negative side.
        Activation::Elu => values.iter_mut().for_each(|v| {
            if *v <= 0.0 {
                *v = v.exp_m1();
            }
        }),
    }
}

#[inline(always)]
fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// A single-layer PyTorch `nn.LSTM` (gate blocks i, f, g, o; both biases).
#[derive(Debug, Clone)]
struct Lstm {
    input: Dense,
    hidden: Dense,
}

/// The recurrent state `(h, c)` of the LSTM, each of the hidden size (both empty without LSTM).
///
/// Cloning it is the snapshot; [`crate::Policy::restore`] (or [`Network::step`] with the clone)
/// continues exactly as PyTorch does when handed the same `(h, c)` tuple.
#[derive(Debug, Clone, PartialEq)]
pub struct LstmState {
    h: Vec<f32>,
    c: Vec<f32>,
}

impl LstmState {
    /// A zero state (what PyTorch uses when no state is passed) of the given hidden size.
    pub fn zeros(hidden_size: usize) -> Self {
        LstmState {
            h: vec![0.0; hidden_size],
            c: vec![0.0; hidden_size],
        }
    }

    /// Builds a state from `h` and `c` (PyTorch's `h_n[0, b]`, `c_n[0, b]`).
    pub fn from_parts(h: Vec<f32>, c: Vec<f32>) -> Result<Self, StateError> {
        if h.len() != c.len() {
            return Err(StateError::Size {
                expected: h.len(),
                actual: c.len(),
            });
        }
        if let Some(index) = h.iter().chain(&c).position(|v| !v.is_finite()) {
            return Err(StateError::NonFinite { index });
        }
        Ok(LstmState { h, c })
    }

    /// The hidden output `h`.
    pub fn h(&self) -> &[f32] {
        &self.h
    }

    /// The cell state `c`.
    pub fn c(&self) -> &[f32] {
        &self.c
    }

    /// Hidden size.
    pub fn hidden_size(&self) -> usize {
        self.h.len()
    }

    /// Sets both vectors to zero (an episode start), keeping the buffers.
    pub fn reset(&mut self) {
        self.h.fill(0.0);
        self.c.fill(0.0);
    }

    /// Copies `other` into `self` without allocating.
    pub fn copy_from(&mut self, other: &LstmState) -> Result<(), StateError> {
        if other.hidden_size() != self.hidden_size() {
            return Err(StateError::Size {
                expected: self.hidden_size(),
                actual: other.hidden_size(),
            });
        }
        self.h.copy_from_slice(&other.h);
        self.c.copy_from_slice(&other.c);
        Ok(())
    }
}

/// Scratch buffers for one forward step, sized for one network. Reused across steps so that
/// acting allocates nothing.
#[derive(Debug, Clone)]
pub struct Workspace {
    input: Vec<f32>,
    gates_input: Vec<f32>,
    gates_hidden: Vec<f32>,
    layer_a: Vec<f32>,
    layer_b: Vec<f32>,
    mean: Vec<f32>,
}

impl Workspace {
    /// Whether the buffers are large enough for `network`.
    fn fits(&self, network: &Network) -> bool {
        let meta = &network.metadata;
        let widest = meta.mlp_layers.iter().copied().max().unwrap_or(0);
        self.input.len() == meta.obs_size
            && self.gates_input.len() == 4 * meta.lstm_hidden_size
            && self.gates_hidden.len() == 4 * meta.lstm_hidden_size
            && self.layer_a.len() >= widest
            && self.layer_b.len() >= widest
            && self.mean.len() == meta.action_size
    }
}

/// The loaded actor: immutable weights plus the metadata they were checked against. Shareable
/// between threads; each caller brings its own [`LstmState`] and [`Workspace`].
#[derive(Debug, Clone)]
pub struct Network {
    metadata: PolicyMetadata,
    obs_mean: Vec<f32>,
    obs_std: Vec<f32>,
    lstm: Option<Lstm>,
    mlp: Vec<Dense>,
    mean: Dense,
    /// Loaded and validated, unused for the deterministic action.
    log_std: Dense,
}

/// Takes a tensor out of the container and checks dtype, shape and finiteness.
fn take(
    tensors: &mut std::collections::BTreeMap<String, RawTensor<'_>>,
    name: &str,
    shape: &[usize],
) -> Result<Vec<f32>, WeightsError> {
    let tensor = tensors
        .remove(name)
        .ok_or_else(|| WeightsError::MissingTensor {
            tensor: name.to_owned(),
        })?;
    if tensor.dtype != "F32" {
        return Err(WeightsError::WrongDtype {
            tensor: name.to_owned(),
            dtype: tensor.dtype,
        });
    }
    if tensor.shape != shape {
        return Err(WeightsError::WrongShape {
            tensor: name.to_owned(),
            expected: shape.to_vec(),
            actual: tensor.shape,
        });
    }
    let values: Vec<f32> = tensor
        .bytes
        .chunks_exact(4)
        .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
        .collect();
    if let Some(index) = values.iter().position(|v| !v.is_finite()) {
        return Err(WeightsError::NonFinite {
            tensor: name.to_owned(),
            index,
            value: values[index],
        });
    }
    Ok(values)
}

fn take_dense(
    tensors: &mut std::collections::BTreeMap<String, RawTensor<'_>>,
    prefix: &str,
    weight_name: &str,
    bias_name: &str,
    rows: usize,
    cols: usize,
) -> Result<Dense, WeightsError> {
    let weight = take(tensors, &format!("{prefix}{weight_name}"), &[rows, cols])?;
    let bias = take(tensors, &format!("{prefix}{bias_name}"), &[rows])?;
    Ok(Dense {
        rows,
        cols,
        weight,
        bias,
    })
}

impl Network {
    /// Parses and validates a weight file (format in the crate README).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WeightsError> {
        let container = container::parse(bytes)?;
        let metadata = PolicyMetadata::from_map(&container.metadata)?;
        let mut tensors = container.tensors;
        let (obs, h) = (metadata.obs_size, metadata.lstm_hidden_size);
        let (obs_mean, obs_std) = match metadata.obs_normalization {
            ObsNormalization::None => (Vec::new(), Vec::new()),
            ObsNormalization::MeanStd => {
                let mean = take(&mut tensors, "obs_mean", &[obs])?;
                let std = take(&mut tensors, "obs_std", &[obs])?;
                if let Some(index) = std.iter().position(|&s| s <= 0.0) {
                    return Err(WeightsError::NonPositiveStd {
                        index,
                        value: std[index],
                    });
                }
                (mean, std)
            }
        };
        let lstm = if h > 0 {
            Some(Lstm {
                input: take_dense(
                    &mut tensors,
                    "lstm.",
                    "weight_ih_l0",
                    "bias_ih_l0",
                    4 * h,
                    obs,
                )?,
                hidden: take_dense(
                    &mut tensors,
                    "lstm.",
                    "weight_hh_l0",
                    "bias_hh_l0",
                    4 * h,
                    h,
                )?,
            })
        } else {
            None
        };
        let mut width = metadata.features_size();
        let mut mlp = Vec::with_capacity(metadata.mlp_layers.len());
        for (index, &n) in metadata.mlp_layers.iter().enumerate() {
            mlp.push(take_dense(
                &mut tensors,
                &format!("mlp.{index}."),
                "weight",
                "bias",
                n,
                width,
            )?);
            width = n;
        }
        let mean = take_dense(
            &mut tensors,
            "mean.",
            "weight",
            "bias",
            metadata.action_size,
            width,
        )?;
        let log_std = take_dense(
            &mut tensors,
            "log_std.",
            "weight",
            "bias",
            metadata.action_size,
            width,
        )?;
        if let Some(name) = tensors.into_keys().next() {
            return Err(WeightsError::UnexpectedTensor { tensor: name });
        }
        Ok(Network {
            metadata,
            obs_mean,
            obs_std,
            lstm,
            mlp,
            mean,
            log_std,
        })
    }

    /// The metadata the weights were checked against.
    pub fn metadata(&self) -> &PolicyMetadata {
        &self.metadata
    }

    /// Weights of the log-std head (`[action_size, features]` row-major, then the bias): loaded
    /// for completeness (a stochastic caller may sample), unused by the deterministic action.
    pub fn log_std_head(&self) -> (&[f32], &[f32]) {
        (&self.log_std.weight, &self.log_std.bias)
    }

    /// A zero hidden state for this network.
    pub fn zero_state(&self) -> LstmState {
        LstmState::zeros(self.metadata.lstm_hidden_size)
    }

    /// Scratch buffers for this network.
    pub fn workspace(&self) -> Workspace {
        let widest = self
            .metadata
            .mlp_layers
            .iter()
            .copied()
            .chain([self.metadata.features_size()])
            .max()
            .unwrap_or(0);
        let gates = 4 * self.metadata.lstm_hidden_size;
        Workspace {
            input: vec![0.0; self.metadata.obs_size],
            gates_input: vec![0.0; gates],
            gates_hidden: vec![0.0; gates],
            layer_a: vec![0.0; widest],
            layer_b: vec![0.0; widest],
            mean: vec![0.0; self.metadata.action_size],
        }
    }

    /// One control step: advances `state` by `obs` and writes the deterministic action
    /// `squash(mean) * scale + offset` into `action`. Allocates nothing.
    ///
    /// `state` and `work` must come from this network ([`Network::zero_state`],
    /// [`Network::workspace`]); a state of another size is an error, not a panic.
    pub fn step(
        &self,
        state: &mut LstmState,
        work: &mut Workspace,
        obs: &[f32],
        action: &mut [f32],
    ) -> Result<(), ActError> {
        let meta = &self.metadata;
        if obs.len() != meta.obs_size {
            return Err(ActError::ObservationLength {
                expected: meta.obs_size,
                actual: obs.len(),
            });
        }
        if action.len() != meta.action_size {
            return Err(ActError::ActionLength {
                expected: meta.action_size,
                actual: action.len(),
            });
        }
        if let Some(index) = obs.iter().position(|v| !v.is_finite()) {
            return Err(ActError::NonFiniteObservation {
                index,
                value: obs[index],
            });
        }
        // A state or workspace of another network: refuse rather than index out of bounds.
        if state.hidden_size() != meta.lstm_hidden_size {
            return Err(ActError::StateSize {
                expected: meta.lstm_hidden_size,
                actual: state.hidden_size(),
            });
        }
        if !work.fits(self) {
            return Err(ActError::ForeignWorkspace);
        }
        let Workspace {
            input,
            gates_input,
            gates_hidden,
            layer_a,
            layer_b,
            mean,
        } = work;

        // Observation normalisation, written exactly as the torch module does it.
        let x: &[f32] = match meta.obs_normalization {
            ObsNormalization::None => obs,
            ObsNormalization::MeanStd => {
                for (((out, &o), &m), &s) in input
                    .iter_mut()
                    .zip(obs)
                    .zip(&self.obs_mean)
                    .zip(&self.obs_std)
                {
                    *out = (o - m) / s;
                }
                input
            }
        };

        // LSTM cell: gates = (W_ih x + b_ih) + (W_hh h + b_hh); c' = f c + i g; h' = o tanh(c').
        let features: &[f32] = if let Some(lstm) = &self.lstm {
            let hs = meta.lstm_hidden_size;
            lstm.input.forward(x, gates_input);
            lstm.hidden.forward(&state.h, gates_hidden);
            for (gi, gh) in gates_input.iter_mut().zip(gates_hidden.iter()) {
                *gi += gh;
            }
            let (i_gate, rest) = gates_input.split_at(hs);
            let (f_gate, rest) = rest.split_at(hs);
            let (g_gate, o_gate) = rest.split_at(hs);
            for ((((h, c), &i), &f), (&g, &o)) in state
                .h
                .iter_mut()
                .zip(state.c.iter_mut())
                .zip(i_gate)
                .zip(f_gate)
                .zip(g_gate.iter().zip(o_gate))
            {
                let next_c = sigmoid(f) * *c + sigmoid(i) * g.tanh();
                *c = next_c;
                *h = sigmoid(o) * next_c.tanh();
            }
            &state.h
        } else {
            x
        };

        // MLP, ping-ponging between the two layer buffers: layer k writes `a` for even k, `b`
        // for odd k and reads what layer k - 1 wrote.
        let mut previous_rows = 0;
        for (index, layer) in self.mlp.iter().enumerate() {
            let out = if index == 0 {
                let out = &mut layer_a[..layer.rows];
                layer.forward(features, out);
                out
            } else if index % 2 == 1 {
                let out = &mut layer_b[..layer.rows];
                layer.forward(&layer_a[..previous_rows], out);
                out
            } else {
                let out = &mut layer_a[..layer.rows];
                layer.forward(&layer_b[..previous_rows], out);
                out
            };
            activate(out, meta.activation);
            previous_rows = layer.rows;
        }
        let current: &[f32] = match self.mlp.len() {
            0 => features,
            n if n % 2 == 1 => &layer_a[..previous_rows],
            _ => &layer_b[..previous_rows],
        };

        self.mean.forward(current, mean);
        for (((a, &m), &scale), &offset) in action
            .iter_mut()
            .zip(mean.iter())
            .zip(&meta.action_scale)
            .zip(&meta.action_offset)
        {
            let squashed = match meta.action_squash {
                Squash::Tanh => m.tanh(),
                Squash::None => m,
            };
            *a = squashed * scale + offset;
        }
        Ok(())
    }
}
