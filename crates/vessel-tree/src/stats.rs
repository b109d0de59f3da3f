//! Anatomy statistics: arch type (measured from the geometry), left and right tortuosity, lumen
//! radius ranges, and the centerline path length of each navigation sub-task; means and sample
//! standard deviations over several anatomies.
//!
//! # Definitions
//!
//! **Tortuosity** of a side is centerline length / straight distance along the carotid route,
//! from the point where that route leaves the aorta to the distal end of the ICA:
//!
//! - right: BCT origin (its first centerline point, on the arch centerline) -> whole BCT ->
//!   whole RCCA -> whole RICA, i.e. the route through the brachiocephalic trunk;
//! - left: LCCA origin on the arch -> whole LCCA -> whole LICA; in the bovine variant the route
//!   starts at the BCT origin and runs along the BCT up to the LCCA take-off.
//!
//! In general: climb from the ICA through its ancestors until the parent is one of the aorta
//! branches (ascending aorta, arch, descending or abdominal aorta); the route uses each ancestor
//! from its first point to the take-off of the next branch on the route, plus the junction gaps
//! between a child's first point and its take-off point (zero in generated trees). The straight
//! distance is between the route's first point and the ICA's last point.
//!
//! **Arch type** ([`classify_arch`]): the *outer curvature line* is the height of the highest
//! point of the aortic lumen's outer wall, `max(z + r)` over the ascending aorta, arch and
//! descending aorta centerline points; the *inner curvature line* is `max(z - r)` over the same
//! points (the top of the inner wall under the apex). The BCT *origin* is where the BCT's
//! centerline leaves the arch lumen: the first point (linearly interpolated) whose distance from
//! the BCT's first point reaches the arch radius at the take-off. With `depth = outer line -
//! origin height` and `r_bct` the BCT radius there: Type I if `depth <= r_bct` (the outer line
//! passes through the BCT orifice), Type III if the origin is below the inner line, Type II in
//! between.
//!
//! **Sub-task path lengths** are tree path lengths ([`VesselTree::path_length`]) between the
//! insertion point and the midpoints of the standard regions: A1 insertion -> descending_aorta,
//! A2R descending_aorta -> rcca, A2L descending_aorta -> lcca, A3R rcca -> rica, A3L lcca -> lica;
//! plus the whole routes insertion -> distal end of the RICA / LICA.

use std::collections::BTreeMap;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::geom::{cumulative, point_and_tangent};
use crate::model::{ArchType, Branch, VesselTree, names, regions};
use crate::path::TreeLocation;

/// Body side of a carotid route.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Right: BCT, RCCA, RICA.
    Right,
    /// Left: LCCA, LICA.
    Left,
}

const AORTA: [&str; 4] = [
    names::ASCENDING_AORTA,
    names::AORTIC_ARCH,
    names::DESCENDING_AORTA,
    names::ABDOMINAL_AORTA,
];

fn by_name<'a>(branches: &'a [Branch], name: &str) -> Option<&'a Branch> {
    branches.iter().find(|b| b.name == name)
}

/// Centerline length and straight distance of a side's carotid route (see the module docs);
/// `None` if the ICA is missing or does not hang below the aorta.
pub fn side_route(branches: &[Branch], side: Side) -> Option<(f64, f64)> {
    let ica_name = match side {
        Side::Right => names::RICA,
        Side::Left => names::LICA,
    };
    let ica = by_name(branches, ica_name)?;
    let mut length = branch_length(ica);
    let mut child = ica;
    let mut top = ica;
    // At most one step per branch, so a malformed parent cycle cannot loop forever.
    for _ in 0..branches.len() {
        let parent_name = child.parent.as_deref()?;
        if AORTA.contains(&parent_name) {
            let end = ica.points_mm.last()?;
            return Some((length, (end - top.points_mm[0]).norm()));
        }
        let parent = by_name(branches, parent_name)?;
        let cum = cumulative(&parent.points_mm);
        let (takeoff_point, _) = point_and_tangent(&parent.points_mm, &cum, child.takeoff_mm);
        length += child.takeoff_mm.clamp(0.0, cum[cum.len() - 1])
            + (child.points_mm[0] - takeoff_point).norm();
        top = parent;
        child = parent;
    }
    None
}

/// Tortuosity (centerline length / straight distance) of a side's carotid route.
pub fn side_tortuosity(branches: &[Branch], side: Side) -> Option<f64> {
    side_route(branches, side).map(|(length, straight)| length / straight)
}

fn branch_length(b: &Branch) -> f64 {
    b.points_mm.windows(2).map(|w| (w[1] - w[0]).norm()).sum()
}

/// Heights (mm, z) that decide the arch type; see the module docs.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ArchGeometry {
    /// Outer curvature line, mm.
    pub outer_line_mm: f64,
    /// Inner curvature line, mm.
    pub inner_line_mm: f64,
    /// Height of the BCT origin (where its centerline leaves the arch lumen), mm.
    pub bct_origin_mm: f64,
    /// Outer line minus the BCT origin height, mm.
    pub bct_depth_mm: f64,
    /// BCT lumen radius at the origin, mm.
    pub bct_radius_mm: f64,
}

/// Measures the arch heights; `None` without an aorta or a BCT taking off from it.
pub fn arch_geometry(branches: &[Branch]) -> Option<ArchGeometry> {
    let mut outer = f64::NEG_INFINITY;
    let mut inner = f64::NEG_INFINITY;
    for b in branches
        .iter()
        .filter(|b| AORTA[..3].contains(&b.name.as_str()))
    {
        for (p, r) in b.points_mm.iter().zip(&b.radii_mm) {
            outer = outer.max(p.z + r);
            inner = inner.max(p.z - r);
        }
    }
    let bct = by_name(branches, names::BCT)?;
    let parent = by_name(branches, bct.parent.as_deref()?)?;
    if !AORTA.contains(&parent.name.as_str()) || !outer.is_finite() {
        return None;
    }
    let cum = cumulative(&parent.points_mm);
    let r_parent = radius_at(&parent.radii_mm, &cum, bct.takeoff_mm);
    let start = bct.points_mm[0];
    let dist = |p: &Point3<f64>| (p - start).norm();
    for i in 1..bct.points_mm.len() {
        let (d0, d1) = (dist(&bct.points_mm[i - 1]), dist(&bct.points_mm[i]));
        if d1 >= r_parent {
            let f = if d1 > d0 {
                ((r_parent - d0) / (d1 - d0)).clamp(0.0, 1.0)
            } else {
                1.0
            };
            let p = bct.points_mm[i - 1] + (bct.points_mm[i] - bct.points_mm[i - 1]) * f;
            let r = bct.radii_mm[i - 1] + (bct.radii_mm[i] - bct.radii_mm[i - 1]) * f;
            return Some(ArchGeometry {
                outer_line_mm: outer,
                inner_line_mm: inner,
                bct_origin_mm: p.z,
                bct_depth_mm: outer - p.z,
                bct_radius_mm: r,
            });
        }
    }
    None
}

fn radius_at(radii: &[f64], cum: &[f64], s: f64) -> f64 {
    let n = radii.len();
    let s = s.clamp(0.0, cum[n - 1]);
    let mut j = 0;
    while j + 2 < n && cum[j + 1] < s {
        j += 1;
    }
    let ds = cum[j + 1] - cum[j];
    let f = if ds > 0.0 { (s - cum[j]) / ds } else { 0.0 };
    radii[j] + (radii[j + 1] - radii[j]) * f
}

/// The arch type by the clinical height classification, measured from the geometry.
pub fn classify_arch(branches: &[Branch]) -> Option<ArchType> {
    let g = arch_geometry(branches)?;
    Some(if g.bct_depth_mm <= g.bct_radius_mm {
        ArchType::TypeI
    } else if g.bct_origin_mm < g.inner_line_mm {
        ArchType::TypeIII
    } else {
        ArchType::TypeII
    })
}

/// Lumen radius range of one branch.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RadiusRange {
    /// Branch name.
    pub branch: String,
    /// Smallest radius, mm.
    pub min_mm: f64,
    /// Largest radius, mm.
    pub max_mm: f64,
}

/// Path length of one navigation sub-task.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SubtaskLength {
    /// Sub-task (`A1`, `A2R`, `A2L`, `A3R`, `A3L`) or route (`insertion-rica`, `insertion-lica`).
    pub task: String,
    /// Start (`insertion` or a region name).
    pub from: String,
    /// Target (a region name, or `rica_end` / `lica_end`).
    pub to: String,
    /// Centerline path length, mm.
    pub path_length_mm: f64,
}

/// Statistics of one anatomy.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct TreeStats {
    /// Tree name.
    pub name: String,
    /// Arch type stored in the file (`null` if unknown).
    pub arch_type: Option<ArchType>,
    /// Arch type measured from the geometry (`null` without a BCT on the aorta).
    pub arch_type_measured: Option<ArchType>,
    /// The arch heights the measurement used.
    pub arch_geometry: Option<ArchGeometry>,
    /// Bovine variant.
    pub bovine: bool,
    /// Right tortuosity (`null` without a RICA).
    pub right_tortuosity: Option<f64>,
    /// Left tortuosity (`null` without a LICA).
    pub left_tortuosity: Option<f64>,
    /// Number of branches.
    pub branch_count: usize,
    /// Total centerline length of all branches, mm.
    pub total_length_mm: f64,
    /// Smallest and largest radius over the whole tree, mm.
    pub radius_range_mm: (f64, f64),
    /// Per-branch radius ranges, in file order.
    pub radii: Vec<RadiusRange>,
    /// Sub-task and route path lengths (those whose regions/branches exist).
    pub path_lengths: Vec<SubtaskLength>,
}

impl TreeStats {
    /// Path length of a task by its name (`A1`, ..., `insertion-rica`).
    pub fn path_length(&self, task: &str) -> Option<f64> {
        self.path_lengths
            .iter()
            .find(|s| s.task == task)
            .map(|s| s.path_length_mm)
    }

    /// Radius range of a branch.
    pub fn radius_range(&self, branch: &str) -> Option<(f64, f64)> {
        self.radii
            .iter()
            .find(|r| r.branch == branch)
            .map(|r| (r.min_mm, r.max_mm))
    }
}

/// A sub-task: name, start and target labels, start and target locations.
type Task<'a> = (
    &'a str,
    &'a str,
    &'a str,
    Option<TreeLocation>,
    Option<TreeLocation>,
);

/// Computes the statistics of one tree.
pub fn tree_stats(tree: &VesselTree) -> TreeStats {
    let branches = tree.branches();
    let radii: Vec<RadiusRange> = branches
        .iter()
        .map(|b| RadiusRange {
            branch: b.name.clone(),
            min_mm: b.radii_mm.iter().copied().fold(f64::INFINITY, f64::min),
            max_mm: b.radii_mm.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        })
        .collect();
    let radius_range_mm = radii
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |acc, r| {
            (acc.0.min(r.min_mm), acc.1.max(r.max_mm))
        });
    let mid = |name: &str| -> Option<TreeLocation> {
        let region = tree.region(name)?;
        Some(TreeLocation {
            branch: tree.branch_id(&region.branch)?,
            arclength_mm: 0.5 * (region.start_mm + region.end_mm),
        })
    };
    let end_of = |name: &str| -> Option<TreeLocation> {
        let id = tree.branch_id(name)?;
        Some(TreeLocation {
            branch: id,
            arclength_mm: tree.length_mm(id),
        })
    };
    let insertion = tree.locate(&tree.insertion().point_mm);
    let tasks: [Task; 7] = [
        (
            "A1",
            regions::INSERTION,
            regions::DESCENDING_AORTA,
            Some(insertion),
            mid(regions::DESCENDING_AORTA),
        ),
        (
            "A2R",
            regions::DESCENDING_AORTA,
            regions::RCCA,
            mid(regions::DESCENDING_AORTA),
            mid(regions::RCCA),
        ),
        (
            "A2L",
            regions::DESCENDING_AORTA,
            regions::LCCA,
            mid(regions::DESCENDING_AORTA),
            mid(regions::LCCA),
        ),
        (
            "A3R",
            regions::RCCA,
            regions::RICA,
            mid(regions::RCCA),
            mid(regions::RICA),
        ),
        (
            "A3L",
            regions::LCCA,
            regions::LICA,
            mid(regions::LCCA),
            mid(regions::LICA),
        ),
        (
            "insertion-rica",
            regions::INSERTION,
            "rica_end",
            Some(insertion),
            end_of(names::RICA),
        ),
        (
            "insertion-lica",
            regions::INSERTION,
            "lica_end",
            Some(insertion),
            end_of(names::LICA),
        ),
    ];
    let path_lengths = tasks
        .into_iter()
        .filter_map(|(task, from, to, a, b)| {
            Some(SubtaskLength {
                task: task.to_string(),
                from: from.to_string(),
                to: to.to_string(),
                path_length_mm: tree.path_length(&a?, &b?),
            })
        })
        .collect();
    TreeStats {
        name: tree.name().to_string(),
        arch_type: tree.arch_type(),
        arch_type_measured: classify_arch(branches),
        arch_geometry: arch_geometry(branches),
        bovine: tree.bovine(),
        right_tortuosity: side_tortuosity(branches, Side::Right),
        left_tortuosity: side_tortuosity(branches, Side::Left),
        branch_count: branches.len(),
        total_length_mm: branches.iter().map(branch_length).sum(),
        radius_range_mm,
        radii,
        path_lengths,
    }
}

/// Mean, sample standard deviation (n - 1) and range of a set of values.
///
/// The workspace's one summary of a sample: the anatomy statistics here and the evaluation
/// tables of `nav-env` (which re-exports it as `nav_env::stats::MeanSd`) both use it, so the
/// JSON of `hmmarl vessel stats` and of `hmmarl eval` spell a summary the same way. Figures that
/// a sample cannot give are `None` (`null` in JSON) rather than a made-up 0: no mean without
/// values, no sd with fewer than two.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanSd {
    /// Number of values.
    pub n: usize,
    /// Mean (`None` when there are no values).
    pub mean: Option<f64>,
    /// Sample standard deviation (`None` with fewer than two values).
    pub sd: Option<f64>,
    /// Smallest value (`None` when there are no values; absent in reports written before it
    /// was recorded).
    #[serde(default)]
    pub min: Option<f64>,
    /// Largest value (as `min`).
    #[serde(default)]
    pub max: Option<f64>,
}

impl MeanSd {
    /// Of `values`.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len();
        if n == 0 {
            return Self {
                n,
                mean: None,
                sd: None,
                min: None,
                max: None,
            };
        }
        // Sum / n and the two-pass sum of squares, not a running (Welford) update: the study's
        // tables and the pinned figures in the docs were computed this way, bit for bit.
        let mean = values.iter().sum::<f64>() / n as f64;
        let sd = (n >= 2).then(|| {
            let ss: f64 = values.iter().map(|v| (v - mean).powi(2)).sum();
            (ss / (n - 1) as f64).sqrt()
        });
        Self {
            n,
            mean: Some(mean),
            sd,
            min: Some(values.iter().copied().fold(f64::INFINITY, f64::min)),
            max: Some(values.iter().copied().fold(f64::NEG_INFINITY, f64::max)),
        }
    }

    /// `"m ± s"` with `decimals` decimals, `"-"` when there is no value (as in the study's tables).
    pub fn display(&self, decimals: usize, scale: f64) -> String {
        match (self.mean, self.sd) {
            (Some(m), Some(s)) => {
                format!("{:.*} ± {:.*}", decimals, m * scale, decimals, s * scale)
            }
            (Some(m), None) => format!("{:.*}", decimals, m * scale),
            _ => "-".to_owned(),
        }
    }
}

/// Summary over several anatomies.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Summary {
    /// Number of anatomies.
    pub count: usize,
    /// Number of anatomies per arch type as stored in the files (`unknown` if not stored).
    pub arch_types: BTreeMap<String, usize>,
    /// Number of bovine anatomies.
    pub bovine: usize,
    /// Right tortuosity (`n` = 0 when no anatomy has the route).
    pub right_tortuosity: MeanSd,
    /// Left tortuosity (as the right).
    pub left_tortuosity: MeanSd,
    /// Each sub-task / route path length, by task name.
    pub path_lengths_mm: BTreeMap<String, MeanSd>,
}

/// Name of an arch type as written in files and tables.
pub fn arch_type_name(t: Option<ArchType>) -> &'static str {
    match t {
        Some(ArchType::TypeI) => "type_i",
        Some(ArchType::TypeII) => "type_ii",
        Some(ArchType::TypeIII) => "type_iii",
        None => "unknown",
    }
}

/// Mean and sd of every figure over `stats`.
pub fn summarize(stats: &[TreeStats]) -> Summary {
    let mut arch_types = BTreeMap::new();
    for s in stats {
        *arch_types
            .entry(arch_type_name(s.arch_type).to_string())
            .or_insert(0) += 1;
    }
    let collect = |f: &dyn Fn(&TreeStats) -> Option<f64>| -> Vec<f64> {
        stats.iter().filter_map(f).collect()
    };
    let mut path_lengths_mm = BTreeMap::new();
    for s in stats {
        for task in &s.path_lengths {
            path_lengths_mm
                .entry(task.task.clone())
                .or_insert_with(Vec::new)
                .push(task.path_length_mm);
        }
    }
    Summary {
        count: stats.len(),
        arch_types,
        bovine: stats.iter().filter(|s| s.bovine).count(),
        right_tortuosity: MeanSd::of(&collect(&|s| s.right_tortuosity)),
        left_tortuosity: MeanSd::of(&collect(&|s| s.left_tortuosity)),
        path_lengths_mm: path_lengths_mm
            .into_iter()
            .map(|(k, v)| (k, MeanSd::of(&v)))
            .collect(),
    }
}
