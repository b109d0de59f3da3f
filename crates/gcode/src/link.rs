//! The host side of the Marlin line protocol as a pure state machine: commands, firmware bytes
//! and the time come in, bytes to write and events go out. It owns no thread, no port and no
//! clock: [`crate::driver`] runs it on its I/O thread against a [`crate::transport::Transport`]
//! and reads the clock there, and the tests drive it with scripted bytes and times.
//!
//! # Protocol
//! * Every queued command gets the next line number and is kept in a sent-lines store until the
//!   firmware has certainly received it. At most `window_lines` lines are in flight (sent,
//!   no `ok` yet); one until the `M110` of line 0 is acknowledged.
//! * `ok` frees the oldest in-flight slot and confirms its line (a lost `ok` only delays
//!   confirmation: the next `ok` confirms the older line, which is true since lines are accepted
//!   in order). The `ok` that follows a `Resend:` belongs to the rejected line and confirms nothing.
//! * `Resend: r` confirms every line below `r` and rewinds: lines `r..` are sent again from the
//!   store. Lines that were in flight behind the rejected one are rejected in turn with the same
//!   `r`; those stale requests are ignored (up to the number of such lines) so one error causes
//!   one replay. Exactly-once execution rests on the firmware: it accepts only line last+1.
//! * When nothing at all arrives for `ack_timeout` while lines are outstanding, the host assumes
//!   lost lines or acknowledgements and re-sends from the oldest unconfirmed line (the firmware
//!   rejects what it already has and says where it stands). Any byte, `echo:busy:` included,
//!   restarts the silence clock.
//! * When nothing at all arrives for `link_timeout` while lines are outstanding, or the edge
//!   reports end of file or an I/O error, the link fails, for good.
//!
//! # Safe state
//! A quick stop, and any failure, writes `M410` (taken by Marlin's emergency parser ahead of the
//! queue) and forgets the lines never transmitted; after a quick stop a second `M410` follows
//! once the lines still in flight are acknowledged (they may hold moves the firmware had already
//! queued). The emergency stop writes `M112`.
//!
//! # Time
//! Times are [`Duration`]s since an origin the caller picks (the driver: its connect); they only
//! need to be monotonic. The machine never reads a clock, so a run is a function of its inputs.

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;
use std::time::Duration;

use crate::driver::{DriverConfig, DriverError, LinkLoss};
use crate::protocol::{Dialect, FirmwareInfo, PositionReport, Reply};

/// Counters of the link, for monitoring and tests.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkStats {
    /// Numbered lines written (including replays).
    pub lines_written: u64,
    /// Lines replayed after `Resend`.
    pub lines_replayed: u64,
    /// `Resend` requests acted on.
    pub resends: u64,
    /// `Resend` requests ignored as stale.
    pub stale_resends: u64,
    /// Re-sends after `ack_timeout`.
    pub ack_timeouts: u64,
    /// `ok`s received.
    pub oks: u64,
    /// Busy keep-alives received.
    pub busy: u64,
    /// Firmware lines that failed to parse.
    pub parse_errors: u64,
    /// The last few `Error:`/unparseable lines.
    pub recent_errors: Vec<String>,
    /// Quick stops sent.
    pub quick_stops: u64,
}

/// A snapshot of the link.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkStatus {
    /// The failure, once the link failed (then it stays failed).
    pub failure: Option<DriverError>,
    /// Highest line number known received by the firmware (None before M110 is acknowledged).
    pub confirmed_line: Option<u32>,
    /// Next line number to assign.
    pub next_line: u32,
    /// Lines handed to the I/O thread by the caller (total).
    pub requested_lines: u64,
    /// Lines the I/O thread has numbered and stored (total).
    pub received_lines: u64,
    /// Stored lines not transmitted yet (including replays).
    pub untransmitted: usize,
    /// Transmissions awaiting an `ok`.
    pub in_flight: usize,
    /// M114 reports received.
    pub position_reports: u64,
    /// The latest one.
    pub last_position: Option<PositionReport>,
    /// The M115 info.
    pub firmware_info: Option<FirmwareInfo>,
    /// M115 capabilities.
    pub capabilities: Vec<(String, bool)>,
    /// Counters.
    pub stats: LinkStats,
    /// Bytes received from the firmware (total): tells a silent board from one that answers
    /// with something the handshake does not accept.
    pub bytes_received: u64,
    /// Whether the I/O thread has exited.
    pub finished: bool,
}

impl LinkStatus {
    /// Lines the caller queued that the firmware has not certainly received.
    pub fn unsent(&self) -> usize {
        (self.requested_lines - self.received_lines) as usize + self.untransmitted
    }

    /// Everything queued has been received and acknowledged.
    pub fn idle(&self) -> bool {
        self.requested_lines == self.received_lines
            && self.untransmitted == 0
            && self.in_flight == 0
            && self.confirmed_line.map_or(-1, i64::from) + 1 >= i64::from(self.next_line)
    }
}

/// What the machine reports besides its status.
#[derive(Debug, Clone, PartialEq)]
pub enum LinkEvent {
    /// A complete line from the firmware, as received (without `\r\n`), parsed or not.
    Line(String),
    /// The link failed (reported once); only the safe-state bytes are written after this.
    Failed(DriverError),
}

/// Lines kept in the store below the confirmed one, in case confirmation ran ahead (an `ok`
/// miscounted because a `Resend` line was garbled).
const STORE_MARGIN: u32 = 64;

/// A firmware line longer than this is cut (the rest up to `\n` is dropped): Marlin's lines are
/// short, and a board sending garbage without line ends must not grow the buffer.
const MAX_REPLY_LINE: usize = 1024;

/// `Error:` messages after which the firmware answers nothing more.
fn is_fatal(message: &str) -> bool {
    message.contains("halted") || message.contains("kill") || message.contains("STOP")
}

/// The host side of the line protocol (see the module docs).
#[derive(Debug)]
pub struct HostLink {
    dialect: Box<dyn Dialect>,
    window_lines: usize,
    ack_timeout: Duration,
    link_timeout: Duration,
    store: BTreeMap<u32, String>,
    /// Next line number to assign.
    next_line: u32,
    /// Next line to transmit (`< next_line` while replaying).
    send_cursor: u32,
    /// Highest line certainly received, -1 before the M110 line is.
    confirmed: i64,
    /// Highest line number ever transmitted since the last M110, -1 before any.
    max_transmitted: i64,
    /// In-flight transmissions: `Some(line)` numbered, `None` unnumbered (M410).
    in_flight: VecDeque<Option<u32>>,
    /// `ok`s still due for rejected lines (one follows every `Resend`).
    rejection_oks: u32,
    rewind_target: Option<u32>,
    stale_budget: u32,
    last_rx: Duration,
    last_probe: Duration,
    rx_line: Vec<u8>,
    bytes_received: u64,
    received_lines: u64,
    stats: LinkStats,
    position_reports: u64,
    last_position: Option<PositionReport>,
    firmware_info: Option<FirmwareInfo>,
    capabilities: Vec<(String, bool)>,
    handshake_done: bool,
    failure: Option<DriverError>,
    second_stop_pending: bool,
    out: Vec<u8>,
    events: Vec<LinkEvent>,
}

impl HostLink {
    /// A link with nothing sent, at time `now`. It uses `window_lines`, `ack_timeout` and
    /// `link_timeout` of `cfg` (a window of 0 counts as 1).
    pub fn new(dialect: Box<dyn Dialect>, cfg: &DriverConfig, now: Duration) -> HostLink {
        HostLink {
            dialect,
            window_lines: cfg.window_lines.max(1),
            ack_timeout: cfg.ack_timeout,
            link_timeout: cfg.link_timeout,
            store: BTreeMap::new(),
            next_line: 0,
            send_cursor: 0,
            confirmed: -1,
            max_transmitted: -1,
            in_flight: VecDeque::new(),
            rejection_oks: 0,
            rewind_target: None,
            stale_budget: 0,
            last_rx: now,
            last_probe: now,
            rx_line: Vec::new(),
            bytes_received: 0,
            received_lines: 0,
            stats: LinkStats::default(),
            position_reports: 0,
            last_position: None,
            firmware_info: None,
            capabilities: Vec::new(),
            handshake_done: false,
            failure: None,
            second_stop_pending: false,
            out: Vec::new(),
            events: Vec::new(),
        }
    }

    // ----- inputs: commands -----

    /// Numbers and stores `lines` for transmission (ignored, but counted, once the link failed).
    pub fn queue_lines(&mut self, lines: Vec<String>, now: Duration) {
        self.received_lines += lines.len() as u64;
        if self.failure.is_some() {
            return;
        }
        self.begin_work(now);
        for l in lines {
            self.store.insert(self.next_line, l);
            self.next_line += 1;
        }
    }

    /// Restarts the numbering with line 0 = `M110 N0` (accepted whatever the firmware's last
    /// line); everything stored or in flight is forgotten.
    pub fn reset_line_numbers(&mut self, now: Duration) {
        self.begin_work(now);
        self.store.clear();
        self.in_flight.clear();
        self.rejection_oks = 0;
        self.rewind_target = None;
        self.stale_budget = 0;
        self.store.insert(0, "M110 N0".into());
        self.next_line = 1;
        self.send_cursor = 0;
        self.confirmed = -1;
        self.max_transmitted = -1;
    }

    /// The safe state: `M410` now, unsent lines dropped, `M410` again once the lines in flight
    /// are acknowledged.
    pub fn quick_stop(&mut self, now: Duration) {
        self.begin_work(now);
        self.drop_untransmitted();
        self.write_urgent();
        self.stats.quick_stops += 1;
        self.second_stop_pending = true;
    }

    /// `M112`: the firmware kills itself; the link ends with [`DriverError::EmergencyStopped`].
    pub fn emergency_stop(&mut self) {
        let bytes = self.dialect.emergency_stop();
        self.out.extend_from_slice(bytes.as_bytes());
        self.drop_untransmitted();
        if self.failure.is_none() {
            self.failure = Some(DriverError::EmergencyStopped);
            self.events
                .push(LinkEvent::Failed(DriverError::EmergencyStopped));
        }
    }

    // ----- inputs: the transport -----

    /// Bytes read from the firmware at `now`.
    pub fn receive(&mut self, bytes: &[u8], now: Duration) {
        if bytes.is_empty() {
            return;
        }
        self.last_rx = now;
        self.bytes_received += bytes.len() as u64;
        for &b in bytes {
            if b == b'\n' {
                let line = String::from_utf8_lossy(&self.rx_line).into_owned();
                self.rx_line.clear();
                self.handle_line(&line);
            } else if self.rx_line.len() < MAX_REPLY_LINE {
                self.rx_line.push(b);
            }
        }
    }

    /// The transport is gone (end of file, a failed read or write): the link fails with
    /// [`DriverError::Disconnected`]. After a failure this is ignored (a write of the safe-state
    /// bytes on a dead port fails too).
    pub fn transport_lost(&mut self, loss: LinkLoss) {
        self.fail(DriverError::Disconnected(loss));
    }

    /// A write failed: shorthand for [`HostLink::transport_lost`] with [`LinkLoss::Write`].
    pub fn write_failed(&mut self, error: std::io::Error) {
        self.transport_lost(LinkLoss::Write(Arc::new(error)));
    }

    // ----- input: time -----

    /// Runs the timers at `now` (ack re-send, link timeout), the pending second `M410`, and
    /// transmits while the window allows. Call it after every input and when a read timed out.
    pub fn poll(&mut self, now: Duration) {
        if self.failure.is_some() {
            return;
        }
        self.check_timers(now);
        if self.failure.is_some() {
            return;
        }
        if self.second_stop_pending && self.in_flight.is_empty() {
            self.second_stop_pending = false;
            self.write_urgent();
        }
        self.transmit();
    }

    // ----- outputs -----

    /// The bytes to write to the firmware, in order.
    pub fn take_output(&mut self) -> Vec<u8> {
        std::mem::take(&mut self.out)
    }

    /// Whether bytes wait to be written.
    pub fn has_output(&self) -> bool {
        !self.out.is_empty()
    }

    /// The events since the last call, in order.
    pub fn take_events(&mut self) -> Vec<LinkEvent> {
        std::mem::take(&mut self.events)
    }

    /// The failure, once the link failed.
    pub fn failure(&self) -> Option<&DriverError> {
        self.failure.as_ref()
    }

    /// A snapshot; `requested_lines` counts the lines given to [`HostLink::queue_lines`] (the
    /// driver overwrites it with what its caller queued) and `finished` is false.
    pub fn status(&self) -> LinkStatus {
        let mut s = LinkStatus {
            requested_lines: self.received_lines,
            ..LinkStatus::default()
        };
        self.update_status(&mut s);
        s
    }

    /// Writes the machine's fields into `s` (all but `requested_lines` and `finished`), cloning
    /// the reports only when they changed.
    pub fn update_status(&self, s: &mut LinkStatus) {
        s.failure.clone_from(&self.failure);
        s.confirmed_line = u32::try_from(self.confirmed).ok();
        s.next_line = self.next_line;
        s.received_lines = self.received_lines;
        s.bytes_received = self.bytes_received;
        s.untransmitted = self.next_line.saturating_sub(self.send_cursor) as usize;
        s.in_flight = self.in_flight.len();
        s.position_reports = self.position_reports;
        if s.last_position != self.last_position {
            s.last_position.clone_from(&self.last_position);
        }
        if s.firmware_info != self.firmware_info {
            s.firmware_info.clone_from(&self.firmware_info);
        }
        if s.capabilities.len() != self.capabilities.len() {
            s.capabilities.clone_from(&self.capabilities);
        }
        s.stats.clone_from(&self.stats);
    }

    // ----- the machine -----

    fn outstanding(&self) -> bool {
        !self.in_flight.is_empty() || self.send_cursor < self.next_line
    }

    /// Starts the silence clock when work begins after an idle period.
    fn begin_work(&mut self, now: Duration) {
        if !self.outstanding() {
            self.last_rx = now;
            self.last_probe = now;
        }
    }

    /// Forgets stored lines that were never transmitted (their numbers are reused). Lines that
    /// were transmitted at least once are kept even when a rewind is pending: the firmware may
    /// have accepted them, so their numbers must never carry another command.
    fn drop_untransmitted(&mut self) {
        let keep_until = self
            .max_transmitted
            .max(self.confirmed)
            .min(i64::from(self.next_line) - 1);
        self.store.retain(|&n, _| i64::from(n) <= keep_until);
        self.next_line = u32::try_from(keep_until + 1).unwrap_or(0);
        self.send_cursor = self.send_cursor.min(self.next_line);
    }

    fn write_urgent(&mut self) {
        let bytes = self.dialect.quick_stop();
        self.out.extend_from_slice(bytes.as_bytes());
        // Marlin also queues the line and acknowledges it in order.
        self.in_flight.push_back(None);
    }

    fn fail(&mut self, err: DriverError) {
        if self.failure.is_some() {
            return;
        }
        self.events.push(LinkEvent::Failed(err.clone()));
        self.failure = Some(err);
        // Safe state, best effort (the link may be gone).
        self.out
            .extend_from_slice(self.dialect.quick_stop().as_bytes());
        self.stats.quick_stops += 1;
        self.drop_untransmitted();
    }

    fn transmit(&mut self) {
        // Until line 0 (M110) is confirmed, one line at a time: Marlin sets its line number
        // again when it executes M110, so lines it accepted behind it would be renumbered.
        let window = if self.confirmed < 0 {
            1
        } else {
            self.window_lines
        };
        while self.in_flight.len() < window && self.send_cursor < self.next_line {
            let n = self.send_cursor;
            let Some(cmd) = self.store.get(&n) else {
                self.fail(DriverError::ResendUnavailable {
                    requested: n,
                    oldest: self.store.keys().next().copied(),
                    next: self.next_line,
                });
                return;
            };
            let frame = self.dialect.frame(n, cmd);
            self.out.extend_from_slice(frame.as_bytes());
            self.in_flight.push_back(Some(n));
            self.max_transmitted = self.max_transmitted.max(i64::from(n));
            self.stats.lines_written += 1;
            self.send_cursor += 1;
        }
    }

    fn check_timers(&mut self, now: Duration) {
        if !self.outstanding() {
            return;
        }
        let silent = now.saturating_sub(self.last_rx);
        if silent >= self.link_timeout {
            self.fail(DriverError::LinkTimeout {
                silent_ms: silent.as_millis() as u64,
                timeout_ms: self.link_timeout.as_millis() as u64,
            });
            return;
        }
        if silent >= self.ack_timeout && now.saturating_sub(self.last_probe) >= self.ack_timeout {
            // Lost lines or lost oks: re-send from the oldest unconfirmed line; the firmware
            // rejects duplicates and its Resend tells where it stands.
            self.last_probe = now;
            self.stats.ack_timeouts += 1;
            self.in_flight.clear();
            self.rejection_oks = 0;
            self.rewind_target = None;
            self.stale_budget = 0;
            self.send_cursor = u32::try_from(self.confirmed + 1).unwrap_or(0);
        }
    }

    fn confirm_through(&mut self, line: u32) {
        if i64::from(line) > self.confirmed && line < self.next_line {
            self.confirmed = i64::from(line);
        }
        let keep_from = self.confirmed - i64::from(STORE_MARGIN);
        while let Some((&n, _)) = self.store.first_key_value() {
            if i64::from(n) < keep_from {
                self.store.pop_first();
            } else {
                break;
            }
        }
        if i64::from(self.send_cursor) <= self.confirmed {
            self.send_cursor = u32::try_from(self.confirmed + 1).unwrap_or(0);
        }
    }

    fn handle_line(&mut self, raw: &str) {
        self.events
            .push(LinkEvent::Line(raw.trim_end_matches('\r').to_owned()));
        let reply = match self.dialect.parse_reply(raw) {
            Ok(r) => r,
            Err(e) => {
                self.stats.parse_errors += 1;
                self.note_error(e.to_string());
                return;
            }
        };
        match reply {
            Reply::Ok(info) => {
                self.stats.oks += 1;
                if self.rejection_oks > 0 {
                    self.rejection_oks -= 1;
                } else if let Some(Some(n)) = self.in_flight.pop_front() {
                    if n == 0 {
                        self.handshake_done = true;
                    }
                    self.confirm_through(n);
                }
                if let Some(n) = info.last_line {
                    self.confirm_through(n);
                }
            }
            Reply::Resend(r) => self.handle_resend(r),
            Reply::Busy(_) => self.stats.busy += 1,
            Reply::Error(msg) => {
                self.note_error(format!("Error:{msg}"));
                if is_fatal(&msg) {
                    self.fail(DriverError::FirmwareHalted(msg));
                }
            }
            Reply::Position(p) => {
                self.position_reports += 1;
                self.last_position = Some(p);
            }
            Reply::FirmwareInfo(i) => self.firmware_info = Some(i),
            Reply::Capability(name, on) => self.capabilities.push((name, on)),
            Reply::Start => {
                if self.handshake_done {
                    self.fail(DriverError::FirmwareRestarted);
                }
            }
            Reply::Echo(_) | Reply::Other(_) => {}
        }
    }

    fn note_error(&mut self, e: String) {
        if self.stats.recent_errors.len() >= 16 {
            self.stats.recent_errors.remove(0);
        }
        self.stats.recent_errors.push(e);
    }

    fn resend_unavailable(&mut self, requested: u32) {
        self.fail(DriverError::ResendUnavailable {
            requested,
            oldest: self.store.keys().next().copied(),
            next: self.next_line,
        });
    }

    fn handle_resend(&mut self, r: u32) {
        // The ok that follows belongs to the rejected line.
        self.rejection_oks += 1;
        if r > self.next_line {
            self.resend_unavailable(r);
            return;
        }
        if r > 0 {
            self.confirm_through(r - 1);
        }
        if self.rewind_target == Some(r) && self.stale_budget > 0 {
            self.stale_budget -= 1;
            self.stats.stale_resends += 1;
            return;
        }
        if r < self.next_line && !self.store.contains_key(&r) {
            self.resend_unavailable(r);
            return;
        }
        self.stats.resends += 1;
        // Transmissions of lines >= r are void (rejected, or flushed by the firmware).
        let before = self.in_flight.len();
        self.in_flight.retain(|t| t.is_none_or(|n| n < r));
        let voided = (before - self.in_flight.len()) as u32;
        self.stale_budget = voided.saturating_sub(1);
        self.rewind_target = Some(r);
        if self.send_cursor > r {
            self.stats.lines_replayed += u64::from(self.send_cursor - r);
        }
        self.send_cursor = r;
    }
}

#[cfg(test)]
mod tests;
