//! One handler per G-code the simulated board knows (the crate README's table), and which
//! commands wait at the head of the queue.

use super::parser::Command;
use super::{Pending, SimMarlin};

/// How a handled command is acknowledged.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Ack {
    /// `ok` now.
    Now,
    /// `ok` when the pending dwell or homing ends.
    WhenDone,
    /// The handler wrote its own (M105) or none (M112 halts the board).
    Written,
}

impl SimMarlin {
    /// Whether `cmd` must stay at the head of the queue for now (busy keep-alives meanwhile):
    /// a move while the planner is full, M400 and G28 until it has drained. G4 need not wait:
    /// its dwell starts at the planner's analytic drain time, so its timing does not depend on
    /// polling.
    pub(super) fn must_wait(&self, cmd: &Command) -> bool {
        match cmd.name() {
            Some(('G', 0 | 1)) => self.blocks.len() >= self.cfg.planner_blocks,
            Some(('M', 400) | ('G', 28)) => !self.blocks.is_empty(),
            _ => false,
        }
    }

    /// Runs `cmd`, numbered `line` (it has left the queue).
    pub(super) fn execute(&mut self, line: Option<u32>, cmd: &Command) -> Ack {
        match cmd.name() {
            Some(('G', 0 | 1)) => self.g0_g1_move(line, cmd),
            Some(('G', 4)) => self.g4_dwell(cmd),
            Some(('G', 28)) => self.g28_home(cmd),
            Some(('G', 90)) => self.g90_g91_distance_mode(false),
            Some(('G', 91)) => self.g90_g91_distance_mode(true),
            Some(('G', 92)) => self.g92_set_position(cmd),
            Some(('M', 17)) => self.m17_enable_steppers(),
            Some(('M', 18 | 84)) => self.m18_m84_disable_steppers(cmd),
            Some(('M', 92)) => self.m92_steps_per_unit(cmd),
            Some(('M', 105)) => self.m105_temperatures(),
            Some(('M', 110)) => self.m110_line_number(cmd),
            Some(('M', 112)) => self.m112_emergency_stop(),
            Some(('M', 113)) => self.m113_keepalive(cmd),
            Some(('M', 114)) => self.m114_position(),
            Some(('M', 115)) => self.m115_firmware_info(),
            Some(('M', 201)) => self.m201_max_acceleration(cmd),
            Some(('M', 203)) => self.m203_max_feedrate(cmd),
            Some(('M', 204)) => self.m204_acceleration(cmd),
            Some(('M', 211)) => self.m211_soft_endstops(cmd),
            Some(('M', 400)) => Ack::Now, // must_wait held it until the planner drained
            Some(('M', 410)) => self.m410_quick_stop(),
            _ => self.unknown(cmd),
        }
    }

    /// G0/G1: the target from the axis words (relative or absolute), the feedrate from F
    /// (modal), planned with Marlin's rules.
    fn g0_g1_move(&mut self, line: Option<u32>, cmd: &Command) -> Ack {
        if let Some(f) = cmd.value('F')
            && f > 0.0
        {
            self.feedrate_per_s = f / 60.0;
        }
        let mut target = self.current.clone();
        for (i, ax) in self.cfg.axes.iter().enumerate() {
            if let Some(v) = cmd.value(ax.letter) {
                target[i] = if self.relative { target[i] + v } else { v };
            }
        }
        self.plan_move(line, target, self.feedrate_per_s);
        Ack::Now
    }

    /// G4 P<ms> / S<s>: dwell after the planner has drained.
    fn g4_dwell(&mut self, cmd: &Command) -> Ack {
        let ms = cmd.value('P').unwrap_or(0.0) + cmd.value('S').unwrap_or(0.0) * 1000.0;
        self.pending = Some(Pending::Dwell {
            until_s: self.planner_drain_time() + ms / 1000.0,
        });
        Ack::WhenDone
    }

    /// G28: the named axes (all when none is named) that have an endstop go to `min`, at their
    /// homing feedrate; busy meanwhile.
    fn g28_home(&mut self, cmd: &Command) -> Ack {
        let mut any = false;
        let mut duration: f64 = 0.0;
        let all = !self.cfg.axes.iter().any(|a| cmd.has(a.letter));
        for i in 0..self.cfg.axes.len() {
            let ax = &self.cfg.axes[i];
            if (all || cmd.has(ax.letter)) && ax.homing_feedrate > 0.0 {
                let from = self.current[i];
                duration = duration.max((from - ax.min).abs() / ax.homing_feedrate);
                self.current[i] = ax.min;
                self.planner_steps[i] = (ax.min * ax.steps_per_unit).round() as i64;
                any = true;
            }
        }
        if any {
            self.observe_position();
        }
        self.pending = Some(Pending::Homing {
            until_s: self.now + duration,
        });
        Ack::WhenDone
    }

    /// G90 / G91.
    fn g90_g91_distance_mode(&mut self, relative: bool) -> Ack {
        self.relative = relative;
        Ack::Now
    }

    /// G92: sets the position of the named axes.
    fn g92_set_position(&mut self, cmd: &Command) -> Ack {
        for i in 0..self.cfg.axes.len() {
            if let Some(v) = cmd.value(self.cfg.axes[i].letter) {
                self.current[i] = v;
                self.planner_steps[i] = (v * self.cfg.axes[i].steps_per_unit).round() as i64;
            }
        }
        Ack::Now
    }

    fn m17_enable_steppers(&mut self) -> Ack {
        self.steppers_enabled = true;
        Ack::Now
    }

    /// M18 / M84 without `S` disable the steppers; with `S` they set the idle timeout, which
    /// the simulation does not model (the host sends `M84 S0`: never).
    fn m18_m84_disable_steppers(&mut self, cmd: &Command) -> Ack {
        if !cmd.has('S') {
            self.steppers_enabled = false;
        }
        Ack::Now
    }

    /// Calls `set` with each named axis's positive value.
    fn per_axis(&mut self, cmd: &Command, set: fn(&mut super::SimAxis, f64)) {
        for ax in &mut self.cfg.axes {
            if let Some(v) = cmd.value(ax.letter)
                && v > 0.0
            {
                set(ax, v);
            }
        }
    }

    /// M92: steps per unit; the planner position is recomputed in the new steps.
    fn m92_steps_per_unit(&mut self, cmd: &Command) -> Ack {
        self.per_axis(cmd, |ax, v| ax.steps_per_unit = v);
        for i in 0..self.cfg.axes.len() {
            self.planner_steps[i] =
                (self.current[i] * self.cfg.axes[i].steps_per_unit).round() as i64;
        }
        Ack::Now
    }

    fn m105_temperatures(&mut self) -> Ack {
        self.emit("ok T:0.0 /0.0");
        Ack::Written
    }

    /// M110 N: the last line number (the line check already accepted it whatever it was).
    fn m110_line_number(&mut self, cmd: &Command) -> Ack {
        if let Some(n) = cmd.value('N') {
            self.last_n = n as i64;
        }
        Ack::Now
    }

    /// M112 from the queue (the emergency parser normally took it on arrival).
    fn m112_emergency_stop(&mut self) -> Ack {
        self.kill("M112 Shutdown");
        Ack::Written
    }

    /// M113 S: the busy keep-alive interval (s).
    fn m113_keepalive(&mut self, cmd: &Command) -> Ack {
        if let Some(s) = cmd.value('S') {
            self.cfg.keepalive_interval_s = s.max(0.0);
        }
        Ack::Now
    }

    /// M114: the report line, positions with 2 decimals and the stepper counts.
    fn m114_position(&mut self) -> Ack {
        let report = self.position_report();
        self.emit(&report);
        Ack::Now
    }

    fn position_report(&self) -> String {
        let mut s = String::new();
        let order = "XYZABCUVWIJK";
        let steps = self.stepper_steps();
        let mut letters: Vec<(char, f64, i64)> = self
            .cfg
            .axes
            .iter()
            .enumerate()
            .map(|(i, a)| (a.letter, self.current[i], steps[i]))
            .collect();
        for &z in &self.cfg.idle_axes {
            letters.push((z, 0.0, 0));
        }
        letters.sort_by_key(|(l, _, _)| order.find(*l).unwrap_or(99));
        for (l, p, _) in &letters {
            s.push_str(&format!("{l}:{p:.2} "));
        }
        s.push_str("Count");
        for (l, _, c) in &letters {
            s.push_str(&format!(" {l}:{c}"));
        }
        s
    }

    /// M115: the firmware line and the capabilities the host checks.
    fn m115_firmware_info(&mut self) -> Ack {
        let info = format!(
            "FIRMWARE_NAME:{} SOURCE_CODE_URL:github.com/MarlinFirmware/Marlin PROTOCOL_VERSION:1.0 MACHINE_TYPE:hmmarl catheter robot EXTRUDER_COUNT:0 AXIS_COUNT:{}",
            self.cfg.firmware_name,
            self.cfg.axes.len() + self.cfg.idle_axes.len()
        );
        self.emit(&info);
        self.emit("Cap:AUTOREPORT_POS:0");
        self.emit("Cap:EMERGENCY_PARSER:1");
        self.emit(&format!(
            "Cap:ADVANCED_OK:{}",
            if self.cfg.advanced_ok { 1 } else { 0 }
        ));
        self.emit("Cap:SOFTWARE_POWER:0");
        Ack::Now
    }

    fn m201_max_acceleration(&mut self, cmd: &Command) -> Ack {
        self.per_axis(cmd, |ax, v| ax.max_acceleration = v);
        Ack::Now
    }

    fn m203_max_feedrate(&mut self, cmd: &Command) -> Ack {
        self.per_axis(cmd, |ax, v| ax.max_feedrate = v);
        Ack::Now
    }

    /// M204 T: the travel acceleration.
    fn m204_acceleration(&mut self, cmd: &Command) -> Ack {
        if let Some(t) = cmd.value('T')
            && t > 0.0
        {
            self.cfg.travel_acceleration = t;
        }
        Ack::Now
    }

    /// M211 S: soft endstops on or off.
    fn m211_soft_endstops(&mut self, cmd: &Command) -> Ack {
        if let Some(s) = cmd.value('S') {
            self.soft_endstops = s != 0.0;
        }
        Ack::Now
    }

    /// M410 from the queue: the emergency parser already stopped on arrival; this flushes what
    /// the planner took since.
    fn m410_quick_stop(&mut self) -> Ack {
        self.quick_stop_inner();
        Ack::Now
    }

    fn unknown(&mut self, cmd: &Command) -> Ack {
        self.emit(&format!("echo:Unknown command: \"{}\"", cmd.text));
        Ack::Now
    }
}
