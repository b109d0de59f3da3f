//! Acceptance 3: random command sequences never move an axis past its soft limit nor the
//! carriages closer than the minimum gap, observed on the firmware side (SimMarlin records every
//! block end point; the gap is linear along a block, so end points bound it).

mod common;

use std::time::Duration;

use common::{Link, connect, sim_position, step_blocking, test_config};
use gcode::{Axis, MotionPlanner, RobotModel, SimConfig, StepCommand};
use proptest::prelude::*;

fn arb_step() -> impl Strategy<Value = StepCommand> {
    (
        proptest::array::uniform4(-1.5f64..1.5),
        0.02f64..3.0,
        any::<bool>(),
    )
        .prop_map(|(f, duration_s, settle)| {
            let model = RobotModel::study_robot();
            let mut velocity = [0.0; 4];
            for a in Axis::ALL {
                // Up to 1.5x the speed limit, so limits and the gap are hit often.
                velocity[a.index()] = f[a.index()] * model.axis(a).max_speed_per_s;
            }
            StepCommand {
                velocity,
                duration_s,
                settle: settle && duration_s < 0.3,
            }
        })
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 24, ..ProptestConfig::default() })]

    #[test]
    fn firmware_never_passes_a_limit_or_the_gap(
        wire in 0.0f64..800.0,
        gap_extra in 0.0f64..200.0,
        steps in proptest::collection::vec(arb_step(), 1..30),
    ) {
        let model = RobotModel::study_robot();
        // Start positions that respect the gap: catheter + 100 - wire >= 40.
        let catheter = (wire - 60.0 + gap_extra).clamp(0.0, 850.0);
        prop_assume!(model.carriage_gap_mm(&[wire, 0.0, catheter, 0.0]) >= 40.0);
        let cfg = SimConfig::from_model(&model);
        let (mut d, sim) = connect(
            Link::Memory,
            cfg,
            &sim_position(wire, catheter, 0.0, 0.0),
            test_config(),
        );
        for s in &steps {
            step_blocking(&mut d, s).unwrap();
        }
        d.sync(Duration::from_secs(60)).unwrap();
        let log = sim.with(|s| s.log().clone());
        prop_assert_eq!(log.soft_endstop_clamps, 0, "firmware had to clamp");
        prop_assert_eq!(log.gap_violations, 0, "gap {:?}", log.min_gap_mm);
        let axes = sim.with(|s| s.config().axes.clone());
        for (i, ax) in axes.iter().enumerate() {
            prop_assert!(log.min_position[i] >= ax.min - 1e-9, "{} {}", ax.letter, log.min_position[i]);
            prop_assert!(log.max_position[i] <= ax.max + 1e-9, "{} {}", ax.letter, log.max_position[i]);
        }
        drop(d);
        sim.stop();
    }

    #[test]
    fn planner_never_targets_past_limits(
        steps in proptest::collection::vec(arb_step(), 1..200),
    ) {
        let model = RobotModel::study_robot();
        let mut p = MotionPlanner::new(model.clone());
        p.set_position_steps([160_000, 0, 160_000, 0], [100.0, 0.0, 100.0, 0.0]);
        for s in &steps {
            let mv = p.plan(s).unwrap();
            let mut units = [0.0; 4];
            for a in Axis::ALL {
                let spec = model.axis(a);
                let u = mv.target_steps[a.index()] as f64 / spec.steps_per_unit;
                prop_assert!(u >= spec.min - 1e-9 && u <= spec.max + 1e-9);
                units[a.index()] = u;
            }
            prop_assert!(model.carriage_gap_mm(&units) >= model.min_carriage_gap_mm - 1e-9);
        }
    }
}
