//! Localisation of the tip on the tree from what the robot loop also has: three tracked 2-D
//! points (tip, 2 mm and 4 mm behind it along the guidewire) and the anatomy projected with the
//! same C-arm geometry.
//!
//! A single projected point is ambiguous wherever vessels overlap in the image. The arch and
//! the mouths of the supra-aortic vessels overlap in every view *and in 3-D*: a side branch's
//! centerline starts on its parent's centerline, so its first centimetre or so lies inside the
//! parent's lumen, and a tip at the arch wall next to an ostium sits in both tubes' images at
//! once (and, seen end-on, projects onto the branch's centerline while being millimetres away
//! from it in depth). Five rules resolve it:
//! * **fit relative to the lumen**: a node's fit is the 2-D distance of the tracked point from
//!   the node's projection *divided by the node's lumen radius* (a tip 10 mm off the 25 mm wide
//!   arch's centerline is well inside the arch; 10 mm off a carotid's is outside it), summed over
//!   the tip and, weighted, the two trailing points at the nodes 2 mm and 4 mm back;
//! * **stay in the vessel that holds the tip**: while the tracked tip lies inside the projected
//!   lumen (radius + `leave_margin_mm`) of the best-fitting node of the *vessel* the tip was in,
//!   the localisation stays in that vessel; only once the tip has left it are the other vessels
//!   in reach considered (a tip is in a side branch once it is past the parent's wall, the
//!   criterion the expert's probes use too). A vessel is a chain of branches each continuing
//!   the one before at its end without a fork (ascending aorta, arch, descending and abdominal
//!   aorta); a branch that leaves its parent part-way along (the brachiocephalic trunk, the left
//!   common carotid and the left subclavian off the arch) or at a fork (the common iliacs, the
//!   internal and external carotids) is a vessel of its own. The margin keeps 0.5 mm of
//!   tracking noise at a lumen's edge from flipping the vessel. Among narrow vessels (radius
//!   at most `shape_max_radius_mm`) the vessel is not kept merely for having been first,
//!   though: while another narrow vessel within `search_radius_mm` along the tree holds the
//!   tip too and fits clearly better (by `switch_margin`, with the two terms below), it takes
//!   over;
//! * **the wire's shape** in narrow vessels: where the lumen is not much wider than the wire's
//!   bent tip, the wire's last 4 mm lie along the vessel, so their image must match the image
//!   of the vessel's last 4 mm before the node. Just past the carotid bifurcation the internal
//!   and external carotids overlap in the image for a centimetre, but the internal one runs
//!   out of the image plane and looks shorter, as the wire in it does;
//! * **the planned route as a prior**: where even the shape cannot tell two vessels apart (on
//!   some anatomies the two carotids overlap in the image, direction and all, for 10 mm), the
//!   one on the route to the plan's final target is taken, by `route_penalty` on the others.
//!   This is what an operator assumes of a wire steered into the planned branch until the image
//!   shows otherwise; the price is a wire that went the wrong way by less than the overlap is
//!   not seen (the expert's short pokes into patient-07's left external carotid: 7 % of those
//!   steps localised right with the prior, 70 % without; nav-env's `loc_trace` measures it);
//! * **continuity**: between two control steps a tip can only move a bounded distance *along the
//!   vessels*, so only nodes within `search_radius_mm` of the previous localisation are
//!   candidates, and moving costs a little (ties stay put).
//!
//! When even the best candidate is far from the tracked tip (lost track, a jump), the search is
//! widened to the whole tree for that step.

use std::sync::Arc;

use nalgebra::Point3;
use serde::{Deserialize, Serialize};

use crate::{NodeId, TreeGraph, TsmError};

/// The image-plane projection of the C-arm, as a function of a 3-D point (mm) to 2-D image
/// coordinates. The localiser and whoever produces the tracked points must use the same one.
pub trait Projection {
    /// Projects one point.
    fn project(&self, point: &Point3<f64>) -> [f64; 2];
}

impl<F: Fn(&Point3<f64>) -> [f64; 2]> Projection for F {
    fn project(&self, point: &Point3<f64>) -> [f64; 2] {
        self(point)
    }
}

/// Tuning of the [`Localiser`]. Defaults suit 7.5 Hz control at the study's 40 mm/s limit
/// (at most ~5.3 mm of insertion per step, plus wire snap-through).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LocaliserConfig {
    /// How far along the tree the tip may have moved since the previous step, mm.
    pub search_radius_mm: f64,
    /// Spacing of the tracked points along the wire, mm (2 mm in the study).
    pub point_spacing_mm: f64,
    /// Weight of the two trailing points relative to the tip in the cost. Default 0: with the
    /// radius-relative fit and the vessel rule they did not change the agreement with the 3-D
    /// truth on expert-driven arch episodes (and cost 0.5 points on A2R), since the wire behind
    /// a tip at an ostium lies in the parent either way.
    pub trailing_weight: f64,
    /// Cost per mm moved along the tree (in units of the radius-relative fit), so equal fits
    /// keep the old place.
    pub motion_cost_per_mm: f64,
    /// If the best local candidate's tip residual exceeds this (mm), search the whole tree.
    pub relocalise_mm: f64,
    /// How far (mm) the tracked tip must lie outside the projected lumen of the vessel it was in
    /// before other vessels are considered (hysteresis against tracking noise at the edge).
    pub leave_margin_mm: f64,
    /// How far along the tree (mm) the other vessels are looked for once the tip has left the
    /// one it was in. Wider than `search_radius_mm`: the localisation has stayed at the
    /// parent's node nearest the tip while the tip went up to ~20 mm into a branch whose mouth
    /// overlaps the parent's lumen.
    pub leave_search_mm: f64,
    /// Weight of the wire's shape in the cost, per unit of mismatch: the distance (mm) between
    /// the image of the wire's last `2 * point_spacing_mm` (tracked tip minus the second
    /// trailing point) and the image of the same length of centerline behind a node, divided
    /// by that length. Applied only to nodes of narrow vessels (`shape_max_radius_mm`).
    pub shape_weight: f64,
    /// The shape term applies to nodes of at most this lumen radius, mm. In a lumen much wider
    /// than the wire's bent tip (the arch, the trunks) the tip points anywhere and its shape
    /// says nothing about the vessel (with the term on every node the agreement on the arch
    /// tasks fell by 0.5-2 points); in the carotids and their branches it lies along them.
    pub shape_max_radius_mm: f64,
    /// Cost added to the nodes of vessels off the planned route ([`Localiser::set_route`]):
    /// a prior that matters only where the image cannot tell two vessels apart.
    pub route_penalty: f64,
    /// While a narrow vessel (`shape_max_radius_mm`) that held the tip still holds it, another
    /// narrow vessel in reach that also holds it takes over when its cost is lower by more than
    /// this margin.
    pub switch_margin: f64,
    /// A compliant wall's largest yield, as a fraction of the lumen radius (0: rigid): in a
    /// narrow vessel (`shape_max_radius_mm`) the tracked tip may lie that much farther outside
    /// the image of the vessel it was in before it counts as having left it, since a device
    /// presses such a wall outwards while the anatomy holds the nominal lumen. Without it, tips pressed 10 % beyond a right internal
    /// carotid's nominal wall were handed to the external carotid overlapping it in the image
    /// (patient-02, A3R: 70 % agreement with the 3-D truth).
    #[serde(default)]
    pub wall_yield_fraction: f64,
}

impl Default for LocaliserConfig {
    fn default() -> Self {
        Self {
            search_radius_mm: 20.0,
            point_spacing_mm: 2.0,
            trailing_weight: 0.0,
            motion_cost_per_mm: 0.001,
            relocalise_mm: 25.0,
            leave_margin_mm: 1.0,
            leave_search_mm: 50.0,
            shape_weight: 2.0,
            shape_max_radius_mm: 3.5,
            route_penalty: 0.3,
            switch_margin: 1.0,
            wall_yield_fraction: 0.0,
        }
    }
}

impl LocaliserConfig {
    fn validate(&self) -> Result<(), TsmError> {
        let check = |field, value: f64, ok: bool, why| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(TsmError::BadConfig { field, value, why })
            }
        };
        check(
            "search_radius_mm",
            self.search_radius_mm,
            self.search_radius_mm > 0.0,
            "must be positive",
        )?;
        check(
            "point_spacing_mm",
            self.point_spacing_mm,
            self.point_spacing_mm > 0.0,
            "must be positive",
        )?;
        check(
            "trailing_weight",
            self.trailing_weight,
            self.trailing_weight >= 0.0,
            "must be >= 0",
        )?;
        check(
            "motion_cost_per_mm",
            self.motion_cost_per_mm,
            self.motion_cost_per_mm >= 0.0,
            "must be >= 0",
        )?;
        check(
            "relocalise_mm",
            self.relocalise_mm,
            self.relocalise_mm > 0.0,
            "must be positive",
        )?;
        check(
            "leave_margin_mm",
            self.leave_margin_mm,
            self.leave_margin_mm >= 0.0,
            "must be >= 0",
        )?;
        check(
            "wall_yield_fraction",
            self.wall_yield_fraction,
            (0.0..=1.0).contains(&self.wall_yield_fraction),
            "must be in [0, 1]",
        )?;
        check(
            "leave_search_mm",
            self.leave_search_mm,
            self.leave_search_mm > 0.0,
            "must be positive",
        )?;
        check(
            "shape_weight",
            self.shape_weight,
            self.shape_weight >= 0.0,
            "must be >= 0",
        )?;
        check(
            "shape_max_radius_mm",
            self.shape_max_radius_mm,
            self.shape_max_radius_mm >= 0.0,
            "must be >= 0",
        )?;
        check(
            "route_penalty",
            self.route_penalty,
            self.route_penalty >= 0.0,
            "must be >= 0",
        )?;
        check(
            "switch_margin",
            self.switch_margin,
            self.switch_margin >= 0.0,
            "must be >= 0",
        )
    }
}

/// One localisation result.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Localisation {
    /// The node the tip is at.
    pub node: NodeId,
    /// 2-D distance between the tracked tip and the node's projection (image units).
    pub residual: f64,
    /// Whether this step had to search the whole tree.
    pub relocalised: bool,
}

/// Follows the tip along the tree from step to step.
#[derive(Debug, Clone)]
pub struct Localiser {
    graph: Arc<TreeGraph>,
    config: LocaliserConfig,
    projected: Vec<[f64; 2]>,
    back1: Vec<NodeId>,
    back2: Vec<NodeId>,
    /// Vessel of each node (see [`Localiser::vessels`]).
    vessel: Vec<usize>,
    /// Per vessel id: whether it is on the planned route (all true without a route).
    on_route: Vec<bool>,
    current: Option<NodeId>,
    candidates: Vec<(NodeId, f64)>,
    stack: Vec<(NodeId, NodeId, f64)>,
}

impl Localiser {
    /// Projects the tree once with `projection` (the C-arm geometry of this episode).
    pub fn new(
        graph: Arc<TreeGraph>,
        projection: &dyn Projection,
        config: LocaliserConfig,
    ) -> Result<Self, TsmError> {
        config.validate()?;
        let projected = graph
            .nodes()
            .iter()
            .map(|n| projection.project(&n.point_mm))
            .collect();
        let back1 = (0..graph.len())
            .map(|n| graph.walk_proximal(n, config.point_spacing_mm))
            .collect();
        let back2 = (0..graph.len())
            .map(|n| graph.walk_proximal(n, 2.0 * config.point_spacing_mm))
            .collect();
        let vessel = Self::vessels(&graph);
        let on_route = vec![true; vessel.iter().max().map_or(0, |v| v + 1)];
        Ok(Self {
            graph,
            config,
            projected,
            back1,
            back2,
            vessel,
            on_route,
            current: None,
            candidates: Vec::new(),
            stack: Vec::new(),
        })
    }

    /// The tree being followed.
    pub fn graph(&self) -> &Arc<TreeGraph> {
        &self.graph
    }

    /// The projected node positions (same order as the graph's nodes).
    pub fn projected(&self) -> &[[f64; 2]] {
        &self.projected
    }

    /// Starts a new episode. With `Some(node)` (the known start of the devices, e.g. the
    /// insertion or the cached start state of a sub-task) the first step searches around it;
    /// with `None` it searches the whole tree.
    pub fn reset(&mut self, start: Option<NodeId>) -> Result<(), TsmError> {
        if let Some(n) = start
            && n >= self.graph.len()
        {
            return Err(TsmError::NodeOutOfRange {
                node: n,
                len: self.graph.len(),
            });
        }
        self.current = start;
        Ok(())
    }

    /// Sets the planned route: the vessels from the insertion to `target` (the final target of
    /// the plan). `None` clears it.
    pub fn set_route(&mut self, target: Option<NodeId>) -> Result<(), TsmError> {
        let Some(t) = target else {
            self.on_route.fill(true);
            return Ok(());
        };
        if t >= self.graph.len() {
            return Err(TsmError::NodeOutOfRange {
                node: t,
                len: self.graph.len(),
            });
        }
        self.on_route.fill(false);
        let mut n = Some(t);
        while let Some(m) = n {
            self.on_route[self.vessel[m]] = true;
            n = self.graph.proximal(m);
        }
        Ok(())
    }

    /// The last localisation, if any.
    pub fn current(&self) -> Option<NodeId> {
        self.current
    }

    /// The vessel of every node (same order as the graph's nodes), as an id: the smallest
    /// branch index of the vessel. A vessel is a chain of branches each of which continues the
    /// one before at its end, without a fork: the aorta from the ascending aorta through the
    /// arch to the abdominal aorta, a common iliac with the external iliac and the femoral. A
    /// branch that leaves its parent part-way along (the supra-aortic vessels off the arch) or
    /// at a fork (the two common iliacs, the internal and external carotids) is a vessel of its
    /// own. The localiser stays in a vessel while it holds the tracked tip; a truth that wants
    /// the same notion of "in a branch" can use these ids too.
    pub fn vessels(graph: &TreeGraph) -> Vec<usize> {
        let nodes = graph.nodes();
        let is_end = |i: NodeId| {
            i == 0
                || i + 1 == nodes.len()
                || nodes[i - 1].branch != nodes[i].branch
                || nodes[i + 1].branch != nodes[i].branch
        };
        let branches = nodes.iter().map(|n| n.branch + 1).max().unwrap_or(0);
        // Each branch's first node links to its parent's node at the take-off; parents come
        // before their children (`TreeGraph::new` checks it), so that is the link to a branch
        // of lower index.
        let mut joint: Vec<Option<NodeId>> = vec![None; branches];
        for (i, node) in nodes.iter().enumerate() {
            if i == 0 || nodes[i - 1].branch != node.branch {
                joint[node.branch] = graph
                    .neighbours(i)
                    .iter()
                    .map(|&(m, _)| m)
                    .find(|&m| nodes[m].branch < node.branch);
            }
        }
        let mut children = vec![0u32; nodes.len()];
        for j in joint.iter().flatten() {
            children[*j] += 1;
        }
        fn find(root: &[usize], mut b: usize) -> usize {
            while root[b] != b {
                b = root[b];
            }
            b
        }
        let mut root: Vec<usize> = (0..branches).collect();
        for (b, j) in joint.iter().enumerate() {
            if let Some(j) = *j
                && is_end(j)
                && children[j] == 1
            {
                let (x, y) = (find(&root, b), find(&root, nodes[j].branch));
                // The smaller index becomes the root, so ids do not depend on link order.
                root[x.max(y)] = x.min(y);
            }
        }
        nodes.iter().map(|n| find(&root, n.branch)).collect()
    }

    /// The vessel id of a node (see [`Localiser::vessels`]).
    pub fn vessel(&self, node: NodeId) -> usize {
        self.vessel[node]
    }

    /// Localises from the three tracked points `[tip, tip - 2 mm, tip - 4 mm]`.
    pub fn update(&mut self, tracked: &[[f64; 2]; 3]) -> Localisation {
        let Some(previous) = self.current else {
            return self.global(tracked);
        };
        let mut candidates = std::mem::take(&mut self.candidates);
        // One walk out to the wider of the two reaches; the near candidates are those within
        // `search_radius_mm` of it (the tree has no cycles, so a walk's distances are exact).
        self.graph.within(
            previous,
            self.config
                .search_radius_mm
                .max(self.config.leave_search_mm),
            &mut candidates,
            &mut self.stack,
        );
        let near = self.config.search_radius_mm;
        let vessel = self.vessel[previous];
        // `previous` itself is a candidate, so the vessel it is in always has one.
        let held = self.best_of(
            candidates
                .iter()
                .copied()
                .filter(|&(n, d)| d <= near && self.vessel[n] == vessel),
            tracked,
        );
        let outside_mm =
            dist(&self.projected[held.0], &tracked[0]) - self.graph.node(held.0).radius_mm;
        let wire_mm = dist(&tracked[0], &tracked[2]);
        let holds =
            |n: NodeId| dist(&self.projected[n], &tracked[0]) <= self.graph.node(n).radius_mm;
        // The yield only in narrow vessels: in the arch 0.3 of the radius is 3.6 mm, and a
        // margin that wide kept tips that had entered the LCCA's mouth in the arch (A2L 90 %
        // agreement with the compliant wall); a wire there seldom presses the wall far out.
        let held_radius = self.graph.node(held.0).radius_mm;
        let margin = self.config.leave_margin_mm
            + if held_radius <= self.config.shape_max_radius_mm {
                self.config.wall_yield_fraction * held_radius
            } else {
                0.0
            };
        let best = if outside_mm > margin {
            self.best_of(candidates.iter().copied(), tracked)
        } else if wire_mm < FORESHORTENED * self.run_mm(held.0) {
            // The wire's last 4 mm look much shorter than the held vessel's there: the wire
            // runs along the viewing axis, which the vessel does not. Another vessel in reach
            // that holds the tip and is seen as foreshortened as the wire explains the image
            // better (a branch seen end-on, which never leaves its parent's image).
            let end_on = self.best_of(
                candidates.iter().copied().filter(|&(n, _)| {
                    self.vessel[n] != vessel
                        && self.run_mm(n) < FORESHORTENED * self.run_mm(held.0)
                        && (self.run_mm(n) - wire_mm).abs() <= RUN_TOLERANCE_MM
                        && holds(n)
                }),
                tracked,
            );
            if end_on.1.is_finite() { end_on } else { held }
        } else {
            // Two narrow vessels whose images overlap both hold the tip (the first centimetre
            // of the internal and external carotids): the one the wire's shape or the plan's
            // route explains clearly better takes over, so the first vessel the tip was
            // assigned to does not keep it merely by having been first. Not where the held
            // vessel is wide: a tip at the arch wall fits the image of a side branch's mouth
            // better than the arch's while in the arch, which is what staying is for.
            if self.narrow(held.0) {
                // Only within the step's reach along the tree: while the tip is still inside
                // the held vessel's image it has not left it, so a vessel it could only be in
                // after a jump of tens of millimetres (patient-09's internal carotid crossing
                // the external's image 40 mm on along the tree) is an image overlap, not a move.
                let other = self.best_of(
                    candidates.iter().copied().filter(|&(n, d)| {
                        d <= near && self.vessel[n] != vessel && self.narrow(n) && holds(n)
                    }),
                    tracked,
                );
                if other.1 + self.config.switch_margin < held.1 {
                    other
                } else {
                    held
                }
            } else {
                held
            }
        };
        self.candidates = candidates;
        let residual = dist(&self.projected[best.0], &tracked[0]);
        if residual > self.config.relocalise_mm {
            return self.global(tracked);
        }
        self.current = Some(best.0);
        Localisation {
            node: best.0,
            residual,
            relocalised: false,
        }
    }

    /// Whether `node`'s lumen is narrow enough for the wire to lie along it
    /// (`shape_max_radius_mm`).
    fn narrow(&self, node: NodeId) -> bool {
        self.graph.node(node).radius_mm <= self.config.shape_max_radius_mm
    }

    /// Length of the image of the 4 mm of centerline behind `node` (shorter than 4 mm where
    /// the vessel runs out of the image plane).
    fn run_mm(&self, node: NodeId) -> f64 {
        dist(&self.projected[node], &self.projected[self.back2[node]])
    }

    /// The best fit over the whole tree (no continuity).
    fn global(&mut self, tracked: &[[f64; 2]; 3]) -> Localisation {
        let (node, _) = self.best_of((0..self.graph.len()).map(|n| (n, 0.0)), tracked);
        self.current = Some(node);
        Localisation {
            node,
            residual: dist(&self.projected[node], &tracked[0]),
            relocalised: true,
        }
    }

    fn best_of(
        &self,
        candidates: impl Iterator<Item = (NodeId, f64)>,
        tracked: &[[f64; 2]; 3],
    ) -> (NodeId, f64) {
        let mut best = (self.current.unwrap_or(0), f64::INFINITY);
        // The image of the wire's last 2 * point_spacing_mm, for the shape term.
        let wire = [tracked[0][0] - tracked[2][0], tracked[0][1] - tracked[2][1]];
        for (n, moved_mm) in candidates {
            // Fits relative to the lumen: a tip riding the wall of the 25 mm wide arch is 12 mm
            // from the arch's centerline but inside the arch, while the first nodes of a side
            // branch (which start on that centerline and run up to the wall) are nearer in
            // absolute terms yet do not hold it.
            let rel = |m: NodeId, p: &[f64; 2]| {
                dist(&self.projected[m], p) / self.graph.node(m).radius_mm
            };
            let shape = if self.narrow(n) {
                let (a, b) = (&self.projected[n], &self.projected[self.back2[n]]);
                let c = [a[0] - b[0], a[1] - b[1]];
                dist(&wire, &c) / (2.0 * self.config.point_spacing_mm)
            } else {
                0.0
            };
            let off = if self.on_route[self.vessel[n]] {
                0.0
            } else {
                self.config.route_penalty
            };
            let cost = rel(n, &tracked[0])
                + off
                + self.config.shape_weight * shape
                + self.config.trailing_weight
                    * (rel(self.back1[n], &tracked[1]) + rel(self.back2[n], &tracked[2]))
                + self.config.motion_cost_per_mm * moved_mm;
            // Ties resolve to the lower node index, so results do not depend on search order.
            if cost < best.1 || (cost == best.1 && n < best.0) {
                best = (n, cost);
            }
        }
        best
    }
}

/// The wire's image (or a vessel's) counts as foreshortened against a vessel when its last 4 mm
/// look shorter than this fraction of the vessel's 4 mm there.
const FORESHORTENED: f64 = 0.35;

/// How closely (mm) an end-on vessel's 4 mm image must match the wire's to explain it.
const RUN_TOLERANCE_MM: f64 = 1.0;

fn dist2(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn dist(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    dist2(a, b).sqrt()
}
