//! `SimMarlin`: a simulated Marlin 2.x board, deterministic for a given seed and byte/time input.
//!
//! The core ([`SimMarlin`]) is a pure state machine: bytes in ([`SimMarlin::receive`]), time in
//! ([`SimMarlin::advance`]), bytes out ([`SimMarlin::take_output`]). [`crate::transport`] runs it on
//! a thread behind an in-memory port or a pseudo-terminal, with simulated time running a chosen
//! factor faster than real time.
//!
//! What it models, following Marlin's `queue.cpp` / `parser.cpp` / `planner.cpp`, one module
//! each:
//! * this module, the serial side: line checking (`N` must be last + 1, M110 excepted,
//!   `*checksum` required on numbered lines; on error `Error:<reason>, Last Line: n`,
//!   `Resend: n+1`, `ok`, and the RX buffer is flushed), a command buffer of
//!   `command_buffer_lines` lines (serial input is read only while it has room), the emergency
//!   parser (M112 and M410 act on arrival, bypassing the queues), and the faults: corrupted
//!   incoming lines, dropped `ok`s, silent stalls, busy periods, going silent or disconnecting
//!   after a number of lines;
//! * `parser`: a line's number, checksum and comment; a command's words (letter + number);
//! * `handlers`: one handler per G-code; a G1 waits (with `echo:busy: processing`
//!   keep-alives) while the planner is full, M400 and G28 until it has drained;
//! * `planner`: a planner of `planner_blocks` blocks, block durations from the feedrate rule in
//!   [`crate::motion`] (recomputed here from the steps, independently of the host's planner),
//!   soft endstops (M211) clamping targets, the carriage-gap monitor;
//! * `config`: what the board is built with ([`SimConfig`]) and the faults ([`Faults`]).

use std::collections::VecDeque;

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

mod config;
mod handlers;
mod parser;
mod planner;
#[cfg(test)]
mod tests;

pub use config::{Faults, GapMonitor, SimAxis, SimConfig};
use handlers::Ack;
use parser::{Command, split_line};
pub use planner::BlockRecord;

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

impl Pending {
    fn until_s(&self) -> f64 {
        match self {
            Pending::Dwell { until_s } | Pending::Homing { until_s } => *until_s,
        }
    }
}

/// A command in the command buffer.
#[derive(Debug, Clone)]
struct Queued {
    line: Option<u32>,
    command: Command,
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
    queue: VecDeque<Queued>,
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
    pending: Option<Pending>,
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
                let name = split_line(&line).and_then(|l| Command::parse(l.command).name());
                if !self.silent {
                    match name {
                        Some(('M', 112)) => self.kill("M112 Shutdown"),
                        Some(('M', 410)) => self.quick_stop(),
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
        if let Some(Pending::Homing { .. }) = self.pending {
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
        // One character per byte, as Marlin's parser sees them (unnumbered garbage becomes an
        // unknown command).
        let text: String = raw
            .iter()
            .map(|&b| if b.is_ascii() { char::from(b) } else { '?' })
            .collect();
        let Some(line) = split_line(&text) else {
            return;
        };
        let Some(number) = line.number else {
            if line.checksum.is_some() {
                self.line_error("No Line Number with checksum");
            } else {
                let command = Command::parse(line.command);
                self.queue.push_back(Queued {
                    line: None,
                    command,
                });
            }
            return;
        };
        if number.value != self.last_n.saturating_add(1) && !number.m110 {
            self.line_error("Line Number is not Last Line Number+1");
            return;
        }
        let Some(checksum) = line.checksum else {
            self.line_error("No Checksum with line number");
            return;
        };
        if !checksum.matches() {
            self.line_error("checksum mismatch");
            return;
        }
        self.last_n = number.value;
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
        let command = Command::parse(line.command);
        self.queue.push_back(Queued {
            line: Some(number.value as u32),
            command,
        });
    }

    /// Executes the front command if it can run now. Returns true if something changed.
    fn step_command(&mut self) -> bool {
        if let Some(pending) = &self.pending {
            if self.now >= pending.until_s() {
                self.pending = None;
                self.emit_ok();
                return true;
            }
            self.keepalive();
            return false;
        }
        match self.queue.front() {
            None => return false,
            Some(q) if self.must_wait(&q.command) => {
                self.keepalive();
                return false;
            }
            Some(_) => {}
        }
        let Some(Queued { line, command }) = self.queue.pop_front() else {
            return false;
        };
        self.log.executed.push(ExecutedLine {
            line,
            text: command.text.clone(),
            time_s: self.now,
        });
        if self.execute(line, &command) == Ack::Now {
            self.emit_ok();
        }
        true
    }
}
