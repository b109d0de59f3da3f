//! `hmmarl rehearse`: hardware-in-the-loop rehearsal of the navigation loop on a virtual bench.
//!
//! The bench: the anatomy (the phantom by default) in rod-sim as the patient, whose devices
//! move only as the simulated Marlin firmware (`gcode::SimMarlin`, on its own thread behind an
//! in-memory serial port) executes the G-code the loop sends; a virtual camera that projects the
//! simulated tracking points to tracker pixels through a calibration, with noise and dropped
//! frames. The loop: `control::Controller` (calibration, tracker gate, localiser, TSM,
//! observation, agent, safety filter, autonomy) and `gcode::Driver`, the code a robot run
//! uses. The judge reads the 3-D truth (the environment's episode record); the controller
//! never sees it.
//!
//! Each period (1/7.5 s, or `1/7.5 / speed` of wall time): the patient's devices follow the
//! firmware's stepper positions; the camera takes a frame; the controller ticks; the command
//! goes to the driver (`G1`, or `M410` on a quick stop).

use std::cell::Cell;
use std::path::{Path, PathBuf};
use std::rc::Rc;
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use control::{
    ActionScale, Autonomy, Calibration, Command, CommandStage, Controller, Event, Fault,
    PolicyAgent, Route, SafetyFilter, SafetyLimits, State, TickInput, TrackedFrame, TrackerGate,
};
use gcode::transport::{open_serial, spawn_memory_sim, spawn_pty_sim};
use gcode::{Axis, Driver, DriverConfig, RobotModel, SimConfig};
use tracker_ipc::transport::{OperatorPublisher, StatusSubscriber, TipPublisher};
use tracker_ipc::{CommandKind, Delivery, IpcSettings, Operator, TrackedTip, ipc};

use super::control_loop::{
    ControlLoop, IpcInputs, LoopController, REHEARSAL_SILENCE_FLOOR, Tracked, live_view,
    load_robot, output_json, parse_mode, status_json,
};
use nalgebra::Matrix3;
use nav_env::{EnvOptions, EpisodeRecord, Mode, NavEnv, SubTask, Task, metrics};
use serde_json::{Value, json};

use super::record::{self, Recorder, WARNING};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use rod_sim::DeviceId;
use tsm::{Agent, Hierarchy};

const MS: u64 = 1_000_000;

/// Set by SIGINT, SIGTERM or SIGHUP: the running episode is aborted (quick stop), what was
/// rehearsed so far is reported and written, and the program exits with an error.
static INTERRUPTED: std::sync::atomic::AtomicBool = std::sync::atomic::AtomicBool::new(false);

/// Whether SIGINT, SIGTERM or SIGHUP arrived.
pub fn interrupted() -> bool {
    INTERRUPTED.load(std::sync::atomic::Ordering::SeqCst)
}

/// Notes a termination signal (the `ctrlc` handler of `rehearse` and `run`).
pub fn interrupt() {
    INTERRUPTED.store(true, std::sync::atomic::Ordering::SeqCst);
}
/// The study's tracker frame rate.
const FRAME_HZ: f64 = 7.5;

/// Arguments of `hmmarl rehearse`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Task (a long task such as A12L, or a sub-task). The default is A12L, not the issue's
    /// A12R: the shipped agents, trained on patient-01, solve A12L on the phantom and not A12R.
    #[arg(long, default_value = "A12L")]
    pub task: String,
    /// Directory of exported policies (`<SUBTASK>.safetensors` for `--mode hm`); the default,
    /// when it is not on disk, is the copy built into the binary.
    #[arg(long, default_value = DEFAULT_AGENTS)]
    pub agents: PathBuf,
    /// How agents are organised: hm (one per sub-task, chained by the TSM) or sa.
    #[arg(long, default_value = "hm")]
    pub mode: String,
    /// Anatomy of the bench (preset name or JSON file).
    #[arg(long, default_value = "phantom")]
    pub anatomy: String,
    /// Episodes (seeds `seed`, `seed + 1`, ...); more than one prints `hmmarl eval`'s table.
    #[arg(long, default_value_t = 1)]
    pub episodes: u32,
    /// Seed of the first episode (the bench's start state and the camera's noise).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Step limit per episode (control periods).
    #[arg(long, default_value_t = 1500)]
    pub max_steps: u32,
    /// Clock speed: 1 = real time; the firmware runs at the same speed.
    #[arg(long, default_value_t = 1.0)]
    pub speed: f64,
    /// Accelerated clock (20 times real time; overrides --speed).
    #[arg(long)]
    pub fast: bool,
    /// Robot model file (default: the built-in study robot).
    #[arg(long)]
    pub robot: Option<PathBuf>,
    /// Camera noise on each tracked point, px (standard deviation).
    #[arg(long, default_value_t = 0.3)]
    pub noise_px: f64,
    /// Probability that the camera drops a frame.
    #[arg(long, default_value_t = 0.0)]
    pub drop: f64,
    /// Probability that a G-code line reaches the board with a corrupted byte (the driver
    /// must re-send it: no command lost or doubled).
    #[arg(long, default_value_t = 0.0)]
    pub corrupt: f64,
    /// Inject a fault at a control period: `KIND@STEP`, repeatable. Kinds: `camera-stall`
    /// (no frames for 5 periods), `camera-restart` (the tracker restarts: sequence from 1),
    /// `camera-invalid` (one invalid frame), `camera-frozen` (from then on every frame shows the
    /// image of that period: the stall guard must hold the wire's advance), `nan` (the agent's
    /// action is NaN), `board-silent`
    /// (the board stops answering and freezes), `board-disconnect` (the serial link drops),
    /// `pause`, `resume`, `abort`, `retract` (operator commands).
    #[arg(long = "fault", value_parser = parse_fault)]
    pub faults: Vec<(FaultKind, u64)>,
    /// The MCAP recording (default `runs/rehearse/<TASK>-seed<S>.mcap`; with several
    /// episodes `-seed<S>` is added to the name given).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Record nothing.
    #[arg(long, conflicts_with = "record")]
    pub no_record: bool,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
    /// How the bench is wired to the loop: `bench` (the board on a pty, the camera, the
    /// operator and the status over iceoryx2, as `hmmarl run` on the robot PC) or `memory`
    /// (in-process).
    #[arg(long, value_enum, default_value = "bench")]
    pub link: Link,
    /// Also write the judge's JSON report (the format of `hmmarl eval --json`) to this file.
    #[arg(long)]
    pub out: Option<PathBuf>,
}

/// A fault the rehearsal injects.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FaultKind {
    /// No frames for 5 periods.
    CameraStall,
    /// The tracker restarts (its sequence starts again).
    CameraRestart,
    /// One frame without valid points.
    CameraInvalid,
    /// The camera goes on sending fresh frames of the image of that period (a frozen image, or
    /// a tip jammed where it is): the stall guard must hold the wire's advance.
    CameraFrozen,
    /// The agent's action is NaN.
    Nan,
    /// The board stops answering (and stops reading).
    BoardSilent,
    /// The serial link drops.
    BoardDisconnect,
    /// An operator command.
    Operator(Command),
}

fn parse_fault(s: &str) -> Result<(FaultKind, u64), String> {
    let (kind, step) = s
        .split_once('@')
        .ok_or_else(|| format!("{s:?}: expected KIND@STEP, e.g. nan@40"))?;
    let step: u64 = step
        .parse()
        .map_err(|_| format!("{s:?}: the step {step:?} is not a non-negative integer"))?;
    let kind = match kind {
        "camera-stall" => FaultKind::CameraStall,
        "camera-restart" => FaultKind::CameraRestart,
        "camera-invalid" => FaultKind::CameraInvalid,
        "camera-frozen" => FaultKind::CameraFrozen,
        "nan" => FaultKind::Nan,
        "board-silent" => FaultKind::BoardSilent,
        "board-disconnect" => FaultKind::BoardDisconnect,
        "pause" => FaultKind::Operator(Command::Pause),
        "resume" => FaultKind::Operator(Command::Resume),
        "abort" => FaultKind::Operator(Command::Abort),
        "retract" => FaultKind::Operator(Command::Retract),
        k => {
            return Err(format!(
                "{s:?}: unknown fault {k:?} (camera-stall, camera-restart, camera-invalid, camera-frozen, nan, \
                 board-silent, board-disconnect, pause, resume, abort, retract)"
            ));
        }
    };
    Ok((kind, step))
}

/// An agent whose action turns NaN at the ticks in `at` (fault injection).
struct Faulty {
    inner: Box<dyn Agent>,
    nan: Rc<Cell<bool>>,
}

impl Agent for Faulty {
    fn name(&self) -> &str {
        self.inner.name()
    }
    fn reset(&mut self) {
        self.inner.reset();
    }
    fn act(&mut self, obs: &[f32], action: &mut [f32; 4]) -> Result<(), tsm::AgentError> {
        self.inner.act(obs, action)?;
        if self.nan.get() {
            action[0] = f32::NAN;
        }
        Ok(())
    }
}

/// The virtual camera's calibration: image mm -> tracker px, 3.2 px/mm, y down, the isocentre
/// at (1024, 768) px of a 2048 x 3072 frame, which holds the whole route from the femoral
/// access to the carotids (the controller is given its inverse).
pub fn camera_homography() -> Matrix3<f64> {
    Matrix3::new(3.2, 0.0, 1024.0, 0.0, -3.2, 768.0, 0.0, 0.0, 1.0)
}

/// How one rehearsal episode ended, beside the judge's record.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The judge's record (3-D truth: success, path, forces).
    pub record: EpisodeRecord,
    /// The controller's final state.
    pub state: State,
    /// Control periods run.
    pub ticks: u32,
    /// Ticks per hold cause (tracker, no action, infeasible, autonomy, bad action).
    pub holds: [u32; 5],
    /// Ticks the driver refused (queue full).
    pub queue_full: u32,
    /// Agent ticks whose wire advance the stall guard held.
    pub stall_held: u32,
    /// Controller tick latency, us: p50, p99, max.
    pub tick_us: [f64; 3],
    /// Wall time of the episode, s.
    pub wall_s: f64,
    /// The period at which the controller left `Running` (fault, end, operator), if it did.
    pub left_running_at: Option<u64>,
    /// The period at which M410 was sent, if it was.
    pub quick_stop_at: Option<u64>,
    /// How far any translation axis of the firmware moved from the quick stop to the end, mm
    /// (0 when nothing was queued any more).
    pub moved_after_stop_mm: f64,
    /// G-code lines the host queued (journal) and the board executed, after the handshake.
    pub lines_sent: usize,
    /// Numbered lines the board executed (each once: Marlin accepts only the next number).
    pub lines_executed: usize,
    /// The driver's failure, if the link failed.
    pub link_failure: Option<String>,
    /// The MCAP recording, when one was written.
    pub recording: Option<PathBuf>,
    /// Lines the board corrupted on purpose (`--corrupt`) and lines it rejected (bad checksum
    /// or line number: each one re-sent by the driver).
    pub board_corrupted_rejected: [u64; 2],
}

/// Runs `hmmarl rehearse`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let speed = if args.fast { 20.0 } else { args.speed };
    if !(speed.is_finite() && speed > 0.0 && speed <= 100.0) {
        bail!("--speed {speed}: expected a number in (0, 100]");
    }
    if args.episodes == 0 {
        bail!("--episodes must be at least 1");
    }
    if !(0.0..1.0).contains(&args.drop) {
        bail!("--drop {}: expected a probability in [0, 1)", args.drop);
    }
    if !(args.noise_px.is_finite() && args.noise_px >= 0.0) {
        bail!("--noise-px {}: expected a number >= 0", args.noise_px);
    }
    let task: Task = args.task.parse()?;
    let mode = parse_mode(&args.mode)
        .with_context(|| format!("--mode {}: expected hm or sa", args.mode))?;
    let robot = load_robot(args.robot.as_deref())?;
    let tree = super::eval::load_anatomy(&args.anatomy)?;
    let mut options = EnvOptions::evaluation();
    options.mode = mode;
    options.limits.max_steps = args.max_steps;
    let mut env = NavEnv::new(tree, options).context("building the bench's patient")?;
    ctrlc::set_handler(interrupt).context("installing the SIGINT handler")?;
    let mut outcomes = Vec::new();
    for i in 0..args.episodes {
        if interrupted() {
            break;
        }
        let seed = args.seed + u64::from(i);
        let o = episode(&args, &mut env, &robot, task, seed, speed)
            .with_context(|| format!("rehearsal of {task} on {} seed {seed}", args.anatomy))?;
        let r = &o.record;
        println!(
            "{} seed {seed}: {} (judge, 3-D truth) after {} control periods ({:.1} s wall), controller {:?}, remaining {:.0} mm; holds: tracker {}, no action {}, infeasible {}, autonomy {}; wire advance held by the stall guard {}; queue full {}; tick p50 {:.0} us p99 {:.0} us max {:.0} us",
            task.name(),
            if r.success() { "success" } else { "no success" },
            o.ticks,
            o.wall_s,
            o.state,
            r.remaining_path_mm,
            o.holds[0],
            o.holds[1],
            o.holds[2],
            o.holds[3],
            o.stall_held,
            o.queue_full,
            o.tick_us[0],
            o.tick_us[1],
            o.tick_us[2],
        );
        if let Some(k) = o.quick_stop_at {
            println!(
                "  safe state: left running at period {}, quick stop (M410) at period {k}, translations moved {:.3} mm after it{}",
                o.left_running_at.map_or("-".to_owned(), |k| k.to_string()),
                o.moved_after_stop_mm,
                o.link_failure
                    .as_deref()
                    .map_or(String::new(), |f| format!("; link: {f}")),
            );
        }
        println!(
            "  G-code: {} G1 lines sent, {} executed by the board, in order",
            o.lines_sent, o.lines_executed
        );
        outcomes.push(o);
    }
    let records: Vec<EpisodeRecord> = outcomes.iter().map(|o| o.record.clone()).collect();
    if let Some(path) = &args.out {
        let episodes: Vec<serde_json::Value> = outcomes
            .iter()
            .map(|o| {
                serde_json::json!({
                    "record": o.record,
                    "state": format!("{:?}", o.state),
                    "ticks": o.ticks,
                    "holds": {
                        "tracker": o.holds[0],
                        "no_action": o.holds[1],
                        "infeasible": o.holds[2],
                        "autonomy": o.holds[3],
                        "bad_action": o.holds[4],
                    },
                    "queue_full": o.queue_full,
                    "stall_held": o.stall_held,
                    "tick_us": {"p50": o.tick_us[0], "p99": o.tick_us[1], "max": o.tick_us[2]},
                    "wall_s": o.wall_s,
                    "left_running_at": o.left_running_at,
                    "quick_stop_at": o.quick_stop_at,
                    "moved_after_stop_mm": o.moved_after_stop_mm,
                    "g1_sent": o.lines_sent,
                    "g1_executed": o.lines_executed,
                    "link_failure": o.link_failure,
                    "board_corrupted_lines": o.board_corrupted_rejected[0],
                    "board_rejected_lines": o.board_corrupted_rejected[1],
                })
            })
            .collect();
        let json = serde_json::to_string_pretty(&serde_json::json!({
            "format": "hmmarl-rehearse/1",
            "speed": speed,
            "episodes": episodes,
            "summaries": metrics::summarise(&records),
        }))?;
        std::fs::write(path, format!("{json}\n"))
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if records.len() > 1 {
        print!("{}", metrics::markdown_table(&metrics::summarise(&records)));
    }
    let recordings: Vec<String> = outcomes
        .iter()
        .filter_map(|o| o.recording.as_ref().map(|p| p.display().to_string()))
        .collect();
    if recordings.is_empty() {
        println!("recording: none (--no-record)");
    } else {
        println!("recording: {}", recordings.join(", "));
    }
    if interrupted() {
        bail!(
            "interrupted: the running episode was aborted (quick stop); {} of {} episodes reported{}",
            records.len(),
            args.episodes,
            args.out.as_ref().map_or(String::new(), |p| format!(
                " and written to {}",
                p.display()
            ))
        );
    }
    Ok(())
}

/// The default agents' directory, and the copies of its policies built into the binary (so
/// the binary alone runs the rehearsal on a machine without the repository).
pub const DEFAULT_AGENTS: &str = "assets/policies/hm-marl-1";
const EMBEDDED_AGENTS: [(&str, &[u8]); 5] = [
    (
        "A1",
        include_bytes!("../../assets/policies/hm-marl-1/A1.safetensors"),
    ),
    (
        "A2R",
        include_bytes!("../../assets/policies/hm-marl-1/A2R.safetensors"),
    ),
    (
        "A2L",
        include_bytes!("../../assets/policies/hm-marl-1/A2L.safetensors"),
    ),
    (
        "A3R",
        include_bytes!("../../assets/policies/hm-marl-1/A3R.safetensors"),
    ),
    (
        "A3L",
        include_bytes!("../../assets/policies/hm-marl-1/A3L.safetensors"),
    ),
];

/// The built-in policies: (sub-task, safetensors bytes).
pub fn embedded_policies() -> &'static [(&'static str, &'static [u8])] {
    &EMBEDDED_AGENTS
}

/// The rehearsal camera's homography (image mm -> tracker px), row by row.
pub fn camera_homography_rows() -> [[f64; 3]; 3] {
    let h = camera_homography();
    std::array::from_fn(|r| std::array::from_fn(|c| h[(r, c)]))
}

fn embedded_agent(name: &str) -> anyhow::Result<Box<dyn Agent>> {
    let (_, bytes) = EMBEDDED_AGENTS
        .iter()
        .find(|(n, _)| *n == name)
        .with_context(|| format!("no built-in policy {name}"))?;
    let policy = policy_runtime::Policy::from_bytes(bytes)
        .with_context(|| format!("built-in policy {name}"))?;
    Ok(Box::new(
        PolicyAgent::new(name, policy).map_err(anyhow::Error::msg)?,
    ))
}

fn agents(dir: &Path, mode: Mode, task: Task) -> anyhow::Result<Hierarchy<Box<dyn Agent>>> {
    let embedded = !dir.is_dir() && dir == Path::new(DEFAULT_AGENTS) && mode == Mode::Hm;
    if !dir.is_dir() && !embedded {
        bail!("--agents {}: not a directory", dir.display());
    }
    nav_env::eval::agents_for(mode, task, |name| -> anyhow::Result<Box<dyn Agent>> {
        if embedded {
            embedded_agent(name)
        } else {
            Ok(Box::new(PolicyAgent::load(dir, name)?))
        }
    })
}

/// Axis positions of the patient's devices (mm, deg), in `Axis::ALL` order.
fn device_positions(env: &NavEnv) -> anyhow::Result<[f64; 4]> {
    let sim = env.simulator().context("no episode")?;
    Ok([
        sim.insertion_mm(DeviceId::Guidewire),
        sim.rotation_deg(DeviceId::Guidewire),
        sim.insertion_mm(DeviceId::Catheter),
        sim.rotation_deg(DeviceId::Catheter),
    ])
}

/// The firmware's stepper positions in units, `Axis::ALL` order.
fn firmware_positions(handle: &gcode::transport::SimHandle, robot: &RobotModel) -> [f64; 4] {
    handle.with(|m| {
        let steps = m.stepper_steps();
        let mut out = [0.0; 4];
        for a in Axis::ALL {
            let spec = robot.axis(a);
            if let Some(i) = m.config().axes.iter().position(|x| x.letter == spec.letter) {
                out[a.index()] = steps[i] as f64 / spec.steps_per_unit;
            }
        }
        out
    })
}

/// The controller of a rehearsal, a run and their replays: the episode's perception, the
/// agents (each wrapped so that a fault injection can turn its action NaN), the calibration
/// (tracker -> image; `None`: the virtual camera's inverse), the robot's limits, the dead-man
/// timeout.
pub fn controller_for(
    env: &NavEnv,
    robot: &RobotModel,
    agents_dir: &Path,
    task: Task,
    calibration: Option<Matrix3<f64>>,
    heartbeat_ns: Option<u64>,
) -> anyhow::Result<(LoopController, Rc<Cell<bool>>)> {
    let p = env.options().sim;
    let scale = ActionScale::for_robot(p.max_translation_mm_s, p.max_rotation_deg_s, robot);
    let lengths = [
        env.options().devices.guidewire.length_mm,
        env.options().devices.catheter.length_mm,
    ];
    let limits = SafetyLimits::from_robot(robot, scale.full_scale, lengths);
    let stage = CommandStage::new(
        scale,
        SafetyFilter::new(limits).map_err(anyhow::Error::msg)?,
        10.0,
    )
    .map_err(anyhow::Error::msg)?;
    let to_image = Calibration::from_matrix(match calibration {
        Some(h) => h,
        None => camera_homography()
            .try_inverse()
            .context("camera homography")?,
    })?;
    let nan = Rc::new(Cell::new(false));
    let agents = Hierarchy::new(
        agents(agents_dir, env.options().mode, task)?
            .into_agents()
            .into_iter()
            .map(|inner| -> Box<dyn Agent> {
                Box::new(Faulty {
                    inner,
                    nan: nan.clone(),
                })
            })
            .collect(),
    );
    let route = Route {
        name: task.name().to_owned(),
        perception: env.perception().context("no episode")?.clone(),
        agents,
        start: env.start_node(),
    };
    let controller = Controller::new(
        to_image,
        TrackerGate::new(200 * MS, 2),
        vec![route],
        stage,
        Autonomy::new(heartbeat_ns),
    );
    Ok((controller, nan))
}

/// How the bench reaches the loop: the board over a pseudo-terminal or an in-memory port, the
/// camera and the operator over iceoryx2 or handed over in-process.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum Link {
    /// As on the bench: the board on a pty opened as a serial port; camera frames, operator
    /// commands and the controller status over iceoryx2 (an isolated domain of this process).
    Bench,
    /// In-process: an in-memory serial port, frames and commands handed to the loop directly.
    Memory,
}

/// The bench's iceoryx2 side: the virtual camera and the operator publish, the loop subscribes
/// (through `control_loop::IpcInputs`, as `hmmarl run` does); an isolated domain removed at
/// the end.
struct BenchIpc {
    camera: TipPublisher<ipc::Service>,
    operator: OperatorPublisher<ipc::Service>,
    inputs: IpcInputs,
    status: StatusSubscriber<ipc::Service>,
    settings: IpcSettings,
    operator_sequence: u64,
}

impl BenchIpc {
    fn open(seed: u64) -> anyhow::Result<Self> {
        let tag = format!("{}_{seed}", std::process::id());
        // Short: iceoryx2 puts Unix sockets under the root (108-byte path limit).
        let root = std::env::temp_dir().join(format!("hmmarl-rh-{tag}"));
        let settings = IpcSettings::isolated(&format!("hmmarl_rh_{tag}_"), &root);
        let inputs = IpcInputs::open(&settings)?;
        let camera = TipPublisher::<ipc::Service>::new(&settings, &settings.tip_service)?;
        let operator =
            OperatorPublisher::<ipc::Service>::new(&settings, &settings.operator_service)?;
        let status = StatusSubscriber::<ipc::Service>::new(
            &settings,
            &settings.status_service,
            Duration::from_secs(3600),
        )?;
        Ok(Self {
            camera,
            operator,
            inputs,
            status,
            settings,
            operator_sequence: 0,
        })
    }

    fn send_operator(&mut self, c: Command) -> anyhow::Result<()> {
        let kind = match c {
            Command::Start => CommandKind::Start,
            Command::Pause => CommandKind::Pause,
            Command::Resume => CommandKind::Resume,
            Command::Retract => CommandKind::Retract,
            Command::Abort => CommandKind::Abort,
            Command::Heartbeat => CommandKind::Heartbeat,
            Command::Select(_) => bail!("the bench's operator does not select tasks"),
        };
        self.operator_sequence += 1;
        self.operator.publish(&Operator {
            sequence: self.operator_sequence,
            issue_time_ns: tracker_ipc::now_ns(),
            kind,
            override_velocity: [0.0; 4],
        })?;
        Ok(())
    }

    fn close(self) {
        let settings = self.settings.clone();
        drop(self);
        let _ = settings.remove_domain_segment();
        let _ = std::fs::remove_dir_all(&settings.root_path);
    }
}

/// The virtual camera's frame size, px (the published sample's image bounds).
const FRAME_PX: [f32; 2] = [2048.0, 3072.0];

/// The camera's sample of the tracked points (tracker px): the guidewire's points as far as
/// they lie inside the frame (a tracker cannot report what it does not see), none when
/// `invalid`.
fn camera_sample(sequence: u64, t_ns: u64, px: &[[f64; 2]; 3], invalid: bool) -> TrackedTip {
    let mut seen = Vec::new();
    if !invalid {
        for p in px {
            let q = [p[0] as f32, p[1] as f32];
            if !(q.iter().all(|v| v.is_finite())
                && (0.0..=FRAME_PX[0]).contains(&q[0])
                && (0.0..=FRAME_PX[1]).contains(&q[1]))
            {
                break;
            }
            seen.push(q);
        }
    }
    let confidence = if seen.is_empty() { 0.0 } else { 1.0 };
    TrackedTip {
        sequence,
        capture_time_ns: t_ns,
        source: tracker_ipc::Source::Simulation,
        image_size_mm: FRAME_PX,
        guidewire: tracker_ipc::DevicePoints::new(&seen, confidence).unwrap_or_default(),
        catheter: tracker_ipc::DevicePoints::default(),
    }
}

/// The loop clock's origin: the rehearsal's time stamps start here (tracker time stamps must
/// not be 0).
const CLOCK_ORIGIN_NS: u64 = 1_000_000_000;

/// The 3-D truth of a period as a Foxglove scene: the devices' centerlines (and, at the first
/// period, the vessel tree's, kept for the whole recording).
fn scene_json(env: &NavEnv, t_ns: u64, with_tree: bool) -> anyhow::Result<Value> {
    let sim = env.simulator().context("no episode")?;
    let t = Recorder::time(t_ns);
    let pose = json!({"position": {"x": 0.0, "y": 0.0, "z": 0.0},
                      "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}});
    let line = |pts: Vec<Value>, color: Value, thickness: f64| {
        json!({"type": 0, "pose": pose, "thickness": thickness, "scale_invariant": false,
               "points": pts, "color": color, "colors": [], "indices": []})
    };
    let device = |id: DeviceId, color: Value| {
        let pts = sim
            .device_nodes(id)
            .iter()
            .map(|p| json!({"x": p.x, "y": p.y, "z": p.z}))
            .collect();
        line(pts, color, 0.6)
    };
    let mut entities = vec![json!({
        "timestamp": t, "frame_id": "patient", "id": "devices",
        "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": false, "metadata": [],
        "lines": [
            device(DeviceId::Guidewire, json!({"r": 0.1, "g": 0.6, "b": 1.0, "a": 1.0})),
            device(DeviceId::Catheter, json!({"r": 1.0, "g": 0.5, "b": 0.1, "a": 1.0})),
        ],
    })];
    if with_tree {
        let lines: Vec<Value> = env
            .tree()
            .branches()
            .iter()
            .map(|b| {
                let pts = b
                    .points_mm
                    .iter()
                    .map(|p| json!({"x": p.x, "y": p.y, "z": p.z}))
                    .collect();
                line(pts, json!({"r": 0.8, "g": 0.2, "b": 0.2, "a": 0.6}), 1.0)
            })
            .collect();
        entities.push(json!({
            "timestamp": t, "frame_id": "patient", "id": "vessel-tree",
            "lifetime": {"sec": 0, "nsec": 0}, "frame_locked": true,
            "metadata": [{"key": "anatomy", "value": env.anatomy()}],
            "lines": lines,
        }));
    }
    Ok(json!({"deletions": [], "entities": entities}))
}

fn episode(
    args: &Args,
    env: &mut NavEnv,
    robot: &RobotModel,
    task: Task,
    seed: u64,
    speed: f64,
) -> anyhow::Result<Outcome> {
    env.reset(task, seed)?;
    let p = env.options().sim;
    let sim_scale = ActionScale::simulator(p.max_translation_mm_s, p.max_rotation_deg_s);
    let to_px = Calibration::from_matrix(camera_homography())?;
    let (controller, nan) = controller_for(env, robot, &args.agents, task, None, None)?;
    let recorder = match record_path(args, task, seed) {
        Some(path) => Some(Recorder::create(
            &path,
            &config_json(args, task, seed, speed, robot)?,
        )?),
        None => None,
    };

    // The board, placed where the patient's devices start (as if homed and jogged there).
    let start = device_positions(env)?;
    let mut board = SimConfig::from_model(robot);
    board.faults.corrupt_line_probability = args.corrupt;
    board.seed = seed;
    let place = |m: &mut gcode::SimMarlin| {
        let order: Vec<f64> = m
            .config()
            .axes
            .iter()
            .map(|x| {
                Axis::ALL
                    .iter()
                    .find(|a| robot.axis(**a).letter == x.letter)
                    .map_or(0.0, |a| start[a.index()])
            })
            .collect();
        m.set_position(&order);
    };
    let (driver, handle) = match args.link {
        Link::Memory => {
            let (port, handle) = spawn_memory_sim(board, speed);
            handle.with_mut(place);
            let d = Driver::connect(port, robot.clone(), DriverConfig::default())
                .context("connecting to the board")?;
            (d, handle)
        }
        Link::Bench => {
            let (path, handle) = spawn_pty_sim(board, speed).context("opening the board's pty")?;
            handle.with_mut(place);
            let port = open_serial(&path, 250_000, Duration::from_millis(1))
                .with_context(|| format!("opening the board's port {path}"))?;
            let d = Driver::connect(port, robot.clone(), DriverConfig::default())
                .with_context(|| format!("connecting to the board on {path}"))?;
            (d, handle)
        }
    };
    let handshake_lines = driver.journal().len();
    let mut ipc = match args.link {
        Link::Bench => Some(BenchIpc::open(seed).context("opening the bench's iceoryx2 domain")?),
        Link::Memory => None,
    };

    let dt = 1.0 / FRAME_HZ;
    let period = Duration::from_secs_f64(dt / speed);
    let period_ns = (dt * 1e9) as u64;
    let mut lp = ControlLoop::new(
        controller,
        driver,
        recorder,
        dt,
        period,
        REHEARSAL_SILENCE_FLOOR,
    );
    let projection = *lp.controller.routes()[0].perception.projection();
    let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7265_6865_6172_7365);
    let noise = Normal::new(0.0, args.noise_px.max(1e-300)).context("noise")?;
    let t_start = Instant::now();
    let mut next = t_start;
    let mut sequence = 0u64;
    let mut stall_until = 0u64;
    let mut invalid_at = None;
    let mut frozen: Option<[[f64; 2]; 3]> = None;
    let mut stop_position = None;
    let mut statuses = 0u64;
    let mut last_k = 0;
    for k in 0..=u64::from(args.max_steps) {
        last_k = k;
        // The patient's devices follow what the firmware executed since the last period.
        if k > 0 {
            let fw = firmware_positions(&handle, robot);
            let now = device_positions(env)?;
            let mut action = [0.0f32; 4];
            for i in 0..4 {
                action[i] = ((fw[i] - now[i]) / dt / sim_scale.full_scale[i]) as f32;
            }
            let out = env.step(&action)?;
            if out.terminated || out.truncated {
                break;
            }
        }
        let t_ns = CLOCK_ORIGIN_NS + k * period_ns;
        // The loop's own commands: the task is chosen on the command line; SIGINT aborts.
        let mut commands = Vec::new();
        if k == 0 {
            commands.push(Command::Select(0));
        }
        // The operator's (the bench plays the clinician: start, then any injected command).
        let mut operator = Vec::new();
        if k == 0 {
            operator.push(Command::Start);
        }
        nan.set(false);
        for &(kind, at) in args.faults.iter().filter(|(_, at)| *at == k) {
            match kind {
                FaultKind::CameraStall => stall_until = at + 5,
                FaultKind::CameraRestart => sequence = 0,
                FaultKind::CameraInvalid => invalid_at = Some(at),
                FaultKind::CameraFrozen => {
                    frozen = Some(env.info().context("no episode")?.tracked);
                }
                FaultKind::Nan => nan.set(true),
                FaultKind::BoardSilent => handle.with_mut(|m| {
                    let mut f = m.config().faults.clone();
                    f.stalls.push((m.now(), 1e9));
                    m.set_faults(f);
                }),
                FaultKind::BoardDisconnect => handle.disconnect(),
                FaultKind::Operator(c) => operator.push(c),
            }
        }
        // The camera.
        let shot = if (k > 0 && rng.random_bool(args.drop)) || k < stall_until {
            None
        } else {
            let image = match frozen {
                Some(f) => f,
                None => env.info().context("no episode")?.tracked,
            };
            let mut px = [[0.0; 2]; 3];
            for (o, p) in px.iter_mut().zip(&image) {
                let q = to_px.to_image(*p)?;
                *o = if args.noise_px > 0.0 {
                    [q[0] + noise.sample(&mut rng), q[1] + noise.sample(&mut rng)]
                } else {
                    q
                };
            }
            sequence += 1;
            Some(px)
        };
        let mut frame = None;
        match ipc.as_mut() {
            None => {
                commands.extend(operator);
                frame = shot.map(|px| TrackedFrame {
                    capture_time_ns: t_ns,
                    sequence,
                    new_publisher: sequence == 1,
                    valid: invalid_at != Some(k),
                    points_px: px,
                });
            }
            Some(b) => {
                for c in operator {
                    b.send_operator(c)?;
                }
                if let Some(px) = shot {
                    if sequence == 1 && k > 0 {
                        // A restarted tracker is a new process: a new publisher.
                        b.camera = TipPublisher::<ipc::Service>::new(
                            &b.settings,
                            &b.settings.tip_service,
                        )?;
                    }
                    b.camera
                        .publish(&camera_sample(sequence, t_ns, &px, invalid_at == Some(k)))?;
                    match b.inputs.wait_frame(Duration::from_millis(100))? {
                        Tracked::Frame(f) => frame = Some(f),
                        Tracked::Rejected(why) => {
                            if let Some(r) = lp.recorder.as_mut() {
                                r.log(t_ns + MS, WARNING, &why)?;
                            }
                        }
                        Tracked::Nothing => bail!("the camera's frame {sequence} did not arrive"),
                    }
                }
                let (received, notes) = b.inputs.commands()?;
                commands.extend(received);
                if let Some(r) = lp.recorder.as_mut() {
                    for n in &notes {
                        r.log(t_ns + MS, WARNING, n)?;
                    }
                }
            }
        }
        if interrupted() {
            commands.push(Command::Abort);
        }
        let period_out = lp.period(k, t_ns + MS, frame.as_ref(), &commands, nan.get())?;
        let out = &period_out.out;
        if lp.stats.quick_stop_at == Some(k) {
            stop_position = Some(firmware_positions(&handle, robot));
        }
        if let Some(b) = ipc.as_mut() {
            let status =
                b.inputs
                    .publish_status(out, t_ns + MS, &projection, env.options().mode)?;
            // A monitor's view: the status must arrive as published.
            if let Some(Delivery::Sample(r)) = b.status.try_receive()? {
                statuses += 1;
                if r.value != status {
                    bail!("the controller status was not received as published");
                }
            }
            if let Some(r) = lp.recorder.as_mut() {
                r.write("/status", t_ns + MS, &status_json(&status))?;
            }
        }
        if let Some(r) = lp.recorder.as_mut() {
            r.write("/scene", t_ns + MS, &scene_json(env, t_ns + MS, k == 0)?)?;
        }
        lp.flush()?;
        if !args.quiet && k % 8 == 0 {
            let info = env.info().context("no episode")?;
            let (agent, to_target) = live_view(out, &projection, env.options().mode);
            eprint!(
                "\r{} seed {seed} | step {k:4} | {:?} | {agent} stage {} | to target {to_target} | remaining {:6.1} mm | tick {:5.0} us   ",
                task.name(),
                out.state,
                info.decision.stage,
                info.remaining_path_mm,
                lp.stats.latencies.last_us(),
            );
        }
        if period_out.done || interrupted() {
            break;
        }
        next += period;
        let now = Instant::now();
        if next > now {
            std::thread::sleep(next - now);
        }
    }
    if !args.quiet {
        eprintln!();
    }
    let quick_stop_at = lp.stats.quick_stop_at;
    // The whole chain (the driver's error names the loss; its source, the OS's reason).
    let link_failure = lp
        .driver
        .failure()
        .map(|f| format!("{:#}", anyhow::Error::new(f)));
    if quick_stop_at.is_none() {
        // A normal end: let the board finish what it accepted, then stop it.
        let _ = lp.driver.wait_idle(Duration::from_secs(2));
        let _ = lp.driver.stop();
    } else {
        // Whatever the board still had in hand when it was stopped, given time to show.
        std::thread::sleep(Duration::from_secs_f64((2.0 * dt / speed).max(0.05)));
    }
    let end_position = firmware_positions(&handle, robot);
    let moved_after_stop_mm = stop_position.map_or(0.0, |s: [f64; 4]| {
        [0, 2]
            .iter()
            .map(|&i| (end_position[i] - s[i]).abs())
            .fold(0.0, f64::max)
    });
    let g1 = |t: &str| t.starts_with("G1 ");
    let sent: Vec<String> = lp.driver.journal()[handshake_lines..]
        .iter()
        .filter(|t| g1(t))
        .cloned()
        .collect();
    let executed: Vec<String> = handle.with(|m| {
        m.log()
            .executed
            .iter()
            .filter(|e| g1(&e.text))
            .map(|e| e.text.clone())
            .collect()
    });
    if executed.len() > sent.len() || executed[..] != sent[..executed.len()] {
        bail!(
            "the board executed G-code the host did not send in that order ({} executed, {} sent)",
            executed.len(),
            sent.len()
        );
    }
    let board_corrupted_rejected =
        handle.with(|m| [m.log().corrupted_lines, m.log().rejected_lines]);
    let record = env.record()?;
    let state = lp.controller.state();
    let ticks = lp.stats.ticks;
    let recording = lp.finish_recording(
        CLOCK_ORIGIN_NS + (last_k + 1) * period_ns,
        &format!(
            "end: judge {:?}, controller {:?}, {} periods",
            record.end, state, ticks
        ),
    )?;
    let stats = std::mem::take(&mut lp.stats);
    drop(lp);
    handle.stop();
    if let Some(b) = ipc {
        if statuses == 0 {
            bail!("no controller status reached the bench's monitor");
        }
        b.close();
    }
    Ok(Outcome {
        recording,
        board_corrupted_rejected,
        record,
        state,
        ticks,
        holds: stats.holds,
        queue_full: stats.queue_full,
        stall_held: stats.stall_held,
        tick_us: stats.latencies.summary_us(),
        wall_s: t_start.elapsed().as_secs_f64(),
        left_running_at: stats.left_running_at,
        quick_stop_at,
        moved_after_stop_mm,
        lines_sent: sent.len(),
        lines_executed: executed.len(),
        link_failure,
    })
}

/// Where an episode's recording goes, if anywhere.
fn record_path(args: &Args, task: Task, seed: u64) -> Option<PathBuf> {
    if args.no_record {
        return None;
    }
    Some(match &args.record {
        None => PathBuf::from(format!("runs/rehearse/{}-seed{seed}.mcap", task.name())),
        Some(p) if args.episodes == 1 => p.clone(),
        Some(p) => {
            let stem = p
                .file_stem()
                .map_or("rehearsal".into(), |s| s.to_string_lossy());
            p.with_file_name(format!("{stem}-seed{seed}.mcap"))
        }
    })
}

/// What a replay needs to rebuild the controller, and what the rehearsal was.
fn config_json(
    args: &Args,
    task: Task,
    seed: u64,
    speed: f64,
    robot: &RobotModel,
) -> anyhow::Result<Value> {
    let builtin = !args.agents.is_dir() && args.agents == Path::new(DEFAULT_AGENTS);
    let files = agent_hashes(&args.agents, builtin);
    Ok(json!({
        "format": RECORDING_FORMAT,
        "task": task.name(),
        "seed": seed,
        "anatomy": args.anatomy,
        "mode": args.mode,
        "max_steps": args.max_steps,
        "agents": if builtin { json!("built-in") } else { json!(args.agents) },
        "agent_files_fnv1a64": files,
        "robot": args.robot.as_ref().map_or(json!("built-in"), |p| json!(p)),
        "robot_name": robot.name,
        "speed": speed,
        "noise_px": args.noise_px,
        "drop": args.drop,
        "corrupt": args.corrupt,
        "camera_homography": camera_homography().as_slice(),
        "faults": args.faults.iter().map(|(k, at)| format!("{k:?}@{at}")).collect::<Vec<_>>(),
    }))
}

/// FNV-1a of each policy file in `dir` (none for the built-in policies), for a replay to
/// refuse changed files.
pub fn agent_hashes(dir: &Path, builtin: bool) -> serde_json::Map<String, Value> {
    let mut files = serde_json::Map::new();
    if !builtin {
        for s in SubTask::ALL {
            let path = dir.join(format!("{}.safetensors", s.name()));
            if let Ok(bytes) = std::fs::read(&path) {
                files.insert(s.name().into(), json!(format!("{:016x}", fnv1a(&bytes))));
            }
        }
    }
    files
}

/// The recording's format name (the `/config` message's `format`).
pub const RECORDING_FORMAT: &str = "hmmarl-recording/1";

/// FNV-1a, 64 bit: identifies the policy files a recording was made with (not a security
/// hash: it tells a replay that the files changed).
fn fnv1a(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

fn parse_command(s: &str) -> Option<Command> {
    Some(match s {
        "Start" => Command::Start,
        "Pause" => Command::Pause,
        "Resume" => Command::Resume,
        "Retract" => Command::Retract,
        "Abort" => Command::Abort,
        "Heartbeat" => Command::Heartbeat,
        _ => Command::Select(s.strip_prefix("Select(")?.strip_suffix(')')?.parse().ok()?),
    })
}

fn parse_event(s: &str) -> Option<Event> {
    Some(match s {
        "TargetReached" => Event::TargetReached,
        "Retracted" => Event::Retracted,
        "Stopped" => Event::Stopped,
        "Fault(BadAction)" => Event::Fault(Fault::BadAction),
        "Fault(BoardSilent)" => Event::Fault(Fault::BoardSilent),
        "Fault(BoardDisconnected)" => Event::Fault(Fault::BoardDisconnected),
        "Fault(BoardError)" => Event::Fault(Fault::BoardError),
        "Fault(Solver)" => Event::Fault(Fault::Solver),
        "Fault(Perception)" => Event::Fault(Fault::Perception),
        _ => return None,
    })
}

/// One recorded tick's inputs, as the replay feeds them.
#[derive(Debug, Clone)]
pub struct RecordedTick {
    /// The loop's time, ns.
    pub now_ns: u64,
    /// The frame, if one came.
    pub frame: Option<TrackedFrame>,
    /// Operator and loop commands.
    pub commands: Vec<Command>,
    /// Axis positions, mm / deg.
    pub position: [f64; 4],
    /// Control period, s.
    pub dt_s: f64,
    /// Whether the rehearsal turned the agent's action NaN.
    pub nan_injected: bool,
    /// Loop events before the tick.
    pub events_before: Vec<Event>,
    /// Loop events after the tick.
    pub events_after: Vec<Event>,
}

/// Reads a `/tick/input` message (tick `k` of `file`); errors name the field.
pub fn tick_input_of(i: &Value, file: &str, k: usize) -> anyhow::Result<RecordedTick> {
    let bad = |what: &str| anyhow::anyhow!("{file}: tick {k}: {what}");
    let frame = match &i["frame"] {
        Value::Null => None,
        f => Some(TrackedFrame {
            capture_time_ns: f["capture_time_ns"]
                .as_u64()
                .ok_or_else(|| bad("frame time"))?,
            sequence: f["sequence"]
                .as_u64()
                .ok_or_else(|| bad("frame sequence"))?,
            new_publisher: f["new_publisher"]
                .as_bool()
                .ok_or_else(|| bad("new_publisher"))?,
            valid: f["valid"].as_bool().ok_or_else(|| bad("frame validity"))?,
            points_px: serde_json::from_value(f["points_px"].clone())
                .map_err(|_| bad("frame points"))?,
        }),
    };
    let names = |key: &str| -> anyhow::Result<Vec<String>> {
        serde_json::from_value(i[key].clone()).map_err(|_| bad(key))
    };
    let commands = names("commands")?
        .iter()
        .map(|c| parse_command(c).ok_or_else(|| bad(&format!("command {c:?}"))))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let events = |key: &str| -> anyhow::Result<Vec<Event>> {
        names(key)?
            .iter()
            .map(|e| parse_event(e).ok_or_else(|| bad(&format!("event {e:?}"))))
            .collect()
    };
    Ok(RecordedTick {
        now_ns: i["now_ns"].as_u64().ok_or_else(|| bad("now_ns"))?,
        frame,
        commands,
        position: serde_json::from_value(i["position"].clone()).map_err(|_| bad("position"))?,
        dt_s: i["dt_s"].as_f64().ok_or_else(|| bad("dt_s"))?,
        nan_injected: i["nan_injected"]
            .as_bool()
            .ok_or_else(|| bad("nan_injected"))?,
        events_before: events("events_before")?,
        events_after: events("events_after")?,
    })
}

/// Arguments of `hmmarl replay`.
#[derive(Debug, Clone, clap::Args)]
pub struct ReplayArgs {
    /// An MCAP recording of `hmmarl rehearse`.
    pub file: PathBuf,
}

/// `hmmarl replay FILE.mcap`: rebuilds the controller the recording names, feeds it the
/// recorded inputs tick by tick, and checks every output against the recorded one.
pub fn replay(args: ReplayArgs) -> anyhow::Result<()> {
    let record::Messages { messages, cut_off } = record::read(&args.file)?;
    let file = args.file.display().to_string();
    if let (true, Some(e)) = (messages.is_empty(), &cut_off) {
        bail!("{file}: not an MCAP recording ({e})");
    }
    let config = messages
        .iter()
        .find(|(t, _, _)| t == "/config")
        .map(|(_, _, v)| v.clone())
        .with_context(|| format!("{file}: no /config message"))?;
    if config["format"] != RECORDING_FORMAT {
        bail!(
            "{file}: /config format {} is not {RECORDING_FORMAT}",
            config["format"]
        );
    }
    let field = |k: &str| -> anyhow::Result<&Value> {
        config
            .get(k)
            .with_context(|| format!("{file}: /config has no {k}"))
    };
    let str_field = |k: &str| -> anyhow::Result<String> {
        field(k)?
            .as_str()
            .map(str::to_owned)
            .with_context(|| format!("{file}: /config {k} is not a string"))
    };
    let task: Task = str_field("task")?.parse()?;
    let seed = field("seed")?
        .as_u64()
        .with_context(|| format!("{file}: /config seed"))?;
    // A run's recording has no step limit of an environment: the default one builds it.
    let max_steps = match config.get("max_steps") {
        None => 1500,
        Some(m) => m
            .as_u64()
            .and_then(|m| u32::try_from(m).ok())
            .with_context(|| format!("{file}: /config max_steps"))?,
    };
    let calibration = match config.get("calibration") {
        None => None,
        Some(c) => {
            let rows: Vec<f64> = serde_json::from_value(c.clone())
                .with_context(|| format!("{file}: /config calibration"))?;
            if rows.len() != 9 {
                bail!(
                    "{file}: /config calibration has {} numbers, not 9",
                    rows.len()
                );
            }
            Some(Matrix3::from_row_slice(&rows))
        }
    };
    let heartbeat_ns = match config.get("heartbeat_ns") {
        None | Some(Value::Null) => None,
        Some(h) => Some(
            h.as_u64()
                .with_context(|| format!("{file}: /config heartbeat_ns"))?,
        ),
    };
    let mode = str_field("mode")?;
    let mode = parse_mode(&mode).with_context(|| format!("{file}: /config mode {mode:?}"))?;
    let agents_dir = match str_field("agents")?.as_str() {
        "built-in" => PathBuf::from(DEFAULT_AGENTS),
        d => PathBuf::from(d),
    };
    if let Some(files) = field("agent_files_fnv1a64")?.as_object() {
        for (name, hash) in files {
            let path = agents_dir.join(format!("{name}.safetensors"));
            let bytes =
                std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            if Some(format!("{:016x}", fnv1a(&bytes)).as_str()) != hash.as_str() {
                bail!(
                    "{}: not the policy the recording was made with (FNV-1a {hash})",
                    path.display()
                );
            }
        }
    }
    let robot = match str_field("robot")?.as_str() {
        "built-in" => load_robot(None)?,
        p => load_robot(Some(Path::new(p)))?,
    };
    let tree = super::eval::load_anatomy(&str_field("anatomy")?)?;
    let mut options = EnvOptions::evaluation();
    options.mode = mode;
    options.limits.max_steps = max_steps;
    let mut env = NavEnv::new(tree, options)?;
    env.reset(task, seed)?;
    let (mut controller, nan) =
        controller_for(&env, &robot, &agents_dir, task, calibration, heartbeat_ns)?;
    let inputs = messages.iter().filter(|(t, _, _)| t == "/tick/input");
    let outputs = messages.iter().filter(|(t, _, _)| t == "/tick/output");
    let mut ticks = 0usize;
    for (k, ((_, _, i), (_, _, o))) in inputs.zip(outputs).enumerate() {
        let t = tick_input_of(i, &file, k)?;
        for &e in &t.events_before {
            controller.event(e);
        }
        nan.set(t.nan_injected);
        let input = TickInput {
            now_ns: t.now_ns,
            frame: t.frame.as_ref(),
            commands: &t.commands,
            position: t.position,
            dt_s: t.dt_s,
        };
        let out = output_json(&controller.tick(&input));
        let (want, got) = (o.to_string(), out.to_string());
        if want != got {
            bail!(
                "{file}: tick {k}: the replayed output differs\n recorded: {want}\n replayed: {got}"
            );
        }
        for &e in &t.events_after {
            controller.event(e);
        }
        ticks += 1;
    }
    println!(
        "{file}: replayed {ticks} ticks of {} seed {seed}: every output identical to the recording{}",
        task.name(),
        cut_off.map_or(String::new(), |e| format!(
            " (the file is cut off after them: {e})"
        ))
    );
    Ok(())
}

/// The arguments of `cargo run --release` with none: one real-time rehearsal with the defaults.
pub fn defaults() -> Args {
    use clap::Parser;
    #[derive(Parser)]
    struct Defaults {
        #[command(flatten)]
        args: Args,
    }
    Defaults::parse_from(["hmmarl"]).args
}
