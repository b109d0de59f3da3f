//! Motion planning, pure: a step command (four velocities over a duration) becomes one G1 whose
//! feedrate makes Marlin's planner take exactly that duration, after limits and the carriage gap
//! have been enforced.
//!
//! # Marlin's feedrate rule for mixed linear and rotary axes (Marlin 2.1 `planner.cpp`)
//!
//! * Each axis's displacement `d_i` is taken in whole steps (`lround(target * steps_per_unit)`
//!   minus the previous target in steps) and converted back to units.
//! * The move length `L` is the Euclidean norm of the **linear** axes' displacements (mm) when
//!   any linear axis moves; only when no linear axis moves is it the norm of the rotary axes'
//!   displacements (degrees) (`get_move_distance`, "in accordance with LinuxCNC").
//! * `F` (units per minute) is the speed along `L`: the nominal time is `L / (F / 60)` and every
//!   axis moves `d_i` in that time, so a rotary axis's speed is `F/60 * |d_i| / L` deg/s.
//! * If any axis would exceed its M203 limit, the whole move is slowed by the same factor.
//! * The path acceleration is M204 T, lowered so that no axis exceeds its M201 limit:
//!   `a = min(T, min_i amax_i * L / |d_i|)`.
//! * The velocity profile is a trapezoid. With the study's settle delay (G4 drains the queue) every
//!   move starts and ends at rest, so its duration is `L/v + v/a` (or `2 sqrt(L/a)` when it never
//!   reaches `v`). The planner here solves `L/v + v/a = T` for the cruise speed `v` and sends
//!   `F = 60 v`; when that `v` exceeds an axis limit or no solution exists, the move is sent at
//!   the fastest admissible speed and reported as [`Clamp::DurationStretched`].
//!
//! Junction blending (look-ahead) between back-to-back moves is not modelled: without the settle
//! delay real Marlin finishes a sequence slightly earlier than the sum of the durations.

use crate::model::{Axis, DistanceMode, RobotModel};
use crate::protocol::format_number;

/// A step command from the controller.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepCommand {
    /// Velocity of each axis (mm/s or deg/s), indexed by [`Axis::index`].
    pub velocity: [f64; 4],
    /// How long the velocities apply (s); the study's control period is 1/7.5 s.
    pub duration_s: f64,
    /// Whether to append the study's 0.5 s settle delay (G4 P500).
    pub settle: bool,
}

/// The settle delay the study used after every in-vitro step (s).
pub const SETTLE_S: f64 = 0.5;

/// Microsteps the host keeps inside the soft limits and the carriage gap. In relative mode the
/// host knows the firmware's floating-point position only to half a step (it rebuilds it from
/// M114's step counts), so the firmware's rounding may land one step off the host's.
pub const SAFETY_MARGIN_STEPS: i64 = 2;

/// Why a command was changed before sending.
#[derive(Debug, Clone, PartialEq)]
pub enum Clamp {
    /// An axis velocity exceeded its maximum speed.
    Speed {
        /// The axis.
        axis: Axis,
        /// Requested velocity (units/s).
        requested: f64,
        /// Limit (units/s).
        limit: f64,
    },
    /// The target would have left the soft limits.
    SoftLimit {
        /// The axis.
        axis: Axis,
        /// Requested target (units).
        requested: f64,
        /// The limit it was clamped to (units).
        limit: f64,
    },
    /// The translation would have brought the carriages closer than the minimum gap.
    CarriageGap {
        /// Gap the request would have produced (mm).
        requested_gap_mm: f64,
        /// The minimum gap (mm).
        min_gap_mm: f64,
    },
    /// Acceleration or speed limits make the move longer than requested.
    DurationStretched {
        /// Requested duration (s).
        requested_s: f64,
        /// Duration the firmware will take (s).
        planned_s: f64,
    },
}

/// A command that cannot be planned at all.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum MotionError {
    /// NaN or infinite velocity.
    #[error("velocity of {axis} is {value}, expected a finite number")]
    NonFiniteVelocity {
        /// The axis.
        axis: Axis,
        /// The value.
        value: f64,
    },
    /// Duration not in (0, 60] s.
    #[error("step duration {0} s is not in (0, 60]")]
    BadDuration(f64),
    /// The position is unknown (after a quick stop) until the driver reconciles with M114.
    #[error("position unknown after a stop; reconcile with sync() first")]
    PositionUnknown,
}

/// The result of planning one step.
#[derive(Debug, Clone, PartialEq)]
pub struct PlannedMove {
    /// The G1 line (without line number), or `None` when nothing moves by a whole microstep.
    pub g1: Option<String>,
    /// `G4 P500` when the settle delay was requested.
    pub settle: Option<String>,
    /// Displacement in microsteps per axis.
    pub delta_steps: [i64; 4],
    /// Target after the move in microsteps.
    pub target_steps: [i64; 4],
    /// Duration the firmware will take for the G1 (s), excluding the settle delay.
    pub planned_duration_s: f64,
    /// Everything that was clamped, with reasons.
    pub clamps: Vec<Clamp>,
}

/// Tracks the commanded position and turns step commands into G1 moves.
#[derive(Debug, Clone)]
pub struct MotionPlanner {
    model: RobotModel,
    /// Commanded position in units, unrounded, so rounding errors never accumulate.
    commanded: [f64; 4],
    /// Commanded position in microsteps (what the firmware's planner holds).
    steps: [i64; 4],
    /// The firmware's G-code position as the sum of the numbers actually printed (relative mode),
    /// so each printed delta lands the firmware's `lround` on the intended step.
    firmware_units: [f64; 4],
    known: bool,
}

impl MotionPlanner {
    /// A planner at position zero (call [`MotionPlanner::set_position_steps`] after M114).
    pub fn new(model: RobotModel) -> MotionPlanner {
        MotionPlanner {
            model,
            commanded: [0.0; 4],
            steps: [0; 4],
            firmware_units: [0.0; 4],
            known: true,
        }
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        &self.model
    }

    /// Adopts the firmware's reported stepper counts and logical positions.
    pub fn set_position_steps(&mut self, steps: [i64; 4], firmware_units: [f64; 4]) {
        for a in Axis::ALL {
            let i = a.index();
            self.steps[i] = steps[i];
            self.commanded[i] = steps[i] as f64 / self.model.axes[i].steps_per_unit;
            self.firmware_units[i] = firmware_units[i];
        }
        self.known = true;
    }

    /// Marks the position unknown (after M410 the firmware resyncs to wherever the steppers are).
    pub fn invalidate(&mut self) {
        self.known = false;
    }

    /// Whether the position is known.
    pub fn is_known(&self) -> bool {
        self.known
    }

    /// Commanded position in microsteps.
    pub fn position_steps(&self) -> [i64; 4] {
        self.steps
    }

    /// Commanded position in units (mm / deg), unrounded.
    pub fn position_units(&self) -> [f64; 4] {
        self.commanded
    }

    /// Plans one step and, on success, advances the tracked position as if it was sent.
    pub fn plan(&mut self, cmd: &StepCommand) -> Result<PlannedMove, MotionError> {
        if !self.known {
            return Err(MotionError::PositionUnknown);
        }
        if !(cmd.duration_s.is_finite() && cmd.duration_s > 0.0 && cmd.duration_s <= 60.0) {
            return Err(MotionError::BadDuration(cmd.duration_s));
        }
        for a in Axis::ALL {
            let v = cmd.velocity[a.index()];
            if !v.is_finite() {
                return Err(MotionError::NonFiniteVelocity { axis: a, value: v });
            }
        }
        let m = &self.model;
        let mut clamps = Vec::new();
        let mut target = [0.0; 4];
        for a in Axis::ALL {
            let i = a.index();
            let spec = &m.axes[i];
            let mut v = cmd.velocity[i];
            if v.abs() > spec.max_speed_per_s {
                let limited = spec.max_speed_per_s.copysign(v);
                clamps.push(Clamp::Speed {
                    axis: a,
                    requested: v,
                    limit: spec.max_speed_per_s,
                });
                v = limited;
            }
            let mut t = self.commanded[i] + v * cmd.duration_s;
            if t > spec.max {
                clamps.push(Clamp::SoftLimit {
                    axis: a,
                    requested: t,
                    limit: spec.max,
                });
                t = spec.max;
            } else if t < spec.min {
                clamps.push(Clamp::SoftLimit {
                    axis: a,
                    requested: t,
                    limit: spec.min,
                });
                t = spec.min;
            }
            target[i] = t;
        }
        // Carriage gap: scale both translations back along the segment (the gap is linear in
        // the fraction travelled, so checking the end point covers the whole move).
        let g0 = m.carriage_gap_mm(&self.commanded);
        let g1 = m.carriage_gap_mm(&target);
        let gmin = m.min_carriage_gap_mm;
        if g1 < gmin && g1 < g0 {
            let s = if g0 > gmin {
                ((g0 - gmin) / (g0 - g1)).clamp(0.0, 1.0)
            } else {
                0.0
            };
            clamps.push(Clamp::CarriageGap {
                requested_gap_mm: g1,
                min_gap_mm: gmin,
            });
            for i in [0, 2] {
                target[i] = self.commanded[i] + s * (target[i] - self.commanded[i]);
            }
        }
        // Round to microsteps, staying SAFETY_MARGIN_STEPS inside the soft limits (never
        // moving outward when already inside the margin).
        let mut target_steps = [0i64; 4];
        for (i, spec) in m.axes.iter().enumerate() {
            let lo = (spec.min * spec.steps_per_unit - 1e-9).ceil() as i64 + SAFETY_MARGIN_STEPS;
            let hi = (spec.max * spec.steps_per_unit + 1e-9).floor() as i64 - SAFETY_MARGIN_STEPS;
            let (lo, hi) = (lo.min(self.steps[i]), hi.max(self.steps[i]));
            target_steps[i] = ((target[i] * spec.steps_per_unit).round() as i64).clamp(lo, hi);
        }
        // Rounding may shave the gap by a fraction of a microstep: pull back whichever
        // translation closes it, one microstep at a time, towards the current position.
        let gap_of = |steps: &[i64; 4]| {
            let mut u = [0.0; 4];
            for i in 0..4 {
                u[i] = steps[i] as f64 / m.axes[i].steps_per_unit;
            }
            m.carriage_gap_mm(&u)
        };
        let start_gap = gap_of(&self.steps);
        let margin_mm =
            SAFETY_MARGIN_STEPS as f64 * (m.axes[0].microstep() + m.axes[2].microstep());
        let mut guard = 0;
        while gap_of(&target_steps) < (gmin + margin_mm).min(start_gap) - 1e-9 && guard < 256 {
            if target_steps[0] > self.steps[0] {
                target_steps[0] -= 1;
            } else if target_steps[2] < self.steps[2] {
                target_steps[2] += 1;
            } else {
                break;
            }
            guard += 1;
        }
        let mut delta_steps = [0i64; 4];
        let mut delta_units = [0.0; 4];
        for (i, spec) in m.axes.iter().enumerate() {
            delta_steps[i] = target_steps[i] - self.steps[i];
            delta_units[i] = delta_steps[i] as f64 / spec.steps_per_unit;
        }
        let (planned_duration_s, feed_per_s) = if delta_steps.iter().all(|&d| d == 0) {
            (0.0, 0.0)
        } else {
            plan_feedrate(m, &delta_units, cmd.duration_s)
        };
        if planned_duration_s > cmd.duration_s * 1.0001 {
            clamps.push(Clamp::DurationStretched {
                requested_s: cmd.duration_s,
                planned_s: planned_duration_s,
            });
        }
        let g1 = if feed_per_s > 0.0 {
            let mut s = String::from("G1");
            for (i, spec) in m.axes.iter().enumerate() {
                if delta_steps[i] == 0 {
                    continue;
                }
                let intended = target_steps[i] as f64 / spec.steps_per_unit;
                let value = match m.distance_mode {
                    DistanceMode::Relative => {
                        let printed = format_number(intended - self.firmware_units[i]);
                        self.firmware_units[i] += printed.parse::<f64>().unwrap_or(0.0);
                        printed
                    }
                    DistanceMode::Absolute => {
                        let printed = format_number(intended);
                        self.firmware_units[i] = printed.parse::<f64>().unwrap_or(intended);
                        printed
                    }
                };
                s.push(' ');
                s.push(spec.letter);
                s.push_str(&value);
            }
            s.push_str(" F");
            s.push_str(&format_number(feed_per_s * 60.0));
            Some(s)
        } else {
            None
        };
        for (i, spec) in m.axes.iter().enumerate() {
            self.steps[i] = target_steps[i];
            // Keep the unrounded target unless it was clamped or pulled back.
            let rounded = target_steps[i] as f64 / spec.steps_per_unit;
            self.commanded[i] = if (rounded - target[i]).abs() <= 0.5 / spec.steps_per_unit + 1e-12
            {
                target[i]
            } else {
                rounded
            };
        }
        Ok(PlannedMove {
            g1,
            settle: cmd
                .settle
                .then(|| format!("G4 P{}", (SETTLE_S * 1000.0) as u32)),
            delta_steps,
            target_steps,
            planned_duration_s,
            clamps,
        })
    }
}

/// Marlin's move length: linear norm if any linear axis moves, else rotary norm.
pub fn move_length(delta_units: &[f64; 4]) -> f64 {
    let norm = |linear: bool| {
        Axis::ALL
            .iter()
            .filter(|a| a.is_linear() == linear)
            .map(|a| delta_units[a.index()].powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let l = norm(true);
    if l > 0.0 { l } else { norm(false) }
}

/// Returns `(duration_s, path speed in length units per second)` for the displacement
/// `delta_units` to take `duration_s` from rest to rest, or the fastest admissible speed when
/// limits do not allow it.
pub fn plan_feedrate(model: &RobotModel, delta_units: &[f64; 4], duration_s: f64) -> (f64, f64) {
    let l = move_length(delta_units);
    if l <= 0.0 {
        return (0.0, 0.0);
    }
    let mut accel = model.travel_acceleration_mm_per_s2;
    let mut v_cap = f64::INFINITY;
    for (i, spec) in model.axes.iter().enumerate() {
        let d = delta_units[i].abs();
        if d > 0.0 {
            accel = accel.min(spec.max_acceleration_per_s2 * l / d);
            v_cap = v_cap.min(spec.max_speed_per_s * l / d);
        }
    }
    let disc = accel * accel * duration_s * duration_s - 4.0 * accel * l;
    let v = if disc >= 0.0 {
        (accel * duration_s - disc.sqrt()) / 2.0
    } else {
        f64::INFINITY
    };
    if v <= v_cap {
        return (duration_s, v);
    }
    let v = v_cap.min((accel * l).sqrt());
    (trapezoid_duration(l, v, accel), v)
}

/// Duration of a rest-to-rest trapezoid of length `l`, cruise `v`, acceleration `a`.
pub fn trapezoid_duration(l: f64, v: f64, a: f64) -> f64 {
    if l <= 0.0 {
        return 0.0;
    }
    if l >= v * v / a {
        l / v + v / a
    } else {
        2.0 * (l / a).sqrt()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn planner() -> MotionPlanner {
        let mut p = MotionPlanner::new(RobotModel::study_robot());
        p.set_position_steps([160_000, 0, 160_000, 0], [100.0, 0.0, 100.0, 0.0]);
        p
    }

    #[test]
    fn feedrate_makes_the_trapezoid_take_the_duration() {
        let m = RobotModel::study_robot();
        let d = [4.0, 20.0, 0.0, 0.0];
        let (t, v) = plan_feedrate(&m, &d, 0.2);
        assert!((t - 0.2).abs() < 1e-12);
        let l = move_length(&d);
        assert_eq!(l, 4.0);
        let mut a = m.travel_acceleration_mm_per_s2;
        a = a.min(2000.0 * l / 4.0).min(10000.0 * l / 20.0);
        // The move cruises (l >= v^2/a), so it spends v/a s accelerating, v/a s braking and the
        // rest at v: the area under that velocity profile must be the move's length.
        assert!(
            l >= v * v / a,
            "v {v}, a {a}: the move should reach its cruise speed"
        );
        let cruise_s = 0.2 - 2.0 * v / a;
        assert!(cruise_s > 0.0);
        let covered = v * cruise_s + 2.0 * (0.5 * v * (v / a));
        assert!((covered - l).abs() < 1e-9, "covers {covered} mm of {l}");
        assert!((closed_form_duration(l, v, a) - 0.2).abs() < 1e-9);
    }

    /// Rest-to-rest trapezoid duration written out here, not by [`trapezoid_duration`]: d/v + v/a
    /// when the cruise speed is reached (d >= v^2/a), else a triangle of 2 sqrt(d/a).
    fn closed_form_duration(d: f64, v: f64, a: f64) -> f64 {
        if d >= v * v / a {
            d / v + v / a
        } else {
            2.0 * (d / a).sqrt()
        }
    }

    #[test]
    fn trapezoid_duration_matches_the_closed_form() {
        // (d, v, a, expected s): a cruising move, the boundary, two triangles, and a zero move.
        let cases = [
            (10.0, 50.0, 1000.0, 0.25),
            (2.5, 50.0, 1000.0, 0.1),
            (1.0, 50.0, 1000.0, 2.0 * 0.001f64.sqrt()),
            (0.004, 20.0, 100.0, 2.0 * 0.00004f64.sqrt()),
            (0.0, 20.0, 100.0, 0.0),
        ];
        for (d, v, a, expected) in cases {
            let t = trapezoid_duration(d, v, a);
            assert!((t - expected).abs() < 1e-12, "d {d} v {v} a {a}: {t} s");
            assert!((t - closed_form_duration(d, v, a)).abs() < 1e-12);
        }
    }

    #[test]
    fn rotation_only_moves_use_degrees() {
        assert_eq!(move_length(&[0.0, 3.0, 0.0, 4.0]), 5.0);
        assert_eq!(move_length(&[3.0, 100.0, 4.0, 0.0]), 5.0);
    }

    #[test]
    fn soft_limit_is_clamped_with_reason() {
        let mut p = planner();
        let mv = p
            .plan(&StepCommand {
                velocity: [-40.0, 0.0, 0.0, 0.0],
                duration_s: 5.0,
                settle: false,
            })
            .unwrap();
        assert_eq!(mv.target_steps[0], SAFETY_MARGIN_STEPS);
        assert!(
            mv.clamps
                .iter()
                .any(|c| matches!(c, Clamp::SoftLimit { .. }))
        );
    }

    #[test]
    fn carriage_gap_is_enforced() {
        let mut p = planner();
        // wire at 100, catheter at 100 (+100 origin): gap 100; drive the wire forward 80 mm.
        let mv = p
            .plan(&StepCommand {
                velocity: [40.0, 0.0, 0.0, 0.0],
                duration_s: 2.0,
                settle: true,
            })
            .unwrap();
        let gap = 100.0 + p.position_units()[2] - p.position_units()[0];
        assert!(gap >= 40.0 - 1e-9, "gap {gap}");
        assert!(
            mv.clamps
                .iter()
                .any(|c| matches!(c, Clamp::CarriageGap { .. }))
        );
        assert_eq!(mv.settle.as_deref(), Some("G4 P500"));
    }

    #[test]
    fn no_drift_over_many_tiny_steps() {
        let mut p = planner();
        let v = 0.01234;
        for _ in 0..1000 {
            p.plan(&StepCommand {
                velocity: [v, v, -v, 0.0],
                duration_s: 0.1,
                settle: false,
            })
            .unwrap();
        }
        let expect = 100.0 + v * 0.1 * 1000.0;
        let got = p.position_steps()[0] as f64 / 1600.0;
        assert!((got - expect).abs() <= 0.5 / 1600.0 + 1e-12);
    }

    #[test]
    fn nan_is_a_typed_error() {
        let mut p = planner();
        let e = p
            .plan(&StepCommand {
                velocity: [f64::NAN, 0.0, 0.0, 0.0],
                duration_s: 0.1,
                settle: false,
            })
            .unwrap_err();
        assert!(matches!(e, MotionError::NonFiniteVelocity { .. }));
    }
}
