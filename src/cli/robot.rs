//! `hmmarl robot ...` subcommands: talk to the catheter robot's board, or run a simulated one.

use std::io::Write as _;
use std::path::PathBuf;
use std::time::Duration;

use anyhow::{Context, bail};
use clap::Subcommand;
use gcode::transport::{open_serial, spawn_pty_sim};
use gcode::{Axis, Driver, DriverConfig, RobotModel, SimConfig, StepCommand};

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
    /// Move one axis by a distance (mm for translations, degrees for rotations), then report.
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
        /// Speed (mm/s or deg/s); default 5 mm/s or 30 deg/s.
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

fn connect(args: &PortArgs) -> anyhow::Result<Driver> {
    let model = load_model(&args.model)?;
    let port = open_serial(&args.port, model.baud_rate, Duration::from_millis(5))
        .with_context(|| format!("cannot open serial port {}", args.port))?;
    let cfg = DriverConfig {
        handshake_timeout: Duration::from_millis(args.timeout_ms),
        ..DriverConfig::default()
    };
    Driver::connect(port, model, cfg).with_context(|| format!("no G-code board on {}", args.port))
}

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
            let d = connect(&port)?;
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
            if !distance.is_finite() {
                bail!("jog distance {distance} is not a finite number");
            }
            let speed = speed.unwrap_or(if axis.is_linear() { 5.0 } else { 30.0 });
            if !(speed.is_finite() && speed > 0.0) {
                bail!("--speed {speed} must be a positive number");
            }
            let mut d = connect(&port)?;
            let timeout = Duration::from_millis(port.timeout_ms);
            let before = d.commanded_units()[axis.index()];
            let mut left = distance;
            while left.abs() > 1e-9 {
                let chunk = left.clamp(-speed * 10.0, speed * 10.0);
                let mut velocity = [0.0; 4];
                velocity[axis.index()] = speed.copysign(chunk);
                let cmd = StepCommand {
                    velocity,
                    duration_s: chunk.abs() / speed,
                    settle: false,
                };
                let mv = d.step(&cmd)?;
                for c in &mv.clamps {
                    println!("clamped: {c:?}");
                }
                left -= chunk;
                d.wait_idle(timeout)?;
            }
            let rec = d.sync(timeout)?;
            let after = d.commanded_units()[axis.index()];
            println!(
                "jogged {axis} by {:.4} {} (asked {distance})",
                after - before,
                axis.unit()
            );
            if rec.max_mismatch_steps() != 0 {
                println!(
                    "note: firmware and host differed by {} steps before reconciling",
                    rec.max_mismatch_steps()
                );
            }
            print_position(&d);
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
