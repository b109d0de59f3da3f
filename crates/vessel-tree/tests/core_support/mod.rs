//! Hand-built trees shared by the core tests.
#![allow(dead_code)]

use nalgebra::{Point3, Vector3};
use vessel_tree::{Branch, Insertion, Region, TreeParts, VesselTree};

#[allow(clippy::too_many_arguments)]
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

/// Samples `f(u)`, `u` in [0, 1], at `n` points; radii linear `ra -> rb`.
fn curve(
    name: &str,
    parent: Option<(&str, f64)>,
    n: usize,
    ra: f64,
    rb: f64,
    f: impl Fn(f64) -> Point3<f64>,
) -> Branch {
    let points_mm = (0..n).map(|i| f(i as f64 / (n - 1) as f64)).collect();
    let radii_mm = (0..n)
        .map(|i| ra + (rb - ra) * (i as f64 / (n - 1) as f64))
        .collect();
    Branch {
        name: name.to_owned(),
        parent: parent.map(|p| p.0.to_owned()),
        takeoff_mm: parent.map_or(0.0, |p| p.1),
        points_mm,
        radii_mm,
    }
}

fn length(b: &Branch) -> f64 {
    b.points_mm.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Point on `b` at the given fraction of its length.
fn at(b: &Branch, frac: f64) -> (Point3<f64>, f64) {
    let target = frac * length(b);
    let mut s = 0.0;
    for w in b.points_mm.windows(2) {
        let l = (w[1] - w[0]).norm();
        if s + l >= target {
            return (w[0] + (w[1] - w[0]) * ((target - s) / l), target);
        }
        s += l;
    }
    (*b.points_mm.last().unwrap(), length(b))
}

/// A tortuous straight-ish vessel from `a` along `dir` for `len` mm, with a sinusoidal wiggle of
/// `amp` mm and `waves` periods, sampled every ~`spacing` mm.
#[allow(clippy::too_many_arguments)]
fn vessel(
    name: &str,
    parent: &Branch,
    frac: f64,
    dir: Vector3<f64>,
    len: f64,
    amp: f64,
    waves: f64,
    spacing: f64,
    ra: f64,
    rb: f64,
) -> Branch {
    let (a, takeoff) = at(parent, frac);
    let d = dir.normalize();
    let side = if d.x.abs() < 0.9 {
        Vector3::x()
    } else {
        Vector3::y()
    };
    let e1 = (side - d * d.dot(&side)).normalize();
    let e2 = d.cross(&e1);
    let n = (len / spacing).round() as usize + 1;
    curve(name, Some((&parent.name, takeoff)), n, ra, rb, move |u| {
        let w = std::f64::consts::TAU * waves * u;
        a + d * (len * u) + e1 * (amp * w.sin()) + e2 * (0.5 * amp * (1.0 - w.cos()))
    })
}

/// A hand-made full-length anatomy (21 branches, femoral to ICA, 1 mm spacing in the branches
/// and 2 mm in the aorta, ~1900 segments): realistic sizes for queries and benchmarks, not a
/// patient.
pub fn realistic_parts() -> TreeParts {
    use std::f64::consts::PI;
    let rcf = curve("right_common_femoral", None, 101, 4.0, 4.0, |u| {
        Point3::new(-80.0 + 10.0 * u, 5.0 * (PI * u).sin(), -150.0 + 100.0 * u)
    });
    let rei = vessel(
        "right_external_iliac",
        &rcf,
        1.0,
        Vector3::new(0.25, 0.0, 1.0),
        70.0,
        3.0,
        1.0,
        1.0,
        3.8,
        4.0,
    );
    let rci = vessel(
        "right_common_iliac",
        &rei,
        1.0,
        Vector3::new(1.0, 0.1, 0.8),
        60.0,
        2.0,
        0.5,
        1.0,
        4.2,
        4.6,
    );
    let abd = vessel(
        "abdominal_aorta",
        &rci,
        1.0,
        Vector3::new(0.0, 0.05, 1.0),
        140.0,
        4.0,
        0.5,
        2.0,
        9.0,
        10.0,
    );
    let lci = vessel(
        "left_common_iliac",
        &abd,
        0.0,
        Vector3::new(1.0, 0.0, -0.8),
        60.0,
        2.0,
        0.5,
        1.0,
        4.5,
        4.2,
    );
    let lei = vessel(
        "left_external_iliac",
        &lci,
        1.0,
        Vector3::new(0.25, 0.0, -1.0),
        70.0,
        3.0,
        1.0,
        1.0,
        4.0,
        3.8,
    );
    let lcf = vessel(
        "left_common_femoral",
        &lei,
        1.0,
        Vector3::new(0.1, 0.0, -1.0),
        100.0,
        3.0,
        0.5,
        1.0,
        4.0,
        4.0,
    );
    let desc = vessel(
        "descending_thoracic_aorta",
        &abd,
        1.0,
        Vector3::new(0.05, 0.1, 1.0),
        200.0,
        5.0,
        0.5,
        2.0,
        10.0,
        11.5,
    );
    let (start, _) = at(&desc, 1.0);
    let center = start + Vector3::new(-12.0, -28.0, 0.0);
    let to_start = start - center;
    let rad = to_start.norm();
    let arch = curve(
        "aortic_arch",
        Some(("descending_thoracic_aorta", length(&desc))),
        56,
        12.0,
        13.5,
        move |u| {
            let a = PI * u;
            center + to_start * a.cos() + Vector3::z() * (rad * a.sin())
        },
    );
    let asc = vessel(
        "ascending_aorta",
        &arch,
        1.0,
        Vector3::new(0.0, -0.2, -1.0),
        60.0,
        2.0,
        0.5,
        2.0,
        14.0,
        14.0,
    );
    let lsa = vessel(
        "lsa",
        &arch,
        0.3,
        Vector3::new(0.6, 0.0, 1.0),
        60.0,
        3.0,
        1.0,
        1.0,
        4.5,
        4.0,
    );
    let lcca = vessel(
        "lcca",
        &arch,
        0.5,
        Vector3::new(0.05, 0.0, 1.0),
        120.0,
        4.0,
        1.5,
        1.0,
        3.8,
        3.4,
    );
    let bct = vessel(
        "bct",
        &arch,
        0.72,
        Vector3::new(-0.4, 0.0, 1.0),
        40.0,
        1.5,
        0.5,
        1.0,
        6.0,
        5.5,
    );
    let rsa = vessel(
        "rsa",
        &bct,
        1.0,
        Vector3::new(-1.0, 0.0, 0.3),
        60.0,
        3.0,
        1.0,
        1.0,
        4.5,
        4.0,
    );
    let rcca = vessel(
        "rcca",
        &bct,
        1.0,
        Vector3::new(-0.05, 0.0, 1.0),
        110.0,
        5.0,
        1.5,
        1.0,
        3.8,
        3.4,
    );
    let rica = vessel(
        "rica",
        &rcca,
        1.0,
        Vector3::new(0.0, 0.2, 1.0),
        90.0,
        6.0,
        2.0,
        1.0,
        2.6,
        2.4,
    );
    let reca = vessel(
        "reca",
        &rcca,
        1.0,
        Vector3::new(-0.3, -0.4, 1.0),
        60.0,
        3.0,
        1.0,
        1.0,
        2.1,
        1.9,
    );
    let lica = vessel(
        "lica",
        &lcca,
        1.0,
        Vector3::new(0.0, 0.2, 1.0),
        90.0,
        6.0,
        2.0,
        1.0,
        2.6,
        2.4,
    );
    let leca = vessel(
        "leca",
        &lcca,
        1.0,
        Vector3::new(0.3, -0.4, 1.0),
        60.0,
        3.0,
        1.0,
        1.0,
        2.1,
        1.9,
    );
    let rva = vessel(
        "right_vertebral",
        &rsa,
        0.3,
        Vector3::new(0.1, 0.3, 1.0),
        120.0,
        4.0,
        2.0,
        1.0,
        1.8,
        1.6,
    );
    let lva = vessel(
        "left_vertebral",
        &lsa,
        0.3,
        Vector3::new(-0.1, 0.3, 1.0),
        120.0,
        4.0,
        2.0,
        1.0,
        1.8,
        1.6,
    );
    let region = |name: &str, branch: &Branch, a: f64, b: f64| Region {
        name: name.to_owned(),
        branch: branch.name.clone(),
        start_mm: a * length(branch),
        end_mm: b * length(branch),
    };
    let regions = vec![
        region("insertion", &rcf, 0.0, 0.1),
        region("descending_aorta", &desc, 0.3, 0.8),
        region("rcca", &rcca, 0.3, 0.7),
        region("lcca", &lcca, 0.3, 0.7),
        region("rica", &rica, 0.4, 0.9),
        region("lica", &lica, 0.4, 0.9),
    ];
    let ins = rcf.points_mm[1];
    let dir = (rcf.points_mm[2] - rcf.points_mm[1]).normalize();
    TreeParts {
        name: "realistic-synthetic".to_owned(),
        arch_type: Some(vessel_tree::ArchType::TypeI),
        bovine: false,
        branches: vec![
            rcf, rei, rci, abd, lci, lei, lcf, desc, arch, asc, lsa, lcca, bct, rsa, rcca, rica,
            reca, lica, leca, rva, lva,
        ],
        insertion: Insertion {
            branch: "right_common_femoral".to_owned(),
            point_mm: ins,
            direction: dir,
        },
        regions,
    }
}

pub fn realistic_tree() -> VesselTree {
    realistic_parts()
        .build()
        .expect("the realistic tree is valid")
}

/// Brute force over all segments: (branch, segment, t, distance, clearance) of the nearest and
/// of the best-containing segment, with the same tie rule (lowest branch, then segment).
pub fn brute_force(
    tree: &VesselTree,
    p: &Point3<f64>,
) -> ((usize, usize, f64), (usize, usize, f64)) {
    let mut nearest = (0, 0, f64::INFINITY, 0.0);
    let mut best = (0, 0, f64::NEG_INFINITY, 0.0);
    for (bi, b) in tree.branches().iter().enumerate() {
        for i in 0..b.points_mm.len() - 1 {
            let a = b.points_mm[i];
            let ab = b.points_mm[i + 1] - a;
            let t = ((p - a).dot(&ab) * (1.0 / ab.norm_squared())).clamp(0.0, 1.0);
            let c = a + ab * t;
            let d2 = (p - c).norm_squared();
            let d = (p - c).norm();
            let cl = b.radii_mm[i] + (b.radii_mm[i + 1] - b.radii_mm[i]) * t - d;
            if d2 < nearest.2 {
                nearest = (bi, i, d2, t);
            }
            if cl > best.2 {
                best = (bi, i, cl, t);
            }
        }
    }
    ((nearest.0, nearest.1, nearest.3), (best.0, best.1, best.3))
}
