//! Push then pull sequences (diagnostic for issue 18): prints the largest wall force and edge
//! strain per phase. `cargo run --release -p rod-sim --example pull_probe -- ANATOMY [compliant] [slip]`
use rod_sim::{Action, DeviceSet, SimParams, Simulator, TubeNetwork, WallModel};

fn main() {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let anatomy = args.first().cloned().unwrap_or("patient-01".into());
    let compliant = args.iter().any(|a| a == "compliant");
    let slip = args.iter().any(|a| a == "slip");
    let pull: f64 = args
        .iter()
        .find_map(|a| a.strip_prefix("pull=").and_then(|v| v.parse().ok()))
        .unwrap_or(0.15);
    let push_steps: usize = args
        .iter()
        .find_map(|a| a.strip_prefix("push=").and_then(|v| v.parse().ok()))
        .unwrap_or(750);
    let tree = vessel_tree::VesselTree::load(format!("assets/vessels/{anatomy}.json")).unwrap();
    let net = TubeNetwork::from_vessel_tree(&tree);
    let mut devices = DeviceSet::preset("realistic").unwrap();
    devices.wall = if compliant {
        WallModel::arterial()
    } else {
        WallModel::RIGID
    };
    let params = SimParams {
        drive_grip_n: if slip {
            rod_sim::STUDY_ROBOT_GRIP_N
        } else {
            [0.0; 2]
        },
        ..SimParams::default()
    };
    let mut sim = Simulator::new(net, devices, params);
    let mut worst = [0.0f64; 2];
    let mut strain = [0.0f64; 2];
    for k in 0..push_steps + 750 {
        let phase = usize::from(k >= push_steps);
        let a = if phase == 0 {
            [1.0, 0.25 * ((k as f64) * 0.05).sin(), 1.0, 0.0]
        } else {
            [-pull, 1.0, -pull, 0.0]
        };
        let r = sim.step(&Action::from_speeds([
            40.0 * a[0],
            180.0 * a[1],
            40.0 * a[2],
            180.0 * a[3],
        ]));
        let st = sim.state();
        let mut emax = (0, 0.0f64);
        for e in 0..st.nodes.len() - 1 {
            let rest = st.arclength_mm[e + 1] - st.arclength_mm[e];
            if rest > 1e-9 {
                let l = (st.nodes[e + 1] - st.nodes[e]).norm() / rest;
                if l > emax.1 {
                    emax = (e, l);
                }
            }
        }
        if emax.1 > strain[phase] + 0.2 || r.max_contact_force_n > worst[phase] + 5.0 {
            let f = &st.contact_force_n;
            let (imax, fm) = f
                .iter()
                .enumerate()
                .fold((0, 0.0f64), |m, (i, &v)| if v > m.1 { (i, v) } else { m });
            let e = emax.0;
            let name = |i: usize| {
                sim.lumen()
                    .branches()
                    .get(st.hints[i].branch as usize)
                    .map(|b| b.name.clone())
                    .unwrap_or_default()
            };
            for i in e.saturating_sub(1)..(e + 3).min(st.nodes.len()) {
                println!(
                    "    node {i} s={:.1} {} seg {} p=({:.1},{:.1},{:.1}) clr={:.2} f={:.2}",
                    st.arclength_mm[i],
                    name(i),
                    st.hints[i].segment,
                    st.nodes[i].x,
                    st.nodes[i].y,
                    st.nodes[i].z,
                    sim.lumen().global_clearance(st.nodes[i]),
                    st.contact_force_n[i]
                );
            }
            println!(
                "  step {k}: strain {:.2} at edge {} s={:.1} rest={:.3}; force {:.1} at {} s={:.1}; ins=[{:.0} {:.0}] st={:?} it={}",
                emax.1,
                emax.0,
                st.arclength_mm[emax.0],
                st.arclength_mm[emax.0 + 1] - st.arclength_mm[emax.0],
                fm,
                imax,
                st.arclength_mm.get(imax).copied().unwrap_or(-1.0),
                st.insertion_mm[0],
                st.insertion_mm[1],
                r.status,
                r.iterations
            );
        }
        strain[phase] = strain[phase].max(emax.1);
        worst[phase] = worst[phase].max(r.max_contact_force_n);
        if k % 150 == 149 {
            println!(
                "{k} ins=[{:.0} {:.0}] f={:.2} prox={:.2} dev=[{:.2} {:.2}] slip={:?} st={:?}",
                st.insertion_mm[0],
                st.insertion_mm[1],
                r.max_contact_force_n,
                r.proximal_force_n,
                r.device_force_n[0],
                r.device_force_n[1],
                r.slipped,
                r.status
            );
        }
    }
    println!(
        "{anatomy} compliant={compliant} slip={slip}: push max {:.1} N strain {:.2}; pull max {:.1} N strain {:.2}",
        worst[0], strain[0], worst[1], strain[1]
    );
}
