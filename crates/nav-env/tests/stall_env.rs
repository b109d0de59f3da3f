//! `EnvOptions::stall_guard`: the robot loop's stall guard applied in the environment (control
//! README, "Stall guard"): held steps do not advance either device, the guard's thresholds are
//! checked when the environment is made, and without it nothing changes.

use control::StallConfig;
use nav_env::{EnvOptions, NavEnv, NavError, SubTask, Task};
use rod_sim::DeviceId;
use vessel_tree::generator::{find_preset, generate_preset};

fn env(stall_guard: Option<StallConfig>) -> NavEnv {
    let tree = generate_preset(&find_preset("patient-01").unwrap()).unwrap();
    let options = EnvOptions {
        stall_guard,
        ..EnvOptions::evaluation()
    };
    NavEnv::new(tree, options).unwrap()
}

#[test]
fn held_steps_advance_no_device_and_the_guard_is_off_by_default() {
    // A guard that a full-speed push trips often: 10 mm of wire must move the tip 9.5 mm in the
    // image (it does not where the route runs towards the camera or the wire bends).
    let guard = StallConfig {
        advance_mm: 10.0,
        min_tip_motion_mm: 9.5,
    };
    let task = Task::Sub(SubTask::A1);
    let push = [1.0f32, 0.2, 1.0, 0.0];
    let mut guarded = env(Some(guard));
    let mut plain = env(None);
    guarded.reset(task, 0).unwrap();
    plain.reset(task, 0).unwrap();
    let mut held = 0;
    let mut diverged = false;
    for k in 0..120 {
        let sim = guarded.simulator().unwrap();
        let before = [DeviceId::Guidewire, DeviceId::Catheter].map(|d| sim.insertion_mm(d));
        let out = guarded.step(&push).unwrap();
        let sim = guarded.simulator().unwrap();
        let after = [DeviceId::Guidewire, DeviceId::Catheter].map(|d| sim.insertion_mm(d));
        if out.info.stall_held {
            held += 1;
            diverged = true;
            for i in 0..2 {
                assert!(
                    after[i] <= before[i] + 1e-9,
                    "step {k}: device {i} advanced"
                );
            }
        }
        let p = plain.step(&push).unwrap();
        assert!(!p.info.stall_held, "no guard, no hold");
        if !diverged {
            // Until the first hold the two environments are the same, bit for bit.
            assert_eq!(
                out.observation.map(f32::to_bits),
                p.observation.map(f32::to_bits)
            );
        }
        if out.terminated || out.truncated || p.terminated || p.truncated {
            break;
        }
    }
    assert!(held > 0, "the guard never held a full-speed push");
}

#[test]
fn thresholds_that_cannot_work_are_refused_when_the_environment_is_made() {
    let tree = generate_preset(&find_preset("patient-01").unwrap()).unwrap();
    for (advance, motion, field) in [
        (0.0, 1.0, "stall_guard.advance_mm"),
        (10.0, 10.0, "stall_guard.min_tip_motion_mm"),
        (10.0, f64::NAN, "stall_guard.min_tip_motion_mm"),
    ] {
        let options = EnvOptions {
            stall_guard: Some(StallConfig {
                advance_mm: advance,
                min_tip_motion_mm: motion,
            }),
            ..EnvOptions::evaluation()
        };
        match NavEnv::new(tree.clone(), options) {
            Err(NavError::BadConfig { field: f, .. }) => assert_eq!(f, field),
            Err(e) => panic!("expected BadConfig for {field}, got {e}"),
            Ok(_) => panic!("{field}: accepted"),
        }
    }
}
