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
        matvec(&self.weight, self.cols, x, &self.bias, out);
    }
}

/// `out = W x + b`, dispatching to an AVX build of the same code where the CPU has it.
///
/// Both builds perform the same f32 operations in the same order (AVX only widens the lanes;
/// FMA is deliberately not enabled), so results are bit-identical on every x86_64 machine.
#[inline]
fn matvec(weight: &[f32], cols: usize, x: &[f32], bias: &[f32], out: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU supports AVX (checked just above).
            unsafe { matvec_avx(weight, cols, x, bias, out) };
            return;
        }
    }
    matvec_body(weight, cols, x, bias, out);
}

/// AVX build of [`matvec_body`]: the same partial sums, eight lanes per 256-bit register.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx")]
fn matvec_avx(weight: &[f32], cols: usize, x: &[f32], bias: &[f32], out: &mut [f32]) {
    use std::arch::x86_64::{
        __m256, _mm256_add_ps, _mm256_loadu_ps, _mm256_mul_ps, _mm256_setzero_ps, _mm256_storeu_ps,
    };
    if cols == 0 {
        out.copy_from_slice(bias);
        return;
    }
    let rows = out.len();
    assert!(weight.len() == rows * cols && x.len() == cols && bias.len() == rows);
    let chunks = cols / 8;
    let x_tail = &x[chunks * 8..];
    let finish = |acc: __m256, row: &[f32], bias: f32| -> f32 {
        let mut lanes = [0.0f32; 8];
        // SAFETY: `lanes` holds eight f32.
        unsafe { _mm256_storeu_ps(lanes.as_mut_ptr(), acc) };
        let mut sum = reduce(&lanes);
        for (w, x) in row[chunks * 8..].iter().zip(x_tail) {
            sum += w * x;
        }
        sum + bias
    };
    let mut r = 0;
    while r + 4 <= rows {
        let block = &weight[r * cols..(r + 4) * cols];
        let mut acc = [_mm256_setzero_ps(); 4];
        for k in 0..chunks {
            // SAFETY: 8 * k + 8 <= cols, so every load stays inside `x` and inside each of the
            // four rows of `block` (asserted lengths above).
            unsafe {
                let xv = _mm256_loadu_ps(x.as_ptr().add(8 * k));
                for (j, acc) in acc.iter_mut().enumerate() {
                    let wv = _mm256_loadu_ps(block.as_ptr().add(j * cols + 8 * k));
                    *acc = _mm256_add_ps(*acc, _mm256_mul_ps(wv, xv));
                }
            }
        }
        for (j, acc) in acc.into_iter().enumerate() {
            out[r + j] = finish(acc, &block[j * cols..(j + 1) * cols], bias[r + j]);
        }
        r += 4;
    }
    while r < rows {
        let row = &weight[r * cols..(r + 1) * cols];
        let mut acc = _mm256_setzero_ps();
        for k in 0..chunks {
            // SAFETY: 8 * k + 8 <= cols = row.len() = x.len().
            unsafe {
                let xv = _mm256_loadu_ps(x.as_ptr().add(8 * k));
                let wv = _mm256_loadu_ps(row.as_ptr().add(8 * k));
                acc = _mm256_add_ps(acc, _mm256_mul_ps(wv, xv));
            }
        }
        out[r] = finish(acc, row, bias[r]);
        r += 1;
    }
}

/// Sum of eight partial sums in a fixed tree.
#[inline(always)]
fn reduce(acc: &[f32; 8]) -> f32 {
    ((acc[0] + acc[4]) + (acc[1] + acc[5])) + ((acc[2] + acc[6]) + (acc[3] + acc[7]))
}

/// Dot product of one row: eight interleaved partial sums over 8-wide chunks, a fixed reduction
/// tree, then the tail in order. `matvec_body`'s four-row blocks compute exactly this per row.
#[inline(always)]
fn dot(w: &[f32], x: &[f32]) -> f32 {
    let (w8, w_tail) = w.as_chunks::<8>();
    let (x8, x_tail) = x.as_chunks::<8>();
    let mut acc = [0.0f32; 8];
    for (w, x) in w8.iter().zip(x8) {
        for ((acc, w), x) in acc.iter_mut().zip(w).zip(x) {
            *acc += w * x;
        }
    }
    let mut sum = reduce(&acc);
    for (w, x) in w_tail.iter().zip(x_tail) {
        sum += w * x;
    }
    sum
}

/// `out = W x + b`, four rows at a time so that each loaded chunk of `x` serves four rows.
/// The portable reference: [`matvec_avx`] must (and is tested to) give the same bits.
#[inline(always)]
fn matvec_body(weight: &[f32], cols: usize, x: &[f32], bias: &[f32], out: &mut [f32]) {
    if cols == 0 {
        out.copy_from_slice(bias);
        return;
    }
    let (x8, _) = x.as_chunks::<8>();
    let blocks = weight.chunks_exact(4 * cols);
    let rest = blocks.remainder();
    let mut out_blocks = out.chunks_exact_mut(4);
    let mut bias_blocks = bias.chunks_exact(4);
    for ((block, out), bias) in blocks.zip(&mut out_blocks).zip(&mut bias_blocks) {
        let (r0, rest_rows) = block.split_at(cols);
        let (r1, rest_rows) = rest_rows.split_at(cols);
        let (r2, r3) = rest_rows.split_at(cols);
        let (c0, t0) = r0.as_chunks::<8>();
        let (c1, t1) = r1.as_chunks::<8>();
        let (c2, t2) = r2.as_chunks::<8>();
        let (c3, t3) = r3.as_chunks::<8>();
        let mut acc = [[0.0f32; 8]; 4];
        for ((((x, w0), w1), w2), w3) in x8.iter().zip(c0).zip(c1).zip(c2).zip(c3) {
            for (lane, x) in x.iter().enumerate() {
                acc[0][lane] += w0[lane] * x;
                acc[1][lane] += w1[lane] * x;
                acc[2][lane] += w2[lane] * x;
                acc[3][lane] += w3[lane] * x;
            }
        }
        let x_tail = &x[x8.len() * 8..];
        for (((out, acc), tail), bias) in out.iter_mut().zip(&acc).zip([t0, t1, t2, t3]).zip(bias) {
            let mut sum = reduce(acc);
            for (w, x) in tail.iter().zip(x_tail) {
                sum += w * x;
            }
            *out = sum + bias;
        }
    }
    for ((row, out), bias) in rest
        .chunks_exact(cols)
        .zip(out_blocks.into_remainder())
        .zip(bias_blocks.remainder())
    {
        *out = dot(row, x) + bias;
    }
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
    if tensor.dtype != safetensors::Dtype::F32 {
        return Err(WeightsError::WrongDtype {
            tensor: name.to_owned(),
            dtype: tensor.dtype.to_string(),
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

#[cfg(test)]
mod tests {
    use super::*;

    /// The four-row blocks, the single-row path and the AVX build give the same bits.
    #[test]
    fn matvec_paths_agree_bit_for_bit() {
        let mut seed = 0x2545_f491_4f6c_dd1du64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 23) as f32 - 1.0
        };
        for (rows, cols) in [(1, 1), (4, 8), (5, 13), (7, 146), (512, 18), (3, 0)] {
            let weight: Vec<f32> = (0..rows * cols).map(|_| next()).collect();
            let bias: Vec<f32> = (0..rows).map(|_| next()).collect();
            let x: Vec<f32> = (0..cols).map(|_| next()).collect();
            let mut blocked = vec![0.0; rows];
            matvec_body(&weight, cols, &x, &bias, &mut blocked);
            let mut dispatched = vec![0.0; rows];
            matvec(&weight, cols, &x, &bias, &mut dispatched);
            for r in 0..rows {
                let single = if cols == 0 {
                    bias[r]
                } else {
                    dot(&weight[r * cols..(r + 1) * cols], &x) + bias[r]
                };
                assert_eq!(
                    blocked[r].to_bits(),
                    single.to_bits(),
                    "{rows}x{cols} row {r}"
                );
                assert_eq!(
                    dispatched[r].to_bits(),
                    single.to_bits(),
                    "{rows}x{cols} row {r}"
                );
                let exact: f64 = (0..cols)
                    .map(|c| f64::from(weight[r * cols + c]) * f64::from(x[c]))
                    .sum::<f64>()
                    + f64::from(bias[r]);
                assert!(
                    (f64::from(single) - exact).abs() < 1e-4,
                    "{rows}x{cols} row {r}"
                );
            }
        }
    }
}
