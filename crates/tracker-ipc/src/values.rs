//! Plain values that control code works with, and the checked conversion from / to the wire.
//!
//! Nothing here mentions iceoryx2: the controller receives a [`TrackedTip`], an [`Operator`] or a
//! [`Status`] by value, already validated. [`decode_tip`] and friends are the only way in from the
//! wire, and every way a message can be malformed is a [`Rejection`] variant naming the field.

use core::mem::offset_of;

use crate::messages::{
    ControllerStatus, DeviceTrack, OperatorCommand, POINTS_PER_DEVICE, TipSample,
};

/// Largest accepted image-plane side, mm (a sanity bound: a fluoroscopy detector is ~0.4 m).
pub const MAX_IMAGE_SIDE_MM: f32 = 10_000.0;

/// Where a tip sample came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// A video camera looking at the in-vitro phantom.
    Camera = 1,
    /// A fluoroscopy image (the clinical case).
    Fluoroscopy = 2,
    /// The simulator's fluoroscopy projection or a replayed recording.
    Simulation = 3,
}

impl Source {
    /// Decodes the wire integer.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            1 => Some(Self::Camera),
            2 => Some(Self::Fluoroscopy),
            3 => Some(Self::Simulation),
            _ => None,
        }
    }

    /// Lower-case name, as in the CLI and the CSV format.
    pub fn name(self) -> &'static str {
        match self {
            Self::Camera => "camera",
            Self::Fluoroscopy => "fluoroscopy",
            Self::Simulation => "simulation",
        }
    }

    /// Parses [`Source::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Camera, Self::Fluoroscopy, Self::Simulation]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// One of the two tracked devices.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Device {
    /// The guidewire (inner device).
    Guidewire,
    /// The guide catheter (outer device).
    Catheter,
}

impl core::fmt::Display for Device {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(match self {
            Self::Guidewire => "guidewire",
            Self::Catheter => "catheter",
        })
    }
}

/// Operator command kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum CommandKind {
    /// Stop moving and hold; autonomy resumes on [`CommandKind::Resume`].
    Pause = 1,
    /// Continue autonomous navigation after a pause or a manual override.
    Resume = 2,
    /// Stop for good: the controller goes to its safe state and ends the run.
    Abort = 3,
    /// The operator drives the devices with the given velocities until resume/pause/abort.
    ManualOverride = 4,
    /// Begin autonomous navigation of the controller's task (from idle).
    Start = 5,
    /// Withdraw the devices (the controller allows only retracting motion) until paused,
    /// resumed or aborted.
    Retract = 6,
    /// The operator is present (dead-man switch): a controller with a heartbeat timeout holds
    /// the devices when none arrives in time.
    Heartbeat = 7,
}

impl CommandKind {
    /// Decodes the wire integer.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            1 => Some(Self::Pause),
            2 => Some(Self::Resume),
            3 => Some(Self::Abort),
            4 => Some(Self::ManualOverride),
            5 => Some(Self::Start),
            6 => Some(Self::Retract),
            7 => Some(Self::Heartbeat),
            _ => None,
        }
    }

    /// Lower-case name, as in the CLI.
    pub fn name(self) -> &'static str {
        match self {
            Self::Pause => "pause",
            Self::Resume => "resume",
            Self::Abort => "abort",
            Self::ManualOverride => "manual-override",
            Self::Start => "start",
            Self::Retract => "retract",
            Self::Heartbeat => "heartbeat",
        }
    }
}

/// Which HM-MARL agent is acting, as the controller's status reports it (A1 femoral ->
/// descending aorta, A2R/A2L -> right/left common carotid, A3R/A3L -> right/left internal
/// carotid). Not to be confused with `tsm::Agent`, the trait every controller of a sub-task
/// implements: this is an identifier on the wire, 1-based with 0 for none, while the TSM names
/// agents by their 0-based index in the plan (in HM mode the study's order A1, A2R, A2L, A3R,
/// A3L); [`ActiveAgent::from_sub_task_index`] and [`ActiveAgent::sub_task_index`] convert.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ActiveAgent {
    /// No agent active (idle, paused, finished).
    None = 0,
    /// Femoral artery -> descending aorta.
    A1 = 1,
    /// Aorta -> right common carotid.
    A2R = 2,
    /// Aorta -> left common carotid.
    A2L = 3,
    /// Right common -> right internal carotid.
    A3R = 4,
    /// Left common -> left internal carotid.
    A3L = 5,
}

impl ActiveAgent {
    /// The five agents in the study's order: the TSM's 0-based agent index in HM mode.
    pub const SUB_TASKS: [ActiveAgent; 5] = [
        ActiveAgent::A1,
        ActiveAgent::A2R,
        ActiveAgent::A2L,
        ActiveAgent::A3R,
        ActiveAgent::A3L,
    ];

    /// The agent of a 0-based sub-task index (`tsm::Decision::agent` in HM mode); `None` (the
    /// Rust option) for an index beyond the five.
    pub fn from_sub_task_index(index: usize) -> Option<Self> {
        Self::SUB_TASKS.get(index).copied()
    }

    /// The 0-based sub-task index of this agent; `None` for [`ActiveAgent::None`].
    pub fn sub_task_index(self) -> Option<usize> {
        Self::SUB_TASKS.iter().position(|&a| a == self)
    }

    /// Decodes the wire integer.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            0 => Some(Self::None),
            1 => Some(Self::A1),
            2 => Some(Self::A2R),
            3 => Some(Self::A2L),
            4 => Some(Self::A3R),
            5 => Some(Self::A3L),
            _ => None,
        }
    }
}

/// What the controller is doing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ControllerMode {
    /// Waiting to start.
    Idle = 1,
    /// Autonomous navigation.
    Navigating = 2,
    /// Paused by the operator (or by stale tracking), devices held.
    Paused = 3,
    /// The operator drives the devices.
    ManualOverride = 4,
    /// Aborted; devices held in the safe state.
    Aborted = 5,
    /// Target reached.
    Finished = 6,
}

impl ControllerMode {
    /// Decodes the wire integer.
    pub fn from_wire(value: u32) -> Option<Self> {
        match value {
            1 => Some(Self::Idle),
            2 => Some(Self::Navigating),
            3 => Some(Self::Paused),
            4 => Some(Self::ManualOverride),
            5 => Some(Self::Aborted),
            6 => Some(Self::Finished),
            _ => None,
        }
    }
}

/// The valid points of one device, tip first.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DevicePoints {
    points_mm: [[f32; 2]; POINTS_PER_DEVICE],
    len: usize,
    /// Tracker confidence in `[0, 1]`.
    pub confidence: f32,
}

impl DevicePoints {
    /// Builds from up to three points (more are an error: `None`).
    pub fn new(points_mm: &[[f32; 2]], confidence: f32) -> Option<Self> {
        if points_mm.len() > POINTS_PER_DEVICE {
            return None;
        }
        let mut all = [[0.0; 2]; POINTS_PER_DEVICE];
        all[..points_mm.len()].copy_from_slice(points_mm);
        Some(Self {
            points_mm: all,
            len: points_mm.len(),
            confidence,
        })
    }

    /// The valid points, tip first (0 to 3 of them).
    pub fn points_mm(&self) -> &[[f32; 2]] {
        &self.points_mm[..self.len]
    }

    /// The tip, if the device was seen.
    pub fn tip_mm(&self) -> Option<[f32; 2]> {
        self.points_mm().first().copied()
    }
}

/// A validated tracked frame, as the control code receives it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackedTip {
    /// Producer's frame counter.
    pub sequence: u64,
    /// Capture time, ns since the Unix epoch.
    pub capture_time_ns: u64,
    /// Where the frame came from.
    pub source: Source,
    /// Image-plane size `[width, height]`, mm.
    pub image_size_mm: [f32; 2],
    /// Guidewire points.
    pub guidewire: DevicePoints,
    /// Guide catheter points.
    pub catheter: DevicePoints,
}

/// A validated operator command.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Operator {
    /// Producer's command counter.
    pub sequence: u64,
    /// Issue time, ns since the Unix epoch.
    pub issue_time_ns: u64,
    /// What to do.
    pub kind: CommandKind,
    /// Manual override velocities (zero unless `kind` is manual override), see
    /// [`OperatorCommand::override_velocity`].
    pub override_velocity: [f32; 4],
}

/// A validated controller status.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Status {
    /// Control step counter.
    pub sequence: u64,
    /// Step time, ns since the Unix epoch.
    pub step_time_ns: u64,
    /// Active agent.
    pub active_agent: ActiveAgent,
    /// Index of the current sub-task in the route.
    pub sub_task_index: u32,
    /// What the controller is doing.
    pub mode: ControllerMode,
    /// Intermediate target, image-plane mm.
    pub intermediate_target_mm: [f32; 2],
    /// Last action, see [`ControllerStatus::last_action`].
    pub last_action: [f32; 4],
    /// Age of the tip sample used by the step, ns.
    pub sample_age_ns: u64,
    /// Devices held in the safe state.
    pub safe_state: bool,
}

/// The field a [`Rejection`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Field {
    /// `capture_time_ns` / `issue_time_ns` / `step_time_ns`.
    Time,
    /// `source`.
    Source,
    /// A reserved field, as the README's layout tables name it, with the message's type.
    Reserved {
        /// Message type and field path, e.g. `TipSample.catheter.reserved`.
        name: &'static str,
        /// Byte offset in the message of the first byte that is not zero.
        offset: usize,
    },
    /// `image_width_mm`.
    ImageWidth,
    /// `image_height_mm`.
    ImageHeight,
    /// Point `index` of a device.
    Point {
        /// Which device.
        device: Device,
        /// Which point (0 = tip).
        index: usize,
    },
    /// `valid_mask` of a device.
    ValidMask(Device),
    /// `confidence` of a device.
    Confidence(Device),
    /// `command`.
    Command,
    /// `override_velocity[index]`.
    OverrideVelocity(usize),
    /// `active_agent`.
    ActiveAgent,
    /// `mode`.
    Mode,
    /// `intermediate_target_mm`.
    IntermediateTarget,
    /// `last_action[index]`.
    LastAction(usize),
    /// `safe_state`.
    SafeState,
}

impl core::fmt::Display for Field {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        match self {
            Self::Time => f.write_str("time"),
            Self::Source => f.write_str("source"),
            Self::Reserved { name, offset } => write!(f, "{name} (offset {offset})"),
            Self::ImageWidth => f.write_str("image_width_mm"),
            Self::ImageHeight => f.write_str("image_height_mm"),
            Self::Point { device, index } => write!(f, "{device}.points_mm[{index}]"),
            Self::ValidMask(d) => write!(f, "{d}.valid_mask"),
            Self::Confidence(d) => write!(f, "{d}.confidence"),
            Self::Command => f.write_str("command"),
            Self::OverrideVelocity(i) => write!(f, "override_velocity[{i}]"),
            Self::ActiveAgent => f.write_str("active_agent"),
            Self::Mode => f.write_str("mode"),
            Self::IntermediateTarget => f.write_str("intermediate_target_mm"),
            Self::LastAction(i) => write!(f, "last_action[{i}]"),
            Self::SafeState => f.write_str("safe_state"),
        }
    }
}

/// Why a wire message was rejected.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum Rejection {
    /// A float is NaN or infinite.
    #[error("{field} is not finite ({value})")]
    NonFinite {
        /// Which field.
        field: Field,
        /// The value.
        value: f32,
    },
    /// An enumeration field holds an integer that names no variant.
    #[error("{field} has no variant with value {value}")]
    InvalidEnum {
        /// Which field.
        field: Field,
        /// The integer found.
        value: u32,
    },
    /// A reserved field is not zero.
    #[error("{field} must be zero")]
    ReservedNotZero {
        /// Which field.
        field: Field,
    },
    /// The time stamp is zero (not set by the producer).
    #[error("{field} is zero (time stamp not set)")]
    MissingTime {
        /// Which field.
        field: Field,
    },
    /// The image size is not in `(0, MAX_IMAGE_SIDE_MM]`.
    #[error("{field} = {value} mm is outside (0, {MAX_IMAGE_SIDE_MM}]")]
    BadImageSize {
        /// Which side.
        field: Field,
        /// The value.
        value: f32,
    },
    /// A valid point lies outside the image plane.
    #[error("{field} = ({x_mm}, {y_mm}) mm is outside the {width_mm} x {height_mm} mm image")]
    OutOfImage {
        /// Which point.
        field: Field,
        /// x of the point.
        x_mm: f32,
        /// y of the point.
        y_mm: f32,
        /// Image width.
        width_mm: f32,
        /// Image height.
        height_mm: f32,
    },
    /// The validity mask has bits above bit 2 set, or the valid points are not a tip-first prefix.
    #[error("{field} = {mask:#010b} is not one of 0b000, 0b001, 0b011, 0b111")]
    BadValidFlags {
        /// Which mask.
        field: Field,
        /// The mask found.
        mask: u8,
    },
    /// Confidence outside `[0, 1]`.
    #[error("{field} = {value} is outside [0, 1]")]
    ConfidenceOutOfRange {
        /// Which field.
        field: Field,
        /// The value.
        value: f32,
    },
    /// Override velocities on a command other than manual override.
    #[error("{field} = {value} must be zero for a {command} command")]
    UnexpectedOverride {
        /// Which velocity.
        field: Field,
        /// The value.
        value: f32,
        /// The command name.
        command: &'static str,
    },
    /// A boolean byte other than 0 or 1.
    #[error("{field} = {value} is not 0 or 1")]
    BadBool {
        /// Which field.
        field: Field,
        /// The byte found.
        value: u8,
    },
}

fn finite(field: Field, value: f32) -> Result<f32, Rejection> {
    if value.is_finite() {
        Ok(value)
    } else {
        Err(Rejection::NonFinite { field, value })
    }
}

fn decode_device(
    device: Device,
    track: &DeviceTrack,
    width_mm: f32,
    height_mm: f32,
) -> Result<DevicePoints, Rejection> {
    let mask = track.valid_mask;
    let len = match mask {
        0b000 => 0,
        0b001 => 1,
        0b011 => 2,
        0b111 => 3,
        _ => {
            return Err(Rejection::BadValidFlags {
                field: Field::ValidMask(device),
                mask,
            });
        }
    };
    if let Some(i) = track.reserved.iter().position(|&b| b != 0) {
        let (name, at) = match device {
            Device::Guidewire => (
                "TipSample.guidewire.reserved",
                offset_of!(TipSample, guidewire),
            ),
            Device::Catheter => (
                "TipSample.catheter.reserved",
                offset_of!(TipSample, catheter),
            ),
        };
        return Err(Rejection::ReservedNotZero {
            field: Field::Reserved {
                name,
                offset: at + offset_of!(DeviceTrack, reserved) + i,
            },
        });
    }
    for (index, point) in track.points_mm[..len].iter().enumerate() {
        let field = Field::Point { device, index };
        let x_mm = finite(field, point[0])?;
        let y_mm = finite(field, point[1])?;
        if !(0.0..=width_mm).contains(&x_mm) || !(0.0..=height_mm).contains(&y_mm) {
            return Err(Rejection::OutOfImage {
                field,
                x_mm,
                y_mm,
                width_mm,
                height_mm,
            });
        }
    }
    let field = Field::Confidence(device);
    let confidence = finite(field, track.confidence)?;
    if !(0.0..=1.0).contains(&confidence) {
        return Err(Rejection::ConfidenceOutOfRange {
            field,
            value: confidence,
        });
    }
    let mut points_mm = [[0.0; 2]; POINTS_PER_DEVICE];
    points_mm[..len].copy_from_slice(&track.points_mm[..len]);
    Ok(DevicePoints {
        points_mm,
        len,
        confidence,
    })
}

fn image_side(field: Field, value: f32) -> Result<f32, Rejection> {
    let value = finite(field, value)?;
    if value > 0.0 && value <= MAX_IMAGE_SIDE_MM {
        Ok(value)
    } else {
        Err(Rejection::BadImageSize { field, value })
    }
}

/// Validates a wire [`TipSample`] and converts it to a [`TrackedTip`].
pub fn decode_tip(sample: &TipSample) -> Result<TrackedTip, Rejection> {
    if sample.capture_time_ns == 0 {
        return Err(Rejection::MissingTime { field: Field::Time });
    }
    let source = Source::from_wire(sample.source).ok_or(Rejection::InvalidEnum {
        field: Field::Source,
        value: sample.source,
    })?;
    if sample.reserved != 0 {
        return Err(Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "TipSample.reserved",
                offset: offset_of!(TipSample, reserved),
            },
        });
    }
    let width_mm = image_side(Field::ImageWidth, sample.image_width_mm)?;
    let height_mm = image_side(Field::ImageHeight, sample.image_height_mm)?;
    let guidewire = decode_device(Device::Guidewire, &sample.guidewire, width_mm, height_mm)?;
    let catheter = decode_device(Device::Catheter, &sample.catheter, width_mm, height_mm)?;
    Ok(TrackedTip {
        sequence: sample.sequence,
        capture_time_ns: sample.capture_time_ns,
        source,
        image_size_mm: [width_mm, height_mm],
        guidewire,
        catheter,
    })
}

fn encode_device(points: &DevicePoints) -> DeviceTrack {
    DeviceTrack {
        points_mm: points.points_mm,
        valid_mask: ((1u16 << points.len) - 1) as u8,
        reserved: [0; 3],
        confidence: points.confidence,
    }
}

/// Converts a [`TrackedTip`] to its wire form (no validation: the receiver validates).
pub fn encode_tip(tip: &TrackedTip) -> TipSample {
    TipSample {
        sequence: tip.sequence,
        capture_time_ns: tip.capture_time_ns,
        source: tip.source as u32,
        reserved: 0,
        image_width_mm: tip.image_size_mm[0],
        image_height_mm: tip.image_size_mm[1],
        guidewire: encode_device(&tip.guidewire),
        catheter: encode_device(&tip.catheter),
    }
}

/// Validates a wire [`OperatorCommand`] and converts it to an [`Operator`].
pub fn decode_operator(command: &OperatorCommand) -> Result<Operator, Rejection> {
    if command.issue_time_ns == 0 {
        return Err(Rejection::MissingTime { field: Field::Time });
    }
    let kind = CommandKind::from_wire(command.command).ok_or(Rejection::InvalidEnum {
        field: Field::Command,
        value: command.command,
    })?;
    if command.reserved != 0 {
        return Err(Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "OperatorCommand.reserved",
                offset: offset_of!(OperatorCommand, reserved),
            },
        });
    }
    for (i, &value) in command.override_velocity.iter().enumerate() {
        let field = Field::OverrideVelocity(i);
        finite(field, value)?;
        if kind != CommandKind::ManualOverride && value != 0.0 {
            return Err(Rejection::UnexpectedOverride {
                field,
                value,
                command: kind.name(),
            });
        }
    }
    Ok(Operator {
        sequence: command.sequence,
        issue_time_ns: command.issue_time_ns,
        kind,
        override_velocity: command.override_velocity,
    })
}

/// Converts an [`Operator`] to its wire form.
pub fn encode_operator(operator: &Operator) -> OperatorCommand {
    OperatorCommand {
        sequence: operator.sequence,
        issue_time_ns: operator.issue_time_ns,
        command: operator.kind as u32,
        reserved: 0,
        override_velocity: operator.override_velocity,
    }
}

/// Validates a wire [`ControllerStatus`] and converts it to a [`Status`].
pub fn decode_status(status: &ControllerStatus) -> Result<Status, Rejection> {
    if status.step_time_ns == 0 {
        return Err(Rejection::MissingTime { field: Field::Time });
    }
    let active_agent =
        ActiveAgent::from_wire(status.active_agent).ok_or(Rejection::InvalidEnum {
            field: Field::ActiveAgent,
            value: status.active_agent,
        })?;
    let mode = ControllerMode::from_wire(status.mode).ok_or(Rejection::InvalidEnum {
        field: Field::Mode,
        value: status.mode,
    })?;
    if status.reserved != 0 {
        return Err(Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "ControllerStatus.reserved",
                offset: offset_of!(ControllerStatus, reserved),
            },
        });
    }
    if let Some(i) = status.reserved_tail.iter().position(|&b| b != 0) {
        return Err(Rejection::ReservedNotZero {
            field: Field::Reserved {
                name: "ControllerStatus.reserved_tail",
                offset: offset_of!(ControllerStatus, reserved_tail) + i,
            },
        });
    }
    for &value in &status.intermediate_target_mm {
        finite(Field::IntermediateTarget, value)?;
    }
    for (i, &value) in status.last_action.iter().enumerate() {
        finite(Field::LastAction(i), value)?;
    }
    let safe_state = match status.safe_state {
        0 => false,
        1 => true,
        value => {
            return Err(Rejection::BadBool {
                field: Field::SafeState,
                value,
            });
        }
    };
    Ok(Status {
        sequence: status.sequence,
        step_time_ns: status.step_time_ns,
        active_agent,
        sub_task_index: status.sub_task_index,
        mode,
        intermediate_target_mm: status.intermediate_target_mm,
        last_action: status.last_action,
        sample_age_ns: status.sample_age_ns,
        safe_state,
    })
}

/// Converts a [`Status`] to its wire form.
pub fn encode_status(status: &Status) -> ControllerStatus {
    ControllerStatus {
        sequence: status.sequence,
        step_time_ns: status.step_time_ns,
        active_agent: status.active_agent as u32,
        sub_task_index: status.sub_task_index,
        mode: status.mode as u32,
        reserved: 0,
        intermediate_target_mm: status.intermediate_target_mm,
        last_action: status.last_action,
        sample_age_ns: status.sample_age_ns,
        safe_state: u8::from(status.safe_state),
        reserved_tail: [0; 7],
    }
}

#[cfg(test)]
mod tests {
    use super::ActiveAgent;

    /// The wire value is the 1-based sub-task index (0: none), as the message README states.
    #[test]
    fn sub_task_index_is_the_wire_value_minus_one() {
        for i in 0..5 {
            let a = ActiveAgent::from_sub_task_index(i).expect("five agents");
            assert_eq!(a as u32, i as u32 + 1);
            assert_eq!(ActiveAgent::from_wire(a as u32), Some(a));
            assert_eq!(a.sub_task_index(), Some(i));
        }
        assert_eq!(ActiveAgent::from_sub_task_index(5), None);
        assert_eq!(ActiveAgent::from_wire(0), Some(ActiveAgent::None));
        assert_eq!(ActiveAgent::None.sub_task_index(), None);
    }
}
