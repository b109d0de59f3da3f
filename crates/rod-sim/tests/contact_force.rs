//! The reported wall force is a physical force (N), not the barrier gradient at a vanishing gap.

use rod_sim::scenarios::{bench_action, two_devices_to_carotid};
use rod_sim::{DeviceSet, TubeNetwork};

/// Both devices along the femoral-to-RICA route of patient-01 (the benchmark scenario, where a
/// force evaluated at a vanishing gap is not physical: README, Formulation, known limits (iii)): every step's
/// maximum wall force and every per-node force stays finite, non-negative and of the order the
/// statics allow, while the devices do press on the wall.
/// Bound: both shafts together (EI about 370 N mm^2) bent to the arch's ~30 mm radius carry a
/// moment EI/R of about 12 N mm; over node spacings of 8-16 mm the wall reactions are 0.75-1.5 N.
#[test]
fn wall_force_in_the_arch_stays_physical() {
    let tree = vessel_tree::VesselTree::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../assets/vessels/patient-01.json"
    ))
    .unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let devices = DeviceSet::preset("realistic").unwrap();
    let mut sim = two_devices_to_carotid(net, devices, 700.0, "rica").unwrap();
    let mut worst = 0.0f64;
    let mut touching_steps = 0;
    for k in 0..60 {
        let r = sim.step(&bench_action(k));
        assert!(r.max_contact_force_n.is_finite(), "step {k}: {r:?}");
        worst = worst.max(r.max_contact_force_n);
        for (i, f) in sim.contact_forces_n().iter().enumerate() {
            assert!(f.is_finite() && *f >= 0.0, "step {k} node {i}: {f} N");
            assert!(*f <= r.max_contact_force_n, "step {k} node {i}: {f} N");
        }
        if r.max_contact_force_n > 1e-3 {
            touching_steps += 1;
        }
    }
    eprintln!("worst wall force {worst} N, {touching_steps}/60 steps touching");
    assert!(worst < 1.5, "worst wall force {worst} N");
    assert!(
        touching_steps > 30,
        "the devices should touch the wall on most steps"
    );
}
