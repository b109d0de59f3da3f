//! `hmmarl policy ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl policy`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl policy`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
