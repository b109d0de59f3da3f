//! Localisation from tracked 2-D points: exact on clean tracking except in a side branch's mouth,
//! where it stays in the parent until the tip's image has left the parent's; robust to noise;
//! held on the right branch by continuity where branches overlap in the image; hysteresis at a
//! vessel's edge both ways; branches seen end-on entered from the wire's foreshortening.

mod common;

use std::sync::Arc;

use common::{frontal, normal, test_parts, test_tree};
use nalgebra::Point3;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use tsm::{Localisation, Localiser, LocaliserConfig, NodeId, TreeGraph, TsmError};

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

/// Whether `l` is the vessel rule's answer for a tip at `truth` in the mouth of a side branch:
/// a node of the vessel the branch leaves (not the branch's own) whose projected lumen, widened
/// by the leave margin and `slack_mm` (tracking noise), still holds the tip's image, and at most
/// `max_mm` along the tree from the tip.
fn held_by_parent(g: &TreeGraph, l: NodeId, truth: NodeId, slack_mm: f64, max_mm: f64) -> bool {
    let vessels = Localiser::vessels(g);
    let margin = LocaliserConfig::default().leave_margin_mm;
    let (pl, pt) = (
        frontal(&g.node(l).point_mm),
        frontal(&g.node(truth).point_mm),
    );
    let image_mm = ((pl[0] - pt[0]).powi(2) + (pl[1] - pt[1]).powi(2)).sqrt();
    let first = g.node_at(g.branch_name(g.node(truth).branch), 0.0).unwrap();
    let Some(joint) = g.proximal(first) else {
        return false;
    };
    vessels[l] != vessels[truth]
        && vessels[l] == vessels[joint]
        && image_mm <= g.node(l).radius_mm + margin + slack_mm
        && g.distance_mm(l, truth) <= max_mm
}

#[test]
fn clean_tracking_follows_the_route_exactly() {
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    loc.reset(Some(g.insertion())).unwrap();
    let target = g.node_at("rica", 60.0).unwrap();
    let (rcca, rica) = (g.branch_id("rcca").unwrap(), g.branch_id("rica").unwrap());
    let (mut lagged, mut expected) = ([0; 2], 0);
    let mut entered = [false; 2];
    // Advance 3 nodes (~3 mm) per step, as a tip would at ~25 mm/s.
    for &n in route(&g, target).iter().step_by(3) {
        let l = loc.update(&tracked(&g, n, [0.0, 0.0]));
        assert!(!l.relocalised);
        let branch = g.node(n).branch;
        // rcca node `a` mm in is at z = 302 + a, 2 + a mm above the arch's centerline.
        if branch == rcca && 2.0 + g.node(n).arc_mm <= 12.0 + 1.0 {
            expected += 1;
        }
        let k = usize::from(branch == rica);
        // Junction nodes can coincide (aorta top = arch start): equal up to 1 um along the tree.
        if g.distance_mm(l.node, n) < 1e-3 {
            if branch == rcca || branch == rica {
                entered[k] = true;
            }
            continue;
        }
        // The only exceptions: the first millimetres of a branch that still lie inside the
        // image of the vessel it leaves (the rcca's first 13 mm inside the arch's, radius 12 +
        // 1 mm margin; the rica's first few inside the rcca's end), where the localisation
        // stays at that vessel's node under the tip, and never after the tip has been
        // localised in the branch.
        let at = format!("{} {}", g.branch_name(branch), g.node(n).arc_mm);
        assert!(branch == rcca || branch == rica, "off at {at}");
        assert!(!entered[k], "lost the branch at {at}");
        assert!(held_by_parent(&g, l.node, n, 0.0, 13.0), "at {at}");
        lagged[k] += 1;
    }
    assert_eq!(entered, [true, true]);
    // Exactly the rcca steps whose tip lies inside the arch's image.
    assert!(expected >= 3);
    assert_eq!(lagged[0], expected);
    // The rica leaves the rcca's 4 mm wide end at an angle: within 5 mm (two steps).
    assert!(lagged[1] <= 2, "{lagged:?}");
}

#[test]
fn the_vessel_holding_the_tip_is_kept_both_ways_under_noise() {
    // A tip that probes the rcca's mouth (up to 10 mm in, inside the arch's image) from the arch
    // stays in the arch; pushed 30 mm in it is in the rcca, and pulled back to 2 mm in (inside
    // the rcca's image, now) it stays in the rcca: hysteresis, not a flip at every step.
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    let mut rng = ChaCha8Rng::seed_from_u64(11);
    let arch = g.branch_id("arch").unwrap();
    let rcca = g.branch_id("rcca").unwrap();
    let mut noisy = |n: NodeId| {
        let mut t = tracked(&g, n, [0.0, 0.0]);
        for p in &mut t {
            p[0] += 0.5 * normal(&mut rng);
            p[1] += 0.5 * normal(&mut rng);
        }
        t
    };
    loc.reset(Some(g.node_at("arch", 10.0).unwrap())).unwrap();
    for step in 0..60 {
        let into = 5.0 + 5.0 * (step as f64 * 0.7).sin();
        let l = loc.update(&noisy(g.node_at("rcca", into).unwrap()));
        assert_eq!(g.node(l.node).branch, arch, "step {step}, {into:.1} mm in");
    }
    for into in [15.0, 20.0, 25.0, 30.0] {
        loc.update(&noisy(g.node_at("rcca", into).unwrap()));
    }
    for step in 0..60 {
        let into = 2.0 + 2.0 * (step as f64 * 0.7).sin();
        let l = loc.update(&noisy(g.node_at("rcca", into).unwrap()));
        assert_eq!(g.node(l.node).branch, rcca, "step {step}, {into:.1} mm in");
    }
    // Out along the arch, 20 mm past the take-off: the rcca no longer holds the tip.
    let mut last = None;
    for arc in [24.0, 28.0, 32.0, 36.0, 40.0] {
        last = Some(loc.update(&noisy(g.node_at("arch", arc).unwrap())));
    }
    let l: Localisation = last.unwrap();
    assert_eq!(g.node(l.node).branch, arch);
    assert!((g.node(l.node).arc_mm - 40.0).abs() <= 3.0);
}

#[test]
fn vessels_are_branches_continuing_each_other_without_a_fork() {
    let g = TreeGraph::new(&test_tree(), 1.0).unwrap();
    let v = Localiser::vessels(&g);
    let of = |name: &str| v[g.node_at(name, 1.0).unwrap()];
    // The arch continues the aorta at its end, alone.
    assert_eq!(of("aorta"), of("arch"));
    // The rcca forks into rica and reca at its end; the carotids and the lsa leave the arch
    // part-way along: each is a vessel of its own.
    let ids = [
        of("aorta"),
        of("rcca"),
        of("rica"),
        of("reca"),
        of("lcca"),
        of("lsa"),
    ];
    for i in 0..ids.len() {
        for j in i + 1..ids.len() {
            assert_ne!(ids[i], ids[j], "{i} {j}");
        }
    }
    // Every node of a branch has its branch's vessel, and ids are the vessel's first branch.
    for (n, node) in g.nodes().iter().enumerate() {
        assert_eq!(v[n], v[g.node_at(g.branch_name(node.branch), 0.0).unwrap()]);
        assert!(v[n] <= node.branch);
    }
    assert_eq!(of("aorta"), 0);
    assert_eq!(of("rica"), g.branch_id("rica").unwrap());
}

#[test]
fn bad_configurations_are_named() {
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    for (field, config) in [
        (
            "leave_margin_mm",
            LocaliserConfig {
                leave_margin_mm: -1.0,
                ..LocaliserConfig::default()
            },
        ),
        (
            "leave_search_mm",
            LocaliserConfig {
                leave_search_mm: f64::NAN,
                ..LocaliserConfig::default()
            },
        ),
        (
            "search_radius_mm",
            LocaliserConfig {
                search_radius_mm: 0.0,
                ..LocaliserConfig::default()
            },
        ),
        (
            "shape_weight",
            LocaliserConfig {
                shape_weight: -0.5,
                ..LocaliserConfig::default()
            },
        ),
        (
            "shape_max_radius_mm",
            LocaliserConfig {
                shape_max_radius_mm: f64::INFINITY,
                ..LocaliserConfig::default()
            },
        ),
        (
            "route_penalty",
            LocaliserConfig {
                route_penalty: f64::NAN,
                ..LocaliserConfig::default()
            },
        ),
        (
            "switch_margin",
            LocaliserConfig {
                switch_margin: -1.0,
                ..LocaliserConfig::default()
            },
        ),
    ] {
        match Localiser::new(g.clone(), &frontal, config) {
            Err(TsmError::BadConfig { field: f, .. }) => assert_eq!(f, field),
            other => panic!("{field}: {other:?}"),
        }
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
            // In a side branch's mouth the localisation is the parent's node under the tip
            // (1.5 mm of slack: three sigma of the noise) until the tip's image leaves the
            // parent's.
            if g.distance_mm(l.node, n) <= 3.0 || held_by_parent(&g, l.node, n, 1.5, 15.0) {
                close += 1;
            }
        }
        // The lsa runs along the viewing direction: every lsa node projects onto one point, so
        // the image cannot say how deep in it the tip is (the localisation enters it from the
        // wire's foreshortening and then stays put); allow its final steps to be off by more.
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
    let ghost = g.branch_id("ghost").unwrap();
    for &n in route(&g, target).iter().step_by(3) {
        let l = loc.update(&tracked(&g, n, [0.0, 0.0]));
        assert_ne!(g.node(l.node).branch, ghost);
        assert!(g.distance_mm(l.node, n) < 1e-3 || held_by_parent(&g, l.node, n, 0.0, 13.0));
    }
    assert!(g.distance_mm(loc.current().unwrap(), target) < 1e-3);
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

/// The test tree with the carotid fork replaced: `rica` and `reca` leave the rcca's end at
/// (20, 0, 402) for the given end points.
fn fork_graph(rica_to: [f64; 3], reca_to: [f64; 3]) -> Arc<TreeGraph> {
    let mut parts = test_parts();
    for (i, to) in [(3, rica_to), (4, reca_to)] {
        let b = &parts.branches[i];
        parts.branches[i] = common::line(
            &b.name,
            Some("rcca"),
            98.0,
            [20.0, 0.0, 402.0],
            to,
            50,
            b.radii_mm[0],
        );
    }
    Arc::new(TreeGraph::new(&parts.build().unwrap(), 1.0).unwrap())
}

/// Follows a tip along the route to `branch` at `arc_mm` (2 mm a step) and returns the branch
/// of every localisation from 15 mm into that branch on.
fn follow(loc: &mut Localiser, g: &TreeGraph, branch: &str, arc_mm: f64) -> Vec<String> {
    loc.reset(Some(g.insertion())).unwrap();
    let target = g.node_at(branch, arc_mm).unwrap();
    let mut seen = Vec::new();
    for &n in route(g, target).iter().step_by(2) {
        let l = loc.update(&tracked(g, n, [0.0, 0.0]));
        if g.branch_name(g.node(n).branch) == branch && g.node(n).arc_mm >= 15.0 {
            seen.push(g.branch_name(g.node(l.node).branch).to_owned());
        }
    }
    seen
}

#[test]
fn the_wires_shape_tells_a_foreshortened_branch_from_its_overlapping_sibling() {
    // Past the fork the reca runs straight up in the image plane and the rica up and back out
    // of it: in the frontal view the rica's first 28 mm of image lie on the reca's, but look
    // 0.57 times as long per mm of vessel, as the wire in it does.
    let g = fork_graph([20.0, 40.0, 430.0], [20.0, 0.0, 470.0]);
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    // Even with the plan's route through the reca: the shape outweighs the route prior.
    loc.set_route(Some(g.node_at("reca", 40.0).unwrap()))
        .unwrap();
    let seen = follow(&mut loc, &g, "rica", 40.0);
    assert!(seen.len() >= 10);
    assert!(seen.iter().all(|b| b == "rica"), "{seen:?}");
    // And a wire in the reca, whose image is as long as the reca's, stays in the reca.
    loc.set_route(Some(g.node_at("rica", 40.0).unwrap()))
        .unwrap();
    let seen = follow(&mut loc, &g, "reca", 40.0);
    assert!(seen.iter().all(|b| b == "reca"), "{seen:?}");
    // Without the shape term the tip's image fits both and the route decides: the wrong way.
    let blind = LocaliserConfig {
        shape_weight: 0.0,
        ..LocaliserConfig::default()
    };
    let mut loc = Localiser::new(g.clone(), &frontal, blind).unwrap();
    loc.set_route(Some(g.node_at("reca", 40.0).unwrap()))
        .unwrap();
    let seen = follow(&mut loc, &g, "rica", 40.0);
    assert!(seen.iter().all(|b| b == "reca"), "{seen:?}");
}

#[test]
fn the_planned_route_decides_where_the_image_cannot() {
    // The two branches are mirror images in depth (y = +-30 mm): identical in the frontal
    // view, shape and all. The route to the plan's target picks the one it leads through.
    let g = fork_graph([20.0, 30.0, 460.0], [20.0, -30.0, 460.0]);
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    for branch in ["rica", "reca"] {
        loc.set_route(Some(g.node_at(branch, 50.0).unwrap()))
            .unwrap();
        let seen = follow(&mut loc, &g, branch, 50.0);
        assert!(seen.len() >= 10);
        assert!(seen.iter().all(|b| b == branch), "{branch}: {seen:?}");
    }
    // A wire that went the other way is followed once the image shows it (the test tree's
    // branches diverge in the image): the prior does not hold the localisation on the route.
    let g = Arc::new(TreeGraph::new(&test_tree(), 1.0).unwrap());
    let mut loc = Localiser::new(g.clone(), &frontal, LocaliserConfig::default()).unwrap();
    loc.set_route(Some(g.node_at("rica", 30.0).unwrap()))
        .unwrap();
    let seen = follow(&mut loc, &g, "reca", 30.0);
    assert!(seen.iter().all(|b| b == "reca"), "{seen:?}");
    assert!(loc.set_route(Some(g.len())).is_err());
    loc.set_route(None).unwrap();
}

#[test]
fn a_branch_whose_image_crosses_the_tips_far_along_the_tree_does_not_take_it_over() {
    // The rica runs 8 mm up and to the left of the fork, then up and to the right, crossing
    // the reca's image (straight up from the fork) 16 mm along the rica and 11.3 mm along the
    // reca: 27 mm apart along the tree. At the crossing a wire whose last 4 mm happen to look
    // vertical fits the reca better (by its shape, and the plan's route leads there), but the
    // tip, followed along the rica 2 mm a step, cannot have got 27 mm into the reca in a step.
    let mut parts = test_parts();
    let s = std::f64::consts::FRAC_1_SQRT_2;
    let bend = [20.0 - 8.0 * s, 0.0, 402.0 + 8.0 * s];
    let points: Vec<Point3<f64>> = (0..=8)
        .map(|i| {
            let t = f64::from(i) / 8.0;
            Point3::new(
                20.0 + (bend[0] - 20.0) * t,
                0.0,
                402.0 + (bend[2] - 402.0) * t,
            )
        })
        .chain((1..=40).map(|i| {
            let d = f64::from(i);
            Point3::new(bend[0] + d * s, 0.0, bend[2] + d * s)
        }))
        .collect();
    let n = points.len();
    parts.branches[3].points_mm = points;
    parts.branches[3].radii_mm = vec![2.5; n];
    parts.branches[4] = common::line(
        "reca",
        Some("rcca"),
        98.0,
        [20.0, 0.0, 402.0],
        [20.0, 0.0, 470.0],
        69,
        2.5,
    );
    let g = Arc::new(TreeGraph::new(&parts.build().unwrap(), 1.0).unwrap());
    let crossing = g.node_at("rica", 16.0).unwrap();
    let across = g.node_at("reca", 11.3).unwrap();
    assert!(g.distance_mm(crossing, across) > 25.0);
    let run = |config: LocaliserConfig| {
        let mut loc = Localiser::new(g.clone(), &frontal, config).unwrap();
        loc.set_route(Some(g.node_at("reca", 40.0).unwrap()))
            .unwrap();
        loc.reset(Some(g.insertion())).unwrap();
        for &n in route(&g, crossing).iter().step_by(2) {
            if n != crossing {
                loc.update(&tracked(&g, n, [0.0, 0.0]));
            }
        }
        assert_eq!(
            g.branch_name(g.node(loc.current().unwrap()).branch),
            "rica",
            "followed along the rica up to the crossing"
        );
        // The tip at the crossing, the trailing points straight below it (the reca's image).
        let tip = frontal(&g.node(crossing).point_mm);
        let wire = [tip, [tip[0], tip[1] - 2.0], [tip[0], tip[1] - 4.0]];
        let l = loc.update(&wire);
        g.branch_name(g.node(l.node).branch).to_owned()
    };
    assert_eq!(run(LocaliserConfig::default()), "rica");
    // Within the wider reach of a tip that has left its vessel's image, the reca would win.
    let wide = LocaliserConfig {
        search_radius_mm: 50.0,
        ..LocaliserConfig::default()
    };
    assert_eq!(run(wide), "reca");
}

#[test]
fn a_tip_pressing_a_compliant_wall_outwards_stays_in_its_vessel() {
    // rica and reca diverge slowly from the fork; a tip 40 mm up the rica pressed outwards
    // towards the reca, its image `out` mm beyond the rica's nominal lumen (a compliant wall
    // yields up to 0.3 of the radius), is still in the rica with `wall_yield_fraction`, and
    // counts as having left it without.
    let g = fork_graph([20.0, 0.0, 470.0], [32.0, 0.0, 470.0]);
    let target = g.node_at("rica", 40.0).unwrap();
    let r = g.node(target).radius_mm;
    let out = LocaliserConfig::default().leave_margin_mm + 0.2 * r;
    let localise = |config: LocaliserConfig| {
        let mut loc = Localiser::new(g.clone(), &frontal, config).unwrap();
        loc.reset(Some(g.insertion())).unwrap();
        loc.set_route(Some(target)).unwrap();
        let mut last = None;
        for &n in route(&g, target).iter().step_by(2) {
            let pressed = g.branch_name(g.node(n).branch) == "rica" && g.node(n).arc_mm >= 20.0;
            let offset = if pressed { [r + out, 0.0] } else { [0.0, 0.0] };
            last = Some(loc.update(&tracked(&g, n, offset)).node);
        }
        g.branch_name(g.node(last.unwrap()).branch).to_owned()
    };
    let compliant = LocaliserConfig {
        wall_yield_fraction: 0.3,
        ..LocaliserConfig::default()
    };
    assert_eq!(localise(compliant), "rica");
    assert_eq!(localise(LocaliserConfig::default()), "reca");
    let bad = LocaliserConfig {
        wall_yield_fraction: 1.5,
        ..LocaliserConfig::default()
    };
    assert!(Localiser::new(g.clone(), &frontal, bad).is_err());
}
