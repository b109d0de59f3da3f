"""The training loop: demonstrations, rollouts, updates, checkpoints, evaluation, export.

One agent at a time (``train_agent``); ``train`` runs every agent of an experiment in order,
each under ``OUT/<TASK>/``. What is written there:

- ``checkpoint.pt``: networks, optimisers, entropy temperature, counters, every RNG state and
  both replays (online and demonstrations), written atomically at each checkpoint;
- ``demos-<phase>.pt``: each phase of demonstration collection (``own``, ``from-<TASK>``) as
  soon as it is done, used again by a later sitting that starts before the first checkpoint;
- ``tb/``: TensorBoard scalars; ``curves.csv`` and ``curve.png``: the evaluation success rate
  (evaluation targets, Rust evaluator) against environment steps;
- ``eval/<step>/<TASK>.safetensors``: the actor at each evaluation; ``best/<TASK>.safetensors``
  (+ ``best/<TASK>.json``, the provenance) the best so far; ``timing.json``: where the time went.
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import os
import shutil
import subprocess
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import partial
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm import tqdm

from .. import SUB_TASKS, export
from ..evaluation import evaluate
from .collect import Collector, Handover, Timing, demonstrations
from .config import CHAIN_PREFIX, AgentSpec, Experiment
from .heldout import check_training_anatomies
from .replay import Batch, Episode, EpisodeReplay
from .sac import Sac

CHECKPOINT = "checkpoint.pt"
#: Format tag of a saved demonstration phase (``out/<TASK>/demos-<phase>.pt``).
DEMOS_FORMAT = "hmmarl-train-demos-1"
CURVE_FIELDS = [
    "env_steps",
    "updates",
    "wall_s",
    "eval_success_pct",
    "eval_success_low_pct",
    "eval_success_high_pct",
    "eval_procedure_time_s",
    "train_success_pct",
    "train_return",
]


def git_commit() -> str:
    """The checkout's commit (``-dirty`` with uncommitted changes to tracked files)."""

    def git(*args: str) -> str:
        root = Path(__file__).resolve().parents[5]
        return subprocess.run(
            ["git", "-C", str(root), *args], capture_output=True, text=True, check=True
        ).stdout.strip()

    try:
        commit = git("rev-parse", "--short=12", "HEAD")
        dirty = git("status", "--porcelain", "--untracked-files=no")
        return commit + ("-dirty" if dirty else "")
    except (OSError, subprocess.CalledProcessError, IndexError):
        return "unknown"


def _seed(base: int, *parts: int) -> int:
    """A seed of its own for each purpose (ChaCha-free: numpy's SeedSequence)."""
    return int(np.random.SeedSequence([base, *parts]).generate_state(1, np.uint32)[0])


def _split(n: int, parts: int) -> list[int]:
    """``n`` environments shared by ``parts`` collectors as evenly as integers allow."""
    return [n // parts + (1 if i < n % parts else 0) for i in range(parts)]


def _wilson(k: int, n: int, z: float = 1.959963984540054) -> tuple[float, float]:
    """The 95 % Wilson interval of ``k`` successes in ``n`` (the evaluator's interval, for
    the pooled success of several chains)."""
    if n == 0:
        return 0.0, 1.0
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


@dataclass(frozen=True)
class Chain:
    """Where the rollouts of an agent run: its own sub-task, or one hand-over chain."""

    task: str
    config: Any
    handover: Handover | None


@dataclass
class Progress:
    env_steps: int = 0
    episodes: int = 0
    next_checkpoint: int = 0
    next_eval: int = 0
    checkpoints: int = 0
    wall_s: float = 0.0
    best_success: float = -1.0
    best_step: int = -1
    rows: list[dict[str, Any]] = field(default_factory=list)
    recent_success: list[float] = field(default_factory=list)
    recent_return: list[float] = field(default_factory=list)


class AgentTrainer:
    """Trains the agent ``spec`` of ``exp`` under ``out``."""

    def __init__(
        self,
        exp: Experiment,
        spec: AgentSpec,
        out: Path,
        *,
        ray_address: str | None = None,
        use_ray: bool = False,
        quiet: bool = False,
        time_limit_s: float | None = None,
        stop_after_checkpoints: int | None = None,
    ) -> None:
        self.exp, self.spec, self.out = exp, spec, out
        # Stop (after saving) at the first checkpoint past this wall time of this call, or after
        # this many checkpoints of this call: a run that must fit a session resumes from there.
        self.time_limit_s = time_limit_s
        self.stop_after_checkpoints = stop_after_checkpoints
        self.stopped_early = False
        self.task = spec.task
        self.total = exp.steps(spec)
        self.env_config = exp.env_config(spec)
        # Also here, for experiments built without `load`/`from_dict`.
        check_training_anatomies(self.env_config.anatomies, f"[env] anatomy of {self.task}")
        check_training_anatomies(exp.eval.anatomies, "[eval] anatomies")
        self.handover_files: dict[str, Path] = {}
        # The rollouts' environments: the sub-task's, or the chained long tasks (hand-over).
        self.chains = [Chain(self.task, self.env_config, None)]
        if spec.handover is not None:
            if exp.mode != "hm":
                raise ValueError(f"{self.task}: handover needs mode = 'hm'")
            self.chains = []
            for chain in spec.chains():
                files = {}
                for name in CHAIN_PREFIX[chain]:
                    path = Path(spec.handover) / f"{name}.safetensors"
                    if not path.is_file():
                        raise FileNotFoundError(
                            f"{self.task}: handover = {spec.handover!r} has no "
                            f"{name}.safetensors (the agent of the stage before {self.task})"
                        )
                    files[name] = path
                self.handover_files.update(files)
                handover = Handover(
                    agent=SUB_TASKS.index(self.task),
                    policies={SUB_TASKS.index(n): str(p) for n, p in files.items()},
                )
                self.chains.append(Chain(chain, exp.handover_config(spec, chain), handover))
        self.quiet = quiet
        self.use_ray = use_ray
        self.ray_address = ray_address
        torch.set_num_threads(exp.run.torch_threads)
        device = "cuda" if torch.cuda.is_available() else "cpu"
        self.index = [a.task for a in exp.agents].index(self.task)
        self.seed = _seed(exp.seed, self.index)
        torch.manual_seed(self.seed)
        self.sac = Sac(exp.sac, device)
        self.rng = np.random.default_rng(_seed(self.seed, 1))
        self.update_gen = torch.Generator(device=device).manual_seed(_seed(self.seed, 2))
        self.online = EpisodeReplay(exp.sac.replay_episodes)
        self.demos = EpisodeReplay(max(1, exp.demo.episodes))
        self.progress = Progress(
            next_checkpoint=exp.run.checkpoint_every, next_eval=exp.eval.every_steps
        )
        self.timing = Timing()
        self.last_stats: dict[str, float] = {}
        self._writer: Any = None

    # ----------------------------------------------------------------- persistence
    def _collector_seed(self, k: int) -> int:
        return _seed(self.seed, 3, k)

    def state(self, collectors: list[dict[str, Any]]) -> dict[str, Any]:
        """The checkpoint; ``collectors``: each collector's ``get_state()``."""
        return {
            "format": "hmmarl-train-checkpoint-1",
            "task": self.task,
            "experiment": self.exp.to_dict(),
            "sac": self.sac.state_dict(),
            "online": self.online.state(),
            "demos": self.demos.state(),
            "progress": self.progress.__dict__,
            "timing": self.timing.as_dict(),
            "rng": self.rng.bit_generator.state,
            "update_gen": self.update_gen.get_state(),
            "collectors": collectors,
        }

    def save(self, collectors: list[dict[str, Any]]) -> None:
        path = self.out / CHECKPOINT
        tmp = path.with_suffix(".pt.tmp")
        torch.save(self.state(collectors), tmp)
        os.replace(tmp, path)

    def load(self) -> dict[str, Any] | None:
        path = self.out / CHECKPOINT
        if not path.exists():
            return None
        state = torch.load(path, map_location=self.sac.device, weights_only=False)
        if state.get("format") != "hmmarl-train-checkpoint-1" or state.get("task") != self.task:
            raise ValueError(f"{path} is not a checkpoint of {self.task}")
        if state["experiment"] != self.exp.to_dict():
            raise ValueError(
                f"{path} was written with other settings than {self.exp.source}; "
                "resume with the same experiment file"
            )
        self.sac.load_state_dict(state["sac"])
        self.online = EpisodeReplay.from_state(state["online"])
        self.demos = EpisodeReplay.from_state(state["demos"])
        self.progress = Progress(**state["progress"])
        t = state["timing"]
        self.timing = Timing.from_dict(t)
        self.rng.bit_generator.state = state["rng"]
        self.update_gen.set_state(state["update_gen"])
        return state

    # ----------------------------------------------------------------- logging
    @property
    def writer(self) -> Any:
        if self._writer is None:
            from torch.utils.tensorboard import SummaryWriter

            self._writer = SummaryWriter(str(self.out / "tb"))
        return self._writer

    def _scalar(self, name: str, value: float) -> None:
        self.writer.add_scalar(name, value, self.progress.env_steps)

    def _episodes_done(self, returns: list[float], successes: list[bool]) -> None:
        p = self.progress
        p.episodes += len(returns)
        p.recent_return = (p.recent_return + returns)[-50:]
        p.recent_success = (p.recent_success + [100.0 * s for s in successes])[-50:]

    def _say(self, message: str) -> None:
        if not self.quiet:
            tqdm.write(message, file=sys.stderr)

    # ----------------------------------------------------------------- pieces
    def bc_weight(self) -> float:
        d = self.exp.demo
        if d.bc_anneal_updates <= 0:
            return d.bc_weight
        f = min(1.0, self.sac.updates / d.bc_anneal_updates)
        return d.bc_weight + f * (d.bc_final_weight - d.bc_weight)

    def sample(self) -> Batch:
        s, d = self.exp.sac, self.exp.demo
        n_demo = int(round(s.batch_windows * d.batch_share)) if len(self.demos) else 0
        if len(self.online) == 0:
            n_demo = s.batch_windows
        parts = []
        if n_demo:
            parts.append(self.demos.sample(self.rng, n_demo, s.window, s.burn_in))
        if s.batch_windows - n_demo:
            parts.append(
                self.online.sample(self.rng, s.batch_windows - n_demo, s.window, s.burn_in)
            )
        return parts[0] if len(parts) == 1 else Batch.concat(parts[0], parts[1])

    def updates_owed(self) -> int:
        s = self.exp.sac
        learning = self.progress.env_steps - s.heat_up_steps
        if learning <= 0 or (len(self.online) == 0 and len(self.demos) == 0):
            return 0
        return max(0, int(learning / s.env_steps_per_update) - self.sac.updates)

    def do_updates(self, n: int) -> None:
        for _ in range(n):
            t0 = time.perf_counter()
            batch = self.sample()
            t1 = time.perf_counter()
            stats = self.sac.update(batch, self.bc_weight(), self.update_gen)
            t2 = time.perf_counter()
            self.timing.sampling += t1 - t0
            self.timing.update += t2 - t1
            self.last_stats = stats.__dict__
        if n and self.sac.updates % 50 < n:
            for k, v in self.last_stats.items():
                self._scalar(f"sac/{k}", v)
            self._scalar("sac/bc_weight", self.bc_weight())

    def export(self, path: Path) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        actor = self.sac.exported_actor().to("cpu")
        export.save_actor(
            actor,
            path,
            export.Provenance(
                task=self.task,
                anatomies=tuple(self.env_config.anatomies),
                exploration_steps=self.progress.env_steps,
                commit=git_commit(),
            ),
        )
        self.sac.exported_actor().to(self.sac.device)

    def provenance(self, success: float) -> dict[str, Any]:
        out = {
            "task": self.task,
            "experiment": self.exp.to_dict(),
            "commit": git_commit(),
            "env_steps": self.progress.env_steps,
            "updates": self.sac.updates,
            "wall_s": round(self.progress.wall_s, 1),
            "eval_success_pct": success,
            "timing_s": {k: round(v, 1) for k, v in self.timing.as_dict().items()},
            "torch": torch.__version__,
        }
        if self.handover_files:
            digests = self._handover_digests()
            out["handover"] = {
                name: {"path": str(p), "sha256": digests[name]}
                for name, p in self.handover_files.items()
            }
            tasks = [c.task for c in self.chains]
            out["eval_task"] = tasks[0] if len(tasks) == 1 else tasks
        return out

    def run_eval(self) -> dict[str, Any]:
        e = self.exp.eval
        p = self.progress
        t0 = time.perf_counter()
        folder = self.out / "eval" / f"{p.env_steps:09d}"
        self.export(folder / f"{self.task}.safetensors")
        # A hand-over agent is chosen on its chain (the long task, the earlier agents beside it).
        for name, path in self.handover_files.items():
            shutil.copy(path, folder / f"{name}.safetensors")
        report = evaluate(
            folder,
            mode="hm" if self.handover_files else "sa",
            tasks=[c.task for c in self.chains],
            anatomies=e.anatomies,
            episodes=e.episodes,
            seed=e.seed,
            max_steps=e.max_steps,
            devices=self.env_config.devices,
            compliant_walls=self.env_config.compliant_walls,
            drive_slip=any(g > 0 for g in self.env_config.drive_grip_n),
        )
        self.timing.evaluation += time.perf_counter() - t0
        summaries = report["summaries"]
        if len(summaries) == 1:
            (summary,) = summaries
            success = float(summary["success_pct"]["mean"])
            low, high = summary["success"]["low"], summary["success"]["high"]
            pt = summary["procedure_time_s"]
            time_s = pt["mean"] if pt["n"] else float("nan")
        else:
            # Several chains: chosen on the pooled success of all their episodes.
            k = sum(int(s["success"]["successes"]) for s in summaries)
            n = sum(int(s["success"]["trials"]) for s in summaries)
            success = 100.0 * k / n
            low, high = _wilson(k, n)
            times = [
                (s["procedure_time_s"]["mean"], s["procedure_time_s"]["n"])
                for s in summaries
                if s["procedure_time_s"]["n"]
            ]
            weight = sum(w for _, w in times)
            time_s = sum(t * w for t, w in times) / weight if weight else float("nan")
        row = {
            "env_steps": p.env_steps,
            "updates": self.sac.updates,
            "wall_s": round(p.wall_s, 1),
            "eval_success_pct": success,
            "eval_success_low_pct": round(100 * low, 2),
            "eval_success_high_pct": round(100 * high, 2),
            "eval_procedure_time_s": time_s,
            "train_success_pct": float(np.mean(p.recent_success)) if p.recent_success else 0.0,
            "train_return": float(np.mean(p.recent_return)) if p.recent_return else 0.0,
        }
        p.rows.append(row)
        self._scalar("eval/success_pct", success)
        (folder / "report.json").write_text(json.dumps(summaries, indent=1))
        if success > p.best_success:
            p.best_success, p.best_step = success, p.env_steps
            best = self.out / "best"
            best.mkdir(exist_ok=True)
            shutil.copy(folder / f"{self.task}.safetensors", best / f"{self.task}.safetensors")
            (best / f"{self.task}.json").write_text(
                json.dumps(self.provenance(success), indent=1) + "\n"
            )
        self.write_curves()
        return row

    def write_curves(self) -> None:
        with open(self.out / "curves.csv", "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
            w.writeheader()
            for row in self.progress.rows:
                w.writerow(row)
        from .plots import learning_curve

        learning_curve(self.progress.rows, self.out / "curve.png", self.task)

    def _handover_digests(self) -> dict[str, str]:
        """SHA-256 of each frozen earlier agent's file, by sub-task name."""
        return {
            name: hashlib.sha256(p.read_bytes()).hexdigest()
            for name, p in sorted(self.handover_files.items())
        }

    def _demo_phase(self, phase: str, collect: Callable[[], list[Episode]]) -> list[Episode]:
        """One phase of demonstration collection, kept in ``out/demos-<phase>.pt`` as soon as it
        is done: the first checkpoint comes only after the BC warm start and the first
        evaluations, and the hand-over demonstrations of an A3 agent take most of an hour, so
        a sitting that ends before then keeps its finished phases. A file is used again only if
        it was written for the same experiment, agent and phase and with the same hand-over
        policies (their SHA-256); each phase has its own seed, so loading it gives the episodes
        collecting it again would."""
        key = {
            "experiment": self.exp.to_dict(),
            "task": self.task,
            "phase": phase,
            "handover": self._handover_digests(),
        }
        path = self.out / f"demos-{phase}.pt"
        if path.exists():
            saved = torch.load(path, weights_only=False)
            if saved.get("format") == DEMOS_FORMAT and saved.get("key") == key:
                self._say(f"{self.task}: {len(saved['episodes'])} demonstrations from {path}")
                # The timings report what collecting cost, not what loading did.
                # (0 for files of the first version of this cache, which kept no time).
                self.timing.demos += float(saved.get("seconds", 0.0))
                return list(saved["episodes"])
            self._say(f"{self.task}: {path} was written for other settings; collecting again")
        t0 = time.perf_counter()
        episodes = collect()
        seconds = time.perf_counter() - t0
        self.timing.demos += seconds
        tmp = path.with_suffix(".pt.tmp")
        torch.save(
            {"format": DEMOS_FORMAT, "key": key, "seconds": seconds, "episodes": episodes}, tmp
        )
        os.replace(tmp, path)
        return episodes

    # ----------------------------------------------------------------- main loop
    def train(self) -> dict[str, Any]:
        self.out.mkdir(parents=True, exist_ok=True)
        resumed = self.load()
        exp = self.exp
        if resumed is None and exp.demo.episodes > 0:
            n = exp.demo.episodes
            handed = round(n * self.spec.handover_demos) if self.handover_files else 0
            if n - handed > 0:
                for ep in self._demo_phase(
                    "own",
                    partial(
                        demonstrations,
                        self.env_config,
                        n - handed,
                        exp.demo.noise,
                        _seed(self.seed, 4),
                        exp.run.num_envs,
                        exp.run.env_threads,
                        desc=None if self.quiet else f"{self.task} demonstrations",
                    ),
                ):
                    self.demos.add(ep)
            # The hand-over demonstrations, shared by the chains (the first chain keeps the
            # seed a single-chain run had).
            for i, (chain, count) in enumerate(
                zip(self.chains, _split(handed, len(self.chains)), strict=True)
            ):
                if count == 0 or chain.handover is None:
                    continue
                for ep in self._demo_phase(
                    f"from-{chain.task}",
                    partial(
                        demonstrations,
                        chain.config,
                        count,
                        exp.demo.noise,
                        _seed(self.seed, 5) if i == 0 else _seed(self.seed, 5, i),
                        exp.run.num_envs,
                        exp.run.env_threads,
                        handover=chain.handover,
                        desc=None
                        if self.quiet
                        else f"{self.task} demonstrations from {chain.task}",
                    ),
                ):
                    self.demos.add(ep)
        if resumed is None and exp.demo.pretrain_updates > 0:
            t0 = time.perf_counter()
            s = exp.sac
            for i in tqdm(
                range(exp.demo.pretrain_updates),
                desc=f"{self.task} BC warm start",
                disable=self.quiet,
                dynamic_ncols=True,
            ):
                loss = self.sac.pretrain(
                    self.demos.sample(self.rng, s.batch_windows, s.window, s.burn_in)
                )
                if i % 50 == 0:
                    self.writer.add_scalar("pretrain/bc_loss", loss, i)
            self.timing.extra["pretrain"] = time.perf_counter() - t0
        if self.use_ray:
            from .ray_rollout import RayCollectors

            pool: Any = RayCollectors(self, self.ray_address)
        else:
            pool = LocalCollectors(self)
        if resumed is not None:
            pool.restore(resumed["collectors"], self._collector_seed(self.progress.checkpoints))
        if resumed is None and self.exp.demo.pretrain_updates > 0:
            # Where the warm start leaves the agent: the curve's first point.
            self.run_eval()
        try:
            self._loop(pool)
        finally:
            pool.close()
            if self._writer is not None:
                self._writer.close()
        (self.out / "timing.json").write_text(json.dumps(self.summary(), indent=1) + "\n")
        return self.summary()

    def summary(self) -> dict[str, Any]:
        p = self.progress
        return {
            "task": self.task,
            "env_steps": p.env_steps,
            "updates": self.sac.updates,
            "episodes": p.episodes,
            "wall_s": round(p.wall_s, 1),
            "best_eval_success_pct": p.best_success,
            "best_at_env_steps": p.best_step,
            "timing_s": {k: round(v, 2) for k, v in self.timing.as_dict().items()},
            "env_steps_per_s": round(p.env_steps / max(p.wall_s, 1e-9), 1),
            "finished": p.env_steps >= self.total,
        }

    def _loop(self, pool: LocalCollectors) -> None:
        p = self.progress
        bar = tqdm(
            total=self.total,
            initial=p.env_steps,
            desc=self.task,
            unit="step",
            disable=self.quiet,
            dynamic_ncols=True,
        )
        start = time.perf_counter() - p.wall_s
        call_start = time.perf_counter()
        saved_here = 0
        last = p.env_steps
        while p.env_steps < self.total:
            random = p.env_steps < self.exp.sac.heat_up_steps and len(self.demos) == 0
            episodes, steps = pool.collect(self, random)
            for e in episodes:
                self.online.add(e)
            self._episodes_done(
                [float(e.rewards.sum()) for e in episodes], [e.success for e in episodes]
            )
            p.env_steps += steps
            pool.learn(self)
            p.wall_s = time.perf_counter() - start
            if p.env_steps >= p.next_eval or p.env_steps >= self.total:
                row = self.run_eval()
                p.next_eval += self.exp.eval.every_steps
                self._say(
                    f"{self.task} {p.env_steps} steps: eval SR {row['eval_success_pct']:.0f} % "
                    f"({row['eval_success_low_pct']:.0f}-{row['eval_success_high_pct']:.0f}), "
                    f"train SR {row['train_success_pct']:.0f} %, {p.wall_s / 60:.1f} min"
                )
            if p.env_steps >= p.next_checkpoint or p.env_steps >= self.total:
                p.checkpoints += 1
                for e in pool.cut(self._collector_seed(p.checkpoints)):
                    self.online.add(e)
                p.next_checkpoint += self.exp.run.checkpoint_every
                p.wall_s = time.perf_counter() - start
                self.save(pool.collector_states())
                saved_here += 1
                if (
                    self.stop_after_checkpoints is not None
                    and saved_here >= self.stop_after_checkpoints
                ) or (
                    self.time_limit_s is not None
                    and time.perf_counter() - call_start >= self.time_limit_s
                ):
                    if p.env_steps < self.total:
                        self.stopped_early = True
                        self._say(f"{self.task}: stopped at {p.env_steps} steps (checkpoint saved)")
                        break
            if p.recent_success:
                self._scalar("train/success_pct", float(np.mean(p.recent_success)))
                self._scalar("train/return", float(np.mean(p.recent_return)))
            bar.update(p.env_steps - last)
            last = p.env_steps
            t = self.timing
            bar.set_postfix(
                sps=f"{p.env_steps / max(p.wall_s, 1e-9):.0f}",
                ret=f"{np.mean(p.recent_return) if p.recent_return else 0:.2f}",
                succ=f"{np.mean(p.recent_success) if p.recent_success else 0:.0f}%",
                best=f"{max(p.best_success, 0):.0f}%",
                env=f"{t.env:.0f}s",
                upd=f"{t.update:.0f}s",
            )
        bar.close()


class LocalCollectors:
    """Rollouts in this process (``schedule = "sync"``: acting and learning alternate;
    ``"async"``: a collector thread steps while the learner updates)."""

    def __init__(self, trainer: AgentTrainer) -> None:
        r = trainer.exp.run
        # One collector per chain, the environments shared among them.
        self.collectors = [
            Collector(
                chain.config,
                n,
                self._seed(trainer._collector_seed(0), i),
                threads=r.env_threads,
                labels=trainer.exp.demo.label_online,
                handover=chain.handover,
                timing=trainer.timing,
            )
            for i, (chain, n) in enumerate(
                zip(trainer.chains, _split(r.num_envs, len(trainer.chains)), strict=True)
            )
        ]
        self.num_envs = r.num_envs
        self.steps_per_round = max(1, math.ceil(64 / r.num_envs))
        self.async_ = r.schedule == "async"
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        self._queue: deque[Any] = deque()
        self._stop = threading.Event()
        self._pause = threading.Event()
        self._paused = threading.Event()
        self._acting = None
        self._lag_limit = 0

    @staticmethod
    def _seed(seed: int, i: int) -> int:
        # The first collector keeps the seed of a single-chain run (same bits as before).
        return seed if i == 0 else _seed(seed, 7919, i)

    def _step(self, actor: Any, random: bool) -> list[Any]:
        episodes: list[Any] = []
        for c in self.collectors:
            done, _ = c.step(actor, self.steps_per_round, random)
            episodes.extend(done)
        return episodes

    def collector_states(self) -> list[dict[str, Any]]:
        return [c.get_state() for c in self.collectors]

    def restore(self, states: list[dict[str, Any]], seed: int) -> None:
        if len(states) != len(self.collectors):
            raise ValueError(
                f"the checkpoint holds {len(states)} collectors, the experiment "
                f"{len(self.collectors)}"
            )
        for i, (c, st) in enumerate(zip(self.collectors, states, strict=True)):
            c.restore(st, self._seed(seed, i))

    def collect(self, trainer: AgentTrainer, random: bool) -> tuple[list[Any], int]:
        if not self.async_:
            episodes = self._step(trainer.sac.actor, random)
            return episodes, self.steps_per_round * self.num_envs
        if self._thread is None:
            self._start(trainer)
        while True:
            with self._lock:
                if self._queue:
                    items = list(self._queue)
                    self._queue.clear()
                    break
            time.sleep(0.002)
        episodes = [e for batch, _ in items for e in batch]
        steps = sum(s for _, s in items)
        return episodes, steps

    def _start(self, trainer: AgentTrainer) -> None:
        import copy

        self._acting = copy.deepcopy(trainer.sac.actor).to("cpu")
        # The collector may run this many environment steps ahead of the updates owed.
        self._lag_limit = int(trainer.exp.sac.env_steps_per_update * 32)
        self.produced = trainer.progress.env_steps

        def run() -> None:
            while not self._stop.is_set():
                if self._pause.is_set():
                    self._paused.set()
                    time.sleep(0.002)
                    continue
                self._paused.clear()
                # Stay at most lag_limit environment steps ahead of the updates done, and stop
                # at the budget (the learner counts steps only once it takes them).
                sac = trainer.exp.sac
                ahead = (
                    self.produced
                    - sac.heat_up_steps
                    - trainer.sac.updates * (sac.env_steps_per_update)
                )
                # Until an episode has ended the learner has nothing to update on, so the lag
                # cannot be made up: keep stepping (waiting would deadlock with collect()).
                empty = len(trainer.online) == 0 and len(trainer.demos) == 0
                if (ahead > self._lag_limit and not empty) or self.produced >= trainer.total:
                    time.sleep(0.001)
                    continue
                with self._lock:
                    actor = self._acting
                random = (
                    trainer.progress.env_steps < trainer.exp.sac.heat_up_steps
                    and len(trainer.demos) == 0
                )
                episodes = self._step(actor, random)
                self.produced += self.steps_per_round * self.num_envs
                with self._lock:
                    self._queue.append((episodes, self.steps_per_round * self.num_envs))

        self._thread = threading.Thread(target=run, name="collector", daemon=True)
        self._thread.start()

    def learn(self, trainer: AgentTrainer) -> None:
        trainer.do_updates(trainer.updates_owed())
        if self.async_ and self._acting is not None:
            with self._lock:
                self._acting.load_state_dict(trainer.sac.actor.state_dict())

    def cut(self, seed: int) -> list[Any]:
        if self._thread is not None:
            self._pause.set()
            while not self._paused.is_set():
                time.sleep(0.002)
        # Episodes already queued stay queued (collect() counts their steps).
        out = [e for i, c in enumerate(self.collectors) for e in c.cut(self._seed(seed, i))]
        if self._thread is not None:
            self._pause.clear()
        return out

    def close(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()


def train(
    exp: Experiment,
    out: str | os.PathLike[str],
    *,
    agents: list[str] | None = None,
    ray_address: str | None = None,
    use_ray: bool = False,
    quiet: bool = False,
    time_limit_s: float | None = None,
) -> list[dict[str, Any]]:
    """Trains the experiment's agents (or those named) in order under ``out/<TASK>``; resumes
    each from its checkpoint when there is one (a finished agent's checkpoint ends its loop at
    once). With ``time_limit_s`` training stops at the first checkpoint past that wall time.
    Returns each agent's summary."""
    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    (root / "experiment.json").write_text(json.dumps(exp.to_dict(), indent=1) + "\n")
    results = []
    began = time.perf_counter()
    for spec in exp.agents:
        if agents and spec.task not in agents:
            continue
        left = None
        if time_limit_s is not None:
            left = time_limit_s - (time.perf_counter() - began)
            if left <= 0:
                break
        trainer = AgentTrainer(
            exp,
            spec,
            root / spec.task,
            ray_address=ray_address,
            use_ray=use_ray,
            quiet=quiet,
            time_limit_s=left,
        )
        results.append(trainer.train())
        if trainer.stopped_early:
            break
    return results
