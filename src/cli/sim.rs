//! `hmmarl sim ...` subcommands: replay an action script (`run`) and measure throughput (`bench`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use clap::Subcommand;
use rod_sim::scenarios;
use rod_sim::{Action, CArm, DeviceId, DeviceSet, SimParams, Simulator, TubeNetwork};
use vessel_tree::VesselTree;

/// Arguments of `hmmarl sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Replay an action script in an anatomy and write the tip/force trace as CSV.
    Run {
        /// Vessel tree file (JSON, see assets/vessels/README.md).
        #[arg(long)]
        anatomy: PathBuf,
        /// Action script (CSV, one control step per line: four finite numbers, the speeds
        /// wire_translation_mm_s, wire_rotation_deg_s, catheter_translation_mm_s,
        /// catheter_rotation_deg_s; `#` comments and blank lines are ignored; the first line may
        /// be exactly that header, comma-separated; speeds above the simulator's limits are
        /// clipped, with a warning).
        #[arg(long)]
        actions: PathBuf,
        /// Output trace (CSV).
        #[arg(long)]
        out: PathBuf,
        /// Device preset name (realistic, paper) or a device TOML file.
        #[arg(long, default_value = "realistic")]
        devices: String,
        /// Wall friction coefficient (default: the simulator's 0.1).
        #[arg(long)]
        friction: Option<f64>,
    },
    /// Control steps per second on the scenarios (one core).
    Bench {
        /// Anatomy for scenario (a) (default: assets/vessels/patient-01.json, else the generator's
        /// patient-01 preset).
        #[arg(long)]
        anatomy: Option<PathBuf>,
        /// Control steps timed per scenario.
        #[arg(long, default_value_t = 2000)]
        steps: u64,
        /// Machine-readable output.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `hmmarl sim`.
pub fn run(args: Args) -> Result<()> {
    match args.command {
        Command::Run {
            anatomy,
            actions,
            out,
            devices,
            friction,
        } => run_script(&anatomy, &actions, &out, &devices, friction),
        Command::Bench {
            anatomy,
            steps,
            json,
        } => bench(anatomy.as_deref(), steps, json),
    }
}

/// A device preset name or a device TOML file.
pub(crate) fn load_devices(spec: &str) -> Result<DeviceSet> {
    if let Some(set) = DeviceSet::preset(spec) {
        return Ok(set);
    }
    let path = Path::new(spec);
    if !path.exists() {
        bail!(
            "devices `{spec}` is neither a preset ({}) nor an existing file",
            rod_sim::device::PRESETS.join(", ")
        );
    }
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read device file {}", path.display()))?;
    Ok(DeviceSet::from_toml_str(
        &text,
        &path.display().to_string(),
    )?)
}

fn load_network(path: &Path) -> Result<TubeNetwork> {
    let tree = VesselTree::load(path)?;
    Ok(TubeNetwork::from_vessel_tree(&tree))
}

/// The one header an action script may start with (the `--actions` help documents it).
pub const ACTION_COLUMNS: [&str; 4] = [
    "wire_translation_mm_s",
    "wire_rotation_deg_s",
    "catheter_translation_mm_s",
    "catheter_rotation_deg_s",
];

/// One control step of an action script and the line it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct ScriptStep {
    /// 1-based line of the script.
    pub line: usize,
    /// Speeds: wire translation mm/s, wire rotation deg/s, catheter translation mm/s, catheter
    /// rotation deg/s.
    pub speeds: [f64; 4],
}

/// Parses an action script: lines of four finite numbers separated by commas; blank lines and
/// `#` comments (also after the numbers) are skipped; the first line may be the header
/// [`ACTION_COLUMNS`], exactly.
///
/// Each line is one CSV record, split by the `csv` crate (cells trimmed, quotes allowed) and typed
/// by serde; the lines are numbered here because the csv reader's positions leave out the
/// comment and blank lines it skips (see `tracker_ipc::replay`).
pub fn parse_actions(text: &str, file: &str) -> Result<Vec<ScriptStep>> {
    let mut out = Vec::new();
    let mut first = true;
    for (i, raw) in text.lines().enumerate() {
        let line_no = i + 1;
        let line = raw.split('#').next().unwrap_or("").trim();
        if line.is_empty() {
            continue;
        }
        let fields = action_cells(line)
            .with_context(|| format!("{file}:{line_no}: not one line of comma-separated cells"))?;
        // Only the documented header is skipped: any other line of words (a misspelt header,
        // `nan,nan,nan,nan`) is reported below rather than silently dropped.
        if std::mem::take(&mut first) && fields.iter().eq(ACTION_COLUMNS) {
            continue;
        }
        if fields.len() != 4 {
            bail!(
                "{file}:{line_no}: expected 4 comma-separated numbers ({}), found {} fields",
                ACTION_COLUMNS.join(", "),
                fields.len()
            );
        }
        let speeds: [f64; 4] = fields.deserialize(None).map_err(|err| {
            let k = match err.kind() {
                csv::ErrorKind::Deserialize { err, .. } => err.field(),
                _ => None,
            }
            .and_then(|k| usize::try_from(k).ok())
            .filter(|&k| k < 4);
            let Some(k) = k else {
                return anyhow::anyhow!("{file}:{line_no}: {err}");
            };
            let hint = if out.is_empty() {
                format!(
                    " (the only header allowed is `{}`)",
                    ACTION_COLUMNS.join(",")
                )
            } else {
                String::new()
            };
            anyhow::anyhow!(
                "{file}:{line_no}: column {} ({}): `{}` is not a number{hint}",
                k + 1,
                ACTION_COLUMNS[k],
                &fields[k]
            )
        })?;
        if let Some(k) = speeds.iter().position(|x| !x.is_finite()) {
            bail!(
                "{file}:{line_no}: column {} ({}): `{}` is not a finite number",
                k + 1,
                ACTION_COLUMNS[k],
                &fields[k]
            );
        }
        out.push(ScriptStep {
            line: line_no,
            speeds,
        });
    }
    if out.is_empty() {
        bail!("no actions in {file}");
    }
    Ok(out)
}

/// One line's CSV cells (trimmed). A line the csv reader reads as several records (a lone
/// carriage return inside it) is an error.
fn action_cells(line: &str) -> Result<csv::StringRecord> {
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(false)
        .trim(csv::Trim::All)
        .from_reader(line.as_bytes());
    let mut record = csv::StringRecord::new();
    reader.read_record(&mut record)?;
    if reader.read_record(&mut csv::StringRecord::new())? {
        bail!("a carriage return inside the line starts a second record");
    }
    Ok(record)
}

/// Warns once per axis about the steps the simulator will clip to its speed limits, so a
/// script that asks for more than the simulator does is not replayed as if it were obeyed.
fn warn_clipped(script: &[ScriptStep], params: &SimParams, file: &str) {
    let limits = [
        (params.max_translation_mm_s, "mm/s"),
        (params.max_rotation_deg_s, "deg/s"),
        (params.max_translation_mm_s, "mm/s"),
        (params.max_rotation_deg_s, "deg/s"),
    ];
    for (k, (limit, unit)) in limits.iter().enumerate() {
        let over: Vec<&ScriptStep> = script
            .iter()
            .filter(|s| s.speeds[k].abs() > limit.abs())
            .collect();
        if let Some(first) = over.first() {
            eprintln!(
                "warning: {file}: {} exceeds the simulator's limit of {limit} {unit} in {} of {} steps (first at line {}); those steps ran at the limit",
                ACTION_COLUMNS[k],
                over.len(),
                script.len(),
                first.line
            );
        }
    }
}

fn run_script(
    anatomy: &Path,
    actions: &Path,
    out: &Path,
    devices: &str,
    friction: Option<f64>,
) -> Result<()> {
    let devices = load_devices(devices)?;
    let text = std::fs::read_to_string(actions)
        .with_context(|| format!("cannot read action script {}", actions.display()))?;
    let script = parse_actions(&text, &actions.display().to_string())?;
    let network = load_network(anatomy)?;
    let mut params = SimParams::default();
    if let Some(mu) = friction {
        if !(mu.is_finite() && mu >= 0.0) {
            bail!("--friction must be a finite number >= 0, got {mu}");
        }
        params.friction_coefficient = mu;
    }
    warn_clipped(&script, &params, &actions.display().to_string());
    let script: Vec<Action> = script
        .iter()
        .map(|s| Action::from_speeds(s.speeds))
        .collect();
    let mut sim = Simulator::new(network, devices, params);
    let carm = CArm::default();
    let mut csv = String::from(
        "step,status,iterations,wire_insertion_mm,catheter_insertion_mm,wire_rotation_deg,catheter_rotation_deg,\
wire_tip_x_mm,wire_tip_y_mm,wire_tip_z_mm,catheter_tip_x_mm,catheter_tip_y_mm,catheter_tip_z_mm,\
max_contact_force_n,proximal_force_n,track0_u_mm,track0_v_mm,track1_u_mm,track1_v_mm,track2_u_mm,track2_v_mm\n",
    );
    for (k, a) in script.iter().enumerate() {
        let r = sim.step(a);
        let w = sim.tip_position(DeviceId::Guidewire);
        let c = sim.tip_position(DeviceId::Catheter);
        let t = sim.tracking_points().map(|p| carm.project(p));
        let _ = writeln!(
            csv,
            "{},{:?},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            k + 1,
            r.status,
            r.iterations,
            sim.insertion_mm(DeviceId::Guidewire),
            sim.insertion_mm(DeviceId::Catheter),
            sim.rotation_deg(DeviceId::Guidewire),
            sim.rotation_deg(DeviceId::Catheter),
            w.x,
            w.y,
            w.z,
            c.x,
            c.y,
            c.z,
            r.max_contact_force_n,
            r.proximal_force_n,
            t[0][0],
            t[0][1],
            t[1][0],
            t[1][1],
            t[2][0],
            t[2][1]
        );
    }
    std::fs::write(out, csv).with_context(|| format!("cannot write trace {}", out.display()))?;
    Ok(())
}

fn bench(anatomy: Option<&Path>, steps: u64, json: bool) -> Result<()> {
    let network = match anatomy {
        Some(p) => load_network(p)?,
        None => {
            let default = Path::new("assets/vessels/patient-01.json");
            if default.exists() {
                load_network(default)?
            } else {
                let preset = vessel_tree::generator::find_preset("patient-01")?;
                let tree = vessel_tree::generator::generate_preset(&preset)?;
                TubeNetwork::from_vessel_tree(&tree)
            }
        }
    };
    // Scenario (a) with the rigid wall (the devices' default) and with the compliant arterial
    // wall, from the same start, alternating in blocks of 100 steps so that a change of
    // machine speed hits both alike.
    let make = |wall: rod_sim::WallModel| {
        let mut devices = DeviceSet::preset("realistic").expect("preset");
        devices.wall = wall;
        scenarios::two_devices_to_carotid(network.clone(), devices, 700.0, "rica")
            .context("scenario (a): no route from the insertion to the rica in this anatomy")
    };
    let mut a = make(rod_sim::WallModel::RIGID)?;
    let mut ac = make(rod_sim::WallModel::arterial())?;
    let nodes_a = a.nodes().len();
    let ins_a = a.insertion_mm(DeviceId::Guidewire);
    let (mut ta, mut tc) = (0.0, 0.0);
    let (mut last_a, mut last_c) = (a.last_report(), ac.last_report());
    let mut k = 0;
    while k < steps {
        let block = (steps - k).min(100);
        for (sim, t, last) in [
            (&mut a, &mut ta, &mut last_a),
            (&mut ac, &mut tc, &mut last_c),
        ] {
            let t0 = Instant::now();
            for j in k..k + block {
                *last = sim.step(&scenarios::bench_action(j));
            }
            *t += t0.elapsed().as_secs_f64();
        }
        k += block;
    }
    let (sa, sc) = (steps as f64 / ta, steps as f64 / tc);
    let mut b = scenarios::wire_in_curved_tube();
    let nodes_b = b.nodes().len();
    let t0 = Instant::now();
    let last_b = scenarios::run_steps(&mut b, steps);
    let sb = steps as f64 / t0.elapsed().as_secs_f64();
    if json {
        println!(
            "{{\"a_two_devices_patient01\":{{\"steps_per_s\":{sa:.1},\"nodes\":{nodes_a},\"wire_insertion_mm\":{ins_a:.1},\"last_status\":\"{:?}\"}},\"a_compliant_wall\":{{\"steps_per_s\":{sc:.1},\"last_status\":\"{:?}\"}},\"compliant_over_rigid\":{:.3},\"b_wire_in_curved_tube\":{{\"steps_per_s\":{sb:.1},\"nodes\":{nodes_b},\"last_status\":\"{:?}\"}},\"steps\":{steps}}}",
            last_a.status,
            last_c.status,
            sc / sa,
            last_b.status
        );
    } else {
        println!(
            "(a) two devices, {ins_a:.0} mm inserted in patient-01, {nodes_a} nodes: {sa:.0} control steps/s (rigid wall), {sc:.0} (compliant wall, ratio {:.2})",
            sc / sa
        );
        println!("(b) single wire, {nodes_b} nodes, curved tube: {sb:.0} control steps/s");
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn action_lines_are_numbered_in_the_file_with_comments_and_quotes() {
        let text = "# a script\n\n\"10\", 0 ,0,0 # push\n  # pause\n0,0,0,0\n";
        let steps = parse_actions(text, "a.csv").unwrap();
        let lines: Vec<usize> = steps.iter().map(|s| s.line).collect();
        assert_eq!(lines, [3, 5]);
        assert_eq!(steps[0].speeds, [10.0, 0.0, 0.0, 0.0]);
        let err = parse_actions("0,0,0,0\n\n# c\n1,2,x,4\n", "a.csv").unwrap_err();
        assert_eq!(
            err.to_string(),
            "a.csv:4: column 3 (catheter_translation_mm_s): `x` is not a number"
        );
        let err = parse_actions("0,0,0,0\n1,2\r3,4\n", "a.csv").unwrap_err();
        assert!(format!("{err:#}").starts_with("a.csv:2: "), "{err:#}");
    }
}
