"""Hand-over training: episodes of an A2/A3 agent that start where the earlier agents hand over
(the TSM's chain), the masked expert, the experiment keys and a tiny run that evaluates the
chain."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from train_helpers import tiny

import hmmarl
from hmmarl.train import ConfigError, from_dict
from hmmarl.train.collect import Collector, Handover
from hmmarl.train.trainer import AgentTrainer, LocalCollectors, _wilson

REPO = Path(__file__).resolve().parents[3]
SHIPPED = REPO / "assets" / "policies" / "hm-marl-1"
A1 = SHIPPED / "A1.safetensors"


def _chain_by_hand(seed: int) -> tuple[np.ndarray, np.ndarray, list[int]]:
    """A12R driven the way the evaluator drives it, A1 by the shipped agent (its LSTM reset
    wherever the TSM says so) and the A2R stage by the expert, asked only from the hand-over
    on: the observations and actions of the A2R stage, and the agent of every step."""
    env = hmmarl.NavEnv(hmmarl.EnvConfig(task="A12R", split="train", max_steps=1500))
    a1 = hmmarl.Policy.load(A1)
    obs, info = env.reset(seed=seed)
    seen_obs, seen_actions, agents = [], [], []
    while True:
        agents.append(int(info["agent"]))
        if info["agent"] == 0:
            if info["reset_hidden_state"]:
                a1.reset()
            action = a1.act(obs)
        else:
            action = env.expert_action()
            seen_obs.append(obs.copy())
            seen_actions.append(action.copy())
        obs, _, terminated, truncated, info = env.step(action)
        if terminated or truncated:
            seen_obs.append(obs.copy())
            return np.asarray(seen_obs), np.asarray(seen_actions), agents


def _chain_of_policies(task: str, seed: int, reset: bool) -> tuple[int, np.ndarray]:
    env = hmmarl.NavEnv(hmmarl.EnvConfig(task=task, split="eval", max_steps=1500))
    agents = [hmmarl.Policy.load(SHIPPED / f"{n}.safetensors") for n in hmmarl.SUB_TASKS]
    obs, info = env.reset(seed=seed)
    steps = 0
    while True:
        agent = agents[int(info["agent"])]
        if reset and info["reset_hidden_state"]:
            agent.reset()
        obs, _, terminated, truncated, info = env.step(agent.act(obs))
        steps += 1
        if terminated or truncated:
            return steps, obs


# Episodes in which the shipped agents hand over back and forth (more switches than stages), so
# the LSTM resets matter; which ones do depends on the shipped agents, so the test takes the
# first that still does (A123L seed 35: 6 switches with the agents of 2026-12-20; A123R seed
# 37: 11 with the first round's).
BACK_AND_FORTH = [("A123L", 35), ("A123L", 36), ("A123R", 37), ("A23L", 36), ("A123R", 1)]


def test_the_hand_made_chain_resets_the_lstm_where_the_evaluator_does() -> None:
    # The chain above and the Collector reset an agent's LSTM state on the TSM's
    # reset_hidden_state; the Rust evaluator (tsm::AgentSet) is the reference.
    for task, seed in BACK_AND_FORTH:
        report = hmmarl.evaluate(SHIPPED, mode="hm", tasks=[task], episodes=1, seed=seed)
        (ref,) = report["episodes"]
        if ref["switches"] > 2:
            break
    else:
        raise AssertionError(f"none of {BACK_AND_FORTH} switches agents more than twice")
    steps, obs = _chain_of_policies(task, seed, reset=True)
    assert steps == ref["steps"]
    np.testing.assert_array_equal(obs, np.asarray(ref["final_observation"], np.float32))
    steps, obs = _chain_of_policies(task, seed, reset=False)
    assert steps != ref["steps"] or not np.array_equal(obs, ref["final_observation"])


@pytest.mark.parametrize("seed", [11, 12])
def test_handover_demonstrations_equal_the_chain_driven_by_hand(seed: int) -> None:
    obs, actions, agents = _chain_by_hand(seed)
    assert agents[0] == 0 and 1 in agents  # A1 drove, then handed over to A2R
    cfg = hmmarl.EnvConfig(task="A12R", split="train", max_steps=1500)
    collector = Collector(
        cfg, 1, seed=0, expert=True, handover=Handover(agent=1, policies={0: str(A1)})
    )
    collector.reseed(seed)
    episodes: list = []
    while not episodes:
        episodes, _ = collector.step(None, 1)
    (episode,) = episodes
    # Only the A2R stage is recorded, from the observation the hand-over produced, and the
    # expert's labels there are those of an expert first asked at the hand-over.
    assert len(episode.actions) == agents.count(1)
    np.testing.assert_array_equal(episode.obs, obs)
    np.testing.assert_array_equal(episode.actions, actions)
    np.testing.assert_array_equal(episode.labels, actions)
    assert episode.success


def test_masked_expert_asks_only_the_masked_rows() -> None:
    cfg = hmmarl.EnvConfig(task="A2R")
    full, masked = hmmarl.VecNavEnv(cfg, 2), hmmarl.VecNavEnv(cfg, 2)
    full.reset(seed=5)
    masked.reset(seed=5)
    a = full.expert_actions()
    b = masked.expert_actions([True, False])
    np.testing.assert_array_equal(a[0], b[0])
    assert np.isnan(b[1]).all()
    with pytest.raises(hmmarl.EnvConfigError, match="expert_mask"):
        masked.expert_actions([True])


def _exp(**agent: object) -> dict:
    return {"mode": "hm", "agents": [{"task": "A2R", "handover": str(SHIPPED), **agent}]}


def test_handover_keys_are_checked() -> None:
    from_dict(_exp(), "ok")
    bad = {
        "A1 has no earlier stage": {"agents": [{"task": "A1", "handover": str(SHIPPED)}]},
        "handover_demos must be within": _exp(handover_demos=1.5),
        "handover_max_steps must be": _exp(handover_max_steps=0),
        "handover must be a directory": _exp(handover=3),
        "handover needs mode = 'hm'": {**_exp(), "mode": "sa"},
        "'A23R' does not end in A2R": _exp(handover_tasks=["A23R"]),
        "handover_tasks must be an array": _exp(handover_tasks="A12R"),
        "handover_tasks needs handover": {"agents": [{"task": "A3L", "handover_tasks": ["A23L"]}]},
        "repeats a task": {
            "agents": [
                {"task": "A3L", "handover": str(SHIPPED), "handover_tasks": ["A23L", "A23L"]}
            ]
        },
        "need \\[run\\] num_envs >= 2": {
            "run": {"num_envs": 1},
            "agents": [
                {"task": "A3L", "handover": str(SHIPPED), "handover_tasks": ["A123L", "A23L"]}
            ],
        },
    }
    for message, data in bad.items():
        with pytest.raises(ConfigError, match=message):
            from_dict(data, "bad")


def test_a_missing_earlier_agent_is_named(tmp_path: Path) -> None:
    exp = tiny(agents=[{"task": "A3R", "handover": str(tmp_path)}])
    with pytest.raises(FileNotFoundError, match="no A1.safetensors"):
        AgentTrainer(exp, exp.agents[0], tmp_path / "run", quiet=True)


def test_a_handover_run_evaluates_its_chain(tmp_path: Path) -> None:
    exp = tiny(
        agents=[{"task": "A2R", "handover": str(SHIPPED), "handover_demos": 0.5}],
        demo={"episodes": 4, "pretrain_updates": 5, "bc_weight": 1.0},
        run={"total_steps": 256, "num_envs": 4, "checkpoint_every": 256},
    )
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "A2R", quiet=True)
    trainer.train()
    assert len(trainer.demos) == 4
    first = tmp_path / "A2R" / "eval" / f"{0:09d}"
    # The chain's folder: the earlier agent beside the candidate, evaluated on A12R.
    assert sorted(p.name for p in first.glob("*.safetensors")) == [
        "A1.safetensors",
        "A2R.safetensors",
    ]
    (summary,) = json.loads((first / "report.json").read_text())
    assert summary["task"] == "A12R"
    best = json.loads((tmp_path / "A2R" / "best" / "A2R.json").read_text())
    assert best["eval_task"] == "A12R"
    assert len(best["handover"]["A1"]["sha256"]) == 64


def test_the_pooled_interval_is_the_evaluators() -> None:
    report = hmmarl.evaluate(SHIPPED, mode="hm", tasks=["A12R"], episodes=3, seed=0)
    (summary,) = report["summaries"]
    sr = summary["success"]
    low, high = _wilson(sr["successes"], sr["trials"])
    assert low == pytest.approx(sr["low"], abs=1e-12)
    assert high == pytest.approx(sr["high"], abs=1e-12)
    assert _wilson(7, 10) != _wilson(8, 10)


def test_an_a3_agent_trains_on_both_of_its_chains(tmp_path: Path) -> None:
    # A3L takes over from A2L in the whole route (A123L) and in the route from the aorta
    # (A23L): with both chains the environments, the hand-over demonstrations and the
    # evaluation are split between them, and the checkpoint is chosen on the pooled success.
    exp = tiny(
        env={"anatomy": "patient-01", "max_steps": 400},
        agents=[
            {
                "task": "A3L",
                "handover": str(SHIPPED),
                "handover_demos": 1.0,
                "handover_tasks": ["A123L", "A23L"],
            }
        ],
        demo={"episodes": 4, "pretrain_updates": 5, "bc_weight": 1.0},
        eval={"every_steps": 10_000, "episodes": 2},
        run={"total_steps": 64, "num_envs": 3, "checkpoint_every": 64},
    )
    trainer = AgentTrainer(exp, exp.agents[0], tmp_path / "A3L", quiet=True)
    assert [c.task for c in trainer.chains] == ["A123L", "A23L"]
    assert sorted(trainer.handover_files) == ["A1", "A2L"]
    # The A23L chain starts at the A2 start states: only A2L drives before A3L.
    assert sorted(trainer.chains[1].handover.policies) == [hmmarl.SUB_TASKS.index("A2L")]
    pool = LocalCollectors(trainer)
    assert [c.num_envs for c in pool.collectors] == [2, 1]
    assert {c.task for c in pool.collectors[1].env.configs} == {"A23L"}
    pool.close()
    trainer.train()
    assert len(trainer.demos) == 4
    first = tmp_path / "A3L" / "eval" / f"{0:09d}"
    assert sorted(p.name for p in first.glob("*.safetensors")) == [
        "A1.safetensors",
        "A2L.safetensors",
        "A3L.safetensors",
    ]
    summaries = json.loads((first / "report.json").read_text())
    assert [s["task"] for s in summaries] == ["A123L", "A23L"]
    k = sum(s["success"]["successes"] for s in summaries)
    row = trainer.progress.rows[0]
    assert row["eval_success_pct"] == pytest.approx(100.0 * k / 4)
    assert row["eval_success_low_pct"] == pytest.approx(round(100 * _wilson(k, 4)[0], 2))
    best = json.loads((tmp_path / "A3L" / "best" / "A3L.json").read_text())
    assert best["eval_task"] == ["A123L", "A23L"]
    # The checkpoint keeps one state per collector and a resumed run needs as many.
    state = trainer.load()
    assert state is not None and len(state["collectors"]) == 2
