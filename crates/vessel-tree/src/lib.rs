//! Vascular anatomy for hmmarl: a tree of named branches (centerline polylines with a lumen
//! radius per point), standard regions for the navigation tasks, and the geometric queries the
//! simulator runs every physics step.
#![warn(missing_docs)]

pub mod model;

// Anatomy creation and tools (generator, augmentation, 3D Slicer import, scan fusion, statistics,
// meshing, plotting).
pub mod augment;
pub mod fuse;
pub mod generator;
pub mod mesh;
pub mod plot;
pub mod slicer;
pub mod stats;

pub use model::{ArchType, Branch, BranchId, Insertion, Region, VesselTree};
