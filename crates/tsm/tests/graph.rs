//! TreeGraph: resampling, rooting at the insertion, distances along the tree, bad input.

mod common;

use common::test_tree;
use tsm::{TreeGraph, TsmError};

#[test]
fn resampled_spacing_and_depths() {
    let g = TreeGraph::new(&test_tree(), 1.0).unwrap();
    // The aorta is 300 mm long in 10 mm pieces: 301 nodes at 1 mm.
    let top = g.node_at("aorta", 300.0).unwrap();
    assert!((g.node(top).arc_mm - 300.0).abs() < 1e-9);
    assert!((g.depth_mm(top) - 300.0).abs() < 1e-9);
    assert_eq!(g.insertion(), g.node_at("aorta", 0.0).unwrap());
    for n in 0..g.len() {
        for &(_, d) in g.neighbours(n) {
            // Junction edges are the child's offset from its take-off (a few mm); others <= 1 mm.
            assert!(d <= 3.0, "edge of {d} mm at node {n}");
        }
    }
}

#[test]
fn distances_ancestors_and_walks() {
    let g = TreeGraph::new(&test_tree(), 1.0).unwrap();
    let rcca10 = g.node_at("rcca", 10.0).unwrap();
    let lcca10 = g.node_at("lcca", 10.0).unwrap();
    let arch20 = g.node_at("arch", 20.0).unwrap();
    let arch50 = g.node_at("arch", 50.0).unwrap();
    let aorta = g.node_at("aorta", 250.0).unwrap();
    let j = 2.0; // rcca/lcca start 2 mm above the arch centerline
    // rcca 10 -> junction (10 + 2) -> arch 20..50 (30) -> junction (2) -> lcca 10 (10)
    // (the lcca is slanted, so its nearest node to 10 mm is at 10.02 mm.)
    let expect = g.node(rcca10).arc_mm + j + 30.0 + j + g.node(lcca10).arc_mm;
    assert!((g.distance_mm(rcca10, lcca10) - expect).abs() < 1e-6);
    assert!((g.distance_mm(lcca10, rcca10) - expect).abs() < 1e-6);
    assert!(g.is_ancestor(aorta, rcca10));
    assert!(g.is_ancestor(arch20, rcca10));
    assert!(!g.is_ancestor(arch50, rcca10));
    assert!(!g.is_ancestor(rcca10, aorta));
    assert!(g.is_ancestor(rcca10, rcca10));
    // Walking 4 mm back from rcca arc 10 lands on rcca arc 6.
    let back = g.walk_proximal(rcca10, 4.0);
    assert!((g.node(back).arc_mm - 6.0).abs() < 1e-9);
    assert_eq!(g.branch_name(g.node(back).branch), "rcca");
    // Walking 13 mm back from rcca 10 crosses the 2 mm junction into the arch at arc 19.
    let back = g.walk_proximal(rcca10, 13.0);
    assert_eq!(g.branch_name(g.node(back).branch), "arch");
    assert!((g.node(back).arc_mm - 19.0).abs() < 1e-9);
    // Nodes within 5 mm of arch 20: arch 15..25 (11) + rcca 0..3 (4 nodes at 2,3,4,5 mm).
    let (mut out, mut stack) = (Vec::new(), Vec::new());
    g.within(arch20, 5.0, &mut out, &mut stack);
    assert_eq!(out.len(), 15);
    assert!(out.iter().all(|&(_, d)| d <= 5.0));
}

#[test]
fn bad_arguments_are_named_errors() {
    // The tree itself is validated by vessel-tree; what is left to reject is ours.
    assert!(matches!(
        TreeGraph::new(&test_tree(), 0.0).unwrap_err(),
        TsmError::BadConfig {
            field: "spacing_mm",
            ..
        }
    ));
    assert!(matches!(
        TreeGraph::new(&test_tree(), f64::NAN).unwrap_err(),
        TsmError::BadConfig { .. }
    ));
    let g = TreeGraph::new(&test_tree(), 1.0).unwrap();
    assert_eq!(
        g.node_at("femoral", 3.0).unwrap_err(),
        TsmError::UnknownBranch {
            name: "femoral".into()
        }
    );
}
