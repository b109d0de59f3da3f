//! `hmmarl robot ...` subcommands: talk to the catheter robot's board, or run a simulated one.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Subcommand;
use gcode::transport::{open_serial, spawn_pty_sim};
use gcode::{Axis, Clamp, Driver, DriverConfig, DriverError, RobotModel, SimConfig, StepCommand};

/// Arguments of `hmmarl robot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

/// Where the board is and what it drives.
#[derive(Debug, clap::Args)]
struct PortArgs {
    /// Serial device of the board (or the pty printed by `robot sim-firmware`).
    #[arg(long)]
    port: String,
    /// Robot model file (default: the built-in study robot, assets/robot/study-robot.toml).
    #[arg(long)]
    model: Option<PathBuf>,
    /// Bound on the handshake and on waiting for motion to finish (ms).
    #[arg(long, default_value_t = 15_000)]
    timeout_ms: u64,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Handshake with the board; print the firmware info, capabilities and positions.
    Check(PortArgs),
    /// Move one axis by exactly a distance (mm for translations, degrees for rotations), then
    /// report; a jog the robot cannot make as asked (beyond the travel, a soft limit or the
    /// carriage gap) is refused before anything moves.
    Jog {
        #[command(flatten)]
        port: PortArgs,
        /// wire-translation, wire-rotation, catheter-translation or catheter-rotation.
        #[arg(long)]
        axis: Axis,
        /// Distance for a translation axis (mm, signed).
        #[arg(long, allow_hyphen_values = true)]
        mm: Option<f64>,
        /// Distance for a rotation axis (degrees, signed).
        #[arg(long, allow_hyphen_values = true)]
        deg: Option<f64>,
        /// Speed (mm/s or deg/s); default 5 mm/s or 30 deg/s; above the axis's limit in the
        /// robot model it is lowered to the limit.
        #[arg(long)]
        speed: Option<f64>,
    },
    /// Run the simulated Marlin board on a pseudo-terminal: print the device path on the first
    /// line of stdout and serve until interrupted.
    SimFirmware {
        /// Robot model the simulated board is configured for (default: the study robot).
        #[arg(long)]
        model: Option<PathBuf>,
        /// Simulated time runs this many times faster than real time.
        #[arg(long, default_value_t = 1.0)]
        speedup: f64,
        /// Start position of the wire carriage (mm).
        #[arg(long, default_value_t = 0.0)]
        wire_mm: f64,
        /// Start position of the catheter carriage (mm).
        #[arg(long, default_value_t = 0.0)]
        catheter_mm: f64,
    },
}

fn load_model(path: &Option<PathBuf>) -> anyhow::Result<RobotModel> {
    Ok(match path {
        Some(p) => RobotModel::load(p)?,
        None => RobotModel::study_robot(),
    })
}

fn connect(args: &PortArgs, model: RobotModel) -> anyhow::Result<Driver> {
    let port = open_serial(&args.port, model.baud_rate, Duration::from_millis(5))
        .with_context(|| format!("cannot open serial port {}", args.port))?;
    let cfg = DriverConfig {
        handshake_timeout: Duration::from_millis(args.timeout_ms),
        ..DriverConfig::default()
    };
    Driver::connect(port, model, cfg).map_err(|e| match e {
        // Marlin's kill() (M112, or a fatal error) prints its reason once and then ignores the
        // port until it is reset: the operator needs to know that, not "no board".
        DriverError::FirmwareHalted(msg) => anyhow::anyhow!(
            "the board on {} is halted (`{msg}`): Marlin ignores every command after an \
             emergency stop (M112) or a kill until it is reset; reset or power-cycle the board \
             (its reset button, or its supply), then run `hmmarl robot check` again",
            args.port
        ),
        DriverError::NoReply { waited_ms } => anyhow::anyhow!(
            "the board on {} sent nothing within {waited_ms} ms: it is halted after an \
             emergency stop (M112; Marlin then answers nothing until it is reset), still \
             booting, or not running Marlin; reset or power-cycle it, then run \
             `hmmarl robot check` again",
            args.port
        ),
        e => anyhow::Error::new(e).context(format!("no working G-code board on {}", args.port)),
    })
}

/// Refuses a jog that the robot cannot make as asked, before anything moves: longer than the
/// axis's travel (a finite bound on the number of moves), beyond a soft limit or the carriage
/// gap from `position`, or slower than one that ends within an hour. Returns the speed to use,
/// lowered to the axis's limit (with a note on stderr) if `speed` is above it.
fn check_jog(
    model: &RobotModel,
    axis: Axis,
    distance: f64,
    speed: f64,
    position: Option<&[f64; 4]>,
) -> anyhow::Result<f64> {
    let spec = model.axis(axis);
    let unit = axis.unit();
    if !distance.is_finite() {
        bail!("jog distance {distance} {unit} on {axis} is not a finite number");
    }
    let travel = spec.max - spec.min;
    if distance.abs() > travel {
        // 1e308 in full is 309 digits: print large values as the user likely typed them.
        let asked = if distance.abs() >= 1e6 {
            format!("{distance:e}")
        } else {
            distance.to_string()
        };
        bail!(
            "jog of {asked} {unit} on {axis} exceeds the axis's travel of {travel} {unit} \
             (soft limits {} to {} {unit} in robot model {})",
            spec.min,
            spec.max,
            model.name
        );
    }
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed {speed} must be a positive number");
    }
    let speed = if speed > spec.max_speed_per_s {
        eprintln!(
            "note: --speed {speed} {unit}/s is above the {axis} limit of {} {unit}/s; jogging at {} {unit}/s",
            spec.max_speed_per_s, spec.max_speed_per_s
        );
        spec.max_speed_per_s
    } else {
        speed
    };
    if distance.abs() / speed > MAX_JOG_S {
        bail!(
            "--speed {speed} {unit}/s is too slow: {distance} {unit} would take {:.0} s (at most {MAX_JOG_S} s)",
            distance.abs() / speed
        );
    }
    let Some(position) = position else {
        return Ok(speed);
    };
    // The planner keeps SAFETY_MARGIN_STEPS inside the soft limits and the gap and would
    // silently stop that short: refuse instead, so that a jog moves exactly what was asked.
    let margin = gcode::motion::SAFETY_MARGIN_STEPS as f64 * spec.microstep();
    let from = position[axis.index()];
    let to = from + distance;
    let (lo, hi) = (spec.min + margin, spec.max - margin);
    if to < lo || to > hi {
        let limit = if to > hi { hi } else { lo };
        bail!(
            "jog of {distance} {unit} on {axis} from {from:.4} {unit} would pass the soft limit \
             ({} to {} {unit}, less {} microsteps of margin); at most {:+.4} {unit} is possible; \
             nothing moved",
            spec.min,
            spec.max,
            gcode::motion::SAFETY_MARGIN_STEPS,
            limit - from
        );
    }
    if axis.is_linear() {
        let mut target = *position;
        target[axis.index()] = to;
        let gap_margin = gcode::motion::SAFETY_MARGIN_STEPS as f64
            * (model.axis(Axis::WireTranslation).microstep()
                + model.axis(Axis::CatheterTranslation).microstep());
        let (g0, g1) = (
            model.carriage_gap_mm(position),
            model.carriage_gap_mm(&target),
        );
        let min_gap = model.min_carriage_gap_mm + gap_margin;
        if g1 < g0 && g1 < min_gap {
            // The gap changes by the jogged distance (+ for the catheter, - for the wire).
            let room = (g0 - min_gap).max(0.0);
            let possible = if axis == Axis::WireTranslation {
                room
            } else {
                -room
            };
            bail!(
                "jog of {distance} {unit} on {axis} would bring the carriages {g1:.3} mm apart, \
                 closer than the minimum carriage gap of {} mm; at most {possible:+.4} {unit} is \
                 possible; nothing moved",
                model.min_carriage_gap_mm
            );
        }
    }
    Ok(speed)
}

/// The longest jog accepted (s): bounds the moves a slow `--speed` would need.
const MAX_JOG_S: f64 = 3600.0;

/// Length of one jog move (s): short enough for the firmware's queue, long enough that a full
/// travel needs few lines.
const JOG_MOVE_S: f64 = 10.0;

fn print_position(d: &Driver) {
    let model = d.model();
    let units = d.commanded_units();
    let steps = d.commanded_steps();
    println!("position:");
    for a in Axis::ALL {
        let spec = model.axis(a);
        println!(
            "  {:<21} {} {:>12.4} {:<3} ({} steps)",
            a.name(),
            spec.letter,
            units[a.index()],
            a.unit(),
            steps[a.index()]
        );
    }
    println!(
        "carriage gap: {:.3} mm (minimum {} mm)",
        model.carriage_gap_mm(&units),
        model.min_carriage_gap_mm
    );
}

/// Runs `hmmarl robot`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {
        Command::Check(port) => {
            let d = connect(&port, load_model(&port.model)?)?;
            let status = d.status();
            println!("port: {}", port.port);
            println!("model: {} ({:?})", d.model().name, d.model().dialect);
            if let Some(info) = d.firmware_info() {
                println!(
                    "firmware: {}",
                    info.get("FIRMWARE_NAME").unwrap_or("(no FIRMWARE_NAME)")
                );
                for (k, v) in &info.fields {
                    println!("  {k}: {v}");
                }
            }
            let caps: Vec<String> = status
                .capabilities
                .iter()
                .map(|(k, v)| format!("{k}={}", u8::from(*v)))
                .collect();
            println!("capabilities: {}", caps.join(" "));
            if !status
                .capabilities
                .iter()
                .any(|(k, v)| k == "EMERGENCY_PARSER" && *v)
            {
                println!("warning: EMERGENCY_PARSER is off: M410/M112 wait behind queued commands");
            }
            print_position(&d);
            Ok(())
        }
        Command::Jog {
            port,
            axis,
            mm,
            deg,
            speed,
        } => {
            let distance = match (axis.is_linear(), mm, deg) {
                (true, Some(v), None) => v,
                (false, None, Some(v)) => v,
                (true, _, _) => bail!("{axis} is a translation axis: give --mm (and not --deg)"),
                (false, _, _) => bail!("{axis} is a rotation axis: give --deg (and not --mm)"),
            };
            let model = load_model(&port.model)?;
            let speed = speed.unwrap_or(if axis.is_linear() { 5.0 } else { 30.0 });
            // Everything that does not depend on where the axis is: before connecting (the
            // speed comes back within the axis's limit, so the second check says nothing new).
            let speed = check_jog(&model, axis, distance, speed, None)?;
            let mut d = connect(&port, model)?;
            let speed = check_jog(d.model(), axis, distance, speed, Some(&d.commanded_units()))?;
            let timeout = Duration::from_millis(port.timeout_ms);
            let before = d.commanded_units()[axis.index()];
            let mut clamps: Vec<Clamp> = Vec::new();
            let mut left = distance;
            while left.abs() > 1e-9 {
                let chunk = left.clamp(-speed * JOG_MOVE_S, speed * JOG_MOVE_S);
                let mut velocity = [0.0; 4];
                velocity[axis.index()] = speed.copysign(chunk);
                let cmd = StepCommand {
                    velocity,
                    duration_s: chunk.abs() / speed,
                    settle: false,
                };
                let mv = d.step(&cmd)?;
                left -= chunk;
                d.wait_idle(timeout)?;
                // The checks above should leave nothing to clamp; if the planner still changed
                // a move, stop there rather than keep moving something other than asked. A
                // stretched duration (acceleration at both ends of a rest-to-rest move) moves
                // the same distance and is not worth a line.
                let mut changed = false;
                for c in mv.clamps {
                    if matches!(c, Clamp::DurationStretched { .. }) {
                        continue;
                    }
                    changed = true;
                    if !clamps
                        .iter()
                        .any(|k| std::mem::discriminant(k) == std::mem::discriminant(&c))
                    {
                        clamps.push(c);
                    }
                }
                if changed {
                    break;
                }
            }
            // M400 waits for the whole jog, which may still be queued in the firmware.
            let rec = d.sync(timeout + Duration::from_secs_f64(distance.abs() / speed))?;
            let after = d.commanded_units()[axis.index()];
            let moved = after - before;
            println!(
                "jogged {axis} by {moved:.4} {} (asked {distance})",
                axis.unit()
            );
            for c in &clamps {
                println!("clamped: {c:?}");
            }
            if rec.max_mismatch_steps() != 0 {
                println!(
                    "note: firmware and host differed by {} steps before reconciling",
                    rec.max_mismatch_steps()
                );
            }
            print_position(&d);
            // One microstep of rounding is the finest the axis moves; anything more is a
            // different jog than asked and must not look like success.
            if (moved - distance).abs() > d.model().axis(axis).microstep() {
                bail!(
                    "{axis} moved {moved:.4} {} instead of {distance} ({})",
                    axis.unit(),
                    if clamps.is_empty() {
                        "firmware and host disagree".to_string()
                    } else {
                        format!("clamped: {clamps:?}")
                    }
                );
            }
            Ok(())
        }
        Command::SimFirmware {
            model,
            speedup,
            wire_mm,
            catheter_mm,
        } => {
            if !(speedup.is_finite() && speedup > 0.0) {
                bail!("--speedup {speedup} must be a positive number");
            }
            let model = load_model(&model)?;
            let cfg = SimConfig::from_model(&model);
            let wire = model.axis(Axis::WireTranslation);
            let cath = model.axis(Axis::CatheterTranslation);
            if !(wire.min..=wire.max).contains(&wire_mm)
                || !(cath.min..=cath.max).contains(&catheter_mm)
                || model.carriage_gap_mm(&[wire_mm, 0.0, catheter_mm, 0.0])
                    < model.min_carriage_gap_mm
            {
                bail!(
                    "start position wire {wire_mm} mm, catheter {catheter_mm} mm is outside the limits or the carriage gap"
                );
            }
            let (path, sim) =
                spawn_pty_sim(cfg.clone(), speedup).context("cannot create a pseudo-terminal")?;
            let mut start = vec![0.0; cfg.axes.len()];
            for (i, ax) in cfg.axes.iter().enumerate() {
                if ax.letter == wire.letter {
                    start[i] = wire_mm;
                } else if ax.letter == cath.letter {
                    start[i] = catheter_mm;
                }
            }
            sim.with_mut(|s| s.set_position(&start));
            let mut out = std::io::stdout();
            writeln!(out, "{path}")?;
            out.flush()?;
            eprintln!(
                "SimMarlin ({}) serving on {path}; Ctrl-C to stop",
                model.name
            );
            loop {
                std::thread::sleep(Duration::from_millis(200));
                if sim.with(|s| s.is_halted()) {
                    eprintln!("SimMarlin halted (M112); restart it to continue");
                    loop {
                        std::thread::sleep(Duration::from_secs(3600));
                    }
                }
            }
        }
    }
}
