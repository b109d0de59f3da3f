//! The anatomy data model: a tree of named branches, each a centerline polyline with a lumen
//! radius per point.
//!
//! Coordinates are millimetres in the patient LPS frame (x towards the patient's Left, y towards
//! Posterior, z towards Superior), the DICOM convention also used by 3D Slicer's markups files.

use nalgebra::{Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::TreeError;
use crate::tree::TreeCache;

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
pub enum ArchType {
    /// All great vessels arise at the level of the outer curvature.
    #[serde(rename = "type_i")]
    TypeI,
    /// The BCT arises between the outer and inner curvature lines.
    #[serde(rename = "type_ii")]
    TypeII,
    /// The BCT arises below the inner curvature line.
    #[serde(rename = "type_iii")]
    TypeIII,
}

/// Written as in the file format: `type_i`, `type_ii`, `type_iii`.
impl std::fmt::Display for ArchType {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            ArchType::TypeI => "type_i",
            ArchType::TypeII => "type_ii",
            ArchType::TypeIII => "type_iii",
        })
    }
}

/// A whole anatomy: femoral insertion to the internal carotid arteries.
///
/// A `VesselTree` is always valid: the only ways to obtain one are [`VesselTree::from_parts`]
/// and the loaders, which check every invariant listed in `assets/vessels/README.md` and
/// return a [`TreeError`] naming the branch and point otherwise. The fields are private so that
/// the derived caches (arc lengths, parent/child links, the segment BVH used by the queries)
/// can never disagree with the geometry. To modify a tree, take it apart with
/// [`VesselTree::into_parts`], change the parts and build a new one.
#[derive(Debug, Clone)]
pub struct VesselTree {
    pub(crate) name: String,
    pub(crate) arch_type: Option<ArchType>,
    pub(crate) bovine: bool,
    pub(crate) branches: Vec<Branch>,
    pub(crate) insertion: Insertion,
    pub(crate) regions: Vec<Region>,
    /// Derived data, a pure function of the fields above.
    pub(crate) cache: TreeCache,
}

/// Equality compares the anatomy (the parts), not the caches, which are derived from it.
impl PartialEq for VesselTree {
    fn eq(&self, other: &Self) -> bool {
        self.name == other.name
            && self.arch_type == other.arch_type
            && self.bovine == other.bovine
            && self.branches == other.branches
            && self.insertion == other.insertion
            && self.regions == other.regions
    }
}

/// The parts a [`VesselTree`] is made of, as plain public data (what [`VesselTree::into_parts`]
/// returns and [`TreeParts::build`] validates).
#[derive(Debug, Clone, PartialEq)]
pub struct TreeParts {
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

impl TreeParts {
    /// Validates the parts and builds the tree (same as [`VesselTree::from_parts`]).
    pub fn build(self) -> Result<VesselTree, TreeError> {
        VesselTree::from_parts(
            self.name,
            self.arch_type,
            self.bovine,
            self.branches,
            self.insertion,
            self.regions,
        )
    }
}

/// Standard branch names.
pub mod names {
    /// `"right_common_femoral"`
    pub const RIGHT_COMMON_FEMORAL: &str = "right_common_femoral";
    /// `"right_external_iliac"`
    pub const RIGHT_EXTERNAL_ILIAC: &str = "right_external_iliac";
    /// `"right_common_iliac"`
    pub const RIGHT_COMMON_ILIAC: &str = "right_common_iliac";
    /// `"left_common_femoral"`
    pub const LEFT_COMMON_FEMORAL: &str = "left_common_femoral";
    /// `"left_external_iliac"`
    pub const LEFT_EXTERNAL_ILIAC: &str = "left_external_iliac";
    /// `"left_common_iliac"`
    pub const LEFT_COMMON_ILIAC: &str = "left_common_iliac";
    /// `"abdominal_aorta"`
    pub const ABDOMINAL_AORTA: &str = "abdominal_aorta";
    /// `"descending_thoracic_aorta"`
    pub const DESCENDING_AORTA: &str = "descending_thoracic_aorta";
    /// `"aortic_arch"`
    pub const AORTIC_ARCH: &str = "aortic_arch";
    /// `"ascending_aorta"`
    pub const ASCENDING_AORTA: &str = "ascending_aorta";
    /// `"bct"`
    pub const BCT: &str = "bct";
    /// `"rsa"`
    pub const RSA: &str = "rsa";
    /// `"rcca"`
    pub const RCCA: &str = "rcca";
    /// `"rica"`
    pub const RICA: &str = "rica";
    /// `"reca"`
    pub const RECA: &str = "reca";
    /// `"lcca"`
    pub const LCCA: &str = "lcca";
    /// `"lica"`
    pub const LICA: &str = "lica";
    /// `"leca"`
    pub const LECA: &str = "leca";
    /// `"lsa"`
    pub const LSA: &str = "lsa";

    /// Every standard branch name, root first and every parent before its children (the order
    /// the generator writes them in).
    pub const ALL: [&str; 19] = [
        ASCENDING_AORTA,
        AORTIC_ARCH,
        DESCENDING_AORTA,
        ABDOMINAL_AORTA,
        RIGHT_COMMON_ILIAC,
        RIGHT_EXTERNAL_ILIAC,
        RIGHT_COMMON_FEMORAL,
        LEFT_COMMON_ILIAC,
        LEFT_EXTERNAL_ILIAC,
        LEFT_COMMON_FEMORAL,
        BCT,
        RSA,
        RCCA,
        RICA,
        RECA,
        LCCA,
        LICA,
        LECA,
        LSA,
    ];

    /// The branches a standard branch may take off from, in order of preference: `None` for a
    /// name that is not standard, an empty list for the root (the ascending aorta, from the
    /// valve; branches run with the blood flow). Two entries only for the LCCA, which leaves
    /// the BCT in the bovine variant.
    pub fn standard_parents(name: &str) -> Option<&'static [&'static str]> {
        Some(match name {
            ASCENDING_AORTA => &[],
            AORTIC_ARCH => &[ASCENDING_AORTA],
            DESCENDING_AORTA => &[AORTIC_ARCH],
            ABDOMINAL_AORTA => &[DESCENDING_AORTA],
            RIGHT_COMMON_ILIAC | LEFT_COMMON_ILIAC => &[ABDOMINAL_AORTA],
            RIGHT_EXTERNAL_ILIAC => &[RIGHT_COMMON_ILIAC],
            RIGHT_COMMON_FEMORAL => &[RIGHT_EXTERNAL_ILIAC],
            LEFT_EXTERNAL_ILIAC => &[LEFT_COMMON_ILIAC],
            LEFT_COMMON_FEMORAL => &[LEFT_EXTERNAL_ILIAC],
            BCT | LSA => &[AORTIC_ARCH],
            RSA | RCCA => &[BCT],
            RICA | RECA => &[RCCA],
            LCCA => &[AORTIC_ARCH, BCT],
            LICA | LECA => &[LCCA],
            _ => return None,
        })
    }

    /// `(right, left)` pairs of matching standard branches. In LPS, x grows towards the
    /// patient's left, so the left one of a pair lies at larger x.
    pub const RIGHT_LEFT_PAIRS: [(&str, &str); 7] = [
        (RIGHT_COMMON_ILIAC, LEFT_COMMON_ILIAC),
        (RIGHT_EXTERNAL_ILIAC, LEFT_EXTERNAL_ILIAC),
        (RIGHT_COMMON_FEMORAL, LEFT_COMMON_FEMORAL),
        (RSA, LSA),
        (RCCA, LCCA),
        (RICA, LICA),
        (RECA, LECA),
    ];
}

/// Standard region names used by the navigation tasks.
pub mod regions {
    /// `"insertion"`
    pub const INSERTION: &str = "insertion";
    /// `"descending_aorta"`
    pub const DESCENDING_AORTA: &str = "descending_aorta";
    /// `"rcca"`
    pub const RCCA: &str = "rcca";
    /// `"lcca"`
    pub const LCCA: &str = "lcca";
    /// `"rica"`
    pub const RICA: &str = "rica";
    /// `"lica"`
    pub const LICA: &str = "lica";
}
