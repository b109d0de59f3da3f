//! The planner: G1 moves become blocks with Marlin's timing, executed one after another in
//! simulated time; soft endstops and the carriage-gap monitor see every block's end point.

use super::SimMarlin;
use crate::motion::trapezoid_duration;

/// One planned block, with its analytic timing.
#[derive(Debug, Clone, PartialEq)]
pub struct BlockRecord {
    /// Line number of the G1 that made it (None for unnumbered commands).
    pub line: Option<u32>,
    /// Start (sim s).
    pub start_s: f64,
    /// Duration (s).
    pub duration_s: f64,
    /// Start position (steps, per axis in config order).
    pub from_steps: Vec<i64>,
    /// End position (steps).
    pub to_steps: Vec<i64>,
    length: f64,
    cruise: f64,
    accel: f64,
}

impl BlockRecord {
    fn fraction_at(&self, t: f64) -> f64 {
        if self.duration_s <= 0.0 || t >= self.start_s + self.duration_s {
            return 1.0;
        }
        if t <= self.start_s {
            return 0.0;
        }
        let tau = t - self.start_s;
        let (l, v, a) = (self.length, self.cruise, self.accel);
        let (t_acc, v_peak) = if l >= v * v / a {
            (v / a, v)
        } else {
            let vp = (a * l).sqrt();
            (vp / a, vp)
        };
        let t_total = self.duration_s;
        let s = if tau < t_acc {
            0.5 * a * tau * tau
        } else if tau < t_total - t_acc {
            0.5 * a * t_acc * t_acc + v_peak * (tau - t_acc)
        } else {
            let r = t_total - tau;
            l - 0.5 * a * r * r
        };
        (s / l).clamp(0.0, 1.0)
    }
}

impl SimMarlin {
    /// Stepper positions (steps, config order) at sim time `t`: the executing block's trapezoid
    /// profile, rounded to whole steps.
    pub(super) fn stepper_steps_at(&self, t: f64) -> Vec<i64> {
        match self.blocks.front() {
            Some(b) if t >= b.start_s => {
                let f = b.fraction_at(t);
                b.from_steps
                    .iter()
                    .zip(&b.to_steps)
                    .map(|(a, z)| a + ((z - a) as f64 * f).round() as i64)
                    .collect()
            }
            Some(b) => b.from_steps.clone(),
            None => self.planner_steps.clone(),
        }
    }

    /// When the last queued block ends (now, if none is queued).
    pub(super) fn planner_drain_time(&self) -> f64 {
        self.blocks
            .back()
            .map(|b| b.start_s + b.duration_s)
            .unwrap_or(self.now)
            .max(self.now)
    }

    /// Records the extremes and the carriage gap at the planner position (a block's end point).
    pub(super) fn observe_position(&mut self) {
        for i in 0..self.cfg.axes.len() {
            let p = self.planner_steps[i] as f64 / self.cfg.axes[i].steps_per_unit;
            self.log.min_position[i] = self.log.min_position[i].min(p);
            self.log.max_position[i] = self.log.max_position[i].max(p);
        }
        if let Some(g) = self.cfg.gap_monitor {
            let find = |l: char| self.cfg.axes.iter().position(|a| a.letter == l);
            if let (Some(r), Some(f)) = (find(g.rear), find(g.front)) {
                let rp = self.planner_steps[r] as f64 / self.cfg.axes[r].steps_per_unit;
                let fp = self.planner_steps[f] as f64 / self.cfg.axes[f].steps_per_unit;
                let gap = (g.front_origin_mm + fp) - (g.rear_origin_mm + rp);
                self.log.min_gap_mm = Some(self.log.min_gap_mm.map_or(gap, |m| m.min(gap)));
                if gap < g.min_gap_mm - 1e-9 {
                    self.log.gap_violations += 1;
                }
            }
        }
    }

    /// Marlin's `_populate_block`, reduced to what determines timing and position.
    pub(super) fn plan_move(&mut self, line: Option<u32>, mut target: Vec<f64>, feed_per_s: f64) {
        if self.soft_endstops {
            for (i, ax) in self.cfg.axes.iter().enumerate() {
                let clamped = target[i].clamp(ax.min, ax.max);
                if clamped != target[i] {
                    self.log.soft_endstop_clamps += 1;
                    target[i] = clamped;
                }
            }
        }
        self.current = target.clone();
        let n = self.cfg.axes.len();
        let target_steps: Vec<i64> = (0..n)
            .map(|i| (target[i] * self.cfg.axes[i].steps_per_unit).round() as i64)
            .collect();
        let steps: Vec<i64> = (0..n)
            // Saturating: with soft endstops off a huge target saturates to i64::MAX steps.
            .map(|i| target_steps[i].saturating_sub(self.planner_steps[i]))
            .collect();
        let event_count = steps.iter().map(|s| s.unsigned_abs()).max().unwrap_or(0);
        if event_count < self.cfg.min_steps_per_segment.max(1) as u64 {
            return; // dropped; planner position stays, the steps join the next block
        }
        let dist: Vec<f64> = (0..n)
            .map(|i| steps[i] as f64 / self.cfg.axes[i].steps_per_unit)
            .collect();
        let sq = |linear: bool| -> f64 {
            (0..n)
                .filter(|&i| self.cfg.axes[i].linear == linear)
                .map(|i| dist[i] * dist[i])
                .sum::<f64>()
                .sqrt()
        };
        let mut millimeters = sq(true);
        if millimeters <= 1e-9 {
            millimeters = sq(false);
        }
        let inverse_secs = feed_per_s / millimeters;
        let mut speed_factor: f64 = 1.0;
        for (d, ax) in dist.iter().zip(&self.cfg.axes) {
            let cs = (d * inverse_secs).abs();
            let max_fr = ax.max_feedrate;
            if cs > max_fr {
                speed_factor = speed_factor.min(max_fr / cs);
            }
        }
        let nominal_speed = millimeters * inverse_secs * speed_factor;
        // Acceleration in steps/s² along the dominant axis, as Marlin computes it.
        let steps_per_mm = event_count as f64 / millimeters;
        let mut accel_steps = (self.cfg.travel_acceleration * steps_per_mm).ceil();
        for (st, ax) in steps.iter().zip(&self.cfg.axes) {
            let s = st.unsigned_abs();
            if s > 0 {
                let max_steps = ax.max_acceleration * ax.steps_per_unit;
                accel_steps = accel_steps.min(max_steps * event_count as f64 / s as f64);
            }
        }
        let accel = accel_steps / steps_per_mm;
        let duration = trapezoid_duration(millimeters, nominal_speed, accel);
        let start = self.planner_drain_time();
        let from = self.planner_steps.clone();
        self.planner_steps = target_steps.clone();
        let record = BlockRecord {
            line,
            start_s: start,
            duration_s: duration,
            from_steps: from,
            to_steps: target_steps,
            length: millimeters,
            cruise: nominal_speed,
            accel,
        };
        self.log.blocks.push(record.clone());
        self.blocks.push_back(record);
        self.observe_position();
    }
}
