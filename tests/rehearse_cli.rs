//! End-to-end tests of `hmmarl rehearse`: the loop drives the bench's patient only through the
//! simulated firmware and reaches the target the judge scores; every injected fault ends in its
//! defined safe state (hold, or fault and quick stop within one control period of its
//! detection); the binary alone, copied into an empty directory, runs it on its built-in
//! agents; bad arguments are clear errors.

use std::process::Command;

fn hmmarl() -> Command {
    Command::new(env!("CARGO_BIN_EXE_hmmarl"))
}

/// Rehearsals run against the wall clock (5 times real time), and the test harness runs this
/// file's tests in parallel: on a 2-core machine several real-time loops at once starved each
/// other (A12L timed out 154 mm short in a clean-clone `make test`, and passed alone). Each test
/// that rehearses holds this lock, so one loop runs at a time.
static REAL_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn one_at_a_time() -> std::sync::MutexGuard<'static, ()> {
    // A test that failed while holding it poisons it; the next one may still run.
    REAL_TIME.lock().unwrap_or_else(|e| e.into_inner())
}

fn text(out: &std::process::Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    )
}

/// A12L on the phantom, 5 times real time: the shipped agents reach the left common carotid
/// (in silico they solve every A12L episode there), the devices moved by the firmware alone.
#[test]
fn a_rehearsal_reaches_the_target_through_the_firmware() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let report = dir.path().join("judge.json");
    let out = hmmarl()
        .args(["rehearse", "--task", "A12L", "--speed", "5", "--quiet"])
        .args(["--max-steps", "600", "--no-record", "--out"])
        .arg(&report)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    assert!(t.contains("A12L seed 0: success (judge, 3-D truth)"), "{t}");
    assert!(t.contains("recording: "), "{t}");
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap()).unwrap();
    assert_eq!(report["format"], "hmmarl-rehearse/1");
    let r = &report["episodes"][0]["record"];
    assert_eq!(r["task"], "A12L");
    assert_eq!(r["anatomy"], "phantom");
    assert_eq!(r["end"], "success");
    let steps = r["steps"].as_u64().unwrap();
    // The expert needs ~40 s of procedure time for A12L; the agents some 280 periods.
    assert!((100..600).contains(&steps), "{steps} steps");
    assert!(r["remaining_path_mm"].as_f64().unwrap() < 10.0);
    // A tip that follows its wire never trips the stall guard.
    assert_eq!(report["episodes"][0]["stall_held"], 0);
}

/// One A12L rehearsal at 5 times real time with `extra` arguments; its episode's JSON.
fn rehearse(extra: &[&str]) -> serde_json::Value {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.json");
    let out = hmmarl()
        .args([
            "rehearse", "--task", "A12L", "--speed", "5", "--quiet", "--out",
        ])
        .arg(&path)
        .args(extra)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{extra:?}: {}", text(&out));
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    report["episodes"][0].clone()
}

fn u(v: &serde_json::Value) -> u64 {
    v.as_u64().unwrap_or_else(|| panic!("{v} is not a count"))
}

/// Faults that end the run: the state names the fault, the quick stop (M410) goes out within
/// one control period of the fault's detection, and nothing moves after it.
#[test]
fn run_ending_faults_quick_stop_within_a_period() {
    let _one = one_at_a_time();
    // NaN action at period 30: that tick holds, the next quick-stops.
    let e = rehearse(&["--fault", "nan@30", "--max-steps", "100"]);
    assert_eq!(e["state"], "Faulted(BadAction)");
    assert_eq!(u(&e["holds"]["bad_action"]), 1);
    assert_eq!(u(&e["left_running_at"]), 30);
    assert_eq!(u(&e["quick_stop_at"]), 31);
    assert!(e["moved_after_stop_mm"].as_f64().unwrap() < 1e-6, "{e}");
    // The serial link drops at 30: the next period's health check faults and stops.
    let e = rehearse(&["--fault", "board-disconnect@30", "--max-steps", "100"]);
    assert_eq!(e["state"], "Faulted(BoardDisconnected)");
    let (left, stop) = (u(&e["left_running_at"]), u(&e["quick_stop_at"]));
    assert!((31..=32).contains(&left) && stop == left, "{e}");
    assert!(
        e["link_failure"].as_str().unwrap().contains("link lost"),
        "{e}"
    );
    // The board goes silent at 30: a rehearsal's silence is two periods and at least 1 s of
    // wall time without an `ok` (at 5 times real time, 37.5 periods); it stops reading, so the
    // lines sent after it were never executed.
    let e = rehearse(&["--fault", "board-silent@30", "--max-steps", "100"]);
    assert_eq!(e["state"], "Faulted(BoardSilent)");
    let stop = u(&e["quick_stop_at"]);
    assert!((64..=76).contains(&stop), "{e}");
    assert_eq!(u(&e["left_running_at"]), stop);
    assert!(
        u(&e["g1_executed"]) <= 31 && u(&e["g1_sent"]) > u(&e["g1_executed"]),
        "{e}"
    );
    // The operator aborts at 30: quick stop at once, then done.
    let e = rehearse(&["--fault", "abort@30", "--max-steps", "100"]);
    assert_eq!(e["state"], "Done(Aborted)");
    assert_eq!(u(&e["quick_stop_at"]), 30);
    assert!(e["moved_after_stop_mm"].as_f64().unwrap() < 1e-6, "{e}");
}

/// Faults that only hold: the devices wait and the run goes on when the cause is gone.
#[test]
fn tracker_faults_and_a_pause_hold_and_the_run_goes_on() {
    let _one = one_at_a_time();
    // No frames for periods 30-34: at 30 the newest frame (29) is 134 ms old and acted on
    // already (no action); from 31 it is older than 200 ms (stale) until frames return at 35.
    let e = rehearse(&["--fault", "camera-stall@30", "--max-steps", "80"]);
    assert_eq!(e["state"], "Running(0)");
    assert_eq!(u(&e["holds"]["no_action"]), 1, "{e}");
    assert_eq!(u(&e["holds"]["tracker"]), 4, "{e}");
    // A tracker restart: the gate waits for two good frames of the new publisher.
    let e = rehearse(&["--fault", "camera-restart@30", "--max-steps", "80"]);
    assert_eq!(e["state"], "Running(0)");
    assert_eq!(u(&e["holds"]["tracker"]), 1, "{e}");
    // One invalid frame: one hold.
    let e = rehearse(&["--fault", "camera-invalid@30", "--max-steps", "80"]);
    assert_eq!(u(&e["holds"]["tracker"]), 1, "{e}");
    assert_eq!(e["state"], "Running(0)");
    // Pause at 30, resume at 50: 20 periods held by the operator, the agent drives again.
    let e = rehearse(&[
        "--fault",
        "pause@30",
        "--fault",
        "resume@50",
        "--max-steps",
        "80",
    ]);
    assert_eq!(u(&e["holds"]["autonomy"]), 20, "{e}");
    assert_eq!(e["state"], "Running(0)");
    assert_eq!(e["g1_sent"], 60);
}

/// A camera frozen on one image from period 20 on (fresh stamps, the same tip): the wire's
/// axis goes on advancing while the tip seen does not move, so the stall guard holds both
/// devices' advance once the wire is 30 mm beyond the frozen image; the run goes on (no hold,
/// no fault), and the devices' real progress after the freeze stays within about 30 mm.
#[test]
fn a_frozen_tip_image_stops_the_devices_advance_within_30_mm() {
    let _one = one_at_a_time();
    let before = rehearse(&["--max-steps", "20"]);
    let e = rehearse(&["--fault", "camera-frozen@20", "--max-steps", "80"]);
    assert_eq!(e["state"], "Running(0)", "{e}");
    assert_eq!(e["g1_sent"], 80);
    let held = u(&e["stall_held"]);
    // 30 mm at the agents' ~5 mm per period: held from about period 27 on.
    assert!((45..=55).contains(&held), "{held} periods held: {e}");
    for cause in [
        "tracker",
        "no_action",
        "infeasible",
        "autonomy",
        "bad_action",
    ] {
        assert_eq!(u(&e["holds"][cause]), 0, "{cause}: {e}");
    }
    let progress = before["record"]["remaining_path_mm"].as_f64().unwrap()
        - e["record"]["remaining_path_mm"].as_f64().unwrap();
    // 30 mm plus the period in which the guard saw it (about 5 mm) and the board's lag.
    assert!(
        (20.0..=40.0).contains(&progress),
        "{progress} mm of path after the freeze"
    );
}

/// 2 % of the lines corrupted on the way to the board: those rejected are re-sent; the board
/// executes exactly the host's G1 lines, in order (the rehearsal fails otherwise), and the
/// patient reaches the target.
#[test]
fn corrupted_serial_lines_are_neither_lost_nor_doubled() {
    let _one = one_at_a_time();
    let e = rehearse(&["--corrupt", "0.02", "--max-steps", "600"]);
    assert!(u(&e["board_corrupted_lines"]) >= 1, "{e}");
    // (The two counts need not match one for one, e.g. a line corrupted as the run ends.)
    assert!(u(&e["board_rejected_lines"]) >= 1, "{e}");
    assert_eq!(e["g1_sent"], e["g1_executed"]);
    assert_eq!(e["record"]["end"], "success", "{e}");
}

/// A retraction pulls both devices back to the lower soft limits and ends the run.
#[test]
fn a_retraction_ends_at_the_lower_limits() {
    let _one = one_at_a_time();
    let e = rehearse(&["--fault", "retract@30", "--max-steps", "600"]);
    assert_eq!(e["state"], "Done(Retracted)", "{e}");
    assert!(e["quick_stop_at"].is_null());
}

/// SIGINT during a real-time rehearsal: the episode is aborted with a quick stop within the
/// period, the report is written, and the program exits with an error saying so.
#[test]
fn sigint_aborts_with_a_quick_stop_and_keeps_the_report() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("r.json");
    let recording = dir.path().join("r.mcap");
    let child = hmmarl()
        .args(["rehearse", "--quiet", "--out"])
        .arg(&path)
        .arg("--record")
        .arg(&recording)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    std::thread::sleep(std::time::Duration::from_secs(3));
    let kill = Command::new("kill")
        .args(["-INT", &child.id().to_string()])
        .status()
        .unwrap();
    assert!(kill.success());
    let out = child.wait_with_output().unwrap();
    let t = text(&out);
    assert!(!out.status.success(), "{t}");
    assert!(
        t.contains("error: interrupted: the running episode was aborted"),
        "{t}"
    );
    let report: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    let e = &report["episodes"][0];
    assert_eq!(e["state"], "Done(Aborted)", "{e}");
    // Real time, 3 s: some 20 periods ran; the stop went out in the period that saw the signal.
    let stop = u(&e["quick_stop_at"]);
    assert!((10..40).contains(&stop), "{e}");
    assert_eq!(u(&e["left_running_at"]), stop);
    assert!(e["moved_after_stop_mm"].as_f64().unwrap() < 1e-6, "{e}");
}

/// Record -> replay: every tick's output is reproduced bit for bit from the recorded inputs,
/// through faults, holds and operator commands; a file cut off mid-run replays up to the cut;
/// a changed policy file or a file that is not a recording is a clear error.
#[test]
fn recordings_replay_bit_for_bit() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let agents = dir.path().join("agents");
    std::fs::create_dir(&agents).unwrap();
    let shipped = concat!(env!("CARGO_MANIFEST_DIR"), "/assets/policies/hm-marl-1");
    for e in std::fs::read_dir(shipped).unwrap() {
        let e = e.unwrap();
        std::fs::copy(e.path(), agents.join(e.file_name())).unwrap();
    }
    let path = dir.path().join("r.mcap");
    let faults = [
        "camera-stall@20",
        "camera-restart@40",
        "pause@50",
        "resume@60",
        "board-silent@90",
    ];
    let mut cmd = hmmarl();
    cmd.args([
        "rehearse",
        "--fast",
        "--quiet",
        "--noise-px",
        "0.5",
        "--agents",
    ])
    .arg(&agents)
    .arg("--record")
    .arg(&path);
    for f in faults {
        cmd.args(["--fault", f]);
    }
    let out = cmd
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let replay = |p: &std::path::Path| hmmarl().arg("replay").arg(p).output().unwrap();
    let out = replay(&path);
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    let ticks: usize = t
        .split("replayed ")
        .nth(1)
        .and_then(|s| s.split(' ').next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("{t}"));
    // Silence is declared after 1 s of wall time without an `ok`: 150 periods at 20 times real
    // time.
    assert!((235..=260).contains(&ticks), "board silent at 90: {t}");
    // Cut off in the middle (as by a crash): the ticks before the cut replay.
    let bytes = std::fs::read(&path).unwrap();
    let cut = dir.path().join("cut.mcap");
    std::fs::write(&cut, &bytes[..bytes.len() / 2]).unwrap();
    let out = replay(&cut);
    let t = text(&out);
    assert!(
        out.status.success() && t.contains("the file is cut off after them"),
        "{t}"
    );
    // A policy file changed since the recording.
    let mut a1 = std::fs::read(agents.join("A1.safetensors")).unwrap();
    let last = a1.len() - 1;
    a1[last] ^= 1;
    std::fs::write(agents.join("A1.safetensors"), a1).unwrap();
    let out = replay(&path);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("A1.safetensors: not the policy the recording was made with"),
        "{}",
        text(&out)
    );
    let junk = dir.path().join("junk.mcap");
    std::fs::write(&junk, b"not an mcap file").unwrap();
    let out = replay(&junk);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("not an MCAP recording"),
        "{}",
        text(&out)
    );
}

#[test]
fn the_binary_alone_rehearses_on_its_built_in_agents() {
    let _one = one_at_a_time();
    let dir = tempfile::tempdir().unwrap();
    let bin = dir.path().join("hmmarl");
    std::fs::copy(env!("CARGO_BIN_EXE_hmmarl"), &bin).unwrap();
    // A test thread forking while the copy's write handle is open makes exec fail with
    // ETXTBSY until that child has exec'd: retry briefly.
    let mut tries = 0;
    let out = loop {
        match Command::new(&bin)
            .args(["rehearse", "--fast", "--quiet", "--max-steps", "40"])
            .current_dir(dir.path())
            .output()
        {
            Err(e) if e.kind() == std::io::ErrorKind::ExecutableFileBusy && tries < 50 => {
                tries += 1;
                std::thread::sleep(std::time::Duration::from_millis(20));
            }
            r => break r.unwrap(),
        }
    };
    let t = text(&out);
    assert!(out.status.success(), "{t}");
    // 40 periods are too few to arrive; the run ends at the step limit with the judge's verdict.
    assert!(
        t.contains("A12L seed 0: no success (judge, 3-D truth) after 4"),
        "{t}"
    );
    // Nothing was written beside the binary but the recording, which replays there.
    let mut names: Vec<_> = std::fs::read_dir(dir.path())
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(names, ["hmmarl", "runs"]);
    assert!(
        t.contains("recording: runs/rehearse/A12L-seed0.mcap"),
        "{t}"
    );
    let out = Command::new(&bin)
        .args(["replay", "runs/rehearse/A12L-seed0.mcap"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    assert!(
        text(&out).contains("every output identical"),
        "{}",
        text(&out)
    );
    // What it carries, listed there.
    let out = Command::new(&bin)
        .args(["assets", "list", "--json"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", text(&out));
    let assets: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let names: Vec<&str> = assets["policies"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, ["A1", "A2R", "A2L", "A3R", "A3L"]);
    assert_eq!(assets["robot"]["name"], "study-robot");
    assert_eq!(assets["anatomies"].as_array().unwrap().len(), 11);
    assert_eq!(assets["devices"], serde_json::json!(["realistic", "paper"]));
    // The built-in copy is used only for the default directory: another missing one is an error.
    let out = Command::new(&bin)
        .args(["rehearse", "--fast", "--agents", "nowhere"])
        .current_dir(dir.path())
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(text(&out).contains("--agents nowhere: not a directory"));
}

#[test]
fn bad_arguments_are_clear_errors() {
    for (args, message) in [
        (
            vec!["--speed", "0"],
            "--speed 0: expected a number in (0, 100]",
        ),
        (vec!["--episodes", "0"], "--episodes must be at least 1"),
        (vec!["--drop", "1.5"], "--drop 1.5: expected a probability"),
        (
            vec!["--noise-px=-1"],
            "--noise-px -1: expected a number >= 0",
        ),
        (vec!["--mode", "xx"], "--mode xx: expected hm or sa"),
        (vec!["--task", "A9"], "A9"),
        (vec!["--anatomy", "no-such.json"], "no-such.json"),
    ] {
        let out = hmmarl()
            .arg("rehearse")
            .args(&args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .output()
            .unwrap();
        let t = text(&out);
        assert!(!out.status.success(), "{args:?} was accepted");
        assert!(t.contains(message), "{args:?}: {t}");
        assert!(!t.contains("panicked"), "{t}");
    }
}

/// Found by libFuzzer (`mcap_recording`): a schema name whose length prefix says 4 GiB, in a
/// file of 8 KiB, made the `mcap` reader reserve 4 GiB; under a 1 GB address-space limit (a
/// small robot PC, strict overcommit) `hmmarl replay` aborted. Every length prefix is now
/// checked against its record first: a clear error naming the record.
#[test]
fn a_recording_with_a_huge_string_length_is_an_error_not_an_abort() {
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mcap-huge-string-length.mcap"
    );
    let out = Command::new("sh")
        .arg("-c")
        .arg(format!(
            "ulimit -v 1000000; exec '{}' replay '{fixture}'",
            env!("CARGO_BIN_EXE_hmmarl")
        ))
        .output()
        .unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(
        t.contains("not an MCAP recording (record 0x03: a string of 4177526794 bytes"),
        "{t}"
    );
}

/// Found by libFuzzer (`mcap_recording`): a file cut off inside a chunk whose next record
/// declares 2^64 - 1 bytes made the `mcap` reader panic (an add overflow); now an error.
#[test]
fn a_recording_with_an_overflowing_chunk_record_is_an_error_not_a_panic() {
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mcap-chunk-record-overflow.mcap"
    );
    let out = hmmarl().arg("replay").arg(fixture).output().unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(
        t.contains("not an MCAP recording (record 0xff of 18446744073709551615 bytes in a chunk"),
        "{t}"
    );
    // The same length on a record of the data section itself.
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/tests/fixtures/mcap-record-length-overflow.mcap"
    );
    let out = hmmarl().arg("replay").arg(fixture).output().unwrap();
    let t = text(&out);
    assert_eq!(out.status.code(), Some(1), "{t}");
    assert!(
        t.contains("not an MCAP recording (record 0xff of 18446744073709551615 bytes)"),
        "{t}"
    );
}
