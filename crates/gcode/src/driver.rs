//! The serial driver: the caller's control tick only plans moves and hands lines over, never
//! waiting on a reply; a background I/O thread runs the line protocol.
//!
//! The protocol itself (numbering, the window, resends, timeouts, the safe state) is the pure
//! state machine [`HostLink`]; this module is its edge: the thread, the transport and the
//! clock. The thread loops: take the caller's requests, [`HostLink::poll`] with the time, write
//! what the machine wants written, read (the transport bounds the wait), feed the bytes in,
//! write again, and publish the machine's status and the firmware's lines for the caller.
//!
//! # Safe state
//! On `stop()`, on drop, on any link error and on a lost link the driver sends `M410` (quick stop,
//! handled by Marlin's emergency parser ahead of the queue), discards unsent lines, and sends
//! `M410` again once the lines still in flight have been acknowledged (they may contain moves
//! the firmware had already queued). It never sends M18/M84 without `S`: steppers stay energised,
//! so the devices are held in place. `estop()` sends `M112`, which kills the firmware (Marlin then
//! disables the steppers; a reset is needed).

use std::collections::VecDeque;
use std::io::ErrorKind;
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

pub use crate::link::{HostLink, LinkEvent, LinkStats, LinkStatus};
use crate::model::{Axis, DialectKind, RobotModel};
use crate::motion::{MotionError, MotionPlanner, PlannedMove, StepCommand};
use crate::protocol::{Dialect, FirmwareInfo, PositionReport};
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

/// The driver: a motion planner on the caller's side, the transport and a [`HostLink`] on the I/O
/// thread.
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
                .spawn(move || run_io(transport, dialect, &cfg, &shared, &rx))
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

/// The I/O thread: the edge around [`HostLink`]. It alone reads the clock (as the time since it
/// started) and touches the transport.
fn run_io<T: Transport>(
    mut port: T,
    dialect: Box<dyn Dialect>,
    cfg: &DriverConfig,
    shared: &Shared,
    rx: &Receiver<Request>,
) {
    let origin = Instant::now();
    let now = || origin.elapsed();
    let mut link = HostLink::new(dialect, cfg, now());
    let mut buf = [0u8; 512];
    loop {
        // 1. Requests from the caller.
        let mut shutdown = false;
        loop {
            match rx.try_recv() {
                Ok(Request::Lines(lines)) => link.queue_lines(lines, now()),
                Ok(Request::ResetLineNumbers) => link.reset_line_numbers(now()),
                Ok(Request::QuickStop) => link.quick_stop(now()),
                Ok(Request::EmergencyStop) => link.emergency_stop(),
                Ok(Request::Shutdown) | Err(TryRecvError::Disconnected) => {
                    shutdown = true;
                    break;
                }
                Err(TryRecvError::Empty) => break,
            }
        }
        if shutdown {
            // What the last requests asked for (the quick stop of a drop) still goes out.
            write_out(&mut port, &mut link);
            break;
        }
        // 2. Timers and transmission.
        link.poll(now());
        write_out(&mut port, &mut link);
        // 3. Receive (bounded by the transport's read timeout).
        match port.read(&mut buf) {
            Ok(0) => link.transport_lost(LinkLoss::EndOfFile),
            Ok(n) => link.receive(&buf[..n], now()),
            Err(e)
                if matches!(
                    e.kind(),
                    ErrorKind::TimedOut | ErrorKind::WouldBlock | ErrorKind::Interrupted
                ) => {}
            Err(e) => link.transport_lost(LinkLoss::Read(Arc::new(e))),
        }
        // A reply may free the window at once; a failure writes the safe state.
        link.poll(now());
        write_out(&mut port, &mut link);
        publish(shared, &mut link, false);
    }
    publish(shared, &mut link, true);
}

/// Writes what the link wants written; a failed write fails the link (whose safe-state bytes
/// are then tried once more, best effort, on the next call).
fn write_out<T: Transport>(port: &mut T, link: &mut HostLink) {
    if !link.has_output() {
        return;
    }
    let bytes = link.take_output();
    if let Err(e) = port.write_all(&bytes).and_then(|_| port.flush()) {
        let already_failed = link.failure().is_some();
        link.write_failed(e);
        if !already_failed {
            let bytes = link.take_output();
            let _ = port.write_all(&bytes).and_then(|_| port.flush());
        }
    }
}

/// Hands the link's status and the firmware's lines to the caller's side.
fn publish(shared: &Shared, link: &mut HostLink, finished: bool) {
    let events = link.take_events();
    if !events.is_empty() {
        let mut log = shared.replies.lock().unwrap_or_else(|e| e.into_inner());
        for event in events {
            if let LinkEvent::Line(line) = event {
                if log.lines.len() == REPLY_LOG_LINES {
                    log.lines.pop_front();
                    log.dropped += 1;
                }
                log.lines.push_back(line);
            }
        }
    }
    let mut s = shared.lock();
    link.update_status(&mut s);
    s.finished = finished;
    drop(s);
    shared.changed.notify_all();
}
