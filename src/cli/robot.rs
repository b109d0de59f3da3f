//! `hmmarl robot ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl robot`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl robot`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
