//! Seeded anatomy augmentation as in the study: a random rotation of up to +-10 deg about each
//! axis and independent scalings of 0.7-1.3 of the height and the width.
//!
//! # The transform
//!
//! `p' = c + R * S * (p - c)` for every centerline point and the insertion point, where
//!
//! - `c` is the centre of the tree's bounding box (so the anatomy stays where it was);
//! - `S = diag(width, 1, height)` in LPS: *width* scales x (patient left-right, the horizontal
//!   axis of a frontal fluoroscopy image), *height* scales z (superior-inferior, the image's
//!   vertical axis); y (anterior-posterior, the projection depth) is not scaled;
//! - `R = Rz(rz) * Ry(ry) * Rx(rx)` (rotation about x first), each angle uniform in
//!   `[-max_rotation_deg, +max_rotation_deg]`.
//!
//! # Radii
//!
//! Rotation leaves radii unchanged. Under the anisotropic scaling a tube's cross-section area
//! changes by `det(S) / |S t|` (volume factor over length factor along the local unit tangent
//! `t`), so each radius is multiplied by `sqrt(det(S) / |S t|)`, the radius of the circle with
//! the transformed cross-section's area. A vertical carotid (`t = z`) thus gets `sqrt(width)` (its
//! cross-section is stretched in x only), a left-right vessel `sqrt(height)`, and the lumen volume
//! of every tube transforms exactly like the space around it. Radii stay positive and smooth.
//!
//! # Arc lengths
//!
//! An affine map sends each centerline segment to one segment, preserving the fraction along it,
//! so take-offs, region intervals and the insertion are mapped segment by segment and stay on
//! the same anatomical spot. The stored arch type and bovine flag are copied from the source
//! (the augmented anatomy is a variant of that patient); the result is validated.

use nalgebra::{Matrix3, Point3, Rotation3, Vector3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::Serialize;

use crate::error::TreeError;
use crate::geom::{cumulative, segment_at};
use crate::model::{Branch, Insertion, Region, VesselTree};

/// Ranges of the random augmentation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AugmentRanges {
    /// Largest absolute rotation about each axis, degrees.
    pub max_rotation_deg: f64,
    /// Range of the height and width scale factors (each drawn independently).
    pub scale: (f64, f64),
}

impl Default for AugmentRanges {
    /// The study's ranges: +-10 deg, 0.7-1.3.
    fn default() -> Self {
        AugmentRanges {
            max_rotation_deg: 10.0,
            scale: (0.7, 1.3),
        }
    }
}

/// One drawn augmentation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Augmentation {
    /// Rotation about x, y, z (applied in that order), degrees.
    pub rotation_deg: [f64; 3],
    /// Scale of x (left-right).
    pub width_scale: f64,
    /// Scale of z (superior-inferior).
    pub height_scale: f64,
}

impl Augmentation {
    /// Draws an augmentation from a seed (ChaCha8, fixed draw order: rx, ry, rz, width, height).
    pub fn draw(seed: u64, ranges: &AugmentRanges) -> Augmentation {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let m = ranges.max_rotation_deg;
        let mut angle = || {
            if m > 0.0 {
                rng.random_range(-m..=m)
            } else {
                0.0
            }
        };
        let rotation_deg = [angle(), angle(), angle()];
        let (lo, hi) = ranges.scale;
        let mut scale = || {
            if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
        };
        let width_scale = scale();
        let height_scale = scale();
        Augmentation {
            rotation_deg,
            width_scale,
            height_scale,
        }
    }

    /// The linear part `R * S`.
    pub fn matrix(&self) -> Matrix3<f64> {
        let [rx, ry, rz] = self.rotation_deg.map(f64::to_radians);
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), rz)
            * Rotation3::from_axis_angle(&Vector3::y_axis(), ry)
            * Rotation3::from_axis_angle(&Vector3::x_axis(), rx);
        r.matrix() * self.scale_matrix()
    }

    fn scale_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_diagonal(&Vector3::new(self.width_scale, 1.0, self.height_scale))
    }

    /// Applies the augmentation to a tree, naming the result `name`.
    pub fn apply(
        &self,
        tree: &VesselTree,
        name: impl Into<String>,
    ) -> Result<VesselTree, TreeError> {
        let (lo, hi) = bounding_box(tree.branches());
        let center = Point3::from((lo.coords + hi.coords) * 0.5);
        let m = self.matrix();
        let s = self.scale_matrix();
        let det = s.determinant();
        let map = |p: &Point3<f64>| center + m * (p - center);
        let mut branches: Vec<Branch> = Vec::with_capacity(tree.branches().len());
        for b in tree.branches() {
            let n = b.points_mm.len();
            let points_mm: Vec<Point3<f64>> = b.points_mm.iter().map(map).collect();
            let radii_mm = (0..n)
                .map(|i| {
                    let t = (b.points_mm[(i + 1).min(n - 1)] - b.points_mm[i.saturating_sub(1)])
                        .normalize();
                    b.radii_mm[i] * (det / (s * t).norm()).sqrt()
                })
                .collect();
            branches.push(Branch {
                name: b.name.clone(),
                parent: b.parent.clone(),
                takeoff_mm: 0.0,
                points_mm,
                radii_mm,
            });
        }
        // Take-offs: map through the parent's segments.
        for (i, b) in tree.branches().iter().enumerate() {
            if let Some(parent) = &b.parent {
                let (old, new) = parent_pair(tree.branches(), &branches, parent);
                branches[i].takeoff_mm =
                    map_arclength(&old.points_mm, &new.points_mm, b.takeoff_mm);
            }
        }
        let regions = tree
            .regions()
            .iter()
            .map(|r| {
                let (old, new) = parent_pair(tree.branches(), &branches, &r.branch);
                Region {
                    name: r.name.clone(),
                    branch: r.branch.clone(),
                    start_mm: map_arclength(&old.points_mm, &new.points_mm, r.start_mm),
                    end_mm: map_arclength(&old.points_mm, &new.points_mm, r.end_mm),
                }
            })
            .collect();
        let ins = tree.insertion();
        let insertion = Insertion {
            branch: ins.branch.clone(),
            point_mm: map(&ins.point_mm),
            direction: (m * ins.direction).normalize(),
        };
        VesselTree::from_parts(
            name.into(),
            tree.arch_type(),
            tree.bovine(),
            branches,
            insertion,
            regions,
        )
    }
}

/// Draws an augmentation with the study's ranges and applies it.
pub fn augment(
    tree: &VesselTree,
    seed: u64,
    name: impl Into<String>,
) -> Result<(VesselTree, Augmentation), TreeError> {
    let aug = Augmentation::draw(seed, &AugmentRanges::default());
    Ok((aug.apply(tree, name)?, aug))
}

fn parent_pair<'a>(old: &'a [Branch], new: &'a [Branch], name: &str) -> (&'a Branch, &'a Branch) {
    // Both lists come from a valid tree in the same order, so the name exists in both.
    let i = old.iter().position(|b| b.name == name).unwrap_or(0);
    (&old[i], &new[i])
}

/// Maps an arc length on `old` to the same segment and fraction on `new`.
pub(crate) fn map_arclength(old: &[Point3<f64>], new: &[Point3<f64>], s: f64) -> f64 {
    let cum_old = cumulative(old);
    let cum_new = cumulative(new);
    let n = old.len();
    let s = s.clamp(0.0, cum_old[n - 1]);
    let (j, f) = segment_at(&cum_old, s, 0);
    (cum_new[j] + f * (cum_new[j + 1] - cum_new[j])).min(cum_new[n - 1])
}

/// Axis-aligned bounding box of all centerline points.
pub(crate) fn bounding_box(branches: &[Branch]) -> (Point3<f64>, Point3<f64>) {
    let mut lo = Point3::new(f64::INFINITY, f64::INFINITY, f64::INFINITY);
    let mut hi = Point3::new(f64::NEG_INFINITY, f64::NEG_INFINITY, f64::NEG_INFINITY);
    for p in branches.iter().flat_map(|b| &b.points_mm) {
        lo = lo.inf(p);
        hi = hi.sup(p);
    }
    (lo, hi)
}
