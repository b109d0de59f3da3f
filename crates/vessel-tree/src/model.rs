//! The anatomy data model: a tree of named branches, each a centerline polyline with a lumen
//! radius per point.
//!
//! Coordinates are millimetres in the patient LPS frame (x towards the patient's Left, y towards
//! Posterior, z towards Superior), the DICOM convention also used by 3D Slicer's markups files.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

/// Index of a branch inside [`VesselTree::branches`]. Stable for a loaded tree.
pub type BranchId = usize;

/// One vessel segment between bifurcations (or a named anatomical piece of one).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Branch {
    /// Unique name, e.g. `"rcca"`; see [`names`] for the standard ones.
    pub name: String,
    /// Name of the branch this one takes off from; `None` for the root.
    pub parent: Option<String>,
    /// Arc length along the parent's centerline (mm from the parent's first point) at which this
    /// branch's first point sits. Ignored (and written as 0) for the root.
    pub takeoff_mm: f64,
    /// Centerline points, proximal (towards the root) to distal, mm, LPS.
    pub points_mm: Vec<Point3<f64>>,
    /// Lumen radius at each centerline point, mm (same length as `points_mm`).
    pub radii_mm: Vec<f64>,
}

/// Where the devices enter the tree (the femoral access sheath).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Insertion {
    /// Branch the sheath sits in (normally [`names::RIGHT_COMMON_FEMORAL`]).
    pub branch: String,
    /// Entry point, mm, LPS.
    pub point_mm: Point3<f64>,
    /// Unit direction of insertion (pointing into the tree).
    pub direction: Vector3<f64>,
}

/// A named interval of one branch's centerline, used for task start and target regions.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Region {
    /// Region name, e.g. `"rcca"`; see [`regions`] for the standard ones.
    pub name: String,
    /// Branch the interval lies on.
    pub branch: String,
    /// Start of the interval, mm of arc length from the branch's first point.
    pub start_mm: f64,
    /// End of the interval (>= start), mm of arc length from the branch's first point.
    pub end_mm: f64,
}

/// Aortic arch type by the clinical height classification, plus the bovine branching variant.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ArchType {
    /// All great vessels arise at the level of the outer curvature.
    TypeI,
    /// The BCT arises between the outer and inner curvature lines.
    TypeII,
    /// The BCT arises below the inner curvature line.
    TypeIII,
}

/// A whole anatomy: femoral insertion to the internal carotid arteries.
#[derive(Debug, Clone, PartialEq)]
pub struct VesselTree {
    /// Human-readable identifier (e.g. `"patient-01"`).
    pub name: String,
    /// Arch type if known (generated anatomies always know it).
    pub arch_type: Option<ArchType>,
    /// Bovine variant: the LCCA takes off from the BCT instead of the arch.
    pub bovine: bool,
    /// Branches; the root (no parent) comes first, every parent before its children.
    pub branches: Vec<Branch>,
    /// Device entry.
    pub insertion: Insertion,
    /// Task regions.
    pub regions: Vec<Region>,
}

/// Standard branch names.
pub mod names {
    pub const RIGHT_COMMON_FEMORAL: &str = "right_common_femoral";
    pub const RIGHT_EXTERNAL_ILIAC: &str = "right_external_iliac";
    pub const RIGHT_COMMON_ILIAC: &str = "right_common_iliac";
    pub const LEFT_COMMON_FEMORAL: &str = "left_common_femoral";
    pub const LEFT_EXTERNAL_ILIAC: &str = "left_external_iliac";
    pub const LEFT_COMMON_ILIAC: &str = "left_common_iliac";
    pub const ABDOMINAL_AORTA: &str = "abdominal_aorta";
    pub const DESCENDING_AORTA: &str = "descending_thoracic_aorta";
    pub const AORTIC_ARCH: &str = "aortic_arch";
    pub const ASCENDING_AORTA: &str = "ascending_aorta";
    pub const BCT: &str = "bct";
    pub const RSA: &str = "rsa";
    pub const RCCA: &str = "rcca";
    pub const RICA: &str = "rica";
    pub const RECA: &str = "reca";
    pub const LCCA: &str = "lcca";
    pub const LICA: &str = "lica";
    pub const LECA: &str = "leca";
    pub const LSA: &str = "lsa";
}

/// Standard region names used by the navigation tasks.
pub mod regions {
    pub const INSERTION: &str = "insertion";
    pub const DESCENDING_AORTA: &str = "descending_aorta";
    pub const RCCA: &str = "rcca";
    pub const LCCA: &str = "lcca";
    pub const RICA: &str = "rica";
    pub const LICA: &str = "lica";
}
