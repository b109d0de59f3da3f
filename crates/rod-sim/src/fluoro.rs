//! Virtual fluoroscopy: a parallel-projection C-arm mapping 3-D points to the 2-D image plane.
//!
//! Angles follow the clinical convention: LAO/RAO rotates the C-arm about the patient's
//! longitudinal (superior) axis, cranial/caudal about the left-right axis. The rotation is
//! composed like stEVE's `image_rot_zx` (`R = Rz(-a_z) * Rx(-a_x)`), then the anterior-posterior
//! (depth) axis is dropped. Image coordinates are millimetres in the isocentre plane:
//! `u` towards the patient's left, `v` towards superior (for a 0/0 AP view).

use crate::v3::V3;
use serde::{Deserialize, Serialize};

/// A C-arm orientation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CArm {
    /// Left anterior oblique angle, degrees (negative: right anterior oblique).
    pub lao_deg: f64,
    /// Cranial angle, degrees (negative: caudal).
    pub cranial_deg: f64,
}

impl Default for CArm {
    /// stEVE's default view, `image_rot_zx = [20, 5]`.
    fn default() -> Self {
        CArm {
            lao_deg: 20.0,
            cranial_deg: 5.0,
        }
    }
}

impl CArm {
    /// Rows of the rotation matrix `Rz(-lao) * Rx(-cranial)`.
    fn rotation(&self) -> [V3; 3] {
        let (sz, cz) = (-self.lao_deg.to_radians()).sin_cos();
        let (sx, cx) = (-self.cranial_deg.to_radians()).sin_cos();
        // Rz * Rx
        [
            V3::new(cz, -sz * cx, sz * sx),
            V3::new(sz, cz * cx, -cz * sx),
            V3::new(0.0, sx, cx),
        ]
    }

    /// Image-plane coordinates (u, v) of a 3-D point, mm.
    pub fn project(&self, p: V3) -> [f64; 2] {
        let r = self.rotation();
        [r[0].dot(p), r[2].dot(p)]
    }

    /// Depth of a point along the viewing axis, mm (dropped by [`Self::project`]).
    pub fn depth(&self, p: V3) -> f64 {
        self.rotation()[1].dot(p)
    }
}
