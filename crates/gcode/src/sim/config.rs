//! What the simulated board is built with: its axes, buffers, options and the faults to inject.

use crate::model::{Axis, RobotModel};

/// One simulated axis (compile-time configuration of the simulated firmware).
#[derive(Debug, Clone, PartialEq)]
pub struct SimAxis {
    /// Axis letter.
    pub letter: char,
    /// Linear (mm) or rotational (deg).
    pub linear: bool,
    /// Steps per unit (changed by M92).
    pub steps_per_unit: f64,
    /// Soft limit low (units).
    pub min: f64,
    /// Soft limit high (units).
    pub max: f64,
    /// Max feedrate (units/s, M203).
    pub max_feedrate: f64,
    /// Max acceleration (units/s², M201).
    pub max_acceleration: f64,
    /// Homing feedrate (units/s); 0 = no endstop.
    pub homing_feedrate: f64,
}

/// A carriage-gap monitor: the sim records the smallest gap ever reached, to check the host.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GapMonitor {
    /// Letter of the rear (wire) carriage's axis.
    pub rear: char,
    /// Letter of the front (catheter) carriage's axis.
    pub front: char,
    /// Screw coordinate of the rear axis's zero.
    pub rear_origin_mm: f64,
    /// Screw coordinate of the front axis's zero.
    pub front_origin_mm: f64,
    /// The gap the host must keep.
    pub min_gap_mm: f64,
}

/// Faults to inject.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Faults {
    /// Probability that an incoming line has one byte corrupted.
    pub corrupt_line_probability: f64,
    /// Probability that an outgoing `ok` is dropped.
    pub drop_ok_probability: f64,
    /// Sim-time windows `(start_s, duration_s)` during which the board is silent and frozen.
    pub stalls: Vec<(f64, f64)>,
    /// Sim-time windows during which the board is blocked but sends busy keep-alives.
    pub busy_periods: Vec<(f64, f64)>,
    /// After this many accepted numbered lines the board goes silent for good.
    pub silent_after_lines: Option<u32>,
    /// After this many accepted numbered lines the runner closes the connection.
    pub disconnect_after_lines: Option<u32>,
}

/// Configuration of the simulated board.
#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    /// Driven axes in Marlin's report order.
    pub axes: Vec<SimAxis>,
    /// Axes that exist in the firmware but are not driven (reported at 0, e.g. Z).
    pub idle_axes: Vec<char>,
    /// M204 T default (units/s²).
    pub travel_acceleration: f64,
    /// Marlin BUFSIZE.
    pub command_buffer_lines: usize,
    /// Marlin BLOCK_BUFFER_SIZE.
    pub planner_blocks: usize,
    /// Serial RX buffer (bytes); the runner only feeds this many (flow control).
    pub rx_buffer_bytes: usize,
    /// ADVANCED_OK.
    pub advanced_ok: bool,
    /// Host keep-alive interval (sim s; M113 changes it).
    pub keepalive_interval_s: f64,
    /// MIN_STEPS_PER_SEGMENT.
    pub min_steps_per_segment: u32,
    /// Gap monitor.
    pub gap_monitor: Option<GapMonitor>,
    /// Faults.
    pub faults: Faults,
    /// Seed of the fault RNG.
    pub seed: u64,
    /// FIRMWARE_NAME reported by M115.
    pub firmware_name: String,
}

impl SimConfig {
    /// A board configured like the robot model (Z present but idle, as Marlin requires Z before
    /// extra axes), fault-free.
    pub fn from_model(model: &RobotModel) -> SimConfig {
        let order = "XYZABCUVWIJK";
        let mut axes: Vec<SimAxis> = Axis::ALL
            .iter()
            .map(|&a| {
                let s = model.axis(a);
                SimAxis {
                    letter: s.letter,
                    linear: a.is_linear(),
                    steps_per_unit: s.steps_per_unit,
                    min: s.min,
                    max: s.max,
                    max_feedrate: s.max_speed_per_s,
                    max_acceleration: s.max_acceleration_per_s2,
                    homing_feedrate: s.homing_speed_per_s,
                }
            })
            .collect();
        axes.sort_by_key(|a| order.find(a.letter).unwrap_or(99));
        let idle_axes = if axes.iter().any(|a| a.letter == 'Z') {
            vec![]
        } else {
            vec!['Z']
        };
        SimConfig {
            axes,
            idle_axes,
            travel_acceleration: model.travel_acceleration_mm_per_s2,
            command_buffer_lines: 4,
            planner_blocks: 16,
            rx_buffer_bytes: 256,
            advanced_ok: false,
            keepalive_interval_s: 2.0,
            min_steps_per_segment: 1,
            gap_monitor: Some(GapMonitor {
                rear: model.axis(Axis::WireTranslation).letter,
                front: model.axis(Axis::CatheterTranslation).letter,
                rear_origin_mm: model.axis(Axis::WireTranslation).screw_origin_mm,
                front_origin_mm: model.axis(Axis::CatheterTranslation).screw_origin_mm,
                min_gap_mm: model.min_carriage_gap_mm,
            }),
            faults: Faults::default(),
            seed: 1,
            firmware_name: "Marlin 2.1.2.4 (SimMarlin)".into(),
        }
    }
}
