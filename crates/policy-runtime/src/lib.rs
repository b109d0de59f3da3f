//! policy-runtime: hand-written inference of the exported HM-MARL actors (an optional LSTM, an
//! MLP, a Gaussian mean head) that reproduces PyTorch's deterministic action to within 1e-5.
//!
//! Why hand-written: the agents act inside the robot's control loop and in training rollouts at
//! batch 1, where PyTorch spends ~200 us per call on dispatch; this runtime needs microseconds,
//! no Python, no ONNX, and allocates nothing per step.
//!
//! - [`Policy::from_bytes`] parses a safetensors file with PyTorch state-dict names and a
//!   `__metadata__` map (specified in the crate README) and checks every tensor against the
//!   metadata; each malformation is a named [`WeightsError`] variant and no input panics.
//! - [`Policy::act`] advances the LSTM state and writes the action; [`Policy::reset`] and
//!   [`Policy::state`] / [`Policy::restore`] give episode starts and snapshots.
//! - [`Network::step`] is the same step on a shared network with caller-owned state, for many
//!   environments at once (the Python `act_batch`).
//!
//! The crate is pure: no I/O except the [`Policy::from_path`] convenience, no clock, no RNG.
//! Abbreviations: LSTM = long short-term memory, MLP = multi-layer perceptron (feed-forward
//! layers), SAC = soft actor-critic.
#![warn(missing_docs)]

mod container;
mod error;
mod metadata;
mod network;
mod policy;

pub use container::{TensorData, encode};
pub use error::{ActError, HeaderJsonProblem, LoadError, StateError, WeightsError};
pub use metadata::{
    Activation, FORMAT_NAME, FORMAT_VERSION, METADATA_KEYS, ObsNormalization, PolicyMetadata,
    Provenance, Squash,
};
pub use network::{LstmState, Network, Workspace};
pub use policy::Policy;
