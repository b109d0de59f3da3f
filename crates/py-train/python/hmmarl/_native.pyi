"""Type stubs of the native module (``crates/py-train/src/lib.rs``)."""

import os

import numpy as np
import numpy.typing as npt

class PolicyError(Exception):
    """Base class of the errors raised by hmmarl.Policy."""

class PolicyLoadError(PolicyError):
    """A policy file or buffer cannot be loaded."""

class PolicyIoError(PolicyLoadError):
    """The policy file cannot be read."""

class PolicyFormatError(PolicyLoadError):
    """The safetensors container is malformed."""

class PolicyMetadataError(PolicyLoadError):
    """The metadata is missing a key, has an unknown key or an invalid value."""

class PolicyTensorError(PolicyLoadError):
    """A tensor is missing, unexpected, or has the wrong dtype or shape."""

class PolicyValueError(PolicyLoadError):
    """A weight is not finite, or an observation std is not positive."""

class Policy:
    """An exported actor running in the Rust runtime."""

    @staticmethod
    def load(path: str | os.PathLike[str]) -> Policy: ...
    @staticmethod
    def from_bytes(data: bytes) -> Policy: ...
    def reset(self) -> None: ...
    def act(self, obs: npt.ArrayLike) -> npt.NDArray[np.float32]: ...
    def reset_batch(self, batch_size: int) -> None: ...
    @property
    def batch_size(self) -> int: ...
    def act_batch(
        self, obs: npt.ArrayLike, reset: npt.ArrayLike | None = None
    ) -> npt.NDArray[np.float32]: ...
    def get_state(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    def set_state(self, h: npt.ArrayLike, c: npt.ArrayLike) -> None: ...
    def get_batch_state(self) -> tuple[npt.NDArray[np.float32], npt.NDArray[np.float32]]: ...
    def set_batch_state(self, h: npt.ArrayLike, c: npt.ArrayLike) -> None: ...
    @property
    def obs_size(self) -> int: ...
    @property
    def action_size(self) -> int: ...
    @property
    def lstm_hidden_size(self) -> int: ...
    @property
    def mlp_layers(self) -> list[int]: ...
    @property
    def activation(self) -> str: ...
    @property
    def architecture(self) -> str: ...
    @property
    def metadata(self) -> dict[str, str]: ...
