use nalgebra::Point3;

use super::arch::lumen_exit_arc;
use super::curve::lerp;
use super::*;
use crate::model::{Branch, names};

/// Largest clearance of `p` in the tapered tubes of one branch (> 0 inside).
fn branch_clearance(b: &Branch, p: &Point3<f64>) -> f64 {
    let mut best = f64::NEG_INFINITY;
    for (i, w) in b.points_mm.windows(2).enumerate() {
        let ab = w[1] - w[0];
        let t = ((p - w[0]).dot(&ab) / ab.norm_squared()).clamp(0.0, 1.0);
        let r = lerp(b.radii_mm[i], b.radii_mm[i + 1], t);
        best = best.max(r - (w[0] + ab * t - p).norm());
    }
    best
}

/// Every bovine LCCA leaves the BCT outside the aortic lumen (at most on its wall, the common
/// ostium), and past the BCT's own lumen its tube stays clear of the aorta's: the anatomy of
/// both bovine variants. Before issue 19 the take-off lay 1-6 mm inside the arch's lumen on
/// every one of 12 anatomies measured, and the LCCA's tube first cleared the aorta 11-22 mm
/// along it.
#[test]
fn bovine_lcca_leaves_the_trunk_outside_the_aorta() {
    for arch in [ArchType::TypeI, ArchType::TypeII, ArchType::TypeIII] {
        for seed in 1001..1013 {
            let params = GeneratorParams {
                arch_type: arch,
                bovine: true,
                ..GeneratorParams::new("t", seed)
            };
            let tree = generate(&params).unwrap();
            let by = |n: &str| &tree.branches()[tree.branch_id(n).unwrap()];
            let aorta = [
                by(names::ASCENDING_AORTA),
                by(names::AORTIC_ARCH),
                by(names::DESCENDING_AORTA),
            ];
            let aorta_clearance = |p: &Point3<f64>| {
                aorta
                    .iter()
                    .map(|b| branch_clearance(b, p))
                    .fold(f64::NEG_INFINITY, f64::max)
            };
            let (bct, lcca) = (by(names::BCT), by(names::LCCA));
            assert_eq!(lcca.parent.as_deref(), Some(names::BCT));
            let origin = aorta_clearance(&lcca.points_mm[0]);
            assert!(
                origin <= 0.0,
                "{arch:?} seed {seed}: LCCA take-off {origin:.2} mm inside the aorta"
            );
            for (i, (p, r)) in lcca.points_mm.iter().zip(&lcca.radii_mm).enumerate() {
                if branch_clearance(bct, p) < 0.0 {
                    let overlap = aorta_clearance(p) + r;
                    assert!(
                        overlap < 0.0,
                        "{arch:?} seed {seed}: LCCA point {i} reaches {overlap:.2} mm into the aorta"
                    );
                }
            }
            // Within 10 mm of the BCT's origin (where its centerline leaves the arch).
            let bct_cum = cumulative(&bct.points_mm);
            let arch = by(names::AORTIC_ARCH);
            let arch_cum = cumulative(&arch.points_mm);
            let j = arch_cum
                .partition_point(|&s| s < bct.takeoff_mm)
                .min(arch.radii_mm.len() - 1);
            let exit = lumen_exit_arc(&bct.points_mm, &bct_cum, arch.radii_mm[j]);
            let d = lcca.takeoff_mm - exit;
            assert!(
                (-0.5..=BOVINE_LCCA_MAX_MM + 0.5).contains(&d),
                "{arch:?} seed {seed}: LCCA {d:.1} mm past the BCT origin"
            );
        }
    }
}
