//! The running episode's state and its start: `NavEnv::reset` / `reset_on` draw the anatomy,
//! the randomisation, the start state and the targets from the seed and build the perception.

use std::collections::VecDeque;
use std::sync::Arc;

use nalgebra::Point3;
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{Simulator, SolveStatus, TubeNetwork};
use tsm::{Decision, Localiser, NodeId, Plan, Stage, Target, Tsm};
use vessel_tree::augment::{AugmentRanges, Augmentation};

use control::Perception;

use crate::observation::{OBSERVATION_LEN, ObservationBuilder};
use crate::reward::EpisodeEnd;
use crate::{NavError, SubTask, Task};

use super::start::{StartKey, make_start_state};
use super::step::StepInfo;
use super::tracking::{CArmProjection, Tracker};
use super::truth::{Scratch, follow_truth, localisation_agrees, tip_stage};
use super::world::{World, node_of, p3, target_at, v3};
use super::{Mode, NavEnv};

/// The running episode.
pub(super) struct Episode {
    pub(super) task: Task,
    pub(super) seed: u64,
    /// Index of the episode's anatomy in [`NavEnv::anatomies`].
    pub(super) anatomy: usize,
    pub(super) world: Arc<World>,
    pub(super) sim: Simulator<TubeNetwork>,
    pub(super) tracker: Tracker,
    /// Localiser, TSM and observation builder: the control pipeline's perception, the same
    /// code the robot loop runs.
    pub(super) perception: Perception<CArmProjection>,
    /// The HM plan's machine, used only to say which sub-task's part of the route the true tip
    /// is in (also in SA mode, whose own plan has one stage).
    pub(super) regions: Tsm,
    pub(super) stage_tasks: Vec<SubTask>,
    pub(super) final_target: Target,
    pub(super) decision: Decision,
    pub(super) steps: u32,
    pub(super) initial_path_mm: f64,
    pub(super) remaining_path_mm: f64,
    pub(super) max_wall_force_n: f64,
    pub(super) agreeing_steps: u32,
    pub(super) switches: u32,
    pub(super) end: Option<EpisodeEnd>,
    pub(super) last_tracked: [[f64; 2]; 3],
    /// The node the devices started at (the localiser's search seed).
    pub(super) start_node: NodeId,
    /// The latest observation (the reset's, then each step's).
    pub(super) last_observation: [f32; OBSERVATION_LEN],
    /// The latest step's info (at the reset: step 0, the start's localisation and decision).
    pub(super) last_info: StepInfo,
    /// The 3-D truth node of the tip, followed with continuity.
    pub(super) truth: NodeId,
    pub(super) scratch: Scratch,
    /// The stall guard ([`crate::EnvOptions::stall_guard`]), its verdict on the latest tracked
    /// frame, and the wire axis: the commanded wire advance summed over the steps (a slipping
    /// drive still turns).
    pub(super) stall: Option<(control::StallGuard, bool, f64)>,
}

impl NavEnv {
    /// Starts an episode of `task` drawn from `seed` (anatomy, start point, targets,
    /// randomisation).
    pub fn reset(&mut self, task: Task, seed: u64) -> Result<[f32; OBSERVATION_LEN], NavError> {
        let anatomy = match self.bases.len() {
            1 => 0,
            n => stream(seed, ANATOMY_STREAM).random_range(0..n),
        };
        self.reset_on(task, seed, anatomy)
    }

    /// Starts an episode of `task` drawn from `seed` on anatomy `anatomy` (an index into
    /// [`Self::anatomies`]) instead of the drawn one.
    pub fn reset_on(
        &mut self,
        task: Task,
        seed: u64,
        anatomy: usize,
    ) -> Result<[f32; OBSERVATION_LEN], NavError> {
        let o = &self.options;
        let r = o.randomisation;
        let base = self
            .bases
            .get(anatomy)
            .ok_or_else(|| NavError::Unpaired {
                what: "an anatomy index with the environment's anatomies".into(),
                left: anatomy.to_string(),
                right: format!("{} anatomies", self.bases.len()),
            })?
            .clone();
        // Independent streams per purpose, so switching one option does not shift the others.
        let stream = |k: u64| stream(seed, k);
        let world = if r.augment_anatomy {
            let aug = Augmentation::draw(seed ^ 0xA116, &AugmentRanges::default());
            let name = format!("{}-aug{seed}", base.tree.name());
            let tree = aug
                .apply(&base.tree, name)
                .map_err(|source| NavError::Augment {
                    anatomy: base.tree.name().to_owned(),
                    source: source.into(),
                })?;
            Arc::new(World::new(tree, &o.carm, o.mouth_search)?)
        } else {
            base
        };
        let spec = world.catalogue.episode(task, o.split, seed);
        let mut physics = stream(1);
        let mut params = o.sim;
        if let Some([lo, hi]) = r.friction_range {
            params.friction_coefficient = draw(&mut physics, lo, hi);
        }
        let mut devices = o.devices.clone();
        if let Some([lo, hi]) = r.stiffness_scale_range {
            let k = draw(&mut physics, lo, hi);
            for d in [&mut devices.guidewire, &mut devices.catheter] {
                d.stiffness.shaft_bending_stiffness_n_mm2 *= k;
                d.stiffness.tip_bending_stiffness_n_mm2 *= k;
            }
        }
        let mut sim = Simulator::new(world.network.clone(), devices, params);
        let start_node = match &spec.start {
            None => world.graph.insertion(),
            Some(p) => {
                let node = node_of(&world, p)?;
                let key = StartKey {
                    anatomy,
                    region: spec.task.stages()[0].start_region().map(str::to_owned),
                    point: p.index,
                };
                let state = self.start_cache.state(key, r.physics_is_fixed(), || {
                    make_start_state(&mut sim, &world.graph, node, o)
                })?;
                sim.restore(&state).map_err(|source| NavError::Restore {
                    anatomy: world.tree.name().to_owned(),
                    source,
                })?;
                node
            }
        };
        let stage_tasks: Vec<SubTask> = task.stages().to_vec();
        let targets: Vec<Target> = spec
            .targets
            .iter()
            .map(|p| node_of(&world, p).and_then(|n| target_at(&world, n, p)))
            .collect::<Result<_, _>>()?;
        let final_target = *targets.last().expect("every task has a stage");
        let hm_stages: Vec<Stage> = stage_tasks
            .iter()
            .zip(&targets)
            .map(|(s, t)| Stage {
                name: s.name().to_owned(),
                agent: s.index(),
                target: *t,
            })
            .collect();
        let tree_err = |source| NavError::Tree {
            anatomy: world.tree.name().to_owned(),
            source,
        };
        let hm_plan = Plan::new(&world.graph, hm_stages).map_err(tree_err)?;
        let plan = match o.mode {
            Mode::Hm => hm_plan.clone(),
            Mode::Sa => Plan::new(
                &world.graph,
                vec![Stage {
                    name: task.name().to_owned(),
                    agent: 0,
                    target: final_target,
                }],
            )
            .map_err(tree_err)?,
        };
        let regions = Tsm::new(world.graph.clone(), hm_plan, o.tsm).map_err(tree_err)?;
        let tsm = Tsm::new(world.graph.clone(), plan, o.tsm).map_err(tree_err)?;
        let carm = o.carm;
        let projection = move |p: &Point3<f64>| carm.project(v3(p));
        // A compliant wall lets the tip press out beyond the nominal lumen the graph holds.
        let mut config = o.localiser;
        config.wall_yield_fraction = config
            .wall_yield_fraction
            .max(o.devices.wall.largest_yield_fraction());
        let mut localiser =
            Localiser::new(world.graph.clone(), &projection, config).map_err(tree_err)?;
        localiser.reset(Some(start_node)).map_err(tree_err)?;
        localiser
            .set_route(Some(final_target.node))
            .map_err(tree_err)?;
        let mut tracker = Tracker {
            carm,
            noise_mm: r.tracking_noise_mm,
            latency: r.tracking_latency_frames as usize,
            drop_probability: r.dropped_frame_probability,
            buffer: VecDeque::new(),
            last: None,
            rng: stream(2),
        };
        let tracked = tracker.observe(&sim.tracking_points());
        let mut perception = Perception::new(
            localiser,
            tsm,
            ObservationBuilder::new(world.bounds),
            CArmProjection(carm),
        );
        let first = perception.start(&tracked).map_err(tree_err)?;
        let node = first.localisation.node;
        let decision = first.decision;
        let obs = first.observation;
        let mut scratch = Scratch::default();
        let tip = p3(sim.tracking_points()[0]);
        let truth = follow_truth(&world.graph, start_node, &tip, &mut scratch);
        let initial = world.graph.distance_mm(truth, final_target.node);
        let localisation_agrees =
            localisation_agrees(&world.graph, node, truth, &tip, &mut scratch);
        let tip_stage = tip_stage(&regions, stage_tasks.len(), truth);
        let info = StepInfo {
            step: 0,
            remaining_path_mm: initial,
            path_ratio: if initial > 0.0 { 1.0 } else { 0.0 },
            wall_force_n: 0.0,
            max_wall_force_n: 0.0,
            device_force_n: [0.0; 2],
            slipped: [false; 2],
            wall_displacement_mm: 0.0,
            tip_region: stage_tasks[tip_stage],
            active: match o.mode {
                Mode::Hm => stage_tasks[decision.stage],
                Mode::Sa => stage_tasks[tip_stage],
            },
            success: false,
            failure: None,
            localisation_agrees,
            truth_node: truth,
            decision: decision.clone(),
            // No solve has run in this episode yet (a start state is restored as it was).
            solver_status: SolveStatus::Converged,
            tracked,
            stall_held: false,
        };
        // Checked when the environment was made (`NavEnv::with_anatomies`).
        let stall = o
            .stall_guard
            .and_then(|c| control::StallGuard::new(c).ok())
            .map(|mut guard| {
                guard.observe(0.0, tracked[0]);
                (guard, false, 0.0)
            });
        self.episode = Some(Episode {
            task,
            seed,
            anatomy,
            world,
            sim,
            tracker,
            perception,
            regions,
            stage_tasks,
            final_target,
            decision,
            steps: 0,
            initial_path_mm: initial,
            remaining_path_mm: initial,
            max_wall_force_n: 0.0,
            agreeing_steps: 0,
            switches: 0,
            end: None,
            last_tracked: tracked,
            start_node,
            last_observation: obs,
            last_info: info,
            truth,
            scratch,
            stall,
        });
        Ok(obs)
    }
}

/// The random stream `k` of episode `seed` (one per purpose: physics, tracking, anatomy).
fn stream(seed: u64, k: u64) -> ChaCha8Rng {
    ChaCha8Rng::seed_from_u64(seed ^ (k.wrapping_mul(0x9E37_79B9_7F4A_7C15)))
}

/// The stream that draws a multi-anatomy environment's anatomy (1: physics, 2: tracking).
const ANATOMY_STREAM: u64 = 3;

fn draw(rng: &mut ChaCha8Rng, lo: f64, hi: f64) -> f64 {
    if hi > lo {
        rng.random_range(lo..=hi)
    } else {
        lo
    }
}
