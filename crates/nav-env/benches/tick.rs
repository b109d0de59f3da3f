//! Latency of one control tick of the robot loop, policy included: a tracked frame in, the
//! framed G-code line out (`control::Controller::tick`, then `gcode::MotionPlanner::plan` and
//! `gcode::protocol::frame_numbered`). p50 / p99 / max over >= 10,000 ticks; criterion reports
//! means, a real-time loop cares about the tail, so this harness times each tick.
//!
//!     cargo bench -p nav-env --bench tick            # table
//!     cargo bench -p nav-env --bench tick -- --json  # one JSON object
//!
//! The frames are the environment's own tracked points of A12R episodes on patient-01 (seeds
//! 0, 1, ...) whose devices follow the controller's filtered commands (the shipped HM-MARL-1
//! agents), so the ticks cross the localiser's searches, the TSM's hand-over and the safety
//! filter's solves as a run does. Only the tick and the G-code are timed, not the simulator.

use std::hint::black_box;
use std::path::Path;
use std::time::Instant;

use control::{
    ActionScale, Autonomy, Calibration, Command, CommandStage, Controller, PolicyAgent, Route,
    SafetyFilter, SafetyLimits, TickInput, TrackedFrame, TrackerGate,
};
use gcode::{MotionPlanner, RobotModel, StepCommand};
use nav_env::{EnvOptions, Mode, NavEnv, Task};
use rod_sim::DeviceId;
use tsm::Agent;
use vessel_tree::generator::{find_preset, generate_preset};

const TICKS: usize = 10_000;
const MS: u64 = 1_000_000;
const PERIOD_NS: u64 = 133 * MS + MS / 3;
const DT: f64 = 1.0 / 7.5;

fn percentile(sorted: &[f64], p: f64) -> f64 {
    let k = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    sorted[k]
}

fn main() {
    let json = std::env::args().any(|a| a == "--json");
    let root = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");
    let policies = format!("{root}/assets/policies/hm-marl-1");
    let robot = RobotModel::load(Path::new(&format!("{root}/assets/robot/study-robot.toml")))
        .expect("robot model");
    let tree = generate_preset(&find_preset("patient-01").unwrap()).unwrap();
    let mut options = EnvOptions::evaluation();
    options.mode = Mode::Hm;
    let mut env = NavEnv::new(tree, options).expect("environment");
    let task = Task::A12R;
    let p = env.options().sim;
    let scale = ActionScale::for_robot(p.max_translation_mm_s, p.max_rotation_deg_s, &robot);
    let sim_scale = ActionScale::simulator(p.max_translation_mm_s, p.max_rotation_deg_s);
    let limits = SafetyLimits::from_robot(&robot, scale.full_scale, [1500.0, 900.0]);

    let mut times = Vec::with_capacity(TICKS + 500);
    let mut bytes = 0usize;
    let (mut episodes, mut moves) = (0u64, 0u64);
    while times.len() < TICKS {
        env.reset(task, episodes).expect("reset");
        let agents = nav_env::eval::agents_for(Mode::Hm, task, |name| {
            PolicyAgent::load(Path::new(&policies), name).map(|a| Box::new(a) as Box<dyn Agent>)
        })
        .expect("policy");
        let route = Route {
            name: task.name().to_owned(),
            perception: env.perception().unwrap().clone(),
            agents,
            start: env.start_node(),
        };
        let stage = CommandStage::new(scale, SafetyFilter::new(limits).unwrap(), 10.0).unwrap();
        let mut c = Controller::new(
            Calibration::identity(),
            TrackerGate::new(200 * MS, 2),
            vec![route],
            stage,
            Autonomy::new(None),
        );
        let mut planner = MotionPlanner::new(robot.clone());
        // The board where the devices start (as the rehearsal places it).
        let sim = env.simulator().unwrap();
        let start_units = [
            sim.insertion_mm(DeviceId::Guidewire),
            sim.rotation_deg(DeviceId::Guidewire),
            sim.insertion_mm(DeviceId::Catheter),
            sim.rotation_deg(DeviceId::Catheter),
        ];
        let steps =
            std::array::from_fn(|i| (start_units[i] * robot.axes[i].steps_per_unit).round() as i64);
        planner.set_position_steps(steps, start_units);
        let mut line = 1u32;
        for k in 0u64.. {
            let now = k * PERIOD_NS + MS;
            let frame = TrackedFrame {
                capture_time_ns: k * PERIOD_NS,
                sequence: k,
                new_publisher: k == 0,
                valid: true,
                points_px: env.info().unwrap().tracked,
            };
            let commands: &[Command] = if k == 0 {
                &[Command::Select(0), Command::Start]
            } else {
                &[]
            };
            let t0 = Instant::now();
            let out = c.tick(&TickInput {
                now_ns: now,
                frame: Some(&frame),
                commands,
                position: planner.position_units(),
                dt_s: DT,
            });
            let planned = planner.plan(&StepCommand {
                velocity: out.command.speeds,
                duration_s: DT,
                settle: false,
            });
            let framed = match &planned {
                Ok(m) => {
                    m.g1.as_deref()
                        .map(|g| gcode::protocol::frame_numbered(line, g))
                }
                Err(_) => None,
            };
            times.push(t0.elapsed().as_secs_f64() * 1e6);
            if let Some(f) = black_box(framed) {
                bytes += f.len();
                line += 1;
                moves += 1;
            }
            if out.action.is_none() {
                break;
            }
            // The devices follow the command (the firmware's part, untimed here).
            let v = out.command.speeds;
            let action = std::array::from_fn(|i| (v[i] / sim_scale.full_scale[i]) as f32);
            let step = env.step(&action).expect("step");
            if step.terminated || step.truncated {
                break;
            }
        }
        episodes += 1;
    }
    times.sort_by(f64::total_cmp);
    let (p50, p99, max) = (
        percentile(&times, 50.0),
        percentile(&times, 99.0),
        *times.last().unwrap(),
    );
    let mean = times.iter().sum::<f64>() / times.len() as f64;
    if json {
        println!(
            "{{\"bench\":\"tick\",\"task\":\"A12R\",\"anatomy\":\"patient-01\",\"ticks\":{},\"episodes\":{episodes},\"g1_lines\":{moves},\"gcode_bytes\":{bytes},\"p50_us\":{p50:.2},\"p99_us\":{p99:.2},\"max_us\":{max:.2},\"mean_us\":{mean:.2}}}",
            times.len()
        );
    } else {
        println!(
            "control tick, frame in -> G-code line out (A12R, patient-01, HM-MARL-1, {} ticks over {episodes} episodes, {moves} G1 lines)",
            times.len()
        );
        println!("  p50 {p50:8.2} us   p99 {p99:8.2} us   max {max:8.2} us   mean {mean:8.2} us");
    }
}
