//! Construction and validation of [`VesselTree`], its derived caches and the basic accessors.

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};

use crate::error::TreeError;
use crate::geom;
use crate::model::{ArchType, Branch, BranchId, Insertion, Region, TreeParts, VesselTree};
use crate::query::{Bvh, NeighbourLists};

/// Segments shorter than this (mm) count as zero-length: they carry no direction.
pub const MIN_SEGMENT_MM: f64 = 1e-9;

/// Tolerance on the insertion direction's length (`| |d| - 1 |`).
pub const UNIT_TOLERANCE: f64 = 1e-6;

/// How far (mm) a take-off or a region bound may lie beyond the end of its branch and still be
/// accepted: arc lengths summed in another order (a generator's own bookkeeping) differ in the
/// last bits. Queries clamp arc lengths to the branch, so the excess has no effect.
pub const ARCLENGTH_TOLERANCE_MM: f64 = 1e-6;

/// Largest accepted |coordinate| (mm, each axis). A body is under 2.5 m long and a scanner's
/// patient frame puts its origin within the table travel (about 2 m), so anything farther from
/// the origin is a unit or export error; the bound also keeps every derived figure (extents,
/// voxel grids, image sizes, squared distances) far from overflow and precision loss.
pub const MAX_COORDINATE_MM: f64 = 5000.0;

/// Largest accepted lumen radius (mm). The aorta's radius is 8.5-15 mm in the shipped anatomies
/// and even a giant aortic aneurysm stays under 50 mm (10 cm diameter).
pub const MAX_RADIUS_MM: f64 = 50.0;

/// One centerline segment as a tapered tube: axis `a + t ab`, radius `ra + t dr`, t in [0, 1].
#[derive(Debug, Clone)]
pub(crate) struct Segment {
    pub(crate) a: Point3<f64>,
    pub(crate) ab: Vector3<f64>,
    pub(crate) inv_len2: f64,
    pub(crate) ra: f64,
    pub(crate) dr: f64,
    pub(crate) branch: u32,
    pub(crate) index: u32,
    /// Arc length of `a` on its branch.
    pub(crate) s0: f64,
    pub(crate) len: f64,
}

impl Segment {
    /// Axis-aligned bounds of the centerline segment (not inflated by the radius).
    pub(crate) fn aabb(&self) -> ([f64; 3], [f64; 3]) {
        let b = self.a + self.ab;
        (
            [self.a.x.min(b.x), self.a.y.min(b.y), self.a.z.min(b.z)],
            [self.a.x.max(b.x), self.a.y.max(b.y), self.a.z.max(b.z)],
        )
    }

    pub(crate) fn r_max(&self) -> f64 {
        self.ra.max(self.ra + self.dr)
    }
}

/// Data derived from the parts at construction; never serialised.
#[derive(Debug, Clone)]
pub(crate) struct TreeCache {
    pub(crate) name_index: BTreeMap<String, BranchId>,
    pub(crate) region_index: BTreeMap<String, usize>,
    pub(crate) parent: Vec<Option<BranchId>>,
    pub(crate) children: Vec<Vec<BranchId>>,
    /// Depth in the tree (root 0), for path queries.
    pub(crate) depth: Vec<u32>,
    /// Cumulative arc length per point, per branch (mm; first entry 0).
    pub(crate) arc: Vec<Vec<f64>>,
    /// Global index of each branch's first segment in `segments`.
    pub(crate) seg_offset: Vec<usize>,
    /// All segments, branch by branch in branch order.
    pub(crate) segments: Vec<Segment>,
    /// Parallel-transported unit normals at each centerline point, per branch.
    pub(crate) normals: Vec<Vec<Vector3<f64>>>,
    /// Unit tangents at each centerline point (mean of the adjacent segment directions).
    pub(crate) tangents: Vec<Vec<Vector3<f64>>>,
    pub(crate) bvh: Bvh,
    pub(crate) neighbours: NeighbourLists,
}

fn check_point(branch: &str, point: usize, p: &Point3<f64>) -> Result<(), TreeError> {
    for (axis, value) in ['x', 'y', 'z'].into_iter().zip([p.x, p.y, p.z]) {
        if !value.is_finite() {
            return Err(TreeError::NonFiniteCoordinate {
                branch: branch.to_owned(),
                point,
                axis,
                value,
            });
        }
        if value.abs() > MAX_COORDINATE_MM {
            return Err(TreeError::CoordinateOutOfRange {
                branch: branch.to_owned(),
                point,
                axis,
                value,
            });
        }
    }
    Ok(())
}

/// Checks one branch's own geometry and returns its cumulative arc lengths.
fn check_branch_geometry(b: &Branch) -> Result<Vec<f64>, TreeError> {
    let name = &b.name;
    if b.points_mm.len() < 2 {
        return Err(TreeError::TooFewPoints {
            branch: name.clone(),
            count: b.points_mm.len(),
        });
    }
    if b.points_mm.len() != b.radii_mm.len() {
        return Err(TreeError::LengthMismatch {
            branch: name.clone(),
            points: b.points_mm.len(),
            radii: b.radii_mm.len(),
        });
    }
    for (i, (p, &r)) in b.points_mm.iter().zip(&b.radii_mm).enumerate() {
        check_point(name, i, p)?;
        if !r.is_finite() {
            return Err(TreeError::NonFiniteRadius {
                branch: name.clone(),
                point: i,
                radius_mm: r,
            });
        }
        if r <= 0.0 {
            return Err(TreeError::NonPositiveRadius {
                branch: name.clone(),
                point: i,
                radius_mm: r,
            });
        }
        if r > MAX_RADIUS_MM {
            return Err(TreeError::RadiusOutOfRange {
                branch: name.clone(),
                point: i,
                radius_mm: r,
            });
        }
    }
    let mut arc = Vec::with_capacity(b.points_mm.len());
    let mut s = 0.0;
    arc.push(s);
    for (i, w) in b.points_mm.windows(2).enumerate() {
        let len = (w[1] - w[0]).norm();
        if len < MIN_SEGMENT_MM {
            return Err(TreeError::ZeroLengthSegment {
                branch: name.clone(),
                point: i,
            });
        }
        s += len;
        arc.push(s);
    }
    Ok(arc)
}

/// Point and radius at arc length `s` (clamped to the branch) given its arc-length table.
pub(crate) fn interpolate(b: &Branch, arc: &[f64], s: f64) -> (Point3<f64>, f64, usize, f64) {
    let n = arc.len();
    let s = s.clamp(0.0, arc[n - 1]);
    let i = arc.partition_point(|&x| x <= s).clamp(1, n - 1) - 1;
    let len = arc[i + 1] - arc[i];
    let t = ((s - arc[i]) / len).clamp(0.0, 1.0);
    let p = b.points_mm[i] + (b.points_mm[i + 1] - b.points_mm[i]) * t;
    let r = b.radii_mm[i] + (b.radii_mm[i + 1] - b.radii_mm[i]) * t;
    (p, r, i, t)
}

impl VesselTree {
    /// Validates the parts and builds the tree with its caches (arc lengths, links, frames,
    /// the segment BVH and the neighbour lists of the local search).
    ///
    /// Checks, in this order (the first failure is returned): every branch's own geometry in
    /// list order (non-empty unique name, at least 2 points, as many radii as points, finite
    /// coordinates within +-[`MAX_COORDINATE_MM`], radii in (0, [`MAX_RADIUS_MM`]], no
    /// zero-length segment); exactly one root; every
    /// parent exists; no parent cycle; every parent listed before its children; root take-off 0;
    /// every take-off within the parent and the child's first point inside the parent's lumen
    /// there; the insertion; the regions. See `assets/vessels/README.md` for the full rules.
    pub fn from_parts(
        name: String,
        arch_type: Option<ArchType>,
        bovine: bool,
        branches: Vec<Branch>,
        insertion: Insertion,
        regions: Vec<Region>,
    ) -> Result<VesselTree, TreeError> {
        // 1. Each branch on its own.
        let mut name_index: BTreeMap<String, BranchId> = BTreeMap::new();
        let mut arc = Vec::with_capacity(branches.len());
        for (i, b) in branches.iter().enumerate() {
            if b.name.is_empty() {
                return Err(TreeError::EmptyName { index: i });
            }
            if let Some(&first) = name_index.get(&b.name) {
                return Err(TreeError::DuplicateName {
                    branch: b.name.clone(),
                    index: i,
                    first_index: first,
                });
            }
            name_index.insert(b.name.clone(), i);
            arc.push(check_branch_geometry(b)?);
        }

        // 2. Topology.
        let roots: Vec<&Branch> = branches.iter().filter(|b| b.parent.is_none()).collect();
        match roots.len() {
            0 => return Err(TreeError::MissingRoot),
            1 => {}
            _ => {
                return Err(TreeError::SeveralRoots {
                    first: roots[0].name.clone(),
                    second: roots[1].name.clone(),
                });
            }
        }
        let mut parent = vec![None; branches.len()];
        for (i, b) in branches.iter().enumerate() {
            if let Some(p) = &b.parent {
                match name_index.get(p) {
                    Some(&pi) => parent[i] = Some(pi),
                    None => {
                        return Err(TreeError::UnknownParent {
                            branch: b.name.clone(),
                            parent: p.clone(),
                        });
                    }
                }
            }
        }
        for i in 0..branches.len() {
            // Walk up at most n steps; coming back to i means a cycle.
            let mut cur = parent[i];
            let mut chain = vec![branches[i].name.clone()];
            let mut steps = 0;
            while let Some(c) = cur {
                chain.push(branches[c].name.clone());
                if c == i {
                    return Err(TreeError::Cycle {
                        branch: branches[i].name.clone(),
                        cycle: chain,
                    });
                }
                steps += 1;
                if steps > branches.len() {
                    // A cycle not through i; it is reported when the loop reaches one of its members.
                    break;
                }
                cur = parent[c];
            }
        }
        for (i, b) in branches.iter().enumerate() {
            if let Some(pi) = parent[i]
                && pi > i
            {
                return Err(TreeError::ParentAfterChild {
                    branch: b.name.clone(),
                    index: i,
                    parent: branches[pi].name.clone(),
                    parent_index: pi,
                });
            }
        }

        // 3. Take-offs.
        for (i, b) in branches.iter().enumerate() {
            let Some(pi) = parent[i] else {
                if b.takeoff_mm != 0.0 {
                    return Err(TreeError::RootTakeoff {
                        branch: b.name.clone(),
                        takeoff_mm: b.takeoff_mm,
                    });
                }
                continue;
            };
            let pb = &branches[pi];
            let plen = *arc[pi].last().expect("at least 2 points");
            if !(b.takeoff_mm >= 0.0 && b.takeoff_mm <= plen + ARCLENGTH_TOLERANCE_MM) {
                return Err(TreeError::TakeoffOutsideParent {
                    branch: b.name.clone(),
                    parent: pb.name.clone(),
                    takeoff_mm: b.takeoff_mm,
                    parent_length_mm: plen,
                });
            }
            let (c, r, _, _) = interpolate(pb, &arc[pi], b.takeoff_mm);
            let d = (b.points_mm[0] - c).norm();
            if d > r {
                return Err(TreeError::TakeoffOffParent {
                    branch: b.name.clone(),
                    parent: pb.name.clone(),
                    takeoff_mm: b.takeoff_mm,
                    distance_mm: d,
                    radius_mm: r,
                });
            }
        }

        // 4. Insertion.
        let Some(&ins_branch) = name_index.get(&insertion.branch) else {
            return Err(TreeError::InsertionUnknownBranch {
                branch: insertion.branch.clone(),
            });
        };
        let ip = &insertion.point_mm;
        for (axis, value) in ['x', 'y', 'z'].into_iter().zip([ip.x, ip.y, ip.z]) {
            if !value.is_finite() {
                return Err(TreeError::InsertionNonFinite { axis, value });
            }
        }
        {
            let b = &branches[ins_branch];
            let mut best = (f64::INFINITY, 0.0);
            for (i, w) in b.points_mm.windows(2).enumerate() {
                let ab = w[1] - w[0];
                let t = geom::closest_t(ip, &w[0], &ab, 1.0 / ab.norm_squared());
                let d = (ip - (w[0] + ab * t)).norm();
                if d < best.0 {
                    best = (d, b.radii_mm[i] + (b.radii_mm[i + 1] - b.radii_mm[i]) * t);
                }
            }
            if best.0 > best.1 {
                return Err(TreeError::InsertionOutsideLumen {
                    branch: b.name.clone(),
                    distance_mm: best.0,
                    radius_mm: best.1,
                });
            }
        }
        let norm = insertion.direction.norm();
        if !norm.is_finite() || (norm - 1.0).abs() > UNIT_TOLERANCE {
            return Err(TreeError::InsertionDirection { norm });
        }

        // 5. Regions.
        let mut region_index = BTreeMap::new();
        for (i, reg) in regions.iter().enumerate() {
            if reg.name.is_empty() {
                return Err(TreeError::EmptyRegionName { index: i });
            }
            if region_index.insert(reg.name.clone(), i).is_some() {
                return Err(TreeError::DuplicateRegion {
                    region: reg.name.clone(),
                });
            }
            let Some(&bi) = name_index.get(&reg.branch) else {
                return Err(TreeError::RegionUnknownBranch {
                    region: reg.name.clone(),
                    branch: reg.branch.clone(),
                });
            };
            let len = *arc[bi].last().expect("at least 2 points");
            if !(reg.start_mm >= 0.0
                && reg.start_mm <= reg.end_mm
                && reg.end_mm <= len + ARCLENGTH_TOLERANCE_MM)
            {
                return Err(TreeError::RegionInterval {
                    region: reg.name.clone(),
                    branch: reg.branch.clone(),
                    start_mm: reg.start_mm,
                    end_mm: reg.end_mm,
                    length_mm: len,
                });
            }
        }

        let cache = TreeCache::build(&branches, name_index, region_index, parent, arc);
        Ok(VesselTree {
            name,
            arch_type,
            bovine,
            branches,
            insertion,
            regions,
            cache,
        })
    }

    /// Takes the tree apart (e.g. to transform it and build a new one).
    pub fn into_parts(self) -> TreeParts {
        TreeParts {
            name: self.name,
            arch_type: self.arch_type,
            bovine: self.bovine,
            branches: self.branches,
            insertion: self.insertion,
            regions: self.regions,
        }
    }

    /// A copy of the parts.
    pub fn to_parts(&self) -> TreeParts {
        self.clone().into_parts()
    }

    /// Human-readable identifier.
    pub fn name(&self) -> &str {
        &self.name
    }

    /// Arch type, if known.
    pub fn arch_type(&self) -> Option<ArchType> {
        self.arch_type
    }

    /// Bovine branching variant (LCCA from the BCT).
    pub fn bovine(&self) -> bool {
        self.bovine
    }

    /// All branches; the root first, parents before children. A branch's index is its [`BranchId`].
    pub fn branches(&self) -> &[Branch] {
        &self.branches
    }

    /// The branch with this id. Panics if `id` is not an id of this tree (like slice indexing).
    pub fn branch(&self, id: BranchId) -> &Branch {
        &self.branches[id]
    }

    /// Id of the branch with this name.
    pub fn branch_id(&self, name: &str) -> Option<BranchId> {
        self.cache.name_index.get(name).copied()
    }

    /// The root branch's id (always 0: the root is listed first).
    pub fn root(&self) -> BranchId {
        0
    }

    /// Device entry.
    pub fn insertion(&self) -> &Insertion {
        &self.insertion
    }

    /// Id of the branch holding the insertion point.
    pub fn insertion_branch(&self) -> BranchId {
        self.cache.name_index[&self.insertion.branch]
    }

    /// All regions, in file order.
    pub fn regions(&self) -> &[Region] {
        &self.regions
    }

    /// The region with this name.
    pub fn region(&self, name: &str) -> Option<&Region> {
        self.cache.region_index.get(name).map(|&i| &self.regions[i])
    }

    /// Parent of a branch (`None` for the root).
    pub fn parent(&self, id: BranchId) -> Option<BranchId> {
        self.cache.parent[id]
    }

    /// Children of a branch, in branch order.
    pub fn children(&self, id: BranchId) -> &[BranchId] {
        &self.cache.children[id]
    }

    /// Cumulative arc length (mm) at each centerline point of a branch; starts at 0.
    pub fn arc_lengths(&self, id: BranchId) -> &[f64] {
        &self.cache.arc[id]
    }

    /// Centerline length of a branch, mm.
    pub fn length_mm(&self, id: BranchId) -> f64 {
        *self.cache.arc[id]
            .last()
            .expect("validated: at least 2 points")
    }

    /// Centerline point and lumen radius (both linearly interpolated) at `arclength_mm` along a
    /// branch; the arc length is clamped to `[0, length_mm(branch)]`.
    pub fn point_at(&self, branch: BranchId, arclength_mm: f64) -> (Point3<f64>, f64) {
        let (p, r, _, _) = interpolate(
            &self.branches[branch],
            &self.cache.arc[branch],
            arclength_mm,
        );
        (p, r)
    }

    /// Number of centerline segments over all branches.
    pub fn segment_count(&self) -> usize {
        self.cache.segments.len()
    }
}

impl TreeCache {
    fn build(
        branches: &[Branch],
        name_index: BTreeMap<String, BranchId>,
        region_index: BTreeMap<String, usize>,
        parent: Vec<Option<BranchId>>,
        arc: Vec<Vec<f64>>,
    ) -> TreeCache {
        let n = branches.len();
        let mut children = vec![Vec::new(); n];
        let mut depth = vec![0u32; n];
        for i in 0..n {
            if let Some(p) = parent[i] {
                children[p].push(i);
                depth[i] = depth[p] + 1;
            }
        }
        let mut seg_offset = Vec::with_capacity(n);
        let mut segments = Vec::new();
        for (bi, b) in branches.iter().enumerate() {
            seg_offset.push(segments.len());
            for i in 0..b.points_mm.len() - 1 {
                let a = b.points_mm[i];
                let ab = b.points_mm[i + 1] - a;
                segments.push(Segment {
                    a,
                    ab,
                    inv_len2: 1.0 / ab.norm_squared(),
                    ra: b.radii_mm[i],
                    dr: b.radii_mm[i + 1] - b.radii_mm[i],
                    branch: bi as u32,
                    index: i as u32,
                    s0: arc[bi][i],
                    len: arc[bi][i + 1] - arc[bi][i],
                });
            }
        }
        let (tangents, normals) = crate::frame::build_frames(branches, &parent, &arc);
        let bvh = Bvh::build(&segments);
        let neighbours = NeighbourLists::build(&segments, &bvh);
        TreeCache {
            name_index,
            region_index,
            parent,
            children,
            depth,
            arc,
            seg_offset,
            segments,
            normals,
            tangents,
            bvh,
            neighbours,
        }
    }
}
