//! The stall guard's rule (control README, "Stall guard") on hand-made sequences.

use control::{Stall, StallConfig, StallConfigError, StallGuard};

fn guard() -> StallGuard {
    StallGuard::new(StallConfig {
        advance_mm: 30.0,
        min_tip_motion_mm: 2.0,
    })
    .unwrap()
}

#[test]
fn thresholds_that_cannot_work_are_refused_by_name() {
    let bad = |a, m| {
        StallGuard::new(StallConfig {
            advance_mm: a,
            min_tip_motion_mm: m,
        })
    };
    assert_eq!(bad(0.0, 1.0).unwrap_err(), StallConfigError::Advance(0.0));
    assert!(matches!(
        bad(f64::NAN, 1.0).unwrap_err(),
        StallConfigError::Advance(_)
    ));
    assert_eq!(
        bad(30.0, 30.0).unwrap_err(),
        StallConfigError::TipMotion(30.0)
    );
    assert_eq!(
        bad(30.0, -1.0).unwrap_err(),
        StallConfigError::TipMotion(-1.0)
    );
    assert_eq!(
        bad(30.0, f64::INFINITY).unwrap_err().to_string(),
        "stall guard: min_tip_motion_mm must be a finite number in (0, advance_mm), got inf"
    );
    assert!(StallConfig::default().validate().is_ok());
}

#[test]
fn a_push_with_a_still_tip_stalls_at_the_advance_threshold() {
    let mut g = guard();
    // 1 mm of wire per frame, the tip wobbling by tracking noise (< 2 mm from the reference).
    for k in 0..30 {
        let tip = [10.0 + 0.3 * ((k % 3) as f64 - 1.0), 5.0];
        assert_eq!(g.observe(100.0 + k as f64, tip), Stall::Moving, "frame {k}");
    }
    match g.observe(130.0, [10.0, 5.0]) {
        Stall::Stalled {
            advance_mm,
            tip_motion_mm,
        } => {
            assert_eq!(advance_mm, 30.0);
            assert!(tip_motion_mm < 2.0);
        }
        s => panic!("expected a stall, got {s:?}"),
    }
    // Still stalled while held there, and the message names both figures.
    let s = g.observe(130.0, [10.5, 5.0]);
    assert_eq!(
        s.to_string(),
        "guidewire stalled: its axis advanced 30.0 mm while the tracked tip moved 0.8 mm"
    );
    assert_eq!(g.advance_without_motion_mm(), 30.0);
}

#[test]
fn tip_motion_retraction_and_reset_start_a_new_reference() {
    let mut g = guard();
    g.observe(0.0, [0.0, 0.0]);
    assert_eq!(g.observe(29.0, [0.0, 1.9]), Stall::Moving);
    // The tip moves 2 mm: a new reference at 29 mm.
    assert_eq!(g.observe(29.5, [0.0, 2.0]), Stall::Moving);
    assert_eq!(g.observe(58.0, [0.0, 2.0]), Stall::Moving);
    assert!(matches!(g.observe(59.5, [0.0, 2.0]), Stall::Stalled { .. }));
    // Pulling back clears it, and a push may take back only what was pulled: the wire beyond
    // the place where the tip last moved stays within 30 mm, however the agent alternates.
    assert_eq!(g.observe(55.0, [0.0, 2.0]), Stall::Moving);
    assert!(matches!(g.observe(59.5, [0.0, 2.0]), Stall::Stalled { .. }));
    // Back behind the reference: it follows the wire down, and the next push gets 30 mm.
    assert_eq!(g.observe(20.0, [0.0, 2.0]), Stall::Moving);
    assert_eq!(g.observe(49.0, [0.0, 2.0]), Stall::Moving);
    assert!(matches!(g.observe(50.0, [0.0, 2.0]), Stall::Stalled { .. }));
    g.reset();
    assert_eq!(g.advance_without_motion_mm(), 0.0);
    assert_eq!(g.observe(500.0, [0.0, 2.0]), Stall::Moving);
    assert_eq!(g.observe(529.0, [0.0, 2.0]), Stall::Moving);
    // Rotating in place (no axis advance) never stalls.
    for _ in 0..100 {
        assert_eq!(g.observe(529.0, [0.0, 2.0]), Stall::Moving);
    }
}

#[test]
fn non_finite_inputs_are_ignored() {
    let mut g = guard();
    g.observe(0.0, [0.0, 0.0]);
    assert_eq!(g.observe(f64::NAN, [0.0, 0.0]), Stall::Moving);
    assert_eq!(g.observe(40.0, [f64::INFINITY, 0.0]), Stall::Moving);
    // The reference survived them.
    assert!(matches!(g.observe(40.0, [0.0, 0.0]), Stall::Stalled { .. }));
}
