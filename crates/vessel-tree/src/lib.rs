//! Vascular anatomy for hmmarl: a tree of named branches (centerline polylines with a lumen
//! radius per point), standard regions for the navigation tasks, and the geometric queries the
//! simulator runs every physics step.
//!
//! Coordinates are millimetres in the patient LPS frame (x towards the patient's Left, y
//! Posterior, z Superior). A [`VesselTree`] is validated on construction ([`VesselTree::from_parts`],
//! [`VesselTree::load`]) and immutable afterwards; every query is a pure, deterministic function
//! of the tree and its arguments. The only I/O is [`VesselTree::load`] and [`VesselTree::save`].
//!
//! Feature `tools` (default) adds the anatomy tools: `generator` (and `VesselTree::resolve`,
//! which turns a preset name into a tree), `slicer`, `fuse`, `mesh` and `plot`. Without it the
//! crate is the core (model, validation, JSON I/O, queries, frames, paths, regions,
//! [`augment`], [`stats`]) and pulls no PNG or font code.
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

// Pure anatomy transforms and measurements, used by the tasks (augmentation) and the tables
// (statistics): no dependencies beyond the core's.
pub mod augment;
pub mod stats;

// The tools (feature `tools`, on by default): anatomy creation, import and output. Gated so that
// the simulator and the task selection, which only query trees, build without PNG and font code.
#[cfg(feature = "tools")]
pub mod fuse;
#[cfg(feature = "tools")]
pub mod generator;
#[cfg(feature = "tools")]
pub mod mesh;
#[cfg(feature = "tools")]
pub mod plot;
#[cfg(feature = "tools")]
pub mod slicer;

#[cfg(feature = "tools")]
pub use error::ResolveError;
pub use error::{FileError, FileErrorKind, QueryError, TreeError};
pub use frame::Frame;
pub use model::{ArchType, Branch, BranchId, Insertion, Region, TreeParts, VesselTree};
pub use path::TreeLocation;
pub use query::{CenterlineHit, SegmentRef};
pub use tree::{
    ARCLENGTH_TOLERANCE_MM, MAX_COORDINATE_MM, MAX_RADIUS_MM, MIN_SEGMENT_MM, UNIT_TOLERANCE,
};
