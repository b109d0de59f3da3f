"""Writing and reading policy files (safetensors, format in ``crates/policy-runtime/README.md``)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from safetensors import safe_open
from safetensors.torch import save_file

from .nets import Actor

FORMAT_NAME = "hmmarl-policy"
FORMAT_VERSION = 1


@dataclass(frozen=True)
class Provenance:
    """Where a policy came from (stored in the file's metadata)."""

    task: str
    anatomies: Sequence[str] = field(default_factory=tuple)
    exploration_steps: int = 0
    commit: str = "unknown"


def _float_list(values: torch.Tensor) -> str:
    # float32 -> float64 is exact and repr() round-trips, so the runtime reads the same bits.
    return json.dumps([float(v) for v in values.detach().cpu().to(torch.float32).tolist()])


def actor_metadata(actor: Actor, provenance: Provenance | Mapping[str, object]) -> dict[str, str]:
    """The ``__metadata__`` map for ``actor`` (every key of format version 1)."""
    if isinstance(provenance, Mapping):
        provenance = Provenance(**provenance)  # type: ignore[arg-type]
    if provenance.exploration_steps < 0:
        raise ValueError("exploration_steps must be >= 0")
    return {
        "format": FORMAT_NAME,
        "format_version": str(FORMAT_VERSION),
        "obs_size": str(actor.obs_size),
        "action_size": str(actor.action_size),
        "lstm_hidden_size": str(actor.lstm_hidden_size),
        "mlp_layers": json.dumps(actor.mlp_layers),
        "activation": actor.activation,
        "action_squash": actor.action_squash,
        "action_scale": _float_list(actor.action_scale),
        "action_offset": _float_list(actor.action_offset),
        "obs_normalization": "mean_std" if actor.normalize else "none",
        "task": provenance.task,
        "anatomies": json.dumps(list(provenance.anatomies)),
        "exploration_steps": str(int(provenance.exploration_steps)),
        "commit": provenance.commit,
    }


def save_actor(
    actor: Actor, path: str | os.PathLike[str], metadata: Provenance | Mapping[str, object]
) -> None:
    """Writes ``actor`` as a policy file; ``metadata`` is the provenance (task, anatomies,
    exploration_steps, commit), the architecture keys are taken from the actor."""
    tensors = {
        name: tensor.detach().cpu().to(torch.float32).contiguous()
        for name, tensor in actor.state_dict().items()
    }
    save_file(tensors, os.fspath(path), metadata=actor_metadata(actor, metadata))


def read_metadata(path: str | os.PathLike[str]) -> dict[str, str]:
    """The raw ``__metadata__`` map of a policy file."""
    with safe_open(os.fspath(path), framework="pt") as f:
        return dict(f.metadata() or {})


def load_actor(path: str | os.PathLike[str]) -> tuple[Actor, Provenance]:
    """Rebuilds the torch ``Actor`` from a policy file (for fine-tuning or parity checks).

    Only minimal checks: ``hmmarl.Policy.load`` is the validator of record."""
    meta = read_metadata(path)
    if meta.get("format") != FORMAT_NAME or meta.get("format_version") != str(FORMAT_VERSION):
        raise ValueError(f"{os.fspath(path)} is not a {FORMAT_NAME} v{FORMAT_VERSION} file")
    tensors: dict[str, torch.Tensor] = {}
    with safe_open(os.fspath(path), framework="pt") as f:
        for name in f.keys():
            tensors[name] = f.get_tensor(name)
    normalize = meta["obs_normalization"] == "mean_std"
    actor = Actor(
        obs_size=int(meta["obs_size"]),
        action_size=int(meta["action_size"]),
        lstm_hidden_size=int(meta["lstm_hidden_size"]),
        mlp_layers=json.loads(meta["mlp_layers"]),
        activation=meta["activation"],
        action_squash=meta["action_squash"],
        action_scale=np.asarray(json.loads(meta["action_scale"]), dtype=np.float32).tolist(),
        action_offset=np.asarray(json.loads(meta["action_offset"]), dtype=np.float32).tolist(),
        obs_mean=tensors["obs_mean"] if normalize else None,
        obs_std=tensors["obs_std"] if normalize else None,
    )
    actor.load_state_dict(tensors, strict=True)
    provenance = Provenance(
        task=meta["task"],
        anatomies=tuple(json.loads(meta["anatomies"])),
        exploration_steps=int(meta["exploration_steps"]),
        commit=meta["commit"],
    )
    return actor, provenance
