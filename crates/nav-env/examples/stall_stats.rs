//! How far the guidewire's drive advances without its tracked tip moving, per episode (sets
//! `control::StallConfig`'s defaults; control README, "Stall guard"):
//!
//! ```sh
//! cargo run --release -p nav-env --example stall_stats -- AGENTS [--task T]... \
//!     [--anatomy NAME]... [--episodes N] [--compliant] [--slip] [--motion MM]
//! ```
//!
//! `AGENTS` is `expert` or a directory of HM policies. Per episode it prints the task, anatomy,
//! seed, end, and the largest commanded wire advance (mm) during which the tracked tip moved
//! less than `--motion` (2 mm) in the image, the environment's tracked points as the robot
//! loop's tracker would give them.

use control::{PolicyAgent, StallConfig, StallGuard};
use nav_env::{EnvOptions, Expert, Mode, NavEnv, Task, eval::agents_for};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let agents = args.first().ok_or("usage: stall_stats AGENTS ...")?.clone();
    let values = |flag: &str| -> Vec<String> {
        args.windows(2)
            .filter(|w| w[0] == flag)
            .map(|w| w[1].clone())
            .collect()
    };
    let mut tasks: Vec<Task> = values("--task")
        .iter()
        .map(|n| Task::all().into_iter().find(|t| t.name() == n))
        .collect::<Option<_>>()
        .ok_or("unknown task")?;
    if tasks.is_empty() {
        tasks = Task::all()
            .into_iter()
            .filter(|t| t.stages().len() > 1)
            .collect();
    }
    let mut anatomies = values("--anatomy");
    if anatomies.is_empty() {
        anatomies.push("patient-01".into());
    }
    let episodes: u64 = values("--episodes").first().map_or(Ok(10), |s| s.parse())?;
    let motion: f64 = values("--motion").first().map_or(Ok(2.0), |s| s.parse())?;
    // `--clamp MM`: the loop's guard in the environment (`EnvOptions::stall_guard`): once the
    // wire has advanced MM without tip motion, both translations' advance is held at 0 until
    // the tip moves or the wire goes back.
    let clamp: Option<f64> = values("--clamp").first().map(|s| s.parse()).transpose()?;
    let has = |flag: &str| args.iter().any(|a| a == flag);
    let mut options =
        EnvOptions::evaluation().with_walls_and_slip(has("--compliant"), has("--slip"));
    options.mode = Mode::Hm;
    options.stall_guard = clamp.map(|advance_mm| StallConfig {
        advance_mm,
        min_tip_motion_mm: motion,
    });
    let speed = options.sim.max_translation_mm_s;
    let dt = options.sim.control_dt_s;
    for anatomy in &anatomies {
        let path = format!("assets/vessels/{anatomy}.json");
        let tree = if std::path::Path::new(&path).exists() {
            vessel_tree::VesselTree::load(&path)?
        } else {
            vessel_tree::VesselTree::load(anatomy)?
        };
        let mut env = NavEnv::new(tree, options.clone())?;
        for &task in &tasks {
            let mut expert = Expert::new(options.expert);
            let dir = std::path::PathBuf::from(&agents);
            let mut h = if agents == "expert" {
                None
            } else {
                Some(agents_for(Mode::Hm, task, |name| {
                    PolicyAgent::load(&dir, name).map(|a| Box::new(a) as Box<dyn tsm::Agent>)
                })?)
            };
            for seed in 0..episodes {
                let mut obs = env.reset(task, seed)?;
                expert.reset();
                if let Some(h) = h.as_mut() {
                    h.reset_all();
                }
                let mut guard = StallGuard::new(StallConfig {
                    advance_mm: 1e9,
                    min_tip_motion_mm: motion,
                })?;
                let mut clamped = 0u32;
                let mut axis = 0.0f64;
                let mut worst_failing_step = 0u32;
                let (end, steps) = loop {
                    let a = match h.as_mut() {
                        None => env.act_expert(&mut expert)?,
                        Some(h) => {
                            let d = env.decision().ok_or("no decision")?.clone();
                            let mut a = [0.0f32; 4];
                            if h.act(&d, &obs, &mut a).is_err() {
                                a = [f32::NAN; 4];
                            }
                            a
                        }
                    };
                    let before = guard.advance_without_motion_mm();
                    let out = env.step(&a)?;
                    obs = out.observation;
                    clamped += u32::from(out.info.stall_held);
                    // The axis moves as commanded (a slipping drive still turns), by what the
                    // guard let through.
                    let wire = f64::from(a[0]).clamp(-1.0, 1.0);
                    let wire = if out.info.stall_held {
                        wire.min(0.0)
                    } else {
                        wire
                    };
                    axis += wire * speed * dt;
                    guard.observe(axis, out.info.tracked[0]);
                    if guard.advance_without_motion_mm() > before {
                        worst_failing_step = out.info.step;
                    }
                    if out.terminated || out.truncated {
                        break (
                            if out.info.success {
                                "success"
                            } else {
                                "failure"
                            },
                            out.info.step,
                        );
                    }
                };
                println!(
                    "{} {anatomy} {seed} {end} {steps} {:.1} (at step {worst_failing_step}) clamped {clamped}",
                    task.name(),
                    guard.advance_without_motion_mm()
                );
            }
        }
    }
    Ok(())
}
