//! End-to-end tests of `hmmarl robot`: start `robot sim-firmware`, read the pty path it prints,
//! run `robot check` and `robot jog` against it, kill it.

use std::io::{BufRead, BufReader};
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::Duration;

const BIN: &str = env!("CARGO_BIN_EXE_hmmarl");

/// Kills the simulated board even when an assertion fails.
struct SimFirmware {
    child: Child,
    path: String,
}

impl SimFirmware {
    fn start(extra: &[&str]) -> SimFirmware {
        let mut child = Command::new(BIN)
            .args(["robot", "sim-firmware", "--speedup", "20"])
            .args(extra)
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .expect("spawn hmmarl robot sim-firmware");
        let stdout = child.stdout.take().expect("stdout");
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut line = String::new();
            let _ = BufReader::new(stdout).read_line(&mut line);
            let _ = tx.send(line);
        });
        let path = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(line) => line.trim().to_string(),
            Err(_) => {
                let _ = child.kill();
                panic!("sim-firmware printed no device path");
            }
        };
        assert!(path.starts_with("/dev/"), "unexpected path `{path}`");
        SimFirmware { child, path }
    }
}

impl Drop for SimFirmware {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

fn hmmarl(args: &[&str]) -> (bool, String, String) {
    let out = Command::new(BIN).args(args).output().expect("run hmmarl");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn check_and_jog_against_sim_firmware() {
    let sim = SimFirmware::start(&["--wire-mm", "100", "--catheter-mm", "150"]);
    let (ok, out, err) = hmmarl(&["robot", "check", "--port", &sim.path]);
    assert!(ok, "check failed: {err}");
    assert!(out.contains("firmware: Marlin"), "{out}");
    assert!(out.contains("EMERGENCY_PARSER=1"), "{out}");
    assert!(out.contains("wire-translation"), "{out}");
    assert!(out.contains("160000 steps"), "wire at 100 mm: {out}");
    assert!(out.contains("carriage gap: 150.000 mm"), "{out}");

    let (ok, out, err) = hmmarl(&[
        "robot",
        "jog",
        "--port",
        &sim.path,
        "--axis",
        "wire-translation",
        "--mm",
        "5",
        "--speed",
        "20",
    ]);
    assert!(ok, "jog failed: {err}");
    assert!(
        out.contains("jogged wire-translation by 5.0000 mm"),
        "{out}"
    );
    assert!(out.contains("168000 steps"), "{out}");

    // The board kept its state for the next client.
    let (ok, out, _) = hmmarl(&["robot", "check", "--port", &sim.path]);
    assert!(ok);
    assert!(out.contains("168000 steps"), "{out}");

    // A jog that would cross the carriage gap is refused before anything moves, naming the
    // gap and how far the axis can go (gap 145 mm, minimum 40 mm: +105 mm less the margin).
    let (ok, out, err) = hmmarl(&[
        "robot",
        "jog",
        "--port",
        &sim.path,
        "--axis",
        "wire-translation",
        "--mm",
        "200",
        "--speed",
        "40",
    ]);
    assert!(!ok, "{out}");
    assert!(err.contains("minimum carriage gap of 40 mm"), "{err}");
    assert!(err.contains("at most +104.997"), "{err}");
    assert!(err.contains("nothing moved"), "{err}");
    let (ok, out, _) = hmmarl(&["robot", "check", "--port", &sim.path]);
    assert!(ok);
    assert!(out.contains("168000 steps"), "{out}");
}

/// Runs hmmarl with a deadline: a command that does not end is a failure, not a hung test.
fn hmmarl_bounded(args: &[&str], limit: Duration) -> (bool, String, String) {
    let mut child = Command::new(BIN)
        .args(args)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("run hmmarl");
    let start = std::time::Instant::now();
    while child.try_wait().expect("wait").is_none() {
        if start.elapsed() > limit {
            let _ = child.kill();
            let out = child.wait_with_output().expect("output");
            panic!(
                "`hmmarl {}` still running after {limit:?}; {} bytes of stdout, starting {:?}",
                args.join(" "),
                out.stdout.len(),
                String::from_utf8_lossy(&out.stdout[..out.stdout.len().min(300)])
            );
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let out = child.wait_with_output().expect("output");
    (
        out.status.success(),
        String::from_utf8_lossy(&out.stdout).to_string(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

#[test]
fn jog_beyond_the_axis_travel_is_refused_at_once() {
    let sim = SimFirmware::start(&["--wire-mm", "100", "--catheter-mm", "150"]);
    for (axis, flag, value) in [
        ("wire-translation", "--mm", "1e308"),
        ("wire-rotation", "--deg", "1e308"),
        ("catheter-translation", "--mm", "-1e7"),
        ("catheter-rotation", "--deg", "14400.5"),
    ] {
        let (ok, out, err) = hmmarl_bounded(
            &[
                "robot", "jog", "--port", &sim.path, "--axis", axis, flag, value,
            ],
            Duration::from_secs(60),
        );
        assert!(!ok, "{axis} {value}: {out}");
        assert!(!out.contains("clamped"), "{out}");
        let travel = if axis.ends_with("translation") {
            "travel of 850 mm"
        } else {
            "travel of 14400 deg"
        };
        assert!(
            err.contains(&format!("jog of {value} ")) && err.contains(axis) && err.contains(travel),
            "{err}"
        );
    }
    for value in ["inf", "NaN"] {
        let (ok, _, err) = hmmarl_bounded(
            &[
                "robot",
                "jog",
                "--port",
                &sim.path,
                "--axis",
                "wire-translation",
                "--mm",
                value,
            ],
            Duration::from_secs(60),
        );
        assert!(!ok);
        assert!(err.contains("not a finite number"), "{err}");
    }
    // Within the travel but past the soft limit from where the carriage is: refused, named
    // once, nothing moved.
    let (ok, out, err) = hmmarl_bounded(
        &[
            "robot",
            "jog",
            "--port",
            &sim.path,
            "--axis",
            "wire-translation",
            "--mm",
            "-150",
            "--speed",
            "40",
        ],
        Duration::from_secs(60),
    );
    assert!(!ok, "{out}");
    assert_eq!(err.matches("soft limit").count(), 1, "{err}");
    assert!(err.contains("at most -99.99"), "{err}");
    let (ok, out, _) = hmmarl(&["robot", "check", "--port", &sim.path]);
    assert!(ok);
    assert!(out.contains("160000 steps"), "{out}");
}

#[test]
fn jog_faster_than_the_axis_limit_moves_the_asked_distance_at_the_limit() {
    let sim = SimFirmware::start(&["--wire-mm", "100", "--catheter-mm", "150"]);
    let (ok, out, err) = hmmarl_bounded(
        &[
            "robot",
            "jog",
            "--port",
            &sim.path,
            "--axis",
            "wire-translation",
            "--mm",
            "-10",
            "--speed",
            "90",
        ],
        Duration::from_secs(60),
    );
    assert!(ok, "{err}");
    assert!(
        out.contains("jogged wire-translation by -10.0000 mm"),
        "{out}"
    );
    assert!(out.contains("144000 steps"), "{out}");
    assert!(
        err.contains("above the wire-translation limit of 45 mm/s; jogging at 45 mm/s"),
        "{err}"
    );
    assert_eq!(err.matches("jogging at").count(), 1, "said once: {err}");
    assert!(!out.contains("clamped"), "{out}");
    // Rotation: the same, in degrees.
    let (ok, out, err) = hmmarl_bounded(
        &[
            "robot",
            "jog",
            "--port",
            &sim.path,
            "--axis",
            "wire-rotation",
            "--deg",
            "720",
            "--speed",
            "1000",
        ],
        Duration::from_secs(60),
    );
    assert!(ok, "{err}");
    assert!(
        out.contains("jogged wire-rotation by 720.0000 deg"),
        "{out}"
    );
    assert!(err.contains("limit of 360 deg/s"), "{err}");
}

#[test]
fn check_against_a_halted_board_says_halted_and_how_to_recover() {
    let sim = SimFirmware::start(&[]);
    // An emergency stop from another client, as `Driver::estop` sends it.
    {
        use std::io::{Read, Write};
        let mut port = std::fs::OpenOptions::new()
            .read(true)
            .write(true)
            .open(&sim.path)
            .expect("open the pty");
        port.write_all(b"M112\n").unwrap();
        port.flush().unwrap();
        // Read until the halt message (Marlin prints it once, then goes silent).
        let (tx, rx) = mpsc::channel();
        std::thread::spawn(move || {
            let mut got = Vec::new();
            let mut buf = [0u8; 256];
            while !String::from_utf8_lossy(&got).contains("kill() called") {
                match port.read(&mut buf) {
                    Ok(0) | Err(_) => break,
                    Ok(n) => got.extend_from_slice(&buf[..n]),
                }
            }
            let _ = tx.send(String::from_utf8_lossy(&got).into_owned());
        });
        let said = rx
            .recv_timeout(Duration::from_secs(30))
            .expect("no halt message");
        assert!(said.contains("echo:M112 Shutdown"), "{said}");
        assert!(
            said.contains("Error:Printer halted. kill() called!"),
            "{said}"
        );
    }
    let (ok, _, err) = hmmarl_bounded(
        &[
            "robot",
            "check",
            "--port",
            &sim.path,
            "--timeout-ms",
            "1500",
        ],
        Duration::from_secs(60),
    );
    assert!(!ok);
    assert!(err.contains(&sim.path), "{err}");
    assert!(err.contains("halted"), "{err}");
    assert!(err.contains("reset or power-cycle"), "{err}");
    assert!(!err.contains("no G-code board"), "{err}");
    assert_eq!(err.matches(sim.path.as_str()).count(), 1, "{err}");
}

#[test]
fn model_file_errors_name_the_problem_once_in_file_terms() {
    let dir = tempfile::tempdir().unwrap();
    let model = dir.path().join("robot.toml");
    let text = include_str!("../assets/robot/study-robot.toml").replacen(
        "[wire_translation]",
        "wire_translation = 5\n[x]",
        1,
    );
    std::fs::write(&model, text).unwrap();
    let m = model.to_str().unwrap();
    let (ok, _, err) = hmmarl(&["robot", "check", "--port", "/dev/null", "--model", m]);
    assert!(!ok);
    assert!(err.contains("robot.toml: line "), "{err}");
    assert!(err.contains("expected a table"), "{err}");
    assert!(
        !err.contains("struct") && !err.contains("TranslationFile"),
        "{err}"
    );
    assert_eq!(err.lines().count(), 1, "{err}");
    let (ok, _, err) = hmmarl(&[
        "robot",
        "check",
        "--port",
        "/dev/null",
        "--model",
        "/nonexistent/robot.toml",
    ]);
    assert!(!ok);
    assert_eq!(err.matches("No such file").count(), 1, "{err}");
}

#[test]
fn bad_arguments_give_one_clear_error() {
    let (ok, _, err) = hmmarl(&[
        "robot",
        "jog",
        "--port",
        "/dev/null-does-not-exist",
        "--axis",
        "wire-rotation",
        "--mm",
        "5",
    ]);
    assert!(!ok);
    assert!(err.contains("rotation axis: give --deg"), "{err}");

    let (ok, _, err) = hmmarl(&["robot", "check", "--port", "/dev/null-does-not-exist"]);
    assert!(!ok);
    assert!(err.contains("/dev/null-does-not-exist"), "{err}");
    assert!(!err.contains("panicked"), "{err}");

    let (ok, _, err) = hmmarl(&["robot", "jog", "--port", "x", "--axis", "wire", "--mm", "1"]);
    assert!(!ok);
    assert!(err.contains("unknown axis"), "{err}");
}
