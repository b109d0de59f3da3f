//! Localisation of the tip on the tree from what the robot loop also has: three tracked 2-D
//! points (tip, 2 mm and 4 mm behind it along the guidewire) and the anatomy projected with the
//! same C-arm geometry.
//!
//! A single projected point is ambiguous wherever branches overlap in the image (the arch and the
//! origins of the supra-aortic vessels do in most views). Two things resolve it:
//! * the trailing points: a candidate node is scored together with the nodes 2 mm and 4 mm back
//!   towards the insertion, so a tip in the brachiocephalic trunk and a tip in the arch next to
//!   it, which project to nearly the same pixel, differ in where the wire behind them is;
//! * continuity: between two control steps a tip can only move a bounded distance *along the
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
    /// Weight of the two trailing points relative to the tip in the cost.
    pub trailing_weight: f64,
    /// Cost per mm moved along the tree (mm^2 per mm), so equal fits keep the old place.
    pub motion_cost_per_mm: f64,
    /// If the best local candidate's tip residual exceeds this (mm), search the whole tree.
    pub relocalise_mm: f64,
}

impl Default for LocaliserConfig {
    fn default() -> Self {
        Self {
            search_radius_mm: 20.0,
            point_spacing_mm: 2.0,
            trailing_weight: 0.5,
            motion_cost_per_mm: 0.5,
            relocalise_mm: 25.0,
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
        Ok(Self {
            graph,
            config,
            projected,
            back1,
            back2,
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

    /// The last localisation, if any.
    pub fn current(&self) -> Option<NodeId> {
        self.current
    }

    /// Localises from the three tracked points `[tip, tip - 2 mm, tip - 4 mm]`.
    pub fn update(&mut self, tracked: &[[f64; 2]; 3]) -> Localisation {
        let best = match self.current {
            Some(previous) => {
                let mut candidates = std::mem::take(&mut self.candidates);
                self.graph.within(
                    previous,
                    self.config.search_radius_mm,
                    &mut candidates,
                    &mut self.stack,
                );
                let best = self.best_of(candidates.iter().copied(), tracked);
                self.candidates = candidates;
                let residual = dist(&self.projected[best.0], &tracked[0]);
                if residual > self.config.relocalise_mm {
                    let global = self.best_of((0..self.graph.len()).map(|n| (n, 0.0)), tracked);
                    Localisation {
                        node: global.0,
                        residual: dist(&self.projected[global.0], &tracked[0]),
                        relocalised: true,
                    }
                } else {
                    Localisation {
                        node: best.0,
                        residual,
                        relocalised: false,
                    }
                }
            }
            None => {
                let global = self.best_of((0..self.graph.len()).map(|n| (n, 0.0)), tracked);
                Localisation {
                    node: global.0,
                    residual: dist(&self.projected[global.0], &tracked[0]),
                    relocalised: true,
                }
            }
        };
        self.current = Some(best.node);
        best
    }

    fn best_of(
        &self,
        candidates: impl Iterator<Item = (NodeId, f64)>,
        tracked: &[[f64; 2]; 3],
    ) -> (NodeId, f64) {
        let mut best = (self.current.unwrap_or(0), f64::INFINITY);
        for (n, moved_mm) in candidates {
            // A fit term is the squared 2-D distance plus a steep penalty for lying outside
            // the node's lumen radius: a tip riding the wall of the 25 mm wide arch is 12 mm
            // from the arch's centerline but inside the arch, while the first nodes of a side
            // branch (which start on that centerline and run up to the wall) are nearer in
            // absolute terms yet do not hold it.
            let g = &self.graph;
            let rel = |m: NodeId, p: &[f64; 2]| {
                let d = dist(&self.projected[m], p);
                d * d + OUTSIDE_PENALTY * (d - g.node(m).radius_mm).max(0.0).powi(2)
            };
            let mut cost = rel(n, &tracked[0])
                + self.config.trailing_weight
                    * (rel(self.back1[n], &tracked[1]) + rel(self.back2[n], &tracked[2]));
            cost += self.config.motion_cost_per_mm * moved_mm;
            // Ties resolve to the lower node index, so results do not depend on search order.
            if cost < best.1 || (cost == best.1 && n < best.0) {
                best = (n, cost);
            }
        }
        best
    }
}

/// Weight of the squared distance outside a node's lumen radius in a fit term.
const OUTSIDE_PENALTY: f64 = 10.0;

fn dist2(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    (a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)
}

fn dist(a: &[f64; 2], b: &[f64; 2]) -> f64 {
    dist2(a, b).sqrt()
}
