//! `hmmarl.evaluate`: nav-env's evaluation (`nav_env::eval::Evaluation`), the same run and the
//! same JSON report as `hmmarl eval --json`, with the GIL released while it runs.

use nav_env::eval::{EvalError, Evaluation};
use nav_env::{EnvOptions, Mode, NavError, Task};
use pyo3::prelude::*;

use crate::{AnatomyError, EnvConfigError, EnvError, EvaluationError, PolicyLoadError, convert};

fn eval_error(err: EvalError) -> PyErr {
    let message = err.to_string();
    match err {
        EvalError::Agents(_) | EvalError::Settings(_) => EnvConfigError::new_err(message),
        EvalError::Policy { .. } => PolicyLoadError::new_err(message),
        EvalError::Env {
            source: NavError::MissingRegion { .. } | NavError::Tree { .. },
            ..
        } => AnatomyError::new_err(message),
        EvalError::Env { .. } => EnvError::new_err(message),
        EvalError::Episode { .. } | EvalError::Report { .. } => EvaluationError::new_err(message),
    }
}

/// Runs an evaluation and returns its JSON report (`hmmarl eval --json`'s text).
#[pyfunction]
#[pyo3(signature = (agents, mode, tasks, anatomies, episodes, seed, max_steps, devices,
    mouth_search, compliant_walls, drive_slip))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn evaluate(
    py: Python<'_>,
    agents: String,
    mode: &str,
    tasks: Vec<String>,
    anatomies: Vec<String>,
    episodes: u32,
    seed: u64,
    max_steps: Option<u32>,
    devices: String,
    mouth_search: bool,
    compliant_walls: bool,
    drive_slip: bool,
) -> PyResult<String> {
    let mut options = EnvOptions::evaluation();
    options.mode = match mode {
        "hm" => Mode::Hm,
        "sa" => Mode::Sa,
        other => {
            return Err(EnvConfigError::new_err(format!(
                "mode `{other}`: expected `hm` or `sa`"
            )));
        }
    };
    options.devices = convert::devices(&devices)?;
    options.mouth_search = mouth_search;
    let mut options = options.with_walls_and_slip(compliant_walls, drive_slip);
    if let Some(m) = max_steps {
        if m == 0 {
            return Err(EnvConfigError::new_err("max_steps must be at least 1"));
        }
        options.limits.max_steps = m;
    }
    let tasks: Vec<Task> = if tasks.is_empty() {
        Task::LONG.to_vec()
    } else {
        tasks
            .iter()
            .map(|t| t.parse::<Task>().map_err(convert::nav_error))
            .collect::<PyResult<_>>()?
    };
    let anatomies = anatomies
        .iter()
        .map(|a| Ok((a.clone(), convert::anatomy(a)?)))
        .collect::<PyResult<Vec<_>>>()?;
    let evaluation = Evaluation {
        agents,
        devices,
        options,
        tasks,
        anatomies,
        episodes,
        seed,
    };
    let report = py
        .detach(|| evaluation.run(|_, _| {}).map_err(Box::new))
        .map_err(|e| eval_error(*e))?;
    serde_json::to_string_pretty(&report)
        .map_err(|e| EvaluationError::new_err(format!("serialising the report: {e}")))
}
