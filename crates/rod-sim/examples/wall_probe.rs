//! Scenario (a) (both devices along patient-01's femoral-to-RICA route, the benchmark's slow
//! advance/retract) with the rigid and the compliant wall side by side: per 50 steps, solver
//! statuses, Newton iterations, the largest wall force and wall yield, slips.
//!
//! `cargo run --release -p rod-sim --example wall_probe -- assets/vessels/patient-01.json [STEPS]`

use rod_sim::scenarios::{bench_action, two_devices_to_carotid};
use rod_sim::{DeviceSet, SolveStatus, TubeNetwork, WallModel};

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = args
        .get(1)
        .map_or("assets/vessels/patient-01.json", String::as_str);
    let steps: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(300);
    let tree = vessel_tree::VesselTree::load(path).expect("anatomy");
    for (label, wall) in [
        ("rigid", WallModel::RIGID),
        ("compliant", WallModel::arterial()),
    ] {
        let mut devices = DeviceSet::preset("realistic").expect("preset");
        devices.wall = wall;
        let net = TubeNetwork::from_vessel_tree(&tree);
        let mut sim = two_devices_to_carotid(net, devices, 700.0, "rica").expect("route");
        if let Some(it) = std::env::var("ITER").ok().and_then(|v| v.parse().ok()) {
            let mut p = *sim.params();
            p.solver.max_iterations = it;
            let state = sim.snapshot();
            sim = rod_sim::Simulator::new(sim.lumen().clone(), sim.devices().clone(), p);
            sim.restore(&state).expect("restore");
        }
        let (mut counts, mut iters, mut fmax, mut ymax, mut slips) =
            ([0u32; 4], 0u32, 0f64, 0f64, 0);
        println!("{label}:");
        for k in 0..steps {
            let r = sim.step(&bench_action(k));
            counts[r.status.severity() as usize] += 1;
            iters += r.iterations;
            fmax = fmax.max(r.max_contact_force_n);
            ymax = ymax.max(r.max_wall_displacement_mm);
            slips += u32::from(r.slipped.iter().any(|&s| s));
            if (k + 1) % 50 == 0 {
                println!(
                    "  steps {:4}: conv/cap/stall/recov {:?}, iterations/step {:.1}, max force {:.2} N, max yield {:.2} mm, slips {slips}, proximal {:.2} N",
                    k + 1,
                    counts,
                    f64::from(iters) / 50.0,
                    fmax,
                    ymax,
                    r.proximal_force_n
                );
                (counts, iters, fmax, ymax) = ([0; 4], 0, 0.0, 0.0);
            }
        }
        let _ = SolveStatus::Converged;
    }
}
