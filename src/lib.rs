//! The `hmmarl` binary's subcommands as a library: `src/main.rs` parses the command line and
//! calls into [`cli`]; the fuzz harness (`crates/fuzz`) reaches the binary's own parsers (action
//! scripts, recordings) through it.

pub mod cli;
