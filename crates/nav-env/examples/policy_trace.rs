//! Prints one agent-driven episode step by step, with where the largest wall force sits (a
//! diagnostic for issue 18): `cargo run --release -p nav-env --example policy_trace -- AGENTS
//! TASK ANATOMY.json [SEED] [--compliant] [--slip] [--from STEP] [--dump STEP]...`.

use control::PolicyAgent;
use nav_env::{EnvOptions, Mode, NavEnv, Task, eval::agents_for};
use rod_sim::{DeviceId, Lumen};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (dir, task, anatomy) = match (args.first(), args.get(1), args.get(2)) {
        (Some(d), Some(t), Some(a)) => (d.clone(), t.as_str(), a.as_str()),
        _ => return Err("usage: policy_trace AGENTS TASK ANATOMY.json [SEED]".into()),
    };
    let seed: u64 = args.get(3).and_then(|s| s.parse().ok()).unwrap_or(0);
    let dump: Vec<u32> = args
        .windows(2)
        .filter(|w| w[0] == "--dump")
        .filter_map(|w| w[1].parse().ok())
        .collect();
    let from: u32 = args
        .iter()
        .position(|a| a == "--from")
        .and_then(|i| args.get(i + 1))
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    let task: Task = task.parse()?;
    let tree = vessel_tree::VesselTree::load(anatomy)?;
    let has = |flag: &str| args.iter().any(|a| a == flag);
    let mut options =
        EnvOptions::evaluation().with_walls_and_slip(has("--compliant"), has("--slip"));
    options.mode = Mode::Hm;
    let mut env = NavEnv::new(tree, options.clone())?;
    let path = std::path::PathBuf::from(&dir);
    let mut h = agents_for(Mode::Hm, task, |name| {
        PolicyAgent::load(&path, name).map(|a| Box::new(a) as Box<dyn tsm::Agent>)
    })?;
    let mut obs = env.reset(task, seed)?;
    h.reset_all();
    let mut worst = 0.0f64;
    for _ in 0..options.limits.max_steps {
        let decision = env.decision().ok_or("no decision")?.clone();
        let mut a = [0.0f32; 4];
        if h.act(&decision, &obs, &mut a).is_err() {
            a = [f32::NAN; 4];
        }
        let out = env.step(&a)?;
        obs = out.observation;
        let sim = env.simulator().ok_or("no sim")?;
        let r = sim.last_report();
        let st = sim.state();
        let f = sim.contact_forces_n();
        let (imax, fmax) = f
            .iter()
            .enumerate()
            .fold((0, 0.0f64), |m, (i, &v)| if v > m.1 { (i, v) } else { m });
        worst = worst.max(fmax);
        if dump.contains(&out.info.step) {
            // Every node's lumen piece and its edge's stretch (--dump STEP, repeatable).
            let names = sim.lumen().branches();
            let mut runs: Vec<(String, usize, usize)> = Vec::new();
            for (i, h) in st.hints.iter().enumerate() {
                let name = names[h.branch as usize].name.clone();
                match runs.last_mut() {
                    Some(r) if r.0 == name => r.2 = i,
                    _ => runs.push((name, i, i)),
                }
            }
            let text: Vec<String> = runs
                .iter()
                .map(|(n, a, b)| format!("{n} {a}-{b}"))
                .collect();
            println!("dump {}: {}", out.info.step, text.join(", "));
            // Edges between nodes in different vessels: the clearance of their midpoint (the
            // better of the local searches from either end; negative: outside every lumen).
            for e in 0..st.hints.len().saturating_sub(1) {
                let (ha, hb) = (st.hints[e], st.hints[e + 1]);
                if ha.branch == hb.branch {
                    continue;
                }
                let mid = (st.nodes[e] + st.nodes[e + 1]) * 0.5;
                let c = [ha, hb]
                    .iter()
                    .map(|&h| sim.lumen().query(mid, h).clearance(mid))
                    .fold(f64::NEG_INFINITY, f64::max);
                let len = (st.nodes[e + 1] - st.nodes[e]).norm();
                let rest = st.arclength_mm[e + 1] - st.arclength_mm[e];
                println!(
                    "  edge {e}-{}: {}:{} -> {}:{} midpoint clearance {c:.2} mm, stretch {:.2}",
                    e + 1,
                    names[ha.branch as usize].name,
                    ha.segment,
                    names[hb.branch as usize].name,
                    hb.segment,
                    len / rest.max(1e-12)
                );
            }
        }
        if out.info.step >= from {
            let nodes = &st.nodes;
            let s = &st.arclength_mm;
            // Grid node i is nodes[i]; force index i is grid node i + 1? print both.
            let stretch = |e: usize| -> f64 {
                if e + 1 < nodes.len() && e + 1 < s.len() {
                    (nodes[e + 1] - nodes[e]).norm() / (s[e + 1] - s[e]).max(1e-12)
                } else {
                    f64::NAN
                }
            };
            // The lumen piece each node around the largest force was last found in: a node
            // assigned to another vessel than its neighbours is a tunnelled node.
            let pieces = |j: usize| -> String {
                let names = sim.lumen().branches();
                (j.saturating_sub(2)..(j + 3).min(st.hints.len()))
                    .map(|i| {
                        let h = st.hints[i];
                        format!("{}:{}", names[h.branch as usize].name, h.segment)
                    })
                    .collect::<Vec<_>>()
                    .join(" ")
            };
            let bend = |j: usize| -> f64 {
                if j >= 1 && j + 1 < nodes.len() {
                    let a = nodes[j] - nodes[j - 1];
                    let b = nodes[j + 1] - nodes[j];
                    (a.dot(b) / (a.norm() * b.norm()))
                        .clamp(-1.0, 1.0)
                        .acos()
                        .to_degrees()
                } else {
                    f64::NAN
                }
            };
            println!(
                "{:4} a=[{:5.2} {:5.2} {:5.2} {:5.2}] stage={} ins=[{:.0} {:.0}] st={:?} it={} fmax={:.2} at {} s={:.1} (n={}) strain[{:.3} {:.3}] bend[{:.1} {:.1} {:.1}] pen={:.3} yld={:.3} prox={:.2} dev=[{:.2} {:.2}] lumen[{}]",
                out.info.step,
                a[0],
                a[1],
                a[2],
                a[3],
                out.info.decision.stage,
                sim.insertion_mm(DeviceId::Guidewire),
                sim.insertion_mm(DeviceId::Catheter),
                r.status,
                r.iterations,
                fmax,
                imax,
                s.get(imax).copied().unwrap_or(f64::NAN),
                nodes.len(),
                stretch(imax.saturating_sub(1)),
                stretch(imax),
                bend(imax.saturating_sub(1)),
                bend(imax),
                bend(imax + 1),
                r.max_penetration_mm,
                r.max_wall_displacement_mm,
                r.proximal_force_n,
                r.device_force_n[0],
                r.device_force_n[1],
                pieces(imax),
            );
        }
        if out.terminated || out.truncated {
            break;
        }
    }
    println!("worst {worst:.1} N");
    Ok(())
}
