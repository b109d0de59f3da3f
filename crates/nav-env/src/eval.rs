//! Running evaluation episodes with the expert or with agents chained by the TSM, and whole
//! evaluations ([`Evaluation`]) into the report of `hmmarl eval --json` ([`Report`]).

use std::path::{Path, PathBuf};

use control::{PolicyAgent, Unused};
use serde::{Deserialize, Serialize};
use thiserror::Error;
use tsm::{Agent, Hierarchy};
use vessel_tree::VesselTree;

use crate::metrics::{self, TaskSummary};
use crate::{EnvOptions, EpisodeRecord, Expert, Mode, NavEnv, NavError, SubTask, Task};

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

/// Format tag of [`Report`] (`hmmarl eval --json`).
pub const REPORT_FORMAT: &str = "hmmarl-eval-1";

/// The JSON report of an evaluation (`hmmarl eval --json`, `hmmarl.evaluate` in Python).
/// Contains no timings, so it is a pure function of the evaluation's settings.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Report {
    /// [`REPORT_FORMAT`].
    pub format: String,
    /// `expert` or the agents' directory, as given.
    pub agents: String,
    /// How the agents were organised.
    pub mode: Mode,
    /// The device set's name (reports before this field count as the default preset's).
    #[serde(default = "default_devices")]
    pub devices: String,
    /// Whether rod-sim's mouth-wide lumen search was on (absent in older reports: off).
    #[serde(default)]
    pub mouth_search: bool,
    /// `compliant` or `rigid` (absent in older reports: rigid).
    #[serde(default = "default_walls")]
    pub walls: String,
    /// Whether the drives could slip (absent in older reports: they could not).
    #[serde(default)]
    pub drive_slip: bool,
    /// Seed of the first episode of every task and anatomy.
    pub seed: u64,
    /// Episodes per task and anatomy.
    pub episodes_per_task: u32,
    /// Step limit per episode.
    pub max_steps: u32,
    /// Per task, pooled over the anatomies.
    pub summaries: Vec<TaskSummary>,
    /// Every episode, in the order run (anatomy, then task, then seed).
    pub episodes: Vec<EpisodeRecord>,
}

fn default_devices() -> String {
    "realistic".to_owned()
}

fn default_walls() -> String {
    "rigid".to_owned()
}

impl Report {
    /// Reads a report from its JSON text; `source` names it in errors.
    pub fn from_json(text: &str, source: &str) -> Result<Self, EvalError> {
        let report: Report = serde_json::from_str(text).map_err(|e| EvalError::Report {
            source_name: source.to_owned(),
            message: format!("not an `hmmarl eval --json` report: {e}"),
        })?;
        if report.format != REPORT_FORMAT {
            return Err(EvalError::Report {
                source_name: source.to_owned(),
                message: format!(
                    "report format `{}`, expected `{REPORT_FORMAT}`",
                    report.format
                ),
            });
        }
        Ok(report)
    }
}

/// Why an evaluation could not run.
#[derive(Debug, Error)]
pub enum EvalError {
    /// `agents` is neither `expert` nor a directory.
    #[error("agents `{0}` is neither `expert` nor a directory")]
    Agents(String),
    /// A policy file of the agents' directory could not be loaded.
    #[error("loading agent {}: {source}", path.display())]
    Policy {
        /// The file.
        path: PathBuf,
        /// Why.
        source: control::AgentLoadError,
    },
    /// A setting is out of range.
    #[error("{0}")]
    Settings(String),
    /// The environment could not be built on an anatomy.
    #[error("setting up the environment on `{anatomy}`: {source}")]
    Env {
        /// The anatomy's name.
        anatomy: String,
        /// Why.
        source: NavError,
    },
    /// An episode could not be run (not an agent's failure: those end the episode).
    #[error("{task} on `{anatomy}`, seed {seed}: {source}")]
    Episode {
        /// Task.
        task: Task,
        /// Anatomy name.
        anatomy: String,
        /// Seed.
        seed: u64,
        /// Why.
        source: NavError,
    },
    /// A report could not be read.
    #[error("{source_name}: {message}")]
    Report {
        /// File or other source.
        source_name: String,
        /// Why.
        message: String,
    },
}

/// One evaluation: who drives, on which tasks and anatomies, with which options. The command
/// line (`hmmarl eval`) and Python (`hmmarl.evaluate`) both build one, so they give the same
/// report for the same settings.
pub struct Evaluation {
    /// `expert`, or a directory of exported policies: `<SUBTASK>.safetensors` (A1, A2R, A2L,
    /// A3R, A3L) for [`Mode::Hm`], `<TASK>.safetensors` for [`Mode::Sa`].
    pub agents: String,
    /// The device set's name for the report (the set itself is in `options.devices`).
    pub devices: String,
    /// Environment options (`options.mode` is the report's mode).
    pub options: EnvOptions,
    /// Tasks, in order.
    pub tasks: Vec<Task>,
    /// Named anatomies, in order.
    pub anatomies: Vec<(String, VesselTree)>,
    /// Episodes per task and anatomy (>= 1).
    pub episodes: u32,
    /// Episode `i` of every task and anatomy uses seed `seed + i`.
    pub seed: u64,
}

impl Evaluation {
    /// Runs every episode and returns the report; `on_episode(anatomy, record)` sees each
    /// episode as it ends (logging, progress).
    pub fn run(
        &self,
        mut on_episode: impl FnMut(&str, &EpisodeRecord),
    ) -> Result<Report, EvalError> {
        if self.episodes == 0 {
            return Err(EvalError::Settings("episodes must be at least 1".into()));
        }
        if self.tasks.is_empty() || self.anatomies.is_empty() {
            return Err(EvalError::Settings(
                "an evaluation needs at least one task and one anatomy".into(),
            ));
        }
        let mut records = Vec::new();
        for (name, tree) in &self.anatomies {
            let mut env = NavEnv::new(tree.clone(), self.options.clone()).map_err(|source| {
                EvalError::Env {
                    anatomy: name.clone(),
                    source,
                }
            })?;
            for &task in &self.tasks {
                let mut driver = Driver::new(&self.agents, self.options.mode, task, &self.options)?;
                for i in 0..self.episodes {
                    let seed = self.seed + u64::from(i);
                    let record =
                        driver
                            .run(&mut env, task, seed)
                            .map_err(|source| EvalError::Episode {
                                task,
                                anatomy: name.clone(),
                                seed,
                                source,
                            })?;
                    on_episode(name, &record);
                    records.push(record);
                }
            }
        }
        let options = &self.options;
        Ok(Report {
            format: REPORT_FORMAT.to_owned(),
            agents: self.agents.clone(),
            mode: options.mode,
            devices: self.devices.clone(),
            mouth_search: options.mouth_search,
            walls: if options.devices.wall.is_compliant() {
                "compliant".to_owned()
            } else {
                "rigid".to_owned()
            },
            drive_slip: options.sim.drive_grip_n.iter().any(|g| *g > 0.0),
            seed: self.seed,
            episodes_per_task: self.episodes,
            max_steps: options.limits.max_steps,
            summaries: metrics::summarise(&records),
            episodes: records,
        })
    }
}

/// The agents of `task` in the order its plan indexes them, each loaded by `load(name)`: in
/// HM mode one per sub-task (only the task's stages are loaded, the others are placeholders
/// that are never asked to act), in SA mode the task's own agent. The evaluator, the rehearsal
/// and the robot loop build their hierarchies here.
pub fn agents_for<E>(
    mode: Mode,
    task: Task,
    mut load: impl FnMut(&'static str) -> Result<Box<dyn Agent>, E>,
) -> Result<Hierarchy<Box<dyn Agent>>, E> {
    let list = match mode {
        Mode::Hm => SubTask::ALL
            .iter()
            .map(|s| {
                if task.stages().contains(s) {
                    load(s.name())
                } else {
                    Ok(Box::new(Unused(s.name())) as Box<dyn Agent>)
                }
            })
            .collect::<Result<_, _>>()?,
        Mode::Sa => vec![load(task.name())?],
    };
    Ok(Hierarchy::new(list))
}

/// The expert, or the agents of one task loaded from a directory.
enum Driver {
    // Boxed: the expert's scan state makes it ten times the size of the agents' variant.
    Expert(Box<Expert>),
    Agents(Hierarchy<Box<dyn Agent>>),
}

impl Driver {
    fn new(agents: &str, mode: Mode, task: Task, options: &EnvOptions) -> Result<Self, EvalError> {
        if agents == "expert" {
            return Ok(Self::Expert(Box::new(Expert::new(options.expert))));
        }
        let dir = Path::new(agents);
        if !dir.is_dir() {
            return Err(EvalError::Agents(agents.to_owned()));
        }
        let load = |name: &str| -> Result<Box<dyn Agent>, EvalError> {
            let agent = PolicyAgent::load(dir, name).map_err(|source| EvalError::Policy {
                path: dir.join(format!("{name}.safetensors")),
                source,
            })?;
            Ok(Box::new(agent))
        };
        Ok(Self::Agents(agents_for(mode, task, load)?))
    }

    fn run(&mut self, env: &mut NavEnv, task: Task, seed: u64) -> Result<EpisodeRecord, NavError> {
        let mut c = match self {
            Self::Expert(e) => Controller::Expert(e.as_mut()),
            Self::Agents(h) => Controller::Agents(h),
        };
        run_episode(env, task, seed, &mut c)
    }
}
