//! Wire pushed into a vessel's blind end stays in that vessel: the guess for new wire beyond
//! the old tip lies outside every lumen there, and a global search used to put it in the vessel
//! running beside the blind end, where the barrier then held it (a tunnelled tip; README,
//! "Tunnelled nodes": 316-565 N under learned policies on patient-07).

mod common;

use rod_sim::{Action, DeviceSet, SimParams, Simulator, WallModel};

fn push_into_the_blind_end(wall: WallModel) {
    let net = common::blind_end_beside_a_vessel();
    let beside = net.branch_index("beside").unwrap() as u32;
    let blind = net.branch_index("blind").unwrap() as u32;
    let mut devices = DeviceSet::preset("realistic").unwrap();
    devices.wall = wall;
    let mut sim = Simulator::new(net, devices, SimParams::default());
    // The catheter to 80 mm, then the wire alone at full speed for 8 s.
    for _ in 0..20 {
        sim.step(&Action::from_speeds([40.0, 0.0, 40.0, 0.0]));
    }
    let mut reached_the_end = false;
    let mut worst = 0.0f64;
    for k in 0..60 {
        let r = sim.step(&Action::from_speeds([40.0, 0.0, 0.0, 0.0]));
        worst = worst.max(r.max_contact_force_n);
        let st = sim.state();
        let tip = *st.nodes.last().unwrap();
        reached_the_end |= tip.z > 128.0 && st.hints.last().unwrap().branch == blind;
        for (i, h) in st.hints.iter().enumerate() {
            assert_ne!(
                h.branch, beside,
                "step {k}: node {i} at {:?} assigned to the vessel beside the blind end",
                st.nodes[i]
            );
        }
        assert!(
            st.nodes.iter().all(|p| p.x.abs() < 3.0),
            "step {k}: a node left the line of the blind vessel"
        );
    }
    assert!(reached_the_end, "the wire never reached the blind end");
    assert!(worst < 20.0, "largest wall force {worst} N");
}

#[test]
fn wire_pushed_into_a_blind_end_stays_in_its_vessel_rigid() {
    push_into_the_blind_end(WallModel::RIGID);
}

#[test]
fn wire_pushed_into_a_blind_end_stays_in_its_vessel_compliant() {
    push_into_the_blind_end(WallModel::arterial());
}
