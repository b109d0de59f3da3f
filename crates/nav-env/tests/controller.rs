//! `control::Controller`, the robot loop's tick, against the navigation environment: fed the
//! environment's tracked frames it builds the same observations and takes the same TSM
//! decisions and agent actions, bit for bit (one pipeline for simulation and robot); and its
//! safe states on a real route: a NaN action, a silent tracker, a missing frame, pause and
//! resume, abort, a calibrated tracker frame.

use std::path::Path;

use control::{
    ActionScale, Autonomy, Calibration, Command, CommandStage, Commanded, Controller, Ending,
    Event, Fault, HoldCause, HoldReason, PolicyAgent, Route, SafetyFilter, SafetyLimits, State,
    TickInput, TickOutput, TrackedFrame, TrackerGate,
};
use nalgebra::Matrix3;
use nav_env::{CArmProjection, EnvOptions, Mode, NavEnv, SubTask, Task};
use tsm::{Agent, AgentError, Hierarchy};
use vessel_tree::generator::{find_preset, generate_preset};

const POLICIES: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../assets/policies/hm-marl-1"
);
const ROBOT: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../assets/robot/study-robot.toml"
);
const MS: u64 = 1_000_000;
/// 7.5 Hz, the study's frame rate.
const PERIOD_NS: u64 = 133 * MS + MS / 3;
const DT: f64 = 1.0 / 7.5;
/// Mid-stroke axis positions (mm, deg): no soft limit or gap near.
const POSITION: [f64; 4] = [300.0, 0.0, 300.0, 0.0];

/// The shipped HM-MARL-1 agents of `task`, indexed by sub-task.
fn agents(task: Task) -> Hierarchy<Box<dyn Agent>> {
    nav_env::eval::agents_for(Mode::Hm, task, |name| {
        PolicyAgent::load(Path::new(POLICIES), name).map(|a| Box::new(a) as Box<dyn Agent>)
    })
    .unwrap()
}

fn env() -> NavEnv {
    let tree = generate_preset(&find_preset("patient-01").unwrap()).unwrap();
    let mut options = EnvOptions::evaluation();
    options.mode = Mode::Hm;
    NavEnv::new(tree, options).unwrap()
}

fn stage(env: &NavEnv) -> CommandStage {
    let text = std::fs::read_to_string(ROBOT).unwrap();
    let robot = gcode::RobotModel::parse(&text, "study-robot.toml").unwrap();
    let p = env.options().sim;
    let scale = ActionScale::for_robot(p.max_translation_mm_s, p.max_rotation_deg_s, &robot);
    let limits = SafetyLimits::from_robot(&robot, scale.full_scale, [1500.0, 900.0]);
    CommandStage::new(scale, SafetyFilter::new(limits).unwrap(), 10.0).unwrap()
}

/// A controller for the environment's running episode, selected and started.
fn controller<A: Agent>(
    env: &NavEnv,
    agents: Hierarchy<A>,
    calibration: Calibration,
) -> Controller<CArmProjection, A> {
    let route = Route {
        name: env.episode_task().unwrap().name().to_owned(),
        perception: env.perception().unwrap().clone(),
        agents,
        start: env.start_node(),
    };
    let mut c = Controller::new(
        calibration,
        TrackerGate::new(200 * MS, 2),
        vec![route],
        stage(env),
        Autonomy::new(None),
    );
    let out = c.tick(&input(0, None, &[Command::Select(0), Command::Start]));
    assert_eq!(out.state, State::Running(0));
    assert_eq!(
        out.command.commanded,
        Commanded::Hold(HoldCause::Tracker(HoldReason::NoFrame))
    );
    c
}

fn input<'a>(
    now_ns: u64,
    frame: Option<&'a TrackedFrame>,
    commands: &'a [Command],
) -> TickInput<'a> {
    TickInput {
        now_ns,
        frame,
        commands,
        position: POSITION,
        dt_s: DT,
    }
}

fn frame(k: u64, points: [[f64; 2]; 3]) -> TrackedFrame {
    TrackedFrame {
        capture_time_ns: k * PERIOD_NS,
        sequence: k,
        new_publisher: k == 0,
        valid: true,
        points_px: points,
    }
}

/// One frame of the environment's tracked points at step `k`, ticked 1 ms after capture.
fn tick<A: Agent>(c: &mut Controller<CArmProjection, A>, env: &NavEnv, k: u64) -> TickOutput {
    let f = frame(k, env.info().unwrap().tracked);
    c.tick(&input(k * PERIOD_NS + MS, Some(&f), &[]))
}

#[test]
fn fed_the_environments_frames_the_controller_acts_as_the_environment_does() {
    let mut env = env();
    for (task, seed) in [(Task::A12R, 0), (Task::A12L, 3)] {
        env.reset(task, seed).unwrap();
        let mut reference = agents(task);
        reference.reset_all();
        let mut c = controller(&env, agents(task), Calibration::identity());
        let mut switches = 0;
        for k in 0.. {
            let out = tick(&mut c, &env, k);
            if out.state == State::Done(Ending::Reached) {
                // The controller stopped the devices before the 3-D judge saw success: the
                // tip must be at the target sphere's edge (within its radius along the path).
                let info = env.info().unwrap();
                let radius = env.final_target().unwrap().radius_mm;
                assert!(
                    info.remaining_path_mm <= radius + 1.0,
                    "{task}: reached by the controller {} mm of path away",
                    info.remaining_path_mm
                );
                break;
            }
            let p = out.perceived.expect("the agent runs on every new frame");
            assert_eq!(
                &p.observation,
                env.observation().unwrap(),
                "{task} step {k}"
            );
            assert_eq!(
                &p.decision,
                &env.info().unwrap().decision,
                "{task} step {k}"
            );
            switches += usize::from(p.decision.switch.is_some() && k > 0);
            let mut want = [0.0; 4];
            reference
                .act(&p.decision, env.observation().unwrap(), &mut want)
                .unwrap();
            let got = out.action.unwrap();
            assert_eq!(
                got.map(f32::to_bits),
                want.map(f32::to_bits),
                "{task} step {k}"
            );
            assert!(
                matches!(out.command.commanded, Commanded::Agent(_)),
                "{:?}",
                out.command
            );
            let step = env.step(&got).unwrap();
            if step.terminated || step.truncated {
                assert!(
                    step.info.success,
                    "{task} seed {seed}: the shipped agents solve it"
                );
                // One more frame: the controller either sees the tip at the target and stops, or
                // (the judge counts the sphere's near edge, the controller the node) drives on.
                let out = tick(&mut c, &env, k + 1);
                if out.state == State::Done(Ending::Reached) {
                    assert_eq!(out.command.speeds, [0.0; 4]);
                } else {
                    assert_eq!(out.state, State::Running(0), "{task}");
                }
                break;
            }
            assert!(k < 1500, "{task}: no end");
        }
        assert!(
            switches >= 1,
            "{task}: the hand-over A1 -> A2 happened in the controller"
        );
    }
}

/// An agent that turns to NaN at its `nan_at`-th action.
struct Breaks {
    inner: Box<dyn Agent>,
    calls: u32,
    nan_at: u32,
}

impl Agent for Breaks {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError> {
        self.calls += 1;
        self.inner.act(obs, action)?;
        if self.calls == self.nan_at {
            action[1] = f32::NAN;
        }
        Ok(())
    }
}

#[test]
fn a_nan_action_holds_that_tick_faults_and_quick_stops_the_next() {
    let mut env = env();
    let task = Task::Sub(SubTask::A1);
    env.reset(task, 1).unwrap();
    let broken = Hierarchy::new(
        agents(task)
            .into_agents()
            .into_iter()
            .map(|inner| Breaks {
                inner,
                calls: 0,
                nan_at: 4,
            })
            .collect(),
    );
    let mut c = controller(&env, broken, Calibration::identity());
    for k in 0..3 {
        let out = tick(&mut c, &env, k);
        env.step(&out.action.unwrap()).unwrap();
    }
    let out = tick(&mut c, &env, 3);
    assert!(out.action.unwrap()[1].is_nan());
    assert!(matches!(
        out.command.commanded,
        Commanded::Hold(HoldCause::BadAction(_))
    ));
    assert_eq!(out.command.speeds, [0.0; 4]);
    assert_eq!(out.state, State::Faulted(Fault::BadAction));
    assert!(out.error.is_some());
    // Faults latch: the next frame quick-stops, and a start is refused.
    env.step(&[0.0; 4]).unwrap();
    let f = frame(4, env.info().unwrap().tracked);
    let out = c.tick(&input(4 * PERIOD_NS + MS, Some(&f), &[Command::Start]));
    assert!(out.command.quick_stop());
    assert!(out.perceived.is_none(), "a faulted run perceives nothing");
    assert_eq!(out.rejected.len(), 1);
    assert_eq!(out.state, State::Faulted(Fault::BadAction));
}

#[test]
fn missing_stale_and_restored_frames_hold_without_fault() {
    let mut env = env();
    let task = Task::Sub(SubTask::A1);
    env.reset(task, 2).unwrap();
    let mut c = controller(&env, agents(task), Calibration::identity());
    let out = tick(&mut c, &env, 0);
    env.step(&out.action.unwrap()).unwrap();
    // A tick with no new frame: the agent acted on this frame already.
    let out = c.tick(&input(PERIOD_NS / 2, None, &[]));
    assert_eq!(out.command.commanded, Commanded::Hold(HoldCause::NoAction));
    assert!(out.perceived.is_none());
    // The tracker goes silent: past 200 ms the gate holds.
    let out = c.tick(&input(201 * MS, None, &[]));
    assert!(matches!(
        out.command.commanded,
        Commanded::Hold(HoldCause::Tracker(HoldReason::Stale { .. }))
    ));
    assert_eq!(out.state, State::Running(0));
    // An invalid frame holds too and is not acted on later.
    let mut bad = frame(1, env.info().unwrap().tracked);
    bad.valid = false;
    let out = c.tick(&input(PERIOD_NS + MS, Some(&bad), &[]));
    assert_eq!(
        out.command.commanded,
        Commanded::Hold(HoldCause::Tracker(HoldReason::Invalid))
    );
    // The next good frame: the agent acts again, on it.
    let out = tick(&mut c, &env, 2);
    assert!(matches!(out.command.commanded, Commanded::Agent(_)));
    assert_eq!(
        &out.perceived.unwrap().observation[0..6],
        &env.observation().unwrap()[0..6]
    );
}

#[test]
fn pause_resume_and_abort_mid_move() {
    let mut env = env();
    let task = Task::Sub(SubTask::A1);
    env.reset(task, 3).unwrap();
    let mut c = controller(&env, agents(task), Calibration::identity());
    let out = tick(&mut c, &env, 0);
    env.step(&out.action.unwrap()).unwrap();
    let f = frame(1, env.info().unwrap().tracked);
    let out = c.tick(&input(PERIOD_NS + MS, Some(&f), &[Command::Pause]));
    assert_eq!(out.command.commanded, Commanded::Hold(HoldCause::Autonomy));
    assert!(out.perceived.is_none(), "paused: the agent does not act");
    // Resume acts on the newest frame (taken while paused), once.
    let out = c.tick(&input(PERIOD_NS + 2 * MS, None, &[Command::Resume]));
    assert!(matches!(out.command.commanded, Commanded::Agent(_)));
    let out = c.tick(&input(PERIOD_NS + 3 * MS, None, &[Command::Abort]));
    assert!(out.command.quick_stop());
    assert_eq!(out.state, State::Stopping);
    assert_eq!(c.event(Event::Stopped), State::Done(Ending::Aborted));
    // A new run of the same task: perception starts afresh (first observation repeats the
    // points as its previous ones, previous action 0).
    let f = frame(2, env.info().unwrap().tracked);
    c.tick(&input(
        2 * PERIOD_NS,
        None,
        &[Command::Select(0), Command::Start],
    ));
    let out = c.tick(&input(2 * PERIOD_NS + MS, Some(&f), &[]));
    let obs = out.perceived.unwrap().observation;
    assert_eq!(obs[0..6], obs[6..12]);
    assert_eq!(obs[14..18], [0.0; 4]);
    let out = c.tick(&input(2 * PERIOD_NS + 2 * MS, None, &[Command::Select(5)]));
    assert_eq!(out.rejected.len(), 1, "task 5 does not exist");
}

#[test]
fn a_calibrated_tracker_frame_drives_like_the_image() {
    let mut env = env();
    let task = Task::Sub(SubTask::A1);
    env.reset(task, 4).unwrap();
    // Tracker pixels: 3.2 px per mm, y down, origin at the top-left of a 1280 x 1024 frame,
    // a slight perspective term.
    let h = Matrix3::new(3.2, 0.0, 640.0, 0.0, -3.2, 512.0, 1e-5, 0.0, 1.0);
    let to_px = Calibration::from_matrix(h).unwrap();
    let cal = Calibration::from_matrix(h.try_inverse().unwrap()).unwrap();
    let mut plain = controller(&env, agents(task), Calibration::identity());
    let mut calibrated = controller(&env, agents(task), cal);
    for k in 0..20 {
        let image = env.info().unwrap().tracked;
        let px = image.map(|p| to_px.to_image(p).unwrap());
        let a = plain.tick(&input(k * PERIOD_NS + MS, Some(&frame(k, image)), &[]));
        let b = calibrated.tick(&input(k * PERIOD_NS + MS, Some(&frame(k, px)), &[]));
        for (p, q) in image.iter().zip(&b.image_points.unwrap()) {
            assert!((p[0] - q[0]).abs() < 1e-9 && (p[1] - q[1]).abs() < 1e-9);
        }
        let (x, y) = (a.action.unwrap(), b.action.unwrap());
        for i in 0..4 {
            assert!((x[i] - y[i]).abs() < 1e-4, "step {k}: {x:?} vs {y:?}");
        }
        env.step(&x).unwrap();
    }
}

/// An agent whose action the test sets.
struct Constant {
    action: std::rc::Rc<std::cell::Cell<[f32; 4]>>,
}

impl Agent for Constant {
    fn name(&self) -> &str {
        "constant"
    }
    fn reset(&mut self) {}
    fn act(&mut self, _obs: &[f32], action: &mut [f32; 4]) -> Result<(), AgentError> {
        *action = self.action.get();
        Ok(())
    }
}

#[test]
fn a_wire_pushed_while_its_tip_stands_still_is_held_by_the_stall_guard() {
    let mut env = env();
    let task = Task::Sub(SubTask::A1);
    env.reset(task, 5).unwrap();
    let action = std::rc::Rc::new(std::cell::Cell::new([0.5f32, 0.3, 0.0, 0.0]));
    let agents = Hierarchy::new(
        (0..SubTask::ALL.len())
            .map(|_| Constant {
                action: action.clone(),
            })
            .collect(),
    );
    let mut c = controller(&env, agents, Calibration::identity());
    let limit = control::StallConfig::default().advance_mm;
    // A jammed tip: every frame shows the same points while the axes follow the commands.
    let still = env.info().unwrap().tracked;
    let mut position = POSITION;
    fn run(
        c: &mut Controller<CArmProjection, Constant>,
        position: &mut [f64; 4],
        k: u64,
        points: [[f64; 2]; 3],
    ) -> TickOutput {
        let f = frame(k, points);
        let out = c.tick(&TickInput {
            now_ns: k * PERIOD_NS + MS,
            frame: Some(&f),
            commands: &[],
            position: *position,
            dt_s: DT,
        });
        for (p, v) in position.iter_mut().zip(out.command.speeds) {
            *p += v * DT;
        }
        out
    }
    let mut k = 0;
    let mut held_at = None;
    let mut rotation: Option<f64> = None;
    while k < 40 {
        let out = run(&mut c, &mut position, k, still);
        assert_eq!(
            out.state,
            State::Running(0),
            "the guard limits, it never stops the run"
        );
        let advanced = position[0] - POSITION[0];
        if let control::Stall::Stalled { advance_mm, .. } = out.stall {
            assert!(advance_mm >= limit && advance_mm < limit + 20.0 * DT + 1e-9);
            // Held: no advance, the rotation goes on as before.
            assert!(out.command.speeds[0].abs() < 1e-6, "{:?}", out.command);
            assert!((out.command.speeds[1] - rotation.unwrap()).abs() < 1e-6);
            held_at.get_or_insert(advanced);
        } else {
            assert!(out.command.speeds[0] > 0.0, "step {k}: {:?}", out.command);
            assert!(out.command.speeds[1] > 0.0);
            rotation = Some(out.command.speeds[1]);
        }
        k += 1;
    }
    let held = held_at.expect("the guard held the wire");
    assert!(held >= limit && held < limit + 20.0 * DT + 1e-9, "{held}");
    assert!(
        (position[0] - POSITION[0] - held).abs() < 1e-6,
        "no advance once held"
    );
    // Pulling back is allowed, and the push after it may take back what was pulled.
    action.set([-0.5, 0.0, 0.0, 0.0]);
    let out = run(&mut c, &mut position, k, still);
    assert!(out.command.speeds[0] < 0.0);
    action.set([0.5, 0.0, 0.0, 0.0]);
    let out = run(&mut c, &mut position, k + 1, still);
    assert!(out.command.speeds[0] > 0.0, "{:?}", out.command);
    // A tip that moves with the push is never held.
    let mut c2 = controller(
        &env,
        Hierarchy::new(
            (0..SubTask::ALL.len())
                .map(|_| Constant {
                    action: action.clone(),
                })
                .collect(),
        ),
        Calibration::identity(),
    );
    position = POSITION;
    for k in 0..60u64 {
        let mut p = still;
        for q in &mut p {
            q[1] += 2.5 * k as f64;
        }
        let out = run(&mut c2, &mut position, k, p);
        assert_eq!(out.stall, control::Stall::Moving, "step {k}");
        assert!(out.command.speeds[0] > 0.0);
    }
}
