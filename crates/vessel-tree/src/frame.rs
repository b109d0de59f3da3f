//! Local frames along a branch: tangent, a parallel-transported normal and the binormal.
//!
//! Tangents are defined at the centerline points (mean of the two adjacent segment directions,
//! the segment direction at the ends) and interpolated linearly in between, so the frame is
//! continuous in arc length. The normal at the first point of the root is the world axis least
//! aligned with the tangent, made perpendicular; a child branch starts from its parent's normal
//! at the take-off, made perpendicular to the child's tangent (so frames are continuous across
//! junctions too, where the geometry allows); from there the normal is carried point to point by
//! the minimal rotation between consecutive tangents (parallel transport, no twist). Everything
//! is computed once at construction, in a fixed order: deterministic.

use nalgebra::{Point3, Vector3};

use crate::geom;
use crate::model::{Branch, BranchId, VesselTree};
use crate::tree::interpolate;

/// An orthonormal frame at a centerline point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Frame {
    /// Centerline point, mm, LPS.
    pub point: Point3<f64>,
    /// Unit tangent, pointing distally (towards increasing arc length).
    pub tangent: Vector3<f64>,
    /// Unit normal, perpendicular to the tangent, parallel-transported along the branch.
    pub normal: Vector3<f64>,
    /// `tangent x normal`.
    pub binormal: Vector3<f64>,
}

fn orthonormal(n: &Vector3<f64>, t: &Vector3<f64>) -> Option<Vector3<f64>> {
    let v = n - t * t.dot(n);
    let len = v.norm();
    (len > 1e-9).then(|| v / len)
}

/// Unit tangents and transported normals at every point of every branch.
#[allow(clippy::type_complexity)]
pub(crate) fn build_frames(
    branches: &[Branch],
    parent: &[Option<BranchId>],
    arc: &[Vec<f64>],
) -> (Vec<Vec<Vector3<f64>>>, Vec<Vec<Vector3<f64>>>) {
    let mut tangents: Vec<Vec<Vector3<f64>>> = Vec::with_capacity(branches.len());
    let mut normals: Vec<Vec<Vector3<f64>>> = Vec::with_capacity(branches.len());
    for (bi, b) in branches.iter().enumerate() {
        let pts = &b.points_mm;
        let n = pts.len();
        let dirs: Vec<Vector3<f64>> = pts.windows(2).map(|w| (w[1] - w[0]).normalize()).collect();
        let mut tan = Vec::with_capacity(n);
        tan.push(dirs[0]);
        for i in 1..n - 1 {
            let m = dirs[i - 1] + dirs[i];
            // A hairpin (opposite directions) has no mean; use the outgoing direction.
            tan.push(if m.norm() > 1e-9 {
                m.normalize()
            } else {
                dirs[i]
            });
        }
        tan.push(dirs[n - 2]);
        // Parents come first, so the parent's frames exist already.
        let start = parent[bi]
            .and_then(|p| {
                let pn = frame_normal(
                    &branches[p],
                    &arc[p],
                    &tangents[p],
                    &normals[p],
                    b.takeoff_mm,
                );
                orthonormal(&pn, &tan[0])
            })
            .unwrap_or_else(|| geom::any_perpendicular(&tan[0]));
        let mut nor = Vec::with_capacity(n);
        nor.push(start);
        for i in 1..n {
            let moved = geom::transport(&nor[i - 1], &tan[i - 1], &tan[i]);
            // Re-orthonormalise against rounding drift.
            let fixed =
                orthonormal(&moved, &tan[i]).unwrap_or_else(|| geom::any_perpendicular(&tan[i]));
            nor.push(fixed);
        }
        tangents.push(tan);
        normals.push(nor);
    }
    (tangents, normals)
}

/// Interpolated (tangent, normal) at arc length `s` from the per-point tables.
fn frame_vectors(
    b: &Branch,
    arc: &[f64],
    tan: &[Vector3<f64>],
    nor: &[Vector3<f64>],
    s: f64,
) -> (Point3<f64>, Vector3<f64>, Vector3<f64>) {
    let (p, _, i, t) = interpolate(b, arc, s);
    let mt = tan[i] * (1.0 - t) + tan[i + 1] * t;
    let tangent = if mt.norm() > 1e-9 {
        mt.normalize()
    } else {
        (b.points_mm[i + 1] - b.points_mm[i]).normalize()
    };
    let mn = nor[i] * (1.0 - t) + nor[i + 1] * t;
    let normal = orthonormal(&mn, &tangent)
        .or_else(|| orthonormal(&geom::transport(&nor[i], &tan[i], &tangent), &tangent))
        .unwrap_or_else(|| geom::any_perpendicular(&tangent));
    (p, tangent, normal)
}

fn frame_normal(
    b: &Branch,
    arc: &[f64],
    tan: &[Vector3<f64>],
    nor: &[Vector3<f64>],
    s: f64,
) -> Vector3<f64> {
    frame_vectors(b, arc, tan, nor, s).2
}

impl VesselTree {
    /// The local frame at `arclength_mm` along `branch` (clamped to the branch). Panics if
    /// `branch` is not an id of this tree.
    pub fn frame_at(&self, branch: BranchId, arclength_mm: f64) -> Frame {
        let (point, tangent, normal) = frame_vectors(
            &self.branches[branch],
            &self.cache.arc[branch],
            &self.cache.tangents[branch],
            &self.cache.normals[branch],
            arclength_mm,
        );
        Frame {
            point,
            tangent,
            normal,
            binormal: tangent.cross(&normal),
        }
    }
}
