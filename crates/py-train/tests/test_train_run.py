"""The trainer end to end on tiny experiments: checkpoint -> resume equality, export -> runtime
parity, a learning test, time-limited runs, the experiment file's errors and the CLI."""

from __future__ import annotations

import dataclasses
import json
import shutil
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from train_helpers import tiny

import hmmarl
from hmmarl.export import load_actor
from hmmarl.train import ConfigError, load
from hmmarl.train.trainer import AgentTrainer

REPO = Path(__file__).resolve().parents[3]


def _state(trainer: AgentTrainer) -> dict[str, torch.Tensor]:
    out = {}
    for prefix, module in (
        ("actor", trainer.sac.actor),
        ("critic", trainer.sac.critic),
        ("target", trainer.sac.target),
    ):
        for k, v in module.state_dict().items():
            out[f"{prefix}.{k}"] = v.clone()
    if trainer.sac.actor_avg is not None:
        for k, v in trainer.sac.actor_avg.state_dict().items():
            out[f"actor_avg.{k}"] = v.clone()
    out["log_alpha"] = trainer.sac.log_alpha.detach().clone()
    return out


def test_resume_from_a_checkpoint_continues_bit_for_bit(tmp_path: Path) -> None:
    exp = tiny(
        demo={"episodes": 4, "batch_share": 0.5, "bc_weight": 0.5, "label_online": True},
        sac={"actor_ema": 0.9},
    )
    spec = exp.agents[0]
    straight = AgentTrainer(exp, spec, tmp_path / "straight", quiet=True)
    straight.train()
    first = AgentTrainer(exp, spec, tmp_path / "resumed", quiet=True, stop_after_checkpoints=1)
    first.train()
    assert first.stopped_early and first.progress.env_steps == 256
    second = AgentTrainer(exp, spec, tmp_path / "resumed", quiet=True)
    summary = second.train()
    assert summary["finished"] and second.progress.env_steps == straight.progress.env_steps
    a, b = _state(straight), _state(second)
    assert a.keys() == b.keys() and any(k.startswith("actor_avg.") for k in a)
    for k in a:
        assert torch.equal(a[k], b[k]), k
    assert second.sac.updates == straight.sac.updates
    assert [e.obs.tobytes() for e in second.online.episodes] == [
        e.obs.tobytes() for e in straight.online.episodes
    ]

    def curve(run: str) -> list[list[str]]:
        lines = (tmp_path / run / "curves.csv").read_text().splitlines()
        return [[x for i, x in enumerate(line.split(",")) if i != 2] for line in lines]

    # Same curve except the wall-time column.
    assert curve("straight") == curve("resumed")


def test_a_sitting_that_ends_after_its_demonstrations_keeps_them(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import hmmarl.train.trainer as trainer_module

    exp = tiny(demo={"episodes": 4, "pretrain_updates": 20, "bc_weight": 1.0})
    spec = exp.agents[0]
    straight = AgentTrainer(exp, spec, tmp_path / "straight", quiet=True)
    straight.train()
    saved = tmp_path / "straight" / "demos-own.pt"
    assert saved.exists()

    # A later sitting that finds only the finished phase (the first one ended before its first
    # checkpoint) does not collect again and trains exactly as the uninterrupted run.
    collected: list[int] = []
    real = trainer_module.demonstrations

    def counting(*args: Any, **kwargs: Any) -> Any:
        collected.append(args[1])
        return real(*args, **kwargs)

    monkeypatch.setattr(trainer_module, "demonstrations", counting)
    (tmp_path / "again").mkdir()
    shutil.copy(saved, tmp_path / "again" / "demos-own.pt")
    again = AgentTrainer(exp, spec, tmp_path / "again", quiet=True)
    again.train()
    assert collected == []
    assert again.timing.demos == torch.load(saved, weights_only=False)["seconds"] > 0
    a, b = _state(straight), _state(again)
    for k in a:
        assert torch.equal(a[k], b[k]), k

    # Written for other settings (here: another seed), the file is not used.
    other = dataclasses.replace(exp, seed=exp.seed + 1)
    (tmp_path / "other").mkdir()
    shutil.copy(saved, tmp_path / "other" / "demos-own.pt")
    AgentTrainer(other, other.agents[0], tmp_path / "other", quiet=True).train()
    assert collected == [4]
    kept = torch.load(tmp_path / "other" / "demos-own.pt", weights_only=False)
    assert kept["key"]["experiment"]["seed"] == exp.seed + 1


def test_exported_actor_runs_in_the_rust_runtime_within_1e_5(tmp_path: Path) -> None:
    exp = tiny(demo={"episodes": 4, "pretrain_updates": 20, "bc_weight": 1.0})
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "run", quiet=True)
    trainer.train()
    best = tmp_path / "run" / "best" / "A1.safetensors"
    provenance = json.loads((tmp_path / "run" / "best" / "A1.json").read_text())
    # The best export may be the warm start (0 steps) or a later one.
    assert provenance["task"] == "A1" and provenance["env_steps"] in (0, 256, 512)
    actor, meta = load_actor(best)
    assert meta.task == "A1" and meta.exploration_steps == provenance["env_steps"]
    policy = hmmarl.Policy.load(str(best))
    # A recorded episode: the policy drives, torch replays the same observations.
    env = hmmarl.NavEnv(task="A1", split="eval", max_steps=150)
    obs, _ = env.reset(seed=4)
    state = None
    worst = 0.0
    for _ in range(150):
        a = policy.act(obs)
        with torch.no_grad():
            t, state = actor.act(torch.as_tensor(obs).view(1, 1, 18), state)
        worst = max(worst, float(np.abs(t.view(4).numpy() - a).max()))
        obs, _, terminated, truncated, _ = env.step(a)
        if terminated or truncated:
            break
    assert worst <= 1e-5


def test_learning_improves_the_evaluation_success(tmp_path: Path) -> None:
    # From demonstrations (A1 is the smallest sub-task): an untrained actor does not reach the
    # descending aorta; after 30 s of training it does on most evaluation targets.
    exp = tiny(
        demo={"episodes": 8, "pretrain_updates": 60, "bc_weight": 1.0, "label_online": True},
        eval={"every_steps": 512, "episodes": 5},
    )
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "run", quiet=True)
    trainer.export(tmp_path / "untrained" / "A1.safetensors")
    before = hmmarl.evaluate(tmp_path / "untrained", mode="sa", tasks=["A1"], episodes=5)
    trainer.train()
    after = trainer.progress.rows[-1]["eval_success_pct"]
    assert hmmarl.success_rates(before)["A1"] == 0.0
    assert after >= 60.0


def test_time_limit_stops_at_a_checkpoint(tmp_path: Path) -> None:
    exp = tiny()
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "run", quiet=True, time_limit_s=0.0)
    summary = trainer.train()
    assert trainer.stopped_early and not summary["finished"]
    assert (tmp_path / "run" / "checkpoint.pt").exists()


def test_shipped_experiments_load_and_bad_files_name_the_key(tmp_path: Path) -> None:
    # Every shipped experiment, so a new file that does not load fails here, not in a user's run.
    shipped = sorted((REPO / "assets" / "train").glob("*.toml"))
    assert len(shipped) >= 12
    for path in shipped:
        exp = load(path)
        assert exp.name == path.stem and exp.agents
    cases = {
        "[sac]\nlstm_hiden = 3\n": "unknown key 'lstm_hiden'",
        "[sac]\nwindow = 'x'\n": "window must be an integer",
        "[sac]\nactor_ema = 1.0\n": "actor_ema in",
        "[run]\nschedule = 'fast'\n": "schedule",
        "[env]\nsubstep = 2\n": "substep",
        "[env]\nfriction = 'x'\n": "friction",
        "mode = 'xx'\n": "mode",
        "[[agents]]\ntask = 'A1'\n[[agents]]\ntask = 'A1'\n": "repeat",
        "[demo]\npretrain_updates = 10\n": "pretrain_updates needs episodes",
        "not toml [": "not valid TOML",
    }
    for text, message in cases.items():
        path = tmp_path / "bad.toml"
        body = (
            text if "agents" in text or "not toml" in text else text + "[[agents]]\ntask = 'A1'\n"
        )
        path.write_text(body)
        with pytest.raises((ConfigError, hmmarl.EnvConfigError), match=message):
            load(path)


def test_the_command_line_refuses_to_overwrite_and_resumes(tmp_path: Path) -> None:
    cfg = tmp_path / "tiny.toml"
    cfg.write_text(
        'name = "tiny"\nseed = 3\n[env]\nmax_steps = 100\n'
        "[sac]\nlstm_hidden = 8\nmlp = [8]\nbatch_windows = 2\nwindow = 4\nburn_in = 2\n"
        "heat_up_steps = 32\nenv_steps_per_update = 32.0\n"
        "[eval]\nevery_steps = 128\nepisodes = 1\nmax_steps = 50\n"
        "[run]\ntotal_steps = 128\nnum_envs = 2\ncheckpoint_every = 64\n"
        '[[agents]]\ntask = "A1"\n[[agents]]\ntask = "A2L"\nsteps = 64\n'
    )
    run = lambda *a: subprocess.run(  # noqa: E731
        [sys.executable, "-m", "hmmarl.train", str(cfg), *a], capture_output=True, text=True
    )
    out = tmp_path / "run"
    done = run("--out", str(out), "--quiet", "--agent", "A1")
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)[0]["env_steps"] == 128
    again = run("--out", str(out), "--agent", "A1")
    assert again.returncode == 2 and "--resume" in again.stderr
    # Another agent of the same run may go into the same folder.
    other = run("--out", str(out), "--quiet", "--agent", "A2L")
    assert other.returncode == 0, other.stderr
    assert [r["task"] for r in json.loads(other.stdout)] == ["A2L"]
    again = run("--out", str(out))
    assert again.returncode == 2 and "--resume" in again.stderr
    resumed = run("--resume", str(out), "--quiet")
    assert resumed.returncode == 0 and json.loads(resumed.stdout)[0]["finished"]
    missing = run("--resume", str(tmp_path / "nothing"))
    assert missing.returncode == 2 and "no checkpoint" in missing.stderr


def test_async_schedule_does_not_stall_before_the_first_episode_ends(tmp_path: Path) -> None:
    # No demonstrations and 100-step episodes (400 steps of 4 environments): the collector is
    # 128 steps ahead of the idle learner (lag limit 64) before any episode ends; it must keep
    # stepping until one does.
    import threading

    exp = tiny(
        env={"anatomy": "patient-01", "max_steps": 100},
        sac={"heat_up_steps": 64, "env_steps_per_update": 2.0},
        run={"total_steps": 640, "num_envs": 4, "checkpoint_every": 640, "schedule": "async"},
        eval={"every_steps": 640, "episodes": 1, "max_steps": 50},
    )
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "run", quiet=True)
    done: list[dict] = []
    worker = threading.Thread(target=lambda: done.append(trainer.train()), daemon=True)
    worker.start()
    worker.join(300)
    assert not worker.is_alive(), "the async schedule stalled"
    assert done[0]["finished"] and trainer.sac.updates > 0
