//! End-to-end tests of `hmmarl tracker`: replay -> echo across processes, operator commands
//! reaching a subscriber, and clear errors for bad input.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::Duration;

use tracker_ipc::replay::HEADER;
use tracker_ipc::transport::{OperatorSubscriber, TipPublisher};
use tracker_ipc::values::encode_tip;
use tracker_ipc::{
    CommandKind, Delivery, DevicePoints, IpcSettings, Source, TrackedTip, ipc, now_ns,
};

fn hmmarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hmmarl"))
}

/// An isolated iceoryx2 domain for one test.
struct Domain {
    prefix: String,
    root: tempfile::TempDir,
}

impl Domain {
    fn new(tag: &str) -> Self {
        Self {
            prefix: format!("hmcli{}_{tag}_", std::process::id()),
            root: tempfile::tempdir().unwrap(),
        }
    }

    fn args(&self) -> Vec<String> {
        vec![
            "--prefix".into(),
            self.prefix.clone(),
            "--root".into(),
            self.root.path().display().to_string(),
        ]
    }

    fn settings(&self) -> IpcSettings {
        IpcSettings::isolated(&self.prefix, self.root.path())
    }

    /// Removes the domain's persistent counter and lists anything else left in /dev/shm.
    fn teardown(&self) -> Vec<String> {
        self.settings().remove_domain_segment().unwrap();
        std::fs::read_dir("/dev/shm")
            .unwrap()
            .flatten()
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.starts_with(&self.prefix))
            .collect()
    }
}

impl Drop for Domain {
    /// Best effort, also when a test failed before `teardown`.
    fn drop(&mut self) {
        let _ = self.settings().remove_domain_segment();
    }
}

#[test]
fn replayed_recording_is_echoed_in_order() {
    let domain = Domain::new("replay");
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("track.csv");
    let mut text = format!("# three frames at 25 Hz\n{HEADER}\n");
    text.push_str("0.00,10,20,11,21,12,22,0.9,30,40,,,,,0.5\n");
    text.push_str("0.04,10.5,20.25,11.5,21,,,0.8,30,41,,,,,0.5\n");
    text.push_str("0.08,11,20.5,,,,,0.7,,,,,,,0\n");
    std::fs::write(&csv, text).unwrap();

    let mut echo = hmmarl()
        .args([
            "tracker",
            "echo",
            "--json",
            "--count",
            "3",
            "--duration-s",
            "30",
        ])
        .args(domain.args())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    // Wait until echo is subscribed (it says so on stderr), then replay.
    let mut stderr = BufReader::new(echo.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(line.starts_with("listening on"), "{line}");

    let replay = hmmarl()
        .args(["tracker", "replay"])
        .arg(&csv)
        .args([
            "--source",
            "camera",
            "--image-width-mm",
            "100",
            "--image-height-mm",
            "80",
        ])
        .args(domain.args())
        .output()
        .unwrap();
    assert!(
        replay.status.success(),
        "{}",
        String::from_utf8_lossy(&replay.stderr)
    );
    let out = echo.wait_with_output().unwrap();
    assert!(out.status.success());
    let lines: Vec<serde_json::Value> = String::from_utf8(out.stdout)
        .unwrap()
        .lines()
        .map(|l| serde_json::from_str(l).unwrap())
        .collect();
    assert_eq!(lines.len(), 3);
    for (i, l) in lines.iter().enumerate() {
        assert_eq!(l["sequence"], i as u64);
        assert_eq!(l["source"], "camera");
        assert_eq!(l["image_size_mm"], serde_json::json!([100.0, 80.0]));
        assert_eq!(l["gap"], 0);
    }
    assert_eq!(
        lines[1]["guidewire"]["points_mm"],
        serde_json::json!([[10.5, 20.25], [11.5, 21.0]])
    );
    assert_eq!(lines[2]["catheter"]["points_mm"], serde_json::json!([]));
    // Replay keeps the recording's timing: frames 40 ms apart arrive ~40 ms apart.
    let t0 = lines[0]["capture_time_ns"].as_u64().unwrap();
    let t2 = lines[2]["capture_time_ns"].as_u64().unwrap();
    assert!(t2 - t0 >= 80_000_000, "{}", t2 - t0);
    let mut summary = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut summary).unwrap();
    assert!(
        summary.contains("received 3 rejected 0 missing 0 out-of-order 0 future-stamped 0"),
        "{summary}"
    );
    assert_eq!(domain.teardown(), Vec::<String>::new());
}

#[test]
fn echo_counts_rejections_apart_marks_future_stamps_and_summarises_on_sigint() {
    let domain = Domain::new("echosig");
    let mut echo = hmmarl()
        .args(["tracker", "echo"])
        .args(domain.args())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut stderr = BufReader::new(echo.stderr.take().unwrap());
    let mut line = String::new();
    stderr.read_line(&mut line).unwrap();
    assert!(line.starts_with("listening on"), "{line}");
    let settings = domain.settings();
    let publisher = TipPublisher::<ipc::Service>::new(&settings, &settings.tip_service).unwrap();
    assert!(publisher.wait_for_subscribers(1, Duration::from_secs(10)));
    let sample = |sequence: u64, capture_time_ns: u64| TrackedTip {
        sequence,
        capture_time_ns,
        source: Source::Camera,
        image_size_mm: [100.0, 100.0],
        guidewire: DevicePoints::new(&[[10.0, 20.0]], 0.9).unwrap(),
        catheter: DevicePoints::new(&[], 0.0).unwrap(),
    };
    publisher.publish(&sample(0, now_ns())).unwrap();
    let mut bad = encode_tip(&sample(1, now_ns()));
    bad.reserved = 1;
    publisher.publish_wire(bad).unwrap();
    publisher.publish(&sample(2, now_ns())).unwrap();
    publisher
        .publish(&sample(3, now_ns() + 60_000_000_000))
        .unwrap();
    // 4 is lost: the only missing one.
    publisher.publish(&sample(5, now_ns())).unwrap();
    let mut stdout = BufReader::new(echo.stdout.take().unwrap());
    let mut lines = Vec::new();
    for _ in 0..5 {
        let mut l = String::new();
        stdout.read_line(&mut l).unwrap();
        lines.push(l);
    }
    drop(publisher);
    let text = lines.concat();
    assert!(
        lines[1].contains("#1 rejected: TipSample.reserved (offset 20) must be zero"),
        "{text}"
    );
    assert!(
        !lines[2].contains("gap"),
        "a rejected sample is no gap: {text}"
    );
    assert!(
        lines[3].contains("#3 camera age 0.0 us (stamped in the future)"),
        "{text}"
    );
    assert!(
        !lines[0].contains("future") && !lines[2].contains("future"),
        "{text}"
    );
    assert!(lines[4].contains("(gap 1)"), "{text}");
    // Interrupted like an operator's Ctrl-C: the summary still comes.
    let killed = Command::new("kill")
        .args(["-INT", &echo.id().to_string()])
        .status()
        .unwrap();
    assert!(killed.success());
    let status = echo.wait().unwrap();
    let mut summary = String::new();
    std::io::Read::read_to_string(&mut stderr, &mut summary).unwrap();
    assert!(status.success(), "{summary}");
    assert!(
        summary.contains(
            "received 4 rejected 1 missing 1 out-of-order 0 future-stamped 1 publishers 1"
        ),
        "{summary}"
    );
    assert_eq!(domain.teardown(), Vec::<String>::new());
}

#[test]
fn operator_commands_reach_the_controller() {
    let domain = Domain::new("operator");
    let settings = domain.settings();
    {
        let mut sub = OperatorSubscriber::<ipc::Service>::new(
            &settings,
            &settings.operator_service,
            Duration::from_secs(30),
        )
        .unwrap()
        .acknowledging()
        .unwrap();
        for (i, (arg, kind)) in [
            ("start", CommandKind::Start),
            ("pause", CommandKind::Pause),
            ("resume", CommandKind::Resume),
            ("retract", CommandKind::Retract),
            ("heartbeat", CommandKind::Heartbeat),
            ("abort", CommandKind::Abort),
        ]
        .into_iter()
        .enumerate()
        {
            // The CLI waits for the receipt, so it runs while this "controller" receives.
            let child = hmmarl()
                .args(["tracker", "operator", arg, "--sequence", &i.to_string()])
                .args(domain.args())
                .stderr(Stdio::piped())
                .spawn()
                .unwrap();
            let delivery = sub.wait(Duration::from_secs(10)).unwrap();
            let out = child.wait_with_output().unwrap();
            assert!(
                out.status.success(),
                "{}",
                String::from_utf8_lossy(&out.stderr)
            );
            assert!(String::from_utf8_lossy(&out.stderr).contains("delivered"));
            match delivery {
                Delivery::Sample(r) => {
                    assert_eq!(r.value.kind, kind);
                    assert_eq!(r.value.sequence, i as u64);
                }
                other => panic!("expected {arg}, got {other:?}"),
            }
        }
    }
    assert_eq!(domain.teardown(), Vec::<String>::new());
}

#[test]
fn operator_command_without_a_listener_fails_clearly() {
    let domain = Domain::new("nolistener");
    let out = hmmarl()
        .args(["tracker", "operator", "abort", "--wait-subscriber-s", "0.2"])
        .args(domain.args())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no controller is listening on \"hmmarl/operator/command\""),
        "{stderr}"
    );
    assert_eq!(domain.teardown(), Vec::<String>::new());
}

#[test]
fn malformed_recording_names_file_line_and_column() {
    let domain = Domain::new("badcsv");
    let dir = tempfile::tempdir().unwrap();
    let csv = dir.path().join("bad.csv");
    std::fs::write(&csv, format!("{HEADER}\n0.0,10,oops,,,,,0.9,,,,,,,0\n")).unwrap();
    let out = hmmarl()
        .args(["tracker", "replay"])
        .arg(&csv)
        .args(domain.args())
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("bad.csv"), "{stderr}");
    assert!(
        stderr.contains("line 2, column gw_y0_mm: \"oops\" is not a finite number"),
        "{stderr}"
    );
}

/// A camera 1 px = 0.25 mm, 10 degrees rotated, y flipped, looking at a phantom whose image
/// frame has its origin at the isocentre (pixel (320, 240)).
fn camera_to_image(p: [f64; 2]) -> [f64; 2] {
    let (s, c) = 10f64.to_radians().sin_cos();
    let (u, v) = (p[0] - 320.0, 240.0 - p[1]);
    [0.25 * (c * u - s * v), 0.25 * (s * u + c * v)]
}

fn fiducial_csv(offset_last_mm: f64) -> String {
    let mut csv = String::from(
        "# six fiducials on the phantom plate\ntracker_x,tracker_y,image_x_mm,image_y_mm\n",
    );
    let pts = [
        [40.0, 30.0],
        [600.0, 40.0],
        [610.0, 450.0],
        [30.0, 440.0],
        [320.0, 240.0],
        [200.0, 350.0],
    ];
    for (k, p) in pts.iter().enumerate() {
        let mut m = camera_to_image(*p);
        if k == pts.len() - 1 {
            m[0] += offset_last_mm;
        }
        csv.push_str(&format!("{},{},{},{}\n", p[0], p[1], m[0], m[1]));
    }
    csv
}

/// `hmmarl tracker calibrate POINTS --out OUT [extra...]`.
fn calibrate(
    points: &std::path::Path,
    out: &std::path::Path,
    extra: &[&str],
) -> std::process::Output {
    hmmarl()
        .args([
            "tracker",
            "calibrate",
            points.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ])
        .args(extra)
        .output()
        .unwrap()
}

#[test]
fn calibrate_fits_writes_a_loadable_file_and_refuses_bad_fiducials() {
    let dir = tempfile::tempdir().unwrap();
    let points = dir.path().join("fiducials.csv");
    let out = dir.path().join("calibration.toml");
    std::fs::write(&points, fiducial_csv(0.0)).unwrap();
    let o = calibrate(&points, &out, &["--json"]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let report: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    assert_eq!(report["correspondences"], 6);
    assert!(report["max_mm"].as_f64().unwrap() < 1e-9, "{report}");
    let cal = control::Calibration::load(&out).unwrap();
    // A point that is not a fiducial maps where the camera model says.
    let want = camera_to_image([123.0, 321.0]);
    let got = cal.to_image([123.0, 321.0]).unwrap();
    assert!(
        (got[0] - want[0]).abs() < 1e-9 && (got[1] - want[1]).abs() < 1e-9,
        "{got:?} vs {want:?}"
    );

    // One fiducial 2 mm off: the residual exceeds the 1 mm default, nothing is written.
    let out2 = dir.path().join("bad.toml");
    std::fs::write(&points, fiducial_csv(2.0)).unwrap();
    let o = calibrate(&points, &out2, &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("exceeds --max-residual-mm"), "{err}");
    assert!(!out2.exists());

    // A malformed line is named.
    std::fs::write(
        &points,
        "tracker_x,tracker_y,image_x_mm,image_y_mm\n1,2,3,4\n1,2,x,4\n",
    )
    .unwrap();
    let o = calibrate(&points, &out2, &[]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("fiducials.csv:3: image_x_mm"), "{err}");
}
