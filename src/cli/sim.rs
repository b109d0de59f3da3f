//! `hmmarl sim ...` subcommands.

use clap::Subcommand;

/// Arguments of `hmmarl sim`.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {}

/// Runs `hmmarl sim`.
pub fn run(args: Args) -> anyhow::Result<()> {
    match args.command {}
}
