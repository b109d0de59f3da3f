//! A small hand-made anatomy shared by the TSM tests: a straight aorta from the insertion, an
//! arch to the patient's left, and right and left carotids with their internal/external splits.
//! All branches lie in the plane y = 0 except `lsa`, which runs straight posterior (+y) so it
//! projects onto a single point in the frontal view. Projection: frontal, drop y.
#![allow(dead_code)]

use nalgebra::{Point3, Vector3};
use vessel_tree::{Branch, Insertion, TreeParts, VesselTree};

pub fn line(
    name: &str,
    parent: Option<&str>,
    takeoff_mm: f64,
    from: [f64; 3],
    to: [f64; 3],
    n: usize,
    radius_mm: f64,
) -> Branch {
    let a = Point3::from(from);
    let b = Point3::from(to);
    Branch {
        name: name.into(),
        parent: parent.map(Into::into),
        takeoff_mm,
        points_mm: (0..n)
            .map(|i| a + (b - a) * (i as f64 / (n - 1) as f64))
            .collect(),
        radii_mm: vec![radius_mm; n],
    }
}

pub fn test_parts() -> TreeParts {
    TreeParts {
        name: "tsm-test".into(),
        arch_type: None,
        bovine: false,
        branches: vec![
            line(
                "aorta",
                None,
                0.0,
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 300.0],
                31,
                10.0,
            ),
            line(
                "arch",
                Some("aorta"),
                300.0,
                [0.0, 0.0, 300.0],
                [80.0, 0.0, 300.0],
                9,
                12.0,
            ),
            line(
                "rcca",
                Some("arch"),
                20.0,
                [20.0, 0.0, 302.0],
                [20.0, 0.0, 400.0],
                50,
                4.0,
            ),
            line(
                "rica",
                Some("rcca"),
                98.0,
                [18.0, 0.0, 402.0],
                [10.0, 0.0, 480.0],
                40,
                2.5,
            ),
            line(
                "reca",
                Some("rcca"),
                98.0,
                [22.0, 0.0, 402.0],
                [34.0, 0.0, 470.0],
                35,
                2.0,
            ),
            line(
                "lcca",
                Some("arch"),
                50.0,
                [50.0, 0.0, 302.0],
                [56.0, 0.0, 400.0],
                50,
                4.0,
            ),
            line(
                "lsa",
                Some("arch"),
                70.0,
                [70.0, 1.0, 300.0],
                [70.0, 60.0, 300.0],
                30,
                4.0,
            ),
        ],
        insertion: Insertion {
            branch: "aorta".into(),
            point_mm: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, 1.0),
        },
        regions: vec![],
    }
}

pub fn test_tree() -> VesselTree {
    test_parts().build().expect("the test anatomy is valid")
}

pub fn frontal(p: &Point3<f64>) -> [f64; 2] {
    [p.x, p.z]
}

/// Box-Muller normal sample.
///
/// Not `rand_distr::StandardNormal` (issue 15), measured: with the ziggurat's stream seed 11 of
/// `the_vessel_holding_the_tip_is_kept_both_ways_under_noise` flips to the rcca at step 38
/// (10 mm in). Over seeds 0-199 that test's arch phase fails on 20 seeds with this sampler and
/// on 43 with the ziggurat (both samplers check out as N(0, 1) on 2e6 draws), so the test holds
/// for its seed rather than for 0.5 mm noise in general; changing the sampler would hide that
/// behind a re-picked seed.
pub fn normal(rng: &mut impl rand::Rng) -> f64 {
    use rand::RngExt;
    let u1: f64 = rng.random::<f64>().max(1e-300);
    let u2: f64 = rng.random::<f64>();
    (-2.0 * u1.ln()).sqrt() * (2.0 * std::f64::consts::PI * u2).cos()
}
