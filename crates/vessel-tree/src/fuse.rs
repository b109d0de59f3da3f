//! Fusion of a neck scan (aortic arch to the cerebral vessels) with a body scan (femorals to the
//! arch), the way the study built its ten vasculatures from ten neck CTAs and one body CTA.
//!
//! # Method
//!
//! 1. The **join point** `J` is the last (distal, descending-side) centerline point of the neck
//!    scan's `aortic_arch`, with radius `r_neck` there.
//! 2. In the body scan, the **top** `T` is the most superior centerline point (largest z) of
//!    `descending_thoracic_aorta`, with radius `r_body`. The body's descending aorta must run
//!    downwards from there (points after `T` towards the abdomen).
//! 3. The body centerlines are scaled about `T` by `k = r_neck / r_body` (positions and radii) and
//!    translated so that `T` lands on `J`: `p' = J + k (p - T)`, `r' = k r`.
//! 4. The fused tree is the neck's branches followed by the body's descending aorta from `T` on
//!    (re-parented to the end of the neck's arch) and every body branch below it; body branches
//!    above `T` or outside the descending aorta's subtree (the body scan's own arch and great
//!    vessels) are dropped. Take-offs on the cut descending aorta are shifted and scaled.
//! 5. The result is validated; [`fuse`] also adds the default insertion and standard regions.

use nalgebra::Point3;
use serde::Serialize;

use crate::error::TreeError;
use crate::generator::{cumulative, default_insertion, standard_regions};
use crate::model::{Branch, VesselTree, names};
use crate::stats::classify_arch;

/// Why two scans could not be fused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum FuseError {
    /// A required branch is missing from one scan.
    #[error("{scan} scan: no branch \"{branch}\"")]
    MissingBranch {
        /// `"neck"` or `"body"`.
        scan: &'static str,
        /// The missing branch.
        branch: &'static str,
    },
    /// The body's descending aorta does not run downwards from its most superior point.
    #[error(
        "body scan: descending aorta's most superior point is its last point; it must run from the arch downwards"
    )]
    DescendingReversed,
    /// A body branch takes off from the part of the descending aorta above the join.
    #[error(
        "body scan: branch \"{branch}\" takes off at {takeoff_mm:.1} mm, above the descending aorta's top ({top_mm:.1} mm)"
    )]
    TakeoffAboveJoin {
        /// Branch name.
        branch: String,
        /// Its take-off on the descending aorta.
        takeoff_mm: f64,
        /// Arc length of the top point.
        top_mm: f64,
    },
    /// Both scans contain a branch of the same name (that the fusion would keep twice).
    #[error("branch \"{0}\" is in both the neck and the body scan")]
    DuplicateBranch(String),
    /// The fused parts failed validation.
    #[error("fused tree is invalid: {0}")]
    Invalid(#[from] TreeError),
}

/// What the fusion did.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FuseReport {
    /// Scale applied to the body centerlines and radii.
    pub scale: f64,
    /// Neck arch radius at the join, mm.
    pub neck_arch_radius_mm: f64,
    /// Body descending-aorta radius at its most superior point, before scaling, mm.
    pub body_top_radius_mm: f64,
    /// The join point (end of the neck's arch), mm LPS.
    pub join_mm: Point3<f64>,
    /// The body's top point before the transform, mm LPS.
    pub body_top_mm: Point3<f64>,
}

/// Fuses the branches of the two scans (steps 1-4 of the module docs); the result is not yet
/// validated as a tree.
pub fn fuse_branches(
    neck: &[Branch],
    body: &[Branch],
) -> Result<(Vec<Branch>, FuseReport), FuseError> {
    let arch =
        neck.iter()
            .find(|b| b.name == names::AORTIC_ARCH)
            .ok_or(FuseError::MissingBranch {
                scan: "neck",
                branch: names::AORTIC_ARCH,
            })?;
    let desc = body
        .iter()
        .find(|b| b.name == names::DESCENDING_AORTA)
        .ok_or(FuseError::MissingBranch {
            scan: "body",
            branch: names::DESCENDING_AORTA,
        })?;
    let join = *arch.points_mm.last().unwrap_or(&Point3::origin());
    let r_neck = *arch.radii_mm.last().unwrap_or(&1.0);
    let top_index = desc
        .points_mm
        .iter()
        .enumerate()
        .fold((0, f64::NEG_INFINITY), |acc, (i, p)| {
            if p.z > acc.1 { (i, p.z) } else { acc }
        })
        .0;
    if top_index + 1 >= desc.points_mm.len() {
        return Err(FuseError::DescendingReversed);
    }
    let top = desc.points_mm[top_index];
    let r_body = desc.radii_mm[top_index];
    let k = r_neck / r_body;
    let map = |p: &Point3<f64>| join + (p - top) * k;
    let cum = cumulative(&desc.points_mm);
    let top_s = cum[top_index];

    // The body subtree below the descending aorta, in file order (parents before children).
    let mut keep: Vec<&str> = vec![names::DESCENDING_AORTA];
    for b in body {
        if let Some(parent) = &b.parent
            && keep.contains(&parent.as_str())
            && b.name != names::DESCENDING_AORTA
        {
            keep.push(&b.name);
        }
    }
    let mut out: Vec<Branch> = neck.to_vec();
    for name in &keep {
        if neck.iter().any(|b| b.name == *name) {
            return Err(FuseError::DuplicateBranch(name.to_string()));
        }
    }
    let arch_length: f64 = cumulative(&arch.points_mm).last().copied().unwrap_or(0.0);
    out.push(Branch {
        name: desc.name.clone(),
        parent: Some(arch.name.clone()),
        takeoff_mm: arch_length,
        points_mm: desc.points_mm[top_index..].iter().map(map).collect(),
        radii_mm: desc.radii_mm[top_index..].iter().map(|r| r * k).collect(),
    });
    for b in body.iter().filter(|b| keep[1..].contains(&b.name.as_str())) {
        let takeoff_mm = if b.parent.as_deref() == Some(names::DESCENDING_AORTA) {
            if b.takeoff_mm < top_s {
                return Err(FuseError::TakeoffAboveJoin {
                    branch: b.name.clone(),
                    takeoff_mm: b.takeoff_mm,
                    top_mm: top_s,
                });
            }
            (b.takeoff_mm - top_s) * k
        } else {
            b.takeoff_mm * k
        };
        out.push(Branch {
            name: b.name.clone(),
            parent: b.parent.clone(),
            takeoff_mm,
            points_mm: b.points_mm.iter().map(map).collect(),
            radii_mm: b.radii_mm.iter().map(|r| r * k).collect(),
        });
    }
    Ok((
        out,
        FuseReport {
            scale: k,
            neck_arch_radius_mm: r_neck,
            body_top_radius_mm: r_body,
            join_mm: join,
            body_top_mm: top,
        },
    ))
}

/// Fuses and builds a validated tree with the default insertion, the standard regions and the
/// arch type measured from the geometry (bovine if the LCCA hangs off the BCT).
pub fn fuse(
    name: impl Into<String>,
    neck: &[Branch],
    body: &[Branch],
) -> Result<(VesselTree, FuseReport), FuseError> {
    let (branches, report) = fuse_branches(neck, body)?;
    let insertion = default_insertion(&branches)?;
    let regions = standard_regions(&branches)?;
    let arch_type = classify_arch(&branches);
    let bovine = branches
        .iter()
        .any(|b| b.name == names::LCCA && b.parent.as_deref() == Some(names::BCT));
    let tree =
        VesselTree::from_parts(name.into(), arch_type, bovine, branches, insertion, regions)?;
    Ok((tree, report))
}
