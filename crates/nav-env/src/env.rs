//! Episodes on the rod simulator: `reset(task, seed)` and `step(action)`.
//!
//! Per step: the action (4 values in `[-1, 1]`) is scaled to the device limits and stepped; the
//! simulator's tracking points (leading tip, 2 mm, 4 mm) are projected with the C-arm, passed
//! through the tracking model (noise, latency, dropped frames); the TSM localises the tip from
//! them and decides the active stage and target; the observation is built from the tracked
//! points only. Reward, success, path ratio and wall force use the simulator's 3-D truth (they
//! are the experiment's measurements, never agent inputs).

use std::collections::{BTreeMap, VecDeque};
use std::sync::Arc;

use nalgebra::{Point3, Vector3};
use rand::{Rng, RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{
    Action, CArm, DeviceId, DeviceSet, SimParams, SimState, Simulator, SolveStatus, TubeNetwork, V3,
};
use serde::{Deserialize, Serialize};
use tsm::{
    Decision, Localiser, LocaliserConfig, NodeId, Plan, Stage, Target, TreeGraph, Tsm, TsmConfig,
};
use vessel_tree::VesselTree;
use vessel_tree::augment::{AugmentRanges, Augmentation};

use crate::expert::{Expert, ExpertConfig, PrivilegedView};
use control::{ActionScale, Perception};

use crate::observation::{BOUNDS_MARGIN, ImageBounds, OBSERVATION_LEN, ObservationBuilder};
use crate::render::{self, Frame, Scene, View};
use crate::reward::{
    EpisodeEnd, EpisodeLimits, Failure, RewardConfig, episode_end, target_reached,
};
use crate::{Catalogue, EpisodeRecord, NavError, RegionPoint, Split, SubTask, Task};

/// How the agents of a long task are organised.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Mode {
    /// HM-MARL: one agent per sub-task, chained by the TSM (intermediate targets).
    Hm,
    /// SA-RL: one agent for the whole task, aiming at the final target from the start.
    Sa,
}

/// Domain randomisation, all drawn from the episode seed. Defaults: everything off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Randomisation {
    /// Anatomy augmentation (the study's +-10 deg rotations, 0.7-1.3 height and width scale).
    pub augment_anatomy: bool,
    /// Wall friction coefficient range (`None`: the simulator's value).
    pub friction_range: Option<[f64; 2]>,
    /// Scale range of both devices' bending stiffness (`None`: 1).
    pub stiffness_scale_range: Option<[f64; 2]>,
    /// Standard deviation of Gaussian noise on each tracked image coordinate, mm.
    pub tracking_noise_mm: f64,
    /// Frames of tracking latency (the observation shows the image of `n` steps ago).
    pub tracking_latency_frames: u32,
    /// Probability that a frame is dropped (the last delivered points are repeated).
    pub dropped_frame_probability: f64,
}

impl Default for Randomisation {
    fn default() -> Self {
        Self {
            augment_anatomy: false,
            friction_range: None,
            stiffness_scale_range: None,
            tracking_noise_mm: 0.0,
            tracking_latency_frames: 0,
            dropped_frame_probability: 0.0,
        }
    }
}

impl Randomisation {
    fn physics_is_fixed(&self) -> bool {
        !self.augment_anatomy
            && self.friction_range.is_none()
            && self.stiffness_scale_range.is_none()
    }
}

/// Everything that configures an environment.
#[derive(Debug, Clone, PartialEq)]
pub struct EnvOptions {
    /// The two devices.
    pub devices: DeviceSet,
    /// Simulator settings (control period, speed limits, friction).
    pub sim: SimParams,
    /// Fluoroscopy view.
    pub carm: CArm,
    /// Reward coefficients.
    pub reward: RewardConfig,
    /// Truncation.
    pub limits: EpisodeLimits,
    /// Which half of the target points to draw from.
    pub split: Split,
    /// HM-MARL or single agent.
    pub mode: Mode,
    /// Domain randomisation.
    pub randomisation: Randomisation,
    /// Localisation tuning.
    pub localiser: LocaliserConfig,
    /// TSM hysteresis.
    pub tsm: TsmConfig,
    /// The expert (start states, `act_expert`).
    pub expert: ExpertConfig,
    /// A device penetrating the wall by more than this has left the tree (failure), mm.
    pub max_penetration_mm: f64,
    /// Steps the expert may take to produce a start state.
    pub start_state_steps: u32,
    /// rod-sim's mouth-wide lumen search (`TubeNetwork::with_mouth_search`, on by default):
    /// slow pushes can enter side branches. Off reproduces results made before it was the
    /// default.
    pub mouth_search: bool,
}

impl EnvOptions {
    /// The study's evaluation setting: realistic devices, default view, 1500 steps, eval split,
    /// HM-MARL, no randomisation.
    pub fn evaluation() -> Self {
        Self {
            devices: DeviceSet::preset("realistic")
                .expect("the realistic preset ships with rod-sim"),
            sim: SimParams::default(),
            carm: CArm::default(),
            reward: RewardConfig::default(),
            limits: EpisodeLimits::EVAL,
            split: Split::Eval,
            mode: Mode::Hm,
            randomisation: Randomisation::default(),
            localiser: LocaliserConfig::default(),
            tsm: TsmConfig::default(),
            expert: ExpertConfig::default(),
            max_penetration_mm: 3.0,
            start_state_steps: 1500,
            mouth_search: true,
        }
    }

    /// The study's training setting: as [`Self::evaluation`] with 200 steps and the train split.
    pub fn training() -> Self {
        Self {
            limits: EpisodeLimits::TRAIN,
            split: Split::Train,
            ..Self::evaluation()
        }
    }
}

/// The derived data of one (possibly augmented) anatomy.
#[derive(Debug, Clone)]
struct World {
    tree: VesselTree,
    graph: Arc<TreeGraph>,
    catalogue: Catalogue,
    network: TubeNetwork,
    bounds: ImageBounds,
}

impl World {
    fn new(tree: VesselTree, carm: &CArm, mouth_search: bool) -> Result<Self, NavError> {
        let anatomy = tree.name().to_owned();
        let graph = Arc::new(TreeGraph::new(&tree, 1.0).map_err(|source| NavError::Tree {
            anatomy: anatomy.clone(),
            source,
        })?);
        let catalogue = Catalogue::new(&tree)?;
        let branches = tree
            .branches()
            .iter()
            .map(|b| {
                (
                    b.name.clone(),
                    b.parent.clone(),
                    b.points_mm.iter().map(v3).collect(),
                    b.radii_mm.clone(),
                )
            })
            .collect();
        let ins = tree.insertion();
        let network = TubeNetwork::new(branches, v3(&ins.point_mm), v3v(&ins.direction))
            .map_err(|source| NavError::Network {
                anatomy: anatomy.clone(),
                source,
            })?
            .with_mouth_search(mouth_search);
        let bounds = ImageBounds::from_points(
            graph.nodes().iter().map(|n| carm.project(v3(&n.point_mm))),
            BOUNDS_MARGIN,
        )
        .map_err(|e| NavError::BadConfig {
            field: "image bounds extent",
            value: e.extent,
            why: "the projected anatomy must span a positive finite box in both axes",
        })?;
        Ok(Self {
            tree,
            graph,
            catalogue,
            network,
            bounds,
        })
    }
}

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
    /// of the two it is in turns on millimetres of depth that the image does not show. With
    /// 0.5 mm instead (the criterion before rod-sim's mouth-wide search became the default, when
    /// tips slid along the parent's wall across the mouths) the arch tasks agree 91-97 %
    /// (nav-env README, "Localisation").
    pub localisation_agrees: bool,
    /// Graph node nearest the simulator's 3-D tip (the truth localisation is scored against).
    pub truth_node: NodeId,
    /// The TSM's decision.
    pub decision: Decision,
    /// The solver's status.
    pub solver_status: SolveStatus,
    /// The tracked image points the observation was built from `[tip, 2 mm, 4 mm]` (f32
    /// precision, as a `TrackedTip` carries them).
    pub tracked: [[f64; 2]; 3],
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

/// The simulated tracker: projection, noise, latency, dropped frames.
#[derive(Debug, Clone)]
struct Tracker {
    carm: CArm,
    noise_mm: f64,
    latency: usize,
    drop_probability: f64,
    buffer: VecDeque<[[f64; 2]; 3]>,
    last: Option<[[f64; 2]; 3]>,
    rng: ChaCha8Rng,
}

impl Tracker {
    fn observe(&mut self, points: &[V3; 3]) -> [[f64; 2]; 3] {
        // Image coordinates travel as f32 (as in the tracker's `TrackedTip`), so simulation and
        // robot loop feed the observation builder the same numbers.
        let mut frame = points.map(|p| self.carm.project(p).map(|x| f64::from(x as f32)));
        if self.noise_mm > 0.0 {
            for p in &mut frame {
                p[0] = f64::from((p[0] + self.noise_mm * normal(&mut self.rng)) as f32);
                p[1] = f64::from((p[1] + self.noise_mm * normal(&mut self.rng)) as f32);
            }
        }
        self.buffer.push_back(frame);
        while self.buffer.len() > self.latency + 1 {
            self.buffer.pop_front();
        }
        let delayed = self.buffer[0];
        let dropped =
            self.drop_probability > 0.0 && self.rng.random::<f64>() < self.drop_probability;
        let out = match (dropped, self.last) {
            (true, Some(last)) => last,
            _ => delayed,
        };
        self.last = Some(out);
        out
    }
}

/// The simulator's command for an agent's action: each component clamped to [-1, 1] and
/// scaled by the simulator's full speeds (`control::ActionScale::simulator`, the one place
/// actions become speeds); `None` when a component is not finite.
pub fn simulator_action(params: &SimParams, action: &[f32; 4]) -> Option<Action> {
    let scale = ActionScale::simulator(params.max_translation_mm_s, params.max_rotation_deg_s);
    scale.to_speeds_clamped(action).map(Action::from_speeds)
}

/// The C-arm as the perception's projection (a named type: the episode stores it, and a
/// robot-loop controller built on an episode's perception carries it).
#[derive(Debug, Clone, Copy)]
pub struct CArmProjection(pub CArm);

impl tsm::Projection for CArmProjection {
    fn project(&self, point: &Point3<f64>) -> [f64; 2] {
        self.0.project(v3(point))
    }
}

struct Episode {
    task: Task,
    seed: u64,
    /// Index of the episode's anatomy in [`NavEnv::anatomies`].
    anatomy: usize,
    world: Arc<World>,
    sim: Simulator<TubeNetwork>,
    tracker: Tracker,
    /// Localiser, TSM and observation builder: the control pipeline's perception, the same
    /// code the robot loop runs.
    perception: Perception<CArmProjection>,
    /// The HM plan's machine, used only to say which sub-task's part of the route the true tip
    /// is in (also in SA mode, whose own plan has one stage).
    regions: Tsm,
    stage_tasks: Vec<SubTask>,
    final_target: Target,
    decision: Decision,
    steps: u32,
    initial_path_mm: f64,
    remaining_path_mm: f64,
    max_wall_force_n: f64,
    agreeing_steps: u32,
    switches: u32,
    end: Option<EpisodeEnd>,
    last_tracked: [[f64; 2]; 3],
    /// The node the devices started at (the localiser's search seed).
    start_node: NodeId,
    /// The latest observation (the reset's, then each step's).
    last_observation: [f32; OBSERVATION_LEN],
    /// The latest step's info (at the reset: step 0, the start's localisation and decision).
    last_info: StepInfo,
    /// The 3-D truth node of the tip, followed with continuity.
    truth: NodeId,
    scratch: Scratch,
}

/// The navigation environment of one anatomy, or of several with one drawn per episode.
pub struct NavEnv {
    options: EnvOptions,
    /// The anatomies (unaugmented), in the order given.
    bases: Vec<Arc<World>>,
    /// Start states by (anatomy index, start region (`None`: the insertion), point index), valid
    /// while physics is not randomised.
    start_cache: BTreeMap<(usize, Option<String>, usize), SimState>,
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
            start_cache: BTreeMap::new(),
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
                let key = (
                    anatomy,
                    spec.task.stages()[0].start_region().map(str::to_owned),
                    p.index,
                );
                let cached = if r.physics_is_fixed() {
                    self.start_cache.get(&key).cloned()
                } else {
                    None
                };
                let state = match cached {
                    Some(s) => s,
                    None => {
                        let s = make_start_state(&mut sim, &world.graph, node, o)?;
                        if r.physics_is_fixed() {
                            self.start_cache.insert(key, s.clone());
                        }
                        s
                    }
                };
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
        let mut localiser =
            Localiser::new(world.graph.clone(), &projection, o.localiser).map_err(tree_err)?;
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
        let truth = follow_truth(
            &world.graph,
            start_node,
            &p3(sim.tracking_points()[0]),
            &mut (Vec::new(), Vec::new()),
        );
        let initial = world.graph.distance_mm(truth, final_target.node);
        let mut scratch = (Vec::new(), Vec::new());
        let g = &world.graph;
        let tip = p3(sim.tracking_points()[0]);
        let localisation_agrees = g.distance_mm(node, truth) <= g.node(truth).radius_mm.max(5.0)
            || holds_tip(g, node, &tip, &mut scratch);
        let last = stage_tasks.len() - 1;
        let tip_stage = (0..last)
            .find(|&k| !regions.reached(k, truth))
            .unwrap_or(last);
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
        };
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
        });
        Ok(obs)
    }

    /// Steps the running episode with `action` (wire translation, wire rotation, catheter
    /// translation, catheter rotation; each in `[-1, 1]`, clamped).
    pub fn step(&mut self, action: &[f32; 4]) -> Result<StepOutput, NavError> {
        let o = &self.options;
        let e = self.episode.as_mut().ok_or(NavError::NoEpisode)?;
        if e.end.is_some() {
            return Err(NavError::NoEpisode);
        }
        let mut failure = None;
        let command = simulator_action(e.sim.params(), action).unwrap_or_else(|| {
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
        let agrees = g.distance_mm(loc.node, truth) <= g.node(truth).radius_mm.max(5.0)
            || holds_tip(g, loc.node, &tip, &mut e.scratch);
        if agrees {
            e.agreeing_steps += 1;
        }
        let obs = perceived.observation;
        let end = episode_end(reached, failure, e.steps, o.limits);
        e.end = end;
        e.last_observation = obs;
        let last = e.stage_tasks.len() - 1;
        let tip_stage = (0..last)
            .find(|&k| !e.regions.reached(k, truth))
            .unwrap_or(last);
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

fn privileged<'a>(
    sim: &Simulator<TubeNetwork>,
    graph: &'a TreeGraph,
    target: NodeId,
) -> PrivilegedView<'a> {
    let tip = p3(sim.tip_position(DeviceId::Guidewire));
    let catheter = p3(sim.tip_position(DeviceId::Catheter));
    let d = sim.tip_direction(DeviceId::Guidewire);
    let ins = sim.state().insertion_mm;
    let locate = |p: &Point3<f64>| {
        if p.coords.iter().all(|c| c.is_finite()) {
            route_node(graph, target, p)
        } else {
            graph.insertion()
        }
    };
    PrivilegedView {
        graph,
        target,
        wire_tip_mm: tip,
        wire_direction: Vector3::new(d.x, d.y, d.z),
        wire_node: locate(&tip),
        catheter_node: locate(&catheter),
        wire_rotation_deg: sim.rotation_deg(DeviceId::Guidewire),
        wire_inserted_mm: ins[0],
        catheter_inserted_mm: ins[1],
    }
}

/// Where a device tip is, for the expert: the node whose vessel holds the tip most centrally
/// (least distance from the node relative to its lumen radius), first among the nodes of the
/// route from the insertion to `target` that hold it, then, if the tip is in none of the
/// route's vessels, over the whole tree. Nearest nodes would not do: a side branch's first
/// nodes lie inside its parent's lumen (the branch centerlines start on the parent's
/// centerline), so a tip riding the arch's outer wall is nearer the left subclavian's first
/// node than the arch's centerline, yet it is in the arch; and the absolute clearance would
/// not either, since it keeps a tip already in a carotid's first centimetre in the wide arch.
fn route_node(graph: &TreeGraph, target: NodeId, tip: &Point3<f64>) -> NodeId {
    let route = std::iter::successors(Some(target), |&n| graph.proximal(n));
    match most_central(graph, route, tip) {
        Some(id)
            if (graph.node(id).point_mm - tip).norm()
                <= graph.node(id).radius_mm + ROUTE_TOLERANCE_MM =>
        {
            id
        }
        _ => most_central(graph, 0..graph.len(), tip).unwrap_or_else(|| graph.insertion()),
    }
}

/// Of `nodes`, the one whose vessel holds `tip` most centrally: least distance relative to
/// the node's lumen radius (ties: the lower node index).
fn most_central(
    graph: &TreeGraph,
    nodes: impl Iterator<Item = NodeId>,
    tip: &Point3<f64>,
) -> Option<NodeId> {
    let depth = |id: NodeId| (graph.node(id).point_mm - tip).norm() / graph.node(id).radius_mm;
    nodes.min_by(|&a, &b| depth(a).total_cmp(&depth(b)).then(a.cmp(&b)))
}

/// How far outside a route vessel's nominal radius a tip may be and still count as in it (the
/// graph's 1 mm resampling and the tapering between its nodes), mm.
const ROUTE_TOLERANCE_MM: f64 = 0.5;

/// How far outside the lumen of the vessel the localisation names the 3-D tip may be for the
/// localisation to count as right, mm (see [`StepInfo::localisation_agrees`]).
const AGREEMENT_TOLERANCE_MM: f64 = 2.0;

/// Drives the expert from the insertion to `node` and returns the snapshot once the wire tip is
/// inside the node's sphere; if the expert cannot get there within the step budget, places the
/// devices along the centerline route instead (`Simulator::place_along`).
fn make_start_state(
    sim: &mut Simulator<TubeNetwork>,
    graph: &TreeGraph,
    node: NodeId,
    o: &EnvOptions,
) -> Result<SimState, NavError> {
    let mut expert = Expert::new(o.expert);
    let centre = graph.node(node).point_mm;
    let radius = graph.node(node).radius_mm;
    for _ in 0..o.start_state_steps {
        let a = expert.act(&privileged(sim, graph, node));
        let Some(command) = simulator_action(sim.params(), &a) else {
            break;
        };
        sim.step(&command);
        let tip = p3(sim.vessel_position(sim.tip_position(DeviceId::Guidewire)));
        if target_reached(&tip, &centre, radius) {
            let mut s = sim.snapshot();
            s.steps = 0;
            return Ok(s);
        }
    }
    // Fallback: the route's centerline from the insertion, wire at the node, catheter 40 mm behind.
    let mut route = vec![node];
    while let Some(p) = graph.proximal(*route.last().expect("non-empty")) {
        route.push(p);
    }
    route.reverse();
    let path: Vec<V3> = route.iter().map(|&n| v3(&graph.node(n).point_mm)).collect();
    let depth = graph.depth_mm(node);
    let fresh = Simulator::new(sim.lumen().clone(), sim.devices().clone(), *sim.params());
    *sim = fresh;
    sim.place_along(
        &path,
        [depth, (depth - o.expert.catheter_lag_mm).max(0.0)],
        [0.0, 0.0],
    );
    let mut s = sim.snapshot();
    s.steps = 0;
    Ok(s)
}

/// Reusable buffers of `TreeGraph::within` (candidates, walk stack).
type Scratch = (Vec<(NodeId, f64)>, Vec<(NodeId, NodeId, f64)>);

/// Whether the vessel the localisation names holds the 3-D tip there: the tip lies inside the
/// lumen (radius + `AGREEMENT_TOLERANCE_MM`) of a node within max(5 mm, lumen radius) along the tree
/// of `node` (see [`StepInfo::localisation_agrees`]).
fn holds_tip(g: &TreeGraph, node: NodeId, tip: &Point3<f64>, scratch: &mut Scratch) -> bool {
    holds_tip_within(g, node, tip, AGREEMENT_TOLERANCE_MM, scratch)
}

/// [`holds_tip`] with the lumen widened by `tolerance_mm` instead.
fn holds_tip_within(
    g: &TreeGraph,
    node: NodeId,
    tip: &Point3<f64>,
    tolerance_mm: f64,
    scratch: &mut Scratch,
) -> bool {
    g.within(
        node,
        g.node(node).radius_mm.max(5.0),
        &mut scratch.0,
        &mut scratch.1,
    );
    scratch
        .0
        .iter()
        .any(|&(n, _)| (g.node(n).point_mm - tip).norm() <= g.node(n).radius_mm + tolerance_mm)
}

/// The node whose vessel holds the 3-D tip most centrally (least distance relative to the
/// lumen radius, the rule of [`route_node`]) among those within 30 mm along the tree of the
/// previous truth node (a device moves along the vessels; near a bifurcation the
/// Euclidean-nearest node can be in the other branch); the whole tree if the tip lies outside
/// every local candidate's lumen (by more than 1 mm).
fn follow_truth(
    g: &TreeGraph,
    previous: NodeId,
    tip: &Point3<f64>,
    scratch: &mut Scratch,
) -> NodeId {
    g.within(previous, 30.0, &mut scratch.0, &mut scratch.1);
    let best = most_central(g, scratch.0.iter().map(|&(n, _)| n), tip).unwrap_or(previous);
    if (g.node(best).point_mm - tip).norm() > g.node(best).radius_mm + 1.0 {
        most_central(g, 0..g.len(), tip).unwrap_or(previous)
    } else {
        best
    }
}

fn node_of(world: &World, p: &RegionPoint) -> Result<NodeId, NavError> {
    world
        .graph
        .node_at(&p.branch, p.arc_mm)
        .map_err(|source| NavError::Tree {
            anatomy: world.tree.name().to_owned(),
            source,
        })
}

fn target_at(world: &World, node: NodeId, p: &RegionPoint) -> Result<Target, NavError> {
    let mut t = Target::at_node(&world.graph, node).map_err(|source| NavError::Tree {
        anatomy: world.tree.name().to_owned(),
        source,
    })?;
    // The sphere sits exactly at the sampled point (the node is its 1 mm-grid neighbour).
    t.point_mm = p.point_mm;
    t.radius_mm = p.radius_mm;
    Ok(t)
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

/// Standard normal sample (rand_distr's ziggurat). The tracker draws it only with
/// `tracking_noise_mm > 0`, which is off by default, in evaluation and in every shipped training
/// file, so the change from Box-Muller (issue 15) moved no pinned figure.
fn normal(rng: &mut impl Rng) -> f64 {
    rand_distr::Distribution::sample(&rand_distr::StandardNormal, rng)
}

fn v3(p: &Point3<f64>) -> V3 {
    V3::new(p.x, p.y, p.z)
}

fn v3v(p: &Vector3<f64>) -> V3 {
    V3::new(p.x, p.y, p.z)
}

fn p3(p: V3) -> Point3<f64> {
    Point3::new(p.x, p.y, p.z)
}

/// N environments stepped together. Each is deterministic on its own seed; stepping them on
/// several threads (environments only, never inside one) gives the same results as stepping
/// them one after the other.
///
/// Generic over the element so that a binding can keep per-environment state beside each
/// [`NavEnv`] (its expert, its seed sequence) and still use the same threading
/// ([`Self::par_map`]); [`Self::reset`] and [`Self::step`] are for plain [`NavEnv`]s.
#[derive(Debug)]
pub struct VecEnv<E = NavEnv> {
    envs: Vec<E>,
}

impl<E: Send> VecEnv<E> {
    /// Wraps the environments.
    pub fn new(envs: Vec<E>) -> Self {
        Self { envs }
    }

    /// The environments.
    pub fn envs(&self) -> &[E] {
        &self.envs
    }

    /// The environments, mutable.
    pub fn envs_mut(&mut self) -> &mut [E] {
        &mut self.envs
    }

    /// Number of environments.
    pub fn len(&self) -> usize {
        self.envs.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.envs.is_empty()
    }

    /// `f(i, env_i)` for every environment, on up to `threads` scoped threads (contiguous
    /// chunks of environments, never one environment over threads), results in environment
    /// order. Each call sees only its own environment, so the results do not depend on
    /// `threads`.
    pub fn par_map<T, F>(&mut self, threads: usize, f: F) -> Vec<T>
    where
        T: Send,
        F: Fn(usize, &mut E) -> T + Sync,
    {
        let threads = threads.clamp(1, self.envs.len().max(1));
        if threads == 1 {
            return self
                .envs
                .iter_mut()
                .enumerate()
                .map(|(i, e)| f(i, e))
                .collect();
        }
        let chunk = self.envs.len().div_ceil(threads);
        let f = &f;
        std::thread::scope(|scope| {
            let handles: Vec<_> = self
                .envs
                .chunks_mut(chunk)
                .enumerate()
                .map(|(c, envs)| {
                    scope.spawn(move || {
                        envs.iter_mut()
                            .enumerate()
                            .map(|(k, e)| f(c * chunk + k, e))
                            .collect::<Vec<T>>()
                    })
                })
                .collect();
            handles
                .into_iter()
                .flat_map(|h| match h.join() {
                    Ok(v) => v,
                    // A panic in an environment is a bug, not an outcome: pass it on unchanged.
                    Err(payload) => std::panic::resume_unwind(payload),
                })
                .collect()
        })
    }
}

impl VecEnv<NavEnv> {
    /// Resets environment `i` with `episodes[i]` (task, seed).
    pub fn reset(
        &mut self,
        episodes: &[(Task, u64)],
    ) -> Result<Vec<[f32; OBSERVATION_LEN]>, NavError> {
        if episodes.len() != self.envs.len() {
            return Err(NavError::Unpaired {
                what: "environments and episodes".into(),
                left: self.envs.len().to_string(),
                right: episodes.len().to_string(),
            });
        }
        self.envs
            .iter_mut()
            .zip(episodes)
            .map(|(e, &(t, s))| e.reset(t, s))
            .collect()
    }

    /// Steps environment `i` with `actions[i]`, on up to `threads` threads.
    pub fn step(
        &mut self,
        actions: &[[f32; 4]],
        threads: usize,
    ) -> Result<Vec<StepOutput>, NavError> {
        if actions.len() != self.envs.len() {
            return Err(NavError::Unpaired {
                what: "environments and actions".into(),
                left: self.envs.len().to_string(),
                right: actions.len().to_string(),
            });
        }
        self.par_map(threads, |i, e| e.step(&actions[i]))
            .into_iter()
            .collect()
    }
}
