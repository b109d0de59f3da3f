"""--ray: rollout workers as Ray actors feeding the learner (2 local workers, a few hundred
steps)."""

from __future__ import annotations

from pathlib import Path

import pytest
from train_helpers import tiny

from hmmarl.train.trainer import AgentTrainer

ray = pytest.importorskip("ray")


def test_two_ray_workers_feed_the_learner_and_resume(tmp_path: Path) -> None:
    exp = tiny(
        env={"anatomy": "patient-01", "max_steps": 20},
        run={"total_steps": 512, "num_envs": 2, "checkpoint_every": 256, "ray_workers": 2},
    )
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        first = AgentTrainer(
            exp, exp.agents[0], tmp_path / "run", use_ray=True, quiet=True, stop_after_checkpoints=1
        )
        first.train()
        # Rounds of two workers x 2 environments x 32 vector steps.
        assert first.progress.env_steps == 256 and first.sac.updates > 0
        # 20-step episodes: every environment of both workers ended some each round.
        assert first.progress.episodes >= 8
        second = AgentTrainer(exp, exp.agents[0], tmp_path / "run", use_ray=True, quiet=True)
        summary = second.train()
        assert summary["finished"] and summary["env_steps"] == 512
        assert summary["timing_s"]["env"] > 0 and len(second.online) > 0
        assert (tmp_path / "run" / "best" / "A1.safetensors").exists()
    finally:
        ray.shutdown()
