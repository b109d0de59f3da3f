//! Can any short action sequence put the wire into a bovine LCCA from the states the expert
//! reaches in the brachiocephalic trunk? Behind the nav-env README's "Searching for a way into
//! a bovine LCCA" (issue 19, item 1): the expert runs A12L (HM mode, evaluation options,
//! episode seed 0); every 60 steps from step FIRST on, while its wire tip is in the trunk (the
//! vessel tree's best containing segment is on `bct`), up to six such states are searched: each
//! candidate sequence runs on a clone of the simulator, and a candidate *engages* when the wire
//! tip reaches more than 20 mm along the LCCA (its first ~10 mm lie in the trunk's lumen).
//!
//! `cargo run --release -p nav-env --example lookahead_probe -- ANATOMY.json MODE [FIRST]`
//!
//! MODE: `random` (100 sequences of six 20-step segments, each segment's action uniform: wire
//! translation and rotation in [-1, 1], catheter translation in [-0.6, 0.6]); `structured` (288
//! sequences: catheter -0.6 / 0 / 0.4 for 20 steps, wire pulled back at 0.3 for 0 / 15 / 30
//! steps, 0-15 x 3 steps of full-speed wire rotation, then a push at 0.3 for 60 steps or at 1.0
//! for 20); `fine` (288: pulled back 0 or 15 steps, the tip turned by 0-352.5 deg in 7.5 deg
//! steps, pushed 100 mm at 0.3, 0.6 or 1.0). FIRST: the first step searched (default 240).

use nalgebra::Point3;
use nav_env::{EnvOptions, Expert, Mode, NavEnv, Task, simulator_action};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{DeviceId, Simulator, TubeNetwork};
use vessel_tree::{BranchId, VesselTree};

/// One candidate: (action, number of control steps) in order.
type Plan = Vec<([f32; 4], usize)>;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (anatomy, mode) = match (args.first(), args.get(1)) {
        (Some(a), Some(m)) => (a.as_str(), m.as_str()),
        _ => {
            return Err(
                "usage: lookahead_probe ANATOMY.json random|structured|fine [FIRST]".into(),
            );
        }
    };
    let first: u32 = match args.get(2) {
        Some(v) => v.parse().map_err(|_| format!("FIRST={v} is not a step"))?,
        None => 240,
    };
    let tree = VesselTree::load(anatomy)?;
    let lcca = tree.branch_id("lcca").ok_or("no branch called lcca")?;
    let bct = tree.branch_id("bct").ok_or("no branch called bct")?;
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    if !["random", "structured", "fine"].contains(&mode) {
        return Err(format!("MODE={mode}: want random, structured or fine").into());
    }
    let mut options = EnvOptions::evaluation();
    options.mode = Mode::Hm;
    let mut env = NavEnv::new(tree.clone(), options.clone())?;
    let mut expert = Expert::new(options.expert);
    env.reset(Task::A12L, 0)?;
    let (mut searched, mut tried, mut engaged) = (0, 0, 0);
    for step in 0..options.limits.max_steps {
        let a = env.act_expert(&mut expert)?;
        env.step(&a)?;
        let sim = env.simulator().ok_or("no episode")?;
        let tip = locate(&tree, sim);
        if step < first || step % 60 != 0 || tip.0 != bct {
            continue;
        }
        let candidates = candidates(mode, &mut rng);
        let mut best = f64::NEG_INFINITY;
        let mut hits = 0;
        for plan in &candidates {
            let reach = lcca_reach(&tree, sim, plan, lcca)?;
            best = best.max(reach);
            if reach > 20.0 {
                hits += 1;
                println!("  engaged: {plan:?} -> lcca {reach:.1} mm");
            }
        }
        println!(
            "step {step}: tip bct {:.1} mm, wire rotation {:.0} deg: {hits} of {} engaged, \
             deepest lcca point {}",
            tip.1,
            sim.rotation_deg(DeviceId::Guidewire),
            candidates.len(),
            if best.is_finite() {
                format!("{best:.1} mm")
            } else {
                "none (never in the lcca)".into()
            }
        );
        searched += 1;
        tried += candidates.len();
        engaged += hits;
        if searched == 6 {
            break;
        }
    }
    println!("{mode}: {engaged} of {tried} candidates from {searched} states engaged the LCCA");
    Ok(())
}

/// The branch and arc length (mm) of the segment that best contains the wire tip.
fn locate(tree: &VesselTree, sim: &Simulator<TubeNetwork>) -> (BranchId, f64) {
    let t = sim.tip_position(DeviceId::Guidewire);
    let hit = tree.best_containing(&Point3::new(t.x, t.y, t.z));
    (hit.segment.branch, hit.arclength_mm)
}

/// The deepest point along `lcca` (mm) the wire tip reaches while `plan` runs on a clone of
/// `sim` (negative infinity if it never enters it).
fn lcca_reach(
    tree: &VesselTree,
    sim: &Simulator<TubeNetwork>,
    plan: &Plan,
    lcca: BranchId,
) -> Result<f64, String> {
    let mut s = sim.clone();
    let mut reach = f64::NEG_INFINITY;
    for (a, steps) in plan {
        let act = simulator_action(s.params(), a).ok_or(format!("action {a:?} not finite"))?;
        for _ in 0..*steps {
            s.step(&act);
            let (branch, arc) = locate(tree, &s);
            if branch == lcca {
                reach = reach.max(arc);
            }
        }
    }
    Ok(reach)
}

/// The candidate sequences of `mode` (see the module comment).
fn candidates(mode: &str, rng: &mut ChaCha8Rng) -> Vec<Plan> {
    match mode {
        "random" => (0..100)
            .map(|_| {
                (0..6)
                    .map(|_| {
                        let a = [
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-1.0..1.0),
                            rng.random_range(-0.6..0.6),
                            0.0,
                        ];
                        (a, 20)
                    })
                    .collect()
            })
            .collect(),
        "structured" => (0..288)
            .map(|k| {
                let cath = [-0.6f32, 0.0, 0.4][k % 3];
                let retract = [0usize, 15, 30][(k / 3) % 3];
                let turns = (k / 9) % 16;
                let fast = (k / 144) % 2 == 1;
                vec![
                    ([0.0, 0.0, cath, 0.0], 20),
                    ([-0.3, 0.0, 0.0, 0.0], retract),
                    ([0.0, 1.0, 0.0, 0.0], turns * 3),
                    if fast {
                        ([1.0, 0.0, 0.0, 0.0], 20)
                    } else {
                        ([0.3, 0.0, 0.0, 0.0], 60)
                    },
                ]
            })
            .collect(),
        "fine" => {
            (0..288)
                .map(|k| {
                    let phi = (k % 48) as f64 * 7.5;
                    let v = [0.3f32, 0.6, 1.0][(k / 48) % 3];
                    let retract = [0usize, 15][(k / 144) % 2];
                    // Full rotation speed is 24 deg a step: turn in whole steps of equal speed.
                    let rs = (phi / 24.0).ceil().max(1.0) as usize;
                    let ra = (phi / (24.0 * rs as f64)) as f32;
                    let push = (100.0 / (40.0 * f64::from(v) / 7.5)).round() as usize;
                    vec![
                        ([-0.3, 0.0, 0.0, 0.0], retract),
                        ([0.0, ra, 0.0, 0.0], rs),
                        ([v, 0.0, 0.0, 0.0], push),
                    ]
                })
                .collect()
        }
        _ => Vec::new(),
    }
}
