//! Typed errors of nav-env.

use thiserror::Error;

/// A source error kept on the heap so that a large one does not grow every [`NavError`] (and
/// every `Result` carrying one). Not itself an `Error`, on purpose: the variant's `source()`
/// then reaches the boxed error through `Deref`, so it downcasts to `E` (a `Box<E>` would be the
/// source instead).
#[derive(Debug, Clone, PartialEq)]
pub struct Boxed<E>(pub Box<E>);

impl<E> std::ops::Deref for Boxed<E> {
    type Target = E;
    fn deref(&self) -> &E {
        &self.0
    }
}

impl<E: std::fmt::Display> std::fmt::Display for Boxed<E> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        self.0.fmt(f)
    }
}

impl<E> From<E> for Boxed<E> {
    fn from(e: E) -> Self {
        Self(Box::new(e))
    }
}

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
    /// The episode's start state (devices placed along the route) did not fit the simulator.
    #[error("anatomy `{anatomy}`: simulator: restoring the start state: {source}")]
    Restore {
        /// Anatomy name.
        anatomy: String,
        /// rod-sim's error.
        #[source]
        source: rod_sim::RestoreError,
    },
    /// Domain randomisation produced an invalid anatomy.
    #[error("anatomy `{anatomy}`: augmenting the anatomy: {source}")]
    Augment {
        /// Name of the anatomy that was augmented.
        anatomy: String,
        /// vessel-tree's error (boxed: it is the largest of the sources).
        #[source]
        source: Boxed<vessel_tree::TreeError>,
    },
    /// `step` without a running episode (call `reset` first, or after the episode ended).
    #[error("no running episode: call reset first (an ended episode needs a new reset)")]
    NoEpisode,
}

#[cfg(test)]
mod tests {
    use std::error::Error as _;

    use super::*;

    /// The error's source, as the concrete type `T`.
    fn source_of<T: std::error::Error + 'static>(e: &NavError) -> &T {
        e.source()
            .and_then(|s| s.downcast_ref::<T>())
            .unwrap_or_else(|| panic!("{e} has no source of the expected type"))
    }

    #[test]
    fn a_restore_error_carries_rod_sims_error() {
        let e = NavError::Restore {
            anatomy: "patient-01".into(),
            source: rod_sim::RestoreError::NonFinite,
        };
        assert_eq!(
            source_of::<rod_sim::RestoreError>(&e),
            &rod_sim::RestoreError::NonFinite
        );
        assert_eq!(
            e.to_string(),
            "anatomy `patient-01`: simulator: restoring the start state: state contains \
             non-finite values"
        );
    }

    #[test]
    fn an_augmentation_error_carries_vessel_trees_error() {
        let e = NavError::Augment {
            anatomy: "patient-01".into(),
            source: vessel_tree::TreeError::MissingRoot.into(),
        };
        assert_eq!(
            source_of::<vessel_tree::TreeError>(&e),
            &vessel_tree::TreeError::MissingRoot
        );
        assert_eq!(
            e.to_string(),
            "anatomy `patient-01`: augmenting the anatomy: no root branch: exactly one branch \
             must have no parent"
        );
    }
}
