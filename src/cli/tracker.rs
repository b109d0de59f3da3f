//! `hmmarl tracker ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl tracker`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl tracker`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
