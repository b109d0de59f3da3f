//! Running evaluation episodes with the expert or with agents chained by the TSM.

use tsm::{Agent, Hierarchy};

use crate::{EpisodeRecord, Expert, NavEnv, NavError, Task};

/// Who drives the devices.
pub enum Controller<'a> {
    /// The privileged expert.
    Expert(&'a mut Expert),
    /// Agents (indexed by sub-task in HM mode; one agent in SA mode), chained by the TSM.
    Agents(&'a mut Hierarchy<Box<dyn Agent>>),
}

/// Runs one episode of `task` with `seed` to its end and returns its record. An agent error
/// ends the episode as a failure (`Failure::Agent`), it does not abort the evaluation.
pub fn run_episode(
    env: &mut NavEnv,
    task: Task,
    seed: u64,
    controller: &mut Controller<'_>,
) -> Result<EpisodeRecord, NavError> {
    let mut obs = env.reset(task, seed)?;
    match controller {
        Controller::Expert(e) => e.reset(),
        Controller::Agents(h) => h.reset_all(),
    }
    loop {
        let action = match controller {
            Controller::Expert(e) => env.act_expert(e)?,
            Controller::Agents(h) => {
                let decision = env.decision().ok_or(NavError::NoEpisode)?.clone();
                let mut a = [0.0f32; 4];
                match h.act(&decision, &obs, &mut a) {
                    Ok(()) => a,
                    Err(_) => [f32::NAN; 4],
                }
            }
        };
        let out = env.step(&action)?;
        obs = out.observation;
        if out.terminated || out.truncated {
            return env.record();
        }
    }
}
