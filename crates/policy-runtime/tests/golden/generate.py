"""Regenerates the golden parity files of policy-runtime from PyTorch.

Run from the repository root after `make test` has created the venv (it installs torch and the
`hmmarl` package):

    OMP_NUM_THREADS=1 .venv/bin/python crates/policy-runtime/tests/golden/generate.py

For each architecture in ARCHITECTURES it writes, next to this script:

- `<name>.safetensors`: the policy file (hmmarl.export.save_actor of a seeded random Actor);
- `<name>.rollout.safetensors`: the rollout torch produced with it, stepping one observation at
  a time at batch 1 (as the runtime does): tensors `obs` [STEPS, obs_size] and `actions`
  [STEPS, action_size]; the LSTM state is re-created (torch `state=None`) before step RESET_STEP;
  `snapshot_h` / `snapshot_c` [hidden] are torch's (h, c) after step SNAPSHOT_STEP - 1 (absent
  without LSTM). The metadata records the steps and the torch version.

The Rust test `tests/golden.rs` replays each rollout and compares within 1e-5. Regenerating with
another torch version may change the random weights (and so the files); the test stays valid.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import torch
from safetensors.numpy import save_file

from hmmarl.export import Provenance, save_actor
from hmmarl.nets import Actor

STEPS = 1000
RESET_STEP = 400
SNAPSHOT_STEP = 700
HERE = Path(__file__).resolve().parent

# name -> (Actor keyword arguments, seed)
ARCHITECTURES: dict[str, tuple[dict, int]] = {
    # The deployed shape in small: LSTM + two ReLU layers, normalised obs, scaled tanh actions.
    "lstm32_relu64x64": (
        dict(
            obs_size=18,
            action_size=4,
            lstm_hidden_size=32,
            mlp_layers=[64, 64],
            activation="relu",
            action_squash="tanh",
            action_scale=[35.0, 3.14, 35.0, 3.14],
            action_offset=[0.0, 0.0, 0.0, 0.0],
            normalize=True,
        ),
        1,
    ),
    # Feed-forward only, three tanh layers, no squashing, an action offset.
    "mlp_tanh48x32x16": (
        dict(
            obs_size=10,
            action_size=2,
            lstm_hidden_size=0,
            mlp_layers=[48, 32, 16],
            activation="tanh",
            action_squash="none",
            action_scale=[2.0, 0.5],
            action_offset=[0.25, -1.0],
        ),
        2,
    ),
    # LSTM + one ELU layer (negative side exercised by the wide observation range).
    "lstm24_elu40": (
        dict(
            obs_size=7,
            action_size=3,
            lstm_hidden_size=24,
            mlp_layers=[40],
            activation="elu",
            action_squash="tanh",
        ),
        3,
    ),
    # LSTM straight into the heads (no MLP layer).
    "lstm16_nomlp": (
        dict(obs_size=5, action_size=2, lstm_hidden_size=16, mlp_layers=[], activation="relu"),
        4,
    ),
}


def make_actor(kwargs: dict, seed: int) -> Actor:
    torch.manual_seed(seed)
    kwargs = dict(kwargs)
    if kwargs.pop("normalize", False):
        n = kwargs["obs_size"]
        kwargs["obs_mean"] = torch.randn(n) * 0.5
        kwargs["obs_std"] = torch.rand(n) + 0.5
    return Actor(**kwargs).eval()


def rollout(actor: Actor, obs: np.ndarray) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    actions = np.zeros((len(obs), actor.action_size), dtype=np.float32)
    extra: dict[str, np.ndarray] = {}
    state = None
    with torch.no_grad():
        for t, o in enumerate(obs):
            if t == RESET_STEP:
                state = None
            if t == SNAPSHOT_STEP and state is not None:
                extra["snapshot_h"] = state[0][0, 0].numpy().copy()
                extra["snapshot_c"] = state[1][0, 0].numpy().copy()
            action, state = actor.act(torch.from_numpy(o).view(1, 1, -1), state)
            actions[t] = action.view(-1).numpy()
    return actions, extra


def main() -> None:
    torch.set_num_threads(1)
    for name, (kwargs, seed) in ARCHITECTURES.items():
        actor = make_actor(kwargs, seed)
        save_actor(
            actor,
            HERE / f"{name}.safetensors",
            Provenance(task="A1", anatomies=("golden",), exploration_steps=0, commit="golden"),
        )
        rng = np.random.default_rng(seed)
        obs = rng.uniform(-2.0, 2.0, size=(STEPS, actor.obs_size)).astype(np.float32)
        actions, extra = rollout(actor, obs)
        save_file(
            {"obs": obs, "actions": actions, **extra},
            os.fspath(HERE / f"{name}.rollout.safetensors"),
            metadata={
                "reset_step": str(RESET_STEP),
                "snapshot_step": str(SNAPSHOT_STEP),
                "torch_version": torch.__version__,
            },
        )
        print(f"{name}: {actor.obs_size} -> {actor.action_size}, wrote policy and rollout")


if __name__ == "__main__":
    main()
