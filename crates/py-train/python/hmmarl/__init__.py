"""HM-MARL: hierarchical modular multi-agent RL for endovascular navigation (Python side).

Environments (Gymnasium 1.x; ``import hmmarl`` registers ``hmmarl/Nav-v0``):

- ``hmmarl.NavEnv``: one navigation environment over the Rust simulator, task catalogue, tracking
  model and TSM (``crates/nav-env``); ``hmmarl.VecNavEnv``: N of them stepped in Rust on several
  threads; ``hmmarl.EnvConfig``: their options, picklable (``config.make()``).
- ``hmmarl.Simulator``: the bare rod simulator (physics only), with ``SimSnapshot``.

Evaluation: ``hmmarl.evaluate`` runs the Rust evaluator (the report of ``hmmarl eval --json``).

Training: ``python -m hmmarl.train CONFIG --out runs/NAME`` (``hmmarl.train``, imports torch).

Policies:

- ``hmmarl.Policy``: an exported actor running in the Rust runtime (``crates/policy-runtime``).
- ``hmmarl.nets.Actor``: the torch module the runtime reproduces (imports torch).
- ``hmmarl.export``: ``save_actor`` / ``load_actor`` for policy files (imports torch).

Errors: ``EnvError`` > ``EnvConfigError`` (> ``AnatomyError``, ``DeviceError``), ``ActionError``,
``EpisodeError``, ``SimulatorError``, ``EvaluationError``; ``PolicyError`` > ``PolicyLoadError`` > ``PolicyIoError``,
``PolicyFormatError``, ``PolicyMetadataError``, ``PolicyTensorError``, ``PolicyValueError``.
Bad arguments to ``Policy.act`` / ``act_batch`` raise ``ValueError``.
"""

from ._native import (
    FAILURES,
    RENDER_COLOURS,
    SOLVER_STATUSES,
    SUB_TASKS,
    SWITCHES,
    TASKS,
    ActionError,
    AnatomyError,
    DeviceError,
    EnvConfigError,
    EnvError,
    EpisodeError,
    EvaluationError,
    Policy,
    PolicyError,
    PolicyFormatError,
    PolicyIoError,
    PolicyLoadError,
    PolicyMetadataError,
    PolicyTensorError,
    PolicyValueError,
    SimSnapshot,
    Simulator,
    SimulatorError,
)
from .envs import EnvConfig, NavEnv, VecNavEnv, make_env, register
from .evaluation import evaluate, success_rates
from .render import save_png

register()

__all__ = [
    "FAILURES",
    "RENDER_COLOURS",
    "SOLVER_STATUSES",
    "SUB_TASKS",
    "SWITCHES",
    "TASKS",
    "ActionError",
    "AnatomyError",
    "DeviceError",
    "EnvConfig",
    "EnvConfigError",
    "EnvError",
    "EpisodeError",
    "EvaluationError",
    "NavEnv",
    "Policy",
    "PolicyError",
    "PolicyFormatError",
    "PolicyIoError",
    "PolicyLoadError",
    "PolicyMetadataError",
    "PolicyTensorError",
    "PolicyValueError",
    "SimSnapshot",
    "Simulator",
    "SimulatorError",
    "VecNavEnv",
    "evaluate",
    "make_env",
    "register",
    "success_rates",
    "save_png",
]
