//! The navigation environment for Python: `NativeEnv` (one environment; `hmmarl.NavEnv` wraps
//! it as a `gymnasium.Env`) and `NativeVecEnv` (N environments stepped in Rust on several
//! threads with the GIL released, autoreset, results written into preallocated numpy arrays;
//! `hmmarl.VecNavEnv` wraps it as a `gymnasium.vector.VectorEnv`).
//!
//! Both run the same [`Slot`]: a `nav_env::NavEnv`, its privileged expert, and the sequence of
//! episode seeds. A seeded reset uses the seed as the episode seed (the same episode as
//! `hmmarl eval --seed S`), and seeds the sequence the following unseeded resets draw from.

use std::time::Instant;

use nav_env::render::Frame;
use nav_env::{
    EnvOptions, Expert, Failure, Mode, NavEnv, NavError, OBSERVATION_LEN, Randomisation,
    RewardConfig, Split, StepInfo, StepOutput, SubTask, Task, VecEnv,
};
use numpy::prelude::*;
use numpy::{Element, PyArray1, PyArray2, PyArray3};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rod_sim::{CArm, SolveStatus};
use serde::{Deserialize, Serialize};
use tsm::SwitchKind;

use crate::convert::{self, nav_error};
use crate::{EnvConfigError, EpisodeError};

/// Codes of `info["failure"]` in the vector env (-1: none).
pub(crate) const FAILURES: [&str; 3] = ["simulator", "left_tree", "agent"];
/// Codes of `info["solver_status"]` (rod-sim's severity order).
pub(crate) const SOLVER_STATUSES: [&str; 4] = [
    "converged",
    "iteration_limit",
    "line_search_stalled",
    "recovered",
];
/// Codes of `info["switch"]` (-1: no switch this step).
pub(crate) const SWITCHES: [&str; 3] = ["start", "advance", "regress"];

/// Task names in code order (`info["task"]` of the vector env indexes this).
pub(crate) fn task_names() -> Vec<&'static str> {
    Task::all().into_iter().map(Task::name).collect()
}

/// Sub-task names in code order (`tip_region`, `active`).
pub(crate) fn sub_task_names() -> Vec<&'static str> {
    SubTask::ALL.iter().map(|s| s.name()).collect()
}

/// The overlay colours of `render()`.
pub(crate) fn render_colours(py: Python<'_>) -> PyResult<Bound<'_, PyDict>> {
    use nav_env::render::*;
    let d = PyDict::new(py);
    for (k, v) in [
        ("background", BACKGROUND),
        ("lumen_darkest", LUMEN_DARKEST),
        ("catheter", CATHETER),
        ("guidewire", GUIDEWIRE),
        ("target", TARGET),
        ("tracked", TRACKED),
    ] {
        d.set_item(k, (v[0], v[1], v[2]))?;
    }
    Ok(d)
}

/// An environment's configuration as the Python `EnvConfig` sends it (every field, JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct EnvSpec {
    task: String,
    mode: String,
    anatomy: Vec<String>,
    split: String,
    devices: String,
    max_steps: Option<u32>,
    randomisation: Randomisation,
    reward: RewardConfig,
    friction: f64,
    substeps: u32,
    carm_lao_deg: f64,
    carm_cranial_deg: f64,
    mouth_search: bool,
    compliant_walls: bool,
    drive_grip_n: [f64; 2],
    /// The robot loop's stall guard, `[advance_mm, min_tip_motion_mm]` (absent: off).
    #[serde(default)]
    stall_guard: Option<[f64; 2]>,
    max_penetration_mm: f64,
    start_state_steps: u32,
    expert_in_info: bool,
    render_width: u32,
    render_height: u32,
}

impl Default for EnvSpec {
    /// The defaults of `hmmarl.EnvConfig` (checked against it in pytest).
    fn default() -> Self {
        let o = EnvOptions::training();
        Self {
            task: "A2R".into(),
            mode: "hm".into(),
            anatomy: vec!["patient-01".into()],
            split: "train".into(),
            devices: "realistic".into(),
            max_steps: None,
            randomisation: Randomisation::default(),
            reward: o.reward,
            friction: o.sim.friction_coefficient,
            substeps: o.sim.substeps,
            carm_lao_deg: o.carm.lao_deg,
            carm_cranial_deg: o.carm.cranial_deg,
            mouth_search: o.mouth_search,
            compliant_walls: false,
            drive_grip_n: o.sim.drive_grip_n,
            stall_guard: None,
            max_penetration_mm: o.max_penetration_mm,
            start_state_steps: o.start_state_steps,
            expert_in_info: false,
            render_width: 512,
            render_height: 512,
        }
    }
}

fn config_error(field: &str, value: impl std::fmt::Display, why: &str) -> PyErr {
    EnvConfigError::new_err(format!("option `{field}` = {value} is invalid: {why}"))
}

impl EnvSpec {
    fn parse(json: &str) -> PyResult<Self> {
        serde_json::from_str(json)
            .map_err(|err| EnvConfigError::new_err(format!("environment options: {err}")))
    }

    /// The task, the nav-env options and the anatomies.
    fn build(&self) -> PyResult<(Task, EnvOptions, Vec<vessel_tree::VesselTree>)> {
        let task: Task = self.task.parse().map_err(nav_error)?;
        let mut o = match self.split.as_str() {
            "train" => EnvOptions::training(),
            "eval" => EnvOptions::evaluation(),
            other => return Err(config_error("split", other, "expected `train` or `eval`")),
        };
        debug_assert_eq!(
            o.split,
            if self.split == "train" {
                Split::Train
            } else {
                Split::Eval
            }
        );
        o.mode = match self.mode.as_str() {
            "hm" => Mode::Hm,
            "sa" => Mode::Sa,
            other => return Err(config_error("mode", other, "expected `hm` or `sa`")),
        };
        if let Some(m) = self.max_steps {
            if m == 0 {
                return Err(config_error("max_steps", m, "must be at least 1"));
            }
            o.limits.max_steps = m;
        }
        o.devices = convert::devices(&self.devices)?;
        if self.compliant_walls {
            o.devices.wall = rod_sim::WallModel::arterial();
        }
        o.randomisation = self.randomisation;
        let r = &self.reward;
        for (field, v) in [
            ("reward.step_penalty", r.step_penalty),
            ("reward.path_coefficient_per_mm", r.path_coefficient_per_mm),
            ("reward.target_bonus", r.target_bonus),
        ] {
            if !v.is_finite() {
                return Err(config_error(field, v, "must be finite"));
            }
        }
        o.reward = self.reward;
        if !(self.friction.is_finite() && self.friction >= 0.0) {
            return Err(config_error("friction", self.friction, "must be >= 0"));
        }
        o.sim.friction_coefficient = self.friction;
        if !(1..=64).contains(&self.substeps) {
            return Err(config_error("substeps", self.substeps, "must be 1-64"));
        }
        o.sim.substeps = self.substeps;
        for (k, g) in self.drive_grip_n.iter().enumerate() {
            if !(g.is_finite() && *g >= 0.0) {
                return Err(config_error(
                    &format!("drive_grip_n[{k}]"),
                    g,
                    "must be >= 0 (0: no slipping)",
                ));
            }
        }
        o.sim.drive_grip_n = self.drive_grip_n;
        if let Some([advance, motion]) = self.stall_guard {
            let config = nav_env::StallConfig {
                advance_mm: advance,
                min_tip_motion_mm: motion,
            };
            config.validate().map_err(|e| {
                config_error(
                    "stall_guard",
                    format!("({advance}, {motion})"),
                    &format!("{e} (expected (advance_mm, min_tip_motion_mm))"),
                )
            })?;
            o.stall_guard = Some(config);
        }
        for (field, v) in [
            ("carm_lao_deg", self.carm_lao_deg),
            ("carm_cranial_deg", self.carm_cranial_deg),
        ] {
            if !(v.is_finite() && v.abs() <= 90.0) {
                return Err(config_error(field, v, "must be within +-90 degrees"));
            }
        }
        o.carm = CArm {
            lao_deg: self.carm_lao_deg,
            cranial_deg: self.carm_cranial_deg,
        };
        o.mouth_search = self.mouth_search;
        o.max_penetration_mm = self.max_penetration_mm;
        o.start_state_steps = self.start_state_steps;
        for (field, v) in [
            ("render_width", self.render_width),
            ("render_height", self.render_height),
        ] {
            if !(16..=4096).contains(&v) {
                return Err(config_error(field, v, "must be 16-4096 pixels"));
            }
        }
        if self.anatomy.is_empty() {
            return Err(config_error("anatomy", "[]", "name at least one anatomy"));
        }
        let trees = self
            .anatomy
            .iter()
            .map(|a| convert::anatomy(a))
            .collect::<PyResult<Vec<_>>>()?;
        Ok((task, o, trees))
    }
}

/// The nav-env options' defaults as a dict (`hmmarl.EnvConfig`'s defaults are checked against
/// it).
#[pyfunction]
pub(crate) fn default_options() -> PyResult<String> {
    serde_json::to_string(&EnvSpec::default())
        .map_err(|err| EnvConfigError::new_err(err.to_string()))
}

/// One step's or reset's result with what the bindings add to nav-env's `StepInfo`.
#[derive(Debug, Clone)]
pub(crate) struct Row {
    observation: [f32; OBSERVATION_LEN],
    reward: f64,
    terminated: bool,
    truncated: bool,
    info: StepInfo,
    task: Task,
    anatomy: usize,
    seed: u64,
    expert: Option<[f32; 4]>,
}

/// One environment with its expert and episode-seed sequence.
pub(crate) struct Slot {
    env: NavEnv,
    task: Task,
    expert: Expert,
    expert_in_info: bool,
    /// The expert's action for the state after step `.0` of the running episode.
    expert_cache: Option<(u32, [f32; 4])>,
    /// Draws the seeds of unseeded resets; set by every seeded reset.
    seeds: Option<ChaCha8Rng>,
    /// Whether the running episode has ended (stepping it is an error).
    ended: bool,
    /// The anatomy layer of the last render, by (tree name, width, height).
    anatomy_layer: Option<(String, u32, u32, Frame)>,
}

/// Mixes the episode seed into the seed of the sequence of following seeds (kept apart from
/// nav-env's own streams of that seed).
const SEED_SEQUENCE_KEY: u64 = 0x5EED_5EED_0F5E_ED5E;

impl Slot {
    fn new(spec: &EnvSpec) -> PyResult<Self> {
        let (task, options, trees) = spec.build()?;
        let expert = Expert::new(options.expert);
        let env = NavEnv::with_anatomies(trees, options).map_err(nav_error)?;
        Ok(Self {
            env,
            task,
            expert,
            expert_in_info: spec.expert_in_info,
            expert_cache: None,
            seeds: None,
            ended: true,
            anatomy_layer: None,
        })
    }

    /// Starts an episode: with `seed`, that episode (and the sequence restarts from it);
    /// without, the next seed of the sequence (an error before the first seeded reset).
    fn reset(
        &mut self,
        seed: Option<u64>,
        task: Option<Task>,
        anatomy: Option<usize>,
    ) -> Result<Row, NavError> {
        let seed = match seed {
            Some(s) => {
                self.seeds = Some(ChaCha8Rng::seed_from_u64(s ^ SEED_SEQUENCE_KEY));
                s
            }
            None => self.seeds.as_mut().ok_or(NavError::NoEpisode)?.next_u64(),
        };
        let task = task.unwrap_or(self.task);
        let observation = match anatomy {
            Some(i) => self.env.reset_on(task, seed, i)?,
            None => self.env.reset(task, seed)?,
        };
        self.expert.reset();
        self.expert_cache = None;
        self.ended = false;
        let info = self.env.info().ok_or(NavError::NoEpisode)?.clone();
        self.row(observation, 0.0, false, false, info)
    }

    fn step(&mut self, action: &[f32; 4]) -> Result<Row, NavError> {
        if self.ended {
            return Err(NavError::NoEpisode);
        }
        let StepOutput {
            observation,
            reward,
            terminated,
            truncated,
            info,
        } = self.env.step(action)?;
        self.ended = terminated || truncated;
        self.row(observation, reward, terminated, truncated, info)
    }

    fn row(
        &mut self,
        observation: [f32; OBSERVATION_LEN],
        reward: f64,
        terminated: bool,
        truncated: bool,
        info: StepInfo,
    ) -> Result<Row, NavError> {
        let expert = if self.expert_in_info {
            Some(self.expert_action()?)
        } else {
            None
        };
        Ok(Row {
            observation,
            reward,
            terminated,
            truncated,
            info,
            task: self.env.episode_task().ok_or(NavError::NoEpisode)?,
            anatomy: self.env.episode_anatomy().ok_or(NavError::NoEpisode)?,
            seed: self.env.episode_seed().ok_or(NavError::NoEpisode)?,
            expert,
        })
    }

    /// The expert's action for the current state. The expert is stateful (its scan and
    /// retraction phases advance with each call), so it is asked once per state and the answer
    /// kept: asking twice between steps gives the same action and the same later behaviour.
    fn expert_action(&mut self) -> Result<[f32; 4], NavError> {
        let step = self.env.info().ok_or(NavError::NoEpisode)?.step;
        if let Some((s, a)) = self.expert_cache
            && s == step
        {
            return Ok(a);
        }
        let a = self.env.act_expert(&mut self.expert)?;
        self.expert_cache = Some((step, a));
        Ok(a)
    }

    fn render(&mut self, width: u32, height: u32) -> Result<Frame, NavError> {
        if self.env.info().is_none() {
            return Err(NavError::NoEpisode);
        }
        let view = self.env.render_view(width, height)?;
        let name = self.env.tree().name().to_owned();
        let fresh = !matches!(&self.anatomy_layer,
            Some((n, w, h, _)) if *n == name && *w == width && *h == height);
        if fresh {
            let layer = self.env.render_anatomy(&view);
            self.anatomy_layer = Some((name, width, height, layer));
        }
        let mut frame = match &self.anatomy_layer {
            Some((_, _, _, layer)) => layer.clone(),
            None => unreachable!("set above"),
        };
        self.env.render_overlay(&mut frame, &view)?;
        Ok(frame)
    }
}

fn failure_code(f: Option<Failure>) -> i8 {
    match f {
        None => -1,
        Some(Failure::Simulator) => 0,
        Some(Failure::LeftTree) => 1,
        Some(Failure::Agent) => 2,
    }
}

fn switch_code(kind: Option<SwitchKind>) -> i8 {
    match kind {
        None => -1,
        Some(SwitchKind::Start) => 0,
        Some(SwitchKind::Advance) => 1,
        Some(SwitchKind::Regress) => 2,
    }
}

fn status_code(s: SolveStatus) -> i8 {
    s.severity() as i8
}

fn task_code(t: Task) -> i8 {
    Task::all().iter().position(|&x| x == t).unwrap_or(0) as i8
}

fn frame_array<'py>(py: Python<'py>, frame: Frame) -> PyResult<Bound<'py, PyArray3<u8>>> {
    let (h, w) = (frame.height as usize, frame.width as usize);
    let array = numpy::ndarray::Array3::from_shape_vec((h, w, 3), frame.rgb)
        .map_err(|err| EnvConfigError::new_err(err.to_string()))?;
    Ok(array.into_pyarray(py))
}

fn parse_task(task: Option<&str>) -> PyResult<Option<Task>> {
    task.map(|t| t.parse::<Task>().map_err(nav_error))
        .transpose()
}

/// `reset(options={"anatomy": ...})`: a name among the environment's anatomies, or an index.
fn parse_anatomy(env: &NavEnv, anatomy: Option<&Bound<'_, PyAny>>) -> PyResult<Option<usize>> {
    let Some(a) = anatomy else { return Ok(None) };
    let names = env.anatomies();
    if let Ok(i) = a.extract::<usize>() {
        return if i < names.len() {
            Ok(Some(i))
        } else {
            Err(config_error(
                "reset option anatomy",
                i,
                &format!("the environment has {} anatomies", names.len()),
            ))
        };
    }
    let name: String = a
        .extract()
        .map_err(|_| config_error("reset option anatomy", a, "expected a name or an index"))?;
    names
        .iter()
        .position(|n| *n == name)
        .map(Some)
        .ok_or_else(|| {
            config_error(
                "reset option anatomy",
                &name,
                &format!(
                    "not among the environment's anatomies ({})",
                    names.join(", ")
                ),
            )
        })
}

/// The single environment (`hmmarl.NavEnv` wraps it).
#[pyclass(module = "hmmarl._native")]
pub(crate) struct NativeEnv {
    slot: Slot,
    render_size: (u32, u32),
}

#[pymethods]
impl NativeEnv {
    /// An environment from `hmmarl.EnvConfig.to_json()`.
    #[new]
    fn new(config_json: &str) -> PyResult<Self> {
        let spec = EnvSpec::parse(config_json)?;
        Ok(Self {
            slot: Slot::new(&spec)?,
            render_size: (spec.render_width, spec.render_height),
        })
    }

    /// Starts an episode; returns `(observation, info)`.
    #[pyo3(signature = (seed=None, task=None, anatomy=None))]
    fn reset<'py>(
        &mut self,
        py: Python<'py>,
        seed: Option<u64>,
        task: Option<&str>,
        anatomy: Option<&Bound<'py, PyAny>>,
    ) -> PyResult<(Bound<'py, PyArray1<f32>>, Bound<'py, PyDict>)> {
        let task = parse_task(task)?;
        let anatomy = parse_anatomy(&self.slot.env, anatomy)?;
        if seed.is_none() && self.slot.seeds.is_none() {
            return Err(EpisodeError::new_err(
                "the first reset needs a seed (hmmarl.NavEnv draws one when none is given)",
            ));
        }
        let row = self.slot.reset(seed, task, anatomy).map_err(nav_error)?;
        Ok((
            PyArray1::from_slice(py, &row.observation),
            info_dict(py, &self.slot.env, &row)?,
        ))
    }

    /// Steps the episode; returns `(observation, reward, terminated, truncated, info)`.
    #[allow(clippy::type_complexity)]
    fn step<'py>(
        &mut self,
        py: Python<'py>,
        action: &Bound<'py, PyAny>,
    ) -> PyResult<(
        Bound<'py, PyArray1<f32>>,
        f64,
        bool,
        bool,
        Bound<'py, PyDict>,
    )> {
        let action = convert::action(action)?;
        let row = self.slot.step(&action).map_err(|err| match err {
            NavError::NoEpisode => EpisodeError::new_err(
                "step() without a running episode: call reset() first (an episode that ended \
                 needs a new reset)",
            ),
            other => nav_error(other),
        })?;
        Ok((
            PyArray1::from_slice(py, &row.observation),
            row.reward,
            row.terminated,
            row.truncated,
            info_dict(py, &self.slot.env, &row)?,
        ))
    }

    /// The privileged expert's action for the current state (float32, shape (4,)).
    fn expert_action<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray1<f32>>> {
        let a = self.slot.expert_action().map_err(nav_error)?;
        Ok(PyArray1::from_slice(py, &a))
    }

    /// The fluoroscopy frame, `H x W x 3` uint8.
    fn render<'py>(&mut self, py: Python<'py>) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let (w, h) = self.render_size;
        let frame = self.slot.render(w, h).map_err(nav_error)?;
        frame_array(py, frame)
    }

    /// Whether a seeded reset has happened (unseeded resets continue its sequence).
    #[getter]
    fn seeded(&self) -> bool {
        self.slot.seeds.is_some()
    }

    /// The anatomy names, in the order given.
    #[getter]
    fn anatomies(&self) -> Vec<String> {
        self.slot
            .env
            .anatomies()
            .iter()
            .map(|s| s.to_string())
            .collect()
    }

    /// The record of the running (normally finished) episode, as the JSON `hmmarl eval --json`
    /// writes for each episode.
    fn episode_record(&self) -> PyResult<String> {
        let r = self.slot.env.record().map_err(nav_error)?;
        serde_json::to_string(&r).map_err(|err| EnvConfigError::new_err(err.to_string()))
    }

    /// The running episode's simulator state as a snapshot.
    fn sim_snapshot(&self) -> PyResult<crate::sim::SimSnapshot> {
        let sim = self
            .slot
            .env
            .simulator()
            .ok_or_else(|| EpisodeError::new_err("no episode has been started"))?;
        Ok(crate::sim::SimSnapshot::from_state(sim.snapshot()))
    }
}

/// The single environment's info dict (categorical fields as names).
fn info_dict<'py>(py: Python<'py>, env: &NavEnv, row: &Row) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    let i = &row.info;
    let dec = &i.decision;
    d.set_item("step", i.step)?;
    d.set_item("task", row.task.name())?;
    d.set_item("anatomy", env.anatomies()[row.anatomy])?;
    d.set_item("anatomy_index", row.anatomy)?;
    d.set_item("episode_seed", row.seed)?;
    d.set_item("remaining_path_mm", i.remaining_path_mm)?;
    d.set_item("path_ratio", i.path_ratio)?;
    d.set_item("wall_force_n", i.wall_force_n)?;
    d.set_item("max_wall_force_n", i.max_wall_force_n)?;
    d.set_item(
        "device_force_n",
        PyArray1::from_slice(py, &i.device_force_n),
    )?;
    d.set_item("slipped", PyArray1::from_slice(py, &i.slipped))?;
    d.set_item("stall_held", i.stall_held)?;
    d.set_item("wall_displacement_mm", i.wall_displacement_mm)?;
    d.set_item("tip_region", i.tip_region.name())?;
    d.set_item("active", i.active.name())?;
    d.set_item("success", i.success)?;
    d.set_item(
        "failure",
        i.failure.map(|f| FAILURES[failure_code(Some(f)) as usize]),
    )?;
    d.set_item(
        "solver_status",
        SOLVER_STATUSES[status_code(i.solver_status) as usize],
    )?;
    d.set_item("localisation_agrees", i.localisation_agrees)?;
    d.set_item("truth_node", i.truth_node)?;
    d.set_item("tip_node", dec.tip_node)?;
    d.set_item("stage", dec.stage)?;
    d.set_item("agent", dec.agent)?;
    d.set_item("target_node", dec.target.node)?;
    d.set_item(
        "target_mm",
        PyArray1::from_slice(py, dec.target.point_mm.coords.as_slice()),
    )?;
    d.set_item("target_radius_mm", dec.target.radius_mm)?;
    d.set_item("progress_mm", dec.progress_mm)?;
    d.set_item("off_route_mm", dec.off_route_mm)?;
    d.set_item(
        "switch",
        dec.switch
            .map(|s| SWITCHES[switch_code(Some(s.kind)) as usize]),
    )?;
    d.set_item("reset_hidden_state", dec.reset_hidden_state)?;
    let tracked: Vec<f64> = i.tracked.iter().flatten().copied().collect();
    d.set_item("tracked", PyArray1::from_vec(py, tracked).reshape([3, 2])?)?;
    if let Some(a) = row.expert {
        d.set_item("expert_action", PyArray1::from_slice(py, &a))?;
    }
    Ok(d)
}

/// A column of the vector env's info: one preallocated array, `[n]` or `[n, k...]`.
struct Column<T: Element> {
    name: &'static str,
    array: Py<PyAny>,
    get: fn(&Row, &mut [T]),
    width: usize,
}

impl<T: Element + Copy + Default> Column<T> {
    fn new(
        py: Python<'_>,
        name: &'static str,
        n: usize,
        shape: &[usize],
        get: fn(&Row, &mut [T]),
    ) -> Self {
        let width: usize = shape.iter().product();
        let mut dims = vec![n];
        dims.extend_from_slice(shape);
        let array = PyArray1::<T>::zeros(py, n * width, false)
            .reshape(dims)
            .expect("the size matches")
            .into_any()
            .unbind();
        Self {
            name,
            array,
            get,
            width,
        }
    }

    fn write(&self, py: Python<'_>, rows: &[Option<&Row>]) -> PyResult<()> {
        let bound = self.array.bind(py);
        let array = bound.cast::<numpy::PyArrayDyn<T>>()?;
        let mut rw = array.try_readwrite()?;
        let s = rw.as_slice_mut()?;
        for (i, row) in rows.iter().enumerate() {
            if let Some(r) = row {
                (self.get)(r, &mut s[i * self.width..(i + 1) * self.width]);
            }
        }
        Ok(())
    }
}

/// The vector env's info columns (one set for `infos`, one for `infos["final_info"]`).
struct InfoColumns {
    f64s: Vec<Column<f64>>,
    i32s: Vec<Column<i32>>,
    u64s: Vec<Column<u64>>,
    i8s: Vec<Column<i8>>,
    bools: Vec<Column<bool>>,
    f32s: Vec<Column<f32>>,
}

impl InfoColumns {
    fn new(py: Python<'_>, n: usize, expert: bool) -> Self {
        let f64s = vec![
            Column::new(py, "remaining_path_mm", n, &[], |r, o| {
                o[0] = r.info.remaining_path_mm
            }),
            Column::new(py, "path_ratio", n, &[], |r, o| o[0] = r.info.path_ratio),
            Column::new(py, "wall_force_n", n, &[], |r, o| {
                o[0] = r.info.wall_force_n
            }),
            Column::new(py, "max_wall_force_n", n, &[], |r, o| {
                o[0] = r.info.max_wall_force_n
            }),
            Column::new(py, "target_mm", n, &[3], |r, o| {
                o.copy_from_slice(r.info.decision.target.point_mm.coords.as_slice())
            }),
            Column::new(py, "target_radius_mm", n, &[], |r, o| {
                o[0] = r.info.decision.target.radius_mm
            }),
            Column::new(py, "progress_mm", n, &[], |r, o| {
                o[0] = r.info.decision.progress_mm
            }),
            Column::new(py, "off_route_mm", n, &[], |r, o| {
                o[0] = r.info.decision.off_route_mm
            }),
            Column::new(py, "device_force_n", n, &[2], |r, o| {
                o.copy_from_slice(&r.info.device_force_n)
            }),
            Column::new(py, "wall_displacement_mm", n, &[], |r, o| {
                o[0] = r.info.wall_displacement_mm
            }),
            Column::new(py, "tracked", n, &[3, 2], |r, o| {
                for (k, p) in r.info.tracked.iter().enumerate() {
                    o[2 * k] = p[0];
                    o[2 * k + 1] = p[1];
                }
            }),
        ];
        let i32s = vec![
            Column::new(py, "step", n, &[], |r, o| o[0] = r.info.step as i32),
            Column::new(py, "anatomy_index", n, &[], |r, o| o[0] = r.anatomy as i32),
            Column::new(py, "truth_node", n, &[], |r, o| {
                o[0] = r.info.truth_node as i32
            }),
            Column::new(py, "tip_node", n, &[], |r, o| {
                o[0] = r.info.decision.tip_node as i32
            }),
            Column::new(py, "stage", n, &[], |r, o| {
                o[0] = r.info.decision.stage as i32
            }),
            Column::new(py, "agent", n, &[], |r, o| {
                o[0] = r.info.decision.agent as i32
            }),
            Column::new(py, "target_node", n, &[], |r, o| {
                o[0] = r.info.decision.target.node as i32
            }),
        ];
        let u64s = vec![Column::new(py, "episode_seed", n, &[], |r, o| {
            o[0] = r.seed
        })];
        let i8s = vec![
            Column::new(py, "task", n, &[], |r, o| o[0] = task_code(r.task)),
            Column::new(py, "tip_region", n, &[], |r, o| {
                o[0] = r.info.tip_region.index() as i8
            }),
            Column::new(py, "active", n, &[], |r, o| {
                o[0] = r.info.active.index() as i8
            }),
            Column::new(py, "failure", n, &[], |r, o| {
                o[0] = failure_code(r.info.failure)
            }),
            Column::new(py, "solver_status", n, &[], |r, o| {
                o[0] = status_code(r.info.solver_status)
            }),
            Column::new(py, "switch", n, &[], |r, o| {
                o[0] = switch_code(r.info.decision.switch.map(|s| s.kind))
            }),
        ];
        let bools = vec![
            Column::new(py, "success", n, &[], |r, o| o[0] = r.info.success),
            Column::new(py, "slipped", n, &[2], |r, o| {
                o.copy_from_slice(&r.info.slipped)
            }),
            Column::new(py, "localisation_agrees", n, &[], |r, o| {
                o[0] = r.info.localisation_agrees
            }),
            Column::new(py, "stall_held", n, &[], |r, o| o[0] = r.info.stall_held),
            Column::new(py, "reset_hidden_state", n, &[], |r, o| {
                o[0] = r.info.decision.reset_hidden_state
            }),
        ];
        let f32s = if expert {
            vec![Column::new(py, "expert_action", n, &[4], |r, o| {
                if let Some(a) = r.expert {
                    o.copy_from_slice(&a);
                }
            })]
        } else {
            Vec::new()
        };
        Self {
            f64s,
            i32s,
            u64s,
            i8s,
            bools,
            f32s,
        }
    }

    fn write(&self, py: Python<'_>, rows: &[Option<&Row>]) -> PyResult<()> {
        self.f64s.iter().try_for_each(|c| c.write(py, rows))?;
        self.i32s.iter().try_for_each(|c| c.write(py, rows))?;
        self.u64s.iter().try_for_each(|c| c.write(py, rows))?;
        self.i8s.iter().try_for_each(|c| c.write(py, rows))?;
        self.bools.iter().try_for_each(|c| c.write(py, rows))?;
        self.f32s.iter().try_for_each(|c| c.write(py, rows))
    }

    fn dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        let names = self
            .f64s
            .iter()
            .map(|c| (c.name, &c.array))
            .chain(self.i32s.iter().map(|c| (c.name, &c.array)))
            .chain(self.u64s.iter().map(|c| (c.name, &c.array)))
            .chain(self.i8s.iter().map(|c| (c.name, &c.array)))
            .chain(self.bools.iter().map(|c| (c.name, &c.array)))
            .chain(self.f32s.iter().map(|c| (c.name, &c.array)));
        for (name, array) in names {
            d.set_item(name, array.bind(py))?;
        }
        Ok(d)
    }
}

/// The preallocated outputs of the vector env.
struct Buffers {
    observations: Py<PyArray2<f32>>,
    rewards: Py<PyArray1<f64>>,
    terminated: Py<PyArray1<bool>>,
    truncated: Py<PyArray1<bool>>,
    final_observations: Py<PyArray2<f32>>,
    final_mask: Py<PyArray1<bool>>,
    info: InfoColumns,
    final_info: InfoColumns,
}

/// Gymnasium's autoreset modes (`gymnasium.vector.AutoresetMode`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Autoreset {
    NextStep,
    SameStep,
    Disabled,
}

/// What happened to one environment in a vector step.
enum Outcome {
    /// Stepped; the episode goes on, or it ended and is not reset in this call.
    Stepped(Row),
    /// Stepped to an episode end and reset in the same call (same-step autoreset).
    SteppedAndReset { ended: Box<Row>, reset: Row },
    /// Reset instead of stepped (next-step autoreset after an episode end).
    Reset(Row),
}

/// N environments (`hmmarl.VecNavEnv` wraps it).
#[pyclass(module = "hmmarl._native")]
pub(crate) struct NativeVecEnv {
    envs: VecEnv<Slot>,
    threads: usize,
    autoreset: Autoreset,
    /// Next-step mode: which environments reset on the next step.
    pending_reset: Vec<bool>,
    buffers: Buffers,
    render_size: (u32, u32),
}

impl NativeVecEnv {
    fn write(&self, py: Python<'_>, outcomes: &[Outcome]) -> PyResult<()> {
        let b = &self.buffers;
        let current: Vec<&Row> = outcomes
            .iter()
            .map(|o| match o {
                Outcome::Stepped(r) | Outcome::Reset(r) => r,
                Outcome::SteppedAndReset { reset, .. } => reset,
            })
            .collect();
        {
            let obs = b.observations.bind(py);
            let mut obs = obs.try_readwrite()?;
            let obs = obs.as_slice_mut()?;
            let rewards = b.rewards.bind(py);
            let mut rewards = rewards.try_readwrite()?;
            let rewards = rewards.as_slice_mut()?;
            let term = b.terminated.bind(py);
            let mut term = term.try_readwrite()?;
            let term = term.as_slice_mut()?;
            let trunc = b.truncated.bind(py);
            let mut trunc = trunc.try_readwrite()?;
            let trunc = trunc.as_slice_mut()?;
            let fobs = b.final_observations.bind(py);
            let mut fobs = fobs.try_readwrite()?;
            let fobs = fobs.as_slice_mut()?;
            let fmask = b.final_mask.bind(py);
            let mut fmask = fmask.try_readwrite()?;
            let fmask = fmask.as_slice_mut()?;
            for (i, o) in outcomes.iter().enumerate() {
                let n = OBSERVATION_LEN;
                obs[i * n..(i + 1) * n].copy_from_slice(&current[i].observation);
                let (reward, te, tr, ended) = match o {
                    Outcome::Stepped(r) => (r.reward, r.terminated, r.truncated, None),
                    Outcome::Reset(_) => (0.0, false, false, None),
                    Outcome::SteppedAndReset { ended, .. } => (
                        ended.reward,
                        ended.terminated,
                        ended.truncated,
                        Some(&**ended),
                    ),
                };
                rewards[i] = reward;
                term[i] = te;
                trunc[i] = tr;
                fmask[i] = ended.is_some();
                if let Some(e) = ended {
                    fobs[i * n..(i + 1) * n].copy_from_slice(&e.observation);
                }
            }
        }
        let current: Vec<Option<&Row>> = current.into_iter().map(Some).collect();
        b.info.write(py, &current)?;
        let ended: Vec<Option<&Row>> = outcomes
            .iter()
            .map(|o| match o {
                Outcome::SteppedAndReset { ended, .. } => Some(&**ended),
                _ => None,
            })
            .collect();
        if ended.iter().any(Option::is_some) {
            b.final_info.write(py, &ended)?;
        }
        Ok(())
    }
}

fn env_error(i: usize, err: NavError) -> PyErr {
    let e = nav_error(err);
    Python::attach(|py| {
        let message = format!("environment {i}: {}", e.value(py));
        PyErr::from_type(e.get_type(py), message)
    })
}

#[pymethods]
impl NativeVecEnv {
    /// `configs`: one `EnvConfig.to_json()` per environment. `autoreset`: `NextStep`,
    /// `SameStep` or `Disabled` (the values of `gymnasium.vector.AutoresetMode`).
    #[new]
    fn new(
        py: Python<'_>,
        configs: Vec<String>,
        threads: usize,
        autoreset: &str,
    ) -> PyResult<Self> {
        if configs.is_empty() {
            return Err(config_error("num_envs", 0, "must be at least 1"));
        }
        if threads == 0 {
            return Err(config_error("threads", 0, "must be at least 1"));
        }
        let autoreset = match autoreset {
            "NextStep" => Autoreset::NextStep,
            "SameStep" => Autoreset::SameStep,
            "Disabled" => Autoreset::Disabled,
            other => {
                return Err(config_error(
                    "autoreset_mode",
                    other,
                    "expected NextStep, SameStep or Disabled",
                ));
            }
        };
        let specs = configs
            .iter()
            .map(|c| EnvSpec::parse(c))
            .collect::<PyResult<Vec<_>>>()?;
        let expert = specs[0].expert_in_info;
        let render_size = (specs[0].render_width, specs[0].render_height);
        if let Some(k) = specs.iter().position(|s| s.expert_in_info != expert) {
            return Err(config_error(
                "expert_in_info",
                specs[k].expert_in_info,
                &format!("environment {k} differs from environment 0 (the info arrays are shared)"),
            ));
        }
        let slots = specs
            .iter()
            .enumerate()
            .map(|(i, s)| {
                Slot::new(s).map_err(|e| {
                    let message = format!("environment {i}: {}", e.value(py));
                    PyErr::from_type(e.get_type(py), message)
                })
            })
            .collect::<PyResult<Vec<_>>>()?;
        let n = slots.len();
        let buffers = Buffers {
            observations: PyArray2::zeros(py, [n, OBSERVATION_LEN], false).unbind(),
            rewards: PyArray1::zeros(py, n, false).unbind(),
            terminated: PyArray1::zeros(py, n, false).unbind(),
            truncated: PyArray1::zeros(py, n, false).unbind(),
            final_observations: PyArray2::zeros(py, [n, OBSERVATION_LEN], false).unbind(),
            final_mask: PyArray1::zeros(py, n, false).unbind(),
            info: InfoColumns::new(py, n, expert),
            final_info: InfoColumns::new(py, n, expert),
        };
        Ok(Self {
            envs: VecEnv::new(slots),
            threads,
            autoreset,
            pending_reset: vec![false; n],
            buffers,
            render_size,
        })
    }

    /// The preallocated arrays every call writes: a dict with `observations`, `rewards`,
    /// `terminated`, `truncated`, `final_obs`, `_final_obs`, `info` (dict of columns) and
    /// `final_info` (dict of columns).
    fn buffers<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let b = &self.buffers;
        let d = PyDict::new(py);
        d.set_item("observations", b.observations.bind(py))?;
        d.set_item("rewards", b.rewards.bind(py))?;
        d.set_item("terminated", b.terminated.bind(py))?;
        d.set_item("truncated", b.truncated.bind(py))?;
        d.set_item("final_obs", b.final_observations.bind(py))?;
        d.set_item("_final_obs", b.final_mask.bind(py))?;
        d.set_item("info", b.info.dict(py)?)?;
        d.set_item("final_info", b.final_info.dict(py)?)?;
        Ok(d)
    }

    /// Resets the environments whose `mask` entry is true (all without a mask), environment
    /// `i` with `seeds[i]` (`None`: the next of its sequence). Writes the buffers' observations
    /// and infos (rewards 0, flags false for the reset environments).
    #[pyo3(signature = (seeds, mask=None, task=None, anatomy=None))]
    fn reset(
        &mut self,
        py: Python<'_>,
        seeds: Vec<Option<u64>>,
        mask: Option<Vec<bool>>,
        task: Option<&str>,
        anatomy: Option<&Bound<'_, PyAny>>,
    ) -> PyResult<()> {
        let n = self.envs.len();
        if seeds.len() != n {
            return Err(config_error(
                "seed",
                seeds.len(),
                &format!("expected {n} seeds"),
            ));
        }
        let mask = mask.unwrap_or_else(|| vec![true; n]);
        if mask.len() != n {
            return Err(config_error(
                "reset_mask",
                mask.len(),
                &format!("expected {n} entries"),
            ));
        }
        let task = parse_task(task)?;
        let anatomy = match self.envs.envs().first() {
            Some(s) => parse_anatomy(&s.env, anatomy)?,
            None => None,
        };
        if let Some(i) =
            (0..n).find(|&i| mask[i] && seeds[i].is_none() && self.envs.envs()[i].seeds.is_none())
        {
            return Err(EpisodeError::new_err(format!(
                "environment {i}: the first reset needs a seed (hmmarl.VecNavEnv draws them when none is given)"
            )));
        }
        let threads = self.threads;
        let envs = &mut self.envs;
        let results: Vec<Option<Result<Row, NavError>>> = py.detach(|| {
            envs.par_map(threads, |i, slot| {
                mask[i].then(|| slot.reset(seeds[i], task, anatomy))
            })
        });
        // Keep the other environments' last results in the buffers: write only what was reset.
        let mut rows = Vec::with_capacity(n);
        for (i, r) in results.into_iter().enumerate() {
            rows.push(match r {
                Some(Ok(row)) => Some(row),
                Some(Err(err)) => return Err(env_error(i, err)),
                None => None,
            });
        }
        for (i, r) in rows.iter().enumerate() {
            if r.is_some() {
                self.pending_reset[i] = false;
            }
        }
        let b = &self.buffers;
        {
            let obs = b.observations.bind(py);
            let mut obs = obs.try_readwrite()?;
            let obs = obs.as_slice_mut()?;
            let rewards = b.rewards.bind(py);
            let mut rewards = rewards.try_readwrite()?;
            let term = b.terminated.bind(py);
            let mut term = term.try_readwrite()?;
            let trunc = b.truncated.bind(py);
            let mut trunc = trunc.try_readwrite()?;
            let fmask = b.final_mask.bind(py);
            let mut fmask = fmask.try_readwrite()?;
            let (rewards, term, trunc, fmask) = (
                rewards.as_slice_mut()?,
                term.as_slice_mut()?,
                trunc.as_slice_mut()?,
                fmask.as_slice_mut()?,
            );
            for (i, r) in rows.iter().enumerate() {
                if let Some(r) = r {
                    let k = OBSERVATION_LEN;
                    obs[i * k..(i + 1) * k].copy_from_slice(&r.observation);
                    rewards[i] = 0.0;
                    term[i] = false;
                    trunc[i] = false;
                    fmask[i] = false;
                }
            }
        }
        let refs: Vec<Option<&Row>> = rows.iter().map(Option::as_ref).collect();
        b.info.write(py, &refs)
    }

    /// Steps every environment with its row of `actions` (`[n, 4]` floats), on the configured
    /// threads with the GIL released, autoresetting as configured. Returns whether any episode
    /// ended in this call with its final observation in `final_obs` (same-step mode).
    fn step(&mut self, py: Python<'_>, actions: &Bound<'_, PyAny>) -> PyResult<bool> {
        let n = self.envs.len();
        let actions = convert::actions(actions, n)?;
        let mode = self.autoreset;
        let threads = self.threads;
        let Self {
            envs,
            pending_reset,
            ..
        } = self;
        let pending: &[bool] = pending_reset;
        let results: Vec<Result<Outcome, NavError>> = py.detach(|| {
            envs.par_map(threads, |i, slot| {
                if mode == Autoreset::NextStep && pending[i] {
                    return slot.reset(None, None, None).map(Outcome::Reset);
                }
                let row = slot.step(&actions[i])?;
                if mode == Autoreset::SameStep && (row.terminated || row.truncated) {
                    let reset = slot.reset(None, None, None)?;
                    return Ok(Outcome::SteppedAndReset {
                        ended: Box::new(row),
                        reset,
                    });
                }
                Ok(Outcome::Stepped(row))
            })
        });
        let mut outcomes = Vec::with_capacity(n);
        for (i, r) in results.into_iter().enumerate() {
            match r {
                Ok(o) => outcomes.push(o),
                Err(NavError::NoEpisode) => {
                    return Err(EpisodeError::new_err(format!(
                        "environment {i}: its episode has ended and autoreset is disabled; \
                         reset it with reset(options={{\"reset_mask\": mask}})"
                    )));
                }
                Err(err) => return Err(env_error(i, err)),
            }
        }
        for (i, o) in outcomes.iter().enumerate() {
            self.pending_reset[i] = match o {
                Outcome::Stepped(r) => mode == Autoreset::NextStep && (r.terminated || r.truncated),
                _ => false,
            };
        }
        self.write(py, &outcomes)?;
        Ok(outcomes
            .iter()
            .any(|o| matches!(o, Outcome::SteppedAndReset { .. })))
    }

    /// The expert's actions for every environment's current state, `[n, 4]` float32. With
    /// `mask`, only the environments whose entry is true ask their expert (the others' rows are
    /// NaN and their experts do not advance: the expert is stateful, so one that is not asked
    /// while another controller drives starts fresh from the state it is first asked about).
    #[pyo3(signature = (mask=None))]
    fn expert_actions<'py>(
        &mut self,
        py: Python<'py>,
        mask: Option<Vec<bool>>,
    ) -> PyResult<Bound<'py, PyArray2<f32>>> {
        let n = self.envs.len();
        if let Some(m) = &mask
            && m.len() != n
        {
            return Err(config_error(
                "expert_mask",
                m.len(),
                &format!("expected one entry per environment ({n})"),
            ));
        }
        let mut out = Vec::with_capacity(4 * n);
        for (i, slot) in self.envs.envs_mut().iter_mut().enumerate() {
            if mask.as_ref().is_some_and(|m| !m[i]) {
                out.extend([f32::NAN; 4]);
                continue;
            }
            out.extend(slot.expert_action().map_err(|e| env_error(i, e))?);
        }
        let a = numpy::ndarray::Array2::from_shape_vec((n, 4), out)
            .map_err(|err| EnvConfigError::new_err(err.to_string()))?;
        Ok(a.into_pyarray(py))
    }

    /// Environment `i`'s fluoroscopy frame, `H x W x 3` uint8.
    fn render<'py>(&mut self, py: Python<'py>, i: usize) -> PyResult<Bound<'py, PyArray3<u8>>> {
        let (w, h) = self.render_size;
        let n = self.envs.len();
        let slot = self
            .envs
            .envs_mut()
            .get_mut(i)
            .ok_or_else(|| config_error("render index", i, &format!("{n} environments")))?;
        let frame = slot.render(w, h).map_err(|e| env_error(i, e))?;
        frame_array(py, frame)
    }

    /// Whether environment `i` has had a seeded reset.
    fn seeded(&self) -> Vec<bool> {
        self.envs.envs().iter().map(|s| s.seeds.is_some()).collect()
    }

    /// Number of environments.
    #[getter]
    fn num_envs(&self) -> usize {
        self.envs.len()
    }

    /// Threads the environments are stepped on.
    #[getter]
    fn threads(&self) -> usize {
        self.threads
    }

    /// Environment `i`'s anatomy names.
    fn anatomies(&self, i: usize) -> PyResult<Vec<String>> {
        let slot = self
            .envs
            .envs()
            .get(i)
            .ok_or_else(|| config_error("index", i, "no such environment"))?;
        Ok(slot.env.anatomies().iter().map(|s| s.to_string()).collect())
    }
}

/// The Rust side of the environment benchmark: `NativeEnv`'s loop (expert action, step, reset
/// on an episode's end with the sequence's next seed) entirely in Rust, timing
/// `nav_env::NavEnv::step` only. `run(steps)` continues where the last call stopped, so the
/// Python benchmark can alternate short blocks of Rust and Python steps over the same
/// trajectory (machine-speed drift then hits both alike).
#[pyclass(module = "hmmarl._native")]
pub(crate) struct RustEnvBench {
    slot: Slot,
}

#[pymethods]
impl RustEnvBench {
    /// The environment of `config_json`, reset with `seed`.
    #[new]
    fn new(config_json: &str, seed: u64) -> PyResult<Self> {
        let spec = EnvSpec::parse(config_json)?;
        let mut slot = Slot::new(&spec)?;
        slot.reset(Some(seed), None, None).map_err(nav_error)?;
        Ok(Self { slot })
    }

    /// `steps` more steps; returns the seconds spent in `NavEnv::step`.
    fn run(&mut self, py: Python<'_>, steps: u32) -> PyResult<f64> {
        let slot = &mut self.slot;
        py.detach(|| {
            let mut seconds = 0.0;
            for _ in 0..steps {
                let a = slot.expert_action()?;
                let t0 = Instant::now();
                let out = slot.env.step(&a)?;
                seconds += t0.elapsed().as_secs_f64();
                slot.ended = out.terminated || out.truncated;
                if slot.ended {
                    slot.reset(None, None, None)?;
                }
            }
            Ok::<_, NavError>(seconds)
        })
        .map_err(nav_error)
    }
}
