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

    // A jog that would cross the carriage gap is clamped, with the reason printed.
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
    assert!(ok, "{err}");
    assert!(out.contains("CarriageGap"), "{out}");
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
