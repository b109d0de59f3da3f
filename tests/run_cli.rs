//! End-to-end tests of `hmmarl run`, the loop on the robot PC, with nothing but processes and
//! shared memory between the pieces, as on the bench: `hmmarl robot sim-firmware` is the
//! board (on a pty), this test is the tracker (tip samples over iceoryx2), the clinician
//! (operator commands) and a monitor (controller status). Each safe state is checked in the
//! status the controller publishes; the recording replays bit for bit.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicU8, Ordering};
use std::sync::{Arc, mpsc};
use std::time::{Duration, Instant};

use tracker_ipc::transport::{OperatorPublisher, StatusSubscriber, TipPublisher};
use tracker_ipc::values::encode_tip;
use tracker_ipc::{
    CommandKind, ControllerMode, Delivery, DevicePoints, IpcSettings, Operator, Source, Status,
    TrackedTip, ipc, now_ns,
};

const BIN: &str = env!("CARGO_BIN_EXE_hmmarl");

/// A child process killed when the test ends, passed or not.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn sim_firmware(extra: &[&str]) -> (Killed, String) {
    let mut child = Command::new(BIN)
        .args(["robot", "sim-firmware"])
        .args(extra)
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let stdout = child.stdout.take().unwrap();
    let (tx, rx) = mpsc::channel();
    std::thread::spawn(move || {
        let mut line = String::new();
        let _ = BufReader::new(stdout).read_line(&mut line);
        let _ = tx.send(line);
    });
    let child = Killed(child);
    let path = rx.recv_timeout(Duration::from_secs(60)).unwrap();
    (child, path.trim().to_owned())
}

/// An isolated iceoryx2 domain (unique prefix, temporary root).
struct Domain {
    prefix: String,
    root: tempfile::TempDir,
}

impl Domain {
    fn new(tag: &str) -> Self {
        Self {
            prefix: format!("hmrun{}_{tag}_", std::process::id()),
            root: tempfile::Builder::new()
                .prefix("hr")
                .tempdir_in("/tmp")
                .unwrap(),
        }
    }
    fn settings(&self) -> IpcSettings {
        IpcSettings::isolated(&self.prefix, self.root.path())
    }
    fn args(&self) -> Vec<String> {
        vec![
            "--prefix".into(),
            self.prefix.clone(),
            "--root".into(),
            self.root.path().display().to_string(),
        ]
    }
}

impl Drop for Domain {
    fn drop(&mut self) {
        let _ = self.settings().remove_domain_segment();
    }
}

/// The phantom's start: the three tracked points in the virtual camera's pixels, from a
/// noiseless rehearsal's first frame.
fn start_points_px() -> [[f32; 2]; 3] {
    let dir = tempfile::tempdir().unwrap();
    let rec = dir.path().join("start.mcap");
    let out = Command::new(BIN)
        .args(["rehearse", "--link", "memory", "--quiet", "--noise-px", "0"])
        .args(["--max-steps", "0", "--record"])
        .arg(&rec)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let bytes = std::fs::read(&rec).unwrap();
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        if m.channel.topic == "/tick/input" {
            let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
            let p: [[f64; 2]; 3] = serde_json::from_value(v["frame"]["points_px"].clone()).unwrap();
            return p.map(|q| q.map(|x| x as f32));
        }
    }
    panic!("no frame in the rehearsal's recording");
}

/// What the tracker thread sends: 0 nothing, 1 valid frames, 2 one malformed frame then valid.
const SILENT: u8 = 0;
const VALID: u8 = 1;
const ONE_BAD: u8 = 2;

/// A tracker at 7.5 Hz on its own thread, controlled by `mode`.
fn tracker(
    settings: IpcSettings,
    points: [[f32; 2]; 3],
    mode: Arc<AtomicU8>,
) -> std::thread::JoinHandle<()> {
    std::thread::spawn(move || {
        let publisher =
            TipPublisher::<ipc::Service>::new(&settings, &settings.tip_service).unwrap();
        let mut sequence = 0;
        loop {
            std::thread::sleep(Duration::from_micros(133_333));
            let m = mode.load(Ordering::SeqCst);
            if m == 255 {
                return;
            }
            if m == SILENT {
                continue;
            }
            sequence += 1;
            let tip = TrackedTip {
                sequence,
                capture_time_ns: now_ns(),
                source: Source::Camera,
                image_size_mm: [2048.0, 3072.0],
                guidewire: DevicePoints::new(&points, 0.9).unwrap(),
                catheter: DevicePoints::default(),
            };
            let mut wire = encode_tip(&tip);
            if m == ONE_BAD {
                wire.reserved = 7;
                mode.store(VALID, Ordering::SeqCst);
            }
            if publisher.publish_wire(wire).is_err() {
                return;
            }
        }
    })
}

/// Waits until a status satisfies `want` (the newest statuses first drained).
fn await_status(
    statuses: &mut StatusSubscriber<ipc::Service>,
    what: &str,
    timeout: Duration,
    want: impl Fn(&Status) -> bool,
) -> Status {
    let deadline = Instant::now() + timeout;
    let mut last = None;
    while Instant::now() < deadline {
        if let Delivery::Sample(r) = statuses.wait(Duration::from_millis(50)).unwrap() {
            if want(&r.value) {
                return r.value;
            }
            last = Some(r.value);
        }
    }
    panic!("no status {what} within {timeout:?}; last {last:?}");
}

fn send(operator: &OperatorPublisher<ipc::Service>, sequence: u64, kind: CommandKind) {
    let delivered = operator
        .publish_acknowledged(
            &Operator {
                sequence,
                issue_time_ns: now_ns(),
                kind,
                override_velocity: [0.0; 4],
            },
            Duration::from_secs(5),
        )
        .unwrap();
    assert!(delivered, "{kind:?} not acknowledged by the controller");
}

/// The pieces of a bench; dropped in this order (the iceoryx2 ports before their domain).
struct Bench {
    statuses: StatusSubscriber<ipc::Service>,
    operator: OperatorPublisher<ipc::Service>,
    tracker: Option<std::thread::JoinHandle<()>>,
    _board: Killed,
    run: Killed,
    mode: Arc<AtomicU8>,
    record: std::path::PathBuf,
    _dir: tempfile::TempDir,
    _domain: Domain,
}

fn bench(tag: &str, board: &[&str], run_args: &[&str]) -> Bench {
    let points = start_points_px();
    let domain = Domain::new(tag);
    let settings = domain.settings();
    let statuses = StatusSubscriber::<ipc::Service>::new(
        &settings,
        &settings.status_service,
        Duration::from_secs(60),
    )
    .unwrap();
    let operator = OperatorPublisher::<ipc::Service>::new(&settings, &settings.operator_service)
        .unwrap()
        .with_acknowledgements()
        .unwrap();
    let (board, port) = sim_firmware(board);
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("run.mcap");
    let run = Command::new(BIN)
        .args([
            "run",
            "--port",
            &port,
            "--quiet",
            "--max-steps",
            "600",
            "--record",
        ])
        .arg(&record)
        .args(run_args)
        .args(domain.args())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mode = Arc::new(AtomicU8::new(SILENT));
    let tracker = Some(tracker(settings, points, mode.clone()));
    let mut b = Bench {
        statuses,
        operator,
        tracker,
        _board: board,
        run: Killed(run),
        mode,
        record,
        _dir: dir,
        _domain: domain,
    };
    await_status(
        &mut b.statuses,
        "idle (armed)",
        Duration::from_secs(60),
        |s| s.mode == ControllerMode::Idle && s.safe_state,
    );
    b
}

impl Bench {
    /// Waits for the run to end; its success, stdout + stderr, and the recording (in a folder
    /// that lives as long as the returned handle).
    fn finish(mut self) -> (bool, String, std::path::PathBuf, tempfile::TempDir) {
        self.mode.store(255, Ordering::SeqCst);
        if let Some(t) = self.tracker.take() {
            t.join().unwrap();
        }
        let deadline = Instant::now() + Duration::from_secs(30);
        let status = loop {
            if let Some(s) = self.run.0.try_wait().unwrap() {
                break s;
            }
            assert!(Instant::now() < deadline, "hmmarl run did not end");
            std::thread::sleep(Duration::from_millis(20));
        };
        let mut text = String::new();
        use std::io::Read;
        let _ = self.run.0.stdout.take().unwrap().read_to_string(&mut text);
        let _ = self.run.0.stderr.take().unwrap().read_to_string(&mut text);
        let dir = std::mem::replace(&mut self._dir, tempfile::tempdir().unwrap());
        (status.success(), text, self.record.clone(), dir)
    }
}

/// `hmmarl replay` re-runs the recording bit for bit.
fn assert_replays(record: &std::path::Path) {
    let out = Command::new(BIN)
        .arg("replay")
        .arg(record)
        .output()
        .unwrap();
    let text =
        String::from_utf8_lossy(&out.stdout).to_string() + &String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("every output identical"), "{text}");
}

/// Start, tracker loss and return, a malformed sample, pause and resume, abort: each shows in
/// the published status as its state; the run ends cleanly and replays bit for bit.
#[test]
fn the_operator_and_the_tracker_drive_the_safe_states_of_a_run() {
    let mut b = bench("ops", &[], &[]);
    b.mode.store(VALID, Ordering::SeqCst);
    send(&b.operator, 1, CommandKind::Start);
    let s = await_status(&mut b.statuses, "navigating", Duration::from_secs(5), |s| {
        s.mode == ControllerMode::Navigating && !s.safe_state
    });
    assert_ne!(s.active_agent, tracker_ipc::ActiveAgent::None);
    assert!(s.last_action.iter().any(|v| *v != 0.0), "{s:?}");

    // The tracker goes silent: the devices are held (200 ms staleness + one period), the run
    // stays autonomous and moves again when frames return.
    b.mode.store(SILENT, Ordering::SeqCst);
    let t0 = Instant::now();
    let s = await_status(
        &mut b.statuses,
        "held (tracker)",
        Duration::from_secs(2),
        |s| s.safe_state,
    );
    // Stale after 200 ms, held at the next tick; generous for a loaded CI machine.
    assert!(
        t0.elapsed() < Duration::from_millis(1500),
        "{:?}",
        t0.elapsed()
    );
    assert_eq!(s.mode, ControllerMode::Navigating);
    assert_eq!(s.last_action, [0.0; 4]);
    b.mode.store(ONE_BAD, Ordering::SeqCst);
    await_status(
        &mut b.statuses,
        "moving again",
        Duration::from_secs(3),
        |s| !s.safe_state,
    );

    send(&b.operator, 2, CommandKind::Pause);
    await_status(&mut b.statuses, "paused", Duration::from_secs(2), |s| {
        s.mode == ControllerMode::Paused && s.safe_state && s.last_action == [0.0; 4]
    });
    send(&b.operator, 3, CommandKind::Resume);
    await_status(&mut b.statuses, "resumed", Duration::from_secs(2), |s| {
        s.mode == ControllerMode::Navigating && !s.safe_state
    });
    send(&b.operator, 4, CommandKind::Abort);
    await_status(&mut b.statuses, "aborted", Duration::from_secs(2), |s| {
        s.mode == ControllerMode::Aborted && s.safe_state
    });
    let (ok, text, record, _dir) = b.finish();
    assert!(ok, "{text}");
    assert!(text.contains("controller Done(Aborted)"), "{text}");
    assert!(text.contains("tip samples rejected 1"), "{text}");

    assert_replays(&record);
}

/// The board vanishes mid-run (its process is killed): the run faults, quick-stops and exits
/// with an error naming the board; the status says aborted, safe state; the recording is
/// complete.
#[test]
fn a_lost_board_faults_the_run_into_its_safe_state() {
    let mut b = bench("board", &[], &[]);
    b.mode.store(VALID, Ordering::SeqCst);
    send(&b.operator, 1, CommandKind::Start);
    await_status(&mut b.statuses, "navigating", Duration::from_secs(5), |s| {
        s.mode == ControllerMode::Navigating && !s.safe_state
    });
    let _ = b._board.0.kill();
    let _ = b._board.0.wait();
    let t0 = Instant::now();
    await_status(&mut b.statuses, "faulted", Duration::from_secs(3), |s| {
        s.mode == ControllerMode::Aborted && s.safe_state
    });
    assert!(t0.elapsed() < Duration::from_secs(2), "{:?}", t0.elapsed());
    let (ok, text, record, _dir) = b.finish();
    assert!(!ok, "{text}");
    assert!(text.contains("fault: board"), "{text}");
    assert_replays(&record);
}

/// The robot model on the PC puts the catheter carriage's zero 80 mm nearer than the real
/// robot's (a mis-measured model file): by the model, the carriages stand 45 mm inside their
/// minimum gap, and no speeds restore it within a tick, so the safety filter has no feasible
/// command. The devices are held (status: navigating, safe state, zero speeds) for as long as
/// that lasts, without a fault; the recording names the infeasible constraint.
#[test]
fn an_infeasible_safety_filter_holds_the_devices_and_says_why() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("robot.toml");
    let text = gcode::model::STUDY_ROBOT_TOML
        .replace("screw_origin_mm = 100.0", "screw_origin_mm = 20.0")
        .replace("min_carriage_gap_mm = 40.0", "min_carriage_gap_mm = 15.0");
    assert_ne!(text, gcode::model::STUDY_ROBOT_TOML);
    std::fs::write(&model, text).unwrap();
    // The board (study robot): gap 100 + 0 - 50 = 50 mm; by the model 20 + 0 - 50 = -30 mm.
    let mut b = bench(
        "gap",
        &["--wire-mm", "50"],
        &["--robot", model.to_str().unwrap()],
    );
    b.mode.store(VALID, Ordering::SeqCst);
    send(&b.operator, 1, CommandKind::Start);
    for _ in 0..4 {
        let s = await_status(&mut b.statuses, "navigating", Duration::from_secs(5), |s| {
            s.mode == ControllerMode::Navigating
        });
        assert!(s.safe_state && s.last_action == [0.0; 4], "{s:?}");
    }
    send(&b.operator, 2, CommandKind::Abort);
    let (ok, text, record, _dir) = b.finish();
    assert!(ok, "{text}");
    let infeasible: u32 = text
        .split("infeasible ")
        .nth(1)
        .and_then(|t| t.split(',').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{text}"));
    assert!(infeasible >= 4, "{text}");
    let bytes = std::fs::read(&record).unwrap();
    let mut held = 0;
    let mut sent = 0;
    for m in mcap::MessageStream::new(&bytes).unwrap() {
        let m = m.unwrap();
        let v: serde_json::Value = serde_json::from_slice(&m.data).unwrap();
        match m.channel.topic.as_str() {
            "/tick/output" => {
                let c = v["commanded"].as_str().unwrap();
                if c.starts_with("Hold(Infeasible(Gap") {
                    held += 1;
                    assert_eq!(v["state"], "Running(0)");
                }
            }
            "/gcode/sent" => sent += 1,
            _ => {}
        }
    }
    assert_eq!(held, infeasible);
    assert_eq!(
        sent, 0,
        "nothing moves while the filter has no feasible command"
    );
}

/// The dead-man switch (`--heartbeat-ms 400`): a start without a heartbeat is refused; with
/// heartbeats the agents drive; when they stop, the run pauses (safe state) within the timeout
/// and a tick; heartbeats and a resume give autonomy back.
#[test]
fn a_released_dead_man_switch_pauses_the_run() {
    let mut b = bench("deadman", &[], &["--heartbeat-ms", "400"]);
    b.mode.store(VALID, Ordering::SeqCst);
    send(&b.operator, 1, CommandKind::Start);
    // Refused: still armed (idle) a few ticks later.
    std::thread::sleep(Duration::from_millis(400));
    let s = await_status(&mut b.statuses, "idle", Duration::from_secs(2), |_| true);
    assert_eq!(s.mode, ControllerMode::Idle, "{s:?}");
    send(&b.operator, 2, CommandKind::Heartbeat);
    send(&b.operator, 3, CommandKind::Start);
    await_status(&mut b.statuses, "navigating", Duration::from_secs(2), |s| {
        s.mode == ControllerMode::Navigating && !s.safe_state
    });
    let t0 = Instant::now();
    let s = await_status(
        &mut b.statuses,
        "paused (dead man)",
        Duration::from_secs(3),
        |s| s.mode == ControllerMode::Paused,
    );
    assert!(s.safe_state && s.last_action == [0.0; 4], "{s:?}");
    let waited = t0.elapsed();
    assert!(waited < Duration::from_millis(1500), "{waited:?}");
    send(&b.operator, 4, CommandKind::Heartbeat);
    send(&b.operator, 5, CommandKind::Resume);
    await_status(&mut b.statuses, "resumed", Duration::from_secs(2), |s| {
        s.mode == ControllerMode::Navigating && !s.safe_state
    });
    send(&b.operator, 6, CommandKind::Abort);
    let (ok, text, record, _dir) = b.finish();
    assert!(ok, "{text}");
    assert_replays(&record);
}
