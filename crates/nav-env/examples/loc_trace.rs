//! Localisation against the 3-D truth on expert-driven episodes, step by step (a diagnostic for
//! tuning the TSM's localiser):
//!
//! ```sh
//! cargo run --release -p nav-env --example loc_trace -- \
//!     [--task A2L]... [--anatomy patient-01]... [--episodes 5] [--seed 0] [--noise 0.5] \
//!     [--steps] [--dump FILE] [--localiser FIELD=VALUE]... [--no-mouth-search] [--compliant]
//! ```
//!
//! Per task it prints the agreement pooled over steps (as `hmmarl eval` does), how many of the
//! disagreeing steps had the 3-D tip inside the localised node's lumen anyway, the agreement
//! under the strict criterion (the environment's with 0.5 mm instead of 2 mm: the localised
//! node within max(5 mm, radius) along the tree of the truth, or the 3-D tip inside the lumen,
//! radius + 0.5 mm, of a node within max(5 mm, radius) along the tree of the localised node),
//! and the most
//! frequent (truth branch -> localised branch) confusions, and the agreement on the steps whose
//! 3-D tip is in a vessel off the planned route (where the route prior works against it).
//! `--steps` adds one line per step: truth node, localised node, the 3-D tip's distance to each
//! relative to its lumen radius, and their distance along the tree. `--dump FILE` writes the graph (with the C-arm projection of
//! every node) and every step's tracked points, truth node, 3-D tip and localised node, one
//! record a line (`G anatomy id branch arc radius proximal u v x y z`, `E anatomy seed task
//! first_node`, `S step u0 v0 u1 v1 u2 v2 truth x y z localised`), for replaying localisers
//! offline. `--localiser route_penalty=0` (any field of `tsm::LocaliserConfig`) overrides the
//! localiser's defaults. Anatomies are names under `assets/vessels/` or JSON paths.

use std::collections::BTreeMap;
use std::io::Write;

use nav_env::{EnvOptions, Expert, Mode, NavEnv, Task};
use rod_sim::DeviceId;
use vessel_tree::VesselTree;

struct Args {
    tasks: Vec<Task>,
    anatomies: Vec<String>,
    episodes: u64,
    seed: u64,
    noise_mm: f64,
    steps: bool,
    dump: Option<String>,
    /// `--localiser FIELD=VALUE` overrides of the localiser's configuration.
    localiser: Vec<(String, f64)>,
    mouth_search: bool,
    /// `--compliant`: the compliant arterial wall (as `hmmarl eval --compliant-walls`).
    compliant: bool,
}

fn parse() -> Result<Args, Box<dyn std::error::Error>> {
    let mut a = Args {
        tasks: Vec::new(),
        anatomies: Vec::new(),
        episodes: 5,
        seed: 0,
        noise_mm: 0.0,
        steps: false,
        dump: None,
        localiser: Vec::new(),
        mouth_search: true,
        compliant: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or_else(|| format!("{flag} needs a value"));
        match flag.as_str() {
            "--task" => {
                let name = value()?;
                let task = Task::all()
                    .into_iter()
                    .find(|t| t.name().eq_ignore_ascii_case(&name))
                    .ok_or_else(|| format!("unknown task `{name}`"))?;
                a.tasks.push(task);
            }
            "--anatomy" => a.anatomies.push(value()?),
            "--episodes" => a.episodes = value()?.parse()?,
            "--seed" => a.seed = value()?.parse()?,
            "--noise" => a.noise_mm = value()?.parse()?,
            "--steps" => a.steps = true,
            "--dump" => a.dump = Some(value()?),
            "--no-mouth-search" => a.mouth_search = false,
            "--compliant" => a.compliant = true,
            "--localiser" => {
                let v = value()?;
                let (field, x) = v
                    .split_once('=')
                    .ok_or_else(|| format!("--localiser wants FIELD=VALUE, got `{v}`"))?;
                a.localiser.push((field.to_owned(), x.parse()?));
            }
            other => return Err(format!("unknown argument `{other}`").into()),
        }
    }
    if a.tasks.is_empty() {
        return Err("give at least one --task".into());
    }
    if a.anatomies.is_empty() {
        a.anatomies.push("patient-01".into());
    }
    Ok(a)
}

fn load(anatomy: &str) -> Result<VesselTree, Box<dyn std::error::Error>> {
    let path = if anatomy.ends_with(".json") {
        anatomy.to_owned()
    } else {
        format!("assets/vessels/{anatomy}.json")
    };
    Ok(VesselTree::load(&path).map_err(|e| format!("{path}: {e}"))?)
}

#[derive(Default)]
struct Tally {
    steps: u64,
    agree: u64,
    /// Disagreeing steps with the 3-D tip inside the localised node's lumen.
    inside_loc: u64,
    /// Steps that agree under the strict criterion (the vessel named holds the 3-D tip to
    /// 0.5 mm instead of the environment's 2 mm).
    holds: u64,
    confusions: BTreeMap<(String, String), u64>,
    /// Steps with the 3-D truth in a vessel off the planned route, and how many of them agree.
    off_route: u64,
    off_route_agree: u64,
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args = parse()?;
    let mut options = EnvOptions::evaluation();
    options.mode = Mode::Hm;
    options.randomisation.tracking_noise_mm = args.noise_mm;
    let mut config = serde_json::to_value(options.localiser)?;
    for (field, x) in &args.localiser {
        config[field] = serde_json::json!(x);
    }
    options.localiser = serde_json::from_value(config)?;
    options.mouth_search = args.mouth_search;
    if args.compliant {
        options.devices.wall = rod_sim::WallModel::arterial();
    }
    // `--dump FILE`: the graph (projected with the C-arm) and every step's tracked points,
    // truth and localisation, one record a line, for replaying localisers offline.
    let mut dump = match &args.dump {
        Some(path) => Some(std::io::BufWriter::new(std::fs::File::create(path)?)),
        None => None,
    };
    let (mut near, mut stack) = (Vec::new(), Vec::new());
    for &task in &args.tasks {
        let mut tally = Tally::default();
        for anatomy in &args.anatomies {
            let mut env = NavEnv::new(load(anatomy)?, options.clone())?;
            if let Some(w) = dump.as_mut() {
                let g = env.graph().clone();
                for (id, n) in g.nodes().iter().enumerate() {
                    let p = &n.point_mm;
                    let [u, v] = options.carm.project(rod_sim::V3::new(p.x, p.y, p.z));
                    writeln!(
                        w,
                        "G {anatomy} {id} {} {} {} {} {u} {v} {} {} {}",
                        g.branch_name(n.branch),
                        n.arc_mm,
                        n.radius_mm,
                        g.proximal(id).map_or(-1, |p| p as i64),
                        p.x,
                        p.y,
                        p.z
                    )?;
                }
            }
            for i in 0..args.episodes {
                let seed = args.seed + i;
                let mut expert = Expert::new(options.expert);
                env.reset(task, seed)?;
                let g = env.graph().clone();
                let vessels = tsm::Localiser::vessels(&g);
                let mut route = vec![false; vessels.len()];
                let mut n = env.final_target().map(|t| t.node);
                while let Some(m) = n {
                    route[vessels[m]] = true;
                    n = g.proximal(m);
                }
                if let Some(w) = dump.as_mut() {
                    let first = env.decision().ok_or("no decision")?.tip_node;
                    writeln!(w, "E {anatomy} {seed} {} {first}", task.name())?;
                }
                loop {
                    let a = env.act_expert(&mut expert)?;
                    let out = env.step(&a)?;
                    let sim = env.simulator().ok_or("no simulator")?;
                    let tip = sim.tip_position(DeviceId::Guidewire);
                    let tip = nalgebra::Point3::new(tip.x, tip.y, tip.z);
                    let (t, l) = (out.info.truth_node, out.info.decision.tip_node);
                    if let Some(w) = dump.as_mut() {
                        let k = out.info.tracked;
                        writeln!(
                            w,
                            "S {} {} {} {} {} {} {} {t} {} {} {} {l}",
                            out.info.step,
                            k[0][0],
                            k[0][1],
                            k[1][0],
                            k[1][1],
                            k[2][0],
                            k[2][1],
                            tip.x,
                            tip.y,
                            tip.z
                        )?;
                    }
                    let rel = |n| (g.node(n).point_mm - tip).norm() / g.node(n).radius_mm;
                    let name = |n| g.branch_name(g.node(n).branch).to_owned();
                    tally.steps += 1;
                    g.within(l, g.node(l).radius_mm.max(5.0), &mut near, &mut stack);
                    let held = near.iter().any(|&(n, _)| {
                        (g.node(n).point_mm - tip).norm() <= g.node(n).radius_mm + 0.5
                    });
                    if g.distance_mm(t, l) <= g.node(t).radius_mm.max(5.0) || held {
                        tally.holds += 1;
                    }
                    if !route[vessels[t]] {
                        tally.off_route += 1;
                        tally.off_route_agree += u64::from(out.info.localisation_agrees);
                    }
                    if out.info.localisation_agrees {
                        tally.agree += 1;
                    } else {
                        if rel(l) <= 1.0 {
                            tally.inside_loc += 1;
                        }
                        *tally.confusions.entry((name(t), name(l))).or_default() += 1;
                    }
                    if args.steps {
                        println!(
                            "{anatomy} {seed} {:4} truth={}:{:.1} (d/r {:.2}) loc={}:{:.1} (d/r {:.2}) dist={:.1} {}",
                            out.info.step,
                            name(t),
                            g.node(t).arc_mm,
                            rel(t),
                            name(l),
                            g.node(l).arc_mm,
                            rel(l),
                            g.distance_mm(t, l),
                            if out.info.localisation_agrees {
                                "ok"
                            } else {
                                "MISS"
                            },
                        );
                    }
                    if out.terminated || out.truncated {
                        break;
                    }
                }
            }
        }
        let miss = tally.steps - tally.agree;
        println!(
            "{} noise {} mm: agreement {:.4} ({} of {} steps); {} misses, {} of them with the tip inside the localised node's lumen; strict agreement (the named vessel holds the tip to 0.5 mm): {:.4}",
            task.name(),
            args.noise_mm,
            tally.agree as f64 / tally.steps.max(1) as f64,
            tally.agree,
            tally.steps,
            miss,
            tally.inside_loc,
            tally.holds as f64 / tally.steps.max(1) as f64,
        );
        println!(
            "  off the planned route: {} steps, agreement {:.4}",
            tally.off_route,
            tally.off_route_agree as f64 / tally.off_route.max(1) as f64
        );
        let mut pairs: Vec<_> = tally.confusions.into_iter().collect();
        pairs.sort_by(|a, b| b.1.cmp(&a.1).then(a.0.cmp(&b.0)));
        for ((t, l), n) in pairs.iter().take(8) {
            println!("  truth {t} -> loc {l}: {n}");
        }
    }
    Ok(())
}
