"""Rollouts: the actor (or the expert, for demonstrations) drives a ``hmmarl.VecNavEnv``; ended
episodes come back as :class:`~hmmarl.train.replay.Episode` s.

Each environment's LSTM state starts at zero with its episode (as in the Rust runtime). The
vector env autoresets in the same step (``SAME_STEP``): an ended episode's last observation is
``infos["final_obs"]``. :meth:`Collector.cut` ends every running episode as truncated (kept,
bootstrapped) and reseeds the environments: the trainer does it at each checkpoint, so a run
resumed from a checkpoint continues exactly as the uninterrupted run.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from .._native import Policy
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
        names = {f.name for f in dataclasses.fields(cls)} - {"extra"}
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


@dataclass(frozen=True)
class Handover:
    """Episodes that start where earlier agents hand over: ``config`` is then a long task in HM
    mode whose last stage is agent ``agent`` (an index of ``hmmarl.SUB_TASKS``); the stages of
    the agents in ``policies`` (index -> exported actor) are driven by those frozen agents
    through the Rust runtime, their LSTM states reset exactly where the evaluator resets them
    (the TSM's ``reset_hidden_state``). Only the steps of agent ``agent`` are recorded: each
    stretch of them is one :class:`Episode` (one that ends because the TSM hands control back
    to an earlier agent counts as truncated). The environment steps of the earlier stages
    count towards the collector's steps."""

    agent: int
    policies: dict[int, str]


class Collector:
    """Steps ``num_envs`` environments of ``config``.

    ``source``: ``actor`` (stochastic SAC actions from ``actor``; uniform random while
    ``random=True``), or ``expert`` (the privileged expert, with ``noise`` on every second
    episode of each environment; the clean action is the label). ``labels``: record the
    expert's action for each visited state (needs ``expert_in_info`` for the actor).
    ``handover``: see :class:`Handover`. ``timing``: where the stepping and acting seconds
    are added (the trainer's own, so nothing is copied back and forth).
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
        handover: Handover | None = None,
        timing: Timing | None = None,
    ) -> None:
        self.expert = expert
        self.handover = handover
        self.prefix: dict[int, Policy] = {}
        if handover is not None:
            for k, path in handover.policies.items():
                policy = Policy.load(path)
                policy.reset_batch(num_envs)
                self.prefix[k] = policy
        self.labels = labels or expert
        cfg = config.replace(expert_in_info=self.labels and not expert)
        self.env = VecNavEnv(cfg, num_envs, threads=threads)
        self.num_envs = num_envs
        self.noise = noise
        self.rng = np.random.default_rng(seed)
        self.torch_gen = torch.Generator().manual_seed(seed)
        self.timing = Timing() if timing is None else timing
        self.steps = 0
        self.episodes_started = np.zeros(num_envs, np.int64)
        self.reseed(seed)

    def reseed(self, seed: int) -> None:
        obs, info = self.env.reset(seed=seed)
        self.obs = obs
        self._stage_info(info)
        self.expert_now = info["expert_action"] if "expert_action" in info else None
        self.tracks = [_Track(self.labels) for _ in range(self.num_envs)]
        self.state: tuple[torch.Tensor, torch.Tensor] | None = None
        self.episodes_started += 1

    def get_state(self) -> dict[str, Any]:
        """What a checkpoint keeps of the collector (its episodes are cut there)."""
        return {
            "rng": self.rng.bit_generator.state,
            "torch_gen": self.torch_gen.get_state(),
            "episodes_started": self.episodes_started.copy(),
        }

    def restore(self, state: dict[str, Any], seed: int) -> None:
        """Continues from :meth:`get_state` after a checkpoint that reseeded with ``seed``."""
        self.reseed(seed)
        self.rng.bit_generator.state = state["rng"]
        self.torch_gen.set_state(state["torch_gen"])
        self.episodes_started = np.asarray(state["episodes_started"]).copy()

    def _stage_info(self, info: dict[str, Any]) -> None:
        """Which agent the TSM made active for the next action, and whether its LSTM state
        starts afresh (hand-over runs only)."""
        if self.handover is not None:
            self.agent = np.asarray(info["agent"]).copy()
            self.fresh = np.asarray(info["reset_hidden_state"], bool).copy()

    def active(self) -> np.ndarray:
        """Rows whose next action is the trained agent's (and is recorded)."""
        if self.handover is None:
            return np.ones(self.num_envs, bool)
        return self.agent == self.handover.agent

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
        actions = self._own_actions(actor, random)
        if self.handover is not None:
            for k, policy in self.prefix.items():
                rows = self.agent == k
                if rows.any():
                    # Every row steps (the batch is fixed); a row's state matters only while
                    # its agent is active, and each activation resets it (reset_hidden_state).
                    a = policy.act_batch(self.obs, reset=self.fresh)
                    actions[rows] = a[rows]
        return actions

    def _own_actions(self, actor: Actor | None, random: bool) -> np.ndarray:
        n = self.num_envs
        if self.expert:
            if self.handover is None:
                clean = self.env.expert_actions()
            else:
                # Only the trained stage's rows ask the expert: it starts fresh at a hand-over.
                clean = self.env.expert_actions(self.active())
                clean = np.where(np.isnan(clean), 0.0, clean).astype(np.float32)
            noisy = (self.episodes_started % 2 == 1)[:, None] & (self.noise > 0)
            jitter = self.rng.normal(0.0, self.noise, (n, ACT)).astype(np.float32)
            self.expert_now = clean
            return np.where(noisy, np.clip(clean + jitter, -1.0, 1.0), clean).astype(np.float32)
        if random or actor is None:
            return self.rng.uniform(-1.0, 1.0, (n, ACT)).astype(np.float32)
        if self.handover is not None and self.state is not None and self.fresh.any():
            keep = torch.as_tensor(~self.fresh, dtype=torch.float32).view(1, -1, 1)
            keep = keep.to(self.state[0].device)
            self.state = (self.state[0] * keep, self.state[1] * keep)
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
            active = self.active()
            t1 = time.perf_counter()
            obs, rewards, terminated, truncated, info = self.env.step(actions)
            t2 = time.perf_counter()
            self.timing.acting += t1 - t0
            self.timing.env += t2 - t1
            self.steps += self.num_envs
            ended = terminated | truncated
            self._stage_info(info)
            handed_back = ~ended & active & ~self.active()
            for i in range(self.num_envs):
                tr = self.tracks[i]
                if active[i]:
                    tr.obs.append(self.obs[i].copy())
                    tr.actions.append(actions[i].copy())
                    tr.rewards.append(float(rewards[i]))
                    if tr.labels is not None:
                        label = self.expert_now[i] if self.expert_now is not None else None
                        tr.labels.append(
                            np.full(ACT, np.nan, np.float32) if label is None else label.copy()
                        )
                if handed_back[i]:
                    e = tr.episode(obs[i].copy(), False, False)
                    if e is not None:
                        done.append(e)
                        returns.append(float(e.rewards.sum()))
                    self.tracks[i] = _Track(self.labels)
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
    config: EnvConfig,
    episodes: int,
    noise: float,
    seed: int,
    num_envs: int = 8,
    threads: int = 1,
    handover: Handover | None = None,
    desc: str | None = None,
) -> list[Episode]:
    """``episodes`` expert episodes (every second one with action noise, labels clean); with
    ``handover``, from where the earlier agents hand over. ``desc`` shows a progress bar with
    that label (hand-over demonstrations of a chained task take minutes)."""
    collector = Collector(
        config,
        min(num_envs, max(1, episodes)),
        seed,
        threads=threads,
        expert=True,
        noise=noise,
        handover=handover,
    )
    out: list[Episode] = []
    with tqdm(total=episodes, desc=desc, disable=desc is None, dynamic_ncols=True) as bar:
        while len(out) < episodes:
            ended, _ = collector.step(None, 1)
            out.extend(ended)
            bar.update(min(len(ended), episodes - bar.n))
    return out[:episodes]
