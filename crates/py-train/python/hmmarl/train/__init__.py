"""Recurrent SAC on the hmmarl environments (``python -m hmmarl.train CONFIG --out runs/NAME``).

- :mod:`hmmarl.train.config`: experiment files (TOML, every hyperparameter);
- :mod:`hmmarl.train.replay`: episode replay with burn-in windows;
- :mod:`hmmarl.train.sac`: networks, losses, the update;
- :mod:`hmmarl.train.collect`: rollouts through ``VecNavEnv``, expert demonstrations;
- :mod:`hmmarl.train.trainer`: the loop, checkpoints, evaluation, export;
- :mod:`hmmarl.train.ray_rollout`: Ray rollout workers (``--ray``).
"""

from .config import ConfigError, Experiment, from_dict, load
from .trainer import AgentTrainer, train

__all__ = ["AgentTrainer", "ConfigError", "Experiment", "from_dict", "load", "train"]
