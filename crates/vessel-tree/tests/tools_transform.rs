//! Augmentation and neck/body fusion.

use nalgebra::{Point3, Vector3};
use vessel_tree::augment::{AugmentRanges, Augmentation};
use vessel_tree::fuse::{self, FuseError};
use vessel_tree::generator::{self, GeneratorParams};
use vessel_tree::model::names;
use vessel_tree::stats::{self, Side};
use vessel_tree::{Branch, VesselTree};

fn tree() -> VesselTree {
    generator::generate(&GeneratorParams::new("base", 3)).unwrap()
}

#[test]
fn augmentation_is_seeded_within_ranges_and_valid() {
    let base = tree();
    let ranges = AugmentRanges::default();
    for seed in 0..20 {
        let a = Augmentation::draw(seed, &ranges);
        assert!(a.rotation_deg.iter().all(|r| r.abs() <= 10.0));
        assert!((0.7..=1.3).contains(&a.width_scale) && (0.7..=1.3).contains(&a.height_scale));
        assert_eq!(a, Augmentation::draw(seed, &ranges));
    }
    let (t1, a1) = vessel_tree::augment::augment(&base, 5, "aug").unwrap();
    let (t2, _) = vessel_tree::augment::augment(&base, 5, "aug").unwrap();
    assert_eq!(t1.to_json_string(), t2.to_json_string());
    assert_ne!(t1.branches(), base.branches());
    assert_eq!(t1.branches().len(), base.branches().len());
    assert!(a1.rotation_deg.iter().any(|r| r.abs() > 0.0));
}

#[test]
fn pure_height_scaling_stretches_z_and_keeps_vertical_radii() {
    let base = tree();
    let aug = Augmentation {
        rotation_deg: [0.0; 3],
        width_scale: 1.0,
        height_scale: 1.2,
    };
    let out = aug.apply(&base, "tall").unwrap();
    let id = base.branch_id(names::DESCENDING_AORTA).unwrap();
    let (b0, b1) = (&base.branches()[id], &out.branches()[id]);
    let dz0 = b0.points_mm.last().unwrap().z - b0.points_mm[0].z;
    let dz1 = b1.points_mm.last().unwrap().z - b1.points_mm[0].z;
    assert!((dz1 / dz0 - 1.2).abs() < 1e-9);
    // x unchanged relative to the box centre: differences in x are preserved.
    let dx0 = b0.points_mm.last().unwrap().x - b0.points_mm[0].x;
    let dx1 = b1.points_mm.last().unwrap().x - b1.points_mm[0].x;
    assert!((dx1 - dx0).abs() < 1e-9);
    // The descending aorta runs almost vertically: radius factor sqrt(1.2 / |S t|) ~ 1.
    let mid = b0.radii_mm.len() / 2;
    assert!((b1.radii_mm[mid] / b0.radii_mm[mid] - 1.0).abs() < 0.02);
    // Regions follow the anatomy: the rcca region stays on the RCCA and scales with it.
    let r0 = base.region("rcca").unwrap();
    let r1 = out.region("rcca").unwrap();
    assert!(r1.end_mm - r1.start_mm > r0.end_mm - r0.start_mm);
}

#[test]
fn width_scaling_widens_vertical_vessels_by_its_square_root() {
    let base = tree();
    let aug = Augmentation {
        rotation_deg: [0.0; 3],
        width_scale: 1.3,
        height_scale: 1.0,
    };
    let out = aug.apply(&base, "wide").unwrap();
    let id = base.branch_id(names::DESCENDING_AORTA).unwrap();
    let mid = base.branches()[id].radii_mm.len() / 2;
    let f = out.branches()[id].radii_mm[mid] / base.branches()[id].radii_mm[mid];
    assert!((f - 1.3f64.sqrt()).abs() < 0.02, "{f}");
    // Tortuosity is a shape property: a pure rotation keeps it.
    let rot = Augmentation {
        rotation_deg: [7.0, -4.0, 9.5],
        width_scale: 1.0,
        height_scale: 1.0,
    };
    let turned = rot.apply(&base, "turned").unwrap();
    let a = stats::side_tortuosity(base.branches(), Side::Right).unwrap();
    let b = stats::side_tortuosity(turned.branches(), Side::Right).unwrap();
    assert!((a - b).abs() < 1e-9);
}

fn straight(
    name: &str,
    parent: Option<&str>,
    takeoff: f64,
    from: Point3<f64>,
    dir: Vector3<f64>,
    n: usize,
    r: f64,
) -> Branch {
    Branch {
        name: name.to_string(),
        parent: parent.map(str::to_string),
        takeoff_mm: takeoff,
        points_mm: (0..n).map(|i| from + dir * i as f64).collect(),
        radii_mm: vec![r; n],
    }
}

#[test]
fn fusion_scales_the_body_to_the_neck_arch_radius() {
    // Neck: an arch ending at (0, 0, 0) with radius 12 mm.
    let neck = vec![straight(
        names::AORTIC_ARCH,
        None,
        0.0,
        Point3::new(-10.0, 0.0, 0.0),
        Vector3::x(),
        11,
        12.0,
    )];
    // Body: a descending aorta whose top (z = 100, radius 8) is its 3rd point; one child below.
    let mut desc = straight(
        names::DESCENDING_AORTA,
        None,
        0.0,
        Point3::new(50.0, 50.0, 98.0),
        Vector3::z(),
        3,
        8.0,
    );
    desc.points_mm
        .extend((1..=10).map(|i| Point3::new(50.0, 50.0, 100.0 - i as f64)));
    desc.radii_mm = vec![8.0; desc.points_mm.len()];
    let child = straight(
        names::ABDOMINAL_AORTA,
        Some(names::DESCENDING_AORTA),
        12.0,
        Point3::new(50.0, 50.0, 90.0),
        -Vector3::z(),
        5,
        6.0,
    );
    let body = vec![desc, child];
    let (branches, report) = fuse::fuse_branches(&neck, &body).unwrap();
    assert!((report.scale - 1.5).abs() < 1e-12);
    assert_eq!(report.body_top_mm, Point3::new(50.0, 50.0, 100.0));
    let d = &branches[1];
    assert_eq!(d.name, names::DESCENDING_AORTA);
    assert_eq!(d.parent.as_deref(), Some(names::AORTIC_ARCH));
    assert!((d.takeoff_mm - 10.0).abs() < 1e-12);
    // Points from the top on, mapped p' = J + 1.5 (p - T).
    assert_eq!(d.points_mm.len(), 11);
    assert!((d.points_mm[0] - Point3::origin()).norm() < 1e-12);
    assert!((d.points_mm[4] - Point3::new(0.0, 0.0, -6.0)).norm() < 1e-12);
    assert!(d.radii_mm.iter().all(|r| (r - 12.0).abs() < 1e-12));
    let a = &branches[2];
    // Take-off 12 mm on the old descending (10 mm below the top at 2 mm) -> 10 * 1.5 = 15 mm.
    assert!((a.takeoff_mm - 15.0).abs() < 1e-12);
    assert!((a.radii_mm[0] - 9.0).abs() < 1e-12);
    assert!((a.points_mm[0] - Point3::new(0.0, 0.0, -15.0)).norm() < 1e-12);

    // Errors: missing arch, reversed descending.
    assert!(matches!(
        fuse::fuse_branches(&body, &body),
        Err(FuseError::MissingBranch { scan: "neck", .. })
    ));
    let mut reversed = body.clone();
    reversed[0].points_mm = (0..5)
        .map(|i| Point3::new(50.0, 50.0, 90.0 + i as f64))
        .collect();
    reversed[0].radii_mm = vec![8.0; 5];
    assert!(matches!(
        fuse::fuse_branches(&neck, &reversed),
        Err(FuseError::DescendingReversed)
    ));
}

#[test]
fn fusing_a_split_generated_tree_rebuilds_a_valid_tree() {
    let base = tree();
    let body_names = [
        names::DESCENDING_AORTA,
        names::ABDOMINAL_AORTA,
        names::RIGHT_COMMON_ILIAC,
        names::RIGHT_EXTERNAL_ILIAC,
        names::RIGHT_COMMON_FEMORAL,
        names::LEFT_COMMON_ILIAC,
        names::LEFT_EXTERNAL_ILIAC,
        names::LEFT_COMMON_FEMORAL,
    ];
    let (neck, mut body): (Vec<Branch>, Vec<Branch>) = base
        .branches()
        .iter()
        .cloned()
        .partition(|b| !body_names.contains(&b.name.as_str()));
    // Shrink and move the body scan as another scanner would have it.
    let top = body[0].points_mm[0];
    for b in &mut body {
        for p in &mut b.points_mm {
            *p = Point3::new(300.0, 0.0, 0.0) + (*p - top) * 0.8;
        }
        for r in &mut b.radii_mm {
            *r *= 0.8;
        }
        b.takeoff_mm *= 0.8;
    }
    body[0].parent = None;
    let (fused, report) = fuse::fuse("fused", &neck, &body).unwrap();
    let arch = &base.branches()[base.branch_id(names::AORTIC_ARCH).unwrap()];
    let expected = arch.radii_mm.last().unwrap() / (0.8 * base.branches()[2].radii_mm[0]);
    assert!((report.scale - expected).abs() < 1e-9);
    let d = &fused.branches()[fused.branch_id(names::DESCENDING_AORTA).unwrap()];
    assert!((d.points_mm[0] - arch.points_mm.last().unwrap()).norm() < 1e-9);
    assert!((d.radii_mm[0] - arch.radii_mm.last().unwrap()).abs() < 1e-9);
    assert_eq!(fused.branches().len(), base.branches().len());
    assert!(fused.region("insertion").is_some() && fused.region("lica").is_some());
}
