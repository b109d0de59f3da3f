//! Pseudo-terminal specifics: clients can connect one after another to the same simulated
//! board (as `hmmarl robot sim-firmware` serves them), and the board keeps its state.

mod common;

use std::time::Duration;

use common::{PTY_LOCK, SPEEDUP, test_config};
use gcode::transport::{open_serial, spawn_pty_sim};
use gcode::{Driver, RobotModel, SimConfig, StepCommand};

#[test]
fn sequential_clients_share_one_board() {
    let model = RobotModel::study_robot();
    let (path, sim) = {
        let _g = PTY_LOCK.lock().unwrap_or_else(|e| e.into_inner());
        spawn_pty_sim(SimConfig::from_model(&model), SPEEDUP).unwrap()
    };
    sim.with_mut(|s| s.set_position(&[10.0, 100.0, 0.0, 0.0]));
    let mut last = None;
    for round in 0..3 {
        let port = open_serial(&path, 250_000, Duration::from_millis(2))
            .unwrap_or_else(|e| panic!("round {round}: open {path}: {e}"));
        let mut d = Driver::connect(port, model.clone(), test_config()).unwrap();
        if let Some(prev) = last {
            assert_eq!(d.commanded_steps(), prev, "board kept its position");
        }
        d.step(&StepCommand {
            velocity: [10.0, 90.0, 10.0, -90.0],
            duration_s: 0.5,
            settle: false,
        })
        .unwrap();
        let rec = d.sync(Duration::from_secs(5)).unwrap();
        assert_eq!(rec.max_mismatch_steps(), 0);
        last = Some(rec.firmware_steps);
        drop(d);
    }
    assert_eq!(
        last.unwrap()[0],
        (10.0 * 1600.0 + 3.0 * 5.0 * 1600.0) as i64
    );
    sim.stop();
}
