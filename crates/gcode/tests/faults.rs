//! Acceptance 2: misbehaving boards are fixtures.
//! * 1 % corrupted lines and 1 % dropped acknowledgements: every command executed exactly once,
//!   in order, and the final position is right;
//! * a disconnect, or a board silent for longer than the link timeout, ends in the safe state
//!   and a typed error within that bound; shorter stalls and long busy periods are survived.

mod common;

use std::time::{Duration, Instant};

use common::{Link, SPEEDUP, connect, sim_position, step_blocking, test_config};
use gcode::{Axis, DriverError, Faults, RobotModel, SimConfig, StepCommand};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

fn random_step(rng: &mut ChaCha8Rng, pos: &[f64; 4], home: &[f64; 4]) -> StepCommand {
    let mut v = [0.0; 4];
    for i in 0..4 {
        v[i] = rng.random_range(-20.0..20.0) - 3.0 * (pos[i] - home[i]);
    }
    StepCommand {
        velocity: v,
        duration_s: 1.0 / 7.5,
        settle: rng.random_bool(0.1),
    }
}

fn exactly_once(link: Link, seed: u64) {
    let model = RobotModel::study_robot();
    let mut cfg = SimConfig::from_model(&model);
    cfg.seed = seed;
    cfg.faults = Faults {
        corrupt_line_probability: 0.01,
        drop_ok_probability: 0.01,
        ..Faults::default()
    };
    let home = [200.0, 0.0, 250.0, 0.0];
    let (mut d, sim) = connect(
        link,
        cfg,
        &sim_position(home[0], home[2], home[1], home[3]),
        test_config(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut integrated = home;
    for _ in 0..800 {
        let cmd = random_step(&mut rng, &integrated, &home);
        let mv = step_blocking(&mut d, &cmd).expect("step");
        assert!(mv.clamps.is_empty(), "{:?}", mv.clamps);
        for (p, v) in integrated.iter_mut().zip(cmd.velocity) {
            *p += v * cmd.duration_s;
        }
    }
    let rec = d.sync(Duration::from_secs(30)).expect("sync under faults");
    let stats = d.status().stats;
    let journal = d.journal().to_vec();
    let (executed, log) = sim.with(|s| {
        (
            s.log()
                .executed
                .iter()
                .filter_map(|e| e.line.map(|n| (n, e.text.clone())))
                .collect::<Vec<_>>(),
            s.log().clone(),
        )
    });
    assert!(log.corrupted_lines >= 3, "faults were injected: {log:?}");
    assert!(log.dropped_oks >= 3, "faults were injected");
    // Exactly once and in order: the executed numbered lines are 0, 1, 2, ... with the
    // journaled text (0 is the handshake's M110, which may legitimately repeat).
    let executed: Vec<_> = executed.into_iter().skip_while(|(n, _)| *n == 0).collect();
    assert_eq!(executed.len(), journal.len(), "{link:?}: count differs");
    for (k, (n, text)) in executed.iter().enumerate() {
        assert_eq!(*n as usize, k + 1, "{link:?}: order broken at {k}");
        assert_eq!(text, &journal[k], "{link:?}: wrong text at line {n}");
    }
    for a in Axis::ALL {
        let spu = model.axis(a).steps_per_unit;
        let fw = rec.firmware_steps[a.index()] as f64 / spu;
        assert!((fw - integrated[a.index()]).abs() <= 1.0 / spu, "{a}");
    }
    eprintln!(
        "{link:?} seed {seed}: corrupted {} dropped oks {} rejected {}; host {stats:?}",
        log.corrupted_lines, log.dropped_oks, log.rejected_lines
    );
}

#[test]
fn corrupted_lines_and_dropped_oks_in_memory() {
    exactly_once(Link::Memory, 11);
    exactly_once(Link::Memory, 12);
}

#[test]
fn corrupted_lines_and_dropped_oks_over_pty() {
    exactly_once(Link::Pty, 17);
}

/// Steps at the control rate until the driver fails; returns the error and when it came.
fn drive_until_failure(d: &mut gcode::Driver, limit: Duration) -> (DriverError, Instant) {
    let deadline = Instant::now() + limit;
    let cmd = StepCommand {
        velocity: [5.0, 10.0, 5.0, -10.0],
        duration_s: 1.0 / 7.5,
        settle: false,
    };
    let mut worst_call = Duration::ZERO;
    loop {
        let t0 = Instant::now();
        let r = d.step(&cmd);
        worst_call = worst_call.max(t0.elapsed());
        match r {
            Ok(_) | Err(DriverError::QueueFull(_)) => {}
            Err(e) => {
                // The control tick never blocked on the link (a bound, not a speed target).
                assert!(worst_call < Duration::from_millis(250), "{worst_call:?}");
                return (e, Instant::now());
            }
        }
        assert!(Instant::now() < deadline, "driver never failed");
        std::thread::sleep(Duration::from_millis(2));
    }
}

#[test]
fn silent_board_ends_in_safe_state_within_the_timeout() {
    let model = RobotModel::study_robot();
    let mut cfg = SimConfig::from_model(&model);
    cfg.faults.silent_after_lines = Some(30);
    let dcfg = test_config();
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(100.0, 200.0, 0.0, 0.0),
        dcfg.clone(),
    );
    let (err, at) = drive_until_failure(&mut d, Duration::from_secs(10));
    // When did the board go silent? Its last output is the host's last received byte; the
    // error reports that silence, which must be the configured bound (plus one poll).
    match err {
        DriverError::LinkTimeout {
            silent_ms,
            timeout_ms,
        } => {
            assert_eq!(timeout_ms, dcfg.link_timeout.as_millis() as u64);
            assert!(
                silent_ms >= timeout_ms && silent_ms < timeout_ms + 100,
                "{silent_ms}"
            );
        }
        other => panic!("expected LinkTimeout, got {other:?}"),
    }
    let _ = at;
    let status = d.status();
    assert!(status.stats.quick_stops >= 1, "safe state: M410 sent");
    assert!(status.stats.ack_timeouts >= 1, "probes were tried first");
    // Later calls keep returning the typed error at once.
    let e = d
        .step(&StepCommand {
            velocity: [0.0; 4],
            duration_s: 0.1,
            settle: false,
        })
        .unwrap_err();
    assert!(matches!(e, DriverError::LinkTimeout { .. }));
    drop(d);
    sim.stop();
}

#[test]
fn disconnect_ends_in_typed_error_at_once() {
    for link in [Link::Memory, Link::Pty] {
        let model = RobotModel::study_robot();
        let cfg = SimConfig::from_model(&model);
        let dcfg = test_config();
        let (mut d, sim) = connect(
            link,
            cfg,
            &sim_position(100.0, 200.0, 0.0, 0.0),
            dcfg.clone(),
        );
        for _ in 0..20 {
            step_blocking(
                &mut d,
                &StepCommand {
                    velocity: [5.0, 0.0, 5.0, 0.0],
                    duration_s: 0.1,
                    settle: false,
                },
            )
            .unwrap();
        }
        let t0 = Instant::now();
        sim.disconnect();
        let (err, at) = drive_until_failure(&mut d, Duration::from_secs(10));
        assert!(
            at - t0 <= dcfg.link_timeout,
            "{link:?}: {:?} after disconnect",
            at - t0
        );
        assert!(
            matches!(
                err,
                DriverError::Disconnected(_) | DriverError::LinkTimeout { .. }
            ),
            "{link:?}: {err:?}"
        );
        assert!(d.status().stats.quick_stops >= 1);
        drop(d);
        sim.stop();
    }
}

#[test]
fn short_stall_and_long_busy_period_are_survived() {
    let model = RobotModel::study_robot();
    let mut cfg = SimConfig::from_model(&model);
    let dcfg = test_config();
    // Stall: silent for 3 x ack_timeout (< link timeout); busy: 3 x link timeout with keep-alives.
    let stall_sim_s = 3.0 * dcfg.ack_timeout.as_secs_f64() * SPEEDUP;
    let busy_sim_s = 3.0 * dcfg.link_timeout.as_secs_f64() * SPEEDUP;
    cfg.faults.stalls = vec![(2.0, stall_sim_s)];
    cfg.faults.busy_periods = vec![(4.0 + stall_sim_s, busy_sim_s)];
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(100.0, 200.0, 0.0, 0.0),
        dcfg,
    );
    let t_end = 8.0 + stall_sim_s + busy_sim_s;
    let mut integrated = [100.0, 0.0, 200.0, 0.0];
    while sim.with(|s| s.now()) < t_end {
        let cmd = StepCommand {
            velocity: [1.0, 2.0, 1.0, -2.0],
            duration_s: 0.2,
            settle: false,
        };
        step_blocking(&mut d, &cmd).expect("no failure during stall or busy period");
        for (p, v) in integrated.iter_mut().zip(cmd.velocity) {
            *p += v * cmd.duration_s;
        }
    }
    let rec = d.sync(Duration::from_secs(30)).expect("sync");
    for a in Axis::ALL {
        let spu = model.axis(a).steps_per_unit;
        let fw = rec.firmware_steps[a.index()] as f64 / spu;
        assert!((fw - integrated[a.index()]).abs() <= 1.0 / spu, "{a}");
    }
    let stats = d.status().stats;
    assert!(stats.busy > 10, "{stats:?}");
    assert!(stats.ack_timeouts >= 1, "{stats:?}");
    drop(d);
    sim.stop();
}

#[test]
fn stop_sends_quick_stop_and_keeps_steppers_energised() {
    let model = RobotModel::study_robot();
    let cfg = SimConfig::from_model(&model);
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(100.0, 200.0, 0.0, 0.0),
        test_config(),
    );
    // A long move, then stop in the middle of it.
    step_blocking(
        &mut d,
        &StepCommand {
            velocity: [20.0, 0.0, 20.0, 0.0],
            duration_s: 5.0,
            settle: false,
        },
    )
    .unwrap();
    while sim.with(|s| s.log().blocks.is_empty()) {
        std::thread::sleep(Duration::from_millis(1));
    }
    std::thread::sleep(Duration::from_millis(5));
    d.stop().expect("stop confirmed within call_timeout");
    // Position is unknown until reconciled; steps are refused meanwhile.
    let e = d
        .step(&StepCommand {
            velocity: [1.0; 4],
            duration_s: 0.1,
            settle: false,
        })
        .unwrap_err();
    assert!(matches!(e, DriverError::Motion(_)), "{e:?}");
    let rec = d.sync(Duration::from_secs(5)).unwrap();
    let x = rec.firmware_steps[0] as f64 / 1600.0;
    assert!(x > 100.0 && x < 200.0, "stopped mid-move at {x}");
    let (stops, enabled) = sim.with(|s| (s.log().quick_stops, s.steppers_enabled()));
    assert!(stops >= 1);
    assert!(enabled, "steppers stay energised in the safe state");
    // Motion resumes from the reconciled position.
    step_blocking(
        &mut d,
        &StepCommand {
            velocity: [1.0, 0.0, 1.0, 0.0],
            duration_s: 0.5,
            settle: true,
        },
    )
    .unwrap();
    let rec2 = d.sync(Duration::from_secs(5)).unwrap();
    assert_eq!(rec2.firmware_steps[0] - rec.firmware_steps[0], 800);
    // Emergency stop halts the firmware and the driver reports it.
    d.estop();
    assert!(matches!(
        d.failure(),
        Some(DriverError::EmergencyStopped | DriverError::FirmwareHalted(_))
    ));
    std::thread::sleep(Duration::from_millis(20));
    assert!(sim.with(|s| s.is_halted()));
    drop(d);
    sim.stop();
}

#[test]
fn drop_leaves_the_board_in_the_safe_state() {
    let model = RobotModel::study_robot();
    let cfg = SimConfig::from_model(&model);
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(100.0, 200.0, 0.0, 0.0),
        test_config(),
    );
    step_blocking(
        &mut d,
        &StepCommand {
            velocity: [20.0, 0.0, 20.0, 0.0],
            duration_s: 5.0,
            settle: false,
        },
    )
    .unwrap();
    d.wait_idle(Duration::from_secs(2)).unwrap();
    drop(d);
    std::thread::sleep(Duration::from_millis(20));
    let (stops, enabled, steps) =
        sim.with(|s| (s.log().quick_stops, s.steppers_enabled(), s.stepper_steps()));
    assert!(stops >= 1);
    assert!(enabled);
    // The 100 mm move was cut short.
    assert!(steps[0] < 200 * 1600, "{steps:?}");
    sim.stop();
}

#[test]
fn stop_under_faults_keeps_line_numbers_consistent() {
    let model = RobotModel::study_robot();
    let mut cfg = SimConfig::from_model(&model);
    cfg.seed = 5;
    cfg.faults.corrupt_line_probability = 0.03;
    cfg.faults.drop_ok_probability = 0.03;
    let (mut d, sim) = connect(
        Link::Memory,
        cfg,
        &sim_position(200.0, 300.0, 0.0, 0.0),
        test_config(),
    );
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    let home = [200.0, 0.0, 300.0, 0.0];
    for round in 0..4 {
        let mut pos = d.commanded_units();
        for _ in 0..60 {
            let cmd = random_step(&mut rng, &pos, &home);
            step_blocking(&mut d, &cmd).unwrap();
            pos = d.commanded_units();
        }
        d.stop().unwrap();
        let rec = d.sync(Duration::from_secs(20)).expect("sync after stop");
        let _ = (round, rec);
        for _ in 0..20 {
            let cmd = random_step(&mut rng, &pos, &home);
            step_blocking(&mut d, &cmd).unwrap();
            pos = d.commanded_units();
        }
        // Nothing lost after the stop: firmware == commanded.
        let rec = d.sync(Duration::from_secs(20)).unwrap();
        assert_eq!(rec.max_mismatch_steps(), 0, "round {round}");
    }
    // Every line number executed once, in order, whatever was dropped by the stops.
    let lines: Vec<u32> = sim.with(|s| {
        s.log()
            .executed
            .iter()
            .filter_map(|e| e.line)
            .filter(|&n| n > 0)
            .collect()
    });
    for (k, n) in lines.iter().enumerate() {
        assert_eq!(*n as usize, k + 1);
    }
    drop(d);
    sim.stop();
}
