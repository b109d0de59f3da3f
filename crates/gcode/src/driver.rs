//! The serial driver: a background I/O thread speaks the line protocol; the caller's control
//! tick only plans moves and hands lines over, never waiting on a reply.
//!
//! # Link protocol (host side)
//! * Every queued command gets the next line number and is kept in a sent-lines store until the
//!   firmware has certainly received it. At most `window_lines` lines are in flight (sent,
//!   no `ok` yet).
//! * `ok` frees the oldest in-flight slot and confirms its line (a lost `ok` only delays
//!   confirmation: the next `ok` confirms the older line, which is true since lines are accepted
//!   in order). The `ok` that follows a `Resend:` belongs to the rejected line and confirms nothing.
//! * `Resend: r` confirms every line below `r` and rewinds: lines `r..` are sent again from the
//!   store. Lines that were in flight behind the rejected one are rejected in turn with the same
//!   `r`; those stale requests are ignored (up to the number of such lines) so one error causes
//!   one replay. Exactly-once execution rests on the firmware: it accepts only line last+1.
//! * When nothing at all arrives for `ack_timeout` while lines are outstanding, the host assumes
//!   lost lines or acknowledgements and re-sends from the oldest unconfirmed line (the firmware
//!   rejects what it already has and says where it stands).
//! * When nothing at all arrives for `link_timeout` while lines are outstanding, or the transport
//!   reports end of file or an error, the link is lost.
//!
//! # Safe state
//! On `stop()`, on drop, on any link error and on a lost link the driver sends `M410` (quick stop,
//! handled by Marlin's emergency parser ahead of the queue), discards unsent lines, and sends
//! `M410` again once the lines still in flight have been acknowledged (they may contain moves
//! the firmware had already queued). It never sends M18/M84 without `S`: steppers stay energised,
//! so the devices are held in place. `estop()` sends `M112`, which kills the firmware (Marlin then
//! disables the steppers; a reset is needed).

use std::collections::{BTreeMap, VecDeque};
use std::io::ErrorKind;
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crate::model::{Axis, DialectKind, RobotModel};
use crate::motion::{MotionError, MotionPlanner, PlannedMove, StepCommand};
use crate::protocol::{Dialect, FirmwareInfo, PositionReport, Reply};
use crate::transport::Transport;

/// Timing and flow-control settings of the driver.
#[derive(Debug, Clone, PartialEq)]
pub struct DriverConfig {
    /// Lines in flight at most (1 = one command at a time, like Printrun).
    pub window_lines: usize,
    /// Silence (no byte received) with lines outstanding before re-sending (must exceed the
    /// firmware's busy keep-alive interval, M113).
    pub ack_timeout: Duration,
    /// Silence with lines outstanding before the link is declared lost.
    pub link_timeout: Duration,
    /// The longest any call made from the control tick may block.
    pub call_timeout: Duration,
    /// Bound on the whole handshake.
    pub handshake_timeout: Duration,
    /// Unsent lines accepted before `step` refuses with [`DriverError::QueueFull`].
    pub max_queued_lines: usize,
    /// Host keep-alive interval asked from the firmware (M113 S, seconds).
    pub keepalive_s: u32,
}

impl Default for DriverConfig {
    fn default() -> Self {
        DriverConfig {
            window_lines: 4,
            ack_timeout: Duration::from_millis(1500),
            link_timeout: Duration::from_millis(4000),
            call_timeout: Duration::from_millis(20),
            handshake_timeout: Duration::from_secs(10),
            max_queued_lines: 64,
            keepalive_s: 1,
        }
    }
}

/// Everything that can go wrong on the link.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DriverError {
    /// Nothing received for longer than the link timeout while replies were due.
    #[error("link lost: board silent for {silent_ms} ms (timeout {timeout_ms} ms)")]
    LinkTimeout {
        /// How long it was silent.
        silent_ms: u64,
        /// The configured bound.
        timeout_ms: u64,
    },
    /// The transport reported end of file or an I/O error, or the I/O thread is gone.
    #[error("link lost")]
    Disconnected(#[source] LinkLoss),
    /// The firmware halted (kill, M112 or a fatal error line).
    #[error("firmware halted: {0}")]
    FirmwareHalted(String),
    /// Not one byte came back during the handshake. Marlin halted by `kill()` (M112 or a fatal
    /// error) looks exactly like this: it prints its halt message once, disables interrupts and
    /// answers nothing until it is reset, so a host that connects later only sees silence.
    #[error("the board sent nothing at all within {waited_ms} ms")]
    NoReply {
        /// How long the host waited.
        waited_ms: u64,
    },
    /// The firmware rebooted (`start`) after the handshake: position is lost.
    #[error("firmware restarted unexpectedly; position lost")]
    FirmwareRestarted,
    /// The firmware asked for a line the host no longer has or never sent.
    #[error("firmware asked to resend line {requested}, {}", held_lines(*.oldest, *.next))]
    ResendUnavailable {
        /// Requested line.
        requested: u32,
        /// Oldest line still stored (`None`: the store is empty).
        oldest: Option<u32>,
        /// Next line number to be assigned.
        next: u32,
    },
    /// The handshake did not complete.
    #[error("handshake failed at {stage}")]
    Handshake {
        /// Stage (M110, M115, setup, M114).
        stage: &'static str,
        /// What went wrong at that stage.
        #[source]
        cause: Box<DriverError>,
    },
    /// The robot model names a firmware dialect that has no implementation here.
    #[error("dialect {0:?} is not implemented")]
    UnsupportedDialect(DialectKind),
    /// A bounded wait ran out.
    #[error("{what} did not complete within {timeout_ms} ms")]
    Timeout {
        /// What was waited for.
        what: &'static str,
        /// The bound.
        timeout_ms: u64,
    },
    /// Too many unsent lines: the caller is faster than the link.
    #[error("command queue full ({0} unsent lines)")]
    QueueFull(usize),
    /// The step could not be planned.
    #[error(transparent)]
    Motion(#[from] MotionError),
    /// `estop()` was called.
    #[error("emergency stop (M112) sent")]
    EmergencyStopped,
    /// The M114 report lacks an axis of the model.
    #[error("M114 report lacks axis {0}")]
    MissingAxis(char),
    /// The wait for an M114 report ended without one having been parsed.
    #[error("no M114 position report received")]
    NoPositionReport,
    /// An axis cannot be homed (rotation axes have no endstop).
    #[error("axis {0} cannot be homed")]
    NotHomable(Axis),
}

/// The host's stored lines, for [`DriverError::ResendUnavailable`].
fn held_lines(oldest: Option<u32>, next: u32) -> String {
    match oldest {
        Some(oldest) => format!("host has lines {oldest}..{next}"),
        None => format!("host holds no lines (next is {next})"),
    }
}

/// Why the link to the board is gone ([`DriverError::Disconnected`]).
#[derive(Debug, Clone, thiserror::Error)]
pub enum LinkLoss {
    /// The transport read end of file (the port was closed).
    #[error("end of file")]
    EndOfFile,
    /// Reading from the transport failed.
    #[error("read failed")]
    Read(#[source] Arc<std::io::Error>),
    /// Writing to the transport failed.
    #[error("write failed")]
    Write(#[source] Arc<std::io::Error>),
    /// The I/O thread could not be started.
    #[error("cannot spawn the I/O thread")]
    Spawn(#[source] Arc<std::io::Error>),
    /// The I/O thread ended without recording a failure (a panic there).
    #[error("the I/O thread ended")]
    IoThreadEnded,
}

/// Equal when the same thing failed with the same kind of I/O error (`std::io::Error` itself
/// has no equality).
impl PartialEq for LinkLoss {
    fn eq(&self, other: &Self) -> bool {
        let same = |a: &std::io::Error, b: &std::io::Error| {
            a.kind() == b.kind() && a.raw_os_error() == b.raw_os_error()
        };
        match (self, other) {
            (LinkLoss::EndOfFile, LinkLoss::EndOfFile)
            | (LinkLoss::IoThreadEnded, LinkLoss::IoThreadEnded) => true,
            (LinkLoss::Read(a), LinkLoss::Read(b))
            | (LinkLoss::Write(a), LinkLoss::Write(b))
            | (LinkLoss::Spawn(a), LinkLoss::Spawn(b)) => same(a, b),
            _ => false,
        }
    }
}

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

enum Request {
    Lines(Vec<String>),
    ResetLineNumbers,
    QuickStop,
    EmergencyStop,
    Shutdown,
}

struct Shared {
    status: Mutex<LinkStatus>,
    changed: Condvar,
    replies: Mutex<ReplyLog>,
}

/// The firmware's lines as received, for a recording; bounded so that a host that never
/// drains it does not grow without end (the oldest are dropped and counted).
#[derive(Debug, Default)]
struct ReplyLog {
    lines: VecDeque<String>,
    dropped: u64,
}

/// Replies kept for [`Driver::take_replies`] before the oldest are dropped.
pub const REPLY_LOG_LINES: usize = 4096;

impl Shared {
    fn lock(&self) -> MutexGuard<'_, LinkStatus> {
        self.status.lock().unwrap_or_else(|e| e.into_inner())
    }
}

/// Result of reconciling the tracked position with M114.
#[derive(Debug, Clone, PartialEq)]
pub struct Reconciled {
    /// What the firmware's steppers report (microsteps).
    pub firmware_steps: [i64; 4],
    /// What the host had commanded (microsteps).
    pub commanded_steps: [i64; 4],
    /// The full report.
    pub report: PositionReport,
}

impl Reconciled {
    /// Largest |firmware - commanded| over the axes (microsteps).
    pub fn max_mismatch_steps(&self) -> i64 {
        (0..4)
            .map(|i| (self.firmware_steps[i] - self.commanded_steps[i]).abs())
            .max()
            .unwrap_or(0)
    }
}

/// The driver. Generic transports are boxed into the I/O thread.
pub struct Driver {
    tx: Sender<Request>,
    shared: Arc<Shared>,
    thread: Option<JoinHandle<()>>,
    planner: MotionPlanner,
    cfg: DriverConfig,
    journal: Vec<String>,
    estopped: bool,
    dialect: Box<dyn Dialect>,
}

impl std::fmt::Debug for Driver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Driver")
            .field("status", &*self.shared.lock())
            .finish_non_exhaustive()
    }
}

impl Driver {
    /// Starts the I/O thread on `transport` and runs the handshake: M110 N0, M115, the dialect's
    /// setup commands from the model, M114 (the tracked position starts at the firmware's).
    pub fn connect<T: Transport>(
        transport: T,
        model: RobotModel,
        cfg: DriverConfig,
    ) -> Result<Driver, DriverError> {
        let make_dialect = || {
            crate::protocol::dialect_for(model.dialect)
                .ok_or(DriverError::UnsupportedDialect(model.dialect))
        };
        let dialect = make_dialect()?;
        let own_dialect = make_dialect()?;
        let (tx, rx) = mpsc::channel();
        let shared = Arc::new(Shared {
            status: Mutex::new(LinkStatus::default()),
            changed: Condvar::new(),
            replies: Mutex::new(ReplyLog::default()),
        });
        let thread = {
            let shared = shared.clone();
            let cfg = cfg.clone();
            std::thread::Builder::new()
                .name("gcode-io".into())
                .spawn(move || {
                    let mut io = IoThread::new(Box::new(transport), dialect, cfg, shared);
                    io.run(rx);
                })
                .map_err(|e| DriverError::Disconnected(LinkLoss::Spawn(Arc::new(e))))?
        };
        let mut d = Driver {
            tx,
            shared,
            thread: Some(thread),
            planner: MotionPlanner::new(model),
            cfg,
            journal: Vec::new(),
            estopped: false,
            dialect: own_dialect,
        };
        d.handshake()?;
        Ok(d)
    }

    fn handshake(&mut self) -> Result<(), DriverError> {
        let deadline = Instant::now() + self.cfg.handshake_timeout;
        let left = |d: Instant| d.saturating_duration_since(Instant::now());
        let fail = |stage: &'static str, e: DriverError| DriverError::Handshake {
            stage,
            cause: Box::new(e),
        };
        let _ = self.tx.send(Request::ResetLineNumbers);
        self.wait_until("M110 acknowledgement", left(deadline), |s| {
            s.confirmed_line.is_some() && s.next_line >= 1 && s.idle()
        })
        .map_err(|e| match e {
            // A halted firmware is silent: say so instead of a bare timeout, so the caller can
            // tell the operator that the board may need a reset.
            DriverError::Timeout { .. } if self.shared.lock().bytes_received == 0 => {
                DriverError::NoReply {
                    waited_ms: self.cfg.handshake_timeout.as_millis() as u64,
                }
            }
            DriverError::FirmwareHalted(_) | DriverError::NoReply { .. } => e,
            e => fail("M110", e),
        })?;
        self.send_lines(vec!["M115".into()]);
        self.wait_until("M115 reply", left(deadline), |s| {
            s.firmware_info.is_some() && s.idle()
        })
        .map_err(|e| fail("M115", e))?;
        let mut setup = self.dialect.setup_commands(self.planner.model());
        setup.push(format!("M113 S{}", self.cfg.keepalive_s));
        self.send_lines(setup);
        self.wait_until("setup", left(deadline), |s| s.idle())
            .map_err(|e| fail("setup", e))?;
        self.sync(left(deadline)).map_err(|e| fail("M114", e))?;
        Ok(())
    }

    fn send_lines(&mut self, lines: Vec<String>) {
        if self.journal.len() < 1_000_000 {
            self.journal.extend(lines.iter().cloned());
        }
        self.shared.lock().requested_lines += lines.len() as u64;
        if self.tx.send(Request::Lines(lines)).is_err() {
            self.io_thread_gone();
        }
    }

    fn wait_until(
        &self,
        what: &'static str,
        timeout: Duration,
        mut done: impl FnMut(&LinkStatus) -> bool,
    ) -> Result<(), DriverError> {
        let deadline = Instant::now() + timeout;
        let mut g = self.shared.lock();
        loop {
            if let Some(f) = &g.failure {
                return Err(f.clone());
            }
            if done(&g) {
                return Ok(());
            }
            let now = Instant::now();
            if now >= deadline {
                return Err(DriverError::Timeout {
                    what,
                    timeout_ms: timeout.as_millis() as u64,
                });
            }
            g = self
                .shared
                .changed
                .wait_timeout(g, deadline - now)
                .unwrap_or_else(|e| e.into_inner())
                .0;
        }
    }

    /// Records a failure if the I/O thread has ended without one (it never should: this guards
    /// against a panic there leaving the caller believing commands are sent).
    fn io_thread_gone(&self) {
        let mut s = self.shared.lock();
        if s.failure.is_none() {
            s.failure = Some(DriverError::Disconnected(LinkLoss::IoThreadEnded));
        }
    }

    /// The link's failure, if any.
    pub fn failure(&self) -> Option<DriverError> {
        self.shared.lock().failure.clone()
    }

    /// A snapshot of the link.
    pub fn status(&self) -> LinkStatus {
        self.shared.lock().clone()
    }

    /// The M115 firmware info from the handshake.
    pub fn firmware_info(&self) -> Option<FirmwareInfo> {
        self.shared.lock().firmware_info.clone()
    }

    /// The robot model.
    pub fn model(&self) -> &RobotModel {
        self.planner.model()
    }

    /// The firmware's lines received since the last call, in order (without the line end),
    /// and how many older ones were dropped because more than [`REPLY_LOG_LINES`] waited.
    pub fn take_replies(&self) -> (Vec<String>, u64) {
        let mut log = self
            .shared
            .replies
            .lock()
            .unwrap_or_else(|e| e.into_inner());
        let dropped = std::mem::take(&mut log.dropped);
        (log.lines.drain(..).collect(), dropped)
    }

    /// Every command given a line number so far, in order (handshake included).
    pub fn journal(&self) -> &[String] {
        &self.journal
    }

    /// Commanded position in microsteps.
    pub fn commanded_steps(&self) -> [i64; 4] {
        self.planner.position_steps()
    }

    /// Commanded position in units (mm / deg).
    pub fn commanded_units(&self) -> [f64; 4] {
        self.planner.position_units()
    }

    /// Plans one step command and queues its G1 (and G4 settle). Never blocks on the link: it
    /// fails with [`DriverError::QueueFull`] when the link is behind, and with the link's error
    /// once the link has failed.
    pub fn step(&mut self, cmd: &StepCommand) -> Result<PlannedMove, DriverError> {
        if self.thread.as_ref().is_none_or(|t| t.is_finished()) {
            self.io_thread_gone();
        }
        {
            let s = self.shared.lock();
            if let Some(f) = &s.failure {
                return Err(f.clone());
            }
            if s.unsent() + 2 > self.cfg.max_queued_lines {
                return Err(DriverError::QueueFull(s.unsent()));
            }
        }
        let mv = self.planner.plan(cmd)?;
        let mut lines = Vec::with_capacity(2);
        lines.extend(mv.g1.clone());
        lines.extend(mv.settle.clone());
        if !lines.is_empty() {
            self.send_lines(lines);
        }
        Ok(mv)
    }

    /// Waits (at most `timeout`) until everything queued has been acknowledged.
    pub fn wait_idle(&self, timeout: Duration) -> Result<(), DriverError> {
        self.wait_until("queue drain", timeout, |s| s.idle())
    }

    /// M400 (wait for motion to finish) then M114; adopts the firmware's stepper counts as the
    /// tracked position and returns both. Blocks at most `timeout`: not for the control tick.
    pub fn sync(&mut self, timeout: Duration) -> Result<Reconciled, DriverError> {
        let before = self.shared.lock().position_reports;
        self.send_lines(vec!["M400".into(), "M114".into()]);
        self.wait_until("M400 + M114", timeout, |s| {
            s.position_reports > before && s.idle()
        })?;
        let report = self
            .shared
            .lock()
            .last_position
            .clone()
            .ok_or(DriverError::NoPositionReport)?;
        let model = self.planner.model().clone();
        let mut steps = [0i64; 4];
        let mut units = [0f64; 4];
        for a in Axis::ALL {
            let l = model.axis(a).letter;
            steps[a.index()] = report.count(l).ok_or(DriverError::MissingAxis(l))?;
            units[a.index()] = report.position(l).ok_or(DriverError::MissingAxis(l))?;
        }
        let commanded = self.planner.position_steps();
        // The logical position is printed with 2 decimals only; the firmware's G-code position
        // equals its planner position after M400, so rebuild it from the counts.
        for a in Axis::ALL {
            let spu = model.axis(a).steps_per_unit;
            if (units[a.index()] - steps[a.index()] as f64 / spu).abs() < 0.006 {
                units[a.index()] = steps[a.index()] as f64 / spu;
            }
        }
        self.planner.set_position_steps(steps, units);
        Ok(Reconciled {
            firmware_steps: steps,
            commanded_steps: commanded,
            report,
        })
    }

    /// Homes the given translation axes with G28, the wire carriage first (homing the catheter
    /// carriage first could drive it into the wire carriage), then reconciles.
    pub fn home(&mut self, axes: &[Axis], timeout: Duration) -> Result<Reconciled, DriverError> {
        for a in axes {
            if !a.is_linear() {
                return Err(DriverError::NotHomable(*a));
            }
        }
        let mut lines = Vec::new();
        for a in [Axis::WireTranslation, Axis::CatheterTranslation] {
            if axes.contains(&a) {
                lines.push(format!("G28 {}", self.planner.model().axis(a).letter));
            }
        }
        self.send_lines(lines);
        self.sync(timeout)
    }

    /// Quick stop (M410, ahead of the queue); steppers stay energised. Unsent lines are dropped
    /// and the tracked position becomes unknown until [`Driver::sync`]. Blocks at most
    /// `call_timeout` (waiting for the I/O thread to confirm the write).
    pub fn stop(&mut self) -> Result<(), DriverError> {
        let before = self.shared.lock().stats.quick_stops;
        let _ = self.tx.send(Request::QuickStop);
        self.planner.invalidate();
        self.wait_until("quick stop", self.cfg.call_timeout, |s| {
            s.stats.quick_stops > before || s.finished
        })
    }

    /// Emergency stop: M112, ahead of everything. The firmware halts and needs a reset.
    pub fn estop(&mut self) {
        self.estopped = true;
        let _ = self.tx.send(Request::EmergencyStop);
        let _ = self.wait_until("emergency stop", self.cfg.call_timeout, |s| {
            s.failure.is_some() || s.finished
        });
    }
}

impl Drop for Driver {
    fn drop(&mut self) {
        if !self.estopped {
            let _ = self.tx.send(Request::QuickStop);
        }
        let _ = self.tx.send(Request::Shutdown);
        let _ = self.wait_until("shutdown", self.cfg.call_timeout * 10, |s| s.finished);
        if self.shared.lock().finished
            && let Some(t) = self.thread.take()
        {
            let _ = t.join();
        }
    }
}

struct IoThread {
    port: Box<dyn Transport>,
    dialect: Box<dyn Dialect>,
    cfg: DriverConfig,
    shared: Arc<Shared>,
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
    rejection_oks: u32,
    rewind_target: Option<u32>,
    stale_budget: u32,
    last_rx: Instant,
    last_probe: Instant,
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
    shutdown: bool,
}

/// Lines kept in the store below the confirmed one, in case confirmation ran ahead (an `ok`
/// miscounted because a `Resend` line was garbled).
const STORE_MARGIN: u32 = 64;

impl IoThread {
    fn new(
        port: Box<dyn Transport>,
        dialect: Box<dyn Dialect>,
        cfg: DriverConfig,
        shared: Arc<Shared>,
    ) -> IoThread {
        IoThread {
            port,
            dialect,
            cfg,
            shared,
            store: BTreeMap::new(),
            next_line: 0,
            send_cursor: 0,
            confirmed: -1,
            max_transmitted: -1,
            in_flight: VecDeque::new(),
            rejection_oks: 0,
            rewind_target: None,
            stale_budget: 0,
            last_rx: Instant::now(),
            last_probe: Instant::now(),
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
            shutdown: false,
        }
    }

    fn publish(&self, finished: bool) {
        let mut s = self.shared.lock();
        s.failure = self.failure.clone();
        s.confirmed_line = u32::try_from(self.confirmed).ok();
        s.next_line = self.next_line;
        s.received_lines = self.received_lines;
        s.bytes_received = self.bytes_received;
        s.untransmitted = self.next_line.saturating_sub(self.send_cursor) as usize;
        s.in_flight = self.in_flight.len();
        s.position_reports = self.position_reports;
        if s.last_position != self.last_position {
            s.last_position = self.last_position.clone();
        }
        if s.firmware_info != self.firmware_info {
            s.firmware_info = self.firmware_info.clone();
        }
        if s.capabilities.len() != self.capabilities.len() {
            s.capabilities = self.capabilities.clone();
        }
        s.stats = self.stats.clone();
        s.finished = finished;
        drop(s);
        self.shared.changed.notify_all();
    }

    fn run(&mut self, rx: Receiver<Request>) {
        let mut buf = [0u8; 512];
        loop {
            // 1. Requests from the caller.
            loop {
                match rx.try_recv() {
                    Ok(req) => self.handle_request(req),
                    Err(TryRecvError::Empty) => break,
                    Err(TryRecvError::Disconnected) => {
                        self.shutdown = true;
                        break;
                    }
                }
            }
            if self.shutdown {
                break;
            }
            // 2. Transmit while the window allows.
            if self.failure.is_none() {
                self.transmit();
            }
            // 3. Receive (bounded by the transport's read timeout).
            match self.port.read(&mut buf) {
                Ok(0) => self.fail(DriverError::Disconnected(LinkLoss::EndOfFile)),
                Ok(n) => {
                    self.last_rx = Instant::now();
                    self.bytes_received += n as u64;
                    for &b in &buf[..n] {
                        if b == b'\n' {
                            let line = String::from_utf8_lossy(&self.rx_line).to_string();
                            self.rx_line.clear();
                            self.handle_line(&line);
                        } else if self.rx_line.len() < 1024 {
                            self.rx_line.push(b);
                        }
                    }
                }
                Err(e)
                    if matches!(
                        e.kind(),
                        ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                    ) => {}
                Err(e) => self.fail(DriverError::Disconnected(LinkLoss::Read(Arc::new(e)))),
            }
            // 4. Timers.
            if self.failure.is_none() {
                self.check_timers();
            }
            if self.second_stop_pending && self.in_flight.is_empty() && self.failure.is_none() {
                self.second_stop_pending = false;
                self.write_urgent();
            }
            self.publish(false);
        }
        self.publish(true);
    }

    fn outstanding(&self) -> bool {
        !self.in_flight.is_empty() || self.send_cursor < self.next_line
    }

    /// Starts the silence clock when work begins after an idle period.
    fn begin_work(&mut self) {
        if !self.outstanding() {
            self.last_rx = Instant::now();
            self.last_probe = Instant::now();
        }
    }

    fn handle_request(&mut self, req: Request) {
        match req {
            Request::Lines(lines) => {
                self.received_lines += lines.len() as u64;
                if self.failure.is_some() {
                    return;
                }
                self.begin_work();
                for l in lines {
                    self.store.insert(self.next_line, l);
                    self.next_line += 1;
                }
            }
            Request::ResetLineNumbers => {
                self.begin_work();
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
            Request::QuickStop => self.safe_state(),
            Request::EmergencyStop => {
                let bytes = self.dialect.emergency_stop();
                self.write(bytes.as_bytes());
                self.drop_untransmitted();
                if self.failure.is_none() {
                    self.failure = Some(DriverError::EmergencyStopped);
                }
            }
            Request::Shutdown => self.shutdown = true,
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

    fn safe_state(&mut self) {
        self.begin_work();
        self.drop_untransmitted();
        self.write_urgent();
        self.stats.quick_stops += 1;
        // Lines already in flight may hold moves the firmware queued: stop again after them.
        self.second_stop_pending = true;
    }

    fn write_urgent(&mut self) {
        let bytes = self.dialect.quick_stop();
        if self.write(bytes.as_bytes()) {
            // Marlin also queues the line and acknowledges it in order.
            self.in_flight.push_back(None);
        }
    }

    fn write(&mut self, bytes: &[u8]) -> bool {
        match self.port.write_all(bytes).and_then(|_| self.port.flush()) {
            Ok(()) => true,
            Err(e) => {
                self.fail(DriverError::Disconnected(LinkLoss::Write(Arc::new(e))));
                false
            }
        }
    }

    fn fail(&mut self, err: DriverError) {
        if self.failure.is_some() {
            return;
        }
        self.failure = Some(err);
        // Safe state, best effort (the link may be gone).
        let _ = self
            .port
            .write_all(self.dialect.quick_stop().as_bytes())
            .and_then(|_| self.port.flush());
        self.stats.quick_stops += 1;
        self.drop_untransmitted();
    }

    fn transmit(&mut self) {
        while self.in_flight.len() < self.cfg.window_lines.max(1)
            && self.send_cursor < self.next_line
        {
            let n = self.send_cursor;
            let Some(cmd) = self.store.get(&n).cloned() else {
                self.fail(DriverError::ResendUnavailable {
                    requested: n,
                    oldest: self.store.keys().next().copied(),
                    next: self.next_line,
                });
                return;
            };
            let frame = self.dialect.frame(n, &cmd);
            if !self.write(frame.as_bytes()) {
                return;
            }
            self.in_flight.push_back(Some(n));
            self.max_transmitted = self.max_transmitted.max(i64::from(n));
            self.stats.lines_written += 1;
            self.send_cursor += 1;
        }
    }

    fn check_timers(&mut self) {
        if !self.outstanding() {
            return;
        }
        let silent = self.last_rx.elapsed();
        if silent >= self.cfg.link_timeout {
            self.fail(DriverError::LinkTimeout {
                silent_ms: silent.as_millis() as u64,
                timeout_ms: self.cfg.link_timeout.as_millis() as u64,
            });
            return;
        }
        if silent >= self.cfg.ack_timeout && self.last_probe.elapsed() >= self.cfg.ack_timeout {
            // Lost lines or lost oks: re-send from the oldest unconfirmed line; the firmware
            // rejects duplicates and its Resend tells where it stands.
            self.last_probe = Instant::now();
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
        {
            let mut log = self
                .shared
                .replies
                .lock()
                .unwrap_or_else(|e| e.into_inner());
            if log.lines.len() == REPLY_LOG_LINES {
                log.lines.pop_front();
                log.dropped += 1;
            }
            log.lines.push_back(raw.trim_end_matches('\r').to_owned());
        }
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
                let fatal = msg.contains("halted") || msg.contains("kill") || msg.contains("STOP");
                self.note_error(format!("Error:{msg}"));
                if fatal {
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

    fn handle_resend(&mut self, r: u32) {
        // The ok that follows belongs to the rejected line.
        self.rejection_oks += 1;
        if r > self.next_line {
            self.fail(DriverError::ResendUnavailable {
                requested: r,
                oldest: self.store.keys().next().copied(),
                next: self.next_line,
            });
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
            self.fail(DriverError::ResendUnavailable {
                requested: r,
                oldest: self.store.keys().next().copied(),
                next: self.next_line,
            });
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
