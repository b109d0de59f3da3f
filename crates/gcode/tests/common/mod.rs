//! Shared helpers of the integration tests.
#![allow(dead_code)]

use std::sync::Mutex;
use std::time::{Duration, Instant};

use gcode::transport::{SimHandle, open_serial, spawn_memory_sim, spawn_pty_sim};
use gcode::{Driver, DriverConfig, DriverError, PlannedMove, RobotModel, SimConfig, StepCommand};

/// `TTYPort::pair` is not thread-safe: every pty test takes this lock while creating one.
pub static PTY_LOCK: Mutex<()> = Mutex::new(());

/// Simulated time runs this much faster than real time in the tests.
pub const SPEEDUP: f64 = 200.0;

/// Driver settings for tests: short timeouts (simulated keep-alives arrive every 5 ms real).
pub fn test_config() -> DriverConfig {
    DriverConfig {
        window_lines: 4,
        ack_timeout: Duration::from_millis(150),
        link_timeout: Duration::from_millis(1500),
        call_timeout: Duration::from_millis(50),
        handshake_timeout: Duration::from_secs(10),
        max_queued_lines: 32,
        keepalive_s: 1,
    }
}

/// Which transport a conformance run uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// In-process pipe.
    Memory,
    /// Pseudo-terminal opened through `serialport`.
    Pty,
}

/// Starts a sim (placed at `position`, config order X Y A B) and connects a driver to it.
pub fn connect(
    link: Link,
    sim_cfg: SimConfig,
    position: &[f64],
    cfg: DriverConfig,
) -> (Driver, SimHandle) {
    let model = RobotModel::study_robot();
    match link {
        Link::Memory => {
            let (port, handle) = spawn_memory_sim(sim_cfg, SPEEDUP);
            handle.with_mut(|s| s.set_position(position));
            let d = Driver::connect(port, model, cfg).expect("handshake over memory");
            (d, handle)
        }
        Link::Pty => {
            let (path, handle) = {
                let _g = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
                spawn_pty_sim(sim_cfg, SPEEDUP).expect("pty")
            };
            handle.with_mut(|s| s.set_position(position));
            let port = open_serial(&path, 250_000, Duration::from_millis(2)).expect("open pty");
            let d = Driver::connect(port, model, cfg).expect("handshake over pty");
            (d, handle)
        }
    }
}

/// Submits a step, retrying while the link is behind (bounded).
pub fn step_blocking(d: &mut Driver, cmd: &StepCommand) -> Result<PlannedMove, DriverError> {
    let deadline = Instant::now() + Duration::from_secs(20);
    loop {
        match d.step(cmd) {
            Err(DriverError::QueueFull(_)) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_micros(500));
            }
            other => return other,
        }
    }
}

/// Sim axis order for the study robot: X, Y, A, B.
pub fn sim_position(wire_mm: f64, catheter_mm: f64, wire_deg: f64, catheter_deg: f64) -> Vec<f64> {
    vec![wire_mm, catheter_mm, wire_deg, catheter_deg]
}
