//! Typed errors of the TSM crate.

use thiserror::Error;

/// Why a [`crate::TreeGraph`], a [`crate::Plan`] or a [`crate::Tsm`] could not be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TsmError {
    /// The anatomy has no branches at all.
    #[error("vessel tree `{tree}` has no branches")]
    EmptyTree {
        /// Name of the tree.
        tree: String,
    },
    /// A branch has no centerline point.
    #[error("branch `{branch}` has no centerline points")]
    EmptyBranch {
        /// Branch name.
        branch: String,
    },
    /// `points_mm` and `radii_mm` differ in length.
    #[error("branch `{branch}`: {points} centerline points but {radii} radii")]
    RadiiLength {
        /// Branch name.
        branch: String,
        /// Number of points.
        points: usize,
        /// Number of radii.
        radii: usize,
    },
    /// A coordinate or radius is NaN or infinite, or a radius is not positive.
    #[error("branch `{branch}` point {index}: {what} is not a finite positive value")]
    BadValue {
        /// Branch name.
        branch: String,
        /// Index of the centerline point.
        index: usize,
        /// Which value (`"point"` or `"radius"`).
        what: &'static str,
    },
    /// A branch names a parent that does not exist or comes after it.
    #[error("branch `{branch}` names parent `{parent}`, which is not an earlier branch")]
    UnknownParent {
        /// Branch name.
        branch: String,
        /// The missing parent's name.
        parent: String,
    },
    /// A name (branch) that was looked up is not in the tree.
    #[error("no branch named `{name}` in the vessel tree")]
    UnknownBranch {
        /// The name looked up.
        name: String,
    },
    /// The graph is not connected (more than one root).
    #[error("branch `{branch}` is a second root: every branch but the first needs a parent")]
    SecondRoot {
        /// Branch name.
        branch: String,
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
