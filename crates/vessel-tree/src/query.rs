//! Point queries against the centerline segments: nearest centerline point, the lumen segment
//! that best contains a point, and the signed lumen clearance.
//!
//! # The lumen model
//! Each centerline segment `a -> b` with radii `ra -> rb` is a tapered tube: a point `p` is
//! matched to the closest axis point `c(t)`, `t` in [0, 1], and its *clearance* to that segment
//! is `r(t) - |p - c(t)|` with `r(t)` the linearly interpolated radius (at the segment ends this
//! is a ball of the end radius, so consecutive segments join without gaps). The lumen is the
//! union of all segment tubes of all branches; at a bifurcation the child's first segments lie
//! inside the parent's tube, and the union is what counts. The clearance of a point is the
//! largest clearance over all segments: positive inside the lumen, negative outside, and where
//! positive a lower bound on the distance to the wall of the best containing tube.
//!
//! # Search structures
//! A flat bounding-volume hierarchy (BVH) over the segments (axis-aligned boxes of the
//! centerline segments, median splits on the longest axis, leaves of up to [`LEAF_SIZE`]
//! segments, each node storing the largest radius below it) answers the global queries with
//! branch-and-bound. It is hand-written rather than parry3d-f64's `Bvh` (0.31.1) because that
//! was measured slower on the global queries: rebuilt on it (leaves of up to 8 consecutive
//! segments of a branch, binned SAH build, one tree over the axis boxes for `nearest` and one
//! over the radius-grown boxes for the containment queries, bounded by the signed distance to
//! the box), with bit-identical results (golden hash, brute-force and local-search tests
//! passed), `nearest` took 1.14-1.22x and `best_containing` 1.18-1.26x the time of this one,
//! `inside_lumen` 0.60-0.65x and `best_containing_near` 1.00x (fastest batches of
//! `cargo bench -p vessel-tree --bench queries`, both builds in one session; one segment per
//! leaf was 1.4x and 1.9-2.2x). The README's "parry3d-f64 comparison" has the table.
//!
//! For the physics loop, [`VesselTree::best_containing_near`] starts from the previous
//! segment and only looks at a precomputed neighbour list (a Verlet list: every segment whose
//! tube comes within [`NEIGHBOUR_MARGIN_MM`] of the hint's tube), then proves its answer
//! optimal with a triangle-inequality certificate, falling back to the BVH when it cannot.
//! Its result is therefore always the global one.
//!
//! Ties (equal clearance or distance) go to the lowest global segment index (branch order,
//! then segment order), in every search, so all searches agree bit for bit.

use nalgebra::Point3;

use crate::geom;
use crate::model::{BranchId, VesselTree};
use crate::path::TreeLocation;
use crate::tree::Segment;

/// Maximum number of segments in a BVH leaf.
pub const LEAF_SIZE: usize = 4;

/// How far (mm) beyond touching two segment tubes may be and still be neighbours in the local
/// search's lists. The local search is certified (needs no BVH fallback) whenever the query
/// point lies within about half this margin outside the hint segment's tube.
pub const NEIGHBOUR_MARGIN_MM: f64 = 2.0;

/// Safety margin (mm) on every bound comparison, far above floating-point rounding of the
/// bounds (~1e-13 mm on anatomy coordinates) so pruning never drops a segment that a full
/// scan would pick.
const BOUND_EPS_MM: f64 = 1e-9;

/// Identifies one centerline segment: `segment` goes from point `segment` to `segment + 1` of
/// `branch`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct SegmentRef {
    /// Branch id.
    pub branch: BranchId,
    /// Segment index on the branch (0 to point count - 2).
    pub segment: usize,
}

/// Result of a point query: the matched segment and the closest point on its centerline.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CenterlineHit {
    /// The matched segment.
    pub segment: SegmentRef,
    /// Position of the closest point on the segment, 0 at its first point, 1 at its second.
    pub t: f64,
    /// Closest centerline point, mm, LPS.
    pub point: Point3<f64>,
    /// Lumen radius at `point` (linearly interpolated), mm.
    pub radius_mm: f64,
    /// Distance from the query point to `point`, mm.
    pub distance_mm: f64,
    /// Arc length of `point` on its branch, mm.
    pub arclength_mm: f64,
}

impl CenterlineHit {
    /// `radius_mm - distance_mm`: positive inside this segment's tube.
    pub fn clearance_mm(&self) -> f64 {
        self.radius_mm - self.distance_mm
    }

    /// The hit as a location on the tree (branch and arc length).
    pub fn location(&self) -> TreeLocation {
        TreeLocation {
            branch: self.segment.branch,
            arclength_mm: self.arclength_mm,
        }
    }
}

/// One BVH node. Internal nodes have `count == 0`, their left child at `self + 1` and the right
/// child at `right_or_first`; leaves list `count` segments from `order[right_or_first..]`.
#[derive(Debug, Clone)]
struct Node {
    min: [f64; 3],
    max: [f64; 3],
    r_max: f64,
    right_or_first: u32,
    count: u32,
}

/// Flat BVH over the segments.
#[derive(Debug, Clone)]
pub(crate) struct Bvh {
    nodes: Vec<Node>,
    /// Global segment indices in leaf order.
    order: Vec<u32>,
}

/// Size of the traversal stacks. The traversal pops one node and pushes two, so it holds at most
/// depth + 1 entries; the median split halves the segment count at each level, so the depth is
/// ceil(log2(n / LEAF_SIZE)) + 1, and 48 entries cover 2^48 segments, more than fits in memory.
/// Kept small because the stack is initialised on every query.
const STACK: usize = 48;

impl Bvh {
    pub(crate) fn build(segments: &[Segment]) -> Bvh {
        let mut order: Vec<u32> = (0..segments.len() as u32).collect();
        let mut nodes = Vec::with_capacity(2 * segments.len() / LEAF_SIZE + 2);
        let boxes: Vec<([f64; 3], [f64; 3])> = segments.iter().map(Segment::aabb).collect();
        Self::build_rec(segments, &boxes, &mut order, 0, &mut nodes);
        Bvh { nodes, order }
    }

    fn build_rec(
        segments: &[Segment],
        boxes: &[([f64; 3], [f64; 3])],
        order: &mut [u32],
        first: usize,
        nodes: &mut Vec<Node>,
    ) -> usize {
        let mut min = [f64::INFINITY; 3];
        let mut max = [f64::NEG_INFINITY; 3];
        let mut cmin = [f64::INFINITY; 3];
        let mut cmax = [f64::NEG_INFINITY; 3];
        let mut r_max: f64 = 0.0;
        for &g in order.iter() {
            let (bmin, bmax) = &boxes[g as usize];
            for k in 0..3 {
                min[k] = min[k].min(bmin[k]);
                max[k] = max[k].max(bmax[k]);
                let c = 0.5 * (bmin[k] + bmax[k]);
                cmin[k] = cmin[k].min(c);
                cmax[k] = cmax[k].max(c);
            }
            r_max = r_max.max(segments[g as usize].r_max());
        }
        let me = nodes.len();
        nodes.push(Node {
            min,
            max,
            r_max,
            right_or_first: first as u32,
            count: order.len() as u32,
        });
        if order.len() <= LEAF_SIZE {
            return me;
        }
        let ext = [cmax[0] - cmin[0], cmax[1] - cmin[1], cmax[2] - cmin[2]];
        let axis = if ext[0] >= ext[1] && ext[0] >= ext[2] {
            0
        } else if ext[1] >= ext[2] {
            1
        } else {
            2
        };
        // Sort by centroid on the axis, ties by index: deterministic.
        order.sort_by(|&a, &b| {
            let ca = boxes[a as usize].0[axis] + boxes[a as usize].1[axis];
            let cb = boxes[b as usize].0[axis] + boxes[b as usize].1[axis];
            ca.total_cmp(&cb).then(a.cmp(&b))
        });
        let mid = order.len() / 2;
        let (left, right) = order.split_at_mut(mid);
        Self::build_rec(segments, boxes, left, first, nodes);
        let r = Self::build_rec(segments, boxes, right, first + mid, nodes);
        nodes[me].count = 0;
        nodes[me].right_or_first = r as u32;
        me
    }

    /// Global index, `t` and squared distance of the segment nearest to `p`.
    fn nearest(&self, segments: &[Segment], p: &Point3<f64>) -> (u32, f64, f64) {
        let pa = [p.x, p.y, p.z];
        let mut best = (u32::MAX, 0.0, f64::INFINITY);
        let mut stack = [(0u32, 0.0f64); STACK];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let (ni, nd2) = stack[sp];
            if nd2 > best.2 * (1.0 + 1e-12) + 1e-18 {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let first = node.right_or_first as usize;
                for &g in &self.order[first..first + node.count as usize] {
                    let s = &segments[g as usize];
                    let t = geom::closest_t(p, &s.a, &s.ab, s.inv_len2);
                    let d2 = (p - (s.a + s.ab * t)).norm_squared();
                    if d2 < best.2 || (d2 == best.2 && g < best.0) {
                        best = (g, t, d2);
                    }
                }
            } else {
                let l = ni + 1;
                let r = node.right_or_first;
                let ln = &self.nodes[l as usize];
                let rn = &self.nodes[r as usize];
                let dl = geom::dist2_point_aabb(&pa, &ln.min, &ln.max);
                let dr = geom::dist2_point_aabb(&pa, &rn.min, &rn.max);
                // Push the farther child first so the nearer is explored first.
                if dl <= dr {
                    stack[sp] = (r, dr);
                    stack[sp + 1] = (l, dl);
                } else {
                    stack[sp] = (l, dl);
                    stack[sp + 1] = (r, dr);
                }
                sp += 2;
            }
        }
        best
    }

    /// Global index, `t` and clearance of the segment with the largest clearance at `p`.
    ///
    /// With a finite `stop_above`, returns as soon as some segment's clearance exceeds it (the
    /// result is then that segment, not necessarily the best): `inside_lumen` needs only one.
    fn best_containing(
        &self,
        segments: &[Segment],
        p: &Point3<f64>,
        stop_above: f64,
    ) -> (u32, f64, f64) {
        let pa = [p.x, p.y, p.z];
        let mut best = (u32::MAX, 0.0, f64::NEG_INFINITY);
        let mut stack = [(0u32, f64::INFINITY); STACK];
        let mut sp = 1;
        while sp > 0 {
            sp -= 1;
            let (ni, bound) = stack[sp];
            if bound + BOUND_EPS_MM < best.2 {
                continue;
            }
            let node = &self.nodes[ni as usize];
            if node.count > 0 {
                let first = node.right_or_first as usize;
                for &g in &self.order[first..first + node.count as usize] {
                    let (t, c) = clearance(&segments[g as usize], p);
                    if c > best.2 || (c == best.2 && g < best.0) {
                        best = (g, t, c);
                    }
                }
                if best.2 > stop_above {
                    return best;
                }
            } else {
                let l = ni + 1;
                let r = node.right_or_first;
                let ln = &self.nodes[l as usize];
                let rn = &self.nodes[r as usize];
                let bl = ln.r_max - geom::dist2_point_aabb(&pa, &ln.min, &ln.max).sqrt();
                let br = rn.r_max - geom::dist2_point_aabb(&pa, &rn.min, &rn.max).sqrt();
                if bl >= br {
                    stack[sp] = (r, br);
                    stack[sp + 1] = (l, bl);
                } else {
                    stack[sp] = (l, bl);
                    stack[sp + 1] = (r, br);
                }
                sp += 2;
            }
        }
        best
    }
}

/// `t` of the closest axis point and the clearance `r(t) - distance` of `p` to one segment.
#[inline]
fn clearance(s: &Segment, p: &Point3<f64>) -> (f64, f64) {
    let t = geom::closest_t(p, &s.a, &s.ab, s.inv_len2);
    let d = (p - (s.a + s.ab * t)).norm();
    (t, s.ra + s.dr * t - d)
}

/// Lower bound (mm) on the distance between two segments' centerlines: the exact closest
/// distance of the two segments minus a rounding margin.
fn segment_distance(s: &Segment, o: &Segment) -> f64 {
    // Closest points of two segments (Ericson, Real-Time Collision Detection, 5.1.9); both
    // segments have non-zero length.
    let d1 = s.ab;
    let d2 = o.ab;
    let r = s.a - o.a;
    let a = d1.dot(&d1);
    let e = d2.dot(&d2);
    let f = d2.dot(&r);
    let c = d1.dot(&r);
    let b = d1.dot(&d2);
    let denom = a * e - b * b;
    let mut sp = if denom > 1e-12 * a * e {
        ((b * f - c * e) / denom).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let mut tp = (b * sp + f) / e;
    if tp < 0.0 {
        tp = 0.0;
        sp = (-c / a).clamp(0.0, 1.0);
    } else if tp > 1.0 {
        tp = 1.0;
        sp = ((b - c) / a).clamp(0.0, 1.0);
    }
    let p1 = s.a + d1 * sp;
    let p2 = o.a + d2 * tp;
    ((p1 - p2).norm() - 1e-9).max(0.0)
}

/// Per segment `j`: the segments whose tubes may beat `j`'s at points near `j`, each with the
/// bound offset `r_max(k) - dist(j, k)`, sorted by that offset, largest first (ties by index).
#[derive(Debug, Clone)]
pub(crate) struct NeighbourLists {
    offsets: Vec<u32>,
    items: Vec<(u32, f64)>,
}

impl NeighbourLists {
    pub(crate) fn build(segments: &[Segment], bvh: &Bvh) -> NeighbourLists {
        let mut offsets = Vec::with_capacity(segments.len() + 1);
        let mut items = Vec::new();
        let mut stack = Vec::with_capacity(STACK);
        let mut found: Vec<(u32, f64)> = Vec::new();
        for (j, sj) in segments.iter().enumerate() {
            offsets.push(items.len() as u32);
            let (jmin, jmax) = sj.aabb();
            let rj = sj.r_max();
            found.clear();
            stack.clear();
            stack.push(0u32);
            while let Some(ni) = stack.pop() {
                let node = &bvh.nodes[ni as usize];
                // Every segment below is at least this far from j; prune when their tubes
                // cannot come within the margin of j's.
                let d = geom::dist_aabb_aabb(&jmin, &jmax, &node.min, &node.max);
                if d >= rj + node.r_max + NEIGHBOUR_MARGIN_MM {
                    continue;
                }
                if node.count > 0 {
                    let first = node.right_or_first as usize;
                    for &g in &bvh.order[first..first + node.count as usize] {
                        let sk = &segments[g as usize];
                        let dk = if g as usize == j {
                            0.0
                        } else {
                            segment_distance(sj, sk)
                        };
                        if dk < rj + sk.r_max() + NEIGHBOUR_MARGIN_MM {
                            found.push((g, sk.r_max() - dk));
                        }
                    }
                } else {
                    stack.push(node.right_or_first);
                    stack.push(ni + 1);
                }
            }
            found.sort_by(|a, b| b.1.total_cmp(&a.1).then(a.0.cmp(&b.0)));
            items.extend_from_slice(&found);
        }
        offsets.push(items.len() as u32);
        NeighbourLists { offsets, items }
    }

    fn list(&self, j: usize) -> &[(u32, f64)] {
        &self.items[self.offsets[j] as usize..self.offsets[j + 1] as usize]
    }

    /// Total number of neighbour entries (for diagnostics).
    pub(crate) fn len(&self) -> usize {
        self.items.len()
    }
}

impl VesselTree {
    fn hit(&self, g: u32, t: f64, p: &Point3<f64>) -> CenterlineHit {
        // No candidate at all only happens for a non-finite query point (every comparison
        // with NaN fails): answer segment 0 with a NaN or infinite distance rather than panic.
        let (g, t) = if g == u32::MAX { (0, 0.0) } else { (g, t) };
        let s = &self.cache.segments[g as usize];
        let point = s.a + s.ab * t;
        CenterlineHit {
            segment: SegmentRef {
                branch: s.branch as usize,
                segment: s.index as usize,
            },
            t,
            point,
            radius_mm: s.ra + s.dr * t,
            distance_mm: (p - point).norm(),
            arclength_mm: s.s0 + s.len * t,
        }
    }

    /// Global index of a segment reference, if it names a segment of this tree.
    fn global_index(&self, r: SegmentRef) -> Option<usize> {
        let off = *self.cache.seg_offset.get(r.branch)?;
        let n = self.branches[r.branch].points_mm.len() - 1;
        (r.segment < n).then_some(off + r.segment)
    }

    /// The closest centerline point of the whole tree to `p` (BVH search).
    ///
    /// Like every point query, a non-finite `p` (a diverged simulation) does not panic: the hit
    /// names segment 0 and its distance is NaN or infinite.
    pub fn nearest(&self, p: &Point3<f64>) -> CenterlineHit {
        let (g, t, _) = self.cache.bvh.nearest(&self.cache.segments, p);
        self.hit(g, t, p)
    }

    /// The segment whose tube contains `p` most deeply: the largest clearance
    /// `radius - distance` over all segments (BVH search). Inside the lumen this is the vessel
    /// the point is in (at a bifurcation, whichever tube has more room around the point);
    /// outside, the tube whose wall is nearest in that sense.
    pub fn best_containing(&self, p: &Point3<f64>) -> CenterlineHit {
        let (g, t, _) = self
            .cache
            .bvh
            .best_containing(&self.cache.segments, p, f64::INFINITY);
        self.hit(g, t, p)
    }

    /// Signed lumen clearance at `p`, mm: the largest `radius - distance` over all segments;
    /// `> 0` inside the union of the branch tubes (bifurcations included). Not finite (and so
    /// never inside) for a non-finite point.
    pub fn lumen_clearance(&self, p: &Point3<f64>) -> f64 {
        self.cache
            .bvh
            .best_containing(&self.cache.segments, p, f64::INFINITY)
            .2
    }

    /// Whether `p` is strictly inside the lumen (clearance > 0).
    ///
    /// Same answer as `lumen_clearance(p) > 0.0`, but stops at the first containing tube.
    pub fn inside_lumen(&self, p: &Point3<f64>) -> bool {
        self.cache
            .bvh
            .best_containing(&self.cache.segments, p, 0.0)
            .2
            > 0.0
    }

    /// [`VesselTree::best_containing`] for the physics loop: starts from `hint` (the segment
    /// found for this point, or a nearby one, at the previous step) and searches only the
    /// hint's precomputed neighbour list, without the BVH.
    ///
    /// The answer is always identical to `best_containing(p)` (same segment, same bits): the
    /// local answer is returned only when a triangle-inequality certificate proves no segment
    /// outside the list can beat it, otherwise the BVH search runs. The certificate holds
    /// whenever `p` lies less than about [`NEIGHBOUR_MARGIN_MM`]` / 2` outside the hint
    /// segment's tube (in particular whenever `p` is inside it), which is the normal case for a
    /// device node that moved less than a millimetre. A hint that names no segment of this tree
    /// also falls back to the BVH.
    pub fn best_containing_near(&self, p: &Point3<f64>, hint: SegmentRef) -> CenterlineHit {
        let segments = &self.cache.segments;
        let Some(j) = self.global_index(hint) else {
            return self.best_containing(p);
        };
        let sj = &segments[j];
        let tj = geom::closest_t(p, &sj.a, &sj.ab, sj.inv_len2);
        let dj = (p - (sj.a + sj.ab * tj)).norm();
        let mut best = (u32::MAX, 0.0, f64::NEG_INFINITY);
        for &(k, offset) in self.cache.neighbours.list(j) {
            // clearance_k(p) <= r_max(k) - dist(p, k) <= offset + dj; the list is sorted by
            // offset, so once this bound falls below the best, nothing later can beat it.
            if offset + dj + BOUND_EPS_MM < best.2 {
                break;
            }
            let (t, c) = clearance(&segments[k as usize], p);
            if c > best.2 || (c == best.2 && k < best.0) {
                best = (k, t, c);
            }
        }
        // Segments outside the list are at least r_max(j) + r_max(k) + margin from j, so their
        // clearance at p is at most dj - r_max(j) - margin.
        if best.2 > dj - sj.r_max() - NEIGHBOUR_MARGIN_MM + BOUND_EPS_MM {
            self.hit(best.0, best.1, p)
        } else {
            self.best_containing(p)
        }
    }

    /// Whether [`VesselTree::best_containing_near`] answers `p` from `hint` without the BVH
    /// (for tests and diagnostics; the answer is the same either way).
    pub fn near_search_is_local(&self, p: &Point3<f64>, hint: SegmentRef) -> bool {
        let Some(j) = self.global_index(hint) else {
            return false;
        };
        let sj = &self.cache.segments[j];
        let tj = geom::closest_t(p, &sj.a, &sj.ab, sj.inv_len2);
        let dj = (p - (sj.a + sj.ab * tj)).norm();
        let best = self
            .cache
            .neighbours
            .list(j)
            .iter()
            .map(|&(k, _)| clearance(&self.cache.segments[k as usize], p).1)
            .fold(f64::NEG_INFINITY, f64::max);
        best > dj - sj.r_max() - NEIGHBOUR_MARGIN_MM + BOUND_EPS_MM
    }

    /// Average neighbour-list length of the local search (for diagnostics and the README).
    pub fn mean_neighbour_count(&self) -> f64 {
        self.cache.neighbours.len() as f64 / self.cache.segments.len().max(1) as f64
    }

    /// The segment reference of a branch's segment containing arc length `arclength_mm`
    /// (clamped to the branch), e.g. to seed [`VesselTree::best_containing_near`].
    pub fn segment_at(&self, branch: BranchId, arclength_mm: f64) -> SegmentRef {
        let (_, _, i, _) = crate::tree::interpolate(
            &self.branches[branch],
            &self.cache.arc[branch],
            arclength_mm,
        );
        SegmentRef { branch, segment: i }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    fn seg(a: [f64; 3], b: [f64; 3]) -> Segment {
        let a = Point3::from(a);
        let ab = Point3::from(b) - a;
        Segment {
            a,
            ab,
            inv_len2: 1.0 / ab.norm_squared(),
            ra: 1.0,
            dr: 0.0,
            branch: 0,
            index: 0,
            s0: 0.0,
            len: ab.norm(),
        }
    }

    #[test]
    fn segment_distance_cases() {
        let s = seg([0.0, 0.0, 0.0], [10.0, 0.0, 0.0]);
        // Crossing at right angles 3 mm apart.
        let o = seg([5.0, -5.0, 3.0], [5.0, 5.0, 3.0]);
        assert!((segment_distance(&s, &o) - 3.0).abs() < 1e-8);
        // Parallel, offset 2 mm, overlapping.
        let o = seg([2.0, 2.0, 0.0], [4.0, 2.0, 0.0]);
        assert!((segment_distance(&s, &o) - 2.0).abs() < 1e-8);
        // Collinear beyond the end: end to end distance.
        let o = seg([13.0, 0.0, 0.0], [20.0, 0.0, 0.0]);
        assert!((segment_distance(&s, &o) - 3.0).abs() < 1e-8);
        // Skew, closest at an endpoint of one.
        let o = seg([12.0, 4.0, 0.0], [12.0, 9.0, 0.0]);
        let want: f64 = Vector3::new(2.0, 4.0, 0.0).norm();
        assert!((segment_distance(&s, &o) - want).abs() < 1e-8);
    }

    #[test]
    fn clearance_of_a_tapered_segment() {
        let mut s = seg([0.0, 0.0, 0.0], [0.0, 0.0, 10.0]);
        s.ra = 3.0;
        s.dr = -2.0;
        let (t, c) = clearance(&s, &Point3::new(0.5, 0.0, 5.0));
        assert_eq!(t, 0.5);
        assert!((c - 1.5).abs() < 1e-12);
    }
}
