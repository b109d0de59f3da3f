//! [`Policy`]: a network with its own hidden state and scratch buffers, the single-agent API.

use std::path::Path;

use crate::error::{ActError, LoadError, StateError, WeightsError};
use crate::metadata::PolicyMetadata;
use crate::network::{LstmState, Network, Workspace};

/// One agent: the loaded network, its recurrent state and scratch buffers.
///
/// ```
/// # fn main() -> Result<(), Box<dyn std::error::Error>> {
/// // The shipped HM-MARL-1 femoral agent (the path is relative to the repository root).
/// let path = "assets/policies/hm-marl-1/A1.safetensors";
/// # let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..").join(path);
/// let mut policy = policy_runtime::Policy::from_path(path)?;
/// let obs = [0.0f32; 18];
/// let mut action = [0.0f32; 4];
/// policy.reset(); // episode start (or agent hand-over)
/// policy.act(&obs, &mut action)?;
/// let snapshot = policy.state().clone();
/// let mut second = [0.0f32; 4];
/// policy.act(&obs, &mut second)?;
/// policy.restore(&snapshot)?; // back to the state after the first step
/// let mut again = [0.0f32; 4];
/// policy.act(&obs, &mut again)?;
/// assert_eq!(again, second);
/// # Ok(()) }
/// ```
#[derive(Debug, Clone)]
pub struct Policy {
    network: Network,
    state: LstmState,
    work: Workspace,
}

impl Policy {
    /// Parses and validates weight-file bytes (format in the crate README).
    pub fn from_bytes(bytes: &[u8]) -> Result<Self, WeightsError> {
        Ok(Policy::new(Network::from_bytes(bytes)?))
    }

    /// Reads and validates a weight file; the error names the file.
    pub fn from_path(path: impl AsRef<Path>) -> Result<Self, LoadError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| LoadError::Io {
            path: path.to_owned(),
            source,
        })?;
        Policy::from_bytes(&bytes).map_err(|source| LoadError::Weights {
            path: path.to_owned(),
            source,
        })
    }

    /// Wraps a network with a zero state.
    pub fn new(network: Network) -> Self {
        let state = network.zero_state();
        let work = network.workspace();
        Policy {
            network,
            state,
            work,
        }
    }

    /// The network (shareable; batched callers keep one state per environment).
    pub fn network(&self) -> &Network {
        &self.network
    }

    /// Architecture, post-processing and provenance.
    pub fn metadata(&self) -> &PolicyMetadata {
        self.network.metadata()
    }

    /// Zeroes the hidden state: the same as handing PyTorch no state (an episode start).
    pub fn reset(&mut self) {
        self.state.reset();
    }

    /// Advances the hidden state by `obs` and writes the deterministic action (`tanh` of the
    /// mean, scaled, for a `tanh`-squashed policy). No heap allocation.
    pub fn act(&mut self, obs: &[f32], action: &mut [f32]) -> Result<(), ActError> {
        self.network
            .step(&mut self.state, &mut self.work, obs, action)
    }

    /// The current hidden state; clone it to take a snapshot.
    pub fn state(&self) -> &LstmState {
        &self.state
    }

    /// Restores a snapshot (copies into the existing buffers: no allocation).
    pub fn restore(&mut self, state: &LstmState) -> Result<(), StateError> {
        self.state.copy_from(state)
    }
}
