//! Reward and episode end conditions of the study.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

/// `R = -step_penalty - path_coefficient_per_mm * delta_pathlength + target_bonus * reached`
/// (study: 0.00015, 0.001, 1). `delta_pathlength` is the change of the centerline distance from
/// the tip to the target since the previous step (negative when approaching).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct RewardConfig {
    /// Paid every step.
    pub step_penalty: f64,
    /// Per mm of path length change.
    pub path_coefficient_per_mm: f64,
    /// Paid once, on reaching the target.
    pub target_bonus: f64,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            step_penalty: 0.00015,
            path_coefficient_per_mm: 0.001,
            target_bonus: 1.0,
        }
    }
}

impl RewardConfig {
    /// Reward of one step.
    pub fn reward(&self, path_before_mm: f64, path_after_mm: f64, reached: bool) -> f64 {
        let delta = path_after_mm - path_before_mm;
        -self.step_penalty - self.path_coefficient_per_mm * delta
            + if reached { self.target_bonus } else { 0.0 }
    }
}

/// Step limits: truncation after `max_steps` (200 in training, 1500 in evaluation).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct EpisodeLimits {
    /// Steps before truncation.
    pub max_steps: u32,
}

impl EpisodeLimits {
    /// The study's training limit (200 steps, ~27 s).
    pub const TRAIN: Self = Self { max_steps: 200 };
    /// The study's evaluation limit (1500 steps, 200 s).
    pub const EVAL: Self = Self { max_steps: 1500 };
}

/// Whether the tip is inside the target sphere (centre on the centerline, radius = lumen radius
/// there). Boundary counts as inside.
pub fn target_reached(tip_mm: &Point3<f64>, centre_mm: &Point3<f64>, radius_mm: f64) -> bool {
    (tip_mm - centre_mm).norm() <= radius_mm
}

/// Why an episode failed before its time limit.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// The simulator's solve failed or produced non-finite values.
    Simulator,
    /// A device left the vessel tree (penetrated the wall beyond the tolerance).
    LeftTree,
    /// The agent produced an invalid action.
    Agent,
}

/// How a step ended the episode, if it did.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum EpisodeEnd {
    /// Target reached (terminated, success).
    Success,
    /// Terminated by a failure.
    Failure(Failure),
    /// Truncated at the step limit.
    Timeout,
}

impl EpisodeEnd {
    /// `terminated` in the Gymnasium sense (success or failure).
    pub fn terminated(self) -> bool {
        !matches!(self, Self::Timeout)
    }

    /// `truncated` in the Gymnasium sense.
    pub fn truncated(self) -> bool {
        matches!(self, Self::Timeout)
    }
}

/// Decides how a step ends: success wins over failure (the tip was in the sphere), failure over
/// timeout.
pub fn episode_end(
    reached: bool,
    failure: Option<Failure>,
    steps: u32,
    limits: EpisodeLimits,
) -> Option<EpisodeEnd> {
    if reached {
        Some(EpisodeEnd::Success)
    } else if let Some(f) = failure {
        Some(EpisodeEnd::Failure(f))
    } else if steps >= limits.max_steps {
        Some(EpisodeEnd::Timeout)
    } else {
        None
    }
}
