"""Acceptance 3: VecNavEnv gives the results of N NavEnv stepped one after the other (every
autoreset mode, any thread count), and releases the GIL while it steps."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from gil_helpers import other_thread_progress
from gymnasium.vector import AutoresetMode

import hmmarl

# Short episodes so that every run crosses several autoresets; two anatomies and noise so that
# the seed sequence decides more than the start.
CONFIG = hmmarl.EnvConfig(
    task="A12R", anatomy=("patient-01", "patient-03"), max_steps=12, tracking_noise_mm=0.3
)
N = 3
STEPS = 40


def codes(info: dict[str, Any]) -> dict[str, Any]:
    """A single env's info with categorical fields as the vector env's codes."""
    out = dict(info)
    out["task"] = hmmarl.TASKS.index(info["task"])
    out["tip_region"] = hmmarl.SUB_TASKS.index(info["tip_region"])
    out["active"] = hmmarl.SUB_TASKS.index(info["active"])
    out["failure"] = -1 if info["failure"] is None else hmmarl.FAILURES.index(info["failure"])
    out["solver_status"] = hmmarl.SOLVER_STATUSES.index(info["solver_status"])
    out["switch"] = -1 if info["switch"] is None else hmmarl.SWITCHES.index(info["switch"])
    del out["anatomy"]
    return out


def assert_info_row(vec_info: dict[str, Any], i: int, single: dict[str, Any]) -> None:
    expected = codes(single)
    keys = {k for k in vec_info if not k.startswith("_")} - {"final_obs", "final_info"}
    assert keys == set(expected), keys ^ set(expected)
    for key, value in expected.items():
        assert np.array_equal(vec_info[key][i], value), (key, vec_info[key][i], value)
        assert vec_info[f"_{key}"][i]


def actions(k: int) -> np.ndarray:
    rng = np.random.default_rng(1000 + k)
    a = rng.uniform(-1, 1, (N, 4)).astype(np.float32)
    a[:, 0] = np.abs(a[:, 0])  # mostly pushing, so tips move through the tree
    return a


@pytest.mark.parametrize("threads", [1, 2])
def test_same_step_autoreset_equals_single_envs_in_order(threads: int) -> None:
    vec = hmmarl.VecNavEnv(CONFIG, num_envs=N, threads=threads)
    singles = [hmmarl.NavEnv(CONFIG) for _ in range(N)]
    obs, infos = vec.reset(seed=20)
    for i, env in enumerate(singles):
        o, info = env.reset(seed=20 + i)
        assert np.array_equal(obs[i], o)
        assert_info_row(infos, i, info)
    ended = 0
    for k in range(STEPS):
        a = actions(k)
        obs, rew, term, trunc, infos = vec.step(a)
        for i, env in enumerate(singles):
            o, r, te, tr, info = env.step(a[i])
            assert (rew[i], term[i], trunc[i]) == (r, te, tr)
            if te or tr:
                ended += 1
                assert infos["_final_obs"][i] and infos["_final_info"][i]
                assert np.array_equal(infos["final_obs"][i], o)
                assert_info_row(infos["final_info"], i, info)
                o, info = env.reset()
            else:
                assert "final_obs" not in infos or not infos["_final_obs"][i]
            assert np.array_equal(obs[i], o)
            assert_info_row(infos, i, info)
    assert ended >= N * 2


def test_next_step_autoreset_equals_single_envs_in_order() -> None:
    vec = hmmarl.VecNavEnv(CONFIG, num_envs=N, threads=2, autoreset_mode=AutoresetMode.NEXT_STEP)
    singles = [hmmarl.NavEnv(CONFIG) for _ in range(N)]
    vec.reset(seed=5)
    for i, env in enumerate(singles):
        env.reset(seed=5 + i)
    pending = [False] * N
    resets = 0
    for k in range(STEPS):
        a = actions(k)
        obs, rew, term, trunc, infos = vec.step(a)
        assert "final_obs" not in infos
        for i, env in enumerate(singles):
            if pending[i]:
                o, info = env.reset()
                r, te, tr = 0.0, False, False
                resets += 1
            else:
                o, r, te, tr, info = env.step(a[i])
            pending[i] = te or tr
            assert (rew[i], term[i], trunc[i]) == (r, te, tr)
            assert np.array_equal(obs[i], o)
            assert_info_row(infos, i, info)
    assert resets >= N * 2


def test_disabled_autoreset_needs_a_masked_reset() -> None:
    config = CONFIG.replace(max_steps=2)
    vec = hmmarl.VecNavEnv(config, num_envs=2, autoreset_mode="Disabled")
    vec.reset(seed=0)
    a = np.zeros((2, 4), np.float32)
    vec.step(a)
    _, _, _, trunc, _ = vec.step(a)
    assert trunc.all()
    with pytest.raises(hmmarl.EpisodeError, match="environment 0: its episode has ended"):
        vec.step(a)
    obs_before = vec.reset(seed=0)[0]
    vec.step(a)
    vec.step(a)
    obs, infos = vec.reset(options={"reset_mask": [False, True]})
    assert infos["step"].tolist() == [2, 0]
    assert not np.array_equal(obs[1], obs_before[1])  # the sequence's next episode


def test_copy_false_returns_the_preallocated_arrays() -> None:
    vec = hmmarl.VecNavEnv(CONFIG, num_envs=2, copy=False)
    obs0, _ = vec.reset(seed=1)
    obs1, rew1, *_ = vec.step(actions(0)[:2])
    assert obs1 is obs0  # the same buffer, overwritten in place
    copied = hmmarl.VecNavEnv(CONFIG, num_envs=2)
    a0, _ = copied.reset(seed=1)
    a1, *_ = copied.step(actions(0)[:2])
    assert a1 is not a0 and np.array_equal(a1, obs1)


def test_vector_errors_name_the_problem() -> None:
    vec = hmmarl.VecNavEnv(CONFIG, num_envs=2)
    vec.reset(seed=0)
    with pytest.raises(hmmarl.ActionError, match=r"shape \(2, 4\)"):
        vec.step(np.zeros((3, 4), np.float32))
    with pytest.raises(hmmarl.ActionError, match="dtype"):
        vec.step(np.zeros((2, 4), np.int64))
    with pytest.raises(hmmarl.EnvConfigError, match="3 seeds given for 2"):
        vec.reset(seed=[1, 2, 3])
    with pytest.raises(hmmarl.EnvConfigError, match="num_envs"):
        hmmarl.VecNavEnv(CONFIG, num_envs=0)
    with pytest.raises(hmmarl.EnvConfigError, match="autoreset_mode"):
        hmmarl.VecNavEnv(CONFIG, autoreset_mode="sometimes")
    bad = [CONFIG, CONFIG.replace(anatomy="no-such-anatomy")]
    with pytest.raises(hmmarl.AnatomyError, match="environment 1: .*no-such-anatomy"):
        hmmarl.VecNavEnv(configs=bad)


def test_step_releases_the_gil() -> None:
    # 32 environments: a step of several milliseconds, long enough for the spinner to wake.
    vec = hmmarl.VecNavEnv(hmmarl.EnvConfig(task="A1", substeps=2), num_envs=32, threads=1)
    vec.reset(seed=0)
    a = np.tile(np.array([[1.0, 0.2, 0.8, 0.0]], np.float32), (32, 1))
    progressed = other_thread_progress(lambda: vec.step(a))
    assert progressed > 0, "no other Python thread ran during VecNavEnv.step: the GIL was held"
