//! `hmmarl tracker ...` subcommands: watch tip samples, replay recordings, send operator commands,
//! fit the tracker -> image-plane calibration.
//!
//! All three talk to the same iceoryx2 services as the controller (see
//! `crates/tracker-ipc/README.md`); `--prefix` / `--root` select an isolated iceoryx2 domain
//! (tests use one each), `--service` another service name.

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use anyhow::{Context, bail};
use clap::{Subcommand, ValueEnum};
use serde_json::json;

use super::latency::Latencies;
use tracker_ipc::replay::parse_csv;
use tracker_ipc::transport::{OperatorPublisher, TipPublisher, TipSubscriber};
use tracker_ipc::{
    CommandKind, Delivery, DevicePoints, IpcSettings, Operator, Source, TrackedTip, ipc, now_ns,
};

/// Arguments of `hmmarl tracker`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

/// Where the iceoryx2 services live.
#[derive(Debug, clap::Args)]
struct Domain {
    /// iceoryx2 resource prefix (shared-memory names); the default is iceoryx2's own.
    #[arg(long, default_value = "iox2_")]
    prefix: String,
    /// iceoryx2 root directory (service and node files).
    #[arg(long, default_value = "/tmp/iceoryx2/")]
    root: PathBuf,
    /// Service name (default: the message kind's standard name).
    #[arg(long)]
    service: Option<String>,
}

impl Domain {
    fn settings(&self) -> IpcSettings {
        IpcSettings {
            prefix: self.prefix.clone(),
            root_path: self.root.clone(),
            ..IpcSettings::default()
        }
    }
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum SourceArg {
    Camera,
    Fluoroscopy,
    Simulation,
}

#[derive(Debug, Clone, Copy, ValueEnum)]
enum OperatorArg {
    Start,
    Pause,
    Resume,
    Retract,
    Abort,
    Heartbeat,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Print tip samples as they arrive, then their rate, latency and losses.
    Echo {
        #[command(flatten)]
        domain: Domain,
        /// Stop after this many valid samples.
        #[arg(long)]
        count: Option<u64>,
        /// Stop after this many seconds.
        #[arg(long)]
        duration_s: Option<f64>,
        /// Report the stream stale after this long without a valid sample, ms.
        #[arg(long, default_value_t = 500)]
        stale_ms: u64,
        /// One JSON object per line instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Publish the points of a recorded CSV file at their time stamps.
    Replay {
        /// Recording (format: crates/tracker-ipc/README.md).
        file: PathBuf,
        #[command(flatten)]
        domain: Domain,
        /// Source written into the samples.
        #[arg(long, value_enum, default_value = "simulation")]
        source: SourceArg,
        /// Image-plane width, mm.
        #[arg(long, default_value_t = 200.0)]
        image_width_mm: f32,
        /// Image-plane height, mm.
        #[arg(long, default_value_t = 200.0)]
        image_height_mm: f32,
        /// Playback speed factor (2 = twice as fast).
        #[arg(long, default_value_t = 1.0)]
        speed: f64,
        /// Wait this long for a subscriber before sending (0: do not wait).
        #[arg(long, default_value_t = 5.0)]
        wait_subscriber_s: f64,
    },
    /// Fit the tracker -> C-arm image-plane homography to fiducial correspondences and write the
    /// calibration file (formats: crates/control/README.md).
    Calibrate {
        /// CSV of correspondences: `tracker_x,tracker_y,image_x_mm,image_y_mm`, >= 4 rows.
        points: PathBuf,
        /// Calibration file to write (TOML).
        #[arg(long)]
        out: PathBuf,
        /// Refuse a fit whose largest residual exceeds this, mm.
        #[arg(long, default_value_t = 1.0)]
        max_residual_mm: f64,
        /// Print the fit report as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Send one operator command to the controller.
    Operator {
        /// The command.
        #[arg(value_enum)]
        command: OperatorArg,
        #[command(flatten)]
        domain: Domain,
        /// Sequence number of the command.
        #[arg(long, default_value_t = 0)]
        sequence: u64,
        /// Fail unless a subscriber (the controller) is connected within this time, s.
        #[arg(long, default_value_t = 2.0)]
        wait_subscriber_s: f64,
    },
}

/// Runs `hmmarl tracker`.
pub fn run(args: Args) -> anyhow::Result<()> {
    tracker_ipc::iceoryx2::prelude::set_log_level_from_env_or(
        tracker_ipc::iceoryx2::prelude::LogLevel::Error,
    );
    match args.command {
        Command::Echo {
            domain,
            count,
            duration_s,
            stale_ms,
            json,
        } => echo(&domain, count, duration_s, stale_ms, json),
        Command::Replay {
            file,
            domain,
            source,
            image_width_mm,
            image_height_mm,
            speed,
            wait_subscriber_s,
        } => replay(
            &file,
            &domain,
            source,
            [image_width_mm, image_height_mm],
            speed,
            wait_subscriber_s,
        ),
        Command::Operator {
            command,
            domain,
            sequence,
            wait_subscriber_s,
        } => operator(command, &domain, sequence, wait_subscriber_s),
        Command::Calibrate {
            points,
            out,
            max_residual_mm,
            json,
        } => calibrate(&points, &out, max_residual_mm, json),
    }
}

fn calibrate(points: &Path, out: &Path, max_residual_mm: f64, json: bool) -> anyhow::Result<()> {
    if !(max_residual_mm.is_finite() && max_residual_mm > 0.0) {
        bail!("--max-residual-mm must be a positive number, got {max_residual_mm}");
    }
    let text = std::fs::read_to_string(points)
        .with_context(|| format!("cannot read {}", points.display()))?;
    let pts = control::calibration::parse_correspondences(&text, &points.display().to_string())?;
    let cal = control::Calibration::fit(&pts)
        .with_context(|| format!("{}: cannot fit a homography", points.display()))?;
    let fit = cal.fit.expect("a fitted calibration has a fit report");
    // Per-point residuals: the operator needs to see which fiducial is off, not only the RMS.
    let residuals: Vec<f64> = pts
        .iter()
        .map(|p| {
            cal.to_image(p.tracker)
                .map(|m| ((m[0] - p.image_mm[0]).powi(2) + (m[1] - p.image_mm[1]).powi(2)).sqrt())
                .unwrap_or(f64::INFINITY)
        })
        .collect();
    if json {
        println!(
            "{}",
            json!({
                "correspondences": fit.correspondences,
                "rms_mm": fit.rms_mm,
                "max_mm": fit.max_mm,
                "residuals_mm": residuals,
                "out": out.display().to_string(),
            })
        );
    } else {
        println!("{} correspondences", fit.correspondences);
        for (i, (p, r)) in pts.iter().zip(&residuals).enumerate() {
            println!(
                "  {i:>3}: tracker ({:.2}, {:.2}) -> image ({:.3}, {:.3}) mm: residual {r:.3} mm",
                p.tracker[0], p.tracker[1], p.image_mm[0], p.image_mm[1]
            );
        }
        println!(
            "residual: rms {:.3} mm, max {:.3} mm",
            fit.rms_mm, fit.max_mm
        );
    }
    if fit.max_mm > max_residual_mm {
        bail!(
            "largest residual {:.3} mm exceeds --max-residual-mm {max_residual_mm}: check the fiducials (nothing written)",
            fit.max_mm
        );
    }
    std::fs::write(out, cal.to_toml_string())
        .with_context(|| format!("cannot write {}", out.display()))?;
    if !json {
        println!("wrote {}", out.display());
    }
    Ok(())
}

fn seconds(name: &str, value: f64) -> anyhow::Result<Duration> {
    Duration::try_from_secs_f64(value)
        .with_context(|| format!("--{name} must be a non-negative number of seconds, got {value}"))
}

fn device_json(d: &DevicePoints) -> serde_json::Value {
    json!({ "points_mm": d.points_mm(), "confidence": d.confidence })
}

fn tip_json(tip: &TrackedTip) -> serde_json::Value {
    json!({
        "sequence": tip.sequence,
        "capture_time_ns": tip.capture_time_ns,
        "source": tip.source.name(),
        "image_size_mm": tip.image_size_mm,
        "guidewire": device_json(&tip.guidewire),
        "catheter": device_json(&tip.catheter),
    })
}

/// Sample ages in nanoseconds, 1 ns to an hour (older ones count as an hour), to 3 significant
/// digits: fixed memory however long `echo` runs.
fn echo(
    domain: &Domain,
    count: Option<u64>,
    duration_s: Option<f64>,
    stale_ms: u64,
    json: bool,
) -> anyhow::Result<()> {
    let settings = domain.settings();
    let service = domain.service.as_deref().unwrap_or(&settings.tip_service);
    let mut sub =
        TipSubscriber::<ipc::Service>::new(&settings, service, Duration::from_millis(stale_ms))
            .with_context(|| format!("cannot subscribe to {service:?}"))?;
    eprintln!("listening on {service:?} (prefix {:?})", settings.prefix);
    let start = Instant::now();
    let end = duration_s
        .map(|d| seconds("duration-s", d))
        .transpose()?
        .map(|d| start + d);
    // Ctrl-C (or SIGTERM) is the usual way to stop watching: end the loop and print the
    // summary rather than die without it. The loop wakes at least every 200 ms to see it.
    let interrupted = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    {
        let interrupted = interrupted.clone();
        ctrlc::set_handler(move || interrupted.store(true, std::sync::atomic::Ordering::SeqCst))
            .context("installing the SIGINT/SIGTERM handler")?;
    }
    let mut ages = Latencies::new();
    let mut first_last: Option<(Instant, Instant)> = None;
    let mut was_stale = false;
    loop {
        if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
            eprintln!("interrupted");
            break;
        }
        if count.is_some_and(|n| sub.stats().received >= n) {
            break;
        }
        let now = Instant::now();
        let timeout = match end {
            Some(end) if now >= end => break,
            Some(end) => (end - now).min(Duration::from_millis(200)),
            None => Duration::from_millis(200),
        };
        let delivery = match sub.wait(timeout) {
            Ok(d) => d,
            Err(e) => {
                // The signal also interrupts iceoryx2's wait (an error); the handler, which
                // runs on its own thread, may set the flag a moment later.
                let deadline = Instant::now() + Duration::from_millis(200);
                while !interrupted.load(std::sync::atomic::Ordering::SeqCst)
                    && Instant::now() < deadline
                {
                    std::thread::sleep(Duration::from_millis(5));
                }
                if interrupted.load(std::sync::atomic::Ordering::SeqCst) {
                    continue;
                }
                return Err(e.into());
            }
        };
        match delivery {
            Delivery::Sample(r) => {
                was_stale = false;
                let t = Instant::now();
                first_last = Some((first_last.map_or(t, |(f, _)| f), t));
                let age_us = r.info.age.as_secs_f64() * 1e6;
                ages.record(r.info.age);
                if json {
                    let mut v = tip_json(&r.value);
                    v["age_us"] = json!(age_us);
                    v["gap"] = json!(r.info.gap);
                    v["out_of_order"] = json!(r.info.out_of_order);
                    v["new_publisher"] = json!(r.info.new_publisher);
                    v["from_future"] = json!(r.info.from_future);
                    println!("{v}");
                } else {
                    let tip = &r.value;
                    println!(
                        "#{seq} {src} age {age_us:.1} us{future} gw {gw:?} cath {cath:?}{gap}{ooo}{new}",
                        seq = tip.sequence,
                        src = tip.source.name(),
                        gw = tip.guidewire.points_mm(),
                        cath = tip.catheter.points_mm(),
                        // Age 0 alone would read as "fresh"; the producer's clock is ahead.
                        future = if r.info.from_future {
                            " (stamped in the future)"
                        } else {
                            ""
                        },
                        gap = if r.info.gap > 0 {
                            format!(" (gap {})", r.info.gap)
                        } else {
                            String::new()
                        },
                        ooo = if r.info.out_of_order {
                            " (out of order)"
                        } else {
                            ""
                        },
                        new = if r.info.new_publisher {
                            " (new publisher)"
                        } else {
                            ""
                        },
                    );
                }
            }
            Delivery::Rejected { sequence, reason } => {
                if json {
                    println!(
                        "{}",
                        json!({"rejected": {"sequence": sequence, "reason": reason.to_string()}})
                    );
                } else {
                    println!("#{sequence} rejected: {reason}");
                }
            }
            Delivery::Stale { silent_for, .. } => {
                if !was_stale {
                    eprintln!(
                        "stale: no valid sample for {:.0} ms",
                        silent_for.as_secs_f64() * 1e3
                    );
                    was_stale = true;
                }
            }
            Delivery::Timeout => {}
        }
    }
    let stats = sub.stats();
    let [p50, p99, max] = ages.summary_us();
    let rate_hz = match first_last {
        Some((f, l)) if stats.received > 1 && l > f => {
            (stats.received - 1) as f64 / (l - f).as_secs_f64()
        }
        _ => 0.0,
    };
    eprintln!(
        "received {} rejected {} missing {} out-of-order {} future-stamped {} publishers {} \
         rate {:.1} Hz age p50 {p50:.1} us p99 {p99:.1} us max {max:.1} us",
        stats.received,
        stats.rejected,
        stats.missing,
        stats.out_of_order,
        stats.from_future,
        stats.publishers_seen,
        rate_hz,
    );
    if let Some(n) = count
        && stats.received < n
    {
        bail!("received {} of {n} samples", stats.received);
    }
    Ok(())
}

fn replay(
    file: &PathBuf,
    domain: &Domain,
    source: SourceArg,
    image_size_mm: [f32; 2],
    speed: f64,
    wait_subscriber_s: f64,
) -> anyhow::Result<()> {
    if !(speed.is_finite() && speed > 0.0) {
        bail!("--speed must be a positive number, got {speed}");
    }
    let text =
        std::fs::read_to_string(file).with_context(|| format!("cannot read {}", file.display()))?;
    let rows = parse_csv(&text).with_context(|| format!("{}", file.display()))?;
    let source = match source {
        SourceArg::Camera => Source::Camera,
        SourceArg::Fluoroscopy => Source::Fluoroscopy,
        SourceArg::Simulation => Source::Simulation,
    };
    let settings = domain.settings();
    let service = domain.service.as_deref().unwrap_or(&settings.tip_service);
    let publisher = TipPublisher::<ipc::Service>::new(&settings, service)
        .with_context(|| format!("cannot publish on {service:?}"))?;
    let wait = seconds("wait-subscriber-s", wait_subscriber_s)?;
    if !wait.is_zero() && !publisher.wait_for_subscribers(1, wait) {
        bail!("no subscriber on {service:?} within {wait_subscriber_s} s");
    }
    let start = Instant::now();
    for (i, row) in rows.iter().enumerate() {
        let due = start + Duration::from_secs_f64(row.t_s / speed);
        let now = Instant::now();
        if due > now {
            std::thread::sleep(due - now);
        }
        publisher.publish(&TrackedTip {
            sequence: i as u64,
            capture_time_ns: now_ns(),
            source,
            image_size_mm,
            guidewire: row.guidewire,
            catheter: row.catheter,
        })?;
    }
    eprintln!(
        "replayed {} samples from {} in {:.3} s",
        rows.len(),
        file.display(),
        start.elapsed().as_secs_f64()
    );
    Ok(())
}

fn operator(
    command: OperatorArg,
    domain: &Domain,
    sequence: u64,
    wait_subscriber_s: f64,
) -> anyhow::Result<()> {
    let kind = match command {
        OperatorArg::Start => CommandKind::Start,
        OperatorArg::Pause => CommandKind::Pause,
        OperatorArg::Resume => CommandKind::Resume,
        OperatorArg::Retract => CommandKind::Retract,
        OperatorArg::Abort => CommandKind::Abort,
        OperatorArg::Heartbeat => CommandKind::Heartbeat,
    };
    let settings = domain.settings();
    let service = domain
        .service
        .as_deref()
        .unwrap_or(&settings.operator_service);
    let publisher = OperatorPublisher::<ipc::Service>::new(&settings, service)
        .and_then(|p| p.with_acknowledgements())
        .with_context(|| format!("cannot publish on {service:?}"))?;
    let wait = seconds("wait-subscriber-s", wait_subscriber_s)?;
    // A command nobody hears must not look delivered: the operator has to know.
    if !publisher.wait_for_subscribers(1, wait) {
        bail!(
            "no controller is listening on {service:?} (waited {wait_subscriber_s} s); command not sent"
        );
    }
    let command = Operator {
        sequence,
        issue_time_ns: now_ns(),
        kind,
        override_velocity: [0.0; 4],
    };
    // Unread samples vanish with their publisher, so wait for the receipt before exiting.
    if !publisher.publish_acknowledged(&command, wait.max(Duration::from_millis(500)))? {
        bail!(
            "{} was sent on {service:?} but no subscriber confirmed it (is the controller's \
             operator subscriber acknowledging?)",
            kind.name()
        );
    }
    eprintln!(
        "{} (sequence {sequence}) delivered on {service:?}",
        kind.name()
    );
    Ok(())
}
