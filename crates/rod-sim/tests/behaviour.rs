//! Acceptance 5 (steering), 6 (friction) and 7 (coaxial behaviour).

mod common;

use rod_sim::{
    Action, CArm, CurvedTube, DeviceAction, DeviceId, DeviceSet, Lumen, SimParams, Simulator,
    SolveStatus, TubeNetwork, V3,
};

fn push(v: f64, w: f64, cath_v: f64) -> Action {
    Action {
        guidewire: DeviceAction {
            translation_mm_s: v,
            rotation_deg_s: w,
        },
        catheter: DeviceAction {
            translation_mm_s: cath_v,
            rotation_deg_s: 0.0,
        },
    }
}

fn branch_of_tip(sim: &Simulator<TubeNetwork>, net: &TubeNetwork) -> String {
    let tip = sim.tip_position(DeviceId::Guidewire);
    let hint = sim.state().hints.last().copied().unwrap_or_default();
    let h = net.query(tip, hint);
    net.branches()[h.hint.branch as usize].name.clone()
}

/// Wire tip placed at `arch_mm` along the arch, bend rotated by `rotation_deg`, catheter 60 mm
/// behind; then pushed 90 mm.
fn steer(arch_mm: f64, rotation_deg: f64) -> String {
    let net = common::synthetic_arch();
    let route = net.route_to("ascending").unwrap();
    let mut sim = Simulator::new(
        net.clone(),
        DeviceSet::preset("realistic").unwrap(),
        SimParams::default(),
    );
    let wire = 298.0 + arch_mm;
    sim.place_along(&route, [wire, wire - 60.0], [rotation_deg, 0.0]);
    for _ in 0..17 {
        sim.step(&push(40.0, 0.0, 0.0));
    }
    let b = branch_of_tip(&sim, &net);
    eprintln!("tip at {arch_mm} mm along the arch, rotation {rotation_deg} deg -> {b}");
    b
}

#[test]
fn angled_tip_towards_the_lcca_enters_it_and_away_follows_the_arch() {
    assert_eq!(steer(38.0, 90.0), "lcca");
    assert_ne!(steer(38.0, -90.0), "lcca");
}

#[test]
fn angled_tip_towards_the_bct_enters_it_and_away_follows_the_arch() {
    assert_eq!(steer(66.0, 90.0), "bct");
    let away = steer(66.0, -90.0);
    assert!(away == "arch" || away == "ascending", "went to {away}");
}

#[test]
fn rotating_the_wire_180_degrees_flips_the_projected_tip_direction() {
    let tube = CurvedTube {
        lead_in_mm: 400.0,
        bend_radius_mm: 50.0,
        bend_angle_rad: 0.0,
        lead_out_mm: 0.0,
        radius_mm: 10.0,
    };
    let mut sim = Simulator::new(
        tube,
        DeviceSet::preset("realistic").unwrap(),
        SimParams::default(),
    );
    let path: Vec<V3> = (0..=300).map(|i| tube.point_at(i as f64)).collect();
    sim.place_along(&path, [150.0, 120.0], [90.0, 0.0]);
    let carm = CArm::default();
    let lateral = |sim: &Simulator<CurvedTube>| {
        let t = sim.tracking_points().map(|p| carm.project(p));
        let axis = carm.project(V3::new(0.0, 0.0, 1.0));
        let d = [t[0][0] - t[2][0], t[0][1] - t[2][1]];
        // Component of the projected tip direction perpendicular to the projected shaft axis.
        (d[0] * axis[1] - d[1] * axis[0]) / (d[0] * d[0] + d[1] * d[1]).sqrt()
    };
    let before = lateral(&sim);
    for _ in 0..15 {
        sim.step(&push(0.0, 90.0, 0.0)); // 15 * 12 deg = 180 deg
    }
    assert!((sim.rotation_deg(DeviceId::Guidewire) - 270.0).abs() < 1e-9);
    let after = lateral(&sim);
    eprintln!("projected lateral tip direction: {before:.3} -> {after:.3}");
    assert!(
        before.abs() > 0.2,
        "tip should point sideways, lateral {before}"
    );
    assert!(
        before * after < 0.0 && after.abs() > 0.2,
        "lateral before {before}, after {after}"
    );
}

/// Default settings with friction `mu`; `tight`: every solve converged to 1e-4 mm (up to 100
/// Newton iterations, no decrement test), so a result cannot rest on solves that stop early.
fn friction_params(mu: f64, tight: bool) -> SimParams {
    let mut params = SimParams {
        friction_coefficient: mu,
        ..SimParams::default()
    };
    if tight {
        params.solver.tolerance_mm = 1e-4;
        params.solver.decrement_tolerance = 0.0;
        params.solver.max_iterations = 100;
    }
    params
}

/// Both realistic devices placed along patient-01's route to the ascending aorta (wire 500 mm,
/// catheter 20 mm behind: both tips in the descending part of the arch), then pushed together at
/// 20 mm/s for 12 steps (32 mm, the tips stay in the arch); the mean proximal force of the last
/// 8 steps.
fn mean_push_force_through_the_arch(mu: f64, tight: bool) -> f64 {
    let tree = vessel_tree::VesselTree::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    ))
    .unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let route = net.route_to("ascending_aorta").unwrap();
    let params = friction_params(mu, tight);
    let mut sim = Simulator::new(net.clone(), DeviceSet::preset("realistic").unwrap(), params);
    sim.place_along(&route, [500.0, 480.0], [0.0, 0.0]);
    let mut total = 0.0;
    for k in 0..12 {
        let r = sim.step(&push(20.0, 0.0, 20.0));
        if k >= 4 {
            total += r.proximal_force_n;
        }
    }
    assert_eq!(branch_of_tip(&sim, &net), "aortic_arch");
    total / 8.0
}

#[test]
fn proximal_force_grows_with_the_friction_coefficient() {
    // Measured: 0.192, 0.220, 0.276 N at mu 0, 0.1, 0.3 with the default settings, the same to
    // 1e-3 N with every solve converged tightly: the growth is friction, not solver lag.
    for tight in [false, true] {
        let f0 = mean_push_force_through_the_arch(0.0, tight);
        let f1 = mean_push_force_through_the_arch(0.1, tight);
        let f3 = mean_push_force_through_the_arch(0.3, tight);
        eprintln!(
            "tight {tight}: mean proximal force: mu 0 {f0:.4} N, 0.1 {f1:.4} N, 0.3 {f3:.4} N"
        );
        assert!(
            f0 > 0.05 && f1 > 1.05 * f0 && f3 > 1.1 * f1,
            "tight {tight}: push force mu=0: {f0}, 0.1: {f1}, 0.3: {f3}"
        );
    }
}

/// Pushes the realistic wire 4 steps at 30 mm/s into a tight 150 deg bend of a 4 mm tube after a
/// 150 mm straight lead-in, with the drive's grip off (the wire goes in whatever force it takes);
/// returns (tip advance, extra length stored in the lead-in, largest tip jump in one step, worst
/// solver status).
fn push_into_a_tight_bend(mu: f64, tight: bool) -> (f64, f64, f64, SolveStatus) {
    let params = friction_params(mu, tight);
    assert_eq!(params.drive_grip_n, [0.0; 2]);
    let (adv, bow, jump, worst, _) = push_into_a_tight_bend_with(params);
    (adv, bow, jump, worst)
}

/// [`push_into_a_tight_bend`] with any settings; also returns every step's report.
fn push_into_a_tight_bend_with(
    params: SimParams,
) -> (f64, f64, f64, SolveStatus, Vec<rod_sim::StepReport>) {
    let tube = CurvedTube {
        lead_in_mm: 150.0,
        bend_radius_mm: 15.0,
        bend_angle_rad: 2.6,
        lead_out_mm: 150.0,
        radius_mm: 4.0,
    };
    let path: Vec<V3> = (0..=330).map(|i| tube.point_at(i as f64)).collect();
    let mut sim = Simulator::new(tube, DeviceSet::preset("realistic").unwrap(), params);
    sim.place_along(&path, [200.0, 0.0], [0.0, 0.0]);
    let tip0 = sim.tip_position(DeviceId::Guidewire);
    let mut prev = tip0;
    let mut max_jump = 0.0f64;
    let mut worst = SolveStatus::Converged;
    let mut reports = Vec::new();
    for _ in 0..4 {
        let r = sim.step(&push(30.0, 0.0, 0.0));
        reports.push(r);
        if r.status.severity() > worst.severity() {
            worst = r.status;
        }
        let tip = sim.tip_position(DeviceId::Guidewire);
        max_jump = max_jump.max((tip - prev).norm());
        prev = tip;
    }
    // Bowing: device length minus axial extent up to the last node of the straight lead-in
    // (the shaft runs along z there).
    let st = sim.state();
    let k = st.nodes.iter().position(|p| p.z >= 140.0).unwrap() - 1;
    let bow = st.arclength_mm[k] - st.nodes[k].z;
    ((prev - tip0).norm(), bow, max_jump, worst, reports)
}

#[test]
fn a_drive_slips_instead_of_pushing_past_its_grip() {
    // The same push with the default grip (2 N for the wire): mu = 1.5 through the bend asks
    // for more than that, so the wire slips in its drive (reported), stops going in, and its
    // drive force stays below the grip (about 1 N: the substep that would have passed it is
    // solved again without the wire's move) instead of climbing to 5 N as it does without one.
    let mut params = friction_params(1.5, false);
    params.drive_grip_n = rod_sim::STUDY_ROBOT_GRIP_N;
    let grip = params.drive_grip_n[0];
    assert_eq!(grip, 2.0);
    let (adv, bow, _, _, reports) = push_into_a_tight_bend_with(params);
    params.drive_grip_n = [0.0; 2];
    let (adv_free, bow_free, _, _, free) = push_into_a_tight_bend_with(params);
    let force = |r: &[rod_sim::StepReport]| {
        r.iter()
            .map(|r| r.device_force_n[0])
            .fold(f64::NEG_INFINITY, f64::max)
    };
    eprintln!(
        "grip {grip} N: tip {adv:.2} mm, bow {bow:.2} mm, slipped {:?}, wire force {:?}; no grip: tip {adv_free:.2}, bow {bow_free:.2}, wire force {:?}",
        reports.iter().map(|r| r.slipped[0]).collect::<Vec<_>>(),
        reports
            .iter()
            .map(|r| r.device_force_n[0])
            .collect::<Vec<_>>(),
        free.iter().map(|r| r.device_force_n[0]).collect::<Vec<_>>(),
    );
    assert!(
        reports.iter().any(|r| r.slipped[0]),
        "the wire never slipped"
    );
    assert!(free.iter().all(|r| !r.slipped[0]));
    assert!(
        force(&free) > 2.0 * grip,
        "without a grip: {}",
        force(&free)
    );
    assert!(
        force(&reports) < 1.5 * grip,
        "with a grip: {}",
        force(&reports)
    );
    // Slipping, the wire stores less length in the lead-in than it is commanded to push.
    assert!(bow < bow_free, "bow {bow} vs {bow_free} without a grip");
    // The catheter was not inserted and never slipped; the proximal force is the wire's.
    assert!(reports.iter().all(|r| !r.slipped[1]));
    assert!(
        reports
            .iter()
            .all(|r| r.device_force_n[0] == r.proximal_force_n && r.device_force_n[1] == 0.0)
    );
}

#[test]
fn high_friction_stalls_the_tip_while_the_shaft_bows_without_teleporting() {
    // mu = 1.5 through 150 deg: the bend's friction grows with the compression the push puts
    // into it (capstan), and the straight lead-in buckles against its wall first, storing the
    // pushed length. Checked with the default solver settings and with tight ones (1e-4 mm, up
    // to 100 iterations: the tip stalls the same, 4.3 vs 5.9 mm), so the stall is not the lag of
    // solves that stop early (it was with the paper wire: at tight settings it slid 20.5 of 32
    // mm). Stick-slip keeps some tight solves from meeting 1e-4 mm within the 100 iterations.
    // The realistic wire: with the 290x softer paper wire the proximal regulariser (an elastic
    // foundation of 2e-4 N/mm per node) resists buckling up to about 2 sqrt(k EI / h) = 12 mN,
    // which is more than that wire's bend asks for (crate README, known limits ii).
    let pushed = 4.0 * 30.0 / 7.5;
    for tight in [false, true] {
        let (adv_low, bow_low, _, _) = push_into_a_tight_bend(0.0, tight);
        let (adv_high, bow_high, jump_high, worst) = push_into_a_tight_bend(1.5, tight);
        eprintln!(
            "tight {tight}: pushed {pushed} mm: tip advanced {adv_low:.2} (mu 0) vs {adv_high:.2} (mu 1.5); extra shaft length in the lead-in {bow_low:.2} vs {bow_high:.2} mm; largest tip jump {jump_high:.2} mm; worst status {worst:?}"
        );
        assert!(
            adv_low > 0.7 * pushed,
            "tight {tight}: frictionless tip advanced {adv_low} of {pushed} mm"
        );
        assert!(
            adv_high < 0.5 * adv_low,
            "tight {tight}: high friction tip advanced {adv_high} (frictionless {adv_low})"
        );
        assert!(
            bow_high > bow_low + 2.0,
            "tight {tight}: extra shaft length in the lead-in: high friction {bow_high} mm vs frictionless {bow_low} mm"
        );
        assert!(
            jump_high <= pushed / 4.0 + 0.5,
            "tight {tight}: tip jumped {jump_high} mm in one step"
        );
        // Converged solves reach the stall without the containment projection; at the default
        // 12-iteration cap the fourth step leaves a node beyond its wall, which the projection
        // puts back (reported as `Recovered`; the state stays valid).
        assert!(
            !tight || worst != SolveStatus::Recovered,
            "tight {tight}: a solve fell back to projection"
        );
    }
}

#[test]
fn catheter_follows_the_wire_and_wire_retraction_restores_its_own_shape() {
    let net = common::synthetic_arch();
    let route = net.route_to("bct").unwrap();
    let mut sim = Simulator::new(
        net.clone(),
        DeviceSet::preset("realistic").unwrap(),
        SimParams::default(),
    );
    let len: f64 = route.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    sim.place_along(&route, [len - 10.0, len - 120.0], [0.0, 0.0]);
    let wire_path: Vec<V3> = sim.device_nodes(DeviceId::Guidewire).to_vec();
    for _ in 0..15 {
        sim.step(&push(0.0, 0.0, 40.0)); // catheter +80 mm over the wire
    }
    let tip = sim.tip_position(DeviceId::Catheter);
    let dist = wire_path
        .windows(2)
        .map(|w| seg_dist(tip, w[0], w[1]))
        .fold(f64::INFINITY, f64::min);
    eprintln!("catheter tip {dist:.3} mm from the wire's earlier path");
    assert!(dist < 1.0, "catheter tip {dist} mm from the wire's path");

    // Shape: wire tip flush with the catheter tip in a wide straight tube bends the catheter tip;
    // once the wire is pulled 50 mm back the catheter's own (straight) shape returns.
    let tube = CurvedTube {
        lead_in_mm: 400.0,
        bend_radius_mm: 50.0,
        bend_angle_rad: 0.0,
        lead_out_mm: 0.0,
        radius_mm: 10.0,
    };
    let path: Vec<V3> = (0..=300).map(|i| tube.point_at(i as f64)).collect();
    let mut s2 = Simulator::new(
        tube,
        DeviceSet::preset("realistic").unwrap(),
        SimParams::default(),
    );
    s2.place_along(&path, [150.0, 150.0], [90.0, 0.0]);
    for _ in 0..3 {
        s2.step(&push(0.0, 0.0, 0.0));
    }
    // Distal bend of the catheter: angle between its tip direction and its direction 25 mm back.
    let bend = |s: &Simulator<CurvedTube>| {
        let l = s.insertion_mm(DeviceId::Catheter);
        let back =
            (s.point_at(l - 20.0) - s.point_at(l - 25.0)).normalized_or(V3::new(0.0, 0.0, 1.0));
        s.tip_direction(DeviceId::Catheter)
            .dot(back)
            .clamp(-1.0, 1.0)
            .acos()
            .to_degrees()
    };
    let with_wire = bend(&s2);
    for _ in 0..10 {
        s2.step(&push(-40.0, 0.0, 0.0)); // wire -53 mm
    }
    let without = bend(&s2);
    eprintln!(
        "catheter distal bend: {with_wire:.2} deg with the wire tip inside, {without:.2} deg after retraction"
    );
    assert!(
        with_wire > 5.0,
        "catheter tip bend with the wire's tip inside: {with_wire} deg"
    );
    assert!(
        without < 1.0,
        "catheter tip bend after retraction: {without} deg"
    );
}

fn seg_dist(p: V3, a: V3, b: V3) -> f64 {
    let e = b - a;
    let t = ((p - a).dot(e) / e.norm2()).clamp(0.0, 1.0);
    (p - (a + e * t)).norm()
}

#[test]
fn route_from_the_femoral_leaf_climbs_to_the_arch_and_descends_into_the_rcca() {
    let tree = vessel_tree::VesselTree::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    ))
    .unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let route = net.route_to("rcca").unwrap();
    let len: f64 = route.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    // Domain notes: insertion to carotid roughly 700-800 mm.
    assert!((600.0..900.0).contains(&len), "route length {len} mm");
    // Consecutive points are close (no jumps across the tree) and all inside the lumen.
    for w in route.windows(2) {
        assert!(
            (w[1] - w[0]).norm() < 15.0,
            "jump of {} mm",
            (w[1] - w[0]).norm()
        );
    }
    for p in &route {
        assert!(net.global_clearance(*p) > -0.5);
    }
}

/// Patient-01, wire tip 9 mm before the brachiocephalic trunk's take-off along the route to the
/// right common carotid, catheter 60 mm behind, bend rotated by `rotation_deg`; the wire pushed at
/// 12 mm/s for 8 s with `substeps` solves per control step. Returns the branch holding the tip.
fn slow_push_at_the_bct(mouth_search: bool, rotation_deg: f64, substeps: u32) -> String {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    );
    let tree = vessel_tree::VesselTree::load(path).unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree).with_mouth_search(mouth_search);
    let route = net.route_to("rcca").unwrap();
    let takeoff = net.branches()[net.branch_index("bct").unwrap()].points[0];
    let mut along = 0.0;
    let mut origin = (f64::INFINITY, 0.0);
    for w in route.windows(2) {
        if (w[0] - takeoff).norm() < origin.0 {
            origin = ((w[0] - takeoff).norm(), along);
        }
        along += (w[1] - w[0]).norm();
    }
    let params = SimParams {
        substeps,
        ..SimParams::default()
    };
    let mut sim = Simulator::new(net.clone(), DeviceSet::preset("realistic").unwrap(), params);
    let wire = origin.1 - 9.0;
    sim.place_along(&route, [wire, wire - 60.0], [rotation_deg, 0.0]);
    for _ in 0..60 {
        sim.step(&push(12.0, 0.0, 0.0));
    }
    let b = branch_of_tip(&sim, &net);
    eprintln!(
        "mouth search {mouth_search}, rotation {rotation_deg} deg, {substeps} substep(s) -> {b}"
    );
    b
}

#[test]
fn with_the_mouth_wide_search_slow_pushes_steer_into_the_bct_at_any_load_increment() {
    // Increments of 1.6 mm (one substep) and 0.4 mm (four): towards the trunk the tip enters
    // it, away it passes along the arch. The old local search (`with_mouth_search(false)`)
    // offers the trunk's tube only over its first 4 segments, and these pushes never enter
    // (rod-sim README, known limits (iv)).
    // From 19 mm before, four substeps take the tip past the trunk into the left common carotid
    // instead (`bct_probe`): which branch a tip pointed upwards catches still depends on the
    // start and the increment, not whether it catches one.
    let aorta = [
        "ascending_aorta",
        "aortic_arch",
        "descending_thoracic_aorta",
    ];
    let trunk = ["bct", "rcca", "rsa"];
    for substeps in [1, 4] {
        let towards = slow_push_at_the_bct(true, 180.0, substeps);
        assert!(trunk.contains(&towards.as_str()), "towards: {towards}");
        let away = slow_push_at_the_bct(true, 0.0, substeps);
        assert!(aorta.contains(&away.as_str()), "away: {away}");
    }
    assert!(aorta.contains(&slow_push_at_the_bct(false, 180.0, 1).as_str()));
}
