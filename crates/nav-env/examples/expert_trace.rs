//! Prints one expert-driven episode step by step (a diagnostic for tuning the expert):
//! `cargo run --release -p nav-env --example expert_trace -- TASK ANATOMY.json [SEED] [--hm]
//! [--compliant] [--slip]` (`--compliant`: the compliant arterial wall, as `hmmarl eval
//! --compliant-walls`; `--slip`: the drive slip, as `--drive-slip`; `SLACK=MM` in the
//! environment: the expert's approach slack limit, `ExpertConfig::slack_limit_mm`).

use nav_env::{EnvOptions, Expert, Mode, NavEnv, Task};
use rod_sim::DeviceId;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (task, anatomy) = match (args.first(), args.get(1)) {
        (Some(t), Some(a)) => (t.as_str(), a.as_str()),
        _ => return Err("usage: expert_trace TASK ANATOMY.json [SEED] [--hm]".into()),
    };
    let seed: u64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(0);
    let task: Task = task.parse()?;
    let tree = vessel_tree::VesselTree::load(anatomy)?;
    let has = |flag: &str| args.iter().any(|a| a == flag);
    let mut options =
        EnvOptions::evaluation().with_walls_and_slip(has("--compliant"), has("--slip"));
    options.mode = Mode::Hm;
    let mut env = NavEnv::new(tree, options.clone())?;
    if let Ok(v) = std::env::var("SLACK") {
        options.expert.slack_limit_mm = v.parse()?;
    }
    let mut expert = Expert::new(options.expert);
    env.reset(task, seed)?;
    for _ in 0..options.limits.max_steps {
        let a = env.act_expert(&mut expert)?;
        let out = env.step(&a)?;
        let g = env.graph().clone();
        let sim = env.simulator().ok_or("no sim")?;
        let t = g.node(out.info.truth_node);
        let tip = sim.tip_position(DeviceId::Guidewire);
        let dir = sim.tip_direction(DeviceId::Guidewire);
        let ins = sim.state().insertion_mm;
        println!(
            "{:4} a=[{:5.2} {:5.2} {:5.2}] truth={}:{:.0} r={:.1} stage={} rem={:.0} ins=[{:.0} {:.0}] rot={:.0} tip=({:.1},{:.1},{:.1}) dir=({:.2},{:.2},{:.2}) f={:.2} st={:?} retr={}",
            out.info.step,
            a[0],
            a[1],
            a[2],
            g.branch_name(t.branch),
            t.arc_mm,
            t.radius_mm,
            out.info.decision.stage,
            out.info.remaining_path_mm,
            ins[0],
            ins[1],
            sim.rotation_deg(DeviceId::Guidewire),
            tip.x,
            tip.y,
            tip.z,
            dir.x,
            dir.y,
            dir.z,
            out.info.wall_force_n,
            out.info.solver_status,
            expert.retracts()
        );
        if out.info.wall_force_n > 5.0 {
            // Where a force above 5 N sits: the nodes around it, their vessel pieces and the
            // stretch of their edges (a tunnelled node shows as a vessel beside its neighbours').
            let st = sim.state();
            let f = sim.contact_forces_n();
            let imax = (0..f.len()).fold(0, |m, i| if f[i] > f[m] { i } else { m });
            let names = sim.lumen().branches();
            let around: Vec<String> = (imax.saturating_sub(3)..(imax + 4).min(st.hints.len()))
                .map(|i| {
                    let h = st.hints[i];
                    let stretch = if i + 1 < st.nodes.len() {
                        (st.nodes[i + 1] - st.nodes[i]).norm()
                            / (st.arclength_mm[i + 1] - st.arclength_mm[i]).max(1e-12)
                    } else {
                        f64::NAN
                    };
                    format!(
                        "{i}:{}:{} f={:.2} x{:.2}",
                        names[h.branch as usize].name,
                        h.segment,
                        f.get(i).copied().unwrap_or(f64::NAN),
                        stretch
                    )
                })
                .collect();
            println!("     max at node {imax}: {}", around.join(" | "));
        }
        if out.terminated || out.truncated {
            println!(
                "end: success={} failure={:?}",
                out.info.success, out.info.failure
            );
            break;
        }
    }
    Ok(())
}
