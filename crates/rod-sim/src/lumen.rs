//! The vessel lumen as the contact model sees it.
//!
//! The solver needs one thing from the anatomy: for a device node at `p`, the centerline point
//! of the vessel piece that contains `p` best (largest clearance `radius - distance`, which makes
//! the lumen the *union* of the tapered tubes, bifurcations included), its tangent and its lumen
//! radius. The query starts from a hint (the node's segment at the previous step) so the physics
//! loop does a local search, not a global one.
//!
//! Implementations: [`FreeSpace`] (no wall, for cantilever tests), [`CurvedTube`] (a straight
//! lead-in, a circular bend, a straight lead-out, computed analytically) and [`TubeNetwork`]
//! (a tree of polyline tubes with per-point radii, built from a `vessel_tree::VesselTree` or by
//! hand, e.g. a Y bifurcation).

use std::sync::Arc;

use crate::device::WallClass;
use crate::v3::V3;
use serde::{Deserialize, Serialize};

/// Where a node was found last time: the starting point of the next local search.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LumenHint {
    /// Branch index (implementation-defined).
    pub branch: u32,
    /// Segment index within the branch (implementation-defined).
    pub segment: u32,
}

/// Answer of a lumen query.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LumenHit {
    /// Closest point on the chosen centerline piece, mm.
    pub center: V3,
    /// Unit centerline tangent there, or zero at a closed end (the constraint is then a ball
    /// around `center` instead of a cylinder).
    pub tangent: V3,
    /// Lumen radius at `center`, mm (`f64::INFINITY` for free space).
    pub radius_mm: f64,
    /// Where this point was found (feed it back as the next hint).
    pub hint: LumenHint,
}

impl LumenHit {
    /// Distance of `p` from the centerline piece, measured perpendicular to the tangent
    /// (the cylinder the solver linearises with), mm.
    pub fn radial_distance(&self, p: V3) -> f64 {
        let w = p - self.center;
        (w - self.tangent * self.tangent.dot(w)).norm()
    }

    /// Clearance `radius - |p - center|` (negative when `p` is outside this piece), mm.
    pub fn clearance(&self, p: V3) -> f64 {
        self.radius_mm - (p - self.center).norm()
    }
}

/// Device entry point of a lumen.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Entry {
    /// Entry point, mm.
    pub point: V3,
    /// Unit direction of insertion (into the lumen).
    pub direction: V3,
    /// Lumen hint at the entry point.
    pub hint: LumenHint,
}

/// What the contact model needs from an anatomy. Implementations must be deterministic pure
/// functions of their arguments.
pub trait Lumen {
    /// Centerline point of the piece that contains `p` best, searching locally from `hint`.
    fn query(&self, p: V3, hint: LumenHint) -> LumenHit;
    /// [`Lumen::query`] linearised with the ball around the end point where the point lies
    /// beyond a joint of two pieces of one vessel (the union of their tubes is bounded there by
    /// that ball, not by the piece's cylinder extended past its end), as solves against a
    /// compliant wall use it. The default is [`Lumen::query`]: right for smooth lumens.
    fn query_joined(&self, p: V3, hint: LumenHint) -> LumenHit {
        self.query(p, hint)
    }
    /// [`Lumen::query`] (or [`Lumen::query_joined`] with `joined`) without any fallback beyond
    /// the local search from `hint`: for a point known to lie next to the hint's piece, such
    /// as the guess for new wire just beyond the old tip. There a global scan reassigned wire
    /// pushed past a vessel's closed end to a vessel running beside it, and the barrier then
    /// held it there (rod-sim README, "Tunnelled nodes"). The default is the plain query.
    fn query_local(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        if joined {
            self.query_joined(p, hint)
        } else {
            self.query(p, hint)
        }
    }
    /// The piece of `hint`'s own vessel that contains `p` best (the local search kept to that
    /// vessel): where a node may not change vessel (the simulator's tunnel guard, README
    /// "Tunnelled nodes"). The default is [`Lumen::query_local`].
    fn query_branch(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        self.query_local(p, hint, joined)
    }
    /// Whether vessels `a` and `b` (the `branch` of two hints) are one vessel or parent and
    /// child: an edge joining them is a junction's chord, not a tunnel (the tunnel guard). The
    /// default, for lumens without a topology, is `true` (no edge is tested).
    fn adjacent(&self, _a: u32, _b: u32) -> bool {
        true
    }
    /// Where devices enter.
    fn entry(&self) -> Entry;
    /// The wall class of the piece a query's `hint` names (for its mechanics, see
    /// [`crate::WallModel`]); `Other` unless the lumen knows its anatomy.
    fn wall_class(&self, _hint: LumenHint) -> WallClass {
        WallClass::Other
    }
}

impl<T: Lumen + ?Sized> Lumen for &T {
    fn query(&self, p: V3, hint: LumenHint) -> LumenHit {
        (**self).query(p, hint)
    }
    fn query_joined(&self, p: V3, hint: LumenHint) -> LumenHit {
        (**self).query_joined(p, hint)
    }
    fn query_local(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        (**self).query_local(p, hint, joined)
    }
    fn query_branch(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        (**self).query_branch(p, hint, joined)
    }
    fn adjacent(&self, a: u32, b: u32) -> bool {
        (**self).adjacent(a, b)
    }
    fn entry(&self) -> Entry {
        (**self).entry()
    }
    fn wall_class(&self, hint: LumenHint) -> WallClass {
        (**self).wall_class(hint)
    }
}

/// No wall at all: every query reports an infinite radius. Entry at the origin along +x.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FreeSpace {
    /// Entry point (the clamp of a cantilever).
    pub entry_point: V3,
    /// Entry direction (unit).
    pub entry_direction: V3,
}

impl Lumen for FreeSpace {
    fn query(&self, p: V3, hint: LumenHint) -> LumenHit {
        LumenHit {
            center: p,
            tangent: V3::ZERO,
            radius_mm: f64::INFINITY,
            hint,
        }
    }
    fn entry(&self) -> Entry {
        Entry {
            point: self.entry_point,
            direction: self.entry_direction,
            hint: LumenHint::default(),
        }
    }
}

/// A tube of constant radius: straight lead-in along +z from the origin, a circular bend of
/// centerline radius `bend_radius_mm` turning towards +x by `bend_angle_rad`, then a straight
/// lead-out. All closest points are computed in closed form (no polyline approximation), so it
/// serves as an independent geometry for tests and the Clarabel oracle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CurvedTube {
    /// Length of the straight lead-in, mm.
    pub lead_in_mm: f64,
    /// Centerline radius of the bend, mm.
    pub bend_radius_mm: f64,
    /// Bend angle, rad (0..pi).
    pub bend_angle_rad: f64,
    /// Length of the straight lead-out, mm.
    pub lead_out_mm: f64,
    /// Lumen radius, mm.
    pub radius_mm: f64,
}

impl CurvedTube {
    fn arc_center(&self) -> V3 {
        V3::new(self.bend_radius_mm, 0.0, self.lead_in_mm)
    }

    /// Centerline point at arc length `s` from the origin (clamped to the tube).
    pub fn point_at(&self, s: f64) -> V3 {
        let arc = self.bend_radius_mm * self.bend_angle_rad;
        if s <= self.lead_in_mm {
            V3::new(0.0, 0.0, s.max(0.0))
        } else if s <= self.lead_in_mm + arc {
            let phi = (s - self.lead_in_mm) / self.bend_radius_mm;
            self.arc_center() + V3::new(-phi.cos(), 0.0, phi.sin()) * self.bend_radius_mm
        } else {
            let th = self.bend_angle_rad;
            let end = self.arc_center() + V3::new(-th.cos(), 0.0, th.sin()) * self.bend_radius_mm;
            let d = (s - self.lead_in_mm - arc).min(self.lead_out_mm);
            end + V3::new(th.sin(), 0.0, th.cos()) * d
        }
    }

    /// Total centerline length, mm.
    pub fn length_mm(&self) -> f64 {
        self.lead_in_mm + self.bend_radius_mm * self.bend_angle_rad + self.lead_out_mm
    }
}

impl Lumen for CurvedTube {
    fn query(&self, p: V3, _hint: LumenHint) -> LumenHit {
        // Lead-in.
        let z = p.z.clamp(0.0, self.lead_in_mm);
        let mut best = LumenHit {
            center: V3::new(0.0, 0.0, z),
            tangent: if p.z < 0.0 {
                V3::ZERO
            } else {
                V3::new(0.0, 0.0, 1.0)
            },
            radius_mm: self.radius_mm,
            hint: LumenHint {
                branch: 0,
                segment: 0,
            },
        };
        let mut best_d = (p - best.center).norm();
        // Bend.
        let c = self.arc_center();
        let q = p - c;
        let phi = q.z.atan2(-q.x).clamp(0.0, self.bend_angle_rad);
        let cp = c + V3::new(-phi.cos(), 0.0, phi.sin()) * self.bend_radius_mm;
        let d = (p - cp).norm();
        if d < best_d {
            best_d = d;
            best = LumenHit {
                center: cp,
                tangent: V3::new(phi.sin(), 0.0, phi.cos()),
                radius_mm: self.radius_mm,
                hint: LumenHint {
                    branch: 0,
                    segment: 1,
                },
            };
        }
        // Lead-out.
        let th = self.bend_angle_rad;
        let a = c + V3::new(-th.cos(), 0.0, th.sin()) * self.bend_radius_mm;
        let t = V3::new(th.sin(), 0.0, th.cos());
        let u = (p - a).dot(t);
        let uc = u.clamp(0.0, self.lead_out_mm);
        let cp = a + t * uc;
        let d = (p - cp).norm();
        if d < best_d {
            best = LumenHit {
                center: cp,
                tangent: if u > self.lead_out_mm { V3::ZERO } else { t },
                radius_mm: self.radius_mm,
                hint: LumenHint {
                    branch: 0,
                    segment: 2,
                },
            };
        }
        best
    }

    fn entry(&self) -> Entry {
        Entry {
            point: V3::ZERO,
            direction: V3::new(0.0, 0.0, 1.0),
            hint: LumenHint {
                branch: 0,
                segment: 0,
            },
        }
    }
}

/// A branch as given to [`TubeNetwork::new`].
#[derive(Debug, Clone, PartialEq)]
pub struct BranchSpec {
    /// Name (parents are referred to by it).
    pub name: String,
    /// Name of the parent branch, which must come earlier; `None` for the root.
    pub parent: Option<String>,
    /// Centerline points, proximal to distal, mm.
    pub points: Vec<V3>,
    /// Lumen radius at each point, mm.
    pub radii: Vec<f64>,
}

/// The tuple form `(name, parent, points, radii)` that [`TubeNetwork::new`] took before
/// [`BranchSpec`] was a struct; kept so that callers building tuples still compile.
impl From<(String, Option<String>, Vec<V3>, Vec<f64>)> for BranchSpec {
    fn from((name, parent, points, radii): (String, Option<String>, Vec<V3>, Vec<f64>)) -> Self {
        BranchSpec {
            name,
            parent,
            points,
            radii,
        }
    }
}

/// One branch of a [`TubeNetwork`].
#[derive(Debug, Clone, PartialEq)]
pub struct TubeBranch {
    /// Name (for diagnostics).
    pub name: String,
    /// Centerline points, proximal to distal, mm.
    pub points: Vec<V3>,
    /// Lumen radius at each point, mm.
    pub radii: Vec<f64>,
    /// Parent branch and the parent segment nearest to this branch's first point.
    pub parent: Option<(u32, u32)>,
}

/// A tree of polyline tubes (tapered between points); the lumen is the union of all segment
/// capsules. Local search visits the hint's segment window, the parent around the take-off and
/// children whose take-off lies in the window, then re-centres on the best segment a few times;
/// if the node is still far outside, a global search (vessel-tree's BVH) takes over.
#[derive(Debug, Clone, PartialEq)]
pub struct TubeNetwork {
    branches: Vec<TubeBranch>,
    /// children[b] = (child branch, parent segment of its take-off), in branch order.
    children: Vec<Vec<(u32, u32)>>,
    /// mouth[b] = last segment of branch `b`'s mouth (0 for a root): its first stretch, inside
    /// the parent's lumen (a child's centerline starts on its parent's, so a side branch's first
    /// `r_parent` mm or so lie inside the parent).
    mouth: Vec<u32>,
    /// Whether the local search covers whole mouths ([`TubeNetwork::with_mouth_search`]).
    mouth_search: bool,
    entry: Entry,
    /// Leaf branches: their last point is a closed end.
    is_leaf: Vec<bool>,
    /// Per branch, per segment: the static data every query needs (computed once).
    segments: Vec<Vec<Segment>>,
    /// Per branch, its wall class (from its name, [`WallClass::of_branch`]).
    wall_classes: Vec<WallClass>,
    /// The validated anatomy of the same branches: its BVH answers the global search.
    tree: Arc<vessel_tree::VesselTree>,
}

/// Static data of one centerline segment: start, edge, squared length, unit tangent, end radii
/// and whether the start or end is a closed end of the tree.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Segment {
    a: V3,
    e: V3,
    len2: f64,
    tangent: V3,
    r0: f64,
    r1: f64,
    closed_start: bool,
    closed_end: bool,
    /// Midpoint, and half length plus the larger end radius plus a rounding margin: no point
    /// of the segment's tube is farther than `reach` from `mid`, so a point `p` has clearance at
    /// most `reach - |p - mid|` there (used to skip segments that cannot win).
    mid: V3,
    reach: f64,
}

/// The point of a segment's centerline closest to a query point ([`Segment::closest`]).
#[derive(Debug, Clone, Copy, PartialEq)]
struct SegmentPoint {
    /// Unclamped segment parameter of the projection: below 0 or above 1 when the query lies
    /// beyond an end (a closed end then has no tangent).
    raw_t: f64,
    /// The closest centerline point (parameter clamped to [0, 1]), mm.
    center: V3,
    /// Lumen radius there, mm.
    radius: f64,
    /// `radius - distance` from the query to `center`: > 0 inside this segment's tube.
    clearance: f64,
}

impl Segment {
    #[inline]
    fn closest(&self, p: V3) -> SegmentPoint {
        let raw = if self.len2 > 0.0 {
            (p - self.a).dot(self.e) / self.len2
        } else {
            0.0
        };
        let t = raw.clamp(0.0, 1.0);
        let c = self.a + self.e * t;
        let r = self.r0 + (self.r1 - self.r0) * t;
        SegmentPoint {
            raw_t: raw,
            center: c,
            radius: r,
            clearance: r - (p - c).norm(),
        }
    }
}

/// Half width of the local search window, segments.
const WINDOW: i64 = 4;

/// How far outside the local search's best piece a point must be before a global scan may
/// reassign it, mm ([`Lumen::query`]; [`Lumen::query_local`] never scans globally).
const GLOBAL_SCAN_MM: f64 = 2.0;

/// Why a tube network could not be built: the branches and entry do not make a valid vessel
/// tree (vessel-tree's validation, which names the branch, point and rule).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("the tube network is not a valid vessel tree: {source}")]
pub struct NetworkError {
    /// What the validation refused.
    #[source]
    pub source: vessel_tree::TreeError,
}

impl TubeNetwork {
    /// Builds a network from branches, parents first, and the entry point and direction. The
    /// take-off segment of each child is the parent segment nearest to the child's first point.
    /// The branches and the entry must make a valid `vessel_tree::VesselTree` (one root first,
    /// parents before children, >= 2 points a branch with a positive radius each, each child
    /// starting inside its parent, the entry inside a branch): the network's global search is
    /// that tree's. Takes anything convertible into a [`BranchSpec`], so the older tuple form
    /// `(name, parent, points, radii)` is accepted too.
    pub fn new<B: Into<BranchSpec>>(
        branches: Vec<B>,
        entry_point: V3,
        entry_direction: V3,
    ) -> Result<TubeNetwork, NetworkError> {
        let specs: Vec<BranchSpec> = branches.into_iter().map(Into::into).collect();
        let p3 = |v: V3| nalgebra::Point3::new(v.x, v.y, v.z);
        let mut parts: Vec<vessel_tree::Branch> = Vec::with_capacity(specs.len());
        for spec in &specs {
            // The take-off is where the child's first point projects onto its parent; a parent
            // that is missing, later or malformed leaves it at 0 for the validation to name.
            let takeoff_mm = spec
                .parent
                .as_ref()
                .and_then(|pn| specs.iter().take(parts.len()).find(|b| &b.name == pn))
                .filter(|pb| pb.points.len() >= 2 && !spec.points.is_empty())
                .map_or(0.0, |pb| projected_arc(&pb.points, spec.points[0]));
            parts.push(vessel_tree::Branch {
                name: spec.name.clone(),
                parent: spec.parent.clone(),
                takeoff_mm,
                points_mm: spec.points.iter().copied().map(p3).collect(),
                radii_mm: spec.radii.clone(),
            });
        }
        // The devices enter the first branch whose tube holds the entry point (the root if
        // none does: the validation then reports the entry outside the lumen).
        let entry_branch = specs
            .iter()
            .find(|b| {
                b.points.len() >= 2 && b.points.len() == b.radii.len() && {
                    let (s, d) = nearest_segment(&b.points, entry_point);
                    d <= b.radii[s].max(b.radii[s + 1])
                }
            })
            .or(specs.first())
            .map_or_else(String::new, |b| b.name.clone());
        let d = entry_direction.normalized_or(V3::new(0.0, 0.0, 1.0));
        let tree = vessel_tree::VesselTree::from_parts(
            "tube-network".into(),
            None,
            false,
            parts,
            vessel_tree::Insertion {
                branch: entry_branch,
                point_mm: p3(entry_point),
                direction: nalgebra::Vector3::new(d.x, d.y, d.z),
            },
            Vec::new(),
        )
        .map_err(|source| NetworkError { source })?;
        Ok(TubeNetwork::on_tree(
            Arc::new(tree),
            entry_point,
            entry_direction,
        ))
    }

    /// The network of `tree`, entered at `entry_point` towards `entry_direction`. The
    /// take-off segment of each child is the parent segment nearest to the child's first point.
    fn on_tree(tree: Arc<vessel_tree::VesselTree>, entry_point: V3, entry_direction: V3) -> Self {
        let v3 = |p: &nalgebra::Point3<f64>| V3::new(p.x, p.y, p.z);
        let mut out: Vec<TubeBranch> = Vec::with_capacity(tree.branches().len());
        for (i, b) in tree.branches().iter().enumerate() {
            let points: Vec<V3> = b.points_mm.iter().map(v3).collect();
            let parent = tree.parent(i).map(|pi| {
                let seg = nearest_segment(&out[pi].points, points[0]).0;
                (pi as u32, seg as u32)
            });
            out.push(TubeBranch {
                name: b.name.clone(),
                points,
                radii: b.radii_mm.clone(),
                parent,
            });
        }
        let mut children = vec![Vec::new(); out.len()];
        let mut mouth = vec![0u32; out.len()];
        for (i, b) in out.iter().enumerate() {
            if let Some((p, seg)) = b.parent {
                let parent = &out[p as usize];
                let inside = |q: V3| {
                    let (s, d) = nearest_segment(&parent.points, q);
                    d < parent.radii[s].max(parent.radii[s + 1])
                };
                let m = (0..b.points.len() - 1)
                    .take_while(|&s| inside(b.points[s + 1]))
                    .count();
                children[p as usize].push((i as u32, seg));
                mouth[i] = m as u32;
            }
        }
        let is_leaf: Vec<bool> = children.iter().map(|c| c.is_empty()).collect();
        let segments = out
            .iter()
            .enumerate()
            .map(|(b, br)| {
                (0..br.points.len() - 1)
                    .map(|s| {
                        let a = br.points[s];
                        let e = br.points[s + 1] - a;
                        Segment {
                            a,
                            e,
                            len2: e.norm2(),
                            tangent: e.normalized_or(V3::new(0.0, 0.0, 1.0)),
                            r0: br.radii[s],
                            r1: br.radii[s + 1],
                            closed_start: s == 0 && br.parent.is_none(),
                            closed_end: s + 2 == br.points.len() && is_leaf[b],
                            mid: a + e * 0.5,
                            reach: 0.5 * e.norm() + br.radii[s].max(br.radii[s + 1]) + 1e-6,
                        }
                    })
                    .collect()
            })
            .collect();
        let wall_classes = out.iter().map(|b| WallClass::of_branch(&b.name)).collect();
        let mut net = TubeNetwork {
            wall_classes,
            branches: out,
            children,
            mouth,
            mouth_search: true,
            entry: Entry {
                point: entry_point,
                direction: entry_direction.normalized_or(V3::new(0.0, 0.0, 1.0)),
                hint: LumenHint::default(),
            },
            is_leaf,
            segments,
            tree,
        };
        net.entry.hint = net.global(entry_point).hint;
        net
    }

    /// Whether the local lumen search covers each side branch's whole mouth (its first stretch,
    /// inside the parent's lumen) from the parent, and the parent from anywhere in the mouth:
    /// on by default. Off, a child is offered from the parent only over its first 4 segments
    /// and the parent from the child's first 4, while a node at the parent's wall next to an
    /// ostium lies ~r_parent mm along the child's centerline: such a node keeps the parent's
    /// wall cylinder and slides across the ostium (a wire tip enters a side branch only when one
    /// increment puts it 2 mm outside the parent's wall, so entry depends on the load
    /// increment; README, known limits (iv)). On, entry follows the tip's rotation at any
    /// increment. Off is kept for reproducing results made before it was the default.
    pub fn with_mouth_search(mut self, on: bool) -> TubeNetwork {
        self.mouth_search = on;
        self
    }

    /// Builds the network of a vessel tree: every branch with its radii and parent, and the
    /// tree's insertion as the entry.
    /// Never fails: a `VesselTree` is validated when built.
    pub fn from_vessel_tree(tree: &vessel_tree::VesselTree) -> TubeNetwork {
        let ins = tree.insertion();
        let p = &ins.point_mm;
        let d = &ins.direction;
        let (entry, direction) = (V3::new(p.x, p.y, p.z), V3::new(d.x, d.y, d.z));
        TubeNetwork::on_tree(Arc::new(tree.clone()), entry, direction)
    }

    /// Clearance of `p` (largest `radius - distance` over every segment, scanned in fixed
    /// order): the exact union-of-tubes test, independent of hints (slow; for checks).
    pub fn global_clearance(&self, p: V3) -> f64 {
        self.global(p).clearance(p)
    }

    /// [`TubeNetwork::global_clearance`] with every piece's radius widened by its wall's largest
    /// yield under `wall` (`radius * (1 + max_displacement_fraction)`): how far inside the
    /// union of the yielded tubes `p` lies (for checks of compliant walls).
    pub fn global_clearance_yielded(&self, p: V3, wall: &crate::WallModel) -> f64 {
        let mut best = f64::NEG_INFINITY;
        for b in 0..self.segments.len() {
            let f = wall.get(self.wall_classes[b]);
            let widen = if f.is_compliant() {
                1.0 + f.max_displacement_fraction
            } else {
                1.0
            };
            for seg in &self.segments[b] {
                let cp = seg.closest(p);
                best = best.max(widen * cp.radius - (p - cp.center).norm());
            }
        }
        best
    }

    /// Centerline route from the entry to the distal end of `target` (branch name): the entry
    /// point, then centerline points up the tree to the lowest common ancestor of the entry's
    /// branch and the target (walking branches backwards), then down to the target's last point.
    /// `None` if the target does not exist.
    pub fn route_to(&self, target: &str) -> Option<Vec<V3>> {
        let t = self.branch_index(target)?;
        let e = self.entry.hint.branch as usize;
        let ancestors = |mut b: usize| {
            let mut v = vec![b];
            while let Some((p, _)) = self.branches[b].parent {
                b = p as usize;
                v.push(b);
            }
            v
        };
        let up = ancestors(e);
        let down = ancestors(t);
        let lca_up = up.iter().position(|b| down.contains(b))?;
        let lca = up[lca_up];
        let lca_down = down.iter().position(|&b| b == lca)?;
        let takeoff = |child: usize| self.branches[child].parent.map(|(_, s)| s as usize);
        let mut out = vec![self.entry.point];
        let mut cur = self.entry.hint.segment as usize;
        if e != lca {
            // Up the entry's branch and its ancestors below the common one, backwards.
            for k in 0..lca_up {
                let b = up[k];
                let from = if k == 0 { cur } else { takeoff(up[k - 1])? };
                for i in (0..=from).rev() {
                    out.push(self.branches[b].points[i]);
                }
            }
            cur = takeoff(up[lca_up - 1])?;
        }
        let lca_pts = &self.branches[lca].points;
        if lca_down == 0 {
            // The target is the common branch: run to its distal end.
            for p in &lca_pts[(cur + 1).min(lca_pts.len())..] {
                out.push(*p);
            }
            return Some(out);
        }
        let ps = takeoff(down[lca_down - 1])?;
        if ps > cur {
            for p in &lca_pts[cur + 1..=ps] {
                out.push(*p);
            }
        } else if ps < cur {
            for i in ((ps + 1)..=cur).rev() {
                out.push(lca_pts[i]);
            }
        }
        for k in (0..lca_down).rev() {
            let pts = &self.branches[down[k]].points;
            let end = if k > 0 {
                takeoff(down[k - 1])?
            } else {
                pts.len() - 1
            };
            for p in &pts[..=end] {
                out.push(*p);
            }
        }
        Some(out)
    }

    /// The branches.
    pub fn branches(&self) -> &[TubeBranch] {
        &self.branches
    }

    /// Index of the branch called `name`.
    pub fn branch_index(&self, name: &str) -> Option<usize> {
        self.branches.iter().position(|b| b.name == name)
    }

    fn segment_hit(&self, b: usize, s: usize, p: V3, joined: bool) -> (LumenHit, f64) {
        let seg = &self.segments[b][s];
        let cp = seg.closest(p);
        let last = self.segments[b].len() - 1;
        // Beyond a closed end of the tree, and beyond a joint where the branch goes on to its
        // next segment, the union of the tubes is bounded by the ball around the end point, not
        // by this segment's cylinder extended past its end: a node sliding round the outside of
        // a bend then sees cylinder, ball and next cylinder meet tangentially (a C1 wall). With
        // the extended cylinder it ran on past the ball and the next query found it outside,
        // which cost capped and `Recovered` solves (rod-sim README, "Why a third of the A3
        // steps ended at the iteration cap").
        let closed = (cp.raw_t < 0.0 && (seg.closed_start || (joined && s > 0)))
            || (cp.raw_t > 1.0 && (seg.closed_end || (joined && s < last)));
        let hit = LumenHit {
            center: cp.center,
            tangent: if closed { V3::ZERO } else { seg.tangent },
            radius_mm: cp.radius,
            hint: LumenHint {
                branch: b as u32,
                segment: s as u32,
            },
        };
        (hit, cp.clearance)
    }

    /// Best (largest clearance, first on ties) segment of the window around `center` of branch
    /// `b`, merged into `best` = (branch, segment, clearance). `floor` is the clearance of
    /// segment `known.1` of branch `known.0` (the hint's, already computed): a segment that
    /// cannot reach it, or cannot exceed the best so far, cannot win and is skipped, so the
    /// result equals a full scan.
    fn scan_window(
        &self,
        b: usize,
        center: i64,
        p: V3,
        (floor, known): (f64, (usize, usize)),
        best: &mut (usize, usize, f64),
    ) {
        self.scan_range(b, center - WINDOW, center + WINDOW, p, (floor, known), best);
    }

    /// [`Self::scan_window`] over segments `lo..=hi` (clamped to the branch).
    fn scan_range(
        &self,
        b: usize,
        lo: i64,
        hi: i64,
        p: V3,
        (floor, known): (f64, (usize, usize)),
        best: &mut (usize, usize, f64),
    ) {
        let segs = &self.segments[b];
        let nseg = segs.len() as i64;
        let lo = lo.max(0);
        let hi = hi.min(nseg - 1);
        for s in lo..=hi {
            let c = if (b, s as usize) == known {
                floor
            } else {
                let seg = &segs[s as usize];
                // Clearance on this segment is at most reach - |p - mid| (triangle inequality).
                let d2 = (p - seg.mid).norm2();
                let not_above_best = seg.reach - best.2;
                let below_floor = seg.reach - floor;
                if not_above_best <= 0.0
                    || d2 >= not_above_best * not_above_best
                    || below_floor < 0.0
                    || d2 > below_floor * below_floor
                {
                    continue;
                }
                seg.closest(p).clearance
            };
            if c > best.2 {
                *best = (b, s as usize, c);
            }
        }
    }

    fn mouth_of(&self, mouth: u32) -> i64 {
        if self.mouth_search {
            i64::from(mouth)
        } else {
            0
        }
    }

    fn local(&self, p: V3, hint: LumenHint) -> (LumenHit, f64) {
        let mut best = (usize::MAX, 0usize, f64::NEG_INFINITY);
        let b = (hint.branch as usize).min(self.branches.len() - 1);
        let nseg = self.segments[b].len() as i64;
        let seg = (hint.segment as i64).min(nseg - 1);
        let (hint_hit, hint_clearance) = self.segment_hit(b, seg.max(0) as usize, p, false);
        let floor = if hint_clearance.is_nan() {
            (f64::NEG_INFINITY, (usize::MAX, 0))
        } else {
            (hint_clearance, (b, seg.max(0) as usize))
        };
        self.scan_window(b, seg, p, floor, &mut best);
        if let Some((pb, ps)) = self.branches[b].parent
            && seg <= self.mouth_of(self.mouth[b]) + WINDOW
        {
            self.scan_window(pb as usize, ps as i64, p, floor, &mut best);
        }
        for &(child, ps) in &self.children[b] {
            if (ps as i64 - seg).abs() <= WINDOW + 1 {
                // The whole mouth: a node at the parent's wall next to the ostium is
                // `r_parent` mm along the child's centerline, beyond its first few segments.
                let hi = self.mouth_of(self.mouth[child as usize]) + WINDOW;
                self.scan_range(child as usize, 0, hi, p, floor, &mut best);
            }
        }
        if best.0 == usize::MAX {
            // Only a NaN point leaves every comparison false: report the window's first segment.
            let s0 = (seg - WINDOW).max(0) as usize;
            return self.segment_hit(b, s0, p, false);
        }
        if (best.0, best.1) == (b, seg.max(0) as usize) {
            return (hint_hit, hint_clearance);
        }
        self.segment_hit(best.0, best.1, p, false)
    }

    /// The piece of largest clearance over the whole network (first in branch and segment
    /// order on ties): vessel-tree's BVH search ([`vessel_tree::VesselTree::best_containing`]),
    /// linearised here like every other hit.
    fn global(&self, p: V3) -> LumenHit {
        let hit = self
            .tree
            .best_containing(&nalgebra::Point3::new(p.x, p.y, p.z));
        self.segment_hit(hit.segment.branch, hit.segment.segment, p, false)
            .0
    }
}

/// The closest segment of the polyline `points` to `p` and the distance to it (first on ties).
fn nearest_segment(points: &[V3], p: V3) -> (usize, f64) {
    let (s, _, d) = nearest_point(points, p);
    (s, d)
}

/// [`nearest_segment`] with the parameter (0 to 1) of the closest point on that segment.
fn nearest_point(points: &[V3], p: V3) -> (usize, f64, f64) {
    let mut best = (0usize, 0.0, f64::INFINITY);
    for s in 0..points.len() - 1 {
        let a = points[s];
        let e = points[s + 1] - a;
        let len2 = e.norm2();
        let t = if len2 > 0.0 {
            ((p - a).dot(e) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        let d = (p - (a + e * t)).norm();
        if d < best.2 {
            best = (s, t, d);
        }
    }
    best
}

/// Arc length along the polyline `points` (from its first point) of the point nearest `p`.
fn projected_arc(points: &[V3], p: V3) -> f64 {
    let (s, t, _) = nearest_point(points, p);
    let before: f64 = points
        .windows(2)
        .take(s)
        .map(|w| (w[1] - w[0]).norm())
        .sum();
    before + t * (points[s + 1] - points[s]).norm()
}

impl TubeNetwork {
    /// The local search from `hint`, re-centred on the best piece a few times.
    fn recentred(&self, p: V3, hint: LumenHint) -> (LumenHit, f64) {
        let (mut hit, mut clearance) = self.local(p, hint);
        // Re-centre a few times so that a node that moved several segments is still found.
        for _ in 0..4 {
            if hit.hint == hint {
                break;
            }
            let (h2, c2) = self.local(p, hit.hint);
            if c2 <= clearance {
                break;
            }
            hit = h2;
            clearance = c2;
        }
        (hit, clearance)
    }
}

impl Lumen for TubeNetwork {
    fn query(&self, p: V3, hint: LumenHint) -> LumenHit {
        let (hit, clearance) = self.recentred(p, hint);
        if clearance < -GLOBAL_SCAN_MM {
            let g = self.global(p);
            if g.clearance(p) > clearance {
                return g;
            }
        }
        hit
    }

    fn query_branch(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        let b = (hint.branch as usize).min(self.branches.len() - 1);
        let nseg = self.segments[b].len() as i64;
        let mut seg = (hint.segment as i64).clamp(0, nseg - 1);
        let none = (f64::NEG_INFINITY, (usize::MAX, 0));
        for _ in 0..5 {
            let mut best = (usize::MAX, 0usize, f64::NEG_INFINITY);
            self.scan_window(b, seg, p, none, &mut best);
            if best.0 == usize::MAX || best.1 as i64 == seg {
                break;
            }
            seg = best.1 as i64;
        }
        self.segment_hit(b, seg as usize, p, joined).0
    }

    fn query_local(&self, p: V3, hint: LumenHint, joined: bool) -> LumenHit {
        let (hit, _) = self.recentred(p, hint);
        if joined {
            self.segment_hit(hit.hint.branch as usize, hit.hint.segment as usize, p, true)
                .0
        } else {
            hit
        }
    }

    fn query_joined(&self, p: V3, hint: LumenHint) -> LumenHit {
        // The ranking of pieces is the plain query's (the clearance does not depend on how the
        // winner is linearised); only the winner's wall changes.
        let hit = self.query(p, hint);
        self.segment_hit(hit.hint.branch as usize, hit.hint.segment as usize, p, true)
            .0
    }

    fn adjacent(&self, a: u32, b: u32) -> bool {
        let parent = |c: u32| {
            self.branches
                .get(c as usize)
                .and_then(|br| br.parent)
                .map(|p| p.0)
        };
        a == b || parent(a) == Some(b) || parent(b) == Some(a)
    }

    fn entry(&self) -> Entry {
        self.entry
    }

    fn wall_class(&self, hint: LumenHint) -> WallClass {
        self.wall_classes
            .get(hint.branch as usize)
            .copied()
            .unwrap_or(WallClass::Other)
    }
}

/// How far outside the lumen the straight path between two positions of a node (or two
/// neighbouring nodes) may pass before a change of vessel along it counts as a tunnel through a
/// wall, mm (README, "Tunnelled nodes").
pub(crate) const TUNNEL_TOLERANCE_MM: f64 = 0.75;

/// [`Lumen::query_local`] for a node now at `x` that was last found in `hint` at `from`: a
/// result in another vessel (parent, child or sibling alike) stands only if the straight path
/// from `from` to `x` stays within [`TUNNEL_TOLERANCE_MM`] of the lumen, and so do the edges
/// to the node's neighbours on the rod (`neighbours`: where they are, with their hints) that
/// lie in a vessel neither the new one nor its parent or child ([`Lumen::adjacent`]); else the
/// node keeps its vessel ([`Lumen::query_branch`]). Local search alone let a node pressed
/// out of one of two vessels leaving the arch side by side (the left common carotid and
/// subclavian) hop to the other through their common parent, and the barrier then held the rod
/// across the tissue between them (342 N under a learned policy); the node's own path alone let
/// two neighbouring nodes of a looped wire slide from the arch roof into the two mouths, the
/// edge between them then stretched across the ridge (343 N; README, "Tunnelled nodes").
pub(crate) fn guarded_query<L: Lumen + ?Sized>(
    lumen: &L,
    wall: &crate::WallModel,
    (from, hint): (V3, LumenHint),
    x: V3,
    neighbours: [Option<(V3, LumenHint)>; 2],
    joined: bool,
) -> LumenHit {
    let hit = lumen.query_local(x, hint, joined);
    if hit.hint.branch == hint.branch {
        return hit;
    }
    guard_change(lumen, wall, (from, hint), (x, hit), neighbours, joined)
}

/// `hit`, a piece in another vessel than `hint`'s for a node now at `x` (last found in `hint`
/// at `from`), if the moves it implies stay inside the lumen ([`guarded_query`]); else the
/// piece of the node's own vessel.
fn guard_change<L: Lumen + ?Sized>(
    lumen: &L,
    wall: &crate::WallModel,
    (from, hint): (V3, LumenHint),
    (x, hit): (V3, LumenHit),
    neighbours: [Option<(V3, LumenHint)>; 2],
    joined: bool,
) -> LumenHit {
    let inside = |a: (V3, LumenHint)| path_inside(lumen, wall, a, (x, hit.hint));
    // Only an edge between vessels that are neither one nor parent and child is tested: a
    // junction's chord cuts across the inner corner (up to ~1 mm for the 6 mm edges of the
    // proximal grid) by the discretisation, not through a wall.
    let apart = |n: &&(V3, LumenHint)| !lumen.adjacent(n.1.branch, hit.hint.branch);
    if inside((from, hint))
        && neighbours
            .iter()
            .flatten()
            .filter(apart)
            .all(|&n| inside(n))
    {
        hit
    } else {
        lumen.query_branch(x, hint, joined)
    }
}

/// The piece for a node of old material at `x` re-gridded at the start of a substep, `hit` its
/// query's, `prev` its predecessor on the rod, `around` the hints of the old nodes around its
/// arc length: `hit`, unless the edge from `prev` joins two vessels neither one nor parent and
/// child ([`Lumen::adjacent`]) across tissue ([`path_inside`]); then the best of `around`'s
/// pieces in a vessel next to both (their common parent; README, "Tunnelled nodes", rule 5).
/// Each node takes the hint of the old node nearest in arc length, so where the new grid steps
/// over a short run (one node of the arch between one in the left common carotid and one in
/// the left subclavian) two neighbours land in two vessels across the ridge between them
/// without any query changing a vessel.
pub(crate) fn regrid_hit<L: Lumen + ?Sized>(
    lumen: &L,
    wall: &crate::WallModel,
    prev: (V3, LumenHint),
    (x, hit): (V3, LumenHit),
    around: &[LumenHint],
    joined: bool,
) -> LumenHit {
    if lumen.adjacent(prev.1.branch, hit.hint.branch)
        || path_inside(lumen, wall, prev, (x, hit.hint))
    {
        return hit;
    }
    around
        .iter()
        // A vessel next to both (their common parent). Any vessel next to the predecessor's
        // alone (its own, say) made new jams under the shipped HM-MARL-10: three episodes that
        // stayed below 6 N without the rule reached 57-115 N.
        .filter(|h| {
            lumen.adjacent(prev.1.branch, h.branch) && lumen.adjacent(hit.hint.branch, h.branch)
        })
        .map(|&h| lumen.query_branch(x, h, joined))
        .fold(None, |best: Option<LumenHit>, h| match best {
            Some(b) if b.clearance(x) >= h.clearance(x) => Some(b),
            _ => Some(h),
        })
        .unwrap_or(hit)
}

/// The neighbours of node `i` on the rod `x` (with their hints), for [`guarded_query`].
pub(crate) fn rod_neighbours(
    x: &[V3],
    hints: &[LumenHint],
    i: usize,
) -> [Option<(V3, LumenHint)>; 2] {
    let at = |j: usize| Some((*x.get(j)?, *hints.get(j)?));
    [i.checked_sub(1).and_then(at), at(i + 1)]
}

/// Whether the segment from `a` to `b` stays within [`TUNNEL_TOLERANCE_MM`] of the lumen of
/// the pieces reached by local search from either end (widened by a compliant wall's largest
/// yield: a node may press the wall out that far), sampled every 0.25 mm.
pub(crate) fn path_inside<L: Lumen + ?Sized>(
    lumen: &L,
    wall: &crate::WallModel,
    (a, ha): (V3, LumenHint),
    (b, hb): (V3, LumenHint),
) -> bool {
    let reach = |q: &LumenHit, p: V3| {
        let w = wall.get(lumen.wall_class(q.hint));
        let yield_mm = if w.is_compliant() && q.radius_mm.is_finite() {
            w.max_displacement_fraction * q.radius_mm
        } else {
            0.0
        };
        q.clearance(p) + yield_mm
    };
    let k = ((b - a).norm() / 0.25).ceil().max(1.0) as usize;
    let (mut h1, mut h2) = (ha, hb);
    for j in 1..k {
        let p = a + (b - a) * (j as f64 / k as f64);
        let q1 = lumen.query_local(p, h1, false);
        let q2 = lumen.query_local(p, h2, false);
        h1 = q1.hint;
        h2 = q2.hint;
        if reach(&q1, p).max(reach(&q2, p)) < -TUNNEL_TOLERANCE_MM {
            return false;
        }
    }
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The global search before it was vessel-tree's: every segment in branch and segment
    /// order, the first of the largest clearance by rod-sim's own segment arithmetic.
    fn linear_scan(net: &TubeNetwork, p: V3) -> LumenHint {
        let mut best = (0usize, 0usize, f64::NEG_INFINITY);
        let mut found = false;
        for (b, segs) in net.segments.iter().enumerate() {
            for (s, seg) in segs.iter().enumerate() {
                let c = seg.closest(p).clearance;
                if !found || c > best.2 {
                    best = (b, s, c);
                    found = true;
                }
            }
        }
        LumenHint {
            branch: best.0 as u32,
            segment: best.1 as u32,
        }
    }

    #[test]
    fn the_global_search_is_the_linear_scan_it_replaced() {
        use rand::{RngExt, SeedableRng};
        let dir = concat!(env!("CARGO_MANIFEST_DIR"), "/../../assets/vessels");
        for name in ["patient-02", "patient-07", "phantom"] {
            let tree = vessel_tree::VesselTree::load(format!("{dir}/{name}.json")).unwrap();
            let net = TubeNetwork::from_vessel_tree(&tree);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
            let mut outside = 0;
            for b in net.branches() {
                for (i, c) in b.points.iter().enumerate() {
                    // Points in and around every centerline point, up to 3 radii off it: inside,
                    // near the wall and far outside, where the fall-back runs.
                    for _ in 0..6 {
                        let mut u = || rng.random_range(-3.0..=3.0f64) * b.radii[i];
                        let p = *c + V3::new(u(), u(), u());
                        let got = net.global(p);
                        assert_eq!(got.hint, linear_scan(&net, p), "{name}: {p:?}");
                        outside += usize::from(got.clearance(p) < -GLOBAL_SCAN_MM);
                    }
                }
            }
            assert!(outside > 1000, "{name}: only {outside} points far outside");
        }
        let nan = V3::new(f64::NAN, 0.0, 0.0);
        let net = TubeNetwork::from_vessel_tree(
            &vessel_tree::VesselTree::load(format!("{dir}/patient-01.json")).unwrap(),
        );
        assert_eq!(net.global(nan).hint, linear_scan(&net, nan));
    }

    fn spec(name: &str, parent: Option<&str>, points: Vec<V3>) -> BranchSpec {
        let radii = vec![2.0; points.len()];
        BranchSpec {
            name: name.into(),
            parent: parent.map(Into::into),
            points,
            radii,
        }
    }

    fn y() -> Vec<BranchSpec> {
        let z = |k: f64| V3::new(0.0, 0.0, k);
        vec![
            spec("trunk", None, vec![z(0.0), z(10.0), z(20.0)]),
            spec(
                "side",
                Some("trunk"),
                vec![z(20.0), V3::new(5.0, 0.0, 25.0), V3::new(10.0, 0.0, 30.0)],
            ),
        ]
    }

    #[test]
    fn the_tuple_form_builds_the_same_network() {
        let entry = (V3::ZERO, V3::new(0.0, 0.0, 1.0));
        let from_specs = TubeNetwork::new(y(), entry.0, entry.1).unwrap();
        let tuples: Vec<_> = y()
            .into_iter()
            .map(|b| (b.name, b.parent, b.points, b.radii))
            .collect();
        let from_tuples = TubeNetwork::new(tuples, entry.0, entry.1).unwrap();
        assert_eq!(from_specs, from_tuples);
        assert_eq!(from_specs.branch_index("side"), Some(1));
    }

    #[test]
    fn a_branch_naming_a_later_parent_is_refused() {
        let mut branches = y();
        branches.swap(0, 1);
        let e = TubeNetwork::new(branches, V3::ZERO, V3::new(0.0, 0.0, 1.0)).unwrap_err();
        assert!(
            matches!(
                &e.source,
                vessel_tree::TreeError::ParentAfterChild { branch, parent, .. }
                    if branch == "side" && parent == "trunk"
            ),
            "{e}"
        );
    }

    #[test]
    fn malformed_branches_and_an_entry_outside_are_refused_by_name() {
        let mut short = y();
        short[1].points.truncate(1);
        short[1].radii.truncate(1);
        let e = TubeNetwork::new(short, V3::ZERO, V3::new(0.0, 0.0, 1.0)).unwrap_err();
        assert!(
            matches!(&e.source, vessel_tree::TreeError::TooFewPoints { branch, count: 1 } if branch == "side"),
            "{e}"
        );
        let e = TubeNetwork::new(y(), V3::new(40.0, 0.0, 0.0), V3::new(0.0, 0.0, 1.0)).unwrap_err();
        assert!(
            matches!(&e.source, vessel_tree::TreeError::InsertionOutsideLumen { branch, .. } if branch == "trunk"),
            "{e}"
        );
        assert!(e.to_string().contains("trunk"), "{e}");
    }

    /// An "arch" along x (radius 5 mm) with two children rising side by side from it, 10 mm
    /// apart (radius 2 mm): between their mouths, above the arch, a ridge of tissue.
    fn two_mouths() -> TubeNetwork {
        let p = |x: f64, z: f64| V3::new(x, 0.0, z);
        let tube = |name: &str, parent: Option<&str>, points: Vec<V3>, r: f64| BranchSpec {
            name: name.into(),
            parent: parent.map(Into::into),
            radii: vec![r; points.len()],
            points,
        };
        TubeNetwork::new(
            vec![
                tube(
                    "arch",
                    None,
                    (0..=8).map(|k| p(5.0 * k as f64, 0.0)).collect(),
                    5.0,
                ),
                tube(
                    "a",
                    Some("arch"),
                    (0..=6).map(|k| p(15.0, 5.0 * k as f64)).collect(),
                    2.0,
                ),
                tube(
                    "b",
                    Some("arch"),
                    (0..=6).map(|k| p(25.0, 5.0 * k as f64)).collect(),
                    2.0,
                ),
            ],
            V3::ZERO,
            V3::new(1.0, 0.0, 0.0),
        )
        .unwrap()
    }

    #[test]
    fn adjacency_is_one_vessel_or_parent_and_child() {
        let net = two_mouths();
        let (arch, a, b) = (0, 1, 2);
        assert!(net.adjacent(a, a) && net.adjacent(arch, a) && net.adjacent(b, arch));
        assert!(!net.adjacent(a, b) && !net.adjacent(b, a));
    }

    #[test]
    fn a_node_may_not_enter_a_mouth_if_its_edge_to_the_other_mouth_crosses_the_ridge() {
        let net = two_mouths();
        let wall = crate::WallModel::RIGID;
        let arch = LumenHint {
            branch: 0,
            segment: 4,
        };
        // The node rises from the arch roof into b's mouth, a path inside the lumen.
        let (from, x) = (V3::new(24.0, 0.0, 3.0), V3::new(23.5, 0.0, 9.0));
        let hit = net.query_local(x, arch, false);
        assert_eq!(hit.hint.branch, 2, "local search finds b's mouth");
        let a_hint = net.query_local(V3::new(16.5, 0.0, 9.0), arch, false).hint;
        assert_eq!(a_hint.branch, 1);
        // Its neighbour sits in a's mouth: the edge between them runs 4 mm above the arch's
        // wall through the ridge, so the node keeps the arch.
        let across = [Some((V3::new(16.5, 0.0, 9.0), a_hint)), None];
        let kept = guard_change(&net, &wall, (from, arch), (x, hit), across, false);
        assert_eq!(kept.hint.branch, 0);
        assert_eq!(
            guarded_query(&net, &wall, (from, arch), x, across, false)
                .hint
                .branch,
            0
        );
        // With the neighbour in the arch below it (parent and child: a junction's chord, not
        // tested) the move stands.
        let below = [Some((V3::new(22.0, 0.0, 3.0), arch)), None];
        assert_eq!(
            guard_change(&net, &wall, (from, arch), (x, hit), below, false)
                .hint
                .branch,
            2
        );
        // And so it does with the neighbour in a, if the edge stays inside the lumen: both
        // nodes low in their mouths, the edge along the arch's roof.
        let low = V3::new(23.5, 0.0, 4.5);
        let low_hit = net.query_local(low, arch, false);
        let roof = [Some((V3::new(16.5, 0.0, 4.5), a_hint)), None];
        assert_eq!(
            guard_change(&net, &wall, (from, arch), (low, low_hit), roof, false)
                .hint
                .branch,
            low_hit.hint.branch
        );
    }

    #[test]
    fn a_regridded_node_across_the_ridge_takes_the_common_parent() {
        let net = two_mouths();
        let wall = crate::WallModel::RIGID;
        let arch = LumenHint {
            branch: 0,
            segment: 4,
        };
        let (pa, x) = (V3::new(16.5, 0.0, 9.0), V3::new(23.5, 0.0, 9.0));
        let a_hint = net.query_local(pa, arch, false).hint;
        let hit = net.query_local(x, arch, false);
        assert_eq!((a_hint.branch, hit.hint.branch), (1, 2));
        // The old nodes around: one in a, the arch node that the new grid stepped over, one in
        // b. Only the arch is next to both a and b; its piece holds x better than a's would.
        let around = [a_hint, arch, hit.hint];
        let got = regrid_hit(&net, &wall, (pa, a_hint), (x, hit), &around, false);
        assert_eq!(got.hint.branch, 0);
        assert!(got.clearance(x) > net.query_branch(x, a_hint, false).clearance(x));
        // No vessel next to both among them (a itself is not next to b): the query's piece
        // stays.
        let got = regrid_hit(
            &net,
            &wall,
            (pa, a_hint),
            (x, hit),
            &[a_hint, hit.hint],
            false,
        );
        assert_eq!(got.hint, hit.hint);
        // An edge along the arch's roof is inside: b stays.
        let (low_a, low) = (V3::new(16.5, 0.0, 4.5), V3::new(23.5, 0.0, 4.5));
        let low_hit = net.query_local(low, arch, false);
        let got = regrid_hit(&net, &wall, (low_a, a_hint), (low, low_hit), &around, false);
        assert_eq!(got.hint, low_hit.hint);
    }

    #[test]
    fn closest_reports_the_raw_parameter_beyond_the_ends() {
        let net = TubeNetwork::new(y(), V3::ZERO, V3::new(0.0, 0.0, 1.0)).unwrap();
        let seg = &net.segments[0][0];
        // 5 mm below the trunk's start, 1 mm off its axis: clamped to the start point, whose
        // radius is 2 mm, at a distance of sqrt(26) mm.
        let cp = seg.closest(V3::new(1.0, 0.0, -5.0));
        assert_eq!(cp.raw_t, -0.5);
        assert_eq!(cp.center, V3::ZERO);
        assert_eq!(cp.radius, 2.0);
        assert!((cp.clearance - (2.0 - 26f64.sqrt())).abs() < 1e-12);
    }
}
