//! `SimMarlin`: a simulated Marlin 2.x board, deterministic for a given seed and byte/time input.
//!
//! The core ([`SimMarlin`]) is a pure state machine: bytes in ([`SimMarlin::receive`]), time in
//! ([`SimMarlin::advance`]), bytes out ([`SimMarlin::take_output`]). [`crate::transport`] runs it on
//! a thread behind an in-memory port or a pseudo-terminal, with simulated time running a chosen
//! factor faster than real time.
//!
//! What it models, following Marlin's `queue.cpp` / `planner.cpp`:
//! * line checking: `N` must be last + 1 (M110 excepted), `*checksum` required on numbered lines;
//!   on error `Error:<reason>, Last Line: n`, `Resend: n+1`, `ok`, and the RX buffer is flushed;
//! * a command buffer of `command_buffer_lines` lines; serial input is read only while it has room;
//! * a planner of `planner_blocks` blocks; a G1 blocks (with `echo:busy: processing` keep-alives)
//!   while the planner is full; G4, M400 and G28 wait for the planner to drain;
//! * block durations from the feedrate rule in [`crate::motion`] (recomputed here from the steps,
//!   independently of the host's planner), soft endstops (M211) clamping targets;
//! * the emergency parser: M112 and M410 act on arrival, bypassing the queues;
//! * faults: corrupted incoming lines, dropped `ok`s, silent stalls, busy periods, going silent or
//!   disconnecting after a number of lines.

use std::collections::VecDeque;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::model::{Axis, RobotModel};
use crate::motion::trapezoid_duration;
use crate::protocol::checksum;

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

/// A command the firmware executed (after line checking), in order.
#[derive(Debug, Clone, PartialEq)]
pub struct ExecutedLine {
    /// Line number, if the line was numbered.
    pub line: Option<u32>,
    /// The command text (without `N`, checksum, comments).
    pub text: String,
    /// Sim time of execution start.
    pub time_s: f64,
}

/// What the sim observed, for tests.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SimLog {
    /// Executed commands in order.
    pub executed: Vec<ExecutedLine>,
    /// Planned blocks in order.
    pub blocks: Vec<BlockRecord>,
    /// Lines rejected (checksum / line number errors).
    pub rejected_lines: u64,
    /// Lines corrupted on purpose.
    pub corrupted_lines: u64,
    /// `ok`s dropped on purpose.
    pub dropped_oks: u64,
    /// Times a soft endstop clamped a target.
    pub soft_endstop_clamps: u64,
    /// Smallest carriage gap reached at any block end point (mm).
    pub min_gap_mm: Option<f64>,
    /// Number of block end points closer than the minimum gap.
    pub gap_violations: u64,
    /// Extremes reached per axis (units), config order.
    pub min_position: Vec<f64>,
    /// Extremes reached per axis (units), config order.
    pub max_position: Vec<f64>,
    /// Quick stops (M410) seen by the emergency parser.
    pub quick_stops: u64,
    /// Emergency stops (M112) seen.
    pub emergency_stops: u64,
    /// Every raw line received, before corruption (for checking what the host sent).
    pub raw_lines_received: u64,
}

#[derive(Debug, Clone, PartialEq)]
enum Pending {
    Dwell { until_s: f64 },
    Homing { until_s: f64 },
}

/// The simulated board.
#[derive(Debug)]
pub struct SimMarlin {
    cfg: SimConfig,
    // One stream per fault kind: how many lines a run sends depends on host timing (resends,
    // keep-alives), and a shared stream would let that timing reshuffle which faults fire.
    corrupt_rng: ChaCha8Rng,
    drop_ok_rng: ChaCha8Rng,
    rx: VecDeque<u8>,
    line_buf: Vec<u8>,
    emergency_buf: Vec<u8>,
    queue: VecDeque<(Option<u32>, String)>,
    out: Vec<u8>,
    last_n: i64,
    now: f64,
    relative: bool,
    feedrate_per_s: f64,
    /// G-code level position (units), per axis in config order.
    current: Vec<f64>,
    /// Planner position (steps).
    planner_steps: Vec<i64>,
    /// Queued and executing blocks (front executing).
    blocks: VecDeque<BlockRecord>,
    pending: Option<(Pending, bool)>,
    last_keepalive: f64,
    soft_endstops: bool,
    steppers_enabled: bool,
    halted: bool,
    silent: bool,
    disconnect: bool,
    accepted_lines: u32,
    log: SimLog,
}

fn fault_stream(seed: u64, stream: u64) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(stream);
    rng
}

impl SimMarlin {
    /// A freshly booted board at position 0 (it prints `start`).
    pub fn new(cfg: SimConfig) -> SimMarlin {
        let n = cfg.axes.len();
        let mut s = SimMarlin {
            corrupt_rng: fault_stream(cfg.seed, 0),
            drop_ok_rng: fault_stream(cfg.seed, 1),
            rx: VecDeque::new(),
            line_buf: Vec::new(),
            emergency_buf: Vec::new(),
            queue: VecDeque::new(),
            out: Vec::new(),
            last_n: 0,
            now: 0.0,
            relative: false,
            feedrate_per_s: 50.0,
            current: vec![0.0; n],
            planner_steps: vec![0; n],
            blocks: VecDeque::new(),
            pending: None,
            last_keepalive: 0.0,
            soft_endstops: true,
            steppers_enabled: true,
            halted: false,
            silent: false,
            disconnect: false,
            accepted_lines: 0,
            log: SimLog {
                min_position: vec![0.0; n],
                max_position: vec![0.0; n],
                ..SimLog::default()
            },
            cfg,
        };
        s.emit("start");
        s
    }

    /// Places the board at a position (units, config order) as if it had been homed there.
    pub fn set_position(&mut self, position: &[f64]) {
        for (i, p) in position.iter().enumerate().take(self.cfg.axes.len()) {
            self.current[i] = *p;
            self.planner_steps[i] = (p * self.cfg.axes[i].steps_per_unit).round() as i64;
            self.log.min_position[i] = *p;
            self.log.max_position[i] = *p;
        }
    }

    /// Replaces the faults to inject from now on (a rehearsal breaks the board mid-run).
    pub fn set_faults(&mut self, faults: Faults) {
        self.cfg.faults = faults;
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The observation log.
    pub fn log(&self) -> &SimLog {
        &self.log
    }

    /// Current sim time (s).
    pub fn now(&self) -> f64 {
        self.now
    }

    /// Whether the board has been killed by M112.
    pub fn is_halted(&self) -> bool {
        self.halted
    }

    /// Whether the steppers are energised.
    pub fn steppers_enabled(&self) -> bool {
        self.steppers_enabled
    }

    /// Whether the runner should close the connection (disconnect fault).
    pub fn wants_disconnect(&self) -> bool {
        self.disconnect
    }

    /// Free RX space (bytes): the runner feeds at most this many (flow control).
    pub fn rx_free(&self) -> usize {
        self.cfg.rx_buffer_bytes.saturating_sub(self.rx.len())
    }

    /// Stepper positions (steps, config order) at the current sim time.
    pub fn stepper_steps(&self) -> Vec<i64> {
        self.stepper_steps_at(self.now)
    }

    fn stepper_steps_at(&self, t: f64) -> Vec<i64> {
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

    /// Takes everything the board has written.
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    fn in_window(windows: &[(f64, f64)], t: f64) -> Option<f64> {
        windows
            .iter()
            .find(|(s, d)| t >= *s && t < s + d)
            .map(|(s, d)| s + d)
    }

    fn stalled(&self) -> bool {
        self.silent || Self::in_window(&self.cfg.faults.stalls, self.now).is_some()
    }

    fn emit(&mut self, line: &str) {
        if self.stalled() {
            return;
        }
        self.out.extend_from_slice(line.as_bytes());
        self.out.push(b'\n');
    }

    fn emit_ok(&mut self) {
        if self.cfg.faults.drop_ok_probability > 0.0
            && self
                .drop_ok_rng
                .random_bool(self.cfg.faults.drop_ok_probability)
        {
            self.log.dropped_oks += 1;
            return;
        }
        if self.cfg.advanced_ok {
            let p = self.cfg.planner_blocks.saturating_sub(self.blocks.len());
            let b = self
                .cfg
                .command_buffer_lines
                .saturating_sub(self.queue.len());
            let line = format!("ok N{} P{p} B{b}", self.last_n);
            self.emit(&line);
        } else {
            self.emit("ok");
        }
    }

    /// Feeds bytes from the host. The emergency parser sees them at once.
    pub fn receive(&mut self, bytes: &[u8]) {
        for &b in bytes {
            if self.rx.len() < self.cfg.rx_buffer_bytes {
                self.rx.push_back(b);
            }
            if b == b'\n' || b == b'\r' {
                let line = String::from_utf8_lossy(&self.emergency_buf).to_string();
                self.emergency_buf.clear();
                let cmd = strip_line_number(&line);
                let word = cmd.split_whitespace().next().unwrap_or("");
                if !self.silent {
                    match word {
                        "M112" => self.kill("M112 Shutdown"),
                        "M410" => self.quick_stop(),
                        _ => {}
                    }
                }
            } else if self.emergency_buf.len() < 128 {
                self.emergency_buf.push(b);
            }
        }
    }

    fn kill(&mut self, why: &str) {
        self.log.emergency_stops += 1;
        self.quick_stop_inner();
        self.halted = true;
        // Marlin's kill() disables the steppers: M112 is the last resort, not the safe state.
        self.steppers_enabled = false;
        // Marlin 2.1 `kill()`: the reason as an echo line, then the fixed error line; after
        // that it disables interrupts and answers nothing until a reset (so does `advance`).
        self.emit(&format!("echo:{why}"));
        self.emit("Error:Printer halted. kill() called!");
    }

    fn quick_stop(&mut self) {
        self.log.quick_stops += 1;
        self.quick_stop_inner();
    }

    fn quick_stop_inner(&mut self) {
        let steps = self.stepper_steps();
        self.blocks.clear();
        if let Some((Pending::Homing { .. }, _)) = self.pending {
            self.pending = None;
        }
        self.planner_steps = steps.clone();
        for (i, s) in steps.iter().enumerate() {
            self.current[i] = *s as f64 / self.cfg.axes[i].steps_per_unit;
        }
    }

    /// Advances sim time to `now` (s), executing whatever can run.
    pub fn advance(&mut self, now: f64) {
        if now > self.now {
            self.now = now;
        }
        // Retire finished blocks.
        while let Some(b) = self.blocks.front() {
            if b.start_s + b.duration_s <= self.now {
                self.blocks.pop_front();
            } else {
                break;
            }
        }
        if self.halted || self.stalled() {
            return;
        }
        if Self::in_window(&self.cfg.faults.busy_periods, self.now).is_some() {
            self.keepalive();
            return;
        }
        loop {
            self.read_lines();
            if !self.step_command() {
                break;
            }
        }
    }

    fn keepalive(&mut self) {
        if self.now - self.last_keepalive >= self.cfg.keepalive_interval_s {
            self.last_keepalive = self.now;
            self.emit("echo:busy: processing");
        }
    }

    fn read_lines(&mut self) {
        while self.queue.len() < self.cfg.command_buffer_lines && !self.silent {
            let Some(b) = self.rx.pop_front() else { return };
            if b != b'\n' && b != b'\r' {
                if self.line_buf.len() < 256 {
                    self.line_buf.push(b);
                }
                continue;
            }
            if self.line_buf.is_empty() {
                continue;
            }
            let mut raw = std::mem::take(&mut self.line_buf);
            self.log.raw_lines_received += 1;
            if self.cfg.faults.corrupt_line_probability > 0.0
                && self
                    .corrupt_rng
                    .random_bool(self.cfg.faults.corrupt_line_probability)
            {
                let i = self.corrupt_rng.random_range(0..raw.len());
                loop {
                    let x: u8 = self.corrupt_rng.random_range(1..=255);
                    let c = raw[i] ^ x;
                    if c != b'\n' && c != b'\r' && c != 0 {
                        raw[i] = c;
                        break;
                    }
                }
                self.log.corrupted_lines += 1;
            }
            self.accept_line(&raw);
        }
    }

    fn line_error(&mut self, msg: &str) {
        self.log.rejected_lines += 1;
        let last = self.last_n;
        self.emit(&format!("Error:{msg}, Last Line: {last}"));
        // Marlin's gcode_line_error discards whatever is waiting in the RX buffer.
        self.rx.clear();
        self.line_buf.clear();
        // Saturating: an `M110 N<huge>` may have set the last line to the largest number.
        self.emit(&format!("Resend: {}", last.saturating_add(1)));
        // The ok after Resend is never dropped on purpose: only acknowledgements of accepted
        // lines are, which is what the acceptance tests ask for.
        self.emit("ok");
    }

    fn accept_line(&mut self, raw: &[u8]) {
        // Hosts send ASCII: a byte with bit 7 set in a numbered line is a corruption that the
        // XOR checksum over the raw bytes catches (bit 7 of the sum flips).
        let numbered = raw.iter().find(|b| !b.is_ascii_whitespace()) == Some(&b'N');
        if numbered && !raw.is_ascii() {
            self.line_error("checksum mismatch");
            return;
        }
        // One character per byte, as Marlin's parser sees them, so byte offsets are char
        // boundaries (unnumbered garbage becomes an unknown command).
        let text: String = raw
            .iter()
            .map(|&b| if b.is_ascii() { char::from(b) } else { '?' })
            .collect();
        // Strip comments.
        let text = match text.find(';') {
            Some(i) => text[..i].to_string(),
            None => text,
        };
        let text = text.trim().to_string();
        if text.is_empty() {
            return;
        }
        if text.starts_with('N') {
            let is_m110 = text.contains("M110");
            let npos = if is_m110 {
                text[4.min(text.len())..]
                    .find('N')
                    .map(|i| i + 4)
                    .unwrap_or(0)
            } else {
                0
            };
            let digits: String = text[npos + 1..]
                .chars()
                .take_while(|c| c.is_ascii_digit() || *c == '-')
                .collect();
            let n: i64 = digits.parse().unwrap_or(0);
            if n != self.last_n.saturating_add(1) && !is_m110 {
                self.line_error("Line Number is not Last Line Number+1");
                return;
            }
            let Some(star) = text.rfind('*') else {
                self.line_error("No Checksum with line number");
                return;
            };
            let sum = checksum(&text.as_bytes()[..star]);
            if text[star + 1..].trim().parse::<i64>().ok() != Some(sum as i64) {
                self.line_error("checksum mismatch");
                return;
            }
            self.last_n = n;
            // Command body: after "N<digits> ".
            let body_start = text.find(' ').map(|i| i + 1).unwrap_or(star);
            let body = text[body_start.min(star)..star].trim().to_string();
            self.accepted_lines += 1;
            if let Some(k) = self.cfg.faults.silent_after_lines
                && self.accepted_lines >= k
            {
                self.silent = true;
            }
            if let Some(k) = self.cfg.faults.disconnect_after_lines
                && self.accepted_lines >= k
            {
                self.disconnect = true;
            }
            self.queue.push_back((Some(n as u32), body));
        } else if text.contains('*') {
            self.line_error("No Line Number with checksum");
        } else {
            self.queue.push_back((None, text));
        }
    }

    fn planner_drain_time(&self) -> f64 {
        self.blocks
            .back()
            .map(|b| b.start_s + b.duration_s)
            .unwrap_or(self.now)
            .max(self.now)
    }

    /// Executes the front command if it can run now. Returns true if something changed.
    fn step_command(&mut self) -> bool {
        if let Some((pending, _)) = &self.pending {
            let until = match pending {
                Pending::Dwell { until_s } | Pending::Homing { until_s } => *until_s,
            };
            if self.now >= until {
                self.pending = None;
                self.emit_ok();
                return true;
            }
            self.keepalive();
            return false;
        }
        let Some((line, text)) = self.queue.front().cloned() else {
            return false;
        };
        let words: Vec<&str> = text.split_whitespace().collect();
        let code = words.first().copied().unwrap_or("").to_ascii_uppercase();
        let params: Vec<(char, Option<f64>)> = words
            .iter()
            .skip(1)
            .filter_map(|w| {
                let mut c = w.chars();
                let l = c.next()?.to_ascii_uppercase();
                Some((l, c.as_str().parse::<f64>().ok()))
            })
            .collect();
        let param = |l: char| params.iter().find(|(k, _)| *k == l).and_then(|(_, v)| *v);
        let has = |l: char| params.iter().any(|(k, _)| *k == l);
        // Commands that need the planner drained or room in it.
        match code.as_str() {
            "G0" | "G1" if self.blocks.len() >= self.cfg.planner_blocks => {
                self.keepalive();
                return false;
            }
            "M400" | "G4" | "G28" if !self.blocks.is_empty() => {
                // Wait for the planner to drain (keep-alives meanwhile); G4 may start its dwell at
                // the analytic drain time so its timing does not depend on polling.
                if code == "G4" {
                    let ms = param('P').unwrap_or(0.0) + param('S').unwrap_or(0.0) * 1000.0;
                    let until = self.planner_drain_time() + ms / 1000.0;
                    self.queue.pop_front();
                    self.log_exec(line, &text);
                    self.pending = Some((Pending::Dwell { until_s: until }, true));
                    return true;
                }
                self.keepalive();
                return false;
            }
            _ => {}
        }
        self.queue.pop_front();
        self.log_exec(line, &text);
        match code.as_str() {
            "G0" | "G1" => {
                if let Some(f) = param('F')
                    && f > 0.0
                {
                    self.feedrate_per_s = f / 60.0;
                }
                let mut target = self.current.clone();
                for (i, ax) in self.cfg.axes.iter().enumerate() {
                    if let Some(v) = param(ax.letter) {
                        target[i] = if self.relative { target[i] + v } else { v };
                    }
                }
                self.plan_move(line, target, self.feedrate_per_s);
                self.emit_ok();
            }
            "G4" => {
                let ms = param('P').unwrap_or(0.0) + param('S').unwrap_or(0.0) * 1000.0;
                self.pending = Some((
                    Pending::Dwell {
                        until_s: self.now + ms / 1000.0,
                    },
                    true,
                ));
            }
            "G28" => {
                let mut any = false;
                let mut duration: f64 = 0.0;
                let all = !self.cfg.axes.iter().any(|a| has(a.letter));
                for i in 0..self.cfg.axes.len() {
                    let ax = self.cfg.axes[i].clone();
                    if (all || has(ax.letter)) && ax.homing_feedrate > 0.0 {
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
                self.pending = Some((
                    Pending::Homing {
                        until_s: self.now + duration,
                    },
                    true,
                ));
            }
            "G90" => {
                self.relative = false;
                self.emit_ok();
            }
            "G91" => {
                self.relative = true;
                self.emit_ok();
            }
            "G92" => {
                for i in 0..self.cfg.axes.len() {
                    if let Some(v) = param(self.cfg.axes[i].letter) {
                        self.current[i] = v;
                        self.planner_steps[i] =
                            (v * self.cfg.axes[i].steps_per_unit).round() as i64;
                    }
                }
                self.emit_ok();
            }
            "M92" | "M201" | "M203" => {
                for i in 0..self.cfg.axes.len() {
                    let l = self.cfg.axes[i].letter;
                    if let Some(v) = param(l)
                        && v > 0.0
                    {
                        let ax = &mut self.cfg.axes[i];
                        match code.as_str() {
                            "M92" => ax.steps_per_unit = v,
                            "M201" => ax.max_acceleration = v,
                            _ => ax.max_feedrate = v,
                        }
                    }
                }
                if code == "M92" {
                    for i in 0..self.cfg.axes.len() {
                        self.planner_steps[i] =
                            (self.current[i] * self.cfg.axes[i].steps_per_unit).round() as i64;
                    }
                }
                self.emit_ok();
            }
            "M204" => {
                if let Some(t) = param('T')
                    && t > 0.0
                {
                    self.cfg.travel_acceleration = t;
                }
                self.emit_ok();
            }
            "M110" => {
                if let Some(n) = param('N') {
                    self.last_n = n as i64;
                }
                self.emit_ok();
            }
            "M112" => {
                self.kill("M112 Shutdown");
            }
            "M113" => {
                if let Some(s) = param('S') {
                    self.cfg.keepalive_interval_s = s.max(0.0);
                }
                self.emit_ok();
            }
            "M114" => {
                let report = self.position_report();
                self.emit(&report);
                self.emit_ok();
            }
            "M115" => {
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
                self.emit_ok();
            }
            "M211" => {
                if let Some(s) = param('S') {
                    self.soft_endstops = s != 0.0;
                }
                self.emit_ok();
            }
            "M400" => self.emit_ok(),
            "M410" => {
                self.quick_stop_inner();
                self.emit_ok();
            }
            "M17" => {
                self.steppers_enabled = true;
                self.emit_ok();
            }
            "M18" | "M84" => {
                if !has('S') {
                    self.steppers_enabled = false;
                }
                self.emit_ok();
            }
            "M105" => {
                self.emit("ok T:0.0 /0.0");
            }
            _ => {
                self.emit(&format!("echo:Unknown command: \"{text}\""));
                self.emit_ok();
            }
        }
        true
    }

    fn log_exec(&mut self, line: Option<u32>, text: &str) {
        self.log.executed.push(ExecutedLine {
            line,
            text: text.to_string(),
            time_s: self.now,
        });
    }

    fn position_report(&self) -> String {
        let mut s = String::new();
        let order = "XYZABCUVWIJK";
        let mut letters: Vec<(char, f64, i64)> = self
            .cfg
            .axes
            .iter()
            .enumerate()
            .map(|(i, a)| (a.letter, self.current[i], self.stepper_steps()[i]))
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

    fn observe_position(&mut self) {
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
    fn plan_move(&mut self, line: Option<u32>, mut target: Vec<f64>, feed_per_s: f64) {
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
            .map(|i| target_steps[i] - self.planner_steps[i])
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

/// Removes `N<n> ` and `*<checksum>` so the emergency parser sees the bare command.
fn strip_line_number(line: &str) -> &str {
    let mut s = line.trim();
    if s.starts_with('N') {
        s = s.find(' ').map(|i| &s[i + 1..]).unwrap_or("");
    }
    if let Some(i) = s.find('*') {
        s = &s[..i];
    }
    s.trim()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::protocol::frame_numbered;

    fn sim() -> SimMarlin {
        let mut s = SimMarlin::new(SimConfig::from_model(&RobotModel::study_robot()));
        s.take_output();
        s
    }

    fn roundtrip(s: &mut SimMarlin, bytes: &str) -> String {
        s.receive(bytes.as_bytes());
        s.advance(s.now() + 0.001);
        String::from_utf8(s.take_output()).unwrap()
    }

    #[test]
    fn accepts_numbered_lines_and_rejects_gaps() {
        let mut s = sim();
        assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G91")), "ok\n");
        let out = roundtrip(&mut s, &frame_numbered(3, "G91"));
        assert_eq!(
            out,
            "Error:Line Number is not Last Line Number+1, Last Line: 1\nResend: 2\nok\n"
        );
        let bad = frame_numbered(2, "G91").replace("G91", "G90");
        let out = roundtrip(&mut s, &bad);
        assert!(out.starts_with("Error:checksum mismatch"), "{out}");
    }

    /// Found by the fuzz harness (`firmware_host_lines`): a numbered line with a non-ASCII byte
    /// panicked on a string slice inside a multi-byte character.
    #[test]
    fn non_ascii_bytes_in_host_lines_are_a_checksum_error_not_a_panic() {
        let mut s = sim();
        s.receive(b"N1\xbbJgg\x8eg\xe9 M11M110 4+125\n");
        s.advance(s.now() + 0.001);
        let out = String::from_utf8(s.take_output()).unwrap();
        assert!(out.starts_with("Error:checksum mismatch"), "{out}");
        assert!(out.contains("Resend: 1"), "{out}");
        // Unnumbered garbage is no command; the board still answers the next good line.
        s.receive(b"\xff\xfeG9\xe9\n");
        assert_eq!(
            roundtrip(&mut s, &frame_numbered(1, "G91")).lines().last(),
            Some("ok")
        );
        assert!(s.log().executed.iter().all(|e| e.text.is_ascii()));
    }

    /// Found by the fuzz harness: `M110 N1e308` set the last line to i64::MAX, and the next
    /// line's error overflowed computing the line to resend.
    #[test]
    fn m110_with_a_huge_number_does_not_overflow_the_next_resend() {
        let mut s = sim();
        assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N1e308")), "ok\n");
        let out = roundtrip(&mut s, &frame_numbered(5, "G91"));
        assert!(out.contains(&format!("Resend: {}", i64::MAX)), "{out}");
        assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N0")), "ok\n");
        assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G91")), "ok\n");
    }

    #[test]
    fn m110_resets_numbering() {
        let mut s = sim();
        roundtrip(&mut s, &frame_numbered(1, "G91"));
        assert_eq!(roundtrip(&mut s, &frame_numbered(0, "M110 N0")), "ok\n");
        assert_eq!(roundtrip(&mut s, &frame_numbered(1, "G90")), "ok\n");
    }

    #[test]
    fn move_duration_follows_feedrate() {
        let mut s = sim();
        roundtrip(&mut s, &frame_numbered(1, "G91"));
        // 10 mm at 10 mm/s with 2000 mm/s² -> 1 s + 10/2000 s.
        roundtrip(&mut s, &frame_numbered(2, "G1 X10 F600"));
        let b = &s.log().blocks[0];
        assert!((b.duration_s - (1.0 + 10.0 / 2000.0)).abs() < 1e-9, "{b:?}");
        s.advance(5.0);
        let out = roundtrip(&mut s, &frame_numbered(3, "M114"));
        assert!(
            out.starts_with("X:10.00 Y:0.00 Z:0.00 A:0.00 B:0.00 Count X:16000"),
            "{out}"
        );
    }

    #[test]
    fn soft_endstops_clamp_and_are_counted() {
        let mut s = sim();
        roundtrip(&mut s, &frame_numbered(1, "G91"));
        roundtrip(&mut s, &frame_numbered(2, "G1 X-5 F600"));
        assert_eq!(s.log().soft_endstop_clamps, 1);
        assert!(s.log().blocks.is_empty());
    }

    #[test]
    fn quick_stop_bypasses_the_queue() {
        let mut s = sim();
        roundtrip(&mut s, &frame_numbered(1, "G91"));
        roundtrip(&mut s, &frame_numbered(2, "G1 X100 F600"));
        s.advance(1.0);
        s.receive(b"M410\n");
        assert_eq!(s.log().quick_stops, 1);
        let steps = s.stepper_steps()[0];
        assert!(steps > 0 && steps < 160_000, "{steps}");
        assert!(s.steppers_enabled());
    }
}
