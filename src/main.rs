//! `hmmarl`: the one binary of the project (CLI, configuration, clock and wiring).
//!
//! Each subcommand group lives in its own module under `src/cli/` and delegates to the library
//! crates; this file only parses arguments, sets up logging and turns errors into one clear line.

use clap::{Parser, Subcommand};

use hmmarl::cli;

/// Hierarchical modular multi-agent RL (HM-MARL) for autonomous endovascular navigation.
#[derive(Debug, Parser)]
#[command(name = "hmmarl", version, about, long_about = None)]
struct Cli {
    /// Default (no subcommand): `rehearse`, one real-time rehearsal of A12L on the phantom.
    #[command(subcommand)]
    command: Option<Command>,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Vessel anatomies: generate, inspect, augment, import, fuse, mesh, plot.
    Vessel(cli::vessel::Args),
    /// Guidewire + catheter simulator: replay action scripts, benchmark.
    Sim(cli::sim::Args),
    /// Exported agent policies: inspect, benchmark.
    Policy(cli::policy::Args),
    /// G-code robot: check the board, jog an axis, run a simulated firmware.
    Robot(cli::robot::Args),
    /// Tracker IPC: echo samples, replay recordings, send operator commands.
    Tracker(cli::tracker::Args),
    /// Evaluation of agents (HM-MARL or single agent) on the study's tasks; statistics.
    Eval(cli::eval::Args),
    Rehearse(cli::rehearse::Args),
    /// The navigation loop on the robot PC: tracker and operator over iceoryx2, the board on a
    /// serial port, status published, everything recorded.
    Run(cli::run::Args),
    /// Re-run a rehearsal's recording (MCAP) through the controller and check every output.
    Replay(cli::rehearse::ReplayArgs),
    /// What the binary carries built in (policies, robot model, anatomies, device sets).
    #[command(subcommand)]
    Assets(cli::assets::Command),
}

fn main() -> std::process::ExitCode {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("warn")),
        )
        .with_writer(std::io::stderr)
        .init();
    let cli = Cli::parse();
    let Some(command) = cli.command else {
        return finish(cli::rehearse::run(cli::rehearse::defaults()));
    };
    finish(match command {
        Command::Vessel(args) => cli::vessel::run(args),
        Command::Sim(args) => cli::sim::run(args),
        Command::Policy(args) => cli::policy::run(args),
        Command::Robot(args) => cli::robot::run(args),
        Command::Tracker(args) => cli::tracker::run(args),
        Command::Eval(args) => cli::eval::run(args),
        Command::Rehearse(args) => cli::rehearse::run(args),
        Command::Run(args) => cli::run::run(args),
        Command::Replay(args) => cli::rehearse::replay(args),
        Command::Assets(args) => cli::assets::run(args),
    })
}

fn finish(result: anyhow::Result<()>) -> std::process::ExitCode {
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(err) => {
            // One clear sentence (with its causes) instead of a panic or a backtrace.
            eprintln!("error: {err:#}");
            std::process::ExitCode::FAILURE
        }
    }
}
