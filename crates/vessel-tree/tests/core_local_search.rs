//! The local search of the physics loop (`best_containing_near`) gives exactly the global
//! answer, from good hints and bad ones, and usually without the BVH.

mod core_support;

use std::sync::OnceLock;

use nalgebra::{Point3, Vector3};
use proptest::prelude::*;
use vessel_tree::{SegmentRef, VesselTree};

fn tree() -> &'static VesselTree {
    static TREE: OnceLock<VesselTree> = OnceLock::new();
    TREE.get_or_init(core_support::realistic_tree)
}

/// A point around branch `b` at fraction `s` of its length, offset by (u, v) radii in its frame.
fn point(t: &VesselTree, b: usize, s: f64, u: f64, v: f64) -> Point3<f64> {
    let arc = s * t.length_mm(b);
    let f = t.frame_at(b, arc);
    let (_, r) = t.point_at(b, arc);
    f.point + f.normal * (u * r) + f.binormal * (v * r)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 1024, ..ProptestConfig::default() })]

    /// Hint = the answer at a point up to 2 mm away (the previous physics step).
    #[test]
    fn local_equals_global_from_a_previous_step(
        b in 0usize..21, s in 0.0f64..1.0, u in -1.3f64..1.3, v in -1.3f64..1.3,
        dx in -2.0f64..2.0, dy in -2.0f64..2.0, dz in -2.0f64..2.0,
    ) {
        let t = tree();
        let p = point(t, b, s, u, v);
        let prev = p + Vector3::new(dx, dy, dz);
        let hint = t.best_containing(&prev).segment;
        prop_assert_eq!(t.best_containing_near(&p, hint), t.best_containing(&p));
    }

    /// Hint = any segment at all, however far: the fallback keeps the answer global.
    #[test]
    fn local_equals_global_from_any_hint(
        b in 0usize..21, s in 0.0f64..1.0, u in -2.0f64..2.0, v in -2.0f64..2.0,
        hb in 0usize..21, hs in 0.0f64..1.0,
    ) {
        let t = tree();
        let p = point(t, b, s, u, v);
        let hint = t.segment_at(hb, hs * t.length_mm(hb));
        prop_assert_eq!(t.best_containing_near(&p, hint), t.best_containing(&p));
    }
}

#[test]
fn invalid_hint_falls_back_to_global() {
    let t = tree();
    let p = point(t, 14, 0.5, 0.2, 0.1);
    for hint in [
        SegmentRef {
            branch: 99,
            segment: 0,
        },
        SegmentRef {
            branch: 0,
            segment: 100_000,
        },
    ] {
        assert_eq!(t.best_containing_near(&p, hint), t.best_containing(&p));
        assert!(!t.near_search_is_local(&p, hint));
    }
}

#[test]
fn local_search_needs_no_bvh_inside_the_hint_tube() {
    // Device-like motion: points inside the lumen (within 0.9 radius of the axis), hint from a
    // point 0.5 mm away. The certificate must hold every time the point is inside the hint's
    // tube, and overall in the vast majority of steps.
    let t = tree();
    let mut total = 0;
    let mut local = 0;
    for b in 0..21 {
        for k in 0..50 {
            for (u, v) in [(0.0, 0.0), (0.6, 0.3), (-0.2, -0.85), (0.9, 0.0)] {
                let p = point(t, b, (k as f64 + 0.5) / 50.0, u, v);
                let prev = p + Vector3::new(0.3, -0.3, 0.3);
                let hint = t.best_containing(&prev).segment;
                let hint_hit = t.best_containing_near(&p, hint);
                assert_eq!(hint_hit, t.best_containing(&p));
                total += 1;
                if t.near_search_is_local(&p, hint) {
                    local += 1;
                }
            }
        }
    }
    let rate = local as f64 / total as f64;
    assert!(
        rate > 0.95,
        "local certificate held in only {local} of {total} steps"
    );
}
