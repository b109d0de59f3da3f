//! `hmmarl.Policy`: the Rust policy runtime ([`policy_runtime`]) with a Python exception
//! hierarchy for load errors. It converts arrays, maps errors to exception classes and releases
//! the GIL (`py.detach`) around batched acting so that other Python threads (e.g. a learner) keep
//! running while N environments' agents step.

use std::path::PathBuf;

use numpy::ndarray::Array2;
use numpy::prelude::*;
use numpy::{AllowTypeChange, PyArray1, PyArray2, PyArrayLike1, PyArrayLike2};
use policy_runtime::{ActError, LstmState, Network, WeightsError, Workspace};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::{
    PolicyFormatError, PolicyIoError, PolicyLoadError, PolicyMetadataError, PolicyTensorError,
    PolicyValueError,
};

/// Maps a load error to its exception class; `context` prefixes the message (the file name).
fn load_error(err: &WeightsError, context: &str) -> PyErr {
    // The whole chain: a typed source (e.g. the JSON parser's line and column) is not repeated
    // in the top-level message.
    let mut message = format!("{context}{err}");
    let mut source = std::error::Error::source(err);
    while let Some(s) = source {
        message.push_str(&format!(": {s}"));
        source = s.source();
    }
    match err {
        WeightsError::TooShort { .. }
        | WeightsError::HeaderLength { .. }
        | WeightsError::HeaderNotUtf8 { .. }
        | WeightsError::HeaderJson { .. }
        | WeightsError::TensorEntry { .. }
        | WeightsError::DataOffsets { .. }
        | WeightsError::Truncated { .. }
        | WeightsError::OverlappingTensors { .. }
        | WeightsError::UnusedData { .. } => PolicyFormatError::new_err(message),
        WeightsError::MetadataNotStringMap { .. }
        | WeightsError::UnsupportedFormat { .. }
        | WeightsError::UnsupportedVersion { .. }
        | WeightsError::MissingMetadata { .. }
        | WeightsError::UnknownMetadata { .. }
        | WeightsError::InvalidMetadata { .. }
        | WeightsError::InconsistentMetadata { .. } => PolicyMetadataError::new_err(message),
        WeightsError::MissingTensor { .. }
        | WeightsError::UnexpectedTensor { .. }
        | WeightsError::WrongDtype { .. }
        | WeightsError::WrongShape { .. } => PolicyTensorError::new_err(message),
        WeightsError::NonFinite { .. } | WeightsError::NonPositiveStd { .. } => {
            PolicyValueError::new_err(message)
        }
        _ => PolicyLoadError::new_err(message),
    }
}

fn act_error(err: ActError) -> PyErr {
    PyValueError::new_err(err.to_string())
}

/// `(h, c)` as two arrays.
type StatePair<'py, A> = (Bound<'py, A>, Bound<'py, A>);

/// Copies a possibly non-contiguous 1-D array into a vector.
fn to_vec1(array: &PyArrayLike1<'_, f32, AllowTypeChange>) -> Vec<f32> {
    match array.as_slice() {
        Ok(slice) => slice.to_vec(),
        Err(_) => array.as_array().iter().copied().collect(),
    }
}

/// An exported HM-MARL actor running in the Rust runtime.
///
/// One hidden state for `act` (a single agent) and a separate list of `batch_size` hidden
/// states for `act_batch` (one per environment of a vectorised rollout).
#[pyclass(module = "hmmarl", name = "Policy")]
pub(crate) struct Policy {
    network: Network,
    state: LstmState,
    work: Workspace,
    batch: Vec<LstmState>,
}

impl Policy {
    fn new(network: Network) -> Self {
        Policy {
            state: network.zero_state(),
            work: network.workspace(),
            batch: Vec::new(),
            network,
        }
    }

    fn hidden_size(&self) -> usize {
        self.network.metadata().lstm_hidden_size
    }

    fn state_from_arrays(
        &self,
        h: &PyArrayLike1<'_, f32, AllowTypeChange>,
        c: &PyArrayLike1<'_, f32, AllowTypeChange>,
    ) -> PyResult<LstmState> {
        let state = LstmState::from_parts(to_vec1(h), to_vec1(c))
            .map_err(|err| PyValueError::new_err(err.to_string()))?;
        if state.hidden_size() != self.hidden_size() {
            return Err(PyValueError::new_err(format!(
                "hidden state has size {}, the policy's LSTM has {}",
                state.hidden_size(),
                self.hidden_size()
            )));
        }
        Ok(state)
    }
}

#[pymethods]
impl Policy {
    /// Loads and validates a policy file.
    #[staticmethod]
    fn load(path: PathBuf) -> PyResult<Self> {
        let bytes = std::fs::read(&path).map_err(|err| {
            PolicyIoError::new_err(format!("cannot read policy file {}: {err}", path.display()))
        })?;
        Network::from_bytes(&bytes).map(Policy::new).map_err(|err| {
            load_error(
                &err,
                &format!("policy file {} is invalid: ", path.display()),
            )
        })
    }

    /// Loads and validates a policy from the bytes of a file.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        Network::from_bytes(data)
            .map(Policy::new)
            .map_err(|err| load_error(&err, "policy bytes are invalid: "))
    }

    /// Zeroes the single-agent hidden state (an episode start).
    fn reset(&mut self) {
        self.state.reset();
    }

    /// Advances the single-agent state by `obs` (shape `[obs_size]`) and returns the
    /// deterministic action (shape `[action_size]`, float32).
    fn act<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyArrayLike1<'py, f32, AllowTypeChange>,
    ) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let mut action = vec![0.0f32; self.network.metadata().action_size];
        let result = match obs.as_slice() {
            Ok(obs) => self
                .network
                .step(&mut self.state, &mut self.work, obs, &mut action),
            Err(_) => {
                let obs = to_vec1(&obs);
                self.network
                    .step(&mut self.state, &mut self.work, &obs, &mut action)
            }
        };
        result.map_err(act_error)?;
        Ok(PyArray1::from_vec(py, action))
    }

    /// Sets the number of independent batch states for `act_batch` and zeroes all of them.
    fn reset_batch(&mut self, batch_size: usize) {
        let zero = self.network.zero_state();
        self.batch.clear();
        self.batch.resize(batch_size, zero);
    }

    /// Number of batch states (0 until `reset_batch`).
    #[getter]
    fn batch_size(&self) -> usize {
        self.batch.len()
    }

    /// Steps every batch state once: `obs` shaped `[batch_size, obs_size]` -> actions shaped
    /// `[batch_size, action_size]`. Rows whose `reset` entry is true start from a zero state
    /// (an episode start in that environment). Releases the GIL while stepping. The
    /// observations are checked first, so on an error no state has changed.
    #[pyo3(signature = (obs, reset=None))]
    fn act_batch<'py>(
        &mut self,
        py: Python<'py>,
        obs: PyArrayLike2<'py, f32, AllowTypeChange>,
        reset: Option<PyArrayLike1<'py, bool, AllowTypeChange>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let meta = self.network.metadata();
        let (obs_size, action_size) = (meta.obs_size, meta.action_size);
        let shape = obs.shape();
        let (rows, cols) = (shape[0], shape[1]);
        if rows != self.batch.len() {
            return Err(PyValueError::new_err(format!(
                "obs has {rows} rows but the batch has {} states; call reset_batch({rows}) first",
                self.batch.len()
            )));
        }
        if cols != obs_size {
            return Err(PyValueError::new_err(format!(
                "obs rows have {cols} values, the policy expects {obs_size}"
            )));
        }
        let owned;
        let obs: &[f32] = match obs.as_slice() {
            Ok(slice) => slice,
            Err(_) => {
                owned = obs.as_array().iter().copied().collect::<Vec<f32>>();
                &owned
            }
        };
        if let Some(index) = obs.iter().position(|v| !v.is_finite()) {
            return Err(PyValueError::new_err(format!(
                "observation value [{}, {}] is not finite ({})",
                index / obs_size,
                index % obs_size,
                obs[index]
            )));
        }
        let reset: Option<Vec<bool>> = match reset {
            None => None,
            Some(mask) => {
                if mask.len() != rows {
                    return Err(PyValueError::new_err(format!(
                        "reset has {} entries, expected {rows}",
                        mask.len()
                    )));
                }
                Some(mask.as_array().iter().copied().collect())
            }
        };
        let mut actions = vec![0.0f32; rows * action_size];
        let Policy {
            network,
            work,
            batch,
            ..
        } = self;
        let network: &Network = network;
        let result = py.detach(|| {
            for (row, ((state, obs), action)) in batch
                .iter_mut()
                .zip(obs.chunks_exact(obs_size))
                .zip(actions.chunks_exact_mut(action_size))
                .enumerate()
            {
                if reset.as_ref().is_some_and(|mask| mask[row]) {
                    state.reset();
                }
                network.step(state, work, obs, action)?;
            }
            Ok::<(), ActError>(())
        });
        result.map_err(act_error)?;
        let actions = Array2::from_shape_vec((rows, action_size), actions)
            .map_err(|err| PyValueError::new_err(err.to_string()))?;
        Ok(actions.into_pyarray(py))
    }

    /// The single-agent hidden state `(h, c)` as float32 copies (a snapshot).
    fn get_state<'py>(&self, py: Python<'py>) -> StatePair<'py, PyArray1<f32>> {
        (
            PyArray1::from_slice(py, self.state.h()),
            PyArray1::from_slice(py, self.state.c()),
        )
    }

    /// Restores the single-agent hidden state from `(h, c)` (e.g. a `get_state` snapshot).
    fn set_state(
        &mut self,
        h: PyArrayLike1<'_, f32, AllowTypeChange>,
        c: PyArrayLike1<'_, f32, AllowTypeChange>,
    ) -> PyResult<()> {
        self.state = self.state_from_arrays(&h, &c)?;
        Ok(())
    }

    /// The batch hidden states as two float32 arrays `[batch_size, hidden]` (a snapshot).
    fn get_batch_state<'py>(&self, py: Python<'py>) -> PyResult<StatePair<'py, PyArray2<f32>>> {
        let (rows, hidden) = (self.batch.len(), self.hidden_size());
        let h: Vec<f32> = self
            .batch
            .iter()
            .flat_map(|s| s.h().iter().copied())
            .collect();
        let c: Vec<f32> = self
            .batch
            .iter()
            .flat_map(|s| s.c().iter().copied())
            .collect();
        let to_array = |values: Vec<f32>| {
            Array2::from_shape_vec((rows, hidden), values)
                .map(|a| a.into_pyarray(py))
                .map_err(|err| PyValueError::new_err(err.to_string()))
        };
        Ok((to_array(h)?, to_array(c)?))
    }

    /// Replaces the batch states with `(h, c)`, each `[batch_size, hidden]`; sets `batch_size`.
    fn set_batch_state(
        &mut self,
        h: PyArrayLike2<'_, f32, AllowTypeChange>,
        c: PyArrayLike2<'_, f32, AllowTypeChange>,
    ) -> PyResult<()> {
        if h.shape() != c.shape() || h.shape()[1] != self.hidden_size() {
            return Err(PyValueError::new_err(format!(
                "h and c must both have shape [batch_size, {}], got {:?} and {:?}",
                self.hidden_size(),
                h.shape(),
                c.shape()
            )));
        }
        let h = h.as_array();
        let c = c.as_array();
        let batch = h
            .rows()
            .into_iter()
            .zip(c.rows())
            .map(|(h, c)| {
                LstmState::from_parts(h.to_vec(), c.to_vec())
                    .map_err(|err| PyValueError::new_err(err.to_string()))
            })
            .collect::<PyResult<Vec<_>>>()?;
        self.batch = batch;
        Ok(())
    }

    /// Observation length.
    #[getter]
    fn obs_size(&self) -> usize {
        self.network.metadata().obs_size
    }

    /// Action length.
    #[getter]
    fn action_size(&self) -> usize {
        self.network.metadata().action_size
    }

    /// LSTM hidden size (0 = no LSTM).
    #[getter]
    fn lstm_hidden_size(&self) -> usize {
        self.hidden_size()
    }

    /// MLP hidden-layer sizes.
    #[getter]
    fn mlp_layers(&self) -> Vec<usize> {
        self.network.metadata().mlp_layers.clone()
    }

    /// MLP activation name.
    #[getter]
    fn activation(&self) -> &'static str {
        self.network.metadata().activation.name()
    }

    /// One-line architecture summary.
    #[getter]
    fn architecture(&self) -> String {
        self.network.metadata().to_string()
    }

    /// The file's metadata map (all keys of format version 1, values as strings).
    #[getter]
    fn metadata<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let dict = PyDict::new(py);
        for (key, value) in self.network.metadata().to_map() {
            dict.set_item(key, value)?;
        }
        Ok(dict)
    }

    fn __repr__(&self) -> String {
        format!("Policy({})", self.network.metadata())
    }
}
