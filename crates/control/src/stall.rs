//! The stall guard: the guidewire's drive keeps advancing but its tracked tip does not move.
//!
//! The loop cannot measure force: the robot has no load cell, and the tracker sees only the
//! wire's tip. What it can see is the consequence of a push the devices cannot follow. A drive
//! transmits at most its grip (2 N for the 0.035" wire: `assets/robot/README.md`, "Drive
//! grip"); pushed against a blocked route, the wire either slips in its rollers (the axis
//! advances, the wire does not) or buckles behind the tip (the pushed length is stored as
//! bending, and the force on the wall grows with it). Either way the tip stays where it is while
//! the wire axis advances, and going on pushing is what turns a blocked route into a wall force
//! the study's robot should never apply (the simulator's version of it: rod-sim README, issue
//! 18). The guard watches that and holds the devices' advance; it does not stop the run (the
//! agents, or the clinician, free the tip by rotating or pulling back).
//!
//! Rule, per frame the agents act on: the reference is the wire axis position and the tip's
//! image point when the tip last moved at least `min_tip_motion_mm` (in the image plane) from
//! the previous reference, or the wire went back behind it (the reference follows the wire
//! down); once the axis is `advance_mm` beyond the reference, the guidewire is stalled, and
//! the loop lets the devices rotate and retract but not advance (the catheter too: with the
//! wire's tip not following, the image no longer shows what an advance does). So the wire
//! pushed beyond the place where its tip last moved stays within `advance_mm` whatever the
//! agent does (alternating small pulls and pushes included), while rotating in place, probing
//! an ostium with small pushes and retracting never trip it.
//!
//! Limits: only the wire's advance arms it (the catheter's tip is not tracked, so a catheter
//! pushed against a blocked route over a still wire is not seen); a tip moving straight towards the
//! camera moves little in the image (the threshold's margin covers the foreshortening the
//! study's routes have: the defaults below are set from simulated runs, control README).

use std::fmt;

/// Thresholds of the [`StallGuard`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StallConfig {
    /// Wire axis advance, mm, that must move the tracked tip.
    pub advance_mm: f64,
    /// Image-plane tip motion, mm, that counts as moving.
    pub min_tip_motion_mm: f64,
}

impl Default for StallConfig {
    /// 30 mm of wire advance without 2 mm of tip motion (control README, "Stall guard": the
    /// privileged expert needs up to 19 mm with the rigid wall and 38 mm with the compliant
    /// wall and slipping drives; held at 30 mm, the shipped agents lose at most two episodes in
    /// twenty on a task).
    fn default() -> Self {
        Self {
            advance_mm: 30.0,
            min_tip_motion_mm: 2.0,
        }
    }
}

/// A [`StallConfig`] that cannot work.
#[derive(Debug, Clone, Copy, PartialEq, thiserror::Error)]
pub enum StallConfigError {
    /// `advance_mm` is not a finite number > 0.
    #[error("stall guard: advance_mm must be a finite number > 0, got {0}")]
    Advance(f64),
    /// `min_tip_motion_mm` is not a finite number in (0, advance_mm).
    #[error("stall guard: min_tip_motion_mm must be a finite number in (0, advance_mm), got {0}")]
    TipMotion(f64),
}

impl StallConfig {
    /// Checks the thresholds.
    pub fn validate(&self) -> Result<(), StallConfigError> {
        if !(self.advance_mm.is_finite() && self.advance_mm > 0.0) {
            return Err(StallConfigError::Advance(self.advance_mm));
        }
        let m = self.min_tip_motion_mm;
        if !(m.is_finite() && m > 0.0 && m < self.advance_mm) {
            return Err(StallConfigError::TipMotion(m));
        }
        Ok(())
    }
}

/// Where the guard measures from.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Reference {
    wire_mm: f64,
    tip_mm: [f64; 2],
}

/// Watches the wire axis against the tracked tip (module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct StallGuard {
    config: StallConfig,
    reference: Option<Reference>,
    /// Largest wire advance without tip motion seen since the last [`StallGuard::reset`].
    worst_mm: f64,
}

impl StallGuard {
    /// A guard with checked thresholds.
    pub fn new(config: StallConfig) -> Result<Self, StallConfigError> {
        config.validate()?;
        Ok(Self {
            config,
            reference: None,
            worst_mm: 0.0,
        })
    }

    /// The thresholds.
    pub fn config(&self) -> StallConfig {
        self.config
    }

    /// Forgets the reference (a new run, or the agents given the devices back after a pause).
    pub fn reset(&mut self) {
        self.reference = None;
        self.worst_mm = 0.0;
    }

    /// The wire advance since the reference, mm (0 before the first frame).
    pub fn advance_without_motion_mm(&self) -> f64 {
        self.worst_mm
    }

    /// One frame: the wire translation axis position (mm) and the tracked tip in image mm.
    /// Returns the verdict; non-finite inputs are ignored (the tracker gate and the command
    /// stage deal with them) and never stall.
    pub fn observe(&mut self, wire_axis_mm: f64, tip_mm: [f64; 2]) -> Stall {
        if !(wire_axis_mm.is_finite() && tip_mm.iter().all(|v| v.is_finite())) {
            return Stall::Moving;
        }
        let here = Reference {
            wire_mm: wire_axis_mm,
            tip_mm,
        };
        let Some(r) = self.reference else {
            self.reference = Some(here);
            return Stall::Moving;
        };
        let moved = (tip_mm[0] - r.tip_mm[0]).hypot(tip_mm[1] - r.tip_mm[1]);
        if moved >= self.config.min_tip_motion_mm || wire_axis_mm < r.wire_mm {
            self.reference = Some(here);
            return Stall::Moving;
        }
        let advance = wire_axis_mm - r.wire_mm;
        self.worst_mm = self.worst_mm.max(advance);
        if advance >= self.config.advance_mm {
            Stall::Stalled {
                advance_mm: advance,
                tip_motion_mm: moved,
            }
        } else {
            Stall::Moving
        }
    }
}

/// The guard's verdict on one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Stall {
    /// Nothing to report.
    Moving,
    /// The wire advanced `advance_mm` while its tip moved `tip_motion_mm` in the image.
    Stalled {
        /// Wire axis advance since the reference, mm.
        advance_mm: f64,
        /// Tip motion in the image since the reference, mm.
        tip_motion_mm: f64,
    },
}

impl fmt::Display for Stall {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Stall::Moving => f.write_str("moving"),
            Stall::Stalled {
                advance_mm,
                tip_motion_mm,
            } => write!(
                f,
                "guidewire stalled: its axis advanced {advance_mm:.1} mm while the tracked tip \
                 moved {tip_motion_mm:.1} mm"
            ),
        }
    }
}
