//! Localisation from tracked 2-D points: exact on clean tracking, robust to noise, and held on
//! the right branch by continuity where branches overlap in the image.

mod common;

use std::sync::Arc;

use common::{frontal, normal, test_parts, test_tree};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tsm::{Localiser, LocaliserConfig, NodeId, TreeGraph};

/// Tracked points of a wire whose tip is at `node`, offset sideways by `offset` in the image.
fn tracked(g: &TreeGraph, node: NodeId, offset: [f64; 2]) -> [[f64; 2]; 3] {
    let p = |n: NodeId| {
        let q = frontal(&g.node(n).point_mm);
        [q[0] + offset[0], q[1] + offset[1]]
    };
    [
        p(node),
        p(g.walk_proximal(node, 2.0)),
        p(g.walk_proximal(node, 4.0)),
    ]
}

/// The nodes from the insertion to `target`, in order.
fn route(g: &TreeGraph, target: NodeId) -> Vec<NodeId> {
    let mut r = vec![target];
    while let Some(p) = g.proximal(*r.last().unwrap()) {
        r.push(p);
    }
    r.reverse();
    r
}

#[test]
fn clean_tracking_follows_the_route_exactly() {
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    loc.reset(Some(g.insertion())).unwrap();
    let target = g.node_at("rica", 60.0).unwrap();
    // Advance 3 nodes (~3 mm) per step, as a tip would at ~25 mm/s.
    for &n in route(&g, target).iter().step_by(3) {
        let l = loc.update(&tracked(&g, n, [0.0, 0.0]));
        // Junction nodes can coincide (aorta top = arch start): equal up to 1 um along the tree.
        assert!(
            g.distance_mm(l.node, n) < 1e-3,
            "at {} {}",
            g.branch_name(g.node(n).branch),
            g.node(n).arc_mm
        );
        assert!(!l.relocalised);
    }
}

#[test]
fn noisy_tracking_stays_within_a_few_mm_of_the_truth() {
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(7);
    for target_branch in ["rica", "reca", "lcca", "lsa"] {
        loc.reset(Some(g.insertion())).unwrap();
        let target = g.node_at(target_branch, 25.0).unwrap();
        let (mut steps, mut close) = (0, 0);
        for &n in route(&g, target).iter().step_by(2) {
            let mut t = tracked(&g, n, [0.0, 0.0]);
            for p in &mut t {
                p[0] += 0.5 * normal(&mut rng);
                p[1] += 0.5 * normal(&mut rng);
            }
            let l = loc.update(&t);
            steps += 1;
            if g.distance_mm(l.node, n) <= 3.0 {
                close += 1;
            }
        }
        // The lsa runs along the viewing direction: only the trailing points and continuity
        // place the tip in it, so allow its final few steps to be off by more.
        let needed = if target_branch == "lsa" { 0.9 } else { 0.99 };
        assert!(
            close as f64 >= needed * steps as f64,
            "{target_branch}: {close}/{steps} within 3 mm"
        );
        let end = loc.current().unwrap();
        assert_eq!(
            g.branch_name(g.node(end).branch),
            target_branch,
            "ended in the wrong branch"
        );
    }
}

#[test]
fn continuity_keeps_the_branch_where_projections_overlap() {
    // A tree where a second branch lies exactly behind the rcca in the frontal view (same x, z;
    // different y): a single image cannot tell them apart, the path that led there can.
    let mut parts = test_parts();
    let mut ghost = parts.branches[2].clone();
    ghost.name = "ghost".into();
    ghost.parent = Some("lsa".into());
    ghost.takeoff_mm = 50.0;
    for p in &mut ghost.points_mm {
        p.y = 50.0;
    }
    // The ghost leaves the lsa at 50 mm (x 70, y 51) and runs over to lie behind the rcca.
    ghost.points_mm.insert(0, Point3::new(70.0, 51.0, 300.0));
    ghost.radii_mm.insert(0, 4.0);
    parts.branches.push(ghost);
    let tree = parts.build().unwrap();
    let g = Arc::new(TreeGraph::new(&tree, 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    loc.reset(Some(g.insertion())).unwrap();
    let target = g.node_at("rcca", 90.0).unwrap();
    for &n in route(&g, target).iter().step_by(3) {
        let l = loc.update(&tracked(&g, n, [0.0, 0.0]));
        assert!(g.distance_mm(l.node, n) < 1e-3);
    }
}

#[test]
fn a_lost_track_is_recovered_by_a_global_search() {
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    // Wrong start: the localiser believes the tip is at the insertion, it is in the lcca.
    loc.reset(Some(g.insertion())).unwrap();
    let truth = g.node_at("lcca", 60.0).unwrap();
    let l = loc.update(&tracked(&g, truth, [0.0, 0.0]));
    assert!(l.relocalised);
    assert_eq!(l.node, truth);
    // Without a start the first update is a global search.
    loc.reset(None).unwrap();
    let l = loc.update(&tracked(&g, truth, [0.0, 0.0]));
    assert!(l.relocalised);
    assert_eq!(l.node, truth);
    assert!(loc.reset(Some(g.len())).is_err());
}
