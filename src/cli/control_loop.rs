//! One control period of a robot run (`hmmarl run`) or a rehearsal (`hmmarl rehearse`): the
//! board's health -> the controller's tick -> the device command to the driver -> the
//! recording. Both commands call [`ControlLoop::period`]; they differ only in where frames and
//! operator commands come from (a tracker and a clinician over iceoryx2, or the bench) and in
//! what else they record (the rehearsal adds the 3-D truth).
//!
//! Also here: the iceoryx2 side of the loop ([`IpcInputs`]: tip samples -> frames, operator
//! commands -> autonomy commands; [`status_of`]: the controller status a monitor reads).

use std::path::PathBuf;
use std::time::{Duration, Instant};

use anyhow::Context;
use control::{
    Command, Commanded, Controller, Event, Fault, HoldCause, State, TickInput, TickOutput,
    TrackedFrame,
};
use gcode::{Driver, DriverError, StepCommand};
use nav_env::{CArmProjection, Mode};
use serde_json::{Value, json};
use tracker_ipc::transport::{OperatorSubscriber, StatusPublisher, TipSubscriber};
use tracker_ipc::{
    CommandKind, ControllerMode, Delivery, IpcSettings, Operator, Received, Status, TrackedTip, ipc,
};
use tsm::{Agent, Projection};

use super::latency::Latencies;
use super::record::{ERROR, Recorder, WARNING};

/// `hm` or `sa`, as `--mode` and a recording's `/config` spell the agents' organisation.
pub fn parse_mode(s: &str) -> Option<Mode> {
    match s {
        "hm" => Some(Mode::Hm),
        "sa" => Some(Mode::Sa),
        _ => None,
    }
}

/// The robot model of `--robot FILE`, or the built-in study robot.
pub fn load_robot(path: Option<&std::path::Path>) -> anyhow::Result<gcode::RobotModel> {
    Ok(match path {
        Some(p) => gcode::RobotModel::load(p)?,
        None => gcode::RobotModel::study_robot(),
    })
}

/// The controller of a run or a rehearsal: the C-arm's projection, boxed agents.
pub type LoopController = Controller<CArmProjection, Box<dyn Agent>>;

/// Board silence on the robot: lines in flight and no `ok` for two control periods and at
/// least this long (a Marlin board acks a buffered line within milliseconds; 250 ms is about
/// two periods of the study's 7.5 Hz clock).
pub const SILENCE_FLOOR: Duration = Duration::from_millis(250);

/// The same for a rehearsal: its simulated board is a thread of this machine, which on a busy
/// machine may wait for a core for hundreds of milliseconds (measured: an accelerated
/// rehearsal beside two compilers faulted after 250 ms); that is scheduling, not a silent board.
pub const REHEARSAL_SILENCE_FLOOR: Duration = Duration::from_secs(1);

/// What the loop counted.
#[derive(Debug, Clone, Default)]
pub struct LoopStats {
    /// Control periods run.
    pub ticks: u32,
    /// Ticks per hold cause: tracker, no action, infeasible, autonomy, bad action.
    pub holds: [u32; 5],
    /// Ticks the driver refused (queue full).
    pub queue_full: u32,
    /// Agent ticks whose wire advance the stall guard held (control README, "Stall guard").
    pub stall_held: u32,
    /// Controller tick latency of every tick.
    pub latencies: Latencies,
    /// The period at which the controller left `Running` after having run.
    pub left_running_at: Option<u64>,
    /// The period at which M410 was sent.
    pub quick_stop_at: Option<u64>,
    /// Replies of the board dropped from the recording because they came faster than the
    /// loop took them (see `gcode::REPLY_LOG_LINES`).
    pub replies_dropped: u64,
}

/// The controller, the driver and the recording of one run.
pub struct ControlLoop {
    /// The control pipeline.
    pub controller: LoopController,
    /// The board.
    pub driver: Driver,
    /// The recording, when one is written.
    pub recorder: Option<Recorder>,
    /// Counters.
    pub stats: LoopStats,
    dt_s: f64,
    period: Duration,
    silence_floor: Duration,
    last_oks: u64,
    last_ok_time: Instant,
    was_running: bool,
}

/// What one period did, beside the tick's output.
pub struct Period {
    /// The tick's output.
    pub out: TickOutput,
    /// The run is over (done, or quick-stopped).
    pub done: bool,
}

impl ControlLoop {
    /// Joins the pieces; `dt_s` is the control period of the loop's clock, `period` its wall
    /// time (shorter on an accelerated rehearsal clock); the board is silent after two periods
    /// and at least `silence_floor` of wall time without an `ok`.
    pub fn new(
        controller: LoopController,
        driver: Driver,
        recorder: Option<Recorder>,
        dt_s: f64,
        period: Duration,
        silence_floor: Duration,
    ) -> Self {
        Self {
            silence_floor,
            controller,
            driver,
            recorder,
            stats: LoopStats::default(),
            dt_s,
            period,
            last_oks: 0,
            last_ok_time: Instant::now(),
            was_running: false,
        }
    }

    /// The board's health before anything is sent this period: a failed link, or lines in
    /// flight and no `ok` for too long.
    fn board_events(&mut self) -> Vec<Event> {
        let status = self.driver.status();
        if status.stats.oks != self.last_oks || status.in_flight == 0 {
            (self.last_oks, self.last_ok_time) = (status.stats.oks, Instant::now());
        }
        if let Some(f) = &status.failure {
            vec![Event::Fault(match f {
                DriverError::Disconnected(_) => Fault::BoardDisconnected,
                DriverError::LinkTimeout { .. } => Fault::BoardSilent,
                _ => Fault::BoardError,
            })]
        } else if self.last_ok_time.elapsed() > (2 * self.period).max(self.silence_floor) {
            vec![Event::Fault(Fault::BoardSilent)]
        } else {
            Vec::new()
        }
    }

    /// One control period at loop time `now_ns`: the board's health, the tick on `frame` and
    /// `commands`, the command to the board (G1, or M410 once on a quick stop), the recording
    /// (`nan_injected` is recorded for the replay of a rehearsal's fault injection).
    pub fn period(
        &mut self,
        k: u64,
        now_ns: u64,
        frame: Option<&TrackedFrame>,
        commands: &[Command],
        nan_injected: bool,
    ) -> anyhow::Result<Period> {
        let events = self.board_events();
        for &e in &events {
            self.controller.event(e);
        }
        let input = TickInput {
            now_ns,
            frame,
            commands,
            position: self.driver.commanded_units(),
            dt_s: self.dt_s,
        };
        let t0 = Instant::now();
        let out = self.controller.tick(&input);
        self.stats.latencies.record(t0.elapsed());
        self.stats.ticks += 1;
        let running = matches!(out.state, State::Running(_));
        if self.was_running && !running && self.stats.left_running_at.is_none() {
            self.stats.left_running_at = Some(k);
        }
        self.was_running |= running;
        let mut after = Vec::new();
        let mut sent_lines = Vec::new();
        let mut quick_stop_now = false;
        match &out.command.commanded {
            Commanded::QuickStop => {
                if self.stats.quick_stop_at.is_none() {
                    // A dead link cannot take it; the board's own state is then what it is.
                    let _ = self.driver.stop();
                    self.stats.quick_stop_at = Some(k);
                    quick_stop_now = true;
                }
                if out.state == State::Stopping {
                    self.controller.event(Event::Stopped);
                    after.push(Event::Stopped);
                }
            }
            Commanded::Hold(cause) => {
                let i = match cause {
                    HoldCause::Tracker(_) => 0,
                    HoldCause::NoAction => 1,
                    HoldCause::Infeasible(_) => 2,
                    HoldCause::Autonomy => 3,
                    HoldCause::BadAction(_) => 4,
                };
                self.stats.holds[i] += 1;
            }
            Commanded::Agent(_) | Commanded::Retract(_) => {
                if matches!(out.command.commanded, Commanded::Agent(_))
                    && matches!(out.stall, control::Stall::Stalled { .. })
                {
                    self.stats.stall_held += 1;
                }
                match self.driver.step(&StepCommand {
                    velocity: out.command.speeds,
                    duration_s: self.dt_s,
                    settle: false,
                }) {
                    Ok(mv) => sent_lines.extend(mv.g1.iter().chain(&mv.settle).cloned()),
                    Err(DriverError::QueueFull(_)) => self.stats.queue_full += 1,
                    // The next period's health check faults the run and quick-stops.
                    Err(_) => {}
                }
            }
        }
        if let Some(r) = self.recorder.as_mut() {
            for line in &sent_lines {
                r.write("/gcode/sent", now_ns, &json!({ "line": line }))?;
            }
            let (replies, dropped) = self.driver.take_replies();
            self.stats.replies_dropped += dropped;
            for line in &replies {
                r.write("/gcode/reply", now_ns, &json!({ "line": line }))?;
            }
            if dropped > 0 {
                r.log(
                    now_ns,
                    WARNING,
                    &format!("{dropped} board replies were not recorded (too many at once)"),
                )?;
            }
            r.write(
                "/tick/input",
                now_ns,
                &input_json(&input, nan_injected, &events, &after),
            )?;
            r.write("/tick/output", now_ns, &output_json(&out))?;
            if let Some(f) = frame {
                r.write(
                    "/camera/annotations",
                    now_ns,
                    &annotations_json(f, out.perceived.is_some(), now_ns),
                )?;
            }
            if quick_stop_now {
                r.log(
                    now_ns,
                    WARNING,
                    &format!("quick stop (M410) in state {:?}", out.state),
                )?;
            }
            if let Some(e) = &out.error {
                r.log(now_ns, ERROR, &format!("{e:?}"))?;
            }
            for e in &events {
                r.log(now_ns, ERROR, &format!("{e:?}"))?;
            }
        }
        let done =
            matches!(self.controller.state(), State::Done(_)) || self.stats.quick_stop_at.is_some();
        Ok(Period { out, done })
    }

    /// Ends the current chunk of the recording (after the caller added its own messages).
    pub fn flush(&mut self) -> anyhow::Result<()> {
        match self.recorder.as_mut() {
            Some(r) => r.flush(),
            None => Ok(()),
        }
    }

    /// Finishes the recording with a last log line; returns its path.
    pub fn finish_recording(
        &mut self,
        end_ns: u64,
        message: &str,
    ) -> anyhow::Result<Option<PathBuf>> {
        match self.recorder.take() {
            Some(mut r) => {
                r.log(end_ns, super::record::INFO, message)?;
                Ok(Some(r.finish()?))
            }
            None => Ok(None),
        }
    }
}

/// A tick's inputs: everything the controller was given (the replay feeds exactly these).
pub fn input_json(input: &TickInput<'_>, nan: bool, before: &[Event], after: &[Event]) -> Value {
    json!({
        "now_ns": input.now_ns,
        "frame": input.frame.map(|f| json!({
            "capture_time_ns": f.capture_time_ns,
            "sequence": f.sequence,
            "new_publisher": f.new_publisher,
            "valid": f.valid,
            "points_px": f.points_px,
        })),
        "commands": input.commands.iter().map(|c| format!("{c:?}")).collect::<Vec<_>>(),
        "position": input.position,
        "dt_s": input.dt_s,
        "nan_injected": nan,
        "events_before": before.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>(),
        "events_after": after.iter().map(|e| format!("{e:?}")).collect::<Vec<_>>(),
    })
}

/// A tick's outputs (floats as shortest round-trip decimals: equal text, equal bits).
pub fn output_json(out: &TickOutput) -> Value {
    json!({
        "state": format!("{:?}", out.state),
        "gate": format!("{:?}", out.gate),
        "speeds": out.command.speeds,
        "commanded": format!("{:?}", out.command.commanded),
        "action": out.action.map(|a| a.map(|x| format!("{x:?}"))),
        "observation": out.perceived.as_ref().map(|p| p.observation.to_vec()),
        "decision": out.perceived.as_ref().map(|p| &p.decision),
        "localisation": out.perceived.as_ref().map(|p| p.localisation),
        "image_points": out.image_points,
        "error": out.error.as_ref().map(|e| format!("{e:?}")),
        "rejected": out.rejected.iter().map(|r| format!("{r:?}")).collect::<Vec<_>>(),
    })
}

/// The tracked points of a frame as Foxglove image annotations (tracker pixels): the tip as a
/// circle, the three points as a line strip; green when the agent acted on them, amber
/// otherwise (held, invalid).
fn annotations_json(f: &TrackedFrame, acted: bool, now_ns: u64) -> Value {
    let t = Recorder::time(now_ns);
    let color = if acted && f.valid {
        json!({"r": 0.1, "g": 0.9, "b": 0.2, "a": 1.0})
    } else {
        json!({"r": 1.0, "g": 0.7, "b": 0.0, "a": 1.0})
    };
    let points: Vec<Value> = f
        .points_px
        .iter()
        .map(|p| json!({"x": p[0], "y": p[1]}))
        .collect();
    json!({
        "circles": [{
            "timestamp": t, "position": points[0], "diameter": 12.0, "thickness": 2.0,
            "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0}, "outline_color": color,
        }],
        "points": [{
            "timestamp": t, "type": 3, "points": points, "outline_color": color,
            "outline_colors": [], "fill_color": {"r": 0.0, "g": 0.0, "b": 0.0, "a": 0.0},
            "thickness": 2.0,
        }],
        "texts": [],
    })
}

/// The loop's iceoryx2 inputs and output: tip samples from the tracker, operator commands from
/// the clinician (acknowledged, so `hmmarl tracker operator` knows they arrived), the status.
pub struct IpcInputs {
    tips: TipSubscriber<ipc::Service>,
    operator: OperatorSubscriber<ipc::Service>,
    status: StatusPublisher<ipc::Service>,
    status_sequence: u64,
    /// Tip samples rejected as malformed (each named in the recording's log).
    pub rejected: u64,
    /// The last frame's age on receipt, ns (for the status).
    pub last_age_ns: u64,
}

/// A frame or a rejection from the tracker, or nothing.
pub enum Tracked {
    /// A valid sample.
    Frame(TrackedFrame),
    /// A malformed sample (dropped; the gate goes stale without valid frames).
    Rejected(String),
    /// Nothing arrived.
    Nothing,
}

impl IpcInputs {
    /// Opens the three services of `settings`.
    pub fn open(settings: &IpcSettings) -> anyhow::Result<Self> {
        // The controller's tracker gate decides staleness on the loop's clock; the
        // subscriber's own limit only shapes its waits.
        let stale = Duration::from_millis(200);
        let tips = TipSubscriber::<ipc::Service>::new(settings, &settings.tip_service, stale)
            .with_context(|| format!("subscribing to {:?}", settings.tip_service))?;
        let operator = OperatorSubscriber::<ipc::Service>::new(
            settings,
            &settings.operator_service,
            Duration::from_secs(3600),
        )
        .and_then(|s| s.acknowledging())
        .with_context(|| format!("subscribing to {:?}", settings.operator_service))?;
        let status = StatusPublisher::<ipc::Service>::new(settings, &settings.status_service)
            .with_context(|| format!("publishing on {:?}", settings.status_service))?;
        Ok(Self {
            tips,
            operator,
            status,
            status_sequence: 0,
            rejected: 0,
            last_age_ns: 0,
        })
    }

    /// Waits up to `timeout` for the next tip sample.
    pub fn wait_frame(&mut self, timeout: Duration) -> anyhow::Result<Tracked> {
        Ok(match self.tips.wait(timeout)? {
            Delivery::Sample(r) => Tracked::Frame(self.frame_of(&r)),
            Delivery::Rejected { sequence, reason } => {
                self.rejected += 1;
                Tracked::Rejected(format!("tip sample {sequence} rejected: {reason}"))
            }
            Delivery::Stale { .. } | Delivery::Timeout => Tracked::Nothing,
        })
    }

    fn frame_of(&mut self, r: &Received<TrackedTip>) -> TrackedFrame {
        self.last_age_ns = u64::try_from(r.info.age.as_nanos()).unwrap_or(u64::MAX);
        frame_of(r)
    }

    /// Every operator command waiting, in order, as autonomy commands; the log lines of those
    /// refused here (malformed, or a manual override, which this loop does not drive: it
    /// pauses instead).
    pub fn commands(&mut self) -> anyhow::Result<(Vec<Command>, Vec<String>)> {
        let (mut out, mut notes) = (Vec::new(), Vec::new());
        while let Some(d) = self.operator.try_receive()? {
            match d {
                Delivery::Sample(r) => {
                    let (c, note) = command_of(&r.value);
                    out.push(c);
                    notes.extend(note);
                }
                Delivery::Rejected { sequence, reason } => {
                    notes.push(format!("operator command {sequence} rejected: {reason}"));
                }
                Delivery::Stale { .. } | Delivery::Timeout => break,
            }
        }
        Ok((out, notes))
    }

    /// Publishes the status of a tick.
    pub fn publish_status(
        &mut self,
        out: &TickOutput,
        now_ns: u64,
        projection: &CArmProjection,
        mode: Mode,
    ) -> anyhow::Result<Status> {
        self.status_sequence += 1;
        let status = status_of(
            out,
            self.status_sequence,
            now_ns,
            self.last_age_ns,
            projection,
            mode,
        );
        self.status.publish(&status)?;
        Ok(status)
    }
}

/// The controller's frame of a tip sample: the guidewire's tip, 2 mm and 4 mm points in tracker
/// coordinates (the numbers the tracker publishes; the calibration maps them to the image
/// plane); valid only when the tracker saw all three.
pub fn frame_of(r: &Received<TrackedTip>) -> TrackedFrame {
    let pts = r.value.guidewire.points_mm();
    // Unseen points stay 0 (the frame is invalid then; NaN would not survive the recording).
    let mut points_px = [[0.0; 2]; 3];
    for (o, p) in points_px.iter_mut().zip(pts) {
        *o = [f64::from(p[0]), f64::from(p[1])];
    }
    TrackedFrame {
        capture_time_ns: r.value.capture_time_ns,
        sequence: r.value.sequence,
        new_publisher: r.info.new_publisher,
        valid: pts.len() == 3,
        points_px,
    }
}

/// The autonomy command of an operator command, and a note when it is not what was asked.
pub fn command_of(op: &Operator) -> (Command, Option<String>) {
    match op.kind {
        CommandKind::Start => (Command::Start, None),
        CommandKind::Pause => (Command::Pause, None),
        CommandKind::Resume => (Command::Resume, None),
        CommandKind::Retract => (Command::Retract, None),
        CommandKind::Abort => (Command::Abort, None),
        CommandKind::Heartbeat => (Command::Heartbeat, None),
        CommandKind::ManualOverride => (
            Command::Pause,
            Some(format!(
                "operator command {}: manual override is not driven by this loop; paused instead \
                 (drive the robot with `hmmarl robot jog`)",
                op.sequence
            )),
        ),
    }
}

/// The controller status of a tick (tracker-ipc's `ControllerStatus`); the target in image mm
/// through `projection`, the agent by sub-task (`Mode::Sa`: none named).
pub fn status_of(
    out: &TickOutput,
    sequence: u64,
    now_ns: u64,
    sample_age_ns: u64,
    projection: &CArmProjection,
    mode: Mode,
) -> Status {
    use tracker_ipc::ActiveAgent;
    let mode_of = match out.state {
        State::Idle | State::Armed(_) => ControllerMode::Idle,
        State::Running(_) | State::Retracting(_) => ControllerMode::Navigating,
        State::Paused(..) => ControllerMode::Paused,
        State::Done(control::Ending::Reached) => ControllerMode::Finished,
        _ => ControllerMode::Aborted,
    };
    let (agent, stage, target) = match &out.perceived {
        Some(p) => {
            let t = projection.project(&p.decision.target.point_mm);
            // HM mode's plan lists the five agents in the study's order (nav-env's
            // `SubTask::ALL`, which `ActiveAgent::SUB_TASKS` mirrors: a test holds it); a
            // single agent has no sub-task.
            let agent = match mode {
                Mode::Hm => {
                    ActiveAgent::from_sub_task_index(p.decision.agent).unwrap_or(ActiveAgent::None)
                }
                Mode::Sa => ActiveAgent::None,
            };
            let t = [t[0] as f32, t[1] as f32];
            let t = if t.iter().all(|v| v.is_finite()) {
                t
            } else {
                [0.0; 2]
            };
            (agent, p.decision.stage as u32, t)
        }
        None => (ActiveAgent::None, 0, [0.0; 2]),
    };
    let speeds = out
        .command
        .speeds
        .map(|v| if v.is_finite() { v as f32 } else { 0.0 });
    Status {
        sequence,
        step_time_ns: now_ns.max(1),
        active_agent: agent,
        sub_task_index: stage,
        mode: mode_of,
        intermediate_target_mm: target,
        last_action: speeds,
        sample_age_ns,
        safe_state: !matches!(
            out.command.commanded,
            Commanded::Agent(_) | Commanded::Retract(_)
        ),
    }
}

/// The live status line's view of a tick: the active agent and the image-plane distance from
/// the tracked tip to the agent's target, mm (when the agent acted).
pub fn live_view(out: &TickOutput, projection: &CArmProjection, mode: Mode) -> (String, String) {
    let s = status_of(out, 0, 1, 0, projection, mode);
    let agent = match (&out.perceived, s.active_agent) {
        (None, _) => "-".to_owned(),
        (Some(_), tracker_ipc::ActiveAgent::None) => "SA".to_owned(),
        (Some(_), a) => format!("{a:?}"),
    };
    let distance = match (&out.perceived, out.image_points) {
        (Some(_), Some(p)) => {
            let t = s.intermediate_target_mm;
            let d = (p[0][0] - f64::from(t[0])).hypot(p[0][1] - f64::from(t[1]));
            format!("{d:6.1} mm")
        }
        _ => "     - mm".to_owned(),
    };
    (agent, distance)
}

/// A status as the recording's JSON.
pub fn status_json(s: &Status) -> Value {
    json!({
        "sequence": s.sequence,
        "active_agent": format!("{:?}", s.active_agent),
        "sub_task_index": s.sub_task_index,
        "mode": format!("{:?}", s.mode),
        "intermediate_target_mm": s.intermediate_target_mm,
        "last_action": s.last_action,
        "sample_age_ns": s.sample_age_ns,
        "safe_state": s.safe_state,
    })
}

#[cfg(test)]
mod tests {
    use nav_env::SubTask;
    use tracker_ipc::ActiveAgent;

    /// The status names the agent the TSM picked: its 0-based index in HM mode's plan (nav-env's
    /// order) maps to the wire agent of the same name, and back.
    #[test]
    fn sub_task_indices_name_the_same_agents_on_the_wire() {
        assert_eq!(SubTask::ALL.len(), ActiveAgent::SUB_TASKS.len());
        for (i, sub) in SubTask::ALL.iter().enumerate() {
            let wire = ActiveAgent::from_sub_task_index(i).expect("five agents");
            assert_eq!(format!("{sub:?}"), format!("{wire:?}"), "index {i}");
            assert_eq!(wire.sub_task_index(), Some(i));
        }
        assert_eq!(ActiveAgent::from_sub_task_index(SubTask::ALL.len()), None);
        assert_eq!(ActiveAgent::None.sub_task_index(), None);
    }
}
