//! `hmmarl eval ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl eval`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
