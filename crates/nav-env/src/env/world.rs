//! The derived data of one anatomy (graph, catalogue, tube network, image box) and the
//! conversions between the crates' point types.

use std::sync::Arc;

use nalgebra::Point3;
use rod_sim::{CArm, TubeNetwork, V3};
use tsm::{NodeId, Target, TreeGraph};
use vessel_tree::VesselTree;

use crate::observation::{BOUNDS_MARGIN, ImageBounds};
use crate::{Catalogue, NavError, RegionPoint};

/// The derived data of one (possibly augmented) anatomy.
#[derive(Debug, Clone)]
pub(super) struct World {
    pub(super) tree: VesselTree,
    pub(super) graph: Arc<TreeGraph>,
    pub(super) catalogue: Catalogue,
    pub(super) network: TubeNetwork,
    pub(super) bounds: ImageBounds,
}

impl World {
    pub(super) fn new(tree: VesselTree, carm: &CArm, mouth_search: bool) -> Result<Self, NavError> {
        let anatomy = tree.name().to_owned();
        let graph = Arc::new(TreeGraph::new(&tree, 1.0).map_err(|source| NavError::Tree {
            anatomy: anatomy.clone(),
            source,
        })?);
        let catalogue = Catalogue::new(&tree)?;
        let network = TubeNetwork::from_vessel_tree(&tree).with_mouth_search(mouth_search);
        let bounds = ImageBounds::from_points(
            graph.nodes().iter().map(|n| carm.project(v3(&n.point_mm))),
            BOUNDS_MARGIN,
        )
        .map_err(|e| NavError::BadConfig {
            field: "image bounds extent",
            value: e.extent,
            why: "the projected anatomy must span a positive finite box in both axes",
        })?;
        Ok(Self {
            tree,
            graph,
            catalogue,
            network,
            bounds,
        })
    }
}

pub(super) fn node_of(world: &World, p: &RegionPoint) -> Result<NodeId, NavError> {
    world
        .graph
        .node_at(&p.branch, p.arc_mm)
        .map_err(|source| NavError::Tree {
            anatomy: world.tree.name().to_owned(),
            source,
        })
}

pub(super) fn target_at(world: &World, node: NodeId, p: &RegionPoint) -> Result<Target, NavError> {
    let mut t = Target::at_node(&world.graph, node).map_err(|source| NavError::Tree {
        anatomy: world.tree.name().to_owned(),
        source,
    })?;
    // The sphere sits exactly at the sampled point (the node is its 1 mm-grid neighbour).
    t.point_mm = p.point_mm;
    t.radius_mm = p.radius_mm;
    Ok(t)
}

pub(super) fn v3(p: &Point3<f64>) -> V3 {
    V3::new(p.x, p.y, p.z)
}

pub(super) fn p3(p: V3) -> Point3<f64> {
    Point3::new(p.x, p.y, p.z)
}
