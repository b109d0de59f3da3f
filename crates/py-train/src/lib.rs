//! `hmmarl._native`: the Rust side of the Python package `hmmarl`.
//!
//! * `policy`: the policy runtime as `hmmarl.Policy`.
//! * `env`: nav-env's navigation environment (`NativeEnv`, `NativeVecEnv`; the Gymnasium
//!   classes `hmmarl.NavEnv` / `hmmarl.VecNavEnv` wrap them in Python).
//! * `sim`: the bare rod simulator as `hmmarl.Simulator`.
//!
//! The bindings own no physics or task logic: they parse configurations, convert arrays, map
//! errors to exception classes and release the GIL (`py.detach`) while Rust steps.
#![warn(missing_docs)]

mod convert;
mod env;
mod eval;
mod policy;
mod sim;

use pyo3::create_exception;
use pyo3::exceptions::PyException;
use pyo3::prelude::*;

create_exception!(
    hmmarl,
    PolicyError,
    PyException,
    "Base class of the errors raised by hmmarl.Policy."
);
create_exception!(
    hmmarl,
    PolicyLoadError,
    PolicyError,
    "A policy file or buffer cannot be loaded (base of the specific load errors)."
);
create_exception!(
    hmmarl,
    PolicyIoError,
    PolicyLoadError,
    "The policy file cannot be read (missing, unreadable)."
);
create_exception!(
    hmmarl,
    PolicyFormatError,
    PolicyLoadError,
    "The safetensors container is malformed: header length, header JSON, tensor entries, \
     data offsets, truncated or unused data."
);
create_exception!(
    hmmarl,
    PolicyMetadataError,
    PolicyLoadError,
    "The __metadata__ map is missing a key, has an unknown key, an invalid or inconsistent \
     value, or names another format or version."
);
create_exception!(
    hmmarl,
    PolicyTensorError,
    PolicyLoadError,
    "A tensor is missing, unexpected, or has the wrong dtype or shape for the architecture."
);
create_exception!(
    hmmarl,
    PolicyValueError,
    PolicyLoadError,
    "A weight is NaN or infinite, or an observation standard deviation is not positive."
);

create_exception!(
    hmmarl,
    EnvError,
    PyException,
    "Base class of the errors raised by the environments and the simulator."
);
create_exception!(
    hmmarl,
    EnvConfigError,
    EnvError,
    "An environment option is unknown, of the wrong type or out of range (the message names it)."
);
create_exception!(
    hmmarl,
    AnatomyError,
    EnvConfigError,
    "An anatomy cannot be had: missing or malformed JSON file, unknown preset, or a tree that \
     lacks what a task needs."
);
create_exception!(
    hmmarl,
    DeviceError,
    EnvConfigError,
    "A device set cannot be had: unknown preset, missing or malformed TOML file."
);
create_exception!(
    hmmarl,
    ActionError,
    EnvError,
    "An action of the wrong type, dtype or shape (non-finite values are not an error: they end \
     the episode as an agent failure)."
);
create_exception!(
    hmmarl,
    EpisodeError,
    EnvError,
    "The call needs a running episode: reset first (an ended episode needs a new reset)."
);
create_exception!(
    hmmarl,
    SimulatorError,
    EnvError,
    "The simulator cannot do what was asked (e.g. restore a snapshot of another simulator)."
);

create_exception!(
    hmmarl,
    EvaluationError,
    EnvError,
    "An evaluation episode could not be run (not an agent's failure: that ends the episode)."
);

/// The native module; `hmmarl/__init__.py` re-exports its contents.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    let py = m.py();
    m.add_class::<policy::Policy>()?;
    m.add_class::<env::NativeEnv>()?;
    m.add_class::<env::NativeVecEnv>()?;
    m.add_class::<sim::Simulator>()?;
    m.add_class::<sim::SimSnapshot>()?;
    m.add_function(wrap_pyfunction!(env::default_options, m)?)?;
    m.add_function(wrap_pyfunction!(eval::evaluate, m)?)?;
    m.add_class::<env::RustEnvBench>()?;
    m.add_function(wrap_pyfunction!(sim::snapshot_from_bytes, m)?)?;
    m.add_function(wrap_pyfunction!(convert::write_png, m)?)?;
    m.add("TASKS", env::task_names())?;
    m.add("SUB_TASKS", env::sub_task_names())?;
    m.add("FAILURES", env::FAILURES.to_vec())?;
    m.add("SOLVER_STATUSES", env::SOLVER_STATUSES.to_vec())?;
    m.add("SWITCHES", env::SWITCHES.to_vec())?;
    m.add("RENDER_COLOURS", env::render_colours(py)?)?;
    for (name, ty) in [
        ("PolicyError", py.get_type::<PolicyError>()),
        ("PolicyLoadError", py.get_type::<PolicyLoadError>()),
        ("PolicyIoError", py.get_type::<PolicyIoError>()),
        ("PolicyFormatError", py.get_type::<PolicyFormatError>()),
        ("PolicyMetadataError", py.get_type::<PolicyMetadataError>()),
        ("PolicyTensorError", py.get_type::<PolicyTensorError>()),
        ("PolicyValueError", py.get_type::<PolicyValueError>()),
        ("EnvError", py.get_type::<EnvError>()),
        ("EnvConfigError", py.get_type::<EnvConfigError>()),
        ("AnatomyError", py.get_type::<AnatomyError>()),
        ("DeviceError", py.get_type::<DeviceError>()),
        ("ActionError", py.get_type::<ActionError>()),
        ("EpisodeError", py.get_type::<EpisodeError>()),
        ("SimulatorError", py.get_type::<SimulatorError>()),
        ("EvaluationError", py.get_type::<EvaluationError>()),
    ] {
        m.add(name, ty)?;
    }
    Ok(())
}
