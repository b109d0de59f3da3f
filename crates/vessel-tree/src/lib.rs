//! Vascular anatomy for hmmarl: a tree of named branches (centerline polylines with a lumen
//! radius per point), standard regions for the navigation tasks, and the geometric queries the
//! simulator runs every physics step.
//!
//! Coordinates are millimetres in the patient LPS frame (x towards the patient's Left, y
//! Posterior, z Superior). A [`VesselTree`] is validated on construction ([`VesselTree::from_parts`],
//! [`VesselTree::load`]) and immutable afterwards; every query is a pure, deterministic function
//! of the tree and its arguments. The only I/O is [`VesselTree::load`] and [`VesselTree::save`].
//!
//! Abbreviations: BCT brachiocephalic trunk, CCA / ICA / ECA common / internal / external carotid
//! artery (R/L prefix: right/left), RSA / LSA right/left subclavian artery, BVH bounding-volume
//! hierarchy, LPS left-posterior-superior.
#![warn(missing_docs)]

pub mod error;
pub mod frame;
mod geom;
pub mod io;
pub mod model;
pub mod path;
pub mod query;
mod region;
mod tree;

// Anatomy creation and tools (generator, augmentation, 3D Slicer import, scan fusion, statistics,
// meshing, plotting).
pub mod augment;
pub mod fuse;
pub mod generator;
pub mod mesh;
pub mod plot;
pub mod slicer;
pub mod stats;

pub use error::{FileError, FileErrorKind, QueryError, ResolveError, TreeError};
pub use frame::Frame;
pub use model::{ArchType, Branch, BranchId, Insertion, Region, TreeParts, VesselTree};
pub use path::TreeLocation;
pub use query::{CenterlineHit, SegmentRef};
pub use tree::{
    ARCLENGTH_TOLERANCE_MM, MAX_COORDINATE_MM, MAX_RADIUS_MM, MIN_SEGMENT_MM, UNIT_TOLERANCE,
};
