//! Vascular anatomy for hmmarl: a tree of named branches (centerline polylines with a lumen
//! radius per point), standard regions for the navigation tasks, and the geometric queries the
//! simulator runs every physics step.
#![warn(missing_docs)]

pub mod model;

pub use model::{ArchType, Branch, BranchId, Insertion, Region, VesselTree};
