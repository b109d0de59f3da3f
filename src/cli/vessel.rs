//! `hmmarl vessel ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl vessel`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl vessel`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
