//! The control pipeline's pure parts: calibration of the tracker frame, action scaling, the
//! clarabel safety filter and the shared-autonomy state machine.
//!
//! No I/O, no clock, no threads: every function takes its inputs (time included) and returns
//! its outputs, so the robot loop, the rehearsal and a replay of a recording compute the same
//! bits. See the crate README for the contract and what is still to come (the tick that joins
//! these with the TSM and the policy).

#![warn(missing_docs)]

pub mod agent;
pub mod autonomy;
pub mod calibration;
pub mod command;
pub mod gate;
pub mod observation;
pub mod perception;
pub mod safety;
pub mod scaling;
pub mod stall;
pub mod tick;

pub use agent::{AgentLoadError, PipelineMismatch, PolicyAgent, Unused};
pub use autonomy::{Autonomy, Command, Ending, Event, Fault, Motion, PauseReason, Rejected, State};
pub use calibration::{Calibration, CalibrationError, Correspondence, FitReport};
pub use command::{
    CommandStage, Commanded, DeviceCommand, HoldCause, InvalidRetractSpeed, StageInput,
};
pub use gate::{FrameInfo, Gate, HoldReason, TrackerGate};
pub use perception::{Perceived, Perception};
pub use safety::{
    FilterError, FilterInput, FilterOutcome, Infeasible, InvalidLimit, OperatorBound, SafetyFilter,
    SafetyLimits,
};
pub use scaling::{ACTION_DIM, ActionError, ActionScale};
pub use stall::{Stall, StallConfig, StallConfigError, StallGuard};
pub use tick::{Controller, Route, TickError, TickInput, TickOutput, TrackedFrame};
