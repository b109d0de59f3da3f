//! Agent action (four values in [-1, 1]) <-> device speeds with units: the one place it happens.
//!
//! Order everywhere: `[guidewire translation mm/s, guidewire rotation deg/s, catheter
//! translation mm/s, catheter rotation deg/s]`, the order of the agents' action, of
//! `gcode::Axis::ALL` and of the tracker-ipc messages. An action of 1 is the full speed of
//! that degree of freedom, which is the smaller of the simulator's limit (what the agent was
//! trained with) and the robot's (what the hardware can do): an agent never commands a speed
//! it did not see in training, and the robot is never asked for more than it can give.

use gcode::RobotModel;

/// Number of action components.
pub const ACTION_DIM: usize = 4;

/// Tolerance on `|a| <= 1`: the runtime's tanh squash can round to 1 + 1 ulp in f32.
const RANGE_TOLERANCE: f32 = 1e-6;

/// Why an agent's action cannot be turned into device speeds (a fault: the policy is broken).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ActionError {
    /// Not four components.
    #[error("action has {0} components, expected 4")]
    WrongLength(usize),
    /// A component is NaN or infinite.
    #[error("action component {index} is not finite ({value})")]
    NotFinite {
        /// Component index.
        index: usize,
        /// The value.
        value: f32,
    },
    /// A component is outside [-1, 1].
    #[error("action component {index} is {value}, outside [-1, 1]")]
    OutOfRange {
        /// Component index.
        index: usize,
        /// The value.
        value: f32,
    },
}

/// Full-scale speed of each degree of freedom (mm/s, deg/s, mm/s, deg/s).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActionScale {
    /// Speed commanded by an action component of 1.
    pub full_scale: [f64; ACTION_DIM],
}

impl ActionScale {
    /// The simulator's scale: `max_translation_mm_s` for both translations, `max_rotation_deg_s`
    /// for both rotations (`rod_sim::SimParams`).
    pub fn simulator(max_translation_mm_s: f64, max_rotation_deg_s: f64) -> Self {
        Self {
            full_scale: [
                max_translation_mm_s,
                max_rotation_deg_s,
                max_translation_mm_s,
                max_rotation_deg_s,
            ],
        }
    }

    /// The simulator's scale capped by the robot's per-axis speed limits.
    pub fn for_robot(
        max_translation_mm_s: f64,
        max_rotation_deg_s: f64,
        robot: &RobotModel,
    ) -> Self {
        let mut s = Self::simulator(max_translation_mm_s, max_rotation_deg_s);
        for (v, axis) in s.full_scale.iter_mut().zip(&robot.axes) {
            *v = v.min(axis.max_speed_per_s);
        }
        s
    }

    /// Device speeds for an action; a non-finite or out-of-range component is an error, never
    /// clipped away (it means the policy is broken, and the loop must fault).
    pub fn to_speeds(&self, action: &[f32]) -> Result<[f64; ACTION_DIM], ActionError> {
        if action.len() != ACTION_DIM {
            return Err(ActionError::WrongLength(action.len()));
        }
        let mut out = [0.0; ACTION_DIM];
        for (index, (&a, o)) in action.iter().zip(&mut out).enumerate() {
            if !a.is_finite() {
                return Err(ActionError::NotFinite { index, value: a });
            }
            if a.abs() > 1.0 + RANGE_TOLERANCE {
                return Err(ActionError::OutOfRange { index, value: a });
            }
            *o = f64::from(a.clamp(-1.0, 1.0)) * self.full_scale[index];
        }
        Ok(out)
    }

    /// Device speeds for a finite action with each component clamped to [-1, 1]: the training
    /// environment's convention (an environment clips what its action space does not hold, as
    /// Gymnasium's clipping wrappers do), used by `nav_env::NavEnv::step`. The robot path uses
    /// [`ActionScale::to_speeds`], which faults instead. `None` when a component is not finite.
    pub fn to_speeds_clamped(&self, action: &[f32; ACTION_DIM]) -> Option<[f64; ACTION_DIM]> {
        if !action.iter().all(|x| x.is_finite()) {
            return None;
        }
        let mut out = [0.0; ACTION_DIM];
        for (i, (&a, o)) in action.iter().zip(&mut out).enumerate() {
            *o = f64::from(a.clamp(-1.0, 1.0)) * self.full_scale[i];
        }
        Some(out)
    }

    /// The action that commands `speeds` (the inverse of [`ActionScale::to_speeds`]), for
    /// recording filtered commands in the agents' units.
    pub fn to_action(&self, speeds: &[f64; ACTION_DIM]) -> [f64; ACTION_DIM] {
        let mut out = [0.0; ACTION_DIM];
        for i in 0..ACTION_DIM {
            out[i] = if self.full_scale[i] > 0.0 {
                speeds[i] / self.full_scale[i]
            } else {
                0.0
            };
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scales_per_axis_and_rejects_broken_actions() {
        let s = ActionScale::simulator(40.0, 180.0);
        assert_eq!(
            s.to_speeds(&[1.0, -0.5, 0.25, 0.0]).unwrap(),
            [40.0, -90.0, 10.0, 0.0]
        );
        assert_eq!(
            s.to_action(&[40.0, -90.0, 10.0, 0.0]),
            [1.0, -0.5, 0.25, 0.0]
        );
        assert_eq!(s.to_speeds(&[0.0; 3]), Err(ActionError::WrongLength(3)));
        assert!(matches!(
            s.to_speeds(&[0.0, f32::NAN, 0.0, 0.0]),
            Err(ActionError::NotFinite { index: 1, .. })
        ));
        assert!(matches!(
            s.to_speeds(&[0.0, 0.0, 1.01, 0.0]),
            Err(ActionError::OutOfRange { index: 2, .. })
        ));
        // One ulp over 1 is the squash rounding, not a fault.
        let over = f32::from_bits(1.0f32.to_bits() + 1);
        assert_eq!(s.to_speeds(&[over, 0.0, 0.0, 0.0]).unwrap()[0], 40.0);
    }

    #[test]
    fn robot_caps_the_simulator_scale() {
        let text = std::fs::read_to_string(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/robot/study-robot.toml"
        ))
        .unwrap();
        let mut robot = RobotModel::parse(&text, "study-robot.toml").unwrap();
        robot.axes[1].max_speed_per_s = 100.0;
        let s = ActionScale::for_robot(40.0, 180.0, &robot);
        // Translations: the simulator's 40 < the robot's 45; wire rotation: the robot's 100.
        assert_eq!(s.full_scale, [40.0, 100.0, 40.0, 180.0]);
    }
}
