//! The 3-D truth: which graph node holds the simulator's tip (for the expert, for the path
//! length and for scoring the 2-D localisation against), never an agent input.

use nalgebra::{Point3, Vector3};
use rod_sim::{DeviceId, Simulator, TubeNetwork};
use tsm::{NodeId, TreeGraph, Tsm};

use crate::expert::PrivilegedView;

use super::world::p3;

/// What the expert reads: the wire tip's position, direction, rotation and insertion, the
/// catheter's insertion, and the nodes holding both tips ([`route_node`]; a non-finite tip is
/// placed at the insertion).
pub(super) fn privileged<'a>(
    sim: &Simulator<TubeNetwork>,
    graph: &'a TreeGraph,
    target: NodeId,
) -> PrivilegedView<'a> {
    let tip = p3(sim.tip_position(DeviceId::Guidewire));
    let catheter = p3(sim.tip_position(DeviceId::Catheter));
    let d = sim.tip_direction(DeviceId::Guidewire);
    let ins = sim.state().insertion_mm;
    let locate = |p: &Point3<f64>| {
        if p.coords.iter().all(|c| c.is_finite()) {
            route_node(graph, target, p)
        } else {
            graph.insertion()
        }
    };
    PrivilegedView {
        graph,
        target,
        wire_tip_mm: tip,
        wire_direction: Vector3::new(d.x, d.y, d.z),
        wire_node: locate(&tip),
        catheter_node: locate(&catheter),
        wire_rotation_deg: sim.rotation_deg(DeviceId::Guidewire),
        wire_inserted_mm: ins[0],
        catheter_inserted_mm: ins[1],
    }
}

/// Where a device tip is, for the expert: the node whose vessel holds the tip most centrally
/// (least distance from the node relative to its lumen radius), first among the nodes of the
/// route from the insertion to `target` that hold it, then, if the tip is in none of the
/// route's vessels, over the whole tree. Nearest nodes would not do: a side branch's first
/// nodes lie inside its parent's lumen (the branch centerlines start on the parent's
/// centerline), so a tip riding the arch's outer wall is nearer the left subclavian's first
/// node than the arch's centerline, yet it is in the arch; and the absolute clearance would
/// not either, since it keeps a tip already in a carotid's first centimetre in the wide arch.
fn route_node(graph: &TreeGraph, target: NodeId, tip: &Point3<f64>) -> NodeId {
    let route = std::iter::successors(Some(target), |&n| graph.proximal(n));
    match most_central(graph, route, tip) {
        Some(id)
            if (graph.node(id).point_mm - tip).norm()
                <= graph.node(id).radius_mm + ROUTE_TOLERANCE_MM =>
        {
            id
        }
        _ => most_central(graph, 0..graph.len(), tip).unwrap_or_else(|| graph.insertion()),
    }
}

/// Of `nodes`, the one whose vessel holds `tip` most centrally: least distance relative to
/// the node's lumen radius (ties: the lower node index).
fn most_central(
    graph: &TreeGraph,
    nodes: impl Iterator<Item = NodeId>,
    tip: &Point3<f64>,
) -> Option<NodeId> {
    let depth = |id: NodeId| (graph.node(id).point_mm - tip).norm() / graph.node(id).radius_mm;
    nodes.min_by(|&a, &b| depth(a).total_cmp(&depth(b)).then(a.cmp(&b)))
}

/// How far outside a route vessel's nominal radius a tip may be and still count as in it (the
/// graph's 1 mm resampling and the tapering between its nodes), mm.
const ROUTE_TOLERANCE_MM: f64 = 0.5;

/// How far outside the lumen of the vessel the localisation names the 3-D tip may be for the
/// localisation to count as right, mm (see
/// [`StepInfo::localisation_agrees`](super::StepInfo::localisation_agrees)).
const AGREEMENT_TOLERANCE_MM: f64 = 2.0;

/// Reusable buffers of `TreeGraph::within`, kept by the episode so the per-step walks do not
/// allocate.
#[derive(Debug, Clone, Default)]
pub(super) struct Scratch {
    /// The nodes found and their distance along the tree.
    candidates: Vec<(NodeId, f64)>,
    /// The walk's stack.
    stack: Vec<(NodeId, NodeId, f64)>,
}

/// Whether the 2-D localisation agrees with the 3-D truth (the rule of
/// [`StepInfo::localisation_agrees`](super::StepInfo::localisation_agrees)): the localised node
/// is within max(5 mm, lumen radius) along the tree of `truth`, or the vessel it names holds the
/// tip there ([`holds_tip`]).
pub(super) fn localisation_agrees(
    g: &TreeGraph,
    localised: NodeId,
    truth: NodeId,
    tip: &Point3<f64>,
    scratch: &mut Scratch,
) -> bool {
    g.distance_mm(localised, truth) <= g.node(truth).radius_mm.max(5.0)
        || holds_tip(g, localised, tip, scratch)
}

/// Whether the vessel the localisation names holds the 3-D tip there: the tip lies inside the
/// lumen (radius + `AGREEMENT_TOLERANCE_MM`) of a node within max(5 mm, lumen radius) along the
/// tree of `node`.
fn holds_tip(g: &TreeGraph, node: NodeId, tip: &Point3<f64>, scratch: &mut Scratch) -> bool {
    g.within(
        node,
        g.node(node).radius_mm.max(5.0),
        &mut scratch.candidates,
        &mut scratch.stack,
    );
    scratch.candidates.iter().any(|&(n, _)| {
        (g.node(n).point_mm - tip).norm() <= g.node(n).radius_mm + AGREEMENT_TOLERANCE_MM
    })
}

/// The stage whose part of the route the truth node is in: the first of the HM plan's `stages`
/// (at least 1) whose target a tip at `truth` has not reached by `regions`' rule, or the last.
pub(super) fn tip_stage(regions: &Tsm, stages: usize, truth: NodeId) -> usize {
    let last = stages - 1;
    (0..last)
        .find(|&k| !regions.reached(k, truth))
        .unwrap_or(last)
}

/// The node whose vessel holds the 3-D tip most centrally (least distance relative to the
/// lumen radius, the rule of [`route_node`]) among those within 30 mm along the tree of the
/// previous truth node (a device moves along the vessels; near a bifurcation the
/// Euclidean-nearest node can be in the other branch); the whole tree if the tip lies outside
/// every local candidate's lumen (by more than 1 mm).
pub(super) fn follow_truth(
    g: &TreeGraph,
    previous: NodeId,
    tip: &Point3<f64>,
    scratch: &mut Scratch,
) -> NodeId {
    g.within(previous, 30.0, &mut scratch.candidates, &mut scratch.stack);
    let best = most_central(g, scratch.candidates.iter().map(|&(n, _)| n), tip).unwrap_or(previous);
    if (g.node(best).point_mm - tip).norm() > g.node(best).radius_mm + 1.0 {
        most_central(g, 0..g.len(), tip).unwrap_or(previous)
    } else {
        best
    }
}
