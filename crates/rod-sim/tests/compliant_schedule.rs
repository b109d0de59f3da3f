//! The compliant wall's solver schedule (`CompliantSolve`: walls frozen after the first
//! iterations of a round, containment rounds, balls at the segment joints) against the lagged
//! schedule the rigid wall keeps: both devices pushed, rotating, from the right common carotid
//! up the internal carotid of patient-01 (where the expert's A3 solves ended at the iteration
//! cap or `Recovered` a third of the time), counting the steps whose solve did not converge.

use rod_sim::{
    Action, CompliantSolve, DeviceAction, DeviceSet, SimParams, Simulator, SolveStatus,
    TubeNetwork, WallModel,
};

/// Steps of the push whose status is not `Converged`, and the largest wall force, N.
fn push_up_the_carotid(schedule: CompliantSolve, split_depth: u32) -> (usize, usize, f64) {
    let tree = vessel_tree::VesselTree::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    ))
    .unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let route = net.route_to("rica").unwrap();
    let len: f64 = route.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    let mut devices = DeviceSet::preset("realistic").unwrap();
    devices.wall = WallModel::arterial();
    let mut params = SimParams::default();
    params.solver.compliant = schedule;
    params.split_depth = split_depth;
    let mut sim = Simulator::new(net, devices, params);
    sim.place_along(&route, [len - 120.0, len - 150.0], [0.0, 0.0]);
    let mut bad = 0;
    let mut steps = 0;
    let mut worst = 0.0f64;
    for k in 0..30 {
        let r = sim.step(&Action {
            guidewire: DeviceAction {
                translation_mm_s: 20.0,
                rotation_deg_s: if k % 10 < 5 { 90.0 } else { -90.0 },
            },
            catheter: DeviceAction {
                translation_mm_s: if k % 3 == 0 { 10.0 } else { 0.0 },
                rotation_deg_s: 0.0,
            },
        });
        steps += 1;
        if r.status != SolveStatus::Converged {
            bad += 1;
        }
        worst = worst.max(r.max_contact_force_n);
    }
    (bad, steps, worst)
}

#[test]
fn the_compliant_schedule_converges_where_the_lagged_one_does_not() {
    let lagged = CompliantSolve {
        max_iterations: 12,
        wall_update_iterations: u32::MAX,
        containment_tolerance_mm: f64::INFINITY,
    };
    let (bad_new, n, f_new) = push_up_the_carotid(CompliantSolve::default(), 0);
    let (bad_old, _, f_old) = push_up_the_carotid(lagged, 0);
    eprintln!(
        "not converged: {bad_new} of {n} steps (largest force {f_new:.2} N) vs {bad_old} with the lagged schedule ({f_old:.2} N)"
    );
    assert!(bad_new * 5 <= bad_old.max(1), "{bad_new} vs {bad_old}");
    // The push stays short of the carotid's end, where a pushed device would really jam.
    assert!(f_new < 2.0, "largest wall force {f_new} N");
}

#[test]
fn split_substeps_converge_where_single_ones_do_not() {
    // The default: an unconverged substep is solved again as two halves (twice over at most).
    let depth = SimParams::default().split_depth;
    assert_eq!(depth, 2);
    let (bad_single, n, _) = push_up_the_carotid(CompliantSolve::default(), 0);
    let (bad_split, _, f_split) = push_up_the_carotid(CompliantSolve::default(), depth);
    eprintln!("not converged: {bad_split} of {n} steps split, {bad_single} without");
    assert!(
        bad_single > 0,
        "the scenario no longer has unconverged substeps"
    );
    assert!(bad_split < bad_single, "{bad_split} vs {bad_single}");
    assert!(f_split < 2.0, "largest wall force {f_split} N");
}
