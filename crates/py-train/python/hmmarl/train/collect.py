"""Rollouts: the actor (or the expert, for demonstrations) drives a ``hmmarl.VecNavEnv``; ended
episodes come back as :class:`~hmmarl.train.replay.Episode` s.

Each environment's LSTM state starts at zero with its episode (as in the Rust runtime). The
vector env autoresets in the same step (``SAME_STEP``): an ended episode's last observation is
``infos["final_obs"]``. :meth:`Collector.cut` ends every running episode as truncated (kept,
bootstrapped) and reseeds the environments: the trainer does it at each checkpoint, so a run
resumed from a checkpoint continues exactly as the uninterrupted run.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np
import torch

from ..envs import EnvConfig, VecNavEnv
from ..nets import Actor
from .replay import ACT, Episode


@dataclass
class Timing:
    """Seconds spent per part of training."""

    env: float = 0.0
    acting: float = 0.0
    update: float = 0.0
    sampling: float = 0.0
    evaluation: float = 0.0
    demos: float = 0.0
    extra: dict[str, float] = field(default_factory=dict)

    def add(self, other: Timing) -> None:
        self.env += other.env
        self.acting += other.acting
        self.update += other.update
        self.sampling += other.sampling
        self.evaluation += other.evaluation
        self.demos += other.demos
        for k, v in other.extra.items():
            self.extra[k] = self.extra.get(k, 0.0) + v

    @classmethod
    def from_dict(cls, d: dict[str, float]) -> Timing:
        names = ("env", "acting", "update", "sampling", "evaluation", "demos")
        return cls(
            **{k: d[k] for k in names if k in d},
            extra={k: v for k, v in d.items() if k not in names},
        )

    def as_dict(self) -> dict[str, float]:
        return {
            **self.extra,
            "env": self.env,
            "acting": self.acting,
            "update": self.update,
            "sampling": self.sampling,
            "evaluation": self.evaluation,
            "demos": self.demos,
        }


class _Track:
    def __init__(self, labels: bool) -> None:
        self.obs: list[np.ndarray] = []
        self.actions: list[np.ndarray] = []
        self.rewards: list[float] = []
        self.labels: list[np.ndarray] | None = [] if labels else None

    def episode(self, final_obs: np.ndarray, terminated: bool, success: bool) -> Episode | None:
        if not self.actions:
            return None
        return Episode(
            obs=np.asarray([*self.obs, final_obs], np.float32),
            actions=np.asarray(self.actions, np.float32),
            rewards=np.asarray(self.rewards, np.float32),
            terminated=terminated,
            success=success,
            labels=None if self.labels is None else np.asarray(self.labels, np.float32),
        )


class Collector:
    """Steps ``num_envs`` environments of ``config``.

    ``source``: ``actor`` (stochastic SAC actions from ``actor``; uniform random while
    ``random=True``), or ``expert`` (the privileged expert, with ``noise`` on every second
    episode of each environment; the clean action is the label). ``labels``: record the
    expert's action for each visited state (needs ``expert_in_info`` for the actor).
    """

    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        seed: int,
        *,
        threads: int = 1,
        labels: bool = False,
        expert: bool = False,
        noise: float = 0.0,
    ) -> None:
        self.expert = expert
        self.labels = labels or expert
        cfg = config.replace(expert_in_info=self.labels and not expert)
        self.env = VecNavEnv(cfg, num_envs, threads=threads)
        self.num_envs = num_envs
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator().manual_seed(seed)
        self.timing = Timing()
        self.steps = 0
        self.episodes_started = np.zeros(num_envs, np.int64)
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        obs, info = self.env.reset(seed=seed)
        self.obs = obs
        self.expert_now = info["expert_action"] if "expert_action" in info else None
        self.tracks = [_Track(self.labels) for _ in range(self.num_envs)]
        self.state: tuple[torch.Tensor, torch.Tensor] | None = None
        self.episodes_started += 1

    def cut(self, seed: int) -> list[Episode]:
        """Ends every running episode as truncated (kept, bootstrapped from its last
        observation), then resets all environments with ``seed``."""
        out = []
        for i, track in enumerate(self.tracks):
            e = track.episode(self.obs[i].copy(), False, False)
            if e is not None:
                out.append(e)
        self.reseed(seed)
        return out

    def _actions(self, actor: Actor | None, random: bool) -> np.ndarray:
        n = self.num_envs
        if self.expert:
            clean = self.env.expert_actions()
            noisy = (self.episodes_started % 2 == 1)[:, None] & (self.noise > 0)
            jitter = self.rng.normal(0.0, self.noise, (n, ACT)).astype(np.float32)
            self.expert_now = clean
            return np.where(noisy, np.clip(clean + jitter, -1.0, 1.0), clean).astype(np.float32)
        if random or actor is None:
            return self.rng.uniform(-1.0, 1.0, (n, ACT)).astype(np.float32)
        device = next(actor.parameters()).device
        with torch.no_grad():
            x = torch.as_tensor(self.obs, dtype=torch.float32).unsqueeze(1).to(device)
            mean, log_std, self.state = actor(x, self.state)
            std = log_std.clamp(-5.0, 2.0).exp()
            noise = torch.randn(mean.shape, generator=self.torch_gen).to(device)
            a = torch.tanh(mean + std * noise)
        return a[:, 0].cpu().numpy().astype(np.float32)

    def step(
        self, actor: Actor | None, steps: int, random: bool = False
    ) -> tuple[list[Episode], list[float]]:
        """``steps`` vector steps; returns the ended episodes and their returns."""
        done: list[Episode] = []
        returns: list[float] = []
        for _ in range(steps):
            t0 = time.perf_counter()
            actions = self._actions(actor, random)
            t1 = time.perf_counter()
            obs, rewards, terminated, truncated, info = self.env.step(actions)
            t2 = time.perf_counter()
            self.timing.acting += t1 - t0
            self.timing.env += t2 - t1
            self.steps += self.num_envs
            ended = terminated | truncated
            for i in range(self.num_envs):
                tr = self.tracks[i]
                tr.obs.append(self.obs[i].copy())
                tr.actions.append(actions[i].copy())
                tr.rewards.append(float(rewards[i]))
                if tr.labels is not None:
                    label = self.expert_now[i] if self.expert_now is not None else None
                    tr.labels.append(
                        np.full(ACT, np.nan, np.float32) if label is None else label.copy()
                    )
                if ended[i]:
                    final = info["final_obs"][i]
                    success = bool(info["final_info"]["success"][i])
                    e = tr.episode(final.copy(), bool(terminated[i]), success)
                    if e is not None:
                        done.append(e)
                        returns.append(float(e.rewards.sum()))
                    self.tracks[i] = _Track(self.labels)
            if not self.expert:
                self.expert_now = info["expert_action"] if "expert_action" in info else None
            if ended.any():
                self.episodes_started += ended
                if self.state is not None:
                    keep = torch.as_tensor(~ended, dtype=torch.float32).view(1, -1, 1)
                    keep = keep.to(self.state[0].device)
                    self.state = (self.state[0] * keep, self.state[1] * keep)
            self.obs = obs
        return done, returns


def demonstrations(
    config: EnvConfig, episodes: int, noise: float, seed: int, num_envs: int = 8, threads: int = 1
) -> list[Episode]:
    """``episodes`` expert episodes (every second one with action noise, labels clean)."""
    collector = Collector(
        config, min(num_envs, max(1, episodes)), seed, threads=threads, expert=True, noise=noise
    )
    out: list[Episode] = []
    while len(out) < episodes:
        ended, _ = collector.step(None, 1)
        out.extend(ended)
    return out[:episodes]
