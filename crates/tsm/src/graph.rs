//! The anatomy as a graph of evenly spaced centerline nodes, rooted at the device insertion.
//!
//! Localisation and the state machine both reason about *where along the tree* the tip is, and
//! both need the same few operations: the distance along the vessels between two places, the
//! way back towards the insertion (the devices always come from there, so the trailing tracked
//! points lie on it), and the nodes a tip can reach within one control step. A tree rooted at the
//! insertion makes each of them a walk along `proximal` links, with no search.

use nalgebra::Point3;
use serde::{Deserialize, Serialize};
use vessel_tree::{BranchId, VesselTree};

use crate::TsmError;

/// Index of a node in a [`TreeGraph`].
pub type NodeId = usize;

/// One resampled centerline point.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Node {
    /// Branch the node lies on (index into the tree's branches).
    pub branch: BranchId,
    /// Arc length from the branch's first centerline point, mm.
    pub arc_mm: f64,
    /// Position, mm (patient frame of the tree).
    pub point_mm: Point3<f64>,
    /// Lumen radius, mm.
    pub radius_mm: f64,
}

/// A place on the tree: a branch and an arc length along it (what [`TreeGraph::node_at`] takes).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TreePosition {
    /// Branch name.
    pub branch: String,
    /// Arc length from the branch's first centerline point, mm.
    pub arc_mm: f64,
}

/// The resampled tree. Built once per anatomy; immutable afterwards, so it can be shared by the
/// localiser, the state machine and the environment through an `Arc`.
#[derive(Debug, Clone)]
pub struct TreeGraph {
    branch_names: Vec<String>,
    nodes: Vec<Node>,
    /// First node of each branch; the branch's nodes are contiguous and in arc order.
    branch_start: Vec<NodeId>,
    adjacency: Vec<Vec<(NodeId, f64)>>,
    insertion: NodeId,
    /// Next node towards the insertion (`None` only for the insertion node).
    proximal: Vec<Option<NodeId>>,
    /// Distance along the tree from the insertion, mm.
    depth_mm: Vec<f64>,
    /// Number of `proximal` hops to the insertion.
    hops: Vec<u32>,
}

impl TreeGraph {
    /// Resamples every branch so that consecutive nodes are at most `spacing_mm` apart (the
    /// original centerline points are kept), links each child's first node to the parent node
    /// nearest its take-off, and roots the result at the node nearest the insertion point.
    pub fn new(tree: &VesselTree, spacing_mm: f64) -> Result<Self, TsmError> {
        if !(spacing_mm.is_finite() && spacing_mm > 0.0) {
            return Err(TsmError::BadConfig {
                field: "spacing_mm",
                value: spacing_mm,
                why: "must be a finite positive length",
            });
        }
        // No checks of the branches here: a `VesselTree` is validated when it is built (a root
        // first, parents before children, >= 2 finite points per branch with one positive radius
        // each, the insertion on a branch) and immutable afterwards.
        let mut nodes = Vec::new();
        let mut branch_start = Vec::with_capacity(tree.branches().len());
        let mut adjacency: Vec<Vec<(NodeId, f64)>> = Vec::new();
        let mut branch_names = Vec::with_capacity(tree.branches().len());
        for (branch_id, branch) in tree.branches().iter().enumerate() {
            let first = nodes.len();
            branch_start.push(first);
            branch_names.push(branch.name.clone());
            let mut arc = 0.0;
            nodes.push(Node {
                branch: branch_id,
                arc_mm: 0.0,
                point_mm: branch.points_mm[0],
                radius_mm: branch.radii_mm[0],
            });
            for i in 1..branch.points_mm.len() {
                let (a, b) = (branch.points_mm[i - 1], branch.points_mm[i]);
                let (ra, rb) = (branch.radii_mm[i - 1], branch.radii_mm[i]);
                let length = (b - a).norm();
                let pieces = (length / spacing_mm).ceil().max(1.0) as usize;
                for piece in 1..=pieces {
                    let t = piece as f64 / pieces as f64;
                    nodes.push(Node {
                        branch: branch_id,
                        arc_mm: arc + t * length,
                        point_mm: a + (b - a) * t,
                        radius_mm: ra + (rb - ra) * t,
                    });
                }
                arc += length;
            }
            adjacency.resize(nodes.len(), Vec::new());
            for n in first + 1..nodes.len() {
                let d = (nodes[n].arc_mm - nodes[n - 1].arc_mm).max(1e-9);
                adjacency[n - 1].push((n, d));
                adjacency[n].push((n - 1, d));
            }
        }
        // Junctions: child's first node to the parent node nearest the take-off arc length.
        for (branch_id, branch) in tree.branches().iter().enumerate() {
            let Some(parent) = tree.parent(branch_id) else {
                continue;
            };
            let child_first = branch_start[branch_id];
            let joint = nearest_on_branch(&nodes, &branch_start, parent, branch.takeoff_mm);
            let d = (nodes[child_first].point_mm - nodes[joint].point_mm)
                .norm()
                .max(1e-9);
            adjacency[joint].push((child_first, d));
            adjacency[child_first].push((joint, d));
        }
        let insertion_branch = tree.insertion_branch();
        let range = branch_start[insertion_branch]
            ..branch_start
                .get(insertion_branch + 1)
                .copied()
                .unwrap_or(nodes.len());
        let insertion = range
            .min_by(|&a, &b| {
                let da = (nodes[a].point_mm - tree.insertion().point_mm).norm_squared();
                let db = (nodes[b].point_mm - tree.insertion().point_mm).norm_squared();
                da.total_cmp(&db)
            })
            .unwrap_or(branch_start[insertion_branch]);
        // Root the tree at the insertion: a depth-first walk (unique paths in a tree).
        let mut proximal = vec![None; nodes.len()];
        let mut depth_mm = vec![f64::NAN; nodes.len()];
        let mut hops = vec![0u32; nodes.len()];
        depth_mm[insertion] = 0.0;
        let mut stack = vec![insertion];
        while let Some(n) = stack.pop() {
            for &(m, d) in &adjacency[n] {
                if depth_mm[m].is_nan() {
                    depth_mm[m] = depth_mm[n] + d;
                    hops[m] = hops[n] + 1;
                    proximal[m] = Some(n);
                    stack.push(m);
                }
            }
        }
        Ok(Self {
            branch_names,
            nodes,
            branch_start,
            adjacency,
            insertion,
            proximal,
            depth_mm,
            hops,
        })
    }

    /// All nodes, grouped by branch in arc order.
    pub fn nodes(&self) -> &[Node] {
        &self.nodes
    }

    /// Number of nodes.
    pub fn len(&self) -> usize {
        self.nodes.len()
    }

    /// Whether the graph has no nodes (never true for a built graph).
    pub fn is_empty(&self) -> bool {
        self.nodes.is_empty()
    }

    /// One node.
    pub fn node(&self, id: NodeId) -> &Node {
        &self.nodes[id]
    }

    /// Name of a branch.
    pub fn branch_name(&self, branch: BranchId) -> &str {
        &self.branch_names[branch]
    }

    /// Index of a branch by name.
    pub fn branch_id(&self, name: &str) -> Result<BranchId, TsmError> {
        self.branch_names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| TsmError::UnknownBranch {
                name: name.to_owned(),
            })
    }

    /// The node nearest the device insertion point (the root).
    pub fn insertion(&self) -> NodeId {
        self.insertion
    }

    /// Neighbours of a node with the edge lengths (mm).
    pub fn neighbours(&self, id: NodeId) -> &[(NodeId, f64)] {
        &self.adjacency[id]
    }

    /// Next node towards the insertion.
    pub fn proximal(&self, id: NodeId) -> Option<NodeId> {
        self.proximal[id]
    }

    /// Distance along the tree from the insertion, mm.
    pub fn depth_mm(&self, id: NodeId) -> f64 {
        self.depth_mm[id]
    }

    /// The node on `branch` nearest `arc_mm` along it (clamped to the branch).
    pub fn node_at(&self, branch: &str, arc_mm: f64) -> Result<NodeId, TsmError> {
        let b = self.branch_id(branch)?;
        Ok(nearest_on_branch(
            &self.nodes,
            &self.branch_start,
            b,
            arc_mm,
        ))
    }

    /// Whether `ancestor` lies on the path from the insertion to `node` (a node is its own
    /// ancestor).
    pub fn is_ancestor(&self, ancestor: NodeId, node: NodeId) -> bool {
        let mut n = node;
        while self.hops[n] > self.hops[ancestor] {
            match self.proximal[n] {
                Some(p) => n = p,
                None => return false,
            }
        }
        n == ancestor
    }

    /// Distance along the tree between two nodes, mm.
    pub fn distance_mm(&self, a: NodeId, b: NodeId) -> f64 {
        let (mut x, mut y) = (a, b);
        while self.hops[x] > self.hops[y] {
            x = self.proximal[x].unwrap_or(x);
        }
        while self.hops[y] > self.hops[x] {
            y = self.proximal[y].unwrap_or(y);
        }
        while x != y {
            match (self.proximal[x], self.proximal[y]) {
                (Some(px), Some(py)) => {
                    x = px;
                    y = py;
                }
                _ => break,
            }
        }
        self.depth_mm[a] + self.depth_mm[b] - 2.0 * self.depth_mm[x]
    }

    /// The node reached by walking `distance_mm` from `id` towards the insertion (stops at the
    /// insertion).
    pub fn walk_proximal(&self, id: NodeId, distance_mm: f64) -> NodeId {
        let target = self.depth_mm[id] - distance_mm;
        let mut n = id;
        while let Some(p) = self.proximal[n] {
            if self.depth_mm[n] <= target {
                break;
            }
            // Take the step if it lands closer to the wanted depth than staying.
            if (self.depth_mm[p] - target).abs() > (self.depth_mm[n] - target).abs() {
                break;
            }
            n = p;
        }
        n
    }

    /// Every node within `radius_mm` along the tree of `id` (including `id`) with its distance
    /// from `id` (mm), written into `out` (cleared first); `stack` is scratch space so repeated
    /// calls do not allocate.
    pub fn within(
        &self,
        id: NodeId,
        radius_mm: f64,
        out: &mut Vec<(NodeId, f64)>,
        stack: &mut Vec<(NodeId, NodeId, f64)>,
    ) {
        out.clear();
        stack.clear();
        stack.push((id, usize::MAX, 0.0));
        while let Some((n, from, d)) = stack.pop() {
            out.push((n, d));
            for &(m, len) in &self.adjacency[n] {
                if m != from && d + len <= radius_mm {
                    stack.push((m, n, d + len));
                }
            }
        }
    }
}

fn nearest_on_branch(
    nodes: &[Node],
    branch_start: &[NodeId],
    branch: BranchId,
    arc_mm: f64,
) -> NodeId {
    let first = branch_start[branch];
    let end = branch_start.get(branch + 1).copied().unwrap_or(nodes.len());
    (first..end)
        .min_by(|&a, &b| {
            (nodes[a].arc_mm - arc_mm)
                .abs()
                .total_cmp(&(nodes[b].arc_mm - arc_mm).abs())
        })
        .unwrap_or(first)
}
