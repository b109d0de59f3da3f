"""HM-MARL: hierarchical modular multi-agent RL for endovascular navigation (Python side).

- ``hmmarl.Policy``: an exported actor running in the Rust runtime (``crates/policy-runtime``);
  needs numpy only, so it works on the robot PC without torch.
- ``hmmarl.nets.Actor``: the torch module the runtime reproduces (imports torch).
- ``hmmarl.export``: ``save_actor`` / ``load_actor`` for policy files (imports torch).

Load errors derive from ``PolicyLoadError`` (itself a ``PolicyError``):
``PolicyIoError``, ``PolicyFormatError``, ``PolicyMetadataError``, ``PolicyTensorError``,
``PolicyValueError``. Bad arguments to ``act`` / ``act_batch`` raise ``ValueError``.
"""

from ._native import (
    Policy,
    PolicyError,
    PolicyFormatError,
    PolicyIoError,
    PolicyLoadError,
    PolicyMetadataError,
    PolicyTensorError,
    PolicyValueError,
)

__all__ = [
    "Policy",
    "PolicyError",
    "PolicyFormatError",
    "PolicyIoError",
    "PolicyLoadError",
    "PolicyMetadataError",
    "PolicyTensorError",
    "PolicyValueError",
]
