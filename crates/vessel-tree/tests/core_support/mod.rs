//! Hand-built trees shared by the core tests.
#![allow(dead_code)]

use nalgebra::{Point3, Vector3};
use vessel_tree::{Branch, Insertion, Region, TreeParts, VesselTree};

/// A straight polyline from `a` to `b` with `n` points and a linear radius `ra -> rb`.
pub fn straight(
    name: &str,
    parent: Option<&str>,
    takeoff_mm: f64,
    a: [f64; 3],
    b: [f64; 3],
    n: usize,
    ra: f64,
    rb: f64,
) -> Branch {
    let a = Point3::from(a);
    let b = Point3::from(b);
    let points_mm = (0..n)
        .map(|i| a + (b - a) * (i as f64 / (n - 1) as f64))
        .collect();
    let radii_mm = (0..n)
        .map(|i| ra + (rb - ra) * (i as f64 / (n - 1) as f64))
        .collect();
    Branch {
        name: name.to_owned(),
        parent: parent.map(str::to_owned),
        takeoff_mm,
        points_mm,
        radii_mm,
    }
}

/// A "Y" tree: trunk along +z (0 to 100 mm, radius 10), `right` from z = 60 mm going -x
/// (50 mm, radius 3), `left` from the trunk end going +x (40 mm, radius 4), and `twig` from
/// `right` at 20 mm going +y (15 mm, radius 1.5).
pub fn y_parts() -> TreeParts {
    TreeParts {
        name: "y-tree".to_owned(),
        arch_type: None,
        bovine: false,
        branches: vec![
            straight(
                "trunk",
                None,
                0.0,
                [0.0, 0.0, 0.0],
                [0.0, 0.0, 100.0],
                101,
                10.0,
                10.0,
            ),
            straight(
                "right",
                Some("trunk"),
                60.0,
                [0.0, 0.0, 60.0],
                [-50.0, 0.0, 60.0],
                51,
                3.0,
                3.0,
            ),
            straight(
                "left",
                Some("trunk"),
                100.0,
                [0.0, 0.0, 100.0],
                [40.0, 0.0, 100.0],
                41,
                4.0,
                4.0,
            ),
            straight(
                "twig",
                Some("right"),
                20.0,
                [-20.0, 0.0, 60.0],
                [-20.0, 15.0, 60.0],
                16,
                1.5,
                1.5,
            ),
        ],
        insertion: Insertion {
            branch: "trunk".to_owned(),
            point_mm: Point3::new(0.0, 0.0, 1.0),
            direction: Vector3::z(),
        },
        regions: vec![
            Region {
                name: "insertion".to_owned(),
                branch: "trunk".to_owned(),
                start_mm: 0.0,
                end_mm: 10.0,
            },
            Region {
                name: "right_mid".to_owned(),
                branch: "right".to_owned(),
                start_mm: 10.0,
                end_mm: 30.0,
            },
        ],
    }
}

pub fn y_tree() -> VesselTree {
    y_parts().build().expect("the Y tree is valid")
}
