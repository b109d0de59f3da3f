//! A small hand-made anatomy with the standard task regions, for tests that must not depend on
//! the shipped assets. Straight aorta from the insertion, an arch, both carotids with ICAs.
#![allow(dead_code)]

use nalgebra::{Point3, Vector3};
use vessel_tree::{Branch, Insertion, Region, TreeParts, VesselTree};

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

fn region(name: &str, branch: &str, start_mm: f64, end_mm: f64) -> Region {
    Region {
        name: name.into(),
        branch: branch.into(),
        start_mm,
        end_mm,
    }
}

pub fn test_parts() -> TreeParts {
    TreeParts {
        name: "nav-test".into(),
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
                "lcca",
                Some("arch"),
                50.0,
                [50.0, 0.0, 302.0],
                [56.0, 0.0, 400.0],
                50,
                4.0,
            ),
            line(
                "lica",
                Some("lcca"),
                98.0,
                [56.0, 0.0, 402.0],
                [60.0, 0.0, 480.0],
                40,
                2.5,
            ),
        ],
        insertion: Insertion {
            branch: "aorta".into(),
            point_mm: Point3::new(0.0, 0.0, 0.0),
            direction: Vector3::new(0.0, 0.0, 1.0),
        },
        regions: vec![
            region("insertion", "aorta", 0.0, 10.0),
            region("descending_aorta", "aorta", 200.0, 280.0),
            region("rcca", "rcca", 20.0, 80.0),
            region("lcca", "lcca", 20.0, 80.0),
            region("rica", "rica", 20.0, 60.0),
            region("lica", "lica", 20.0, 60.0),
        ],
    }
}

pub fn test_tree() -> VesselTree {
    test_parts().build().expect("the test anatomy is valid")
}
