"""Episode replay with sequence windows (recurrent SAC).

Whole episodes are stored (observations ``T + 1`` including the final one, actions, rewards,
whether the episode terminated, optional expert labels). A batch is ``n`` windows of
``burn_in + window`` steps: an episode is drawn with probability proportional to its length, a
start ``p`` uniformly in ``[0, max(0, T - burn_in - window)]``; the LSTMs start from zero at
``p``. The first ``burn_in`` steps only set the state (masked out of the losses) unless ``p = 0``,
where the zero state is the true one and every step trains. Steps past the episode's end are
padding (masked).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

OBS = 18
ACT = 4


@dataclass
class Episode:
    """One episode: ``obs[T + 1]``, ``actions[T]``, ``rewards[T]``, ``terminated`` (the last step
    ended it for good: no bootstrap), ``labels[T]`` (expert actions, NaN where none)."""

    obs: npt.NDArray[np.float32]
    actions: npt.NDArray[np.float32]
    rewards: npt.NDArray[np.float32]
    terminated: bool
    success: bool
    labels: npt.NDArray[np.float32] | None = None

    def __post_init__(self) -> None:
        t = len(self.actions)
        if t < 1 or self.obs.shape != (t + 1, OBS) or self.actions.shape != (t, ACT):
            raise ValueError(
                f"episode shapes obs {self.obs.shape}, actions {self.actions.shape}: "
                f"expected ({t + 1}, {OBS}) and ({t}, {ACT})"
            )
        if self.rewards.shape != (t,):
            raise ValueError(f"rewards shape {self.rewards.shape}, expected ({t},)")
        if self.labels is not None and self.labels.shape != (t, ACT):
            raise ValueError(f"labels shape {self.labels.shape}, expected ({t}, {ACT})")

    def __len__(self) -> int:
        return len(self.actions)


@dataclass
class Batch:
    """``n`` windows of ``L = burn_in + window`` steps (numpy; the trainer moves them to torch).

    ``obs[n, L + 1]``, ``actions[n, L]``, ``rewards[n, L]``, ``done[n, L]`` (1 at a terminating
    step), ``mask[n, L]`` (1 on trained steps), ``labels[n, L]``, ``label_mask[n, L]``."""

    obs: npt.NDArray[np.float32]
    actions: npt.NDArray[np.float32]
    rewards: npt.NDArray[np.float32]
    done: npt.NDArray[np.float32]
    mask: npt.NDArray[np.float32]
    labels: npt.NDArray[np.float32]
    label_mask: npt.NDArray[np.float32]

    @staticmethod
    def concat(a: Batch, b: Batch) -> Batch:
        return Batch(
            *(np.concatenate([x, y]) for x, y in zip(a.astuple(), b.astuple(), strict=True))
        )

    def astuple(self) -> tuple[npt.NDArray[np.float32], ...]:
        return (
            self.obs,
            self.actions,
            self.rewards,
            self.done,
            self.mask,
            self.labels,
            self.label_mask,
        )


class EpisodeReplay:
    """FIFO buffer of at most ``capacity`` episodes."""

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError("capacity must be >= 1")
        self.capacity = capacity
        self.episodes: list[Episode] = []
        self._next = 0
        self.steps = 0

    def __len__(self) -> int:
        return len(self.episodes)

    def add(self, episode: Episode) -> None:
        if len(self.episodes) < self.capacity:
            self.episodes.append(episode)
        else:
            self.steps -= len(self.episodes[self._next])
            self.episodes[self._next] = episode
            self._next = (self._next + 1) % self.capacity
        self.steps += len(episode)

    def sample(self, rng: np.random.Generator, n: int, window: int, burn_in: int) -> Batch:
        if not self.episodes:
            raise ValueError("cannot sample from an empty replay")
        length = burn_in + window
        lengths = np.array([len(e) for e in self.episodes], dtype=np.float64)
        picks = rng.choice(len(self.episodes), size=n, p=lengths / lengths.sum())
        obs = np.zeros((n, length + 1, OBS), np.float32)
        actions = np.zeros((n, length, ACT), np.float32)
        rewards = np.zeros((n, length), np.float32)
        done = np.zeros((n, length), np.float32)
        mask = np.zeros((n, length), np.float32)
        labels = np.zeros((n, length, ACT), np.float32)
        label_mask = np.zeros((n, length), np.float32)
        for row, k in enumerate(picks):
            e = self.episodes[k]
            t = len(e)
            p = int(rng.integers(0, max(0, t - length) + 1))
            m = min(length, t - p)
            obs[row, : m + 1] = e.obs[p : p + m + 1]
            actions[row, :m] = e.actions[p : p + m]
            rewards[row, :m] = e.rewards[p : p + m]
            if e.terminated and p + m == t:
                done[row, m - 1] = 1.0
            first = 0 if p == 0 else burn_in
            mask[row, first:m] = 1.0
            if e.labels is not None:
                lab = e.labels[p : p + m]
                ok = np.isfinite(lab).all(axis=1)
                labels[row, :m] = np.where(ok[:, None], lab, 0.0)
                label_mask[row, :m] = ok * mask[row, :m]
        return Batch(obs, actions, rewards, done, mask, labels, label_mask)

    def state(self) -> dict[str, object]:
        """Everything needed to rebuild the buffer (saved in checkpoints)."""
        return {"capacity": self.capacity, "next": self._next, "episodes": self.episodes}

    @classmethod
    def from_state(cls, state: dict[str, object]) -> EpisodeReplay:
        replay = cls(int(state["capacity"]))  # type: ignore[arg-type]
        replay.episodes = list(state["episodes"])  # type: ignore[call-overload]
        replay._next = int(state["next"])  # type: ignore[arg-type]
        replay.steps = sum(len(e) for e in replay.episodes)
        return replay
