//! Typed errors of nav-env.

use thiserror::Error;

/// Why a task, an environment or an evaluation could not be set up or continued.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum NavError {
    /// A task name that is not in the catalogue.
    #[error(
        "unknown task `{name}`: expected one of A1, A2R, A2L, A3R, A3L, A12R, A12L, A23R, A23L, \
         A123R, A123L"
    )]
    UnknownTask {
        /// The name given.
        name: String,
    },
    /// The anatomy lacks a region a task needs.
    #[error("anatomy `{anatomy}` has no region `{region}` (needed by task {task})")]
    MissingRegion {
        /// Anatomy name.
        anatomy: String,
        /// Region name.
        region: String,
        /// Task needing it.
        task: String,
    },
    /// The anatomy itself is malformed (from the TSM's graph building).
    #[error("anatomy `{anatomy}`: {source}")]
    Tree {
        /// Anatomy name.
        anatomy: String,
        /// The underlying error.
        source: tsm::TsmError,
    },
    /// A configuration value is out of range.
    #[error("configuration field `{field}` = {value} is invalid: {why}")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
    /// Two lists that must pair up (e.g. episodes of two evaluations) do not.
    #[error("cannot pair {what}: {left} vs {right}")]
    Unpaired {
        /// What was paired.
        what: String,
        /// Left count or name.
        left: String,
        /// Right count or name.
        right: String,
    },
    /// Too few samples for a statistic.
    #[error("{what} needs at least {needed} samples, got {got}")]
    TooFewSamples {
        /// Statistic.
        what: &'static str,
        /// Minimum.
        needed: usize,
        /// Given.
        got: usize,
    },
    /// The simulator or its lumen could not be set up or restored.
    #[error("anatomy `{anatomy}`: simulator: {message}")]
    Simulator {
        /// Anatomy name.
        anatomy: String,
        /// What went wrong.
        message: String,
    },
    /// `step` without a running episode (call `reset` first, or after the episode ended).
    #[error("no running episode: call reset first (an ended episode needs a new reset)")]
    NoEpisode,
}
