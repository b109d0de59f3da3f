//! Physics probe behind the nav-env README's note on the right-side tasks: both devices placed
//! along the route to the right common carotid with the wire tip 5 to 20 mm into the
//! brachiocephalic trunk, then the wire pushed 96 mm (catheter following at half speed), for
//! four wire rotations; prints where along the route the tip ends.
//! `cargo run --release -p nav-env --example bct_push -- assets/vessels/patient-01.json`
use rod_sim::{Action, DeviceAction, DeviceId, DeviceSet, SimParams, Simulator, TubeNetwork};

fn main() {
    let tree = vessel_tree::VesselTree::load(
        std::env::args()
            .nth(1)
            .expect("usage: bct_push ANATOMY.json"),
    )
    .unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree).unwrap();
    let route = net.route_to("rcca").unwrap();
    let mut cum = vec![0.0];
    for w in route.windows(2) {
        cum.push(cum.last().unwrap() + (w[1] - w[0]).norm());
    }
    let total = *cum.last().unwrap();
    for q in [
        rod_sim::V3::new(-1.3, -2.7, 28.4),
        rod_sim::V3::new(-25.2, -7.9, 65.1),
    ] {
        let (k, d) = route
            .iter()
            .enumerate()
            .map(|(k, p)| (k, (*p - q).norm()))
            .fold((0, f64::MAX), |a, b| if b.1 < a.1 { b } else { a });
        println!("landmark at route arc {:.0} (off {d:.1})", cum[k]);
    }
    for back in [140.0, 135.0, 130.0, 125.0] {
        let wire = total - back;
        for rot in [0.0, 90.0, 180.0, 270.0] {
            let mut sim = Simulator::new(
                net.clone(),
                DeviceSet::preset("realistic").unwrap(),
                SimParams::default(),
            );
            sim.place_along(&route, [wire, wire - 30.0], [rot, 0.0]);
            let depth = |sim: &Simulator<TubeNetwork>| {
                let t = sim.tip_position(DeviceId::Guidewire);
                let (k, _) = route
                    .iter()
                    .enumerate()
                    .map(|(k, p)| (k, (*p - t).norm()))
                    .fold((0, f64::MAX), |a, b| if b.1 < a.1 { b } else { a });
                cum[k]
            };
            let d0 = depth(&sim);
            for _ in 0..60 {
                sim.step(&Action {
                    guidewire: DeviceAction {
                        translation_mm_s: 12.0,
                        rotation_deg_s: 0.0,
                    },
                    catheter: DeviceAction {
                        translation_mm_s: 6.0,
                        rotation_deg_s: 0.0,
                    },
                });
            }
            let d1 = depth(&sim);
            println!(
                "wire {wire:.0} (route end {total:.0}) rot {rot}: tip depth {d0:.0} -> {d1:.0} (pushed 96 mm), ins {:?}",
                sim.state().insertion_mm
            );
        }
    }
}
