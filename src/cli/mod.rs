//! Subcommand groups of the `hmmarl` binary, one module each.

pub mod assets;
pub mod control_loop;
pub mod eval;
pub mod latency;
pub mod policy;
pub mod progress;
pub mod record;
pub mod rehearse;
pub mod robot;
pub mod run;
pub mod sim;
pub mod tracker;
pub mod vessel;
