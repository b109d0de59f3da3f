//! Geometric queries against hand-computed cases: a straight tube, a bend, a bifurcation, a
//! tapered tube; frames; path lengths on a known tree.

mod core_support;

use core_support::{straight, y_tree};
use nalgebra::{Point3, Vector3};
use vessel_tree::{Branch, Insertion, SegmentRef, TreeLocation, TreeParts, VesselTree};

fn close(a: f64, b: f64) -> bool {
    (a - b).abs() < 1e-9
}

fn close_v(a: &Vector3<f64>, b: &Vector3<f64>) -> bool {
    (a - b).norm() < 1e-9
}

fn single(branch: Branch) -> VesselTree {
    let p0 = branch.points_mm[0];
    let p1 = branch.points_mm[1];
    TreeParts {
        name: "single".into(),
        arch_type: None,
        bovine: false,
        insertion: Insertion {
            branch: branch.name.clone(),
            point_mm: p0,
            direction: (p1 - p0).normalize(),
        },
        branches: vec![branch],
        regions: vec![],
    }
    .build()
    .unwrap()
}

/// An L-shaped vessel: (0,0,0) -> (10,0,0) -> (10,10,0), radius 2.
fn bend() -> VesselTree {
    single(Branch {
        name: "bend".into(),
        parent: None,
        takeoff_mm: 0.0,
        points_mm: vec![
            Point3::new(0.0, 0.0, 0.0),
            Point3::new(10.0, 0.0, 0.0),
            Point3::new(10.0, 10.0, 0.0),
        ],
        radii_mm: vec![2.0, 2.0, 2.0],
    })
}

#[test]
fn straight_tube_nearest_and_clearance() {
    let t = y_tree();
    let trunk = t.branch_id("trunk").unwrap();
    let h = t.nearest(&Point3::new(3.0, 4.0, 50.5));
    assert_eq!(
        h.segment,
        SegmentRef {
            branch: trunk,
            segment: 50
        }
    );
    assert!(close(h.t, 0.5));
    assert_eq!(h.point, Point3::new(0.0, 0.0, 50.5));
    assert!(close(h.distance_mm, 5.0));
    assert!(close(h.radius_mm, 10.0));
    assert!(close(h.arclength_mm, 50.5));
    assert!(close(h.clearance_mm(), 5.0));
    assert!(close(t.lumen_clearance(&Point3::new(3.0, 4.0, 50.5)), 5.0));
    assert!(t.inside_lumen(&Point3::new(0.0, 9.9, 30.0)));
    assert!(!t.inside_lumen(&Point3::new(0.0, 10.1, 30.0)));
    assert!(close(
        t.lumen_clearance(&Point3::new(0.0, -13.0, 30.0)),
        -3.0
    ));
    // Below the first point: the closest point is the end (ball cap of radius 10).
    let h = t.nearest(&Point3::new(0.0, 0.0, -4.0));
    assert_eq!(
        h.segment,
        SegmentRef {
            branch: trunk,
            segment: 0
        }
    );
    assert!(close(h.t, 0.0) && close(h.distance_mm, 4.0) && close(h.arclength_mm, 0.0));
}

#[test]
fn ties_go_to_the_lowest_segment() {
    // (0, 0, 104) is 4 mm from the trunk's last point and from "left"'s first point (the same
    // point); the trunk is branch 0 so it wins, and its last segment is the only one that close.
    let t = y_tree();
    let h = t.nearest(&Point3::new(0.0, 0.0, 104.0));
    assert_eq!(
        h.segment,
        SegmentRef {
            branch: 0,
            segment: 99
        }
    );
    assert!(close(h.t, 1.0));
}

#[test]
fn tapered_tube_interpolates_radius() {
    let t = single(straight(
        "cone",
        None,
        0.0,
        [0.0, 0.0, 0.0],
        [0.0, 0.0, 40.0],
        5,
        6.0,
        2.0,
    ));
    let h = t.best_containing(&Point3::new(1.0, 0.0, 15.0));
    assert_eq!(h.segment.segment, 1);
    assert!(close(h.t, 0.5));
    assert!(close(h.radius_mm, 4.5));
    assert!(close(h.clearance_mm(), 3.5));
    let (p, r) = t.point_at(0, 25.0);
    assert_eq!(p, Point3::new(0.0, 0.0, 25.0));
    assert!(close(r, 3.5));
    // Clamped.
    assert_eq!(t.point_at(0, 99.0), (Point3::new(0.0, 0.0, 40.0), 2.0));
    assert_eq!(t.point_at(0, -3.0), (Point3::new(0.0, 0.0, 0.0), 6.0));
}

#[test]
fn bend_nearest_inner_and_outer_corner() {
    let t = bend();
    // Inner side, closer to the first leg.
    let h = t.nearest(&Point3::new(8.0, 1.5, 0.0));
    assert_eq!(h.segment.segment, 0);
    assert_eq!(h.point, Point3::new(8.0, 0.0, 0.0));
    assert!(close(h.distance_mm, 1.5));
    // Closer to the second leg.
    let h = t.nearest(&Point3::new(8.5, 6.0, 0.0));
    assert_eq!(h.segment.segment, 1);
    assert!(close(h.arclength_mm, 16.0));
    assert!(close(h.distance_mm, 1.5));
    // Outer corner: both legs' closest point is the corner; the first segment wins the tie.
    let h = t.nearest(&Point3::new(11.0, -1.0, 0.0));
    assert_eq!(h.segment.segment, 0);
    assert!(close(h.t, 1.0));
    assert!(close(h.distance_mm, 2f64.sqrt()));
    assert!(t.inside_lumen(&Point3::new(11.0, -1.0, 0.0)));
    assert!(close(
        t.lumen_clearance(&Point3::new(12.0, -1.5, 0.0)),
        -0.5
    ));
}

#[test]
fn inside_lumen_at_a_bifurcation() {
    let t = y_tree();
    let trunk = t.branch_id("trunk").unwrap();
    let right = t.branch_id("right").unwrap();
    // 12 mm from the trunk axis (outside its radius 10) but on the right branch's axis.
    let p = Point3::new(-12.0, 0.0, 60.0);
    let h = t.best_containing(&p);
    assert_eq!(h.segment.branch, right);
    assert!(close(h.clearance_mm(), 3.0));
    assert!(t.inside_lumen(&p));
    // The nearest centerline point is also the right branch's.
    assert_eq!(t.nearest(&p).segment.branch, right);
    // Inside the trunk near the junction: the trunk has more room (1.0 vs 0.5).
    let p = Point3::new(-9.0, 0.0, 62.5);
    let h = t.best_containing(&p);
    assert_eq!(h.segment.branch, trunk);
    assert!(close(h.clearance_mm(), 1.0));
    // ...although the right branch's centerline is nearer (2.5 mm vs 9 mm).
    assert_eq!(t.nearest(&p).segment.branch, right);
    // In the notch between trunk wall and branch wall: outside both tubes.
    let p = Point3::new(-11.0, 0.0, 63.5);
    assert!(!t.inside_lumen(&p));
    assert!(close(t.lumen_clearance(&p), -0.5));
    // Beyond the trunk wall, on neither tube.
    assert!(!t.inside_lumen(&Point3::new(-11.0, 0.0, 70.0)));
}

#[test]
fn frames_on_a_straight_tube_and_a_bend() {
    let t = y_tree();
    let f = t.frame_at(0, 42.0);
    assert_eq!(f.point, Point3::new(0.0, 0.0, 42.0));
    assert!(close_v(&f.tangent, &Vector3::z()));
    assert!(close(f.normal.dot(&f.tangent), 0.0) && close(f.normal.norm(), 1.0));
    assert!(close_v(&f.binormal, &f.tangent.cross(&f.normal)));
    // Parallel transport on a straight tube: the normal does not turn.
    assert!(close_v(
        &t.frame_at(0, 5.0).normal,
        &t.frame_at(0, 95.0).normal
    ));

    let b = bend();
    let start = b.frame_at(0, 0.0);
    assert!(close_v(&start.tangent, &Vector3::x()));
    // The world axis least aligned with +x is y (ties to the first candidate after x).
    assert!(close_v(&start.normal, &Vector3::y()));
    // At the corner the tangent is the mean direction.
    let corner = b.frame_at(0, 10.0);
    assert!(close_v(
        &corner.tangent,
        &Vector3::new(1.0, 1.0, 0.0).normalize()
    ));
    // After the bend the normal has been rotated with the tangent (about z): y -> -x.
    let end = b.frame_at(0, 20.0);
    assert!(close_v(&end.tangent, &Vector3::y()));
    assert!(close_v(&end.normal, &-Vector3::x()));
    assert!(close_v(&end.binormal, &Vector3::z()));
    // Continuity: small steps in arc length give small changes of the normal.
    let mut prev = b.frame_at(0, 0.0).normal;
    for k in 1..=200 {
        let n = b.frame_at(0, k as f64 * 0.1).normal;
        assert!(
            (n - prev).norm() < 0.2,
            "normal jumps at s = {}",
            k as f64 * 0.1
        );
        prev = n;
    }
}

#[test]
fn frames_are_orthonormal_everywhere_on_a_tortuous_tree() {
    let t = core_support::realistic_tree();
    for b in 0..t.branches().len() {
        let len = t.length_mm(b);
        let mut prev: Option<Vector3<f64>> = None;
        for k in 0..=400 {
            let f = t.frame_at(b, len * k as f64 / 400.0);
            assert!(close(f.tangent.norm(), 1.0) && close(f.normal.norm(), 1.0));
            assert!(f.tangent.dot(&f.normal).abs() < 1e-9);
            if let Some(p) = prev {
                assert!(
                    (f.normal - p).norm() < 0.3,
                    "branch {b} normal jumps at step {k}"
                );
            }
            prev = Some(f.normal);
        }
    }
}

#[test]
fn path_length_on_the_y_tree() {
    let t = y_tree();
    let id = |n: &str| t.branch_id(n).unwrap();
    let loc = |n: &str, s: f64| TreeLocation {
        branch: id(n),
        arclength_mm: s,
    };
    // trunk 10 -> 60 (50) + right 0 -> 20 (20) + twig 0 -> 5 (5).
    let (a, b) = (loc("trunk", 10.0), loc("twig", 5.0));
    assert!(close(t.path_length(&a, &b), 75.0));
    assert!(close(t.path_length(&b, &a), 75.0));
    assert_eq!(
        t.branch_path(&a, &b),
        vec![id("trunk"), id("right"), id("twig")]
    );
    assert_eq!(
        t.branch_path(&b, &a),
        vec![id("twig"), id("right"), id("trunk")]
    );
    // left 10 -> 0 (10) + trunk 100 -> 60 (40) + right 0 -> 20 (20) + twig 0 -> 5 (5).
    let c = loc("left", 10.0);
    assert!(close(t.path_length(&c, &b), 75.0));
    assert_eq!(
        t.branch_path(&c, &b),
        vec![id("left"), id("trunk"), id("right"), id("twig")]
    );
    // Siblings: right 30 -> 0 (30) + trunk 60 -> 100 (40) + left 0 -> 10 (10).
    assert!(close(t.path_length(&loc("right", 30.0), &c), 80.0));
    // Same branch.
    assert!(close(
        t.path_length(&loc("right", 30.0), &loc("right", 12.5)),
        17.5
    ));
    assert_eq!(
        t.branch_path(&loc("right", 30.0), &loc("right", 12.5)),
        vec![id("right")]
    );
    assert_eq!(t.path_length(&a, &a), 0.0);
    // Past the take-off on the same parent: right 20 -> 0 + trunk 60 -> 90.
    assert!(close(
        t.path_length(&loc("right", 20.0), &loc("trunk", 90.0)),
        50.0
    ));
    // Arc lengths are clamped to the branch.
    assert!(close(
        t.path_length(&loc("twig", 500.0), &loc("twig", 0.0)),
        15.0
    ));
    // Point-based: projected with `nearest`.
    let p = Point3::new(1.0, 0.0, 10.0);
    let q = Point3::new(-20.0, 5.0, 60.5);
    assert!(close(t.path_length_between(&p, &q), 75.0));
    assert_eq!(
        t.branch_path_between(&p, &q),
        vec![id("trunk"), id("right"), id("twig")]
    );
    assert_eq!(
        t.locate(&q),
        TreeLocation {
            branch: id("twig"),
            arclength_mm: 5.0
        }
    );
}

#[test]
fn path_length_counts_the_junction_gap() {
    // A side branch starting 2 mm off the trunk centerline (inside the radius 10).
    let parts = TreeParts {
        name: "gap".into(),
        arch_type: None,
        bovine: false,
        branches: vec![
            straight(
                "trunk",
                None,
                0.0,
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 100.0],
                11,
                10.0,
                10.0,
            ),
            straight(
                "side",
                Some("trunk"),
                50.0,
                [-2.0, 0.0, 50.0],
                [-30.0, 0.0, 50.0],
                8,
                3.0,
                3.0,
            ),
        ],
        insertion: Insertion {
            branch: "trunk".into(),
            point_mm: Point3::new(0.0, 0.0, 1.0),
            direction: Vector3::z(),
        },
        regions: vec![],
    };
    let t = parts.build().unwrap();
    assert!(close(t.junction_gap_mm(1), 2.0));
    assert_eq!(t.junction_gap_mm(0), 0.0);
    let a = TreeLocation {
        branch: 0,
        arclength_mm: 0.0,
    };
    let b = TreeLocation {
        branch: 1,
        arclength_mm: 28.0,
    };
    assert!(close(t.path_length(&a, &b), 50.0 + 2.0 + 28.0));
}

#[test]
fn queries_match_brute_force_on_a_tortuous_tree() {
    let t = core_support::realistic_tree();
    // A deterministic cloud of points around every branch (inside and outside the lumen).
    let mut checked = 0;
    let mut inside = 0;
    for b in 0..t.branches().len() {
        let len = t.length_mm(b);
        for k in 0..40 {
            let f = t.frame_at(b, len * (k as f64 + 0.37) / 40.0);
            let (_, r) = t.point_at(b, len * (k as f64 + 0.37) / 40.0);
            for (u, v) in [(0.3, 0.1), (-0.9, 0.4), (0.2, -1.3), (1.7, 0.9)] {
                let p = f.point + f.normal * (u * r) + f.binormal * (v * r);
                let (near, best) = core_support::brute_force(&t, &p);
                let h = t.nearest(&p);
                assert_eq!(
                    (h.segment.branch, h.segment.segment, h.t),
                    near,
                    "nearest at {p:?}"
                );
                let h = t.best_containing(&p);
                assert_eq!(
                    (h.segment.branch, h.segment.segment, h.t),
                    best,
                    "best at {p:?}"
                );
                // The early-exit inside test agrees with the full maximum.
                assert_eq!(
                    t.inside_lumen(&p),
                    t.lumen_clearance(&p) > 0.0,
                    "inside at {p:?}"
                );
                inside += usize::from(t.inside_lumen(&p));
                checked += 1;
            }
        }
    }
    assert_eq!(checked, 21 * 40 * 4);
    // Both cases occur (offsets up to ~2 radii put some points outside).
    assert!(
        inside > checked / 4 && inside < checked,
        "{inside} of {checked} inside"
    );
}

#[test]
fn segment_at_finds_the_segment_of_an_arclength() {
    let t = y_tree();
    assert_eq!(
        t.segment_at(0, 42.5),
        SegmentRef {
            branch: 0,
            segment: 42
        }
    );
    assert_eq!(
        t.segment_at(0, 100.0),
        SegmentRef {
            branch: 0,
            segment: 99
        }
    );
    assert_eq!(
        t.segment_at(0, -1.0),
        SegmentRef {
            branch: 0,
            segment: 0
        }
    );
}

#[test]
fn trees_can_be_shared_between_threads() {
    fn assert_send_sync<T: Send + Sync>() {}
    assert_send_sync::<VesselTree>();
}

#[test]
fn non_finite_points_do_not_panic() {
    let t = y_tree();
    for p in [
        Point3::new(f64::NAN, 0.0, 0.0),
        Point3::new(0.0, f64::INFINITY, 0.0),
        Point3::new(f64::NEG_INFINITY, f64::NAN, 1.0),
    ] {
        let h = t.nearest(&p);
        assert!(!h.distance_mm.is_finite());
        assert!(!t.inside_lumen(&p));
        assert!(!t.lumen_clearance(&p).is_finite());
        let hint = SegmentRef {
            branch: 1,
            segment: 3,
        };
        assert!(!t.best_containing_near(&p, hint).distance_mm.is_finite());
        let _ = t.locate(&p);
    }
}

/// FNV-1a over the bits of every query result on a grid around the Y tree: pins the numerics
/// (operation order, no fused multiply-add, tie rules) so any change to them is deliberate.
/// Only IEEE-exact operations are involved (no trigonometry), so the value is portable.
#[test]
fn golden_query_bits() {
    let t = y_tree();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    let mut eat = |x: u64| {
        for b in x.to_le_bytes() {
            h ^= b as u64;
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    };
    for i in 0..12 {
        for j in 0..6 {
            for k in 0..12 {
                let p = Point3::new(
                    -55.0 + 9.7 * i as f64,
                    -13.0 + 5.3 * j as f64,
                    -5.0 + 9.9 * k as f64,
                );
                for hit in [t.nearest(&p), t.best_containing(&p)] {
                    eat(hit.segment.branch as u64);
                    eat(hit.segment.segment as u64);
                    for x in [
                        hit.t,
                        hit.radius_mm,
                        hit.distance_mm,
                        hit.arclength_mm,
                        hit.point.x,
                        hit.point.y,
                        hit.point.z,
                    ] {
                        eat(x.to_bits());
                    }
                }
                let loc = t.locate(&p);
                eat(t
                    .path_length(
                        &loc,
                        &TreeLocation {
                            branch: 3,
                            arclength_mm: 7.0,
                        },
                    )
                    .to_bits());
            }
        }
    }
    for b in 0..t.branches().len() {
        let f = t.frame_at(b, 3.3);
        for x in [f.tangent, f.normal, f.binormal] {
            eat(x.x.to_bits());
            eat(x.y.to_bits());
            eat(x.z.to_bits());
        }
    }
    assert_eq!(h, 0xfb57_b5c9_39ab_77e8, "golden hash changed: {h:#018x}");
}
