//! One step: the action to the simulator, the truth, reward and end, the tracked frame through
//! the perception to the next observation, and what the step reports.

use rod_sim::{Action, SimParams, SolveStatus};
use serde::{Deserialize, Serialize};
use tsm::{Decision, NodeId};

use control::ActionScale;

use crate::observation::OBSERVATION_LEN;
use crate::reward::{Failure, episode_end, target_reached};
use crate::{EpisodeEnd, NavError, SubTask};

use super::truth::{follow_truth, localisation_agrees, tip_stage};
use super::world::p3;
use super::{Mode, NavEnv};

/// What a step reports besides observation and reward.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StepInfo {
    /// Steps taken in this episode.
    pub step: u32,
    /// Centerline distance from the tip to the final target, mm.
    pub remaining_path_mm: f64,
    /// remaining / initial path length.
    pub path_ratio: f64,
    /// Largest wall contact force this step, N.
    pub wall_force_n: f64,
    /// Largest wall contact force so far in the episode, N.
    pub max_wall_force_n: f64,
    /// Axial force each device's drive exerts this step, N (guidewire, catheter; positive:
    /// pushing in; rod-sim's `StepReport::device_force_n`).
    pub device_force_n: [f64; 2],
    /// Whether each device slipped in its drive this step (its drive would have had to push or
    /// pull harder than its grip, `SimParams::drive_grip_n`).
    pub slipped: [bool; 2],
    /// Largest radial yield of the compliant vessel wall this step, mm.
    pub wall_displacement_mm: f64,
    /// Sub-task whose part of the route the (true) tip is in.
    pub tip_region: SubTask,
    /// Active stage of the TSM and its sub-task.
    pub active: SubTask,
    /// Whether the final target was reached.
    pub success: bool,
    /// Failure, if the episode failed.
    pub failure: Option<Failure>,
    /// Whether the 2-D localisation agreed with the 3-D truth this step: the localised node
    /// (`decision.tip_node`) is within max(5 mm, lumen radius) along the tree of `truth_node`,
    /// or the vessel it names holds the 3-D tip there to within 2 mm (the tip lies inside the
    /// lumen, radius + `AGREEMENT_TOLERANCE_MM`, of a node within max(5 mm, lumen radius) along
    /// the tree of the localised node). The second clause is for a branch's mouth: its first
    /// 10-20 mm lie inside the parent's lumen, so a tip there is in both vessels, and a tip
    /// pushed into the mouth sits up to 2 mm past the parent's wall while its image is still
    /// inside the parent's (the branch leaves the parent partly along the viewing axis): which
    /// of the two it is in turns on millimetres of depth that the image does not show (figures
    /// under the stricter 0.5 mm: nav-env README, "Localisation agreement").
    pub localisation_agrees: bool,
    /// Graph node whose vessel holds the simulator's 3-D tip most centrally, searched near the
    /// previous step's (the truth the localisation is scored against; nav-env README, "Per
    /// step").
    pub truth_node: NodeId,
    /// The TSM's decision.
    pub decision: Decision,
    /// The solver's status.
    pub solver_status: SolveStatus,
    /// The tracked image points the observation was built from `[tip, 2 mm, 4 mm]` (f32
    /// precision, as a `TrackedTip` carries them).
    pub tracked: [[f64; 2]; 3],
    /// Whether the stall guard ([`crate::EnvOptions::stall_guard`]) held this step's advance
    /// (the action asked to advance a device while the guard reported a stall).
    #[serde(default)]
    pub stall_held: bool,
}

/// One step's result (Gymnasium style).
#[derive(Debug, Clone, PartialEq)]
pub struct StepOutput {
    /// The observation for the next action.
    pub observation: [f32; OBSERVATION_LEN],
    /// Reward of this step.
    pub reward: f64,
    /// Ended by success or failure.
    pub terminated: bool,
    /// Ended by the step limit.
    pub truncated: bool,
    /// Details.
    pub info: StepInfo,
}

/// The simulator's command for an agent's action: each component clamped to [-1, 1] and
/// scaled by the simulator's full speeds (`control::ActionScale::simulator`, the one place
/// actions become speeds); `None` when a component is not finite.
pub fn simulator_action(params: &SimParams, action: &[f32; 4]) -> Option<Action> {
    let scale = ActionScale::simulator(params.max_translation_mm_s, params.max_rotation_deg_s);
    scale.to_speeds_clamped(action).map(Action::from_speeds)
}

impl NavEnv {
    /// Steps the running episode with `action` (wire translation, wire rotation, catheter
    /// translation, catheter rotation; each in `[-1, 1]`, clamped).
    pub fn step(&mut self, action: &[f32; 4]) -> Result<StepOutput, NavError> {
        let o = &self.options;
        let e = self.episode.as_mut().ok_or(NavError::NoEpisode)?;
        if e.end.is_some() {
            return Err(NavError::NoEpisode);
        }
        let mut failure = None;
        // The robot loop's stall guard: while stalled, no translation may advance.
        let mut held = *action;
        let mut stall_held = false;
        if let Some((_, true, _)) = e.stall {
            for i in [0, 2] {
                if held[i] > 0.0 {
                    held[i] = 0.0;
                    stall_held = true;
                }
            }
        }
        let command = simulator_action(e.sim.params(), &held).unwrap_or_else(|| {
            failure = Some(Failure::Agent);
            Action::default()
        });
        let report = e.sim.step(&command);
        e.steps += 1;
        let points = e.sim.tracking_points();
        if !points.iter().all(|p| p.is_finite()) || !report.max_contact_force_n.is_finite() {
            failure = failure.or(Some(Failure::Simulator));
        } else if report.max_penetration_mm > o.max_penetration_mm {
            failure = failure.or(Some(Failure::LeftTree));
        }
        let g = &e.world.graph;
        let tip = p3(points[0]);
        let truth = if tip.coords.iter().all(|c| c.is_finite()) {
            follow_truth(g, e.truth, &tip, &mut e.scratch)
        } else {
            e.truth
        };
        e.truth = truth;
        let remaining = g.distance_mm(truth, e.final_target.node);
        // The target is a place in the vessel: a tip pressing a compliant wall outwards is there
        // when its position with the wall's yield taken out is.
        let in_vessel = p3(e.sim.vessel_position(points[0]));
        let reached = failure.is_none()
            && target_reached(
                &in_vessel,
                &e.final_target.point_mm,
                e.final_target.radius_mm,
            );
        let reward = o.reward.reward(e.remaining_path_mm, remaining, reached);
        e.remaining_path_mm = remaining;
        let force = if report.max_contact_force_n.is_finite() {
            report.max_contact_force_n
        } else {
            0.0
        };
        e.max_wall_force_n = e.max_wall_force_n.max(force);
        let tracked = if points.iter().all(|p| p.is_finite()) {
            e.tracker.observe(&points)
        } else {
            e.last_tracked
        };
        e.last_tracked = tracked;
        if let Some((guard, stalled, axis)) = e.stall.as_mut() {
            *axis += command.guidewire.translation_mm_s * e.sim.params().control_dt_s;
            *stalled = matches!(
                guard.observe(*axis, tracked[0]),
                control::Stall::Stalled { .. }
            );
        }
        let tree_err = |source| NavError::Tree {
            anatomy: e.world.tree.name().to_owned(),
            source,
        };
        let perceived = e.perception.step(&tracked, action).map_err(tree_err)?;
        let loc = perceived.localisation;
        let decision = perceived.decision;
        if decision.switch.is_some() {
            e.switches += 1;
        }
        let agrees = localisation_agrees(g, loc.node, truth, &tip, &mut e.scratch);
        if agrees {
            e.agreeing_steps += 1;
        }
        let obs = perceived.observation;
        let end = episode_end(reached, failure, e.steps, o.limits);
        e.end = end;
        e.last_observation = obs;
        let tip_stage = tip_stage(&e.regions, e.stage_tasks.len(), truth);
        let active = match o.mode {
            Mode::Hm => e.stage_tasks[decision.stage],
            Mode::Sa => e.stage_tasks[tip_stage],
        };
        let info = StepInfo {
            step: e.steps,
            remaining_path_mm: remaining,
            path_ratio: if e.initial_path_mm > 0.0 {
                remaining / e.initial_path_mm
            } else {
                0.0
            },
            wall_force_n: force,
            max_wall_force_n: e.max_wall_force_n,
            device_force_n: report.device_force_n,
            slipped: report.slipped,
            wall_displacement_mm: report.max_wall_displacement_mm,
            tip_region: e.stage_tasks[tip_stage],
            active,
            success: reached,
            failure,
            localisation_agrees: agrees,
            truth_node: truth,
            decision: decision.clone(),
            solver_status: report.status,
            tracked,
            stall_held,
        };
        e.decision = decision;
        e.last_info = info.clone();
        Ok(StepOutput {
            observation: obs,
            reward,
            terminated: end.is_some_and(EpisodeEnd::terminated),
            truncated: end.is_some_and(EpisodeEnd::truncated),
            info,
        })
    }
}
