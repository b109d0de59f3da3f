//! nav-env: the study's navigation tasks on the rod simulator.
//!
//! * [`catalogue`]: sub-tasks A1, A2R, A2L, A3R, A3L and the long tasks A1,2 / A2,3 / A1,2,3
//!   (right and left) as data, 20 start and 20 target points per region, the fixed train/eval
//!   split of target points.
//! * [`observation`]: the study's 18-value observation from tracked 2-D points only (re-exported
//!   from `control`, where the robot loop uses the same builder; each step's localise -> TSM ->
//!   observation is `control::Perception`).
//! * [`reward`]: reward, target test and episode end conditions.
//! * [`stats`] and [`metrics`]: SR with Wilson interval, PT, PR, wall force, paired t-tests.
//! * [`env`](mod@env): episodes on rod-sim (`NavEnv::reset` / `step`), the tracking model, domain
//!   randomisation, the vectorised [`VecEnv`].
//! * [`render`]: the fluoroscopy view as an RGB image.
//! * [`expert`]: the privileged scripted controller; [`eval`]: running evaluation episodes.
//!
//! Pure: no I/O, no clock, no global RNG; every random choice comes from a seed.
#![warn(missing_docs)]

pub mod catalogue;
pub mod env;
mod error;
pub mod eval;
pub mod expert;
pub mod metrics;
/// The robot loop's stall guard thresholds ([`EnvOptions::stall_guard`]).
pub use control::StallConfig;
/// The observation builder, shared with the robot loop (it lives in `control`).
pub use control::observation;
pub mod render;
pub mod reward;
pub mod stats;

pub use catalogue::{Catalogue, EpisodeSpec, RegionPoint, Split, SubTask, Task};
pub use env::{
    CArmProjection, EnvOptions, Mode, NavEnv, Randomisation, StepInfo, StepOutput, VecEnv,
    simulator_action,
};
pub use error::{Boxed, NavError};
pub use expert::{Expert, ExpertConfig, PrivilegedView};
pub use metrics::{EpisodeRecord, TaskComparison, TaskSummary};
pub use observation::{ImageBounds, OBSERVATION_LEN, ObservationBuilder};
pub use reward::{EpisodeEnd, EpisodeLimits, Failure, RewardConfig};
