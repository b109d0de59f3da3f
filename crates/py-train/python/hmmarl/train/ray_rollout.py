"""Scale-out on Ray: rollout workers are Ray actors, each holding a ``VecNavEnv`` (through a
:class:`~hmmarl.train.collect.Collector`), feeding one learner. Each round the learner sends the
actor's weights, every worker steps its environments while the learner does the updates owed
for the data of the round before, then the episodes come back. On the local machine by default
(``ray.init()``), on a cluster with an address (``--ray ADDRESS``)."""

from __future__ import annotations

import math
from typing import Any

import ray
import torch

from ..envs import EnvConfig
from ..nets import Actor
from .collect import Collector, Timing
from .replay import ACT, OBS


@ray.remote(num_cpus=1)
class RolloutWorker:
    def __init__(
        self,
        config: EnvConfig,
        num_envs: int,
        seed: int,
        threads: int,
        labels: bool,
        lstm: int,
        mlp: tuple[int, ...],
    ) -> None:
        torch.set_num_threads(1)
        self.collector = Collector(config, num_envs, seed, threads=threads, labels=labels)
        self.actor = Actor(OBS, ACT, lstm_hidden_size=lstm, mlp_layers=mlp)

    def collect(
        self, weights: dict[str, Any], steps: int, random: bool
    ) -> tuple[list[Any], int, dict[str, float]]:
        self.actor.load_state_dict(weights)
        before = Timing(env=self.collector.timing.env, acting=self.collector.timing.acting)
        episodes, _ = self.collector.step(self.actor, steps, random)
        t = self.collector.timing
        return (
            episodes,
            steps * self.collector.num_envs,
            {"env": t.env - before.env, "acting": t.acting - before.acting},
        )

    def cut(self, seed: int) -> list[Any]:
        return self.collector.cut(seed)

    def get_state(self) -> dict[str, Any]:
        return self.collector.get_state()

    def restore(self, state: dict[str, Any], seed: int) -> None:
        self.collector.restore(state, seed)


class RayCollectors:
    def __init__(self, trainer: Any, address: str | None) -> None:
        if trainer.handover_files:
            raise ValueError(
                f"{trainer.task}: hand-over training (handover = ...) runs local collectors "
                "only; drop --ray"
            )
        if not ray.is_initialized():
            ray.init(address=address, include_dashboard=False, log_to_driver=False)
        r, s = trainer.exp.run, trainer.exp.sac
        self.workers = [
            RolloutWorker.remote(
                trainer.env_config,
                r.num_envs,
                trainer._collector_seed(0) + 7919 * i,
                r.env_threads,
                trainer.exp.demo.label_online,
                s.lstm_hidden,
                s.mlp,
            )
            for i in range(r.ray_workers)
        ]
        self.steps_per_round = max(1, math.ceil(64 / r.num_envs))
        self.pending: list[Any] = []
        self.timing = trainer.timing

    def collector_states(self) -> list[dict[str, Any]]:
        return list(ray.get([w.get_state.remote() for w in self.workers]))

    def restore(self, states: list[dict[str, Any]], seed: int) -> None:
        ray.get(
            [
                w.restore.remote(st, seed + 7919 * i)
                for i, (w, st) in enumerate(zip(self.workers, states, strict=True))
            ]
        )

    def collect(self, trainer: Any, random: bool) -> tuple[list[Any], int]:
        weights = {k: v.cpu() for k, v in trainer.sac.actor.state_dict().items()}
        futures = [w.collect.remote(weights, self.steps_per_round, random) for w in self.workers]
        # The learner works through what is owed while the workers step.
        trainer.do_updates(trainer.updates_owed())
        episodes: list[Any] = []
        steps = 0
        for eps, n, t in ray.get(futures):
            episodes.extend(eps)
            steps += n
            self.timing.env += t["env"]
            self.timing.acting += t["acting"]
        return episodes, steps

    def learn(self, trainer: Any) -> None:
        # Updates run in collect(), beside the workers.
        pass

    def cut(self, seed: int) -> list[Any]:
        out: list[Any] = []
        for batch in ray.get([w.cut.remote(seed + 7919 * i) for i, w in enumerate(self.workers)]):
            out.extend(batch)
        return out

    def close(self) -> None:
        for w in self.workers:
            ray.kill(w)
