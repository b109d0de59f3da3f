//! Wire messages: the exact bytes that travel through shared memory.
//!
//! Every message is `#[repr(C)]` plain data whose layout is fixed and written down in the crate
//! README, so that a Python (ctypes) or C++ program can produce it without linking to Rust.
//! Enumerations travel as plain integers (`u32`/`u8`) rather than Rust enums: a foreign producer
//! can write any bit pattern, and an out-of-range discriminant in a Rust enum would be undefined
//! behaviour. Decoding into the typed values of [`crate::values`] checks every integer.
//!
//! The layout is pinned by the `const` assertions at the bottom of this file: a change to a field
//! that moves an offset or changes a size does not compile. Changing a layout also requires a new
//! type name (the `V1` suffix), because iceoryx2 refuses to connect ports whose payload type names
//! differ; that is what keeps an old Python tracker from feeding a new controller wrong bytes.

use core::mem::{align_of, offset_of, size_of};

use iceoryx2::prelude::ZeroCopySend;

/// Number of tracked points per device (the tip first, then two points proximal to it).
pub const POINTS_PER_DEVICE: usize = 3;

/// Mask of the meaningful bits of [`DeviceTrack::valid_mask`]: bit `i` = point `i` is valid.
pub const VALID_MASK_BITS: u8 = 0b111;

/// iceoryx2 type name of [`TipSample`]; a Python producer must report exactly this string.
pub const TIP_SAMPLE_TYPE_NAME: &str = "hmmarl::TipSampleV1";
/// iceoryx2 type name of [`OperatorCommand`].
pub const OPERATOR_COMMAND_TYPE_NAME: &str = "hmmarl::OperatorCommandV1";
/// iceoryx2 type name of [`ControllerStatus`].
pub const CONTROLLER_STATUS_TYPE_NAME: &str = "hmmarl::ControllerStatusV1";

/// Tracked points of one device (guidewire or catheter) in the image plane.
///
/// 32 bytes, alignment 4. Points are in millimetres in the image plane, origin at the image's
/// top-left corner, x to the right, y downwards; point 0 is the device tip.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("hmmarl::DeviceTrackV1")]
pub struct DeviceTrack {
    /// `[x_mm, y_mm]` for points 0 (tip), 1 and 2. Values of invalid points are ignored (may be NaN).
    pub points_mm: [[f32; 2]; POINTS_PER_DEVICE],
    /// Bit `i` set = point `i` is valid. Valid points must form a prefix (tip first): 0b000,
    /// 0b001, 0b011 or 0b111. Bits 3..7 must be zero.
    pub valid_mask: u8,
    /// Must be zero (room for future flags).
    pub reserved: [u8; 3],
    /// Tracker confidence in `[0, 1]` for this device.
    pub confidence: f32,
}

/// One tracked frame: tip points of both devices.
///
/// 96 bytes, alignment 8. Service `hmmarl/tracker/tip` (by default).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("hmmarl::TipSampleV1")]
pub struct TipSample {
    /// Frame counter of the producer, +1 per frame; gaps and reordering are reported.
    pub sequence: u64,
    /// Capture time of the frame, nanoseconds since the Unix epoch (CLOCK_REALTIME); not 0.
    pub capture_time_ns: u64,
    /// [`crate::values::Source`] as its integer value (1 camera, 2 fluoroscopy, 3 simulation).
    pub source: u32,
    /// Must be zero.
    pub reserved: u32,
    /// Width of the image plane in mm (x range `[0, width]`), finite and in `(0, 10_000]`.
    pub image_width_mm: f32,
    /// Height of the image plane in mm (y range `[0, height]`), finite and in `(0, 10_000]`.
    pub image_height_mm: f32,
    /// Guidewire points.
    pub guidewire: DeviceTrack,
    /// Guide catheter points.
    pub catheter: DeviceTrack,
}

/// One command from the operator (the clinician's pause / resume / abort / manual override).
///
/// 40 bytes, alignment 8. Service `hmmarl/operator/command` (by default).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("hmmarl::OperatorCommandV1")]
pub struct OperatorCommand {
    /// Command counter of the producer, +1 per command.
    pub sequence: u64,
    /// Time the command was issued, nanoseconds since the Unix epoch; not 0.
    pub issue_time_ns: u64,
    /// [`crate::values::CommandKind`] as its integer value (1 pause, 2 resume, 3 abort,
    /// 4 manual override).
    pub command: u32,
    /// Must be zero.
    pub reserved: u32,
    /// Manual override velocities `[guidewire translation mm/s, guidewire rotation deg/s,
    /// catheter translation mm/s, catheter rotation deg/s]`; finite; all zero unless the command
    /// is manual override.
    pub override_velocity: [f32; 4],
}

/// What the controller is doing, published once per control step for monitors.
///
/// 72 bytes, alignment 8. Service `hmmarl/controller/status` (by default).
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Default, ZeroCopySend)]
#[type_name("hmmarl::ControllerStatusV1")]
pub struct ControllerStatus {
    /// Control step counter, +1 per step.
    pub sequence: u64,
    /// Time of the control step, nanoseconds since the Unix epoch; not 0.
    pub step_time_ns: u64,
    /// [`crate::values::ActiveAgent`] as its integer value (0 none, 1 A1, 2 A2R, 3 A2L, 4 A3R, 5 A3L).
    pub active_agent: u32,
    /// Index of the current sub-task in the route chosen by the task selection module (0-based).
    pub sub_task_index: u32,
    /// [`crate::values::ControllerMode`] as its integer value.
    pub mode: u32,
    /// Must be zero.
    pub reserved: u32,
    /// Intermediate target of the active agent, image-plane mm `[x, y]`; finite.
    pub intermediate_target_mm: [f32; 2],
    /// Last commanded action, same units and order as [`OperatorCommand::override_velocity`].
    pub last_action: [f32; 4],
    /// Age of the tip sample the step used, nanoseconds.
    pub sample_age_ns: u64,
    /// 1 = the robot is held in its safe state (devices stopped), 0 = not; other values invalid.
    pub safe_state: u8,
    /// Must be zero.
    pub reserved_tail: [u8; 7],
}

// ---- layout pinned at compile time (must match the tables in README.md) ----
const _: () = {
    assert!(size_of::<DeviceTrack>() == 32);
    assert!(align_of::<DeviceTrack>() == 4);
    assert!(offset_of!(DeviceTrack, points_mm) == 0);
    assert!(offset_of!(DeviceTrack, valid_mask) == 24);
    assert!(offset_of!(DeviceTrack, reserved) == 25);
    assert!(offset_of!(DeviceTrack, confidence) == 28);

    assert!(size_of::<TipSample>() == 96);
    assert!(align_of::<TipSample>() == 8);
    assert!(offset_of!(TipSample, sequence) == 0);
    assert!(offset_of!(TipSample, capture_time_ns) == 8);
    assert!(offset_of!(TipSample, source) == 16);
    assert!(offset_of!(TipSample, reserved) == 20);
    assert!(offset_of!(TipSample, image_width_mm) == 24);
    assert!(offset_of!(TipSample, image_height_mm) == 28);
    assert!(offset_of!(TipSample, guidewire) == 32);
    assert!(offset_of!(TipSample, catheter) == 64);

    assert!(size_of::<OperatorCommand>() == 40);
    assert!(align_of::<OperatorCommand>() == 8);
    assert!(offset_of!(OperatorCommand, sequence) == 0);
    assert!(offset_of!(OperatorCommand, issue_time_ns) == 8);
    assert!(offset_of!(OperatorCommand, command) == 16);
    assert!(offset_of!(OperatorCommand, reserved) == 20);
    assert!(offset_of!(OperatorCommand, override_velocity) == 24);

    assert!(size_of::<ControllerStatus>() == 72);
    assert!(align_of::<ControllerStatus>() == 8);
    assert!(offset_of!(ControllerStatus, sequence) == 0);
    assert!(offset_of!(ControllerStatus, step_time_ns) == 8);
    assert!(offset_of!(ControllerStatus, active_agent) == 16);
    assert!(offset_of!(ControllerStatus, sub_task_index) == 20);
    assert!(offset_of!(ControllerStatus, mode) == 24);
    assert!(offset_of!(ControllerStatus, reserved) == 28);
    assert!(offset_of!(ControllerStatus, intermediate_target_mm) == 32);
    assert!(offset_of!(ControllerStatus, last_action) == 40);
    assert!(offset_of!(ControllerStatus, sample_age_ns) == 56);
    assert!(offset_of!(ControllerStatus, safe_state) == 64);
    assert!(offset_of!(ControllerStatus, reserved_tail) == 65);
};

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn type_names_are_the_documented_constants() {
        // SAFETY: `type_name` is `unsafe` only because a wrong name breaks cross-language
        // compatibility; reading it has no memory-safety precondition.
        unsafe {
            assert_eq!(TipSample::type_name(), TIP_SAMPLE_TYPE_NAME);
            assert_eq!(OperatorCommand::type_name(), OPERATOR_COMMAND_TYPE_NAME);
            assert_eq!(ControllerStatus::type_name(), CONTROLLER_STATUS_TYPE_NAME);
        }
    }
}
