//! What configures an environment: devices, simulator, view, reward, limits, split, mode,
//! domain randomisation, localiser, TSM and expert settings.

use rod_sim::{CArm, DeviceSet, SimParams};
use serde::{Deserialize, Serialize};
use tsm::{LocaliserConfig, TsmConfig};

use crate::Split;
use crate::expert::ExpertConfig;
use crate::reward::{EpisodeLimits, RewardConfig};

/// How the agents of a long task are organised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// HM-MARL: one agent per sub-task, chained by the TSM (intermediate targets).
    Hm,
    /// SA-RL: one agent for the whole task, aiming at the final target from the start.
    Sa,
}

/// Domain randomisation, all drawn from the episode seed. Defaults: everything off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomisation {
    /// Anatomy augmentation (the study's +-10 deg rotations, 0.7-1.3 height and width scale).
    pub augment_anatomy: bool,
    /// Wall friction coefficient range (`None`: the simulator's value).
    pub friction_range: Option<[f64; 2]>,
    /// Scale range of both devices' bending stiffness (`None`: 1).
    pub stiffness_scale_range: Option<[f64; 2]>,
    /// Standard deviation of Gaussian noise on each tracked image coordinate, mm.
    pub tracking_noise_mm: f64,
    /// Frames of tracking latency (the observation shows the image of `n` steps ago).
    pub tracking_latency_frames: u32,
    /// Probability that a frame is dropped (the last delivered points are repeated).
    pub dropped_frame_probability: f64,
}

impl Default for Randomisation {
    fn default() -> Self {
        Self {
            augment_anatomy: false,
            friction_range: None,
            stiffness_scale_range: None,
            tracking_noise_mm: 0.0,
            tracking_latency_frames: 0,
            dropped_frame_probability: 0.0,
        }
    }
}

impl Randomisation {
    pub(super) fn physics_is_fixed(&self) -> bool {
        !self.augment_anatomy
            && self.friction_range.is_none()
            && self.stiffness_scale_range.is_none()
    }
}

/// Everything that configures an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvOptions {
    /// The two devices.
    pub devices: DeviceSet,
    /// Simulator settings (control period, speed limits, friction).
    pub sim: SimParams,
    /// Fluoroscopy view.
    pub carm: CArm,
    /// Reward coefficients.
    pub reward: RewardConfig,
    /// Truncation.
    pub limits: EpisodeLimits,
    /// Which half of the target points to draw from.
    pub split: Split,
    /// HM-MARL or single agent.
    pub mode: Mode,
    /// Domain randomisation.
    pub randomisation: Randomisation,
    /// Localisation tuning.
    pub localiser: LocaliserConfig,
    /// TSM hysteresis.
    pub tsm: TsmConfig,
    /// The expert (start states, `act_expert`).
    pub expert: ExpertConfig,
    /// A device penetrating the wall by more than this has left the tree (failure), mm.
    pub max_penetration_mm: f64,
    /// Steps the expert may take to produce a start state.
    pub start_state_steps: u32,
    /// rod-sim's mouth-wide lumen search (`TubeNetwork::with_mouth_search`, on by default):
    /// slow pushes can enter side branches. Off reproduces results made before it was the
    /// default.
    pub mouth_search: bool,
    /// The robot loop's stall guard (`control::StallGuard`, control README "Stall guard")
    /// applied to the agent's actions: once the commanded wire advance is `advance_mm` beyond
    /// where the tracked tip last moved, both translations are held at <= 0, as the loop's
    /// safety filter holds them. `None` (the default): actions go to the simulator as given.
    pub stall_guard: Option<control::StallConfig>,
}

impl EnvOptions {
    /// The same options with the compliant arterial wall (`hmmarl eval --compliant-walls`,
    /// rod-sim README "Compliant wall") and/or the study robot's drive slip (`--drive-slip`,
    /// `rod_sim::STUDY_ROBOT_GRIP_N`); both together are the simulator's physical setting
    /// (rod-sim README, "Drive slip"). `false` leaves that part as it is.
    pub fn with_walls_and_slip(mut self, compliant_walls: bool, drive_slip: bool) -> Self {
        if compliant_walls {
            self.devices.wall = rod_sim::WallModel::arterial();
        }
        if drive_slip {
            self.sim.drive_grip_n = rod_sim::STUDY_ROBOT_GRIP_N;
        }
        self
    }

    /// The study's evaluation setting: realistic devices, default view, 1500 steps, eval split,
    /// HM-MARL, no randomisation.
    pub fn evaluation() -> Self {
        Self {
            devices: DeviceSet::preset("realistic")
                .expect("the realistic preset ships with rod-sim"),
            sim: SimParams::default(),
            carm: CArm::default(),
            reward: RewardConfig::default(),
            limits: EpisodeLimits::EVAL,
            split: Split::Eval,
            mode: Mode::Hm,
            randomisation: Randomisation::default(),
            localiser: LocaliserConfig::default(),
            tsm: TsmConfig::default(),
            expert: ExpertConfig::default(),
            max_penetration_mm: 3.0,
            start_state_steps: 1500,
            mouth_search: true,
            stall_guard: None,
        }
    }

    /// The study's training setting: as [`Self::evaluation`] with 200 steps and the train split.
    pub fn training() -> Self {
        Self {
            limits: EpisodeLimits::TRAIN,
            split: Split::Train,
            ..Self::evaluation()
        }
    }
}
