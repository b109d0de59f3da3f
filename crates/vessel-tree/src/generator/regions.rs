//! The default insertion and the standard task regions of a generated tree.

use super::{cumulative, point_and_tangent, polyline_length, round_um};
use crate::error::TreeError;
use crate::model::{Branch, Insertion, Region, names, regions};

/// The default insertion: 60 % along the right common femoral artery, pointing back up the
/// vessel (against its point order, i.e. into the tree).
pub fn default_insertion(branches: &[Branch]) -> Result<Insertion, TreeError> {
    let cfa = find_branch(branches, names::RIGHT_COMMON_FEMORAL, "insertion")?;
    let cum = cumulative(&cfa.points_mm);
    let length = *cum.last().unwrap_or(&0.0);
    let s = 0.6 * length;
    let (point, tangent) = point_and_tangent(&cfa.points_mm, &cum, s);
    Ok(Insertion {
        branch: names::RIGHT_COMMON_FEMORAL.to_string(),
        point_mm: point,
        direction: -tangent,
    })
}

/// Arc-length position of the default insertion on the right common femoral (fraction of its
/// length), shared by [`default_insertion`] and the `insertion` region.
pub(super) const INSERTION_FRACTION: f64 = 0.6;

/// The standard task regions (branch + arc-length interval, mm from the branch's first point):
///
/// | region | branch | interval |
/// |---|---|---|
/// | `insertion` | right common femoral | the 15 mm (at most 40 % of the branch) just distal of the insertion point |
/// | `descending_aorta` | descending thoracic aorta | 20 to 80 mm (clipped to 10-60 % of the branch) |
/// | `rcca` | RCCA | 20 to 70 mm (clipped to 15-70 %) |
/// | `lcca` | LCCA | 30 to 90 mm (clipped to 20-70 %), past its curve out of the arch |
/// | `rica`, `lica` | RICA, LICA | 40 % to 85 % of the branch |
pub fn standard_regions(branches: &[Branch]) -> Result<Vec<Region>, TreeError> {
    let len = |name: &str, region: &str| -> Result<f64, TreeError> {
        let b = find_branch(branches, name, region)?;
        Ok(polyline_length(&b.points_mm))
    };
    let clip = |length: f64, start: f64, end: f64, lo: f64, hi: f64| -> (f64, f64) {
        (
            start.clamp(lo * length, hi * length),
            end.clamp(lo * length, hi * length),
        )
    };
    let mut out = Vec::new();
    let cfa = len(names::RIGHT_COMMON_FEMORAL, regions::INSERTION)?;
    let ins = INSERTION_FRACTION * cfa;
    let extent = 15.0f64.min(0.4 * cfa);
    out.push(region(
        regions::INSERTION,
        names::RIGHT_COMMON_FEMORAL,
        ins,
        (ins + extent).min(cfa),
    ));
    let desc = len(names::DESCENDING_AORTA, regions::DESCENDING_AORTA)?;
    let (a, b) = clip(desc, 20.0, 80.0, 0.1, 0.6);
    out.push(region(
        regions::DESCENDING_AORTA,
        names::DESCENDING_AORTA,
        a,
        b,
    ));
    let rcca = len(names::RCCA, regions::RCCA)?;
    let (a, b) = clip(rcca, 20.0, 70.0, 0.15, 0.7);
    out.push(region(regions::RCCA, names::RCCA, a, b));
    let lcca = len(names::LCCA, regions::LCCA)?;
    let (a, b) = clip(lcca, 30.0, 90.0, 0.2, 0.7);
    out.push(region(regions::LCCA, names::LCCA, a, b));
    let rica = len(names::RICA, regions::RICA)?;
    out.push(region(regions::RICA, names::RICA, 0.4 * rica, 0.85 * rica));
    let lica = len(names::LICA, regions::LICA)?;
    out.push(region(regions::LICA, names::LICA, 0.4 * lica, 0.85 * lica));
    Ok(out)
}

pub(super) fn region(name: &str, branch: &str, start_mm: f64, end_mm: f64) -> Region {
    Region {
        name: name.to_string(),
        branch: branch.to_string(),
        start_mm: round_um(start_mm),
        end_mm: round_um(end_mm),
    }
}

pub(super) fn find_branch<'a>(
    branches: &'a [Branch],
    name: &str,
    region: &str,
) -> Result<&'a Branch, TreeError> {
    branches
        .iter()
        .find(|b| b.name == name)
        .ok_or_else(|| TreeError::RegionUnknownBranch {
            region: region.to_string(),
            branch: name.to_string(),
        })
}
