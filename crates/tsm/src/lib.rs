//! TSM = task selection module of HM-MARL (hierarchical modular multi-agent reinforcement
//! learning): it chains the sub-task agents (A1, A2R/L, A3R/L) along a long navigation task.
//!
//! The crate is pure: it takes an anatomy, a projection and tracked points and returns values;
//! it reads no clock, does no I/O and has no randomness. The same code runs in simulation (fed by
//! the simulator's fluoroscopy tracking) and in the robot loop (fed by the camera tracker).
//!
//! Per control step:
//! 1. [`Localiser::update`] turns the three tracked 2-D points into a node of the [`TreeGraph`]
//!    (continuity along the tree, never the simulator's 3-D truth);
//! 2. [`Tsm::decide`] turns that node into a [`Decision`]: the active stage and agent, the target
//!    for its observation, and whether a switch happened (then the agent's hidden state resets);
//! 3. [`Hierarchy::act`] applies the decision to the [`Agent`]s.
#![warn(missing_docs)]

mod agent;
mod error;
mod graph;
mod localise;
mod machine;

pub use agent::{Agent, AgentError, AgentFailure, Hierarchy};
pub use error::TsmError;
pub use graph::{Node, NodeId, TreeGraph, TreePosition};
pub use localise::{Localisation, Localiser, LocaliserConfig, Projection};
pub use machine::{Decision, Plan, Stage, Switch, SwitchKind, Target, Tsm, TsmConfig};
