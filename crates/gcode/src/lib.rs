//! gcode: a safe serial G-code driver for the two-carriage catheter robot, and a simulated
//! Marlin firmware to test it without the robot.
//!
//! Layers, each usable alone:
//! * [`model`]: the robot model file (axes, steps, limits, carriage gap, link settings);
//! * [`protocol`]: the Marlin 2.x line protocol, pure (framing, checksums, reply parsing), and
//!   the [`protocol::Dialect`] trait;
//! * [`motion`]: step commands -> G1 moves, with limits, the carriage gap and Marlin's feedrate
//!   rule for mixed linear and rotary axes;
//! * [`link`]: the host side of the line protocol (sent-lines store, window, resends, timeouts,
//!   safe state) as a pure state machine, bytes and time in, bytes and events out;
//! * [`driver`]: [`link::HostLink`] on an I/O thread with the transport and the clock, behind a
//!   non-blocking API;
//! * [`sim`] and [`transport`]: `SimMarlin`, in memory or on a pseudo-terminal.
//!
//! See the crate README for the contract, the supported G-code subset and the safe state.
#![warn(missing_docs)]

pub mod driver;
pub mod link;
pub mod model;
pub mod motion;
pub mod protocol;
pub mod sim;
pub mod transport;

pub use driver::{Driver, DriverConfig, DriverError, LinkLoss, Reconciled};
pub use link::{HostLink, LinkEvent, LinkStats, LinkStatus};
pub use model::{Axis, RobotModel};
pub use motion::{Clamp, MotionPlanner, PlannedMove, StepCommand};
pub use sim::{Faults, SimConfig, SimMarlin};
