//! Paths along the tree: the centerline distance between two locations and the branches it
//! passes through.
//!
//! The tree's graph has one edge per branch piece: moving along a branch costs the arc-length
//! difference; moving from a branch's first point to its take-off on the parent costs the
//! straight *junction gap* between the two points (zero when the child starts on the parent's
//! centerline). The graph is a tree, so the shortest path between two locations is the unique
//! simple path: climb from both ends towards the root until they meet on a common branch.

use nalgebra::Point3;

use crate::model::{BranchId, VesselTree};

/// A point on the centerline: a branch and an arc length along it (mm from its first point).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TreeLocation {
    /// Branch id.
    pub branch: BranchId,
    /// Arc length along the branch, mm (clamped to the branch by every query).
    pub arclength_mm: f64,
}

impl VesselTree {
    /// Length of the straight gap between a child branch's first point and its take-off point on
    /// the parent (0 for the root).
    pub fn junction_gap_mm(&self, branch: BranchId) -> f64 {
        match self.cache.parent[branch] {
            None => 0.0,
            Some(p) => {
                let (c, _) = self.point_at(p, self.branches[branch].takeoff_mm);
                (self.branches[branch].points_mm[0] - c).norm()
            }
        }
    }

    /// Walks both locations up to their meeting branch; returns the length and fills the
    /// branch sequence if asked.
    fn walk(&self, a: &TreeLocation, b: &TreeLocation, seq: Option<&mut Vec<BranchId>>) -> f64 {
        let clamp = |l: &TreeLocation| l.arclength_mm.clamp(0.0, self.length_mm(l.branch));
        let (mut x, mut sx) = (a.branch, clamp(a));
        let (mut y, mut sy) = (b.branch, clamp(b));
        let record = seq.is_some();
        let mut up_a = Vec::new();
        let mut up_b = Vec::new();
        let mut len = 0.0;
        while x != y {
            let climb_x = self.cache.depth[x] >= self.cache.depth[y];
            let (node, s) = if climb_x {
                (&mut x, &mut sx)
            } else {
                (&mut y, &mut sy)
            };
            let p = self.cache.parent[*node].expect("a non-root branch has a parent");
            len += *s + self.junction_gap_mm(*node);
            *s = self.branches[*node].takeoff_mm;
            // Only record the branches when asked: path_length must not allocate.
            if record {
                if climb_x {
                    up_a.push(*node);
                } else {
                    up_b.push(*node);
                }
            }
            *node = p;
        }
        len += (sx - sy).abs();
        if let Some(seq) = seq {
            seq.clear();
            seq.extend_from_slice(&up_a);
            seq.push(x);
            seq.extend(up_b.iter().rev());
        }
        len
    }

    /// Centerline path length (mm) between two locations (see the module doc for the graph).
    /// Symmetric, zero for equal locations, and additive along the path. Panics if a location
    /// names a branch that is not in this tree.
    pub fn path_length(&self, a: &TreeLocation, b: &TreeLocation) -> f64 {
        self.walk(a, b, None)
    }

    /// The branches the path from `a` to `b` passes through, in order, from `a`'s branch to
    /// `b`'s (one entry when both are on the same branch).
    pub fn branch_path(&self, a: &TreeLocation, b: &TreeLocation) -> Vec<BranchId> {
        let mut seq = Vec::new();
        self.walk(a, b, Some(&mut seq));
        seq
    }

    /// The location of the centerline point nearest to `p` ([`VesselTree::nearest`]).
    pub fn locate(&self, p: &Point3<f64>) -> TreeLocation {
        self.nearest(p).location()
    }

    /// Path length between two 3-D points, each projected onto its nearest centerline point.
    pub fn path_length_between(&self, a: &Point3<f64>, b: &Point3<f64>) -> f64 {
        self.path_length(&self.locate(a), &self.locate(b))
    }

    /// Branch sequence between two 3-D points, each projected onto its nearest centerline point.
    pub fn branch_path_between(&self, a: &Point3<f64>, b: &Point3<f64>) -> Vec<BranchId> {
        self.branch_path(&self.locate(a), &self.locate(b))
    }

    /// Centerline point and radius of a location (see [`VesselTree::point_at`]).
    pub fn location_point(&self, l: &TreeLocation) -> (Point3<f64>, f64) {
        self.point_at(l.branch, l.arclength_mm)
    }
}
