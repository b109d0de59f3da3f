//! Observation builder against hand-computed values.

use nav_env::observation::{BOUNDS_MARGIN, build};
use nav_env::{ImageBounds, ObservationBuilder};

fn bounds() -> ImageBounds {
    // Centerline box u 0..100, v 0..200, widened by 10 % per side: u -10..110, v -20..220.
    ImageBounds::from_points([[0.0, 0.0], [100.0, 200.0], [50.0, 10.0]], BOUNDS_MARGIN).unwrap()
}

#[test]
fn bounds_are_widened_by_ten_percent_per_side() {
    let b = bounds();
    assert_eq!(b.low, [-10.0, -20.0]);
    assert_eq!(b.high, [110.0, 220.0]);
    assert_eq!(b.normalise([50.0, 100.0]), [0.0, 0.0]);
    assert_eq!(b.normalise([-10.0, 220.0]), [-1.0, 1.0]);
    // 2 * (20 + 10) / 120 - 1 = -0.5 ; 2 * (80 + 20) / 240 - 1 = -1/6
    let q = b.normalise([20.0, 80.0]);
    assert_eq!(q[0], -0.5);
    assert!((q[1] - (-1.0f32 / 6.0)).abs() < 1e-7);
    // Outside the box: clamped.
    assert_eq!(b.normalise([1000.0, -1000.0]), [1.0, -1.0]);
    assert!(ImageBounds::from_points([[1.0, 1.0], [1.0, 5.0]], 0.1).is_err());
    assert!(ImageBounds::from_points([], 0.1).is_err());
}

#[test]
fn hand_computed_observation_sequence() {
    let mut ob = ObservationBuilder::new(bounds());
    let mut out = [9.0f32; 18];
    let t0 = [[50.0, 100.0], [50.0, 98.0], [50.0, 96.0]];
    ob.observe(&t0, [110.0, -20.0], &mut out);
    let v98 = 2.0 * (98.0 + 20.0) / 240.0 - 1.0;
    let v96 = 2.0 * (96.0 + 20.0) / 240.0 - 1.0;
    let expected0 = [
        0.0, 0.0, 0.0, v98, 0.0, v96, // now
        0.0, 0.0, 0.0, v98, 0.0, v96, // previous = now on the first step
        1.0, -1.0, // target
        0.0, 0.0, 0.0, 0.0, // no previous action
    ];
    for (i, (o, e)) in out.iter().zip(expected0).enumerate() {
        assert!((f64::from(*o) - e).abs() < 1e-6, "index {i}: {o} vs {e}");
    }
    ob.record_action(&[0.5, -1.0, 2.0, f32::NAN]);
    let t1 = [[56.0, 100.0], [55.0, 98.0], [54.0, 96.0]];
    ob.observe(&t1, [110.0, -20.0], &mut out);
    assert_eq!(out[0], 0.1); // 2 * 66 / 120 - 1
    assert_eq!(&out[6..12], &{
        let mut e = [0.0f32; 6];
        e[3] = v98 as f32;
        e[5] = v96 as f32;
        e
    });
    // Previous action: clamped, NaN replaced by 0.
    assert_eq!(&out[14..18], &[0.5, -1.0, 1.0, 0.0]);
    // After reset the history is gone.
    ob.reset();
    ob.observe(&t1, [110.0, -20.0], &mut out);
    assert_eq!(&out[0..6], &out[6..12].to_vec()[..]);
    assert_eq!(&out[14..18], &[0.0; 4]);
}

#[test]
fn stateful_and_stateless_agree() {
    let b = bounds();
    let mut ob = ObservationBuilder::new(b);
    let (p0, p1) = (
        [[1.0, 2.0], [3.0, 4.0], [5.0, 6.0]],
        [[7.0, 8.0], [9.0, 10.0], [11.0, 12.0]],
    );
    let mut a = [0.0f32; 18];
    ob.observe(&p0, [3.0, 3.0], &mut a);
    ob.record_action(&[0.1, 0.2, 0.3, 0.4]);
    ob.observe(&p1, [3.0, 3.0], &mut a);
    let mut s = [0.0f32; 18];
    build(&b, &p1, &p0, [3.0, 3.0], &[0.1, 0.2, 0.3, 0.4], &mut s);
    assert_eq!(a, s);
}
