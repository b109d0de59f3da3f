//! The benchmark scenarios of the issue, shared by the criterion bench and `hmmarl sim bench`.

use crate::device::{DeviceSet, Discretisation};
use crate::lumen::{CurvedTube, Lumen, TubeNetwork};
use crate::sim::{Action, DeviceAction, SimParams, Simulator, StepReport};

/// The action of control step `k` in every benchmark: the wire advances and retracts slowly
/// while turning, the catheter oscillates, so every step has to solve a new equilibrium without
/// the devices drifting out of place.
pub fn bench_action(k: u64) -> Action {
    let phase = (k / 15).is_multiple_of(2);
    let v = if phase { 6.0 } else { -6.0 };
    Action {
        guidewire: DeviceAction {
            translation_mm_s: v,
            rotation_deg_s: 90.0,
        },
        catheter: DeviceAction {
            translation_mm_s: -0.5 * v,
            rotation_deg_s: 0.0,
        },
    }
}

/// Scenario (b): a single wire of 120 nodes (2 mm spacing, paper stiffness) in a 3 mm curved
/// tube (100 mm lead-in, 90 deg bend of radius 40 mm, 200 mm lead-out).
pub fn wire_in_curved_tube() -> Simulator<CurvedTube> {
    let tube = CurvedTube {
        lead_in_mm: 100.0,
        bend_radius_mm: 40.0,
        bend_angle_rad: std::f64::consts::FRAC_PI_2,
        lead_out_mm: 200.0,
        radius_mm: 3.0,
    };
    let mut devices = DeviceSet::preset("paper").expect("preset");
    devices.guidewire.discretisation = Discretisation {
        tip_spacing_mm: 2.0,
        refined_length_mm: 12.0,
        shaft_spacing_mm: 2.0,
    };
    let mut sim = Simulator::new(tube, devices, SimParams::default());
    let path: Vec<_> = (0..=340).map(|i| tube.point_at(i as f64)).collect();
    sim.place_along(&path, [240.0, 0.0], [0.0, 0.0]);
    sim
}

/// Scenario (a): both devices inserted along the route from the entry to `target_branch` of
/// `network` (wire `wire_mm`, catheter 20 mm behind it; clipped 5 mm short of the route's end).
/// `None` if the route does not exist.
pub fn two_devices_to_carotid(
    network: TubeNetwork,
    devices: DeviceSet,
    wire_mm: f64,
    target_branch: &str,
) -> Option<Simulator<TubeNetwork>> {
    let route = network.route_to(target_branch)?;
    let mut len = 0.0;
    for w in route.windows(2) {
        len += (w[1] - w[0]).norm();
    }
    let wire = wire_mm.min(len - 5.0).max(10.0);
    let mut sim = Simulator::new(network, devices, SimParams::default());
    sim.place_along(&route, [wire, wire - 20.0], [0.0, 0.0]);
    Some(sim)
}

/// Runs `steps` benchmark control steps, returning the last report.
pub fn run_steps<L: Lumen>(sim: &mut Simulator<L>, steps: u64) -> StepReport {
    let mut last = sim.last_report();
    for k in 0..steps {
        last = sim.step(&bench_action(k));
    }
    last
}
