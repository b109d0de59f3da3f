//! Physics probe behind the nav-env README's note on entering the brachiocephalic trunk (BCT):
//! both devices placed along the route to the right common carotid, the wire tip 9, 19 or 33 mm
//! before the BCT's take-off from the arch centerline and the catheter 60 mm behind it; then the
//! wire pushed at 12 mm/s for 60 steps, at 40 mm/s for 17 steps, or both devices at 8 mm/s, for
//! eight tip rotations. Prints how far along the route the wire tip starts and ends (mm from the
//! take-off; it is past the arch wall, inside the trunk proper, from ~16 mm; a tip in another
//! branch counts from the route point nearest to it) and the first letters of the branch that
//! holds it (`bct`, `rcca`: entered; `lcca`: the next branch along the arch).
//!
//! `cargo run --release -p nav-env --example bct_probe -- assets/vessels/patient-01.json`
//! (`SUB=4` in the environment: four physics substeps per control step instead of one; `MU=0`:
//! frictionless; `REG=`, `ITER=`, `REQ=`: the regulariser (N/mm), the Newton iteration cap and
//! the lumen re-query distance (mm); `MOUTH=0`: without the lumen's mouth-wide search (on by default); `TRACE=BEFORE,SPEED,ROT`: one line a control step for that
//! case instead, with the tip's distance from the BCT's and the arch's centerlines relative to
//! their radii and the solver's status).

use rod_sim::{
    Action, DeviceAction, DeviceId, DeviceSet, Lumen, SimParams, Simulator, TubeNetwork, V3,
};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let path = std::env::args()
        .nth(1)
        .ok_or("usage: bct_probe ANATOMY.json")?;
    let substeps: u32 = match std::env::var("SUB") {
        Ok(v) => v
            .parse()
            .map_err(|_| format!("SUB={v} is not a substep count"))?,
        Err(_) => 1,
    };
    let tree = vessel_tree::VesselTree::load(&path)?;
    let net = TubeNetwork::from_vessel_tree(&tree)
        .with_mouth_search(std::env::var("MOUTH").map_or(true, |v| v != "0"));
    let route = net.route_to("rcca").ok_or("no route to rcca")?;
    let bct = net.branch_index("bct").ok_or("no branch called bct")?;
    let takeoff = net.branches()[bct].points[0];
    let mut cum = vec![0.0];
    for w in route.windows(2) {
        cum.push(cum.last().unwrap() + (w[1] - w[0]).norm());
    }
    let nearest = |p: V3| {
        route
            .iter()
            .enumerate()
            .map(|(k, q)| (k, (*q - p).norm()))
            .fold((0, f64::MAX), |a, b| if b.1 < a.1 { b } else { a })
            .0
    };
    let origin = cum[nearest(takeoff)];
    let devices = DeviceSet::preset("realistic").ok_or("no realistic preset")?;
    let mut params = SimParams {
        substeps,
        ..SimParams::default()
    };
    if let Ok(mu) = std::env::var("MU") {
        params.friction_coefficient = mu.parse().map_err(|_| format!("MU={mu} is not a number"))?;
    }
    if let Ok(reg) = std::env::var("REG") {
        params.regulariser_n_per_mm = reg
            .parse()
            .map_err(|_| format!("REG={reg} is not a number"))?;
    }
    if let Ok(n) = std::env::var("ITER") {
        params.solver.max_iterations = n.parse().map_err(|_| format!("ITER={n} is not a count"))?;
    }
    if let Ok(q) = std::env::var("REQ") {
        params.solver.requery_distance_mm =
            q.parse().map_err(|_| format!("REQ={q} is not a number"))?;
    }
    // `TRACE=BEFORE,SPEED,ROT`: one line a control step for that case (tip depth, the tip's
    // distance from the BCT's and the arch's centerlines relative to their radii).
    let trace: Option<(f64, f64, f64)> = match std::env::var("TRACE") {
        Ok(v) => {
            let f: Vec<f64> = v.split(',').filter_map(|x| x.parse().ok()).collect();
            if f.len() != 3 {
                return Err(format!("TRACE={v}: want BEFORE,SPEED,ROT").into());
            }
            Some((f[0], f[1], f[2]))
        }
        Err(_) => None,
    };
    let rel = |b: usize, p: V3| {
        let br = &net.branches()[b];
        br.points
            .iter()
            .zip(&br.radii)
            .map(|(q, r)| (*q - p).norm() / r)
            .fold(f64::MAX, f64::min)
    };
    let arch = net.branch_index("aortic_arch").ok_or("no aortic_arch")?;
    if let Some((before, speed, rot)) = trace {
        let mut sim = Simulator::new(net.clone(), devices.clone(), params);
        let wire = origin - before;
        sim.place_along(&route, [wire, wire - 60.0], [rot, 0.0]);
        for k in 0..(600.0 / speed) as usize {
            let r = sim.step(&Action {
                guidewire: DeviceAction {
                    translation_mm_s: speed,
                    rotation_deg_s: 0.0,
                },
                catheter: DeviceAction::default(),
            });
            let tip = sim.tip_position(DeviceId::Guidewire);
            let n = sim.device_nodes(DeviceId::Guidewire);
            let back = n[n.len().saturating_sub(6)];
            println!(
                "{k:3} ins {:6.1} depth {:5.1} tip d/r bct {:.2} arch {:.2}; 5 nodes back bct {:.2} arch {:.2}; {:?} it {} F {:.3}",
                sim.insertion_mm(DeviceId::Guidewire),
                cum[nearest(tip)] - origin,
                rel(bct, tip),
                rel(arch, tip),
                rel(bct, back),
                rel(arch, back),
                r.status,
                r.iterations,
                r.proximal_force_n
            );
        }
        return Ok(());
    }
    println!("{path}: {substeps} substep(s) per control step; tip depth from the BCT take-off, mm");
    for before in [9.0, 19.0, 33.0] {
        for (name, wire_mm_s, catheter_mm_s, steps) in [
            ("wire 12 mm/s", 12.0, 0.0, 60),
            ("wire 40 mm/s", 40.0, 0.0, 17),
            ("both 8 mm/s", 8.0, 8.0, 60),
        ] {
            let mut line = format!("{before:>2} mm before, {name:<12}:");
            for rot in [0.0, 45.0, 90.0, 135.0, 180.0, 225.0, 270.0, 315.0] {
                let mut sim = Simulator::new(net.clone(), devices.clone(), params);
                let wire = origin - before;
                sim.place_along(&route, [wire, wire - 60.0], [rot, 0.0]);
                let depth = |sim: &Simulator<TubeNetwork>| {
                    cum[nearest(sim.tip_position(DeviceId::Guidewire))] - origin
                };
                let d0 = depth(&sim);
                for _ in 0..steps {
                    sim.step(&Action {
                        guidewire: DeviceAction {
                            translation_mm_s: wire_mm_s,
                            rotation_deg_s: 0.0,
                        },
                        catheter: DeviceAction {
                            translation_mm_s: catheter_mm_s,
                            rotation_deg_s: 0.0,
                        },
                    });
                }
                let tip = sim.tip_position(DeviceId::Guidewire);
                let hint = sim.state().hints.last().copied().unwrap_or_default();
                let branch = &net.branches()[net.query(tip, hint).hint.branch as usize].name;
                let short: String = branch.chars().take(4).collect();
                line += &format!(" {rot:>3}: {d0:>3.0}->{:<3.0}{short:<4}", depth(&sim));
            }
            println!("{line}");
        }
    }
    Ok(())
}
