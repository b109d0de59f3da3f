//! Driver features beyond the conformance suite: homing, absolute mode, ADVANCED_OK, the settle
//! delay, model errors surfacing at connect, and the causes a failed connect carries.

mod common;

use std::time::Duration;

use common::{Link, SPEEDUP, connect, sim_position, step_blocking, test_config};
use gcode::model::STUDY_ROBOT_TOML;
use gcode::transport::spawn_memory_sim;
use gcode::{Axis, Driver, DriverError, LinkLoss, RobotModel, SimConfig, StepCommand};

#[test]
fn homing_goes_wire_first_and_reconciles() {
    let model = RobotModel::study_robot();
    let (mut d, sim) = connect(
        Link::Memory,
        SimConfig::from_model(&model),
        &sim_position(120.0, 200.0, 30.0, 0.0),
        test_config(),
    );
    assert!(matches!(
        d.home(&[Axis::WireRotation], Duration::from_secs(5)),
        Err(DriverError::NotHomable(Axis::WireRotation))
    ));
    let rec = d
        .home(
            &[Axis::CatheterTranslation, Axis::WireTranslation],
            Duration::from_secs(30),
        )
        .unwrap();
    assert_eq!(rec.firmware_steps[0], 0);
    assert_eq!(rec.firmware_steps[2], 0);
    // Rotation untouched (30 deg * 8.888.. steps/deg).
    assert_eq!(rec.firmware_steps[1], 267);
    assert_eq!(d.commanded_steps(), rec.firmware_steps);
    let j = d.journal();
    let x = j.iter().position(|l| l == "G28 X").unwrap();
    let y = j.iter().position(|l| l == "G28 Y").unwrap();
    assert!(x < y, "wire carriage homes first");
    assert_eq!(sim.with(|s| s.log().gap_violations), 0);
    drop(d);
    sim.stop();
}

#[test]
fn absolute_mode_tracks_the_same_way() {
    let text = STUDY_ROBOT_TOML.replace(
        "distance_mode = \"relative\"",
        "distance_mode = \"absolute\"",
    );
    let model = RobotModel::parse(&text, "absolute.toml").unwrap();
    let (port, sim) = spawn_memory_sim(SimConfig::from_model(&model), SPEEDUP);
    sim.with_mut(|s| s.set_position(&[50.0, 150.0, 0.0, 0.0]));
    let mut d = Driver::connect(port, model, test_config()).unwrap();
    assert!(d.journal().iter().any(|l| l == "G90"));
    let mut integrated = [50.0, 0.0, 150.0, 0.0];
    for k in 0..200 {
        let s = if k % 2 == 0 { 1.0 } else { -0.5 };
        let cmd = StepCommand {
            velocity: [7.0 * s, 33.0 * s, 3.0 * s, -21.0 * s],
            duration_s: 0.1,
            settle: false,
        };
        step_blocking(&mut d, &cmd).unwrap();
        for (p, v) in integrated.iter_mut().zip(cmd.velocity) {
            *p += v * cmd.duration_s;
        }
    }
    let rec = d.sync(Duration::from_secs(10)).unwrap();
    for a in Axis::ALL {
        let spu = d.model().axis(a).steps_per_unit;
        let fw = rec.firmware_steps[a.index()] as f64 / spu;
        assert!((fw - integrated[a.index()]).abs() <= 1.0 / spu, "{a}");
    }
    // Absolute targets: the last G1 names the final X position.
    let last_g1 = d
        .journal()
        .iter()
        .rev()
        .find(|l| l.starts_with("G1"))
        .unwrap()
        .clone();
    assert!(last_g1.contains(" X"), "{last_g1}");
    drop(d);
    sim.stop();
}

#[test]
fn advanced_ok_with_faults_still_exactly_once() {
    let model = RobotModel::study_robot();
    let mut cfg = SimConfig::from_model(&model);
    cfg.advanced_ok = true;
    cfg.seed = 99;
    cfg.faults.corrupt_line_probability = 0.02;
    cfg.faults.drop_ok_probability = 0.02;
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(100.0, 200.0, 0.0, 0.0),
        test_config(),
    );
    assert!(
        d.status()
            .capabilities
            .contains(&("ADVANCED_OK".to_string(), true))
    );
    for k in 0..300 {
        let s = if k % 2 == 0 { 1.0 } else { -1.0 };
        step_blocking(
            &mut d,
            &StepCommand {
                velocity: [10.0 * s, 45.0, 10.0 * s, -45.0],
                duration_s: 0.1,
                settle: false,
            },
        )
        .unwrap();
    }
    let rec = d.sync(Duration::from_secs(10)).unwrap();
    assert_eq!(rec.max_mismatch_steps(), 0);
    let journal = d.journal().to_vec();
    let executed: Vec<u32> = sim.with(|s| {
        s.log()
            .executed
            .iter()
            .filter_map(|e| e.line)
            .filter(|&n| n > 0)
            .collect()
    });
    assert_eq!(executed, (1..=journal.len() as u32).collect::<Vec<_>>());
    drop(d);
    sim.stop();
}

#[test]
fn settle_delay_separates_moves_by_half_a_second() {
    let model = RobotModel::study_robot();
    let (mut d, sim) = connect(
        Link::Memory,
        SimConfig::from_model(&model),
        &sim_position(100.0, 200.0, 0.0, 0.0),
        test_config(),
    );
    for _ in 0..5 {
        step_blocking(
            &mut d,
            &StepCommand {
                velocity: [20.0, 90.0, 20.0, 0.0],
                duration_s: 1.0 / 7.5,
                settle: true,
            },
        )
        .unwrap();
    }
    d.sync(Duration::from_secs(10)).unwrap();
    let blocks = sim.with(|s| s.log().blocks.clone());
    assert_eq!(blocks.len(), 5);
    for w in blocks.windows(2) {
        let gap = w[1].start_s - (w[0].start_s + w[0].duration_s);
        assert!(gap >= 0.5 - 1e-9, "settle gap {gap}");
        assert!((w[0].duration_s - 1.0 / 7.5).abs() < 0.05 / 7.5);
    }
    drop(d);
    sim.stop();
}

#[test]
fn bad_model_files_name_the_problem() {
    let dir = std::env::temp_dir().join(format!("gcode-model-test-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("bad.toml");
    std::fs::write(
        &path,
        STUDY_ROBOT_TOML.replace("min_carriage_gap_mm = 40.0", "min_carriage_gap_mm = 400.0"),
    )
    .unwrap();
    let e = RobotModel::load(&path).unwrap_err().to_string();
    assert!(
        e.contains("bad.toml") && e.contains("min_carriage_gap_mm"),
        "{e}"
    );
    std::fs::write(
        &path,
        STUDY_ROBOT_TOML.replace("steps_per_deg", "steps_per_degree"),
    )
    .unwrap();
    let e = RobotModel::load(&path).unwrap_err().to_string();
    assert!(e.contains("steps_per_degree"), "{e}");
    let e = RobotModel::load(&dir.join("missing.toml"))
        .unwrap_err()
        .to_string();
    assert!(e.contains("missing.toml"), "{e}");
    let e = RobotModel::parse(
        &STUDY_ROBOT_TOML.replace("\"marlin\"", "\"klipper\""),
        "k.toml",
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("not implemented"), "{e}");
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn every_firmware_line_is_kept_for_the_recording_once() {
    let model = RobotModel::study_robot();
    let (mut d, sim) = connect(
        Link::Memory,
        SimConfig::from_model(&model),
        &sim_position(120.0, 200.0, 0.0, 0.0),
        test_config(),
    );
    let (handshake, dropped) = d.take_replies();
    assert_eq!(dropped, 0);
    assert!(
        handshake.iter().any(|l| l.starts_with("FIRMWARE_NAME:")),
        "{handshake:?}"
    );
    assert!(
        handshake
            .iter()
            .all(|l| !l.ends_with('\r') && !l.ends_with('\n'))
    );
    for _ in 0..5 {
        step_blocking(
            &mut d,
            &StepCommand {
                velocity: [1.0, 0.0, 0.0, 0.0],
                duration_s: 0.1,
                settle: false,
            },
        )
        .unwrap();
    }
    d.wait_idle(Duration::from_secs(5)).unwrap();
    let (moves, _) = d.take_replies();
    let oks = handshake
        .iter()
        .chain(&moves)
        .filter(|l| l.starts_with("ok"))
        .count() as u64;
    assert_eq!(oks, d.status().stats.oks, "one kept line per ok received");
    assert!(moves.iter().filter(|l| l.starts_with("ok")).count() >= 5);
    assert_eq!(d.take_replies(), (Vec::new(), 0), "taken once");
    drop(d);
    sim.stop();
}

/// A port whose cable is pulled: every write fails, reads see nothing.
struct PulledCable;

impl std::io::Read for PulledCable {
    fn read(&mut self, _buf: &mut [u8]) -> std::io::Result<usize> {
        std::thread::sleep(Duration::from_millis(1));
        Err(std::io::ErrorKind::TimedOut.into())
    }
}

impl std::io::Write for PulledCable {
    fn write(&mut self, _buf: &[u8]) -> std::io::Result<usize> {
        Err(std::io::Error::new(
            std::io::ErrorKind::BrokenPipe,
            "cable pulled",
        ))
    }
    fn flush(&mut self) -> std::io::Result<()> {
        Ok(())
    }
}

#[test]
fn a_failed_handshake_keeps_its_cause_down_to_the_os_error() {
    let err = match Driver::connect(PulledCable, RobotModel::study_robot(), test_config()) {
        Ok(_) => panic!("connected through a pulled cable"),
        Err(e) => e,
    };
    let DriverError::Handshake { stage, cause } = &err else {
        panic!("expected a handshake failure, got {err:?}");
    };
    assert_eq!(*stage, "M110");
    let DriverError::Disconnected(LinkLoss::Write(io)) = cause.as_ref() else {
        panic!("expected a failed write, got {cause:?}");
    };
    assert_eq!(io.kind(), std::io::ErrorKind::BrokenPipe);
    // Each level says what failed once; the chain below it says why.
    let mut chain = Vec::new();
    let mut next: Option<&dyn std::error::Error> = Some(&err);
    while let Some(e) = next {
        chain.push(e.to_string());
        next = e.source();
    }
    assert_eq!(
        chain,
        [
            "handshake failed at M110",
            "link lost",
            "write failed",
            "cable pulled"
        ]
    );
}

#[test]
fn a_resend_with_nothing_stored_says_so() {
    let none = DriverError::ResendUnavailable {
        requested: 5,
        oldest: None,
        next: 3,
    };
    assert_eq!(
        none.to_string(),
        "firmware asked to resend line 5, host holds no lines (next is 3)"
    );
    let some = DriverError::ResendUnavailable {
        requested: 1,
        oldest: Some(2),
        next: 4,
    };
    assert_eq!(
        some.to_string(),
        "firmware asked to resend line 1, host has lines 2..4"
    );
}
