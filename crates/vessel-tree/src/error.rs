//! Typed errors: what is wrong with a tree (naming the branch and point), with a file (naming
//! the file and, for syntax errors, line and column), and with a query argument.
//!
//! Every message is one sentence a user can act on, with numbers printed by `{:?}` (`-1.0`,
//! `NaN`, `inf`) so that they read as numbers, e.g.
//! `patient-01.json: branch "rcca" point 17: radius -1.0 mm is not positive`.

use std::path::PathBuf;

/// An inconsistency in a tree's parts, found by [`crate::VesselTree::from_parts`] (and so by
/// every loader). Branch and region names are quoted; point indices count from 0.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum TreeError {
    /// The tree has no branch without a parent (or no branch at all).
    #[error("no root branch: exactly one branch must have no parent")]
    MissingRoot,
    /// More than one branch has no parent.
    #[error("several root branches: \"{first}\" and \"{second}\" both have no parent")]
    SeveralRoots {
        /// First root in file order.
        first: String,
        /// Second root in file order.
        second: String,
    },
    /// A branch has an empty name.
    #[error("branch #{index}: name is empty")]
    EmptyName {
        /// Position of the branch in the branch list.
        index: usize,
    },
    /// Two branches share a name.
    #[error("branch \"{branch}\" (#{index}): duplicate name (first used by branch #{first_index})")]
    DuplicateName {
        /// The repeated name.
        branch: String,
        /// Position of the second occurrence.
        index: usize,
        /// Position of the first occurrence.
        first_index: usize,
    },
    /// A branch has fewer than two centerline points.
    #[error("branch \"{branch}\": {count} centerline point(s), at least 2 are needed")]
    TooFewPoints {
        /// Branch name.
        branch: String,
        /// Number of points found.
        count: usize,
    },
    /// `points_mm` and `radii_mm` differ in length.
    #[error("branch \"{branch}\": {points} points but {radii} radii")]
    LengthMismatch {
        /// Branch name.
        branch: String,
        /// Number of points.
        points: usize,
        /// Number of radii.
        radii: usize,
    },
    /// A coordinate is NaN or infinite.
    #[error("branch \"{branch}\" point {point}: coordinate {axis} = {value:?} is not finite")]
    NonFiniteCoordinate {
        /// Branch name.
        branch: String,
        /// Point index.
        point: usize,
        /// `'x'`, `'y'` or `'z'`.
        axis: char,
        /// The offending value.
        value: f64,
    },
    /// A coordinate is farther from the origin than [`crate::MAX_COORDINATE_MM`].
    #[error(
        "branch \"{branch}\" point {point}: coordinate {axis} = {value:?} mm is outside the \
         anatomical bounds (|coordinate| <= {max:?} mm)",
        max = crate::MAX_COORDINATE_MM
    )]
    CoordinateOutOfRange {
        /// Branch name.
        branch: String,
        /// Point index.
        point: usize,
        /// `'x'`, `'y'` or `'z'`.
        axis: char,
        /// The offending value.
        value: f64,
    },
    /// A radius is NaN or infinite.
    #[error("branch \"{branch}\" point {point}: radius {radius_mm:?} mm is not finite")]
    NonFiniteRadius {
        /// Branch name.
        branch: String,
        /// Point index.
        point: usize,
        /// The offending value.
        radius_mm: f64,
    },
    /// A radius is zero or negative.
    #[error("branch \"{branch}\" point {point}: radius {radius_mm:?} mm is not positive")]
    NonPositiveRadius {
        /// Branch name.
        branch: String,
        /// Point index.
        point: usize,
        /// The offending value.
        radius_mm: f64,
    },
    /// A radius is larger than [`crate::MAX_RADIUS_MM`].
    #[error(
        "branch \"{branch}\" point {point}: radius {radius_mm:?} mm is outside the anatomical \
         bounds (0 < radius <= {max:?} mm)",
        max = crate::MAX_RADIUS_MM
    )]
    RadiusOutOfRange {
        /// Branch name.
        branch: String,
        /// Point index.
        point: usize,
        /// The offending value.
        radius_mm: f64,
    },
    /// Two consecutive centerline points coincide.
    #[error(
        "branch \"{branch}\" point {point}: zero-length segment (point {point} equals point {next})",
        next = point + 1
    )]
    ZeroLengthSegment {
        /// Branch name.
        branch: String,
        /// Index of the first point of the degenerate segment.
        point: usize,
    },
    /// A branch names a parent that does not exist.
    #[error("branch \"{branch}\": unknown parent \"{parent}\"")]
    UnknownParent {
        /// Branch name.
        branch: String,
        /// The missing parent name.
        parent: String,
    },
    /// Following parents from a branch comes back to it.
    #[error("branch \"{branch}\": parent cycle {}", cycle.join(" -> "))]
    Cycle {
        /// A branch on the cycle.
        branch: String,
        /// The cycle, starting and ending with `branch`.
        cycle: Vec<String>,
    },
    /// A branch is listed before its parent (parents must come first).
    #[error(
        "branch \"{branch}\" (#{index}): parent \"{parent}\" is listed after it (#{parent_index})"
    )]
    ParentAfterChild {
        /// Branch name.
        branch: String,
        /// Position of the branch.
        index: usize,
        /// Parent name.
        parent: String,
        /// Position of the parent.
        parent_index: usize,
    },
    /// The root branch has a non-zero take-off.
    #[error("branch \"{branch}\": root branch has take-off {takeoff_mm:?} mm, must be 0")]
    RootTakeoff {
        /// Root branch name.
        branch: String,
        /// The offending value.
        takeoff_mm: f64,
    },
    /// The take-off arc length is not within the parent's centerline.
    #[error(
        "branch \"{branch}\": take-off at {takeoff_mm:?} mm is outside parent \"{parent}\" \
         (0 to {parent_length_mm:?} mm)"
    )]
    TakeoffOutsideParent {
        /// Branch name.
        branch: String,
        /// Parent name.
        parent: String,
        /// The offending take-off arc length.
        takeoff_mm: f64,
        /// Length of the parent centerline.
        parent_length_mm: f64,
    },
    /// The branch's first point is not inside the parent's lumen at the take-off.
    #[error(
        "branch \"{branch}\" point 0: {distance_mm:?} mm from parent \"{parent}\" centerline at \
         take-off {takeoff_mm:?} mm, farther than the parent radius {radius_mm:?} mm there"
    )]
    TakeoffOffParent {
        /// Branch name.
        branch: String,
        /// Parent name.
        parent: String,
        /// Take-off arc length on the parent.
        takeoff_mm: f64,
        /// Distance from the branch's first point to the parent's centerline point at the take-off.
        distance_mm: f64,
        /// Parent lumen radius at the take-off.
        radius_mm: f64,
    },
    /// The insertion names a branch that does not exist.
    #[error("insertion: unknown branch \"{branch}\"")]
    InsertionUnknownBranch {
        /// The missing branch name.
        branch: String,
    },
    /// The insertion point has a NaN or infinite coordinate.
    #[error("insertion: point_mm coordinate {axis} = {value:?} is not finite")]
    InsertionNonFinite {
        /// `'x'`, `'y'` or `'z'`.
        axis: char,
        /// The offending value.
        value: f64,
    },
    /// The insertion point is not inside its branch's lumen.
    #[error(
        "insertion: point is {distance_mm:?} mm from branch \"{branch}\" centerline, outside its \
         lumen (radius {radius_mm:?} mm there)"
    )]
    InsertionOutsideLumen {
        /// Branch name.
        branch: String,
        /// Distance from the insertion point to the branch centerline.
        distance_mm: f64,
        /// Lumen radius at the closest centerline point.
        radius_mm: f64,
    },
    /// The insertion direction is zero, not finite, or not of unit length.
    #[error("insertion: direction has length {norm:?}, must be a unit vector")]
    InsertionDirection {
        /// Euclidean length of the given direction (NaN if not finite).
        norm: f64,
    },
    /// A region has an empty name.
    #[error("region #{index}: name is empty")]
    EmptyRegionName {
        /// Position of the region in the region list.
        index: usize,
    },
    /// Two regions share a name.
    #[error("region \"{region}\": duplicate name")]
    DuplicateRegion {
        /// The repeated name.
        region: String,
    },
    /// A region names a branch that does not exist.
    #[error("region \"{region}\": unknown branch \"{branch}\"")]
    RegionUnknownBranch {
        /// Region name.
        region: String,
        /// The missing branch name.
        branch: String,
    },
    /// A region's interval is empty-reversed, not finite, or not within its branch.
    #[error(
        "region \"{region}\": interval {start_mm:?} to {end_mm:?} mm is not within branch \
         \"{branch}\" (0 to {length_mm:?} mm, start <= end)"
    )]
    RegionInterval {
        /// Region name.
        region: String,
        /// Branch name.
        branch: String,
        /// Interval start.
        start_mm: f64,
        /// Interval end.
        end_mm: f64,
        /// Branch centerline length.
        length_mm: f64,
    },
}

/// What went wrong reading or writing a tree file (see [`FileError`] for the file name).
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum FileErrorKind {
    /// The file could not be read or written. (Not a `#[source]`: the message already carries
    /// it, and a chained report would print it twice.)
    #[error("{0}")]
    Io(std::io::Error),
    /// The text is not valid JSON, or does not match the schema (unknown or missing field,
    /// wrong type). `line`/`column` are 1-based as reported by serde_json (0 if unknown).
    #[error("line {line} column {column}: {message}")]
    Json {
        /// 1-based line.
        line: usize,
        /// 1-based column.
        column: usize,
        /// serde_json's description (names the field).
        message: String,
    },
    /// The `format` field is not `"hmmarl-vessel-tree"`.
    #[error("format \"{found}\" is not \"hmmarl-vessel-tree\"")]
    Format {
        /// The value found.
        found: String,
    },
    /// The `version` is not one this library reads.
    #[error("version {found} is not supported (this library reads version {supported})")]
    Version {
        /// The value found.
        found: u64,
        /// The version this library reads and writes.
        supported: u64,
    },
    /// `coordinate_system` or `units` has a value other than `"LPS"` / `"mm"`.
    #[error("{field} \"{found}\" is not supported (must be \"{expected}\")")]
    Convention {
        /// `coordinate_system` or `units`.
        field: &'static str,
        /// The value found.
        found: String,
        /// The only accepted value.
        expected: &'static str,
    },
    /// The file is well-formed but the tree it describes is inconsistent.
    #[error("{0}")]
    Tree(#[from] TreeError),
}

/// A file-level error: the file (or source name) plus what was wrong with it.
#[derive(Debug, thiserror::Error)]
#[error("{}: {kind}", source_name)]
pub struct FileError {
    /// The path or name of the source, as given by the caller.
    pub source_name: String,
    /// What was wrong (part of the message, so deliberately not reported as a `source` too).
    pub kind: FileErrorKind,
}

impl From<std::io::Error> for FileErrorKind {
    fn from(err: std::io::Error) -> Self {
        FileErrorKind::Io(err)
    }
}

impl FileError {
    pub(crate) fn new(source_name: impl Into<String>, kind: impl Into<FileErrorKind>) -> Self {
        FileError {
            source_name: source_name.into(),
            kind: kind.into(),
        }
    }

    /// The tree inconsistency, if that is what this error is.
    pub fn tree_error(&self) -> Option<&TreeError> {
        match &self.kind {
            FileErrorKind::Tree(e) => Some(e),
            _ => None,
        }
    }
}

/// Display helper for paths in error messages.
pub(crate) fn path_name(path: &std::path::Path) -> String {
    PathBuf::from(path).display().to_string()
}

/// A query argument that does not fit the tree.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum QueryError {
    /// No region of that name.
    #[error("unknown region \"{0}\"")]
    UnknownRegion(String),
    /// No branch of that name.
    #[error("unknown branch \"{0}\"")]
    UnknownBranch(String),
}

/// Why an anatomy named on a command line or in a configuration could not be had
/// ([`crate::VesselTree::resolve`]). Feature `tools` (a preset name needs the generator).
#[cfg(feature = "tools")]
#[derive(Debug, thiserror::Error)]
#[non_exhaustive]
pub enum ResolveError {
    /// The JSON file could not be read or is not a valid tree.
    #[error(transparent)]
    File(#[from] FileError),
    /// Neither a file nor a preset name.
    #[error("anatomy `{spec}` is neither a JSON file (no such file) nor a preset (known: {known})")]
    Unknown {
        /// What was given.
        spec: String,
        /// The preset names, comma-separated.
        known: String,
    },
    /// The preset exists but its generation failed.
    #[error("generating anatomy preset `{name}`: {source}")]
    Generate {
        /// Preset name.
        name: String,
        /// Why.
        source: crate::generator::GeneratorError,
    },
}
