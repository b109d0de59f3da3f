//! rod-sim: a fast, deterministic, quasi-static simulator of a guidewire inside a guide
//! catheter in a vessel tree, with a virtual fluoroscopy projection.
//!
//! * [`device`]: device parameters (TOML files in `assets/devices/`, presets `realistic` and
//!   `paper`).
//! * [`lumen`]: the [`Lumen`] trait the contact model queries, with analytic tubes and a
//!   polyline [`TubeNetwork`] (built from a `vessel_tree::VesselTree`).
//! * [`rod`]: one incremental-potential solve (banded Newton with line search).
//! * [`sim`]: the two-device [`Simulator`] (actuation, coaxial coupling, substeps, outputs,
//!   snapshot/restore).
//! * [`fluoro`]: the C-arm projection.
//!
//! The crate is pure: no I/O, no clock, no threads, no global RNG, no `mul_add`; the same inputs
//! give the same bits (pinned by a golden-hash test).
#![warn(missing_docs)]
// Index loops mirror the block/stencil formulas of the solver; iterator chains would obscure them.
#![allow(clippy::needless_range_loop)]

pub mod banded;
pub mod device;
pub mod fluoro;
pub mod lumen;
pub mod rod;
pub mod scenarios;
pub mod sim;
pub mod v3;

pub use device::{
    DeviceFileError, DeviceId, DeviceParams, DeviceSet, WallClass, WallModel, WallParams,
};
pub use fluoro::CArm;
pub use lumen::{
    BranchSpec, CurvedTube, Entry, FreeSpace, Lumen, LumenHint, LumenHit, TubeNetwork,
};
pub use rod::{CompliantSolve, RodProblem, RodSolver, SolveInfo, SolveStatus, SolverParams};
pub use sim::{
    Action, DeviceAction, RestoreError, STUDY_ROBOT_GRIP_N, SimParams, SimState, Simulator,
    StepReport,
};
pub use v3::V3;
