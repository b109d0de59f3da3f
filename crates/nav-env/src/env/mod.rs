//! Episodes on the rod simulator: `reset(task, seed)` and `step(action)`.
//!
//! Per step: the action (4 values in `[-1, 1]`) is scaled to the device limits and stepped; the
//! simulator's tracking points (leading tip, 2 mm, 4 mm) are projected with the C-arm, passed
//! through the tracking model (noise, latency, dropped frames); the TSM localises the tip from
//! them and decides the active stage and target; the observation is built from the tracked
//! points only. Reward, success, path ratio and wall force use the simulator's 3-D truth (they
//! are the experiment's measurements, never agent inputs).
//!
//! By idea: [`EnvOptions`] and the randomisation (`options`), the derived data of an anatomy
//! (`world`), the simulated tracker (`tracking`), the 3-D truth localisation (`truth`), start
//! states and their cache (`start`), the episode and its reset (`episode`), stepping and what a
//! step reports (`step`), and [`VecEnv`] (`vec_env`).

mod episode;
mod options;
mod start;
mod step;
mod tracking;
mod truth;
mod vec_env;
mod world;

pub use options::{EnvOptions, Mode, Randomisation};
pub use step::{StepInfo, StepOutput, simulator_action};
pub use tracking::CArmProjection;
pub use vec_env::VecEnv;

use std::sync::Arc;

use control::Perception;
use rod_sim::{DeviceId, Simulator, TubeNetwork};
use tsm::{Decision, NodeId, Target, TreeGraph};
use vessel_tree::VesselTree;

use crate::expert::Expert;
use crate::observation::{ImageBounds, OBSERVATION_LEN};
use crate::render::{self, Frame, Scene, View};
use crate::reward::EpisodeEnd;
use crate::{EpisodeRecord, NavError, Task};

use episode::Episode;
use start::StartCache;
use truth::privileged;
use world::{World, v3};

/// The navigation environment of one anatomy, or of several with one drawn per episode.
pub struct NavEnv {
    options: EnvOptions,
    /// The anatomies (unaugmented), in the order given.
    bases: Vec<Arc<World>>,
    /// Start states, kept while physics is not randomised.
    start_cache: StartCache,
    episode: Option<Episode>,
}

impl std::fmt::Debug for NavEnv {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("NavEnv")
            .field("anatomies", &self.anatomies())
            .field("cached_start_states", &self.start_cache.len())
            .finish_non_exhaustive()
    }
}

impl NavEnv {
    /// An environment on `tree` with `options`.
    pub fn new(tree: VesselTree, options: EnvOptions) -> Result<Self, NavError> {
        Self::with_anatomies(vec![tree], options)
    }

    /// An environment on several anatomies: each episode runs on one of them, drawn uniformly
    /// from the episode seed (its own random stream, so the draw shifts no other random choice)
    /// unless [`Self::reset_on`] names it. With one anatomy nothing is drawn: the same episodes
    /// as [`Self::new`], bit for bit.
    pub fn with_anatomies(trees: Vec<VesselTree>, options: EnvOptions) -> Result<Self, NavError> {
        if trees.is_empty() {
            return Err(NavError::Unpaired {
                what: "an environment with its anatomies".into(),
                left: "at least 1 anatomy".into(),
                right: "none".into(),
            });
        }
        let r = &options.randomisation;
        let check = |field, value: f64, ok: bool| {
            if ok && value.is_finite() {
                Ok(())
            } else {
                Err(NavError::BadConfig {
                    field,
                    value,
                    why: "out of range",
                })
            }
        };
        check(
            "tracking_noise_mm",
            r.tracking_noise_mm,
            r.tracking_noise_mm >= 0.0,
        )?;
        check(
            "dropped_frame_probability",
            r.dropped_frame_probability,
            (0.0..1.0).contains(&r.dropped_frame_probability),
        )?;
        check(
            "max_penetration_mm",
            options.max_penetration_mm,
            options.max_penetration_mm > 0.0,
        )?;
        if let Some(c) = options.stall_guard {
            check("stall_guard.advance_mm", c.advance_mm, c.advance_mm > 0.0)?;
            check(
                "stall_guard.min_tip_motion_mm",
                c.min_tip_motion_mm,
                c.min_tip_motion_mm > 0.0 && c.min_tip_motion_mm < c.advance_mm,
            )?;
        }
        for (field, range) in [
            ("friction_range", r.friction_range),
            ("stiffness_scale_range", r.stiffness_scale_range),
        ] {
            if let Some([lo, hi]) = range {
                check(field, lo, lo >= 0.0 && hi >= lo && hi.is_finite())?;
            }
        }
        let bases = trees
            .into_iter()
            .map(|tree| World::new(tree, &options.carm, options.mouth_search).map(Arc::new))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Self {
            options,
            bases,
            start_cache: StartCache::default(),
            episode: None,
        })
    }

    /// The options.
    pub fn options(&self) -> &EnvOptions {
        &self.options
    }

    /// Name of the running episode's (unaugmented) anatomy, or of the first anatomy before the
    /// first reset.
    pub fn anatomy(&self) -> &str {
        self.bases[self.episode.as_ref().map_or(0, |e| e.anatomy)]
            .tree
            .name()
    }

    /// Names of the anatomies, in the order given (the indices of [`Self::reset_on`]).
    pub fn anatomies(&self) -> Vec<&str> {
        self.bases.iter().map(|b| b.tree.name()).collect()
    }

    /// Index of the running episode's anatomy in [`Self::anatomies`].
    pub fn episode_anatomy(&self) -> Option<usize> {
        self.episode.as_ref().map(|e| e.anatomy)
    }

    /// Seed of the running episode.
    pub fn episode_seed(&self) -> Option<u64> {
        self.episode.as_ref().map(|e| e.seed)
    }

    /// The task of the running episode.
    pub fn episode_task(&self) -> Option<Task> {
        self.episode.as_ref().map(|e| e.task)
    }

    /// The latest observation of the running episode (the reset's before the first step).
    pub fn observation(&self) -> Option<&[f32; OBSERVATION_LEN]> {
        self.episode.as_ref().map(|e| &e.last_observation)
    }

    /// The running episode's perception (localiser, TSM, observation builder) as it stands:
    /// a clone, restarted, runs the same pipeline on the same frames (the robot loop's
    /// `control::Controller` is tested against the environment this way).
    pub fn perception(&self) -> Option<&Perception<CArmProjection>> {
        self.episode.as_ref().map(|e| &e.perception)
    }

    /// The node the running episode's devices started at (where its localiser began).
    pub fn start_node(&self) -> Option<NodeId> {
        self.episode.as_ref().map(|e| e.start_node)
    }

    /// The latest step's info of the running episode; after a reset, the start's (step 0, path
    /// ratio 1, no force, the start's localisation and TSM decision).
    pub fn info(&self) -> Option<&StepInfo> {
        self.episode.as_ref().map(|e| &e.last_info)
    }

    /// The fluoroscopy view of the running episode's anatomy, `width x height` pixels (see
    /// [`crate::render`]).
    pub fn render_view(&self, width: u32, height: u32) -> Result<View, NavError> {
        View::new(&self.image_bounds(), width, height)
    }

    /// The anatomy layer of the running episode's (possibly augmented) anatomy in `view`. It
    /// changes only with the anatomy, so a caller may keep it and draw each step's overlay on a
    /// copy.
    pub fn render_anatomy(&self, view: &View) -> Frame {
        render::anatomy(self.tree(), &self.options.carm, view)
    }

    /// Draws the running episode's devices, target and tracked points onto `frame`.
    pub fn render_overlay(&self, frame: &mut Frame, view: &View) -> Result<(), NavError> {
        let e = self.episode.as_ref().ok_or(NavError::NoEpisode)?;
        let carm = &self.options.carm;
        let project = |id| -> Vec<[f64; 2]> {
            e.sim
                .device_nodes(id)
                .iter()
                .map(|&p| carm.project(p))
                .collect()
        };
        let (wire, catheter) = (project(DeviceId::Guidewire), project(DeviceId::Catheter));
        let devices = e.sim.devices();
        let target = &e.decision.target;
        render::overlay(
            frame,
            view,
            &Scene {
                guidewire: &wire,
                catheter: &catheter,
                guidewire_radius_mm: devices.guidewire.outer_radius_mm(),
                catheter_radius_mm: devices.catheter.outer_radius_mm(),
                target: (carm.project(v3(&target.point_mm)), target.radius_mm),
                tracked: e.last_tracked,
            },
        );
        Ok(())
    }

    /// The whole fluoroscopy frame of the running episode (anatomy, devices, the active target,
    /// the tracked points), `width x height` pixels.
    pub fn render(&self, width: u32, height: u32) -> Result<Frame, NavError> {
        let view = self.render_view(width, height)?;
        let mut frame = self.render_anatomy(&view);
        self.render_overlay(&mut frame, &view)?;
        Ok(frame)
    }

    /// The vessel tree of the running episode (augmented if augmentation is on), or the first
    /// anatomy's before the first reset.
    pub fn tree(&self) -> &VesselTree {
        self.episode
            .as_ref()
            .map_or(&self.bases[0].tree, |e| &e.world.tree)
    }

    /// The observation's normalisation box of the running episode's (possibly augmented)
    /// anatomy, or of the base anatomy before the first reset.
    pub fn image_bounds(&self) -> ImageBounds {
        self.episode
            .as_ref()
            .map_or(self.bases[0].bounds, |e| e.world.bounds)
    }

    /// Number of cached start states.
    pub fn cached_start_states(&self) -> usize {
        self.start_cache.len()
    }

    /// The expert's action for the running episode (it reads the 3-D state: privileged). It
    /// aims at the TSM's current target, so in HM mode it follows the same stages as the agents.
    pub fn act_expert(&self, expert: &mut Expert) -> Result<[f32; 4], NavError> {
        let e = self.episode.as_ref().ok_or(NavError::NoEpisode)?;
        Ok(expert.act(&privileged(&e.sim, &e.world.graph, e.decision.target.node)))
    }

    /// The graph of the running episode's anatomy (or the base anatomy's before a reset).
    pub fn graph(&self) -> &Arc<TreeGraph> {
        self.episode
            .as_ref()
            .map_or(&self.bases[0].graph, |e| &e.world.graph)
    }

    /// The current TSM decision.
    pub fn decision(&self) -> Option<&Decision> {
        self.episode.as_ref().map(|e| &e.decision)
    }

    /// The final target of the running episode's task (the last stage's).
    pub fn final_target(&self) -> Option<&Target> {
        self.episode.as_ref().map(|e| &e.final_target)
    }

    /// The simulator of the running episode (read-only; for tests and tools).
    pub fn simulator(&self) -> Option<&Simulator<TubeNetwork>> {
        self.episode.as_ref().map(|e| &e.sim)
    }

    /// The record of the running (normally finished) episode.
    pub fn record(&self) -> Result<EpisodeRecord, NavError> {
        let e = self.episode.as_ref().ok_or(NavError::NoEpisode)?;
        Ok(EpisodeRecord {
            task: e.task.name().to_owned(),
            anatomy: self.bases[e.anatomy].tree.name().to_owned(),
            seed: e.seed,
            end: e.end.unwrap_or(EpisodeEnd::Timeout),
            steps: e.steps,
            procedure_time_s: f64::from(e.steps) * e.sim.params().control_dt_s,
            initial_path_mm: e.initial_path_mm,
            remaining_path_mm: e.remaining_path_mm,
            max_wall_force_n: e.max_wall_force_n,
            switches: e.switches,
            localisation_agreement: if e.steps > 0 {
                f64::from(e.agreeing_steps) / f64::from(e.steps)
            } else {
                1.0
            },
            final_observation: Some(e.last_observation.to_vec()),
        })
    }
}
