//! tracker-ipc: zero-copy tracked-tip, operator-command and controller-status messages over
//! iceoryx2.
//!
//! In vitro a camera (later fluoroscopy) tracking program extracts the device tip points from each
//! frame and hands them to the controller; a clinician pauses, resumes, aborts or overrides the
//! autonomous navigation; monitors watch what the controller does. These are separate processes,
//! often in Python, so the hand-over is shared memory (iceoryx2): microseconds, no copies.
//!
//! Layers, bottom up:
//! - [`messages`]: the `#[repr(C)]` wire structs, layout fixed and specified in the README;
//! - [`values`]: plain validated values ([`TrackedTip`], [`Operator`], [`Status`]) and the checked
//!   conversion from the wire, with a typed [`Rejection`] for every malformed field;
//! - [`transport`]: publishers and subscribers generic over the iceoryx2 service type, reporting
//!   sample age, sequence gaps, reordering, restarts and staleness, with a blocking wait on
//!   iceoryx2 events (no spinning);
//! - [`replay`]: the CSV format of recorded tip tracks (`hmmarl tracker replay`).
#![warn(missing_docs)]

pub mod messages;
pub mod replay;
pub mod transport;
pub mod values;

/// The iceoryx2 version this crate is built on (for `set_log_level`, service types, WaitSets).
pub use iceoryx2;
pub use iceoryx2::prelude::{ipc, local};
pub use messages::{ControllerStatus, DeviceTrack, OperatorCommand, TipSample};
pub use transport::{
    Delivery, IpcError, IpcSettings, Message, Publisher, Received, SampleInfo, Subscriber,
    SubscriberStats, now_ns,
};
pub use values::{
    ActiveAgent, CommandKind, ControllerMode, Device, DevicePoints, Field, Operator, Rejection,
    Source, Status, TrackedTip,
};
