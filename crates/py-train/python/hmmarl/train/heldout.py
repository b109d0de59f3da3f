"""The held-out anatomy set is for evaluation only: training refuses it.

``assets/vessels/heldout/`` holds anatomies generated from the generator seeds reserved for
evaluation (:data:`RESERVED_GENERATOR_SEEDS`, ``vessel_tree::generator::heldout::RESERVED_SEEDS``
in Rust; the manifest ``assets/vessels/heldout/manifest.json`` states the range and a test holds
the three to one another) and augmented variants of the ten patients. ``hmmarl eval --anatomy
heldout`` evaluates on it. An experiment whose training or periodic-evaluation anatomies touch
it is refused by :func:`hmmarl.train.load` (the periodic evaluation picks the checkpoint that is
shipped, so evaluating on the set during training would tune the agents to it); anything that
generates anatomies during training must pass its seeds through :func:`check_generator_seed`.
"""

from __future__ import annotations

import json
import os
from pathlib import PurePath

#: Generator seeds reserved for the held-out set.
RESERVED_GENERATOR_SEEDS = range(90_000, 100_000)
#: The set's name (``hmmarl eval --anatomy heldout``) and its members' name prefix.
SET_NAME = "heldout"
MEMBER_PREFIX = "heldout-"


class HeldOutError(ValueError):
    """A training run asked for a held-out anatomy or a reserved generator seed."""


def check_generator_seed(seed: int) -> int:
    """``seed`` if a training run may generate an anatomy from it; raises otherwise."""
    if seed in RESERVED_GENERATOR_SEEDS:
        raise HeldOutError(
            f"generator seed {seed} is reserved for the held-out evaluation set "
            f"({RESERVED_GENERATOR_SEEDS.start}-{RESERVED_GENERATOR_SEEDS.stop - 1}); "
            "training may not generate anatomies from it"
        )
    return seed


def held_out_reason(spec: str | os.PathLike[str]) -> str | None:
    """Why the anatomy ``spec`` (a name or a JSON file) belongs to the held-out set, or None."""
    text = os.fspath(spec)
    path = PurePath(text)
    stem = path.name.removesuffix(".json").lower()
    if stem == SET_NAME:
        return "it is the held-out set"
    if stem.startswith(MEMBER_PREFIX):
        return f"{path.name} is a member of the held-out set"
    parts = [p.lower() for p in path.parts]
    if any(a == "vessels" and b == SET_NAME for a, b in zip(parts, parts[1:], strict=False)):
        return "it lies in the held-out set's directory"
    if text.endswith(".json") and os.path.isfile(text):
        # A member copied under another file name keeps the name stored in it.
        try:
            with open(text, encoding="utf-8") as f:
                stored = json.load(f).get("name", "")
        except (OSError, ValueError, AttributeError):
            return None
        if isinstance(stored, str) and stored.lower().startswith(MEMBER_PREFIX):
            return f"its stored name {stored!r} is a member of the held-out set"
    return None


def check_training_anatomies(anatomies: tuple[str, ...] | list[str], where: str) -> None:
    """Raises :class:`HeldOutError` naming ``where`` if any anatomy is held out."""
    for a in anatomies:
        reason = held_out_reason(a)
        if reason is not None:
            raise HeldOutError(
                f"{where}: anatomy {a!r} is reserved for evaluation ({reason}); "
                "training and its checkpoint selection may not use the held-out set"
            )
