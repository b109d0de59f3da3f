"""Small experiments for the trainer's tests (seconds each on two cores)."""

from __future__ import annotations

from typing import Any

from hmmarl.train import Experiment, from_dict


def tiny(**sections: dict[str, Any]) -> Experiment:
    """A1 on patient-01 with small networks; ``sections`` override tables (``sac={...}``)."""
    data: dict[str, Any] = {
        "name": "tiny",
        "seed": 3,
        "mode": "hm",
        "env": {"anatomy": "patient-01", "max_steps": 300},
        "sac": {
            "lstm_hidden": 16,
            "mlp": [32, 32],
            "batch_windows": 4,
            "window": 8,
            "burn_in": 4,
            "env_steps_per_update": 16.0,
            "heat_up_steps": 64,
        },
        "demo": {},
        "eval": {"every_steps": 256, "episodes": 2},
        "run": {"total_steps": 512, "num_envs": 4, "checkpoint_every": 256},
        "agents": [{"task": "A1"}],
    }
    for name, table in sections.items():
        if isinstance(table, dict) and isinstance(data.get(name), dict):
            data[name] = {**data[name], **table}
        else:
            data[name] = table
    return from_dict(data, "tiny")
