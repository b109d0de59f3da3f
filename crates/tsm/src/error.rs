//! Typed errors of the TSM crate.

use thiserror::Error;

/// Why a [`crate::TreeGraph`], a [`crate::Plan`] or a [`crate::Tsm`] could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TsmError {
    /// A name (branch) that was looked up is not in the tree.
    #[error("no branch named `{name}` in the vessel tree")]
    UnknownBranch {
        /// The name looked up.
        name: String,
    },
    /// A plan without stages.
    #[error("a plan needs at least one stage")]
    EmptyPlan,
    /// A stage's target is not on the path from the insertion to the next stage's target, so
    /// the stages do not form one route.
    #[error(
        "stage {stage} (`{name}`): its target is not on the route from the insertion to the \
         target of stage {next}"
    )]
    PlanNotOnRoute {
        /// Index of the stage whose target is off the route.
        stage: usize,
        /// Its name.
        name: String,
        /// The next stage.
        next: usize,
    },
    /// A node index is out of range for the graph.
    #[error("node {node} is out of range (the graph has {len} nodes)")]
    NodeOutOfRange {
        /// The index given.
        node: usize,
        /// Number of nodes.
        len: usize,
    },
    /// A configuration value is out of its valid range.
    #[error("configuration field `{field}` = {value} is invalid: {why}")]
    BadConfig {
        /// Field name.
        field: &'static str,
        /// The value given.
        value: f64,
        /// What is expected.
        why: &'static str,
    },
}
