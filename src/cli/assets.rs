//! `hmmarl assets list`: what the binary carries, so that it runs alone on a robot PC.
//!
//! Built in: the shipped HM-MARL-1 policies (the copies `rehearse` uses when
//! `assets/policies/hm-marl-1` is not on disk), the study robot's model, the anatomies (the
//! generator's presets, identical to `assets/vessels/*.json`), the device sets and the
//! rehearsal camera's calibration. Files given on the command line override each.

use clap::Subcommand;
use serde_json::json;

/// `hmmarl assets` subcommands.
#[derive(Debug, Subcommand)]
pub enum Command {
    /// List the built-in assets.
    List {
        /// Print JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Runs `hmmarl assets`.
pub fn run(command: Command) -> anyhow::Result<()> {
    let Command::List { json: as_json } = command;
    let mut policies = Vec::new();
    for (name, bytes) in super::rehearse::embedded_policies() {
        let policy = policy_runtime::Policy::from_bytes(bytes)
            .map_err(|e| anyhow::anyhow!("built-in policy {name}: {e}"))?;
        let m = policy.metadata();
        policies.push(json!({
            "name": name,
            "bytes": bytes.len(),
            "task": m.provenance.task,
            "exploration_steps": m.provenance.exploration_steps,
            "lstm_hidden": m.lstm_hidden_size,
            "mlp": m.mlp_layers,
            "overridden_by": format!("{}/{name}.safetensors", super::rehearse::DEFAULT_AGENTS),
        }));
    }
    let robot = gcode::RobotModel::study_robot();
    let anatomies: Vec<_> = vessel_tree::generator::PRESETS
        .iter()
        .map(|p| json!({"name": p.name, "arch_type": format!("{:?}", p.arch_type)}))
        .collect();
    let report = json!({
        "policies": policies,
        "robot": {"name": robot.name, "overridden_by": "--robot FILE"},
        "anatomies": anatomies,
        "devices": rod_sim::device::PRESETS,
        "camera_homography": super::rehearse::camera_homography_rows(),
    });
    if as_json {
        println!("{}", serde_json::to_string_pretty(&report)?);
        return Ok(());
    }
    println!("built-in assets of hmmarl {}:", env!("CARGO_PKG_VERSION"));
    println!("policies (HM-MARL-1; used when assets/policies/hm-marl-1 is not on disk):");
    for p in &policies {
        println!(
            "  {:4} {:>8} bytes  task {}, {} exploration steps, LSTM {}, MLP {}",
            p["name"].as_str().unwrap_or(""),
            p["bytes"],
            p["task"].as_str().unwrap_or(""),
            p["exploration_steps"],
            p["lstm_hidden"],
            p["mlp"],
        );
    }
    println!("robot model: {} (--robot FILE overrides)", robot.name);
    println!(
        "anatomies (generated on demand, identical to assets/vessels/<name>.json): {}",
        vessel_tree::generator::PRESETS
            .iter()
            .map(|p| p.name)
            .collect::<Vec<_>>()
            .join(", ")
    );
    println!(
        "device sets: {} (--devices FILE overrides)",
        rod_sim::device::PRESETS.join(", ")
    );
    println!(
        "rehearsal camera: 3.2 px/mm, y down, isocentre at (1024, 768) px of a 2048 x 3072 frame"
    );
    Ok(())
}
