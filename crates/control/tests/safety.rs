//! The clarabel safety filter against an independent, closed-form solution of the same QP.
//!
//! The feasible set is a box cut by one half-space `v0 - v2 <= g`. The minimiser of
//! `|v - p|^2` over it is the clamp of `p` to the box when the clamp satisfies the half-space;
//! otherwise it lies on the plane `v0 = v2 + g`, where the problem is one-dimensional:
//! `v2 = clamp((p0 - g + p2) / 2, max(lo2, lo0 - g), min(hi2, hi0 - g))`. Rotations (axes 1, 3)
//! are independent clamps.

#![allow(clippy::needless_range_loop)]

use control::safety::{
    FilterError, FilterInput, FilterOutcome, Infeasible, InvalidLimit, OperatorBound, SafetyFilter,
    SafetyLimits, family,
};
use gcode::{Axis, RobotModel};
use proptest::prelude::*;

const DT: f64 = 1.0 / 7.5;

fn robot() -> RobotModel {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/robot/study-robot.toml"
    );
    RobotModel::load(std::path::Path::new(path)).unwrap()
}

fn limits() -> SafetyLimits {
    // Full scale of the simulator (40 mm/s, 180 deg/s); devices of 1500 (wire) and 900 mm.
    SafetyLimits::from_robot(&robot(), [40.0, 180.0, 40.0, 180.0], [1500.0, 900.0])
}

fn closed_form(filter: &SafetyFilter, input: &FilterInput) -> [f64; 4] {
    let t = filter.bounds(input);
    let p = input.desired;
    let mut v = [0.0; 4];
    for i in 0..4 {
        v[i] = p[i].clamp(t.lo[i], t.hi[i]);
    }
    let g = t.gap_bound;
    if v[0] - v[2] > g {
        let lo = t.lo[2].max(t.lo[0] - g);
        let hi = t.hi[2].min(t.hi[0] - g);
        v[2] = ((p[0] - g + p[2]) / 2.0).clamp(lo, hi);
        v[0] = v[2] + g;
    }
    v
}

fn input(desired: [f64; 4], previous: [f64; 4], position: [f64; 4]) -> FilterInput {
    FilterInput {
        desired,
        previous,
        position,
        dt_s: DT,
        operator: OperatorBound::Free,
    }
}

fn assert_admissible(filter: &SafetyFilter, input: &FilterInput, v: &[f64; 4]) {
    let t = filter.bounds(input);
    for i in 0..4 {
        assert!(
            v[i] >= t.lo[i] && v[i] <= t.hi[i],
            "axis {i}: {} not in [{}, {}]",
            v[i],
            t.lo[i],
            t.hi[i]
        );
    }
    assert!(
        v[0] - v[2] <= t.gap_bound + 1e-12,
        "gap: {} > {}",
        v[0] - v[2],
        t.gap_bound
    );
}

#[test]
fn limits_that_are_not_finite_and_ordered_are_refused_naming_the_first() {
    assert_eq!(limits().validate(), Ok(()));
    let refused = |edit: &dyn Fn(&mut SafetyLimits)| {
        let mut l = limits();
        edit(&mut l);
        let err = l.validate().unwrap_err();
        match SafetyFilter::new(l) {
            Err(FilterError::Limit(e)) => assert_eq!(e, err),
            other => panic!("{other:?}"),
        }
        err
    };
    let err = refused(&|l| l.max_speed[1] = -1.0);
    assert_eq!(
        err,
        InvalidLimit::MaxSpeed {
            axis: Axis::WireRotation,
            value: -1.0
        }
    );
    assert_eq!(err.to_string(), "wire-rotation: max speed -1 is not >= 0");
    // The first bad limit is named: axis 0's acceleration before axis 2's speed.
    let err = refused(&|l| {
        l.max_acceleration[0] = 0.0;
        l.max_speed[2] = f64::NAN;
    });
    assert_eq!(
        err,
        InvalidLimit::MaxAcceleration {
            axis: Axis::WireTranslation,
            value: 0.0
        }
    );
    let err = refused(&|l| l.min_position[3] = l.max_position[3] + 1.0);
    assert!(
        matches!(err, InvalidLimit::SoftLimits { axis: Axis::CatheterRotation, min, max } if min > max),
        "{err:?}"
    );
    assert!(
        err.to_string()
            .starts_with("catheter-rotation: soft limits ["),
        "{err}"
    );
    let err = refused(&|l| l.min_carriage_gap_mm = -0.5);
    assert_eq!(err, InvalidLimit::CarriageGap { value: -0.5 });
    assert_eq!(
        err.to_string(),
        "min carriage gap -0.5 mm is not a finite number >= 0"
    );
    let err = refused(&|l| l.screw_origin_mm[1] = f64::INFINITY);
    assert!(
        matches!(err, InvalidLimit::ScrewOrigin { values } if values[1] == f64::INFINITY),
        "{err:?}"
    );
}

#[test]
fn an_admissible_command_passes_unchanged() {
    let mut f = SafetyFilter::new(limits()).unwrap();
    let i = input(
        [10.0, -30.0, 8.0, 90.0],
        [9.0, -20.0, 8.0, 80.0],
        [300.0, 0.0, 300.0, 0.0],
    );
    assert_eq!(f.filter(&i), FilterOutcome::Passed(i.desired));
}

#[test]
fn speed_limit_clamps_each_axis() {
    let mut f = SafetyFilter::new(limits()).unwrap();
    let i = input(
        [55.0, 400.0, 0.0, -500.0],
        [40.0, 180.0, 0.0, -180.0],
        [300.0, 0.0, 300.0, 0.0],
    );
    let FilterOutcome::Limited {
        speeds,
        binding,
        exact,
    } = f.filter(&i)
    else {
        panic!("expected a limited command");
    };
    // Polished to the exact bounds, not 1e-7 inside them.
    assert!(exact);
    assert_eq!(speeds, [40.0, 180.0, 0.0, -180.0]);
    assert_eq!(binding & family::SPEED, family::SPEED);
    assert_eq!(binding & family::GAP, 0);
}

#[test]
fn soft_limit_stops_the_carriage_at_the_limit_not_past_it() {
    let mut f = SafetyFilter::new(limits()).unwrap();
    // Wire translation 2 mm below its 850 mm limit, asked for 40 mm/s: 2 mm / dt = 15 mm/s.
    // The catheter is far ahead so the gap does not bind.
    let i = input(
        [40.0, 0.0, 40.0, 0.0],
        [40.0, 0.0, 40.0, 0.0],
        [848.0, 0.0, 800.0, 0.0],
    );
    let v = f.filter(&i).speeds();
    assert!((v[0] - 2.0 / DT).abs() < 1e-7, "{v:?}");
    assert!((848.0 + v[0] * DT - 850.0).abs() < 1e-9);
    assert!((v[2] - 40.0).abs() < 1e-7);
}

#[test]
fn gap_constraint_shares_the_correction_between_the_carriages() {
    let mut f = SafetyFilter::new(limits()).unwrap();
    // Gap now: (100 + 200) - (0 + 255) = 45 mm; minimum 40: v_w - v_c <= 5 / dt = 37.5 mm/s.
    // Desired: wire +40, catheter -20 (difference 60): both move by 11.25 mm/s.
    let i = input(
        [40.0, 0.0, -20.0, 0.0],
        [40.0, 0.0, -20.0, 0.0],
        [255.0, 0.0, 200.0, 0.0],
    );
    let FilterOutcome::Limited {
        speeds, binding, ..
    } = f.filter(&i)
    else {
        panic!("expected a limited command");
    };
    let want = closed_form(&f, &i);
    assert!(
        (speeds[0] - 28.75).abs() < 1e-6 && (speeds[2] + 8.75).abs() < 1e-6,
        "{speeds:?}"
    );
    for k in 0..4 {
        assert!((speeds[k] - want[k]).abs() < 1e-6);
    }
    assert_eq!(binding, family::GAP);
    let gap_after = (100.0 + 200.0 + speeds[2] * DT) - (255.0 + speeds[0] * DT);
    assert!(gap_after >= 40.0 - 1e-9, "gap {gap_after}");
}

#[test]
fn retract_only_forbids_advancing_but_not_rotating() {
    let mut f = SafetyFilter::new(limits()).unwrap();
    let mut i = input(
        [20.0, 90.0, -10.0, -90.0],
        [0.0; 4],
        [300.0, 0.0, 300.0, 0.0],
    );
    i.operator = OperatorBound::RetractOnly;
    let FilterOutcome::Limited {
        speeds, binding, ..
    } = f.filter(&i)
    else {
        panic!("expected a limited command");
    };
    assert!(speeds[0].abs() < 1e-7 && (speeds[1] - 90.0).abs() < 1e-7);
    assert!((speeds[2] + 10.0).abs() < 1e-7 && (speeds[3] + 90.0).abs() < 1e-7);
    assert_ne!(binding & family::OPERATOR, 0);
}

#[test]
fn infeasible_ticks_hold_and_name_the_constraint() {
    let mut l = limits();
    // A weak wire-translation drive: it cannot brake from 40 mm/s within one tick.
    l.max_acceleration[0] = 10.0;
    let mut f = SafetyFilter::new(l).unwrap();
    // Moving at 40 mm/s, 0.5 mm below the limit: the soft limit needs <= 3.75 mm/s, the
    // acceleration limit allows no less than 40 - 1.33 mm/s.
    let i = input(
        [40.0, 0.0, 40.0, 0.0],
        [40.0, 0.0, 40.0, 0.0],
        [849.5, 0.0, 849.0, 0.0],
    );
    let out = f.filter(&i);
    assert_eq!(out.speeds(), [0.0; 4]);
    match out {
        FilterOutcome::Hold(Infeasible::Axis {
            axis, lower, upper, ..
        }) => {
            assert_eq!(axis, "wire-translation");
            assert_eq!(lower, "acceleration limit");
            assert_eq!(upper, "soft limit");
        }
        other => panic!("expected an axis infeasibility, got {other:?}"),
    }

    // Gap already violated by more than the carriages can fix in one tick at full speed.
    let mut f = SafetyFilter::new(limits()).unwrap();
    let i = input([0.0; 4], [0.0; 4], [400.0, 0.0, 250.0, 0.0]);
    assert!(
        matches!(f.filter(&i), FilterOutcome::Hold(Infeasible::Gap { .. })),
        "{:?}",
        f.filter(&i)
    );

    let mut bad = input(
        [f64::NAN, 0.0, 0.0, 0.0],
        [0.0; 4],
        [300.0, 0.0, 300.0, 0.0],
    );
    assert!(matches!(
        f.filter(&bad),
        FilterOutcome::Hold(Infeasible::BadInput(_))
    ));
    bad.desired[0] = 0.0;
    bad.dt_s = 0.0;
    assert!(matches!(
        f.filter(&bad),
        FilterOutcome::Hold(Infeasible::BadInput("dt"))
    ));
}

#[test]
fn device_length_caps_insertion_and_bad_limits_are_refused() {
    let l = SafetyLimits::from_robot(&robot(), [40.0, 180.0, 40.0, 180.0], [1500.0, 600.0]);
    assert_eq!(l.max_position[0], 850.0);
    assert_eq!(l.max_position[2], 600.0);
    let mut bad = l;
    bad.min_position[3] = 1e9;
    let e = SafetyFilter::new(bad).unwrap_err();
    assert!(e.to_string().contains("catheter-rotation"), "{e}");
}

#[test]
fn same_input_same_bits() {
    let mut a = SafetyFilter::new(limits()).unwrap();
    let mut b = SafetyFilter::new(limits()).unwrap();
    let i = input(
        [40.0, 10.0, -20.0, 0.0],
        [40.0, 0.0, -20.0, 0.0],
        [255.0, 0.0, 200.0, 0.0],
    );
    let first = a.filter(&i);
    // A solve in between must leave no state behind.
    a.filter(&input(
        [-40.0, 0.0, 40.0, 0.0],
        [0.0; 4],
        [10.0, 0.0, 700.0, 0.0],
    ));
    assert_eq!(a.filter(&i), first);
    assert_eq!(b.filter(&i), first);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 400, ..ProptestConfig::default() })]

    #[test]
    fn matches_the_closed_form_solution(
        desired in prop::array::uniform4(-80.0f64..80.0),
        previous in prop::array::uniform4(-40.0f64..40.0),
        wire in 0.0f64..850.0,
        catheter in 0.0f64..850.0,
        rot in prop::array::uniform2(-7250.0f64..7250.0),
        retract in any::<bool>(),
        accel in 20.0f64..2000.0,
    ) {
        let mut l = limits();
        l.max_acceleration[0] = accel;
        l.max_acceleration[2] = accel;
        let mut f = SafetyFilter::new(l).unwrap();
        let mut d = desired;
        d[1] *= 4.0;
        d[3] *= 4.0;
        let mut i = input(d, previous, [wire, rot[0], catheter, rot[1]]);
        if retract {
            i.operator = OperatorBound::RetractOnly;
        }
        match f.filter(&i) {
            FilterOutcome::Passed(v) => {
                prop_assert_eq!(v, d);
                assert_admissible(&f, &i, &v);
            }
            FilterOutcome::Limited { speeds, exact, .. } => {
                assert_admissible(&f, &i, &speeds);
                let want = closed_form(&f, &i);
                let tol = if exact { 1e-9 } else { 1e-5 };
                for k in 0..4 {
                    prop_assert!((speeds[k] - want[k]).abs() < tol * (1.0 + want[k].abs()),
                        "axis {}: clarabel {} vs closed form {}", k, speeds[k], want[k]);
                }
            }
            FilterOutcome::Hold(why) => {
                // Holding is right only when the closed form has no admissible point either.
                let t = f.bounds(&i);
                let box_empty = (0..4).any(|k| t.lo[k] > t.hi[k] + 1e-9 * (1.0 + t.hi[k].abs()));
                let gap_empty = t.lo[0] - t.hi[2] > t.gap_bound + 1e-9 * (1.0 + t.gap_bound.abs());
                prop_assert!(box_empty || gap_empty, "held without cause: {}", why);
            }
        }
    }
}

#[test]
fn polishing_makes_nearly_every_solve_exact() {
    use rand::{RngExt, SeedableRng};
    let mut f = SafetyFilter::new(limits()).unwrap();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let (mut exact, mut limited) = (0, 0);
    for _ in 0..2000 {
        let d: [f64; 4] = std::array::from_fn(|k| {
            rng.random_range(-60.0..60.0) * if k % 2 == 1 { 5.0 } else { 1.0 }
        });
        let pos = [
            rng.random_range(0.0..850.0),
            0.0,
            rng.random_range(0.0..850.0),
            0.0,
        ];
        let i = input(d, [0.0; 4], pos);
        if let FilterOutcome::Limited {
            speeds, exact: e, ..
        } = f.filter(&i)
        {
            limited += 1;
            if e {
                exact += 1;
                assert_eq!(
                    speeds,
                    closed_form(&f, &i),
                    "exact means the closed form to the bit"
                );
            }
        }
    }
    assert!(limited > 500, "{limited}");
    assert!(
        exact as f64 >= 0.99 * limited as f64,
        "{exact} of {limited} polished"
    );
}
