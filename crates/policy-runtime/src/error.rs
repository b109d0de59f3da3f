//! Error types: one enum per operation (loading bytes, loading a file, acting, restoring state).
//!
//! Every way a weight file can be malformed has its own [`WeightsError`] variant, so callers (the
//! CLI, the Python bindings, tests) can tell the cases apart and each message is one sentence that
//! names the tensor or metadata key at fault.

use std::path::PathBuf;
use std::sync::Arc;

/// Why a byte buffer is not a valid policy weight file (format in the crate README).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum WeightsError {
    /// The buffer cannot even hold the 8-byte header length.
    #[error("the file is {len} bytes long, too short for the 8-byte safetensors header length")]
    TooShort {
        /// Length of the buffer in bytes.
        len: usize,
    },
    /// The header length field points past the end of the buffer (or over the size limit).
    #[error(
        "the safetensors header length is {header_len} bytes but only {available} bytes follow it"
    )]
    HeaderLength {
        /// Header length read from the first 8 bytes.
        header_len: u64,
        /// Bytes available after the length field.
        available: usize,
    },
    /// The header bytes are not UTF-8.
    #[error("the safetensors header is not valid UTF-8 (invalid byte at header offset {offset})")]
    HeaderNotUtf8 {
        /// Offset of the first invalid byte inside the header.
        offset: usize,
    },
    /// The header is not a JSON object.
    #[error("the safetensors header is not a JSON object")]
    HeaderJson {
        /// Why not: the JSON parser's error, or what the top level is instead.
        #[source]
        problem: HeaderJsonProblem,
    },
    /// A tensor entry of the header lacks a field or has one of the wrong type.
    #[error("the header entry of tensor `{tensor}` is malformed: {problem}")]
    TensorEntry {
        /// Tensor name.
        tensor: String,
        /// What is wrong with the entry.
        problem: String,
    },
    /// `__metadata__` is absent or not a map from strings to strings.
    #[error("the header has no `__metadata__` map of strings (it is {found})")]
    MetadataNotStringMap {
        /// What was found instead.
        found: String,
    },
    /// The metadata `format` key names another format.
    #[error("metadata `format` is `{found}`, expected `hmmarl-policy`")]
    UnsupportedFormat {
        /// The format name found.
        found: String,
    },
    /// The metadata `format_version` is not one this runtime reads.
    #[error("metadata `format_version` is `{found}`, this runtime reads version {supported}")]
    UnsupportedVersion {
        /// The version found.
        found: String,
        /// The version this runtime reads.
        supported: u32,
    },
    /// A required metadata key is missing.
    #[error("metadata key `{key}` is missing")]
    MissingMetadata {
        /// The missing key.
        key: &'static str,
    },
    /// A metadata key that the format does not define.
    #[error("metadata key `{key}` is not part of format version 1")]
    UnknownMetadata {
        /// The unknown key.
        key: String,
    },
    /// A metadata value cannot be parsed or is out of range.
    #[error("metadata `{key}` = `{value}` is invalid: expected {expected}")]
    InvalidMetadata {
        /// The key.
        key: &'static str,
        /// The value found (shortened to 80 characters).
        value: String,
        /// What the value should look like.
        expected: &'static str,
    },
    /// Metadata values contradict each other.
    #[error("inconsistent metadata: {message}")]
    InconsistentMetadata {
        /// Which values contradict each other.
        message: String,
    },
    /// A tensor the architecture needs is absent.
    #[error("tensor `{tensor}` is missing")]
    MissingTensor {
        /// Tensor name.
        tensor: String,
    },
    /// A tensor the architecture does not use (a typo or a different architecture).
    #[error("tensor `{tensor}` is not part of the architecture described by the metadata")]
    UnexpectedTensor {
        /// Tensor name.
        tensor: String,
    },
    /// A tensor is not stored as `F32`.
    #[error("tensor `{tensor}` has dtype {dtype}, expected F32")]
    WrongDtype {
        /// Tensor name.
        tensor: String,
        /// Dtype found.
        dtype: String,
    },
    /// A tensor's shape does not match the architecture.
    #[error("tensor `{tensor}` has shape {actual:?}, expected {expected:?}")]
    WrongShape {
        /// Tensor name.
        tensor: String,
        /// Shape the metadata implies.
        expected: Vec<usize>,
        /// Shape found in the header.
        actual: Vec<usize>,
    },
    /// A tensor's byte range does not match its shape or lies beyond the data section.
    #[error(
        "tensor `{tensor}` has data offsets [{begin}, {end}] but its shape needs {needed} bytes \
         within the {data_len}-byte data section"
    )]
    DataOffsets {
        /// Tensor name.
        tensor: String,
        /// Start offset (relative to the data section).
        begin: u64,
        /// End offset (exclusive).
        end: u64,
        /// Bytes the shape needs.
        needed: u64,
        /// Length of the data section.
        data_len: usize,
    },
    /// The data section ends before a tensor's bytes do: the file was cut short.
    #[error(
        "the file is truncated: tensor `{tensor}` ends at data byte {end} but the data section \
         has only {data_len} bytes"
    )]
    Truncated {
        /// The first tensor that reaches past the end.
        tensor: String,
        /// Its end offset.
        end: u64,
        /// Length of the data section.
        data_len: usize,
    },
    /// Two tensors share bytes.
    #[error("tensors `{first}` and `{second}` overlap in the data section")]
    OverlappingTensors {
        /// The tensor that starts first.
        first: String,
        /// The tensor that starts inside it.
        second: String,
    },
    /// Bytes of the data section belong to no tensor (a gap or trailing garbage).
    #[error("data bytes [{begin}, {end}) belong to no tensor")]
    UnusedData {
        /// Start of the unused range.
        begin: u64,
        /// End of the unused range.
        end: u64,
    },
    /// A weight is NaN or infinite.
    #[error("tensor `{tensor}` holds a non-finite value ({value}) at flat index {index}")]
    NonFinite {
        /// Tensor name.
        tensor: String,
        /// Flat (row-major) index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// An observation standard deviation is not strictly positive.
    #[error("tensor `obs_std` holds {value} at index {index}, expected a value > 0")]
    NonPositiveStd {
        /// Index into the observation.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// Why a safetensors header is not a JSON object ([`WeightsError::HeaderJson`]).
#[derive(Debug, Clone, thiserror::Error)]
#[non_exhaustive]
pub enum HeaderJsonProblem {
    /// The header is not valid JSON; the parser's error says where (line and column).
    #[error(transparent)]
    Syntax(Arc<serde_json::Error>),
    /// The header is valid JSON but its top level is not an object.
    #[error("the top level is {found}")]
    NotAnObject {
        /// What the top level is ("an array", "a number", ...).
        found: &'static str,
    },
}

/// Equal when the parser failed the same way at the same place (`serde_json::Error` itself has
/// no equality), or the top level is the same kind of value.
impl PartialEq for HeaderJsonProblem {
    fn eq(&self, other: &Self) -> bool {
        match (self, other) {
            (HeaderJsonProblem::Syntax(a), HeaderJsonProblem::Syntax(b)) => {
                (a.classify(), a.line(), a.column(), a.to_string())
                    == (b.classify(), b.line(), b.column(), b.to_string())
            }
            (
                HeaderJsonProblem::NotAnObject { found: a },
                HeaderJsonProblem::NotAnObject { found: b },
            ) => a == b,
            _ => false,
        }
    }
}

/// Why a policy file could not be loaded from disk.
///
/// The message names the file; the cause follows as the error's source, so `{:#}` (anyhow) prints
/// one sentence such as "policy file a.safetensors is invalid: tensor `mean.weight` is missing".
#[derive(Debug, thiserror::Error)]
pub enum LoadError {
    /// The file could not be read.
    #[error("cannot read policy file {}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The operating system's error.
        #[source]
        source: std::io::Error,
    },
    /// The file was read but is not a valid policy.
    #[error("policy file {} is invalid", path.display())]
    Weights {
        /// The path.
        path: PathBuf,
        /// What is wrong with its contents.
        #[source]
        source: WeightsError,
    },
}

/// Why [`crate::Policy::act`] refused its arguments. Small and `Copy`: acting never allocates,
/// not even for an error.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum ActError {
    /// The observation slice has the wrong length.
    #[error("observation has {actual} values, the policy expects {expected}")]
    ObservationLength {
        /// Length the policy expects.
        expected: usize,
        /// Length given.
        actual: usize,
    },
    /// The action slice has the wrong length.
    #[error("action buffer has {actual} values, the policy produces {expected}")]
    ActionLength {
        /// Length the policy produces.
        expected: usize,
        /// Length given.
        actual: usize,
    },
    /// The hidden state belongs to a network with another LSTM size.
    #[error("hidden state has size {actual}, the policy's LSTM has {expected}")]
    StateSize {
        /// The network's LSTM hidden size.
        expected: usize,
        /// Size of the given state.
        actual: usize,
    },
    /// The workspace was made for another network.
    #[error("the workspace was made for another network")]
    ForeignWorkspace,
    /// An observation value is NaN or infinite (a broken tracker must not reach the motors).
    #[error("observation value {index} is not finite ({value})")]
    NonFiniteObservation {
        /// Index of the value.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// Why a hidden state could not be restored.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StateError {
    /// The state was taken from a policy with another LSTM size.
    #[error("hidden state has size {actual}, the policy's LSTM has {expected}")]
    Size {
        /// The policy's LSTM hidden size.
        expected: usize,
        /// Size of the given state.
        actual: usize,
    },
    /// The state holds NaN or infinity.
    #[error("hidden state value {index} is not finite")]
    NonFinite {
        /// Flat index (h first, then c).
        index: usize,
    },
}
