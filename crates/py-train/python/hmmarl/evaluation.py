"""``hmmarl.evaluate``: the Rust evaluator (``nav_env::eval``) from Python.

The same run and the same JSON report as ``hmmarl eval --json`` for the same arguments (tested
against the binary), returned as a dict; the GIL is released while the episodes run.
"""

from __future__ import annotations

import json
import os
from collections.abc import Sequence
from typing import Any

from . import _native


def evaluate(
    agents: str | os.PathLike[str] = "expert",
    *,
    mode: str = "hm",
    tasks: Sequence[str] = (),
    anatomies: Sequence[str | os.PathLike[str]] = ("patient-01",),
    episodes: int = 50,
    seed: int = 0,
    max_steps: int | None = None,
    devices: str | os.PathLike[str] = "realistic",
    mouth_search: bool = True,
    compliant_walls: bool = False,
    drive_slip: bool = False,
) -> dict[str, Any]:
    """Evaluates ``agents`` (``"expert"`` or a directory of policy files: ``<SUBTASK>.safetensors``
    for ``mode="hm"``, ``<TASK>.safetensors`` for ``mode="sa"``) on the evaluation targets.

    ``tasks`` empty: the six long tasks. Episode ``i`` of every task and anatomy uses seed
    ``seed + i``. Returns the report: ``summaries`` (per task: ``success_pct``,
    ``procedure_time_s``, ``path_ratio_pct``, ... as mean/sd/n) and ``episodes`` (every record).
    Raises ``EnvConfigError`` for bad settings, ``PolicyLoadError`` for a bad policy file,
    ``AnatomyError`` for an anatomy, ``EvaluationError`` when an episode cannot run.
    """
    if isinstance(episodes, bool) or not isinstance(episodes, int) or episodes < 1:
        raise _native.EnvConfigError(f"episodes = {episodes!r} is invalid: expected an int >= 1")
    if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
        raise _native.EnvConfigError(f"seed = {seed!r} is invalid: expected an int >= 0")
    if isinstance(tasks, str) or isinstance(anatomies, str | os.PathLike):
        raise _native.EnvConfigError("tasks and anatomies are sequences of names")
    text = _native.evaluate(
        os.fspath(agents),
        mode,
        list(tasks),
        [os.fspath(a) for a in anatomies],
        episodes,
        seed,
        max_steps,
        os.fspath(devices),
        mouth_search,
        compliant_walls,
        drive_slip,
    )
    report: dict[str, Any] = json.loads(text)
    return report


def success_rates(report: dict[str, Any]) -> dict[str, float]:
    """Success rate (%) per task of a report."""
    return {s["task"]: float(s["success_pct"]["mean"]) for s in report["summaries"]}
