//! `hmmarl run`: the navigation loop on the robot PC.
//!
//! Tracked tips and operator commands come over iceoryx2 (tracker-ipc), the robot is driven
//! through `gcode::Driver` on a serial port, the controller status is published every tick and
//! everything is recorded (MCAP, replayable with `hmmarl replay`). The control period is the
//! same code as the rehearsal's (`control_loop::ControlLoop::period`).
//!
//! Ticks follow the tracker: a tick runs when a frame arrives and at least 0.9 periods have
//! passed since the last one (a faster tracker is sampled at the control rate, its newest
//! frame used), or after 1.5 periods without one (the tracker gate then holds the devices and
//! says why). The run starts armed: the operator's `start` hands the devices to the agents.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use control::{Calibration, Command, State, TrackedFrame};
use gcode::transport::open_serial;
use gcode::{Driver, DriverConfig, RobotModel};
use nav_env::{EnvOptions, NavEnv, Task};
use serde_json::json;
use tracker_ipc::IpcSettings;

use super::control_loop::{
    ControlLoop, IpcInputs, SILENCE_FLOOR, Tracked, live_view, load_robot, parse_mode, status_json,
};
use super::record::{Recorder, WARNING};
use super::rehearse::{self, DEFAULT_AGENTS, RECORDING_FORMAT};

/// Arguments of `hmmarl run`.
#[derive(Debug, Clone, clap::Args)]
pub struct Args {
    /// Serial device of the robot's board (e.g. /dev/ttyACM0, or the pty `hmmarl robot
    /// sim-firmware` prints).
    #[arg(long)]
    pub port: String,
    /// Baud rate of the serial port.
    #[arg(long, default_value_t = 250_000)]
    pub baud: u32,
    /// Task (a long task such as A12L, or a sub-task).
    #[arg(long, default_value = "A12L")]
    pub task: String,
    /// How agents are organised: hm (one per sub-task, chained by the TSM) or sa.
    #[arg(long, default_value = "hm")]
    pub mode: String,
    /// Directory of exported policies (default: the copy built into the binary).
    #[arg(long, default_value = DEFAULT_AGENTS)]
    pub agents: PathBuf,
    /// The roadmap: the anatomy registered to the C-arm (preset name or JSON file).
    #[arg(long, default_value = "phantom")]
    pub anatomy: String,
    /// Tracker -> image calibration (TOML, `hmmarl tracker calibrate`); default: the built-in
    /// one of the rehearsal's virtual camera.
    #[arg(long)]
    pub calibration: Option<PathBuf>,
    /// Robot model file (default: the built-in study robot).
    #[arg(long)]
    pub robot: Option<PathBuf>,
    /// Control rate, Hz (the tracker's frame rate; 7.5 in the study).
    #[arg(long, default_value_t = 7.5)]
    pub rate_hz: f64,
    /// Dead-man switch: hold the devices when no operator heartbeat arrived for this long, ms.
    #[arg(long)]
    pub heartbeat_ms: Option<u64>,
    /// Abort (quick stop) after this many control periods.
    #[arg(long)]
    pub max_steps: Option<u64>,
    /// The MCAP recording (default `runs/run/<TASK>-<unix seconds>.mcap`).
    #[arg(long)]
    pub record: Option<PathBuf>,
    /// Record nothing.
    #[arg(long, conflicts_with = "record")]
    pub no_record: bool,
    /// iceoryx2 resource prefix (shared-memory names); the default is iceoryx2's own.
    #[arg(long, default_value = "iox2_")]
    pub prefix: String,
    /// iceoryx2 root directory (service and node files).
    #[arg(long, default_value = "/tmp/iceoryx2/")]
    pub root: PathBuf,
    /// No live status line.
    #[arg(long)]
    pub quiet: bool,
}

/// Runs `hmmarl run`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.rate_hz.is_finite() && args.rate_hz >= 0.5 && args.rate_hz <= 100.0) {
        bail!(
            "--rate-hz {}: expected a rate in [0.5, 100] Hz",
            args.rate_hz
        );
    }
    let task: Task = args.task.parse()?;
    let mode = parse_mode(&args.mode)
        .with_context(|| format!("--mode {}: expected hm or sa", args.mode))?;
    let robot = load_robot(args.robot.as_deref())?;
    let calibration = match &args.calibration {
        Some(p) => Calibration::load(p)?,
        None => Calibration::from_matrix(
            rehearse::camera_homography()
                .try_inverse()
                .context("the built-in camera homography")?,
        )?,
    };
    // The roadmap (targets, localiser, TSM) is built from the anatomy exactly as an episode's:
    // the environment's simulator only places it and is never stepped.
    let tree = super::eval::load_anatomy(&args.anatomy)?;
    let mut options = EnvOptions::evaluation();
    options.mode = mode;
    let mut env = NavEnv::new(tree, options).context("building the roadmap")?;
    env.reset(task, 0).context("building the roadmap")?;
    let heartbeat_ns = args.heartbeat_ms.map(|ms| ms * 1_000_000);
    let (controller, _) = rehearse::controller_for(
        &env,
        &robot,
        &args.agents,
        task,
        Some(calibration.matrix()),
        heartbeat_ns,
    )?;
    let projection = *controller.routes()[0].perception.projection();

    let settings = IpcSettings {
        prefix: args.prefix.clone(),
        root_path: args.root.clone(),
        ..IpcSettings::default()
    };
    let mut io = IpcInputs::open(&settings).context("opening the tracker and operator services")?;
    let port = open_serial(&args.port, args.baud, Duration::from_millis(1))
        .with_context(|| format!("opening the serial port {}", args.port))?;
    let driver = Driver::connect(port, robot.clone(), DriverConfig::default())
        .with_context(|| format!("connecting to the board on {}", args.port))?;
    let path = (!args.no_record).then(|| {
        args.record.clone().unwrap_or_else(|| {
            PathBuf::from(format!(
                "runs/run/{}-{}.mcap",
                task.name(),
                tracker_ipc::now_ns() / 1_000_000_000
            ))
        })
    });
    let recorder = match &path {
        Some(p) => Some(Recorder::create(
            p,
            &config_json(&args, task, &robot, &calibration, heartbeat_ns)?,
        )?),
        None => None,
    };
    ctrlc::set_handler(rehearse::interrupt).context("installing the SIGINT handler")?;

    let dt = 1.0 / args.rate_hz;
    let period = Duration::from_secs_f64(dt);
    let mut lp = ControlLoop::new(controller, driver, recorder, dt, period, SILENCE_FLOOR);
    eprintln!(
        "hmmarl run: {} ({} agents) on {}, board on {}, tracker on {:?}; armed, waiting for the \
         operator's start (`hmmarl tracker operator start`)",
        task.name(),
        args.mode,
        args.anatomy,
        args.port,
        settings.tip_service
    );
    let mut last = Instant::now() - period;
    let mut pending: Option<TrackedFrame> = None;
    let mut k = 0u64;
    let mut aborting = false;
    loop {
        // Wait for the tracker (see the module's notes on timing).
        let mut notes = Vec::new();
        loop {
            let since = last.elapsed();
            let (early, late) = (period.mul_f64(0.9), period.mul_f64(1.5));
            if (pending.is_some() && since >= early) || since >= late || rehearse::interrupted() {
                break;
            }
            let wait = if pending.is_some() { early } else { late } - since;
            match io.wait_frame(wait)? {
                Tracked::Frame(f) => pending = Some(f),
                Tracked::Rejected(why) => notes.push(why),
                Tracked::Nothing => {}
            }
        }
        last = Instant::now();
        let now_ns = tracker_ipc::now_ns();
        let mut commands = Vec::new();
        if k == 0 {
            commands.push(Command::Select(0));
        }
        let (received, refused) = io.commands()?;
        commands.extend(received);
        notes.extend(refused);
        let limit = args.max_steps.is_some_and(|m| k >= m);
        if (rehearse::interrupted() || limit) && !aborting {
            commands.push(Command::Abort);
            aborting = true;
            notes.push(if limit {
                format!("step limit {k} reached: abort")
            } else {
                "interrupted: abort".to_owned()
            });
        }
        let frame = pending.take();
        let p = lp.period(k, now_ns, frame.as_ref(), &commands, false)?;
        let status = io.publish_status(&p.out, now_ns, &projection, mode)?;
        if let Some(r) = lp.recorder.as_mut() {
            r.write("/status", now_ns, &status_json(&status))?;
            for n in &notes {
                r.log(now_ns, WARNING, n)?;
            }
        }
        lp.flush()?;
        if !args.quiet {
            let stage = p
                .out
                .perceived
                .as_ref()
                .map_or(String::from("-"), |q| format!("{}", q.decision.stage));
            let (agent, to_target) = live_view(&p.out, &projection, mode);
            eprint!(
                "\r{} | tick {k:5} | {:?} | {agent} stage {stage} | to target {to_target} | tick {:5.0} us   ",
                task.name(),
                p.out.state,
                lp.stats.latencies.last_us(),
            );
            for n in &notes {
                eprintln!("\n{n}");
            }
        }
        k += 1;
        // An idle or armed loop whose operator asked to stop has nothing to bring to rest.
        let idle_stop = aborting && matches!(p.out.state, State::Idle | State::Armed(_));
        if p.done || idle_stop {
            break;
        }
    }
    if !args.quiet {
        eprintln!();
    }
    if lp.stats.quick_stop_at.is_none() {
        let _ = lp.driver.wait_idle(Duration::from_secs(2));
        let _ = lp.driver.stop();
    }
    let state = lp.controller.state();
    let stats = lp.stats.clone();
    let recording = lp.finish_recording(
        tracker_ipc::now_ns(),
        &format!("end: controller {state:?}, {} periods", stats.ticks),
    )?;
    println!(
        "{}: controller {state:?} after {} control periods; holds: tracker {}, no action {}, \
         infeasible {}, autonomy {}, bad action {}; wire advance held by the stall guard {}; \
         tip samples rejected {}; recording: {}",
        task.name(),
        stats.ticks,
        stats.holds[0],
        stats.holds[1],
        stats.holds[2],
        stats.holds[3],
        stats.holds[4],
        stats.stall_held,
        io.rejected,
        recording.map_or("none".to_owned(), |p| p.display().to_string()),
    );
    match state {
        State::Faulted(f) => bail!("the run ended in a fault: {f} (devices quick-stopped)"),
        _ if rehearse::interrupted() => bail!("interrupted: the devices were quick-stopped"),
        _ => Ok(()),
    }
}

fn config_json(
    args: &Args,
    task: Task,
    robot: &RobotModel,
    calibration: &Calibration,
    heartbeat_ns: Option<u64>,
) -> anyhow::Result<serde_json::Value> {
    let builtin = !args.agents.is_dir() && args.agents == Path::new(DEFAULT_AGENTS);
    Ok(json!({
        "format": RECORDING_FORMAT,
        "source": "run",
        "task": task.name(),
        "seed": 0,
        "anatomy": args.anatomy,
        "mode": args.mode,
        "max_steps": 1500,
        "agents": if builtin { json!("built-in") } else { json!(args.agents) },
        "agent_files_fnv1a64": rehearse::agent_hashes(&args.agents, builtin),
        "robot": args.robot.as_ref().map_or(json!("built-in"), |p| json!(p)),
        "robot_name": robot.name,
        "port": args.port,
        "rate_hz": args.rate_hz,
        "heartbeat_ns": heartbeat_ns,
        "calibration": calibration.matrix().transpose().as_slice(),
    }))
}
