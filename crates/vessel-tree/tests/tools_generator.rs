//! Generator: validity, reproducibility, arch types, the shipped files and their statistics.

use std::path::PathBuf;

use vessel_tree::generator::{self, GeneratorParams, PRESETS};
use vessel_tree::model::names;
use vessel_tree::stats::{self, MeanSd, Side};
use vessel_tree::{ArchType, VesselTree};

fn assets() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../assets/vessels")
}

#[test]
fn same_seed_same_bytes_other_seed_other_tree() {
    let p = GeneratorParams::new("t", 42);
    let a = generator::generate(&p).unwrap().to_json_string();
    let b = generator::generate(&p).unwrap().to_json_string();
    assert_eq!(a, b);
    let c = generator::generate(&GeneratorParams::new("t", 43))
        .unwrap()
        .to_json_string();
    assert_ne!(a, c);
}

#[test]
fn every_arch_type_and_bovine_validates_and_classifies() {
    for (i, arch) in [ArchType::TypeI, ArchType::TypeII, ArchType::TypeIII]
        .into_iter()
        .enumerate()
    {
        for bovine in [false, true] {
            let params = GeneratorParams {
                arch_type: arch,
                bovine,
                ..GeneratorParams::new("t", 7 + i as u64)
            };
            let tree = generator::generate(&params)
                .unwrap_or_else(|e| panic!("{arch:?} bovine={bovine}: {e}"));
            assert_eq!(stats::classify_arch(tree.branches()), Some(arch));
            assert_bends_wider_than_lumen(&tree);
            let lcca = &tree.branches()[tree.branch_id(names::LCCA).unwrap()];
            let expected_parent = if bovine {
                names::BCT
            } else {
                names::AORTIC_ARCH
            };
            assert_eq!(lcca.parent.as_deref(), Some(expected_parent));
            // Round trip through JSON gives the same tree.
            let back = VesselTree::from_json_str(&tree.to_json_string(), "mem").unwrap();
            assert_eq!(back, tree);
        }
    }
}

/// Every bend (circumradius of points i-2, i, i+2) is wider than the lumen radius there, so no
/// tube folds into itself on the inner side of a bend.
fn assert_bends_wider_than_lumen(tree: &VesselTree) {
    for b in tree.branches() {
        let p = &b.points_mm;
        for i in 2..p.len().saturating_sub(2) {
            let (a, m, c) = (p[i - 2], p[i], p[i + 2]);
            let area2 = (m - a).cross(&(c - m)).norm();
            if area2 < 1e-9 {
                continue;
            }
            let bend = (m - a).norm() * (c - m).norm() * (c - a).norm() / (2.0 * area2);
            assert!(
                bend > b.radii_mm[i],
                "{}: {} point {i}: bend radius {bend:.2} mm",
                tree.name(),
                b.name
            );
        }
    }
}

#[test]
fn all_standard_branches_and_regions_with_realistic_sizes() {
    let tree = generator::generate(&GeneratorParams::new("t", 5)).unwrap();
    let s = stats::tree_stats(&tree);
    for name in [
        names::RIGHT_COMMON_FEMORAL,
        names::RIGHT_EXTERNAL_ILIAC,
        names::RIGHT_COMMON_ILIAC,
        names::LEFT_COMMON_FEMORAL,
        names::LEFT_EXTERNAL_ILIAC,
        names::LEFT_COMMON_ILIAC,
        names::ABDOMINAL_AORTA,
        names::DESCENDING_AORTA,
        names::AORTIC_ARCH,
        names::ASCENDING_AORTA,
        names::BCT,
        names::RSA,
        names::RCCA,
        names::RICA,
        names::RECA,
        names::LCCA,
        names::LICA,
        names::LECA,
        names::LSA,
    ] {
        assert!(tree.branch_id(name).is_some(), "missing {name}");
    }
    for region in [
        "insertion",
        "descending_aorta",
        "rcca",
        "lcca",
        "rica",
        "lica",
    ] {
        assert!(tree.region(region).is_some(), "missing region {region}");
    }
    assert_eq!(tree.insertion().branch, names::RIGHT_COMMON_FEMORAL);
    // Diameters in the ranges of domain-notes section 4 (with ~10 % slack for the seeded scale).
    let dia = |b: &str| {
        let (lo, hi) = s.radius_range(b).unwrap();
        (2.0 * lo, 2.0 * hi)
    };
    let within = |b: &str, lo: f64, hi: f64| {
        let (a, z) = dia(b);
        assert!(
            a >= lo && z <= hi,
            "{b}: diameter {a:.1}-{z:.1} mm outside {lo}-{hi}"
        );
    };
    within(names::AORTIC_ARCH, 22.0, 32.0);
    within(names::DESCENDING_AORTA, 19.0, 27.0);
    within(names::ABDOMINAL_AORTA, 16.0, 22.0);
    within(names::RCCA, 6.0, 8.2);
    within(names::LCCA, 6.0, 8.2);
    within(names::RICA, 4.3, 5.9);
    within(names::LICA, 4.3, 5.9);
    within(names::RECA, 3.3, 4.6);
    within(names::BCT, 9.5, 13.5);
    within(names::RSA, 7.0, 10.0);
    within(names::RIGHT_COMMON_ILIAC, 8.0, 11.0);
    within(names::RIGHT_EXTERNAL_ILIAC, 7.0, 8.8);
    // Point spacing: aorta <= 2 mm, branches <= 1 mm.
    for b in tree.branches() {
        let limit = if b.name.contains("aort") { 2.0 } else { 1.0 } + 1e-3;
        for w in b.points_mm.windows(2) {
            assert!(
                (w[1] - w[0]).norm() <= limit,
                "{}: spacing above {limit}",
                b.name
            );
        }
    }
    for route in ["insertion-rica", "insertion-lica"] {
        let l = s.path_length(route).unwrap();
        assert!((690.0..=810.0).contains(&l), "{route}: {l:.0} mm");
    }
}

#[test]
fn left_take_off_is_more_acute_than_the_bct() {
    let tree = generator::generate(&GeneratorParams::new("t", 9)).unwrap();
    let arch = &tree.branches()[tree.branch_id(names::AORTIC_ARCH).unwrap()];
    // Angle between the arch tangent in the flow direction and the branch's first 15 mm.
    let angle = |name: &str| {
        let b = &tree.branches()[tree.branch_id(name).unwrap()];
        let i = arch.points_mm.iter().enumerate().min_by(|x, y| {
            (x.1 - b.points_mm[0])
                .norm()
                .total_cmp(&(y.1 - b.points_mm[0]).norm())
        });
        let i = i.unwrap().0.min(arch.points_mm.len() - 2);
        let t = (arch.points_mm[i + 1] - arch.points_mm[i]).normalize();
        let d = (b.points_mm[15] - b.points_mm[0]).normalize();
        t.dot(&d).acos().to_degrees()
    };
    let bct = angle(names::BCT);
    let lcca = angle(names::LCCA);
    assert!(
        lcca < 75.0 && bct > 90.0,
        "take-off angles: BCT {bct:.0} deg, LCCA {lcca:.0} deg"
    );
}

#[test]
fn tortuosity_target_is_hit_and_out_of_range_is_an_error() {
    let params = GeneratorParams {
        right_tortuosity: Some(1.25),
        left_tortuosity: Some(1.10),
        ..GeneratorParams::new("t", 11)
    };
    let tree = generator::generate(&params).unwrap();
    let r = stats::side_tortuosity(tree.branches(), Side::Right).unwrap();
    let l = stats::side_tortuosity(tree.branches(), Side::Left).unwrap();
    assert!(
        (r - 1.25).abs() < 1e-4 && (l - 1.10).abs() < 1e-4,
        "{r} {l}"
    );
    let too_much = GeneratorParams {
        right_tortuosity: Some(3.0),
        ..GeneratorParams::new("t", 11)
    };
    assert!(matches!(
        generator::generate(&too_much),
        Err(generator::GeneratorError::TortuosityOutOfRange { side: "right", .. })
    ));
    let nan = GeneratorParams {
        left_tortuosity: Some(f64::NAN),
        ..GeneratorParams::new("t", 11)
    };
    assert!(generator::generate(&nan).is_err());
}

#[test]
fn shipped_files_regenerate_byte_for_byte() {
    for p in &PRESETS {
        let path = assets().join(format!("{}.json", p.name));
        let shipped =
            std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        let generated = generator::generate_preset(p).unwrap().to_json_string();
        assert!(
            shipped == generated,
            "{} differs from its preset; regenerate with `hmmarl vessel generate --all-presets assets/vessels`",
            path.display()
        );
    }
}

#[test]
fn shipped_patients_match_the_study() {
    let mut right = Vec::new();
    let mut left = Vec::new();
    let mut types = Vec::new();
    for i in 1..=10 {
        let path = assets().join(format!("patient-{i:02}.json"));
        let tree = VesselTree::load(&path).unwrap();
        assert_bends_wider_than_lumen(&tree);
        let s = stats::tree_stats(&tree);
        assert_eq!(s.arch_type, s.arch_type_measured, "{}", path.display());
        right.push(s.right_tortuosity.unwrap());
        left.push(s.left_tortuosity.unwrap());
        types.push(s.arch_type.unwrap());
    }
    let r = MeanSd::of(&right);
    let l = MeanSd::of(&left);
    let (r_mean, r_sd) = (r.mean.unwrap(), r.sd.unwrap());
    let (l_mean, l_sd) = (l.mean.unwrap(), l.sd.unwrap());
    assert!(
        (r_mean - 1.19).abs() <= 0.02 && (r_sd - 0.07).abs() <= 0.03,
        "right {r:?}"
    );
    assert!(
        (l_mean - 1.14).abs() <= 0.02 && (l_sd - 0.05).abs() <= 0.03,
        "left {l:?}"
    );
    assert_eq!(types.iter().filter(|t| **t == ArchType::TypeI).count(), 8);
    assert_eq!(types.iter().filter(|t| **t == ArchType::TypeII).count(), 2);
    let phantom = VesselTree::load(assets().join("phantom.json")).unwrap();
    assert_eq!(phantom.arch_type(), Some(ArchType::TypeI));
    assert_eq!(
        stats::classify_arch(phantom.branches()),
        Some(ArchType::TypeI)
    );
}

#[test]
fn unknown_preset_is_an_error() {
    assert!(matches!(
        generator::find_preset("patient-11"),
        Err(generator::GeneratorError::UnknownPreset(_))
    ));
}
